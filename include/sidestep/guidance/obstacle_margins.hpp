#pragma once
// Margins that know the uncertainty (issue 4): the controller keeps every predicted stage out
// of each sphere inflated by the safety radius r_s (SPEC 1) *and* by a multiple of the
// position uncertainty of the drone (the filter's covariance) and of the obstacle (its
// track's covariance):
//
//   r_eff = r + k sqrt( lambda_max(P_drone) + lambda_max(P_obstacle) )
//
// i.e. k standard deviations of the relative position along its worst direction (the two
// errors are independent, so their covariances add). With k = 3 a true distance falls short
// of the estimated one by more than the added margin with probability < 0.3 % along any one
// direction. Heavier noise means more room, never a collision. r_s itself is added by the
// controller (NmpcParams::safety_margin), so this only grows the radius.

#include <Eigen/Core>
#include <span>

#include "sidestep/model/sphere.hpp"

namespace sidestep {

struct UncertaintyMargin {
  double sigmas = 3.0;  ///< k, standard deviations of relative position added (>= 0)
  double max_margin = 2.0;  ///< cap of the added radius (m), so a diverged filter cannot fill the world
};

/// Largest eigenvalue of a symmetric 3x3 covariance (m^2); 0 for a non-finite one.
double largest_variance(const Eigen::Matrix3d& covariance);

/// Writes out[j] = spheres[j] with its radius grown by the margin above, for
/// j < min(spheres.size(), out.size()), and returns that count. `obstacle_covariances` holds
/// one 3x3 position covariance per sphere, or is empty for exactly known spheres.
/// Allocation-free; never throws.
int inflate_for_uncertainty(std::span<const Sphere> spheres,
                            std::span<const Eigen::Matrix3d> obstacle_covariances,
                            const Eigen::Matrix3d& drone_position_covariance,
                            const UncertaintyMargin& margin, std::span<Sphere> out);

}  // namespace sidestep
