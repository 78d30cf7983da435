// The EKF against GNSS faults and unknown wind, driven by the GNSS simulator in the style of
// PX4 EKF2's sensor-simulator tests (GIVEN / WHEN / THEN): glitches rejected by the NIS gate,
// outages, the bounded position reset after a rejection timeout, and the wind states.
//
// The truth is the simulator's (sim/truth.hpp): the model's equations integrated with RK4
// substeps plus the wind and a white acceleration N(0, q^2) held over each step, and a random
// walk on the attitude of the filter's own density. The filter predicts with the same
// equations (RK4 DiscreteModel), so the two differ only by the wind and the noise the filter
// assumes.

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <optional>
#include <random>
#include <string>

#include "sidestep/estimation/ekf.hpp"
#include "sidestep/io/scenario.hpp"
#include "sidestep/model/discrete_model.hpp"
#include "sidestep/model/double_integrator.hpp"
#include "sidestep/model/thrust_attitude.hpp"
#include "sidestep/sim/gnss_sensor.hpp"
#include "sidestep/sim/truth.hpp"

namespace sidestep {
namespace {

using TaState = ThrustAttitude::State;
using TaInput = ThrustAttitude::Input;

constexpr double kDt = 0.05;          // s, controller and filter sample time
constexpr int kTruthSubsteps = 10;    // RK4 substeps of the truth per kDt
constexpr double kNisGate = 16.27;    // chi-square 3 dof, 99.9 %
constexpr double kResetAfter = 5.0;   // s

// Upper quantile of chi-square with dof degrees of freedom at standard-normal score z
// (Wilson-Hilferty; relative error < 1e-3 for dof >= 60).
double chi_square_quantile(double z, double dof) {
  const double c = 2.0 / (9.0 * dof);
  return dof * std::pow(1.0 - c + z * std::sqrt(c), 3);
}

GnssConfig gnss_config(double rate = 20.0, double sigma = 0.1) {
  GnssConfig config;
  config.rate = rate;
  config.sigma = sigma;
  return config;
}

EkfParams gated_params(bool estimate_wind) {
  EkfParams params;  // q = 0.1 m/s^2, q_att = 0.01 rad/sqrt(s), P0 from 0.5 m, 0.5 m/s, 0.1 rad
  params.nis_gate = kNisGate;
  params.reset_after = kResetAfter;
  params.estimate_wind = estimate_wind;  // q_d = 0.01 m/s^2/sqrt(s), 0.5 m/s^2 initial std
  return params;
}

// A gently manoeuvring flight around hover: thrust, roll and pitch references vary slowly.
TaInput manoeuvre_input(double t) {
  return TaInput(kGravity + 0.3 * std::sin(0.7 * t), 0.15 * std::sin(0.5 * t),
                 0.15 * std::cos(0.3 * t));
}

// A ThrustAttitude drone in a constant wind, its filter fed by the simulated GNSS receiver.
// The filter starts from a draw of its own prior around the truth (x0 and, with the wind
// states, the wind), so its first covariance is honest; or, given initial_wind, from the
// true x0 and that wind estimate.
class SimulatedFlight {
 public:
  SimulatedFlight(const EkfParams& params, const GnssConfig& gnss, const Eigen::Vector3d& wind,
                  std::uint64_t seed,
                  const std::optional<Eigen::Vector3d>& initial_wind = std::nullopt)
      : params_(params),
        model_(ThrustAttitude{}, Integrator::Rk4, kDt),
        ekf_(model_, params),
        gnss_(gnss, seed),
        rng_(seed + 1000),
        wind_(wind) {
    truth_ << 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0;
    ekf_.reset(truth_);  // for P0
    if (initial_wind) {
      ekf_.reset_with_wind(truth_, *initial_wind, ekf_.filter_covariance());
      return;
    }
    Eigen::Matrix<double, Ekf<ThrustAttitude>::kNz, 1> n;
    for (int i = 0; i < n.size(); ++i) n(i) = normal_(rng_);
    const Eigen::Matrix<double, Ekf<ThrustAttitude>::kNz, 1> draw =
        ekf_.filter_covariance().llt().matrixL() * n;
    ekf_.reset_with_wind(truth_ + draw.head<8>(), wind + draw.tail<3>(), ekf_.filter_covariance());
  }

  // The first half of a controller step at t = k kDt: poll the receiver and fuse its fix.
  std::optional<EkfUpdateResult> update() {
    last_fix_ = gnss_.poll(time(), truth_.head<3>());
    if (!last_fix_) return std::nullopt;
    return ekf_.update_position(*last_fix_);
  }

