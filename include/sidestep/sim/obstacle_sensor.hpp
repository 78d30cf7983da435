#pragma once
// Simulated obstacle sensor (SPEC 2 `sensing`, issue 4 item 2), in the spirit of PX4's
// sensor simulator: each call returns one detection per true sphere whose surface is within
// `range` of the drone, i.e. |p - c(t)| - r <= range (a drone inside a sphere sees it too).
// The range test uses the true geometry; the noise is only on what is reported.
//
// A detection reports the centre with white Gaussian noise N(0, sigma^2) per axis and the
// radius exactly: a sphere's size is fixed, and a real sensor averages it over many returns
// and frames, so its error is small next to the centre's; SPEC 2 gives no radius noise.
// sigma = 0 gives exact centres.
//
// Noise: three N(0, 1) draws per true sphere on every call, whether it is in range or not,
// so one sphere entering or leaving range never changes the noise another one gets, and a
// run is reproducible per seed (the sensor owns its std::mt19937_64). stop()/start() give
// a blind spell on demand without shifting the noise either.
//
// Capacity: fixed at setup (the number of obstacles); a call considers only the first
// `capacity` spheres it is given. detect allocates nothing and never throws.

#include <Eigen/Core>
#include <cstdint>
#include <random>
#include <span>
#include <vector>

#include "sidestep/estimation/obstacle_tracker.hpp"
#include "sidestep/io/scenario.hpp"
#include "sidestep/model/sphere.hpp"

namespace sidestep {

class ObstacleSensor {
 public:
  /// Throws std::invalid_argument when range is not > 0 (infinity allowed: everything in
  /// range), sigma is negative or not finite, or capacity < 1 (setup only).
  ObstacleSensor(const SensingConfig& config, std::uint64_t seed, int capacity);

  /// The detections at time t (s) of the true spheres `truth` (SPEC 1 convention, centre at
  /// t = 0) from a drone at drone_position (m), in the order of `truth`; each carries time t
  /// and its index in `truth`. The span is valid until the next call.
  std::span<const ObstacleDetection> detect(double t, const Eigen::Vector3d& drone_position,
                                            std::span<const Sphere> truth);

  /// Sphere is in range of a drone at p at time t (s): clearance(p, t) <= range.
  bool in_range(const Sphere& sphere, const Eigen::Vector3d& p, double t) const {
    return sphere.clearance(p, t) <= config_.range;
  }

  /// Blind on demand: detect returns nothing (still drawing its noise) until start().
  void stop() { stopped_ = true; }
  void start() { stopped_ = false; }
  bool stopped() const { return stopped_; }

  const SensingConfig& config() const { return config_; }
  int capacity() const { return capacity_; }

 private:
  SensingConfig config_;
  int capacity_;
  std::mt19937_64 rng_;
  std::normal_distribution<double> standard_normal_{0.0, 1.0};
  bool stopped_ = false;
  std::vector<ObstacleDetection> detections_;  // capacity; the first count_ are this call's
  int count_ = 0;
};

}  // namespace sidestep
