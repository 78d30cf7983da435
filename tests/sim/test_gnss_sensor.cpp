// The simulated GNSS receiver: schedule, outages, glitches, noise statistics, determinism
// and the stop/start/set_offset test hooks.

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <cmath>
#include <optional>
#include <stdexcept>
#include <vector>

#include "sidestep/sim/gnss_sensor.hpp"

namespace sidestep {
namespace {

constexpr double kControllerDt = 0.05;  // s, a 20 Hz controller

GnssConfig make_config(double rate, double sigma) {
  GnssConfig config;
  config.rate = rate;
  config.sigma = sigma;
  return config;
}

// One poll per controller step at t = k dt, k = 0 .. steps-1; the fix of each step or none.
std::vector<std::optional<GnssFix>> poll_steps(GnssSensor& sensor, int steps,
                                               const Eigen::Vector3d& position) {
  std::vector<std::optional<GnssFix>> fixes;
  for (int k = 0; k < steps; ++k) fixes.push_back(sensor.poll(k * kControllerDt, position));
  return fixes;
}

int count_fixes(const std::vector<std::optional<GnssFix>>& fixes) {
  int count = 0;
  for (const auto& fix : fixes) count += fix.has_value() ? 1 : 0;
  return count;
}

TEST(GnssSensor, DeliversOneFixPerEpochAt20HzAnd5HzWithA20HzController) {
  const Eigen::Vector3d position(1.0, 2.0, 3.0);
  GnssSensor fast(make_config(20.0, 0.1), 7);
  const auto fast_fixes = poll_steps(fast, 200, position);  // 10 s
  EXPECT_EQ(count_fixes(fast_fixes), 200);

  GnssSensor slow(make_config(5.0, 0.1), 7);
  const auto slow_fixes = poll_steps(slow, 200, position);
  EXPECT_EQ(count_fixes(slow_fixes), 50);
  // 5 Hz epochs fall on every 4th 20 Hz step, starting at t = 0.
  for (int k = 0; k < 200; ++k) {
    EXPECT_EQ(slow_fixes[static_cast<std::size_t>(k)].has_value(), k % 4 == 0) << "step " << k;
  }
}

TEST(GnssSensor, FasterThanTheControllerReturnsOneFixPerStepStampedAtThePollTime) {
  GnssSensor sensor(make_config(50.0, 0.1), 3);
  const auto fixes = poll_steps(sensor, 200, Eigen::Vector3d::Zero());
  EXPECT_EQ(count_fixes(fixes), 200);
  for (int k = 0; k < 200; ++k) {
    ASSERT_TRUE(fixes[static_cast<std::size_t>(k)].has_value());
    EXPECT_EQ(fixes[static_cast<std::size_t>(k)]->time, k * kControllerDt);
    EXPECT_EQ(fixes[static_cast<std::size_t>(k)]->sigma, 0.1);
    EXPECT_TRUE(fixes[static_cast<std::size_t>(k)]->valid);
  }
  // Polling twice at the same time yields nothing new.
  GnssSensor again(make_config(20.0, 0.1), 3);
  EXPECT_TRUE(again.poll(1.0, Eigen::Vector3d::Zero()).has_value());
  EXPECT_FALSE(again.poll(1.0, Eigen::Vector3d::Zero()).has_value());
}

TEST(GnssSensor, ScheduledOutageYieldsNoFixExactlyOnItsInterval) {
  GnssConfig config = make_config(20.0, 0.1);
  config.outages = {{2.0, 3.0}, {7.3, 7.5}};
  GnssSensor sensor(config, 11);
  const auto fixes = poll_steps(sensor, 200, Eigen::Vector3d::Zero());
  for (int k = 0; k < 200; ++k) {
    const double t = k * kControllerDt;
    const bool in_outage = (k >= 40 && k < 60) || (k >= 146 && k < 150);
    EXPECT_EQ(fixes[static_cast<std::size_t>(k)].has_value(), !in_outage) << "t = " << t;
  }
  EXPECT_EQ(count_fixes(fixes), 200 - 20 - 4);
}

TEST(GnssSensor, GlitchOffsetIsAddedExactlyOnItsIntervalAndNowhereElse) {
  GnssConfig clean = make_config(20.0, 0.1);
  GnssConfig glitched = clean;
  const Eigen::Vector3d offset(30.0, -2.0, 0.5);
  glitched.glitches = {GnssGlitch{5.0, 6.0, offset}};
  GnssSensor reference(clean, 5);
  GnssSensor sensor(glitched, 5);
  const Eigen::Vector3d position(-4.0, 1.0, 10.0);
  const auto reference_fixes = poll_steps(reference, 200, position);
  const auto fixes = poll_steps(sensor, 200, position);
  for (int k = 0; k < 200; ++k) {
    const auto& fix = fixes[static_cast<std::size_t>(k)];
    const auto& reference_fix = reference_fixes[static_cast<std::size_t>(k)];
    ASSERT_TRUE(fix && reference_fix);
    const bool in_glitch = k >= 100 && k < 120;  // t in [5, 6)
    const Eigen::Vector3d expected = in_glitch ? offset : Eigen::Vector3d::Zero();
    EXPECT_LT((fix->position - reference_fix->position - expected).norm(), 1e-12)
        << "t = " << k * kControllerDt;
  }
}

TEST(GnssSensor, NoiseIsZeroMeanWithTheConfiguredStdPerAxis) {
  constexpr double kSigma = 0.25;  // m
  constexpr int kFixes = 20000;
  GnssSensor sensor(make_config(20.0, kSigma), 2024);
  const Eigen::Vector3d position(3.0, -1.0, 2.0);
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  Eigen::Vector3d sum_squares = Eigen::Vector3d::Zero();
  for (int k = 0; k < kFixes; ++k) {
    const auto fix = sensor.poll(k * kControllerDt, position);
    ASSERT_TRUE(fix.has_value());
    const Eigen::Vector3d error = fix->position - position;
    sum += error;
    sum_squares += error.cwiseProduct(error);
  }
  const Eigen::Vector3d mean = sum / kFixes;
  const Eigen::Vector3d std = (sum_squares / kFixes - mean.cwiseProduct(mean)).cwiseSqrt();
  // Standard errors: sigma / sqrt(n) = 0.0018 m for the mean, sigma / sqrt(2 n) = 0.5 % for
  // the std; the bounds are 4 of them.
  for (int i = 0; i < 3; ++i) {
    EXPECT_LT(std::abs(mean(i)), 4.0 * kSigma / std::sqrt(kFixes)) << "axis " << i;
    EXPECT_NEAR(std(i) / kSigma, 1.0, 4.0 / std::sqrt(2.0 * kFixes)) << "axis " << i;
  }
}

TEST(GnssSensor, SameSeedGivesTheSameFixesAndAnotherSeedDifferentOnes) {
  GnssSensor first(make_config(20.0, 0.1), 42);
  GnssSensor second(make_config(20.0, 0.1), 42);
  GnssSensor other(make_config(20.0, 0.1), 43);
  const Eigen::Vector3d position(1.0, 1.0, 1.0);
  const auto a = poll_steps(first, 100, position);
  const auto b = poll_steps(second, 100, position);
  const auto c = poll_steps(other, 100, position);
  int differing = 0;
  for (std::size_t k = 0; k < a.size(); ++k) {
    EXPECT_EQ(a[k]->position, b[k]->position);
    differing += (a[k]->position - c[k]->position).cwiseAbs().minCoeff() > 0.0 ? 1 : 0;
  }
  EXPECT_EQ(differing, 100);
}

TEST(GnssSensor, StopAndStartMakeAnOutageOnDemandWithoutShiftingTheNoise) {
  GnssSensor reference(make_config(20.0, 0.1), 9);
  GnssSensor sensor(make_config(20.0, 0.1), 9);
  const Eigen::Vector3d position(0.0, 0.0, 5.0);
  for (int k = 0; k < 100; ++k) {
    const double t = k * kControllerDt;
    if (k == 20) sensor.stop();
    if (k == 60) sensor.start();
    const auto reference_fix = reference.poll(t, position);
    const auto fix = sensor.poll(t, position);
    if (k >= 20 && k < 60) {
      EXPECT_FALSE(fix.has_value()) << "t = " << t;
    } else {
      ASSERT_TRUE(fix.has_value()) << "t = " << t;
      EXPECT_EQ(fix->position, reference_fix->position) << "t = " << t;
    }
  }
}

TEST(GnssSensor, SetOffsetAddsAGlitchOnDemandOnTopOfTheScheduledOne) {
  GnssConfig config = make_config(20.0, 0.1);
  config.glitches = {GnssGlitch{1.0, 2.0, Eigen::Vector3d(0.0, 0.0, 4.0)}};
  GnssSensor reference(make_config(20.0, 0.1), 17);
  GnssSensor sensor(config, 17);
  const Eigen::Vector3d manual(1.5, 0.0, 0.0);
  const Eigen::Vector3d position(2.0, 2.0, 2.0);
  for (int k = 0; k < 60; ++k) {
    const double t = k * kControllerDt;
    if (k == 10) sensor.set_offset(manual);
    if (k == 50) sensor.set_offset(Eigen::Vector3d::Zero());
    Eigen::Vector3d expected = Eigen::Vector3d::Zero();
    if (k >= 10 && k < 50) expected += manual;
    if (k >= 20 && k < 40) expected += Eigen::Vector3d(0.0, 0.0, 4.0);
    const auto reference_fix = reference.poll(t, position);
    const auto fix = sensor.poll(t, position);
    ASSERT_TRUE(fix && reference_fix);
    EXPECT_LT((fix->position - reference_fix->position - expected).norm(), 1e-12) << "t = " << t;
  }
}

TEST(GnssSensor, RejectsANonPositiveRateOrSigmaAtSetup) {
  EXPECT_THROW(GnssSensor(make_config(0.0, 0.1), 1), std::invalid_argument);
  EXPECT_THROW(GnssSensor(make_config(20.0, -1.0), 1), std::invalid_argument);
  GnssConfig crossed = make_config(20.0, 0.1);
  crossed.outages = {{3.0, 2.0}};
  EXPECT_THROW(GnssSensor(crossed, 1), std::invalid_argument);
}

}  // namespace
}  // namespace sidestep
