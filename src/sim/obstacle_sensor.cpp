#include "sidestep/sim/obstacle_sensor.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace sidestep {

ObstacleSensor::ObstacleSensor(const SensingConfig& config, std::uint64_t seed, int capacity)
    : config_(config), capacity_(capacity), rng_(seed) {
  if (!(config.range > 0.0)) throw std::invalid_argument("sensing.range must be > 0 (m)");
  if (!std::isfinite(config.sigma) || config.sigma < 0.0)
    throw std::invalid_argument("sensing.sigma must be finite and >= 0 (m)");
  if (capacity < 1) throw std::invalid_argument("ObstacleSensor: capacity must be >= 1");
  detections_.resize(static_cast<std::size_t>(capacity));
}

std::span<const ObstacleDetection> ObstacleSensor::detect(double t,
                                                          const Eigen::Vector3d& drone_position,
                                                          std::span<const Sphere> truth) {
  count_ = 0;
  const std::size_t considered = std::min(truth.size(), static_cast<std::size_t>(capacity_));
  for (std::size_t j = 0; j < considered; ++j) {
    // Draw first, whatever happens to the detection, so the sequence does not depend on
    // which spheres are in range.
    Eigen::Vector3d noise;
    for (int i = 0; i < 3; ++i) noise(i) = config_.sigma * standard_normal_(rng_);
    const Sphere& sphere = truth[j];
    if (stopped_ || !in_range(sphere, drone_position, t)) continue;
    ObstacleDetection& detection = detections_[static_cast<std::size_t>(count_++)];
    detection.time = t;
    detection.center = sphere.center_at(t) + noise;
    detection.radius = sphere.radius;
    detection.truth_index = static_cast<int>(j);
  }
  return {detections_.data(), static_cast<std::size_t>(count_)};
}

}  // namespace sidestep