  // The second half: advance the truth and the filter under u.
  void advance(const TaInput& u) {
    Eigen::Vector3d acceleration = wind_;  // m/s^2, held over the step
    for (int i = 0; i < 3; ++i) acceleration(i) += params_.process_noise * normal_(rng_);
    truth_ = integrate_truth(model_.model(), truth_, u, acceleration, kDt, kTruthSubsteps);
    for (int i = 6; i < 8; ++i)
      truth_(i) += params_.attitude_process_noise * std::sqrt(kDt) * normal_(rng_);
    ekf_.predict(u);
    ++step_;
  }

  std::optional<EkfUpdateResult> step(const TaInput& u) {
    const std::optional<EkfUpdateResult> result = update();
    advance(u);
    return result;
  }
  std::optional<EkfUpdateResult> hover() { return step(ThrustAttitude{}.hover_input()); }
  void hover(int steps) {
    for (int k = 0; k < steps; ++k) hover();
  }

  double time() const { return step_ * kDt; }  // s, of the next poll
  const Ekf<ThrustAttitude>& ekf() const { return ekf_; }
  GnssSensor& gnss() { return gnss_; }
  const TaState& truth() const { return truth_; }
  const Eigen::Vector3d& wind() const { return wind_; }
  const std::optional<GnssFix>& last_fix() const { return last_fix_; }
  Eigen::Vector3d position_error() const { return ekf_.state().head<3>() - truth_.head<3>(); }

