#include "sidestep/sim/gnss_sensor.hpp"

#include <cmath>
#include <stdexcept>

namespace sidestep {
namespace {

bool in_interval(double t, double start, double end) {
  constexpr double kTol = GnssSensor::kTimeTolerance;
  return t >= start - kTol && t < end - kTol;
}

}  // namespace

GnssSensor::GnssSensor(const GnssConfig& config, std::uint64_t seed)
    : config_(config), rng_(seed) {
  if (!std::isfinite(config.rate) || !(config.rate > 0.0))
    throw std::invalid_argument("gnss.rate must be finite and > 0 (Hz)");
  if (!std::isfinite(config.sigma) || !(config.sigma > 0.0))
    throw std::invalid_argument("gnss.sigma must be finite and > 0 (m)");
  for (const auto& [start, end] : config.outages) {
    if (!std::isfinite(start) || !std::isfinite(end) || end < start)
      throw std::invalid_argument("gnss.outages: each interval needs finite start <= end (s)");
  }
  for (const GnssGlitch& glitch : config.glitches) {
    if (!std::isfinite(glitch.start) || !std::isfinite(glitch.end) || glitch.end < glitch.start ||
        !glitch.offset.allFinite())
      throw std::invalid_argument(
          "gnss.glitches: each glitch needs finite start <= end (s) and a finite offset (m)");
  }
}

bool GnssSensor::in_outage(double t) const {
  for (const auto& [start, end] : config_.outages) {
    if (in_interval(t, start, end)) return true;
  }
  return false;
}

Eigen::Vector3d GnssSensor::glitch_offset(double t) const {
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();
  for (const GnssGlitch& glitch : config_.glitches) {
    if (in_interval(t, glitch.start, glitch.end)) offset += glitch.offset;
  }
  return offset;
}

std::optional<GnssFix> GnssSensor::poll(double t, const Eigen::Vector3d& true_position) {
  // Index of the latest epoch at or before t; the tolerance is a fraction of an epoch.
  const auto epoch = static_cast<std::int64_t>(std::floor(t * config_.rate + kTimeTolerance));
  if (epoch <= last_epoch_) return std::nullopt;
  last_epoch_ = epoch;

  // Draw first, whatever happens to the fix, so outages do not shift the noise sequence.
  Eigen::Vector3d noise;
  for (int i = 0; i < 3; ++i) noise(i) = config_.sigma * standard_normal_(rng_);

  if (stopped_ || in_outage(t)) return std::nullopt;

  GnssFix fix;
  fix.time = t;
  fix.position = true_position + noise + glitch_offset(t) + manual_offset_;
  fix.sigma = config_.sigma;
  fix.valid = true;
  return fix;
}

}  // namespace sidestep
