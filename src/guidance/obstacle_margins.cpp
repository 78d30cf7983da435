#include "sidestep/guidance/obstacle_margins.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>

namespace sidestep {

double largest_variance(const Eigen::Matrix3d& covariance) {
  if (!covariance.allFinite()) return 0.0;
  const Eigen::Matrix3d symmetric = 0.5 * (covariance + covariance.transpose());
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen;
  eigen.computeDirect(symmetric, Eigen::EigenvaluesOnly);
  return std::max(0.0, eigen.eigenvalues()(2));
}

int inflate_for_uncertainty(std::span<const Sphere> spheres,
                            std::span<const Eigen::Matrix3d> obstacle_covariances,
                            const Eigen::Matrix3d& drone_position_covariance,
                            const UncertaintyMargin& margin, std::span<Sphere> out) {
  const int count = static_cast<int>(std::min(spheres.size(), out.size()));
  const double drone_variance = largest_variance(drone_position_covariance);
  const double sigmas = std::isfinite(margin.sigmas) ? std::max(0.0, margin.sigmas) : 0.0;
  for (int j = 0; j < count; ++j) {
    double variance = drone_variance;
    if (static_cast<std::size_t>(j) < obstacle_covariances.size()) {
      variance += largest_variance(obstacle_covariances[static_cast<std::size_t>(j)]);
    }
    const double added = std::min(sigmas * std::sqrt(variance), margin.max_margin);
    out[static_cast<std::size_t>(j)] = spheres[static_cast<std::size_t>(j)];
    out[static_cast<std::size_t>(j)].radius += std::max(0.0, added);
  }
  return count;
}

}  // namespace sidestep
