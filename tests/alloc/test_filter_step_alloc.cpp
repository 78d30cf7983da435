// The estimator's step allocates nothing after setup: the EKF's predict and position update
// (accepted, rejected, gated), the queries the simulator makes every step (position_std,
// nees), and the simulated GNSS receiver's poll (fixes, dropped epochs, outages, glitches,
// stop/start, set_offset). Counted with the process-wide counting allocator
// (counting_allocator.hpp), which also sees Eigen's dynamic-size allocations.

#include "counting_allocator.hpp"  // the one translation unit of this executable that does

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <optional>
#include <vector>

#include "sidestep/estimation/ekf.hpp"
#include "sidestep/io/scenario.hpp"
#include "sidestep/model/discrete_model.hpp"
#include "sidestep/model/double_integrator.hpp"
#include "sidestep/model/thrust_attitude.hpp"
#include "sidestep/sim/gnss_sensor.hpp"

namespace sidestep {
namespace {

using alloc_testing::AllocationGuard;

constexpr double kDt = 0.05;         // s
constexpr int kMeasuredSteps = 200;  // 10 s at 20 Hz

void* volatile g_sink = nullptr;

TEST(AllocationCounterInThisBinary, CountsAVectorPushBackAndAnEigenTemporary) {
  std::vector<double> values;
  {
    AllocationGuard guard;
    values.push_back(1.0);
    g_sink = values.data();
    EXPECT_GE(guard.allocations(), 1u);
  }
  if (alloc_testing::kCountsMalloc) {
    const Eigen::MatrixXd a = Eigen::MatrixXd::Identity(8, 8);
    AllocationGuard guard;
    const Eigen::MatrixXd b = a * a.transpose();
    g_sink = const_cast<double*>(b.data());
    EXPECT_GE(guard.allocations(), 1u);
  }
}

GnssConfig gnss_config(double rate) {
  GnssConfig config;
  config.rate = rate;
  config.sigma = 0.1;
  return config;
}

struct FilterReport {
  int steps_that_allocated = 0;
  std::uint64_t allocations = 0;
  int first_allocating_step = -1;
  int fixes = 0;
  int accepted = 0;
  double final_position_error = 0.0;  // m
  double final_position_std = 0.0;    // m, largest axis
  double nees_sum = 0.0;
};

// Truth: `plant` under a slowly varying input around `u0`; the filter predicts with its own
// model each step and fuses the fix the receiver delivers. Measured per step: predict, the
// update when a fix came, position_std() and nees(), i.e. what the simulator calls.
template <class Model>
FilterReport run_filter(Ekf<Model>& ekf, const DiscreteModel<Model>& plant,
                        typename Model::State truth, const typename Model::Input& u0,
                        GnssSensor& gnss) {
  using Input = typename Model::Input;
  FilterReport report;
  ekf.reset(truth);
  for (int k = 1; k <= kMeasuredSteps; ++k) {
    const double t = k * kDt;
    Input u = u0;
    u(1) += 0.2 * std::sin(0.7 * t);
    u(2) += 0.2 * std::cos(0.5 * t);
    truth = plant.step(truth, u);
    const std::optional<GnssFix> fix = gnss.poll(t, truth.template head<3>());
    bool accepted = false;
    double nees = 0.0;
    std::uint64_t allocations = 0;
    {
      const AllocationGuard guard;
      ekf.predict(u);
      if (fix) accepted = ekf.update_position(*fix).accepted;
      const Eigen::Vector3d std_position = ekf.position_std();
      nees = ekf.nees(truth);
      g_sink = const_cast<double*>(std_position.data());
      allocations = guard.allocations();
    }
    if (allocations > 0) {
      ++report.steps_that_allocated;
      report.allocations += allocations;
      if (report.first_allocating_step < 0) report.first_allocating_step = k;
    }
    report.fixes += fix ? 1 : 0;
    report.accepted += accepted ? 1 : 0;
    report.nees_sum += nees;
  }
  report.final_position_error = (ekf.state().template head<3>() - truth.template head<3>()).norm();
  report.final_position_std = ekf.position_std().maxCoeff();
  std::printf("[ report   ] %d steps, %d allocated (%llu allocations, first at step %d); %d fixes, "
              "%d accepted; final error %.3g m, std %.3g m, mean NEES %.3g\n",
              kMeasuredSteps, report.steps_that_allocated,
              static_cast<unsigned long long>(report.allocations), report.first_allocating_step,
              report.fixes, report.accepted, report.final_position_error,
              report.final_position_std, report.nees_sum / kMeasuredSteps);
  return report;
}

void expect_real_filtering(const FilterReport& report, int expected_fixes) {
  EXPECT_EQ(report.fixes, expected_fixes);
  EXPECT_EQ(report.accepted, report.fixes);  // no gate: every valid fix is fused
  // The filter tracked the truth: well below the 0.5 m prior and near the 0.1 m fix noise.
  EXPECT_LT(report.final_position_error, 5.0 * report.final_position_std);
  EXPECT_LT(report.final_position_std, 0.1);
}

class ThrustAttitudeEkfStep : public testing::TestWithParam<Integrator> {};

TEST_P(ThrustAttitudeEkfStep, PredictAndUpdateAllocateNothingInAnyOf200Steps) {
  const DiscreteModel<ThrustAttitude> filter_model(ThrustAttitude{}, GetParam(), kDt);
  const DiscreteModel<ThrustAttitude> plant(ThrustAttitude{}, Integrator::Rk4, kDt);
  Ekf<ThrustAttitude> ekf(filter_model, EkfParams{});
  GnssSensor gnss(gnss_config(20.0), 1);
  ThrustAttitude::State x0;
  x0 << 0.0, -2.0, 1.0, 0.2, 0.2, 0.1, 1.0, 0.5;
  const FilterReport report = run_filter(ekf, plant, x0, ThrustAttitude{}.hover_input(), gnss);
  EXPECT_EQ(report.allocations, 0u) << "first at step " << report.first_allocating_step;
  expect_real_filtering(report, kMeasuredSteps);
}

INSTANTIATE_TEST_SUITE_P(BothIntegrators, ThrustAttitudeEkfStep,
                         testing::Values(Integrator::Euler, Integrator::Rk4),
                         [](const testing::TestParamInfo<Integrator>& info) {
                           return std::string(to_string(info.param));
                         });

TEST(DoubleIntegratorEkfStep, PredictAndUpdateAllocateNothingInAnyOf200StepsWith5HzFixes) {
  const DiscreteModel<DoubleIntegrator> model(DoubleIntegrator{}, Integrator::Exact, kDt);
  Ekf<DoubleIntegrator> ekf(model, EkfParams{});
  GnssSensor gnss(gnss_config(5.0), 2);  // a fix every 4th step: most steps only predict
  DoubleIntegrator::State x0;
  x0 << 6.0, 3.0, 5.0, 0.6, 0.7, 0.4;
  const FilterReport report =
      run_filter(ekf, model, x0, DoubleIntegrator::Input(0.1, -0.1, 0.0), gnss);
  EXPECT_EQ(report.allocations, 0u) << "first at step " << report.first_allocating_step;
  // Polls at t = 0.05 .. 10 s: the epoch t = 0 is served by the first poll, then 0.2 .. 10 s.
  expect_real_filtering(report, kMeasuredSteps / 4 + 1);
}

TEST(EkfUpdate, RejectedAndGatedFixesAllocateNothing) {
  const DiscreteModel<ThrustAttitude> model(ThrustAttitude{}, Integrator::Euler, kDt);
  EkfParams params;
  params.nis_gate = 11.34;  // chi-square 3 dof, 99 %
  Ekf<ThrustAttitude> ekf(model, params);
  const ThrustAttitude::State x0 = ThrustAttitude::State::Zero();
  ekf.reset(x0);
  const double nan = std::numeric_limits<double>::quiet_NaN();

  GnssFix invalid;
  invalid.valid = false;
  GnssFix not_finite;
  not_finite.position = Eigen::Vector3d(nan, 0.0, 0.0);
  GnssFix zero_sigma;
  zero_sigma.sigma = 0.0;
  GnssFix glitch;  // 30 m off: NIS ~ 30^2 / 0.26 m^2, far past the gate
  glitch.position = Eigen::Vector3d(30.0, 0.0, 0.0);
  GnssFix good;
  good.position = Eigen::Vector3d(0.05, -0.05, 0.02);

  struct Case {
    const char* name;
    const GnssFix& fix;
    bool accepted;
  };
  const Case cases[] = {{"invalid", invalid, false},
                        {"not finite", not_finite, false},
                        {"sigma 0", zero_sigma, false},
                        {"gated glitch", glitch, false},
                        {"good", good, true}};
  for (const Case& c : cases) {
    EkfUpdateResult result;
    std::uint64_t allocations = 0;
    {
      const AllocationGuard guard;
      ekf.predict(ThrustAttitude{}.hover_input());
      result = ekf.update_position(c.fix);
      allocations = guard.allocations();
    }
    EXPECT_EQ(allocations, 0u) << c.name;
    EXPECT_EQ(result.accepted, c.accepted) << c.name;
  }
}

TEST(GnssSensorPoll, AllocatesNothingThroughOutagesGlitchesAndTheTestHooks) {
  GnssConfig config = gnss_config(20.0);
  config.outages = {{2.0, 3.0}, {6.0, 6.5}};                         // s: 20 + 10 steps
  config.glitches = {{4.0, 5.0, Eigen::Vector3d(30.0, 0.0, 0.0)},  // s, m
                     {4.5, 7.0, Eigen::Vector3d(0.0, -5.0, 1.0)}};
  GnssSensor gnss(config, 3);
  const Eigen::Vector3d position(1.0, 2.0, 3.0);
  int steps_that_allocated = 0;
  int fixes = 0;
  int glitched = 0;
  for (int k = 0; k < kMeasuredSteps; ++k) {
    const double t = k * kDt;
    if (k == 150) gnss.stop();  // 10 steps with no fix on demand
    if (k == 160) gnss.start();
    if (k == 170) gnss.set_offset(Eigen::Vector3d(0.0, 0.0, 10.0));
    std::optional<GnssFix> fix;
    {
      const AllocationGuard guard;
      fix = gnss.poll(t, position);
      if (guard.allocations() > 0) ++steps_that_allocated;
    }
    if (fix) {
      ++fixes;
      if ((fix->position - position).norm() > 1.0) ++glitched;
    }
  }
  EXPECT_EQ(steps_that_allocated, 0);
  EXPECT_EQ(fixes, kMeasuredSteps - 20 - 10 - 10);  // the outages and the stop
  // [4, 5) and [4.5, 7) less the outage [6, 6.5): 50 steps; from step 170 on: 30 steps.
  EXPECT_EQ(glitched, 50 + 30);
}

TEST(GnssSensorPoll, AllocatesNothingWhenFasterOrSlowerThanTheController) {
  for (const double rate : {50.0, 5.0}) {
    GnssSensor gnss(gnss_config(rate), 4);
    int steps_that_allocated = 0;
    int fixes = 0;
    for (int k = 0; k < kMeasuredSteps; ++k) {
      std::optional<GnssFix> fix;
      {
        const AllocationGuard guard;
        fix = gnss.poll(k * kDt, Eigen::Vector3d::Zero());
        if (guard.allocations() > 0) ++steps_that_allocated;
      }
      fixes += fix ? 1 : 0;
    }
    EXPECT_EQ(steps_that_allocated, 0) << rate << " Hz";
    EXPECT_EQ(fixes, rate > 20.0 ? kMeasuredSteps : kMeasuredSteps / 4) << rate << " Hz";
  }
}

}  // namespace
}  // namespace sidestep
