#pragma once
// A spherical obstacle moving at constant velocity (SPEC 1): c(t) = c0 + w t.

#include <Eigen/Core>

namespace sidestep {

struct Sphere {
  Eigen::Vector3d center{Eigen::Vector3d::Zero()};    ///< c0, centre at t = 0 (m)
  Eigen::Vector3d velocity{Eigen::Vector3d::Zero()};  ///< w (m/s)
  double radius = 1.0;                                ///< r (m), > 0

  Eigen::Vector3d center_at(double t) const { return center + t * velocity; }

  /// Signed distance from p to the surface at time t (m); negative inside.
  double clearance(const Eigen::Vector3d& p, double t) const {
    return (p - center_at(t)).norm() - radius;
  }
};

}  // namespace sidestep