 private:
  EkfParams params_;
  DiscreteModel<ThrustAttitude> model_;
  Ekf<ThrustAttitude> ekf_;
  GnssSensor gnss_;
  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};
  Eigen::Vector3d wind_;
  TaState truth_;
  std::optional<GnssFix> last_fix_;
  int step_ = 0;
};

class WithAndWithoutWindStates : public testing::TestWithParam<bool> {};

std::string wind_states_name(const testing::TestParamInfo<bool>& info) {
  return info.param ? "WindStates" : "NoWindStates";
}

TEST_P(WithAndWithoutWindStates, TwentyMetreGlitchForTwoSecondsIsRejectedFromItsFirstFix) {
  // GIVEN a filter converged on a hovering drone (10 s of 20 Hz fixes, sigma 0.1 m)
  SimulatedFlight drone(gated_params(GetParam()), gnss_config(), Eigen::Vector3d::Zero(), 7);
  drone.hover(200);
  ASSERT_LT(drone.ekf().position_std().maxCoeff(), 0.05);
  ASSERT_EQ(drone.ekf().rejected_in_a_row(), 0);

  // WHEN the GNSS jumps 20 m (horizontal, diagonal) for 2 s
  const Eigen::Vector3d offset(12.0, -16.0, 0.0);  // |offset| = 20 m
  drone.gnss().set_offset(offset);
  double largest_error = 0.0;
  for (int k = 0; k < 40; ++k) {
    const std::optional<EkfUpdateResult> result = drone.hover();
    // THEN every glitched fix is rejected, from the first, with an innovation of the offset
    // and a NIS two orders of magnitude past the gate or more (1e4, see ekf.hpp); no reset
    ASSERT_TRUE(result.has_value());
    EXPECT_FALSE(result->accepted) << "fix " << k;
    EXPECT_FALSE(result->reset) << "fix " << k;
    EXPECT_LT((result->innovation - offset).norm(), 1.0) << "fix " << k;
    EXPECT_GT(result->nis, 100.0 * kNisGate) << "fix " << k;
    EXPECT_EQ(drone.ekf().rejected_in_a_row(), k + 1);
    // AND the position estimate never strays by more than 1 m, nor beyond 3 sigma
    largest_error = std::max(largest_error, drone.position_error().norm());
    const Eigen::Vector3d std = drone.ekf().position_std();
    for (int i = 0; i < 3; ++i)
      EXPECT_LT(std::abs(drone.position_error()(i)), 3.0 * std(i)) << "fix " << k << " axis " << i;
  }
  EXPECT_LT(largest_error, 1.0);
  // The last accepted fix was step 199's; the filter has now predicted through step 239.
  EXPECT_NEAR(drone.ekf().time_since_accepted(), 41 * kDt, 1e-9);
  RecordProperty("largest_error_m", std::to_string(largest_error));

  // WHEN the glitch ends THEN the first clean fix is accepted, and so are (nearly) all after
  drone.gnss().set_offset(Eigen::Vector3d::Zero());
  const std::optional<EkfUpdateResult> first = drone.hover();
  ASSERT_TRUE(first.has_value());
  EXPECT_TRUE(first->accepted);
  EXPECT_EQ(drone.ekf().rejected_in_a_row(), 0);
  int accepted = 0;
  for (int k = 0; k < 40; ++k) accepted += drone.hover()->accepted ? 1 : 0;
  EXPECT_GE(accepted, 39);
  EXPECT_EQ(drone.ekf().reset_count(), 0);
  EXPECT_LT(drone.position_error().norm(), 0.2);
}

TEST_P(WithAndWithoutWindStates, ScheduledTwoSecondOutageGrowsTheStdAndTheFirstFixAfterIsFused) {
  // GIVEN the scenario's outage [10 s, 12 s) on a hovering drone
  GnssConfig gnss = gnss_config();
  gnss.outages = {{10.0, 12.0}};
  SimulatedFlight drone(gated_params(GetParam()), gnss, Eigen::Vector3d::Zero(), 11);
  drone.hover(200);
  const Eigen::Vector3d converged_std = drone.ekf().position_std();

  // WHEN it flies through the outage
  Eigen::Vector3d previous_std = converged_std;
  for (int k = 0; k < 40; ++k) {
    // THEN no fix arrives, the position std grows every step and the truth stays within
    // 3 sigma and 0.5 m of the estimate: the drone flies on a sound estimate
    EXPECT_FALSE(drone.hover().has_value()) << "step " << k;
    const Eigen::Vector3d std = drone.ekf().position_std();
    for (int i = 0; i < 3; ++i) {
      EXPECT_GT(std(i), previous_std(i)) << "step " << k << " axis " << i;
      EXPECT_LT(std::abs(drone.position_error()(i)), 3.0 * std(i)) << "step " << k;
    }
    EXPECT_LT(drone.position_error().norm(), 0.5) << "step " << k;
    previous_std = std;
  }
  EXPECT_GT(drone.ekf().position_std().minCoeff(), 2.0 * converged_std.maxCoeff());

  // WHEN fixes resume THEN the first is fused through the gate (no reset) and 2 s later the
  // std is back to its converged value
  const std::optional<EkfUpdateResult> first = drone.hover();
  ASSERT_TRUE(first.has_value());
  EXPECT_TRUE(first->accepted);
  EXPECT_FALSE(first->reset);
  drone.hover(40);
  EXPECT_LT((drone.ekf().position_std() - converged_std).cwiseAbs().maxCoeff(),
            0.05 * converged_std.maxCoeff());
  EXPECT_EQ(drone.ekf().reset_count(), 0);
}

INSTANTIATE_TEST_SUITE_P(Ekf, WithAndWithoutWindStates, testing::Bool(), wind_states_name);

TEST(EkfReset, AnOutageLongerThanResetAfterEndsWithAFusedFixNotAReset) {
  // GIVEN a converged filter with reset_after = 5 s
  SimulatedFlight drone(gated_params(true), gnss_config(), Eigen::Vector3d::Zero(), 13);
  drone.hover(200);

  // WHEN the GNSS is silent for 8 s
  drone.gnss().stop();
  drone.hover(160);
  EXPECT_GT(drone.ekf().time_since_accepted(), kResetAfter);

  // THEN the first fix after it agrees with the (honestly grown) covariance and is fused:
  // the timeout alone resets nothing
  drone.gnss().start();
  const std::optional<EkfUpdateResult> first = drone.hover();
  ASSERT_TRUE(first.has_value());
  EXPECT_TRUE(first->accepted);
  EXPECT_FALSE(first->reset);
  EXPECT_LT(first->nis, kNisGate);
  EXPECT_EQ(drone.ekf().reset_count(), 0);
}

TEST(EkfReset, FixesRejectedForLongerThanResetAfterCauseExactlyOneResetToTheGnss) {
  // GIVEN a converged filter on a hovering drone, gate 16.27, reset_after 5 s
  SimulatedFlight drone(gated_params(true), gnss_config(), Eigen::Vector3d::Zero(), 17);
  drone.hover(200);
  const double last_accepted = drone.ekf().last_accepted_time();
  EXPECT_NEAR(last_accepted, 199 * kDt, 1e-9);  // the fix of step 199, fused before predict

  // WHEN the GNSS jumps 20 m for good (a datum change the filter must follow)
  const Eigen::Vector3d offset(0.0, 20.0, 0.0);
  drone.gnss().set_offset(offset);
  // THEN the fixes of the first 5 s are rejected: 99 of them, 0.05 s apart
  for (int k = 1; k < 100; ++k) {
    const std::optional<EkfUpdateResult> result = drone.hover();
    ASSERT_TRUE(result.has_value());
    ASSERT_FALSE(result->accepted) << "fix " << k;
    ASSERT_FALSE(result->reset) << "fix " << k;
  }
  EXPECT_EQ(drone.ekf().rejected_in_a_row(), 99);
  EXPECT_LT(drone.position_error().norm(), 1.0);

  // AND the fix 5 s after the last accepted one resets the position exactly to it: P_pp = R,
  // the position decorrelated, the velocity kept but its std back to its initial 0.5 m/s
  const TaState before = drone.ekf().state();
  const std::optional<EkfUpdateResult> reset = drone.update();
  ASSERT_TRUE(reset.has_value());
  EXPECT_FALSE(reset->accepted);
  EXPECT_TRUE(reset->reset);
  EXPECT_GT(reset->nis, kNisGate);
  EXPECT_EQ(drone.ekf().reset_count(), 1);
  EXPECT_EQ(drone.ekf().rejected_in_a_row(), 0);
  EXPECT_NEAR(drone.ekf().last_accepted_time(), last_accepted + kResetAfter, 1e-9);
  EXPECT_EQ(drone.ekf().state().head<3>(), drone.last_fix()->position);
  EXPECT_EQ(drone.ekf().state().tail<5>(), before.tail<5>());
  EXPECT_NEAR(drone.position_error().y(), 20.0, 0.5);  // the estimate jumped with the GNSS
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(drone.ekf().position_std()(i), 0.1);
    EXPECT_GE(std::sqrt(drone.ekf().covariance()(i + 3, i + 3)), 0.5 - 1e-12);
    for (int j = 3; j < 11; ++j) EXPECT_EQ(drone.ekf().filter_covariance()(i, j), 0.0);
  }
  drone.advance(ThrustAttitude{}.hover_input());

