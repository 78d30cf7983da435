// The extended Kalman filter: one step against hand-computed numbers, the Joseph form
// against the standard form, the predict's Jacobian against finite differences (with and
// without the wind states), statistical consistency (NEES, NIS) on the system the filter
// assumes, and GIVEN/WHEN/THEN behaviour with the simulated GNSS receiver (outage, glitch).
// GNSS faults, resets and wind in a simulated flight: test_ekf_gnss.cpp.

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <optional>
#include <limits>
#include <random>
#include <stdexcept>

#include "sidestep/estimation/ekf.hpp"
#include "sidestep/model/discrete_model.hpp"
#include "sidestep/model/double_integrator.hpp"
#include "sidestep/model/thrust_attitude.hpp"
#include "sidestep/sim/gnss_sensor.hpp"
#include "sidestep/solver/linalg.hpp"  // min_symmetric_eigenvalue

namespace sidestep {
namespace {

using TaState = ThrustAttitude::State;
using TaInput = ThrustAttitude::Input;
using TaMatrix = ThrustAttitude::StateMatrix;

constexpr double kDt = 0.05;  // s, controller sample time

GnssFix fix_at(const Eigen::Vector3d& position, double sigma) {
  GnssFix fix;
  fix.position = position;
  fix.sigma = sigma;
  return fix;
}

// A symmetric positive definite matrix with off-diagonal couplings everywhere.
template <int N>
Eigen::Matrix<double, N, N> coupled_covariance(std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uniform(-0.5, 0.5);
  Eigen::Matrix<double, N, N> l;
  for (int i = 0; i < N; ++i)
    for (int j = 0; j < N; ++j) l(i, j) = uniform(rng);
  return l * l.transpose() + 0.05 * Eigen::Matrix<double, N, N>::Identity();
}

// Qd written out from its definition: q^2 G G' with G = [ts^2/2 I; ts I; 0] (8 x 3), plus
// q_att^2 ts on the attitude states.
TaMatrix reference_process_covariance(double ts, double q, double q_att) {
  Eigen::Matrix<double, 8, 3> g = Eigen::Matrix<double, 8, 3>::Zero();
  g.topRows<3>() = 0.5 * ts * ts * Eigen::Matrix3d::Identity();
  g.middleRows<3>(3) = ts * Eigen::Matrix3d::Identity();
  TaMatrix qd = q * q * g * g.transpose();
  qd(6, 6) += q_att * q_att * ts;
  qd(7, 7) += q_att * q_att * ts;
  return qd;
}

// Upper quantile of chi-square with dof degrees of freedom at standard-normal score z
// (Wilson-Hilferty; relative error < 1e-3 for dof > 100).
double chi_square_quantile(double z, double dof) {
  const double c = 2.0 / (9.0 * dof);
  return dof * std::pow(1.0 - c + z * std::sqrt(c), 3);
}

// The true system exactly as the filter assumes it: the same discrete model, plus a white
// acceleration N(0, q^2 I3) held over one step (through G) and a random walk q_att^2 ts on
// each attitude state.
class AssumedTruth {
 public:
  AssumedTruth(const DiscreteModel<ThrustAttitude>& model, const EkfParams& params,
               std::uint64_t seed)
      : model_(model), params_(params), rng_(seed) {}

  TaState step(const TaState& x, const TaInput& u) {
    const double ts = model_.sample_time();
    TaState next = model_.step(x, u);
    for (int i = 0; i < 3; ++i) {
      const double acceleration = params_.process_noise * normal_(rng_);  // m/s^2
      next(i) += 0.5 * ts * ts * acceleration;
      next(3 + i) += ts * acceleration;
    }
    for (int i = 6; i < 8; ++i) next(i) += params_.attitude_process_noise * std::sqrt(ts) * normal_(rng_);
    return next;
  }

  // A draw from N(mean, covariance).
  TaState sample(const TaState& mean, const TaMatrix& covariance) {
    const TaMatrix l = covariance.llt().matrixL();
    TaState n;
    for (int i = 0; i < 8; ++i) n(i) = normal_(rng_);
    return mean + l * n;
  }

