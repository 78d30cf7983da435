#pragma once
// Simulated GNSS receiver (SPEC 2 `estimator.gnss`): position fixes at a fixed rate with
// white Gaussian noise, scheduled outages and glitches from the scenario, and test hooks
// in the spirit of PX4's sensor simulator (stop/start for an outage on demand, set_offset
// for a glitch on demand).
//
// Timing. Receiver epochs fall at t_n = n / rate, n = 0, 1, ... The simulator polls once per
// controller step at t = k dt; a poll returns a fix when at least one epoch fell in
// (t_previous_poll, t]. The simulator has no truth between steps, so the fix measures the
// position passed to poll and carries time t:
//   - rate = controller rate: one fix per step;
//   - rate > controller rate: still one fix per step, the latest due; the others are dropped;
//   - rate < controller rate: most steps return nothing (5 Hz at dt 0.05 s: every 4th step).
// Times within kTimeTolerance of an epoch or of an interval boundary count as on it, so that
// t = k dt computed in floating point meets its intended boundaries.
//
// Noise: one N(0, sigma^2) draw per axis for every step with a due epoch, also in an outage
// or while stopped, so adding an outage does not change the fixes after it. Deterministic
// for one seed (the sensor owns its std::mt19937_64). poll allocates nothing.

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <random>

#include "sidestep/estimation/ekf.hpp"
#include "sidestep/io/scenario.hpp"

namespace sidestep {

class GnssSensor {
 public:
  static constexpr double kTimeTolerance = 1e-9;  ///< s

  /// Throws std::invalid_argument on a non-positive or non-finite rate or sigma, or an
  /// interval with end < start (setup only).
  GnssSensor(const GnssConfig& config, std::uint64_t seed);

  /// The fix due at controller time t (s) for the true position (m), or none when no epoch
  /// fell in this step, in a scheduled outage [start, end), or while stopped. In a scheduled
  /// glitch [start, end) the glitch's offset is added, and always the set_offset() offset.
  /// t must not decrease between calls.
  std::optional<GnssFix> poll(double t, const Eigen::Vector3d& true_position);

  /// Outage on demand: no fix until start().
  void stop() { stopped_ = true; }
  void start() { stopped_ = false; }
  bool stopped() const { return stopped_; }

  /// Glitch on demand: add offset (m) to every fix from now on; zero removes it.
  void set_offset(const Eigen::Vector3d& offset) { manual_offset_ = offset; }
  const Eigen::Vector3d& offset() const { return manual_offset_; }

  /// t (s) is in a scheduled outage.
  bool in_outage(double t) const;
  /// Sum of the scheduled glitch offsets active at t (s) (m).
  Eigen::Vector3d glitch_offset(double t) const;

  const GnssConfig& config() const { return config_; }

 private:
  GnssConfig config_;
  std::mt19937_64 rng_;
  std::normal_distribution<double> standard_normal_{0.0, 1.0};
  std::int64_t last_epoch_ = -1;  ///< index n of the last epoch served (or dropped)
  bool stopped_ = false;
  Eigen::Vector3d manual_offset_{Eigen::Vector3d::Zero()};  ///< m
};

}  // namespace sidestep