  // WHEN the offset fixes keep coming THEN they are all fused: the filter follows the GNSS,
  // with no second reset, and settles on the shifted position within 3 sigma
  int accepted = 0;
  for (int k = 0; k < 100; ++k) accepted += drone.hover()->accepted ? 1 : 0;
  EXPECT_EQ(accepted, 100);
  EXPECT_EQ(drone.ekf().reset_count(), 1);
  const Eigen::Vector3d shifted_error = drone.position_error() - offset;
  for (int i = 0; i < 3; ++i)
    EXPECT_LT(std::abs(shifted_error(i)), 3.0 * drone.ekf().position_std()(i)) << "axis " << i;
}

TEST(EkfReset, PositionResetSetsTheCovarianceToTheFixAndKeepsItPositiveDefinite) {
  // GIVEN a filter whose state is far from the fixes and has had none accepted for 5 s
  const DiscreteModel<ThrustAttitude> model(ThrustAttitude{}, Integrator::Rk4, kDt);
  Ekf<ThrustAttitude> ekf(model, gated_params(true));
  ekf.reset(TaState::Zero());
  for (int k = 0; k < 100; ++k) ekf.predict(ThrustAttitude{}.hover_input());
  const TaState before = ekf.state();
  const Ekf<ThrustAttitude>::FilterMatrix p_before = ekf.filter_covariance();

  // WHEN a fix 50 m away comes
  GnssFix fix;
  fix.position = Eigen::Vector3d(50.0, -10.0, 3.0);
  fix.sigma = 0.2;
  const EkfUpdateResult result = ekf.update_position(fix);

  // THEN it resets: position = fix, P_pp = sigma^2 I, position rows and columns otherwise
  // zero, every other entry of P unchanged but the velocity and wind variances, which are
  // max(before, initial)
  ASSERT_TRUE(result.reset);
  EXPECT_EQ(ekf.state().head<3>(), fix.position);
  EXPECT_EQ(ekf.state().tail<5>(), before.tail<5>());
  const Ekf<ThrustAttitude>::FilterMatrix& p = ekf.filter_covariance();
  Ekf<ThrustAttitude>::FilterMatrix expected = p_before;
  expected.topRows<3>().setZero();
  expected.leftCols<3>().setZero();
  expected.diagonal().head<3>().setConstant(fix.sigma * fix.sigma);
  for (int i = 3; i < 6; ++i) expected(i, i) = std::max(p_before(i, i), 0.25);
  for (int i = 8; i < 11; ++i) expected(i, i) = std::max(p_before(i, i), 0.25);
  EXPECT_EQ(p, expected);
  const Eigen::LLT<Ekf<ThrustAttitude>::FilterMatrix> factor(p);
  EXPECT_EQ(factor.info(), Eigen::Success);
}