 private:
  DiscreteModel<ThrustAttitude> model_;
  EkfParams params_;
  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};
};

// A gently manoeuvring flight around hover: thrust, roll and pitch references vary slowly.
TaInput manoeuvre_input(double t) {
  return TaInput(kGravity + 0.3 * std::sin(0.7 * t), 0.15 * std::sin(0.5 * t),
                 0.15 * std::cos(0.3 * t));
}

GnssConfig gnss_config(double rate, double sigma) {
  GnssConfig config;
  config.rate = rate;
  config.sigma = sigma;
  return config;
}

TEST(Ekf, PredictAndUpdateMatchAHandComputedDoubleIntegratorStep) {
  // Euler, ts = 0.1; q = 0.5 m/s^2; P0 = diag(1, 1, 1, 4, 4, 4).
  const DiscreteModel<DoubleIntegrator> model(DoubleIntegrator{}, Integrator::Euler, 0.1);
  EkfParams params;
  params.process_noise = 0.5;
  params.initial_std_position = 1.0;
  params.initial_std_velocity = 2.0;
  Ekf<DoubleIntegrator> ekf(model, params);
  DoubleIntegrator::State x0;
  x0 << 1.0, 2.0, 3.0, 0.5, -1.0, 2.0;
  ekf.reset(x0);
  ekf.predict(DoubleIntegrator::Input(1.0, 0.0, -1.0));

  // Per axis, A = [1 0.1; 0 1], so A P0 A' = [1 + 0.01 * 4, 0.4; 0.4, 4] and
  // Qd = 0.25 [0.1^4 / 4, 0.1^3 / 2; 0.1^3 / 2, 0.1^2] = [6.25e-6, 1.25e-4; 1.25e-4, 2.5e-3].
  const double ppp = 1.04000625, ppv = 0.400125, pvv = 4.0025;
  DoubleIntegrator::State x_expected;
  x_expected << 1.05, 1.9, 3.2, 0.6, -1.0, 1.9;
  EXPECT_LT((ekf.state() - x_expected).cwiseAbs().maxCoeff(), 1e-12);
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(ekf.covariance()(i, i), ppp, 1e-12);
    EXPECT_NEAR(ekf.covariance()(i, i + 3), ppv, 1e-12);
    EXPECT_NEAR(ekf.covariance()(i + 3, i), ppv, 1e-12);
    EXPECT_NEAR(ekf.covariance()(i + 3, i + 3), pvv, 1e-12);
  }
  // The axes stay uncoupled.
  EXPECT_EQ(ekf.covariance()(0, 1), 0.0);
  EXPECT_EQ(ekf.covariance()(0, 4), 0.0);
  EXPECT_NEAR(ekf.time(), 0.1, 1e-15);

  // Update with sigma = 0.5 (R = 0.25): per axis the scalar Kalman update
  // S = ppp + R, K = [ppp; ppv] / S, P+ = P - K S K'.
  GnssFix fix;
  fix.time = 0.1;
  fix.position = Eigen::Vector3d(1.2, 1.8, 3.0);
  fix.sigma = 0.5;
  const EkfUpdateResult result = ekf.update_position(fix);
  ASSERT_TRUE(result.accepted);
  const double s = ppp + 0.25;
  const double k_p = ppp / s, k_v = ppv / s;
  const Eigen::Vector3d innovation(1.2 - 1.05, 1.8 - 1.9, 3.0 - 3.2);
  EXPECT_LT((result.innovation - innovation).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_NEAR(result.nis, innovation.squaredNorm() / s, 1e-12);
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(ekf.state()(i), x_expected(i) + k_p * innovation(i), 1e-12);
    EXPECT_NEAR(ekf.state()(i + 3), x_expected(i + 3) + k_v * innovation(i), 1e-12);
    EXPECT_NEAR(ekf.covariance()(i, i), ppp - ppp * ppp / s, 1e-12);
    EXPECT_NEAR(ekf.covariance()(i, i + 3), ppv - ppp * ppv / s, 1e-12);
    EXPECT_NEAR(ekf.covariance()(i + 3, i + 3), pvv - ppv * ppv / s, 1e-12);
    EXPECT_NEAR(ekf.position_std()(i), std::sqrt(ppp - ppp * ppp / s), 1e-12);
  }
}