TEST(EkfWind, ConstantWindEstimateConvergesWithinThreeSigmaAndItsNeesIsChiSquareConsistent) {
  // GIVEN a drone manoeuvring for 60 s in a constant wind of 0.5 m/s^2 east the model lacks,
  // in 24 independent runs, each filter starting from a draw of its prior around the truth
  // (wind std 0.5 m/s^2) and holding the wind for a constant (q_d = 0), as the truth does
  constexpr int kRuns = 24;
  constexpr int kSteps = 1200;  // 60 s
  EkfParams params = gated_params(true);
  params.wind_process_noise = 0.0;
  const Eigen::Vector3d wind(0.5, 0.0, 0.0);
  double wind_nees_sum = 0.0, nees_sum = 0.0;
  double largest_std = 0.0;
  int outside_three_sigma = 0;
  for (int run = 0; run < kRuns; ++run) {
    SimulatedFlight drone(params, gnss_config(), wind, 300 + static_cast<std::uint64_t>(run));
    // WHEN the filter tracks it on 20 Hz fixes
    for (int k = 0; k < kSteps; ++k) drone.step(manoeuvre_input(k * kDt));
    // THEN at the end the wind estimate is within 3 sigma on (nearly) every axis, and sigma
    // is a tenth of the wind or less
    const Eigen::Vector3d error = drone.ekf().wind_estimate() - wind;
    const Eigen::Vector3d std = drone.ekf().wind_std();
    for (int i = 0; i < 3; ++i) outside_three_sigma += std::abs(error(i)) > 3.0 * std(i) ? 1 : 0;
    largest_std = std::max(largest_std, std.maxCoeff());
    wind_nees_sum += drone.ekf().wind_nees(wind);
    nees_sum += drone.ekf().nees(drone.truth(), wind);
  }
  // 72 axis-runs, each outside 3 sigma with probability 0.27 %: 0.19 expected, and 3 or more
  // with probability 0.1 %.
  EXPECT_LE(outside_three_sigma, 2);
  EXPECT_LT(largest_std, 0.05);
  // AND the NEES of the wind (3 dof) and of the full state [x, d] (11 dof), one sample per
  // independent run, lie in their two-sided 99 % chi-square intervals
  constexpr double kZ99 = 2.5758;
  const double wind_nees_mean = wind_nees_sum / kRuns;
  EXPECT_GT(wind_nees_mean, chi_square_quantile(-kZ99, 3.0 * kRuns) / kRuns);
  EXPECT_LT(wind_nees_mean, chi_square_quantile(kZ99, 3.0 * kRuns) / kRuns);
  const double nees_mean = nees_sum / kRuns;
  EXPECT_GT(nees_mean, chi_square_quantile(-kZ99, 11.0 * kRuns) / kRuns);
  EXPECT_LT(nees_mean, chi_square_quantile(kZ99, 11.0 * kRuns) / kRuns);
  RecordProperty("wind_nees_mean", std::to_string(wind_nees_mean));
  RecordProperty("nees_mean", std::to_string(nees_mean));
  RecordProperty("largest_wind_std", std::to_string(largest_std));
}

TEST(EkfWind, RandomWalkWindStatesTrackAConstantWindWithinThreeSigmaAndAreConservative) {
  // GIVEN the default wind random walk (q_d = 0.01 m/s^2/sqrt(s)) and a constant wind of
  // 0.5 m/s^2 (east 0.3, north -0.4), the filter starting from no wind (1 sigma off)
  const EkfParams params = gated_params(true);
  SimulatedFlight drone(params, gnss_config(), Eigen::Vector3d(0.3, -0.4, 0.0), 23,
                        Eigen::Vector3d::Zero());
  double wind_nees_sum = 0.0;
  int samples = 0;
  // WHEN it flies 60 s
  for (int k = 0; k < 1200; ++k) {
    drone.step(manoeuvre_input(k * kDt));
    if (k >= 400 && k % 20 == 0) {
      wind_nees_sum += drone.ekf().wind_nees(drone.wind());
      ++samples;
    }
  }
  // THEN the estimate is within 3 sigma of the wind on every axis and sigma has settled
  // where the random walk balances the fixes (a few 0.01 m/s^2), and the mean wind NEES is
  // at most its chi-square mean 3: the filter allows for wind changes that do not happen
  const Eigen::Vector3d error = drone.ekf().wind_estimate() - drone.wind();
  for (int i = 0; i < 3; ++i) EXPECT_LT(std::abs(error(i)), 3.0 * drone.ekf().wind_std()(i));
  EXPECT_LT(drone.ekf().wind_std().maxCoeff(), 0.05);
  EXPECT_GT(drone.ekf().wind_std().minCoeff(), 0.01);
  EXPECT_LT(wind_nees_sum / samples, 3.0);
  RecordProperty("wind_error", std::to_string(error.norm()));
}