TEST(Ekf, JosephUpdateEqualsTheStandardFormForTheOptimalGain) {
  const DiscreteModel<ThrustAttitude> model(ThrustAttitude{}, Integrator::Euler, kDt);
  Ekf<ThrustAttitude> ekf(model, EkfParams{});
  const TaMatrix p = coupled_covariance<8>(3);
  TaState x;
  x << 1.0, -2.0, 3.0, 0.5, -0.3, 0.2, 0.3, -0.2;
  ekf.reset(x, p);
  GnssFix fix = fix_at(Eigen::Vector3d(1.3, -2.4, 2.9), 0.2);
  ASSERT_TRUE(ekf.update_position(fix).accepted);

  // Reference: K = P H' (H P H' + R)^-1 with an explicit inverse, P+ = (I - K H) P.
  Eigen::Matrix<double, 3, 8> h = Eigen::Matrix<double, 3, 8>::Zero();
  h.leftCols<3>().setIdentity();
  const Eigen::Matrix3d s = h * p * h.transpose() + 0.04 * Eigen::Matrix3d::Identity();
  const Eigen::Matrix<double, 8, 3> k = p * h.transpose() * s.inverse();
  const TaMatrix p_standard = (TaMatrix::Identity() - k * h) * p;
  const TaState x_standard = x + k * (fix.position - h * x);

  EXPECT_LT((ekf.covariance() - p_standard).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((ekf.state() - x_standard).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_EQ((ekf.covariance() - ekf.covariance().transpose()).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_GT(min_symmetric_eigenvalue(ekf.covariance()), 0.0);
}

TEST(Ekf, CovarianceStaysSymmetricPositiveDefiniteUnderVeryPreciseFixes) {
  // Fixes 1e4 times more precise than the prior: the regime where (I - K H) P loses
  // definiteness in floating point and the Joseph form does not.
  const DiscreteModel<ThrustAttitude> model(ThrustAttitude{}, Integrator::Rk4, kDt);
  EkfParams params;
  params.initial_std_position = 10.0;
  params.initial_std_velocity = 10.0;
  params.initial_std_attitude = 0.5;
  Ekf<ThrustAttitude> ekf(model, params);
  ekf.reset(TaState::Zero());
  GnssFix fix;
  fix.sigma = 1e-3;
  for (int k = 0; k < 200; ++k) {
    fix.position = Eigen::Vector3d(0.01 * k, 0.0, 0.0);
    ASSERT_TRUE(ekf.update_position(fix).accepted);
    const TaMatrix& p = ekf.covariance();
    ASSERT_EQ((p - p.transpose()).cwiseAbs().maxCoeff(), 0.0) << "step " << k;
    ASSERT_GT(min_symmetric_eigenvalue(p), 0.0) << "step " << k;
    ASSERT_LT(ekf.position_std().maxCoeff(), 1e-3) << "step " << k;
    ekf.predict(manoeuvre_input(k * kDt));
  }
}

void expect_predict_matches_finite_differences(Integrator integrator) {
  const DiscreteModel<ThrustAttitude> model(ThrustAttitude{}, integrator, kDt);
  EkfParams params;
  params.process_noise = 0.3;
  params.attitude_process_noise = 0.02;
  Ekf<ThrustAttitude> ekf(model, params);
  TaState x;
  x << 1.0, -2.0, 3.0, 0.5, -0.3, 0.2, 0.3, -0.2;
  const TaInput u(11.0, 0.2, -0.1);
  const TaMatrix p0 = coupled_covariance<8>(11);
  ekf.reset(x, p0);
  ekf.predict(u);

  // Central differences of x -> f_d(x, u), column by column.
  TaMatrix a_fd;
  constexpr double kStep = 1e-6;
  for (int j = 0; j < 8; ++j) {
    TaState plus = x, minus = x;
    plus(j) += kStep;
    minus(j) -= kStep;
    a_fd.col(j) = (model.step(plus, u) - model.step(minus, u)) / (2.0 * kStep);
  }
  const TaMatrix p_expected =
      a_fd * p0 * a_fd.transpose() + reference_process_covariance(kDt, 0.3, 0.02);
  EXPECT_LT((ekf.covariance() - p_expected).cwiseAbs().maxCoeff(), 1e-8 * p_expected.norm());
  EXPECT_EQ(ekf.state(), model.step(x, u));
  EXPECT_LT((ekf.process_covariance() - reference_process_covariance(kDt, 0.3, 0.02))
                .cwiseAbs()
                .maxCoeff(),
            1e-18);
}

TEST(Ekf, PredictUsesTheFiniteDifferenceJacobianOfTheEulerModel) {
  expect_predict_matches_finite_differences(Integrator::Euler);
}

TEST(Ekf, PredictUsesTheFiniteDifferenceJacobianOfTheRk4Model) {
  expect_predict_matches_finite_differences(Integrator::Rk4);
}

using WindEkf = Ekf<ThrustAttitude>;
using FilterMatrix = WindEkf::FilterMatrix;                 // 11 x 11
using FilterState = Eigen::Matrix<double, WindEkf::kNz, 1>;  // [x (8), d (3)]

EkfParams wind_params() {
  EkfParams params;
  params.process_noise = 0.3;
  params.attitude_process_noise = 0.02;
  params.estimate_wind = true;
  params.wind_process_noise = 0.05;
  params.initial_std_wind = 0.4;
  return params;
}

TEST(Ekf, PredictWithWindStatesUsesTheFiniteDifferenceJacobianOfTheAugmentedMap) {
  // The augmented map (x, d) -> (f_d(x, u) + G d, d), G = [ts^2/2 I; ts I; 0], differentiated
  // by central differences; Q = blkdiag(Qd, q_d^2 ts I3).
  const DiscreteModel<ThrustAttitude> model(ThrustAttitude{}, Integrator::Rk4, kDt);
  const EkfParams params = wind_params();
  WindEkf ekf(model, params);
  TaState x;
  x << 1.0, -2.0, 3.0, 0.5, -0.3, 0.2, 0.3, -0.2;
  const Eigen::Vector3d wind(0.4, -0.2, 0.1);
  const TaInput u(11.0, 0.2, -0.1);
  const FilterMatrix p0 = coupled_covariance<11>(13);
  ekf.reset_with_wind(x, wind, p0);
  ekf.predict(u);

  Eigen::Matrix<double, 8, 3> g = Eigen::Matrix<double, 8, 3>::Zero();
  g.topRows<3>() = 0.5 * kDt * kDt * Eigen::Matrix3d::Identity();
  g.middleRows<3>(3) = kDt * Eigen::Matrix3d::Identity();
  const auto augmented_step = [&](const FilterState& z) {
    FilterState next;
    next << model.step(z.head<8>(), u) + g * z.tail<3>(), z.tail<3>();
    return next;
  };
  FilterState z;
  z << x, wind;
  FilterMatrix f_fd;
  constexpr double kStep = 1e-6;
  for (int j = 0; j < 11; ++j) {
    FilterState plus = z, minus = z;
    plus(j) += kStep;
    minus(j) -= kStep;
    f_fd.col(j) = (augmented_step(plus) - augmented_step(minus)) / (2.0 * kStep);
  }
  FilterMatrix q = FilterMatrix::Zero();
  q.topLeftCorner<8, 8>() = reference_process_covariance(kDt, 0.3, 0.02);
  q.bottomRightCorner<3, 3>() = 0.05 * 0.05 * kDt * Eigen::Matrix3d::Identity();
  const FilterMatrix p_expected = f_fd * p0 * f_fd.transpose() + q;
  EXPECT_LT((ekf.filter_covariance() - p_expected).cwiseAbs().maxCoeff(),
            1e-8 * p_expected.norm());
  const FilterState z_expected = augmented_step(z);
  EXPECT_LT((ekf.state() - z_expected.head<8>()).cwiseAbs().maxCoeff(), 1e-14);
  EXPECT_EQ(ekf.wind_estimate(), wind);
  EXPECT_EQ(ekf.covariance(), (ekf.filter_covariance().topLeftCorner<8, 8>()));
  EXPECT_EQ(ekf.wind_covariance(), (ekf.filter_covariance().bottomRightCorner<3, 3>()));
}

TEST(Ekf, JosephUpdateWithWindStatesEqualsTheStandardFormAndMovesTheWindThroughItsCorrelation) {
  const DiscreteModel<ThrustAttitude> model(ThrustAttitude{}, Integrator::Rk4, kDt);
  WindEkf ekf(model, wind_params());
  const FilterMatrix p = coupled_covariance<11>(5);
  TaState x;
  x << 1.0, -2.0, 3.0, 0.5, -0.3, 0.2, 0.3, -0.2;
  const Eigen::Vector3d wind(0.1, 0.2, -0.3);
  ekf.reset_with_wind(x, wind, p);
  GnssFix fix = fix_at(Eigen::Vector3d(1.3, -2.4, 2.9), 0.2);
  ASSERT_TRUE(ekf.update_position(fix).accepted);

  // Reference: K = P H' (H P H' + R)^-1 with an explicit inverse, P+ = (I - K H) P, on [x, d].
  Eigen::Matrix<double, 3, 11> h = Eigen::Matrix<double, 3, 11>::Zero();
  h.leftCols<3>().setIdentity();
  const Eigen::Matrix3d s = h * p * h.transpose() + 0.04 * Eigen::Matrix3d::Identity();
  const Eigen::Matrix<double, 11, 3> k = p * h.transpose() * s.inverse();
  FilterState z;
  z << x, wind;
  const FilterState z_standard = z + k * (fix.position - h * z);
  const FilterMatrix p_standard = (FilterMatrix::Identity() - k * h) * p;
  EXPECT_LT((ekf.filter_covariance() - p_standard).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((ekf.state() - z_standard.head<8>()).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((ekf.wind_estimate() - z_standard.tail<3>()).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_GT((ekf.wind_estimate() - wind).norm(), 1e-3);  // the fix did move the wind
}

TEST(Ekf, WithoutWindStatesTheWindStaysExactlyZeroAndUncorrelated) {
  // GIVEN a filter without wind states, reset with a wind and a full coupled covariance
  const DiscreteModel<ThrustAttitude> model(ThrustAttitude{}, Integrator::Rk4, kDt);
  EkfParams params = wind_params();
  params.estimate_wind = false;
  WindEkf ekf(model, params);
  TaState x = TaState::Zero();
  x(2) = 2.0;
  ekf.reset_with_wind(x, Eigen::Vector3d(1.0, 1.0, 1.0), coupled_covariance<11>(9));
  // WHEN it predicts and fuses fixes for 5 s
  GnssFix fix;
  for (int k = 0; k < 100; ++k) {
    fix.position = Eigen::Vector3d(0.01 * k, 0.0, 2.0);
    ASSERT_TRUE(ekf.update_position(fix).accepted);
    ekf.predict(manoeuvre_input(k * kDt));
  }
  // THEN the wind, its covariance and its correlations are exactly zero, and the full NEES
  // is the nx-state NEES
  EXPECT_EQ(ekf.wind_estimate(), Eigen::Vector3d::Zero());
  EXPECT_EQ(ekf.filter_covariance().bottomRows<3>(), (Eigen::Matrix<double, 3, 11>::Zero()));
  EXPECT_EQ(ekf.filter_covariance().rightCols<3>(), (Eigen::Matrix<double, 11, 3>::Zero()));
  EXPECT_EQ(ekf.nees(x, Eigen::Vector3d(0.5, 0.0, 0.0)), ekf.nees(x));
  EXPECT_TRUE(std::isnan(ekf.wind_nees(Eigen::Vector3d::Zero())));
}

TEST(Ekf, NeesAndNisAreChiSquareConsistentOnTheAssumedSystem) {
  // GIVEN the truth is the filter's own model with its own noise, GNSS 20 Hz, sigma 0.1 m
  constexpr int kSeeds = 8;
  constexpr int kSteps = 2000;   // 100 s per run
  constexpr int kStride = 20;    // 1 s between samples, several filter time constants
  const DiscreteModel<ThrustAttitude> model(ThrustAttitude{}, Integrator::Euler, kDt);
  EkfParams params;  // q = 0.1 m/s^2, q_att = 0.01 rad/sqrt(s), P0 from 0.5 m, 0.5 m/s, 0.1 rad
  double nees_sum = 0.0, nis_sum = 0.0;
  int nees_count = 0, nis_count = 0;
  for (int seed = 1; seed <= kSeeds; ++seed) {
    Ekf<ThrustAttitude> ekf(model, params);
    TaState estimate0 = TaState::Zero();
    estimate0(2) = 10.0;
    ekf.reset(estimate0);
    AssumedTruth truth_model(model, params, 100 + static_cast<std::uint64_t>(seed));
    GnssSensor gnss(gnss_config(20.0, 0.1), 200 + static_cast<std::uint64_t>(seed));
    TaState truth = truth_model.sample(estimate0, ekf.covariance());

    // WHEN it flies a gentle manoeuvre for 100 s
    for (int k = 0; k < kSteps; ++k) {
      const double t = k * kDt;
      const std::optional<GnssFix> fix = gnss.poll(t, truth.head<3>());
      ASSERT_TRUE(fix.has_value());
      const EkfUpdateResult result = ekf.update_position(*fix);
      ASSERT_TRUE(result.accepted);
      if (k % kStride == kStride - 1) {
        nees_sum += ekf.nees(truth);
        nis_sum += result.nis;
        ++nees_count;
        ++nis_count;
      }
      const TaInput u = manoeuvre_input(t);
      truth = truth_model.step(truth, u);
      ekf.predict(u);
    }
  }
  // THEN the mean NEES and NIS lie in their two-sided 99 % chi-square intervals around
  // nx = 8 and 3.
  constexpr double kZ99 = 2.5758;  // two-sided 99 %
  const double nees_mean = nees_sum / nees_count;
  const double nees_dof = 8.0 * nees_count;
  EXPECT_GT(nees_mean, chi_square_quantile(-kZ99, nees_dof) / nees_count);
  EXPECT_LT(nees_mean, chi_square_quantile(kZ99, nees_dof) / nees_count);
  const double nis_mean = nis_sum / nis_count;
  const double nis_dof = 3.0 * nis_count;
  EXPECT_GT(nis_mean, chi_square_quantile(-kZ99, nis_dof) / nis_count);
  EXPECT_LT(nis_mean, chi_square_quantile(kZ99, nis_dof) / nis_count);
  RecordProperty("nees_mean", std::to_string(nees_mean));
  RecordProperty("nis_mean", std::to_string(nis_mean));
}

TEST(Ekf, PositionErrorIsWellBelowTheRawGnssErrorOnASteadyFlight) {
  // GIVEN a drone in steady forward flight at 1 m/s (pitch trimmed against drag) under the
  // assumed noise, GNSS 20 Hz, sigma 0.1 m
  const DiscreteModel<ThrustAttitude> model(ThrustAttitude{}, Integrator::Euler, kDt);
  const EkfParams params;
  const double pitch = std::atan(0.1 / kGravity);  // sin(theta) T = drag_x vx, cos(theta) T = g
  const TaInput trim(std::hypot(kGravity, 0.1), 0.0, pitch);
  TaState truth = TaState::Zero();
  truth(3) = 1.0;
  truth(2) = 5.0;
  truth(7) = pitch;
  Ekf<ThrustAttitude> ekf(model, params);
  AssumedTruth truth_model(model, params, 31);
  GnssSensor gnss(gnss_config(20.0, 0.1), 32);
  ekf.reset(truth_model.sample(truth, ekf.covariance()));

  // WHEN it flies for 60 s (errors counted after the first 5 s)
  double estimate_sq = 0.0, gnss_sq = 0.0;
  int count = 0;
  for (int k = 0; k < 1200; ++k) {
    const std::optional<GnssFix> fix = gnss.poll(k * kDt, truth.head<3>());
    ASSERT_TRUE(fix.has_value());
    ekf.update_position(*fix);
    if (k >= 100) {
      estimate_sq += (ekf.state().head<3>() - truth.head<3>()).squaredNorm();
      gnss_sq += (fix->position - truth.head<3>()).squaredNorm();
      ++count;
    }
    truth = truth_model.step(truth, trim);
    ekf.predict(trim);
  }
  // THEN the raw fixes are as noisy as configured and the estimate at most half as noisy
  const double estimate_rmse = std::sqrt(estimate_sq / count);
  const double gnss_rmse = std::sqrt(gnss_sq / count);
  EXPECT_NEAR(gnss_rmse, 0.1 * std::sqrt(3.0), 0.01);
  EXPECT_LT(estimate_rmse, 0.5 * gnss_rmse);
  RecordProperty("estimate_rmse", std::to_string(estimate_rmse));
  RecordProperty("gnss_rmse", std::to_string(gnss_rmse));
}

// A hovering drone under the assumed noise, the filter fed by the GNSS simulator.
class HoveringDrone {
 public:
  explicit HoveringDrone(const EkfParams& params = EkfParams{})
      : model_(ThrustAttitude{}, Integrator::Euler, kDt),
        ekf_(model_, params),
        truth_model_(model_, params, 77),
        gnss_(gnss_config(20.0, 0.1), 78) {
    truth_ << 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0;
    ekf_.reset(truth_model_.sample(truth_, ekf_.covariance()));
  }

  // One controller step: poll, fuse, advance truth and filter. Returns the update, if a fix came.
  std::optional<EkfUpdateResult> step() {
    std::optional<EkfUpdateResult> result;
    if (const std::optional<GnssFix> fix = gnss_.poll(step_ * kDt, truth_.head<3>()))
      result = ekf_.update_position(*fix);
    const TaInput hover = ThrustAttitude{}.hover_input();
    truth_ = truth_model_.step(truth_, hover);
    ekf_.predict(hover);
    ++step_;
    return result;
  }

  void run(int steps) {
    for (int k = 0; k < steps; ++k) step();
  }

  const Ekf<ThrustAttitude>& ekf() const { return ekf_; }
  GnssSensor& gnss() { return gnss_; }
  Eigen::Vector3d position_error() const { return ekf_.state().head<3>() - truth_.head<3>(); }

 private:
  DiscreteModel<ThrustAttitude> model_;
  Ekf<ThrustAttitude> ekf_;
  AssumedTruth truth_model_;
  GnssSensor gnss_;
  TaState truth_;
  int step_ = 0;
};

TEST(Ekf, PositionStdGrowsDuringAGnssOutageAndShrinksBackWhenFixesResume) {
  // GIVEN a filter converged on a hovering drone
  HoveringDrone drone;
  drone.run(200);  // 10 s
  const Eigen::Vector3d converged_std = drone.ekf().position_std();
  ASSERT_LT(converged_std.maxCoeff(), 0.1);

  // WHEN the GNSS stops for 2 s
  drone.gnss().stop();
  Eigen::Vector3d previous_std = converged_std;
  for (int k = 0; k < 40; ++k) {
    EXPECT_FALSE(drone.step().has_value());
    // THEN the position std grows at every step and the truth stays inside 3 sigma
    const Eigen::Vector3d std = drone.ekf().position_std();
    for (int i = 0; i < 3; ++i) {
      EXPECT_GT(std(i), previous_std(i)) << "step " << k << " axis " << i;
      EXPECT_LT(std::abs(drone.position_error()(i)), 3.0 * std(i)) << "step " << k << " axis " << i;
    }
    previous_std = std;
  }
  const Eigen::Vector3d outage_std = drone.ekf().position_std();
  EXPECT_GT(outage_std.minCoeff(), 2.0 * converged_std.maxCoeff());

  // WHEN fixes resume THEN the first fix shrinks the std and within 2 s it is back to the
  // converged value
  drone.gnss().start();
  const std::optional<EkfUpdateResult> first = drone.step();
  ASSERT_TRUE(first.has_value());
  EXPECT_TRUE(first->accepted);
  for (int i = 0; i < 3; ++i) {
    EXPECT_LT(drone.ekf().position_std()(i), outage_std(i)) << "axis " << i;
  }
  drone.run(39);
  EXPECT_LT((drone.ekf().position_std() - converged_std).cwiseAbs().maxCoeff(),
            0.02 * converged_std.maxCoeff());
}

TEST(Ekf, NisGateRejectsAGlitchAndAcceptsFixesAgainAfterIt) {
  // GIVEN a converged filter that gates at the 99.9 % NIS quantile
  EkfParams params;
  params.nis_gate = 16.27;
  HoveringDrone drone(params);
  drone.run(200);

  // WHEN the GNSS jumps 30 m east for 1 s
  drone.gnss().set_offset(Eigen::Vector3d(30.0, 0.0, 0.0));
  for (int k = 0; k < 20; ++k) {
    const std::optional<EkfUpdateResult> result = drone.step();
    // THEN every glitched fix is rejected, with its innovation reported, and the estimate
    // stays within 3 sigma of the truth
    ASSERT_TRUE(result.has_value());
    EXPECT_FALSE(result->accepted) << "step " << k;
    EXPECT_GT(result->innovation.x(), 29.0);
    EXPECT_GT(result->nis, params.nis_gate);
    const Eigen::Vector3d std = drone.ekf().position_std();
    for (int i = 0; i < 3; ++i) EXPECT_LT(std::abs(drone.position_error()(i)), 3.0 * std(i));
  }

  // WHEN the glitch ends THEN the fixes are accepted again
  drone.gnss().set_offset(Eigen::Vector3d::Zero());
  int accepted = 0;
  for (int k = 0; k < 20; ++k) accepted += drone.step()->accepted ? 1 : 0;
  EXPECT_GE(accepted, 19);
}

TEST(Ekf, IgnoresAnInvalidOrNonFiniteFix) {
  const DiscreteModel<ThrustAttitude> model(ThrustAttitude{}, Integrator::Euler, kDt);
  Ekf<ThrustAttitude> ekf(model, EkfParams{});
  const TaMatrix p0 = ekf.covariance();
  GnssFix fix;
  fix.position = Eigen::Vector3d(1.0, 2.0, 3.0);
  fix.valid = false;
  EXPECT_FALSE(ekf.update_position(fix).accepted);
  fix.valid = true;
  fix.position.x() = std::nan("");
  EXPECT_FALSE(ekf.update_position(fix).accepted);
  // A finite sigma whose variance is not (1e200^2): accepted before, it made P NaN for good.
  fix.position.x() = 1.0;
  fix.sigma = 1e200;
  EXPECT_FALSE(ekf.update_position(fix).accepted);
  EXPECT_EQ(ekf.state(), TaState::Zero());
  EXPECT_EQ(ekf.covariance(), p0);
}

// A NaN or overflowing input is a step without motion whose uncertainty still grows (x kept,
// P + Qd), and the filter goes on fusing fixes; before, one such step made x and P NaN for
// good and every later fix was refused.
TEST(Ekf, APredictionThatIsNotFiniteKeepsTheStateAndGrowsTheCovariance) {
  const DiscreteModel<ThrustAttitude> model(ThrustAttitude{}, Integrator::Euler, kDt);
  Ekf<ThrustAttitude> ekf(model, EkfParams{});
  TaState x0 = TaState::Zero();
  x0.segment<3>(3) = Eigen::Vector3d(1.0, 0.0, 0.0);
  ekf.reset(x0, ekf.covariance(), 0.0);
  const TaMatrix qd = ekf.process_covariance();
  for (const TaInput& bad : {TaInput(std::nan(""), 0.0, 0.0), TaInput(kGravity, 0.0, std::numeric_limits<double>::infinity()),
                             TaInput(1e308, 1e308, 1e308)}) {
    const auto p_before = ekf.covariance();
    const double t_before = ekf.time();
    EXPECT_FALSE(ekf.predict(bad));
    EXPECT_EQ(ekf.state(), x0);
    EXPECT_TRUE(ekf.covariance().allFinite());
    const auto grown = (ekf.covariance() - p_before).eval();
    EXPECT_LT((grown.topLeftCorner<8, 8>() - qd).cwiseAbs().maxCoeff(), 1e-15);
    EXPECT_DOUBLE_EQ(ekf.time(), t_before + kDt);
  }
  // A finite step still predicts, and a fix is fused.
  EXPECT_TRUE(ekf.predict(TaInput(kGravity, 0.0, 0.0)));
  EXPECT_NEAR(ekf.state()(0), kDt, 1e-12);
  GnssFix fix = fix_at(Eigen::Vector3d(0.1, 0.0, 0.0), 0.5);
  fix.valid = true;
  EXPECT_TRUE(ekf.update_position(fix).accepted);
  EXPECT_TRUE(ekf.state().allFinite());
}

// A covariance that has lost its meaning (handed in here: a NaN entry, a negative variance;
// in flight, the rounding of an enormous prior) restarts the filter at the next fix: the
// position from the fix with its variance, every other variance at its initial value, no
// correlations, the velocity and attitude estimates kept. Before, the NaN made every
// innovation covariance fail to factorise, and every later fix was ignored.
TEST(Ekf, ACovarianceThatLostItsMeaningRestartsTheFilterFromTheNextFix) {
  const DiscreteModel<ThrustAttitude> model(ThrustAttitude{}, Integrator::Euler, kDt);
  const EkfParams params;
  TaState x;
  x << 1.0, 2.0, 3.0, 0.4, -0.2, 0.1, 0.05, -0.03;
  TaMatrix with_nan = coupled_covariance<8>(3);
  with_nan(4, 1) = with_nan(1, 4) = std::numeric_limits<double>::quiet_NaN();
  TaMatrix negative = coupled_covariance<8>(3);
  negative(7, 7) = -1e-3;
  for (const TaMatrix& broken : {with_nan, negative}) {
    Ekf<ThrustAttitude> ekf(model, params);
    ekf.reset(x, broken);
    GnssFix fix = fix_at(Eigen::Vector3d(1.2, 1.9, 3.1), 0.3);
    const EkfUpdateResult restarted = ekf.update_position(fix);
    EXPECT_TRUE(restarted.reset);
    EXPECT_FALSE(restarted.accepted);
    EXPECT_EQ(ekf.reset_count(), 1);
    EXPECT_EQ(Eigen::Vector3d(ekf.state().head<3>()), fix.position);
    EXPECT_EQ(TaState(ekf.state()).tail<5>(), x.tail<5>());
    TaState variances;
    const double velocity_variance = params.initial_std_velocity * params.initial_std_velocity;
    const double attitude_variance = params.initial_std_attitude * params.initial_std_attitude;
    variances << 0.09, 0.09, 0.09, Eigen::Vector3d::Constant(velocity_variance),
        Eigen::Vector2d::Constant(attitude_variance);
    EXPECT_LT((ekf.covariance() - TaMatrix(variances.asDiagonal())).cwiseAbs().maxCoeff(), 1e-15);
    // The filter carries on: it predicts and fuses the next fix as usual.
    EXPECT_TRUE(ekf.predict(ThrustAttitude{}.hover_input()));
    fix.position += Eigen::Vector3d(0.02, -0.01, 0.0);
    EXPECT_TRUE(ekf.update_position(fix).accepted);
    EXPECT_TRUE(ekf.covariance().allFinite());
    EXPECT_GT(min_symmetric_eigenvalue(ekf.covariance()), 0.0);
  }
}

// A prior so wide that the gain's position block P_pp S^-1 rounds to I (1e34 m^2 against
// a fix's 0.09 m^2), 1e16 m from the fix, as a diverged prediction leaves it: the fix passes
// the NIS gate (NIS ~ 0.03) and the update must put the position on it. Formed as
// p + K (z - p) it kept the rounding of z - p, 0.81 m here (and 3.8 km in a dt = 10 s
// closed loop, tests/sim/test_closed_loop.cpp); as z - R S^-1 (z - p) it is exact. The
// velocity still moves by its correlation with the position, and P keeps its meaning.
TEST(Ekf, AnUpdateFromAnEnormousPriorPutsThePositionOnTheFix) {
  const DiscreteModel<ThrustAttitude> model(ThrustAttitude{}, Integrator::Euler, kDt);
  const EkfParams params;
  TaState x;
  x << 1e16, -1e16, 3e15, 0.4, -0.2, 0.1, 0.05, -0.03;
  TaMatrix p = TaMatrix::Identity() * 1e-2;
  p.topLeftCorner<3, 3>().diagonal().setConstant(1e34);
  p(0, 3) = p(3, 0) = 1e15;  // vx correlated with px
  Ekf<ThrustAttitude> ekf(model, params);
  ekf.reset(x, p);
  GnssFix fix = fix_at(Eigen::Vector3d(1.2, 1.9, 3.1), 0.3);
  const EkfUpdateResult result = ekf.update_position(fix);
  ASSERT_TRUE(result.accepted);
  EXPECT_LT(result.nis, 1.0);
  EXPECT_LT((Eigen::Vector3d(ekf.state().head<3>()) - fix.position).norm(), 1e-12);
  // v_x + P_vp S^-1 (z_x - p_x) = 0.4 + 1e15 / (1e34 + 0.09) * (1.2 - 1e16) = 0.4 - 1e-3.
  EXPECT_NEAR(ekf.state()(3), 0.4 - 1e-3, 1e-12);
  EXPECT_EQ(TaState(ekf.state()).tail<4>(), x.tail<4>());
  EXPECT_TRUE(ekf.covariance().allFinite());
  EXPECT_NEAR(ekf.covariance()(0, 0), 0.09, 1e-12);
  EXPECT_GT(min_symmetric_eigenvalue(ekf.covariance()), 0.0);
}

TEST(Ekf, RejectsBadParametersAtSetup) {
  const DiscreteModel<ThrustAttitude> model(ThrustAttitude{}, Integrator::Euler, kDt);
  EkfParams negative_noise;
  negative_noise.process_noise = -0.1;
  EXPECT_THROW((Ekf<ThrustAttitude>(model, negative_noise)), std::invalid_argument);
  EkfParams zero_std;
  zero_std.initial_std_attitude = 0.0;
  EXPECT_THROW((Ekf<ThrustAttitude>(model, zero_std)), std::invalid_argument);
  EkfParams zero_reset;
  zero_reset.reset_after = 0.0;
  EXPECT_THROW((Ekf<ThrustAttitude>(model, zero_reset)), std::invalid_argument);
  EkfParams zero_wind_std;
  zero_wind_std.estimate_wind = true;
  zero_wind_std.initial_std_wind = 0.0;
  EXPECT_THROW((Ekf<ThrustAttitude>(model, zero_wind_std)), std::invalid_argument);
  EkfParams negative_wind_noise;
  negative_wind_noise.estimate_wind = true;
  negative_wind_noise.wind_process_noise = -0.01;
  EXPECT_THROW((Ekf<ThrustAttitude>(model, negative_wind_noise)), std::invalid_argument);
  // The wind parameters are not looked at without wind states.
  negative_wind_noise.estimate_wind = false;
  EXPECT_NO_THROW((Ekf<ThrustAttitude>(model, negative_wind_noise)));
}

}  // namespace
}  // namespace sidestep