// A PD position controller on the double integrator, u = kp (p* - p) - kd v - d_hat, on the
// filter's estimates; compensate_wind = false drops the -d_hat. Returns the mean true
// position (m) over the last 10 s of a 40 s hover at the origin.
Eigen::Vector3d mean_hover_position(bool compensate_wind, const Eigen::Vector3d& wind,
                                    std::uint64_t seed) {
  constexpr double kP = 1.0, kD = 1.5;  // 1/s^2, 1/s: natural frequency 1 rad/s, damping 0.75
  const DiscreteModel<DoubleIntegrator> model(DoubleIntegrator{}, Integrator::Exact, kDt);
  const EkfParams params = gated_params(true);
  Ekf<DoubleIntegrator> ekf(model, params);
  GnssSensor gnss(gnss_config(), seed);
  std::mt19937_64 rng(seed + 1000);
  std::normal_distribution<double> normal(0.0, 1.0);
  DoubleIntegrator::State truth;
  truth << 1.0, -1.0, 0.5, 0.0, 0.0, 0.0;
  ekf.reset(truth);
  Eigen::Vector3d position_sum = Eigen::Vector3d::Zero();
  int samples = 0;
  for (int k = 0; k < 800; ++k) {
    if (const std::optional<GnssFix> fix = gnss.poll(k * kDt, truth.head<3>()))
      ekf.update_position(*fix);
    const DoubleIntegrator::State& x = ekf.state();
    Eigen::Vector3d u = -kP * x.head<3>() - kD * x.tail<3>();
    if (compensate_wind) u -= ekf.wind_estimate();
    Eigen::Vector3d acceleration = wind;
    for (int i = 0; i < 3; ++i) acceleration(i) += params.process_noise * normal(rng);
    truth = integrate_truth(DoubleIntegrator{}, truth, DoubleIntegrator::Input(u), acceleration,
                            kDt, kTruthSubsteps);
    ekf.predict(DoubleIntegrator::Input(u));
    if (k >= 600) {
      position_sum += truth.head<3>();
      ++samples;
    }
  }
  return position_sum / samples;
}

TEST(EkfWind, FeedingTheWindEstimateToTheControllerRemovesTheSteadyOffsetItCauses) {
  // GIVEN a PD-controlled point mass (kp = 1 1/s^2) holding the origin in a constant
  // 0.5 m/s^2 wind, with the wind states estimated; 8 runs, so that the estimation noise
  // averages down (one run's offset carries the filter's ~0.03 m position and ~0.02 m/s^2
  // wind errors)
  constexpr int kRuns = 8;
  const Eigen::Vector3d wind(0.4, 0.0, -0.3);  // |wind| = 0.5 m/s^2
  Eigen::Vector3d uncompensated = Eigen::Vector3d::Zero(), compensated = Eigen::Vector3d::Zero();
  for (int run = 0; run < kRuns; ++run) {
    const std::uint64_t seed = 41 + 2 * static_cast<std::uint64_t>(run);
    uncompensated += mean_hover_position(false, wind, seed) / kRuns;
    compensated += mean_hover_position(true, wind, seed) / kRuns;
  }
  // WHEN the controller ignores the wind estimate THEN the drone hangs off its target by the
  // analytic steady state wind / kp = (0.4, 0, -0.3) m
  EXPECT_LT((uncompensated - wind / 1.0).norm(), 0.05);
  // WHEN it subtracts the estimate from its command THEN it settles on the target, a tenth
  // of that offset or closer
  EXPECT_LT(compensated.norm(), 0.05);
  RecordProperty("uncompensated_offset_m", std::to_string(uncompensated.norm()));
  RecordProperty("compensated_offset_m", std::to_string(compensated.norm()));
}

}  // namespace
}  // namespace sidestep
