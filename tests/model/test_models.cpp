// Models: dynamics against hand values, every Jacobian against central finite differences.

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>

#include "sidestep/model/discrete_model.hpp"
#include "sidestep/model/sphere.hpp"

namespace sidestep {
namespace {

template <class Model>
typename Model::State random_state(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> d(-1.0, 1.0);
  typename Model::State x;
  for (int i = 0; i < Model::kNx; ++i) x(i) = 3.0 * d(rng);
  if constexpr (Model::kNx == 8) x.template tail<2>() *= 0.2;  // attitudes of a few tenths
  return x;
}

template <class Model>
typename Model::Input random_input(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> d(-1.0, 1.0);
  typename Model::Input u;
  for (int i = 0; i < Model::kNu; ++i) u(i) = d(rng);
  if constexpr (Model::kNx == 8) u(0) = 9.81 + 3.0 * d(rng);
  return u;
}

// Central differences of any map x -> y (step 1e-6 gives ~1e-9 accuracy here).
template <class Fn, class X>
Eigen::MatrixXd central_difference(Fn fn, const X& x) {
  constexpr double kStep = 1e-6;
  const auto y0 = fn(x);
  Eigen::MatrixXd jac(y0.size(), x.size());
  for (int i = 0; i < x.size(); ++i) {
    X plus = x, minus = x;
    plus(i) += kStep;
    minus(i) -= kStep;
    jac.col(i) = (fn(plus) - fn(minus)) / (2 * kStep);
  }
  return jac;
}

template <class Model>
void expect_continuous_jacobians_match(const Model& model) {
  std::mt19937_64 rng(7);
  for (int trial = 0; trial < 20; ++trial) {
    const auto x = random_state<Model>(rng);
    const auto u = random_input<Model>(rng);
    typename Model::StateMatrix fx;
    typename Model::InputMatrix fu;
    model.derivative_jacobians(x, u, fx, fu);
    const Eigen::MatrixXd fx_fd =
        central_difference([&](const typename Model::State& s) { return model.derivative(s, u); }, x);
    const Eigen::MatrixXd fu_fd =
        central_difference([&](const typename Model::Input& v) { return model.derivative(x, v); }, u);
    EXPECT_LT((fx - fx_fd).cwiseAbs().maxCoeff(), 1e-7);
    EXPECT_LT((fu - fu_fd).cwiseAbs().maxCoeff(), 1e-7);
  }
}

template <class Model>
void expect_discrete_jacobians_match(const Model& model, Integrator integrator, double ts) {
  const DiscreteModel<Model> discrete(model, integrator, ts);
  std::mt19937_64 rng(11);
  for (int trial = 0; trial < 20; ++trial) {
    const auto x = random_state<Model>(rng);
    const auto u = random_input<Model>(rng);
    typename Model::State next;
    typename Model::StateMatrix a;
    typename Model::InputMatrix b;
    discrete.step_with_jacobians(x, u, next, a, b);
    EXPECT_LT((next - discrete.step(x, u)).cwiseAbs().maxCoeff(), 1e-14);
    const Eigen::MatrixXd a_fd =
        central_difference([&](const typename Model::State& s) { return discrete.step(s, u); }, x);
    const Eigen::MatrixXd b_fd =
        central_difference([&](const typename Model::Input& v) { return discrete.step(x, v); }, u);
    EXPECT_LT((a - a_fd).cwiseAbs().maxCoeff(), 1e-7) << to_string(integrator);
    EXPECT_LT((b - b_fd).cwiseAbs().maxCoeff(), 1e-7) << to_string(integrator);
  }
}

TEST(DoubleIntegrator, DerivativeIsVelocityThenAcceleration) {
  DoubleIntegrator model;
  DoubleIntegrator::State x;
  x << 1, 2, 3, 4, 5, 6;
  const DoubleIntegrator::Input u(7, 8, 9);
  DoubleIntegrator::State expected;
  expected << 4, 5, 6, 7, 8, 9;
  EXPECT_EQ(model.derivative(x, u), expected);
}

TEST(DoubleIntegrator, ContinuousJacobiansMatchFiniteDifferences) {
  expect_continuous_jacobians_match(DoubleIntegrator{});
}

TEST(DoubleIntegrator, EulerAndExactJacobiansMatchFiniteDifferences) {
  expect_discrete_jacobians_match(DoubleIntegrator{}, Integrator::Euler, 0.2);
  expect_discrete_jacobians_match(DoubleIntegrator{}, Integrator::Exact, 0.2);
  expect_discrete_jacobians_match(DoubleIntegrator{}, Integrator::Rk4, 0.2);
}

TEST(DoubleIntegrator, DiscretisationsMatchSpecMatrices) {
  const double ts = 0.2;
  DoubleIntegrator::State x = DoubleIntegrator::State::Zero();
  DoubleIntegrator::StateMatrix a;
  DoubleIntegrator::InputMatrix b;
  DoubleIntegrator::State next;
  const DoubleIntegrator::Input u(1, -2, 3);

  DiscreteModel<DoubleIntegrator>(DoubleIntegrator{}, Integrator::Euler, ts)
      .step_with_jacobians(x, u, next, a, b);
  EXPECT_DOUBLE_EQ(a(0, 3), ts);
  EXPECT_DOUBLE_EQ(b(0, 0), 0.0);  // Euler: B = [0; ts I]
  EXPECT_DOUBLE_EQ(b(3, 0), ts);

  DiscreteModel<DoubleIntegrator>(DoubleIntegrator{}, Integrator::Exact, ts)
      .step_with_jacobians(x, u, next, a, b);
  EXPECT_DOUBLE_EQ(b(0, 0), ts * ts / 2);  // ZOH: B = [ts^2/2 I; ts I]
  EXPECT_DOUBLE_EQ(b(3, 0), ts);
  // Under constant acceleration the exact ZOH step equals the analytic solution.
  EXPECT_NEAR(next(1), 0.5 * -2 * ts * ts, 1e-15);
  // RK4 is exact for this polynomial motion too.
  const auto rk4 = DiscreteModel<DoubleIntegrator>(DoubleIntegrator{}, Integrator::Rk4, ts).step(x, u);
  EXPECT_NEAR((rk4 - next).cwiseAbs().maxCoeff(), 0.0, 1e-15);
}

TEST(ThrustAttitude, HoverIsAnEquilibrium) {
  ThrustAttitude model;
  ThrustAttitude::State x = ThrustAttitude::State::Zero();
  x.head<3>() << 1, 2, 3;
  EXPECT_LT(model.derivative(x, model.hover_input()).cwiseAbs().maxCoeff(), 1e-15);
}

TEST(ThrustAttitude, DerivativeMatchesSpecEquations) {
  ThrustAttitude model;
  ThrustAttitude::State x;
  x << 0, 0, 0, 1.0, -2.0, 0.5, 0.3, -0.2;
  const ThrustAttitude::Input u(11.0, 0.1, -0.3);
  const auto dx = model.derivative(x, u);
  const double phi = 0.3, theta = -0.2, thrust = 11.0;
  EXPECT_DOUBLE_EQ(dx(0), 1.0);
  EXPECT_NEAR(dx(3), std::cos(phi) * std::sin(theta) * thrust - 0.1 * 1.0, 1e-14);
  EXPECT_NEAR(dx(4), -std::sin(phi) * thrust - 0.1 * -2.0, 1e-14);
  EXPECT_NEAR(dx(5), std::cos(phi) * std::cos(theta) * thrust - 0.2 * 0.5 - 9.81, 1e-14);
  EXPECT_NEAR(dx(6), (1.0 * 0.1 - phi) / 0.5, 1e-14);
  EXPECT_NEAR(dx(7), (1.0 * -0.3 - theta) / 0.5, 1e-14);
}

TEST(ThrustAttitude, ContinuousJacobiansMatchFiniteDifferences) {
  expect_continuous_jacobians_match(ThrustAttitude{});
}

TEST(ThrustAttitude, EulerAndRk4JacobiansMatchFiniteDifferences) {
  expect_discrete_jacobians_match(ThrustAttitude{}, Integrator::Euler, 0.05);
  expect_discrete_jacobians_match(ThrustAttitude{}, Integrator::Rk4, 0.05);
  expect_discrete_jacobians_match(ThrustAttitude{}, Integrator::Rk4, 0.5);
}

TEST(ThrustAttitude, Rk4IsFourthOrderAccurate) {
  // Halving ts must cut the one-step error against a fine reference by ~2^5 (local order 5).
  ThrustAttitude model;
  ThrustAttitude::State x;
  x << 0, 0, 0, 1.0, -1.0, 0.5, 0.4, -0.3;
  const ThrustAttitude::Input u(12.0, -0.2, 0.3);
  auto reference = [&](double ts) {
    ThrustAttitude::State s = x;
    const DiscreteModel<ThrustAttitude> fine(model, Integrator::Rk4, ts / 1000);
    for (int i = 0; i < 1000; ++i) s = fine.step(s, u);
    return s;
  };
  const double e1 = (DiscreteModel<ThrustAttitude>(model, Integrator::Rk4, 0.2).step(x, u) - reference(0.2)).norm();
  const double e2 = (DiscreteModel<ThrustAttitude>(model, Integrator::Rk4, 0.1).step(x, u) - reference(0.1)).norm();
  EXPECT_GT(e1 / e2, 20.0);
  EXPECT_LT(e1 / e2, 45.0);
}

TEST(DiscreteModel, RejectsExactForThrustAttitudeAndNonPositiveSampleTime) {
  EXPECT_THROW(DiscreteModel<ThrustAttitude>(ThrustAttitude{}, Integrator::Exact, 0.05),
               std::invalid_argument);
  EXPECT_THROW(DiscreteModel<DoubleIntegrator>(DoubleIntegrator{}, Integrator::Euler, 0.0),
               std::invalid_argument);
  // An infinite sample time was accepted, and every step of an NMPC on it fell back.
  EXPECT_THROW(DiscreteModel<ThrustAttitude>(ThrustAttitude{}, Integrator::Rk4,
                                             std::numeric_limits<double>::infinity()),
               std::invalid_argument);
  EXPECT_THROW(DiscreteModel<DoubleIntegrator>(DoubleIntegrator{}, Integrator::Exact, std::nan("")),
               std::invalid_argument);
}

// Parameters that make every prediction NaN or divide by zero are refused at setup, with what
// is wrong; before, they were taken and the controller fell back at every step.
TEST(DiscreteModel, RejectsThrustAttitudeParametersThatMakeNoModel) {
  const auto rejects = [](const std::function<void(ThrustAttitudeParams&)>& change) {
    ThrustAttitude model;
    change(model.params);
    EXPECT_NE(model.parameter_error(), nullptr);
    try {
      DiscreteModel<ThrustAttitude>(model, Integrator::Rk4, 0.05);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what()).find("ThrustAttitudeParams") != std::string::npos;
    }
    return false;
  };
  const double nan = std::nan(""), inf = std::numeric_limits<double>::infinity();
  EXPECT_TRUE(rejects([&](ThrustAttitudeParams& p) { p.gravity = nan; }));
  EXPECT_TRUE(rejects([&](ThrustAttitudeParams& p) { p.tau_roll = 0.0; }));
  EXPECT_TRUE(rejects([&](ThrustAttitudeParams& p) { p.tau_pitch = -0.5; }));
  EXPECT_TRUE(rejects([&](ThrustAttitudeParams& p) { p.drag_z = inf; }));
  EXPECT_TRUE(rejects([&](ThrustAttitudeParams& p) { p.drag_x = -0.1; }));
  EXPECT_TRUE(rejects([&](ThrustAttitudeParams& p) { p.gain_pitch = 0.0; }));
  EXPECT_TRUE(rejects([&](ThrustAttitudeParams& p) { p.external_acceleration.y() = nan; }));
  // The defaults, no drag, no gravity and a negative gain (a mirrored loop) are models.
  ThrustAttitude fine;
  EXPECT_EQ(fine.parameter_error(), nullptr);
  fine.params.drag_x = fine.params.drag_y = fine.params.drag_z = 0.0;
  fine.params.gravity = 0.0;
  fine.params.gain_roll = -1.0;
  EXPECT_EQ(fine.parameter_error(), nullptr);
  EXPECT_NO_THROW(DiscreteModel<ThrustAttitude>(fine, Integrator::Euler, 0.05));
}

TEST(Sphere, CentreMovesAtConstantVelocityAndClearanceIsSignedDistance) {
  Sphere sphere{Eigen::Vector3d(2, 0, 0), Eigen::Vector3d(-0.05, 0.6, 0.2), 2.0};
  EXPECT_TRUE(sphere.center_at(10.0).isApprox(Eigen::Vector3d(1.5, 6.0, 2.0)));
  EXPECT_DOUBLE_EQ(sphere.clearance(Eigen::Vector3d(2, 0, 5), 0.0), 3.0);
  EXPECT_DOUBLE_EQ(sphere.clearance(Eigen::Vector3d(2, 0, 1), 0.0), -1.0);
}

}  // namespace
}  // namespace sidestep

namespace sidestep {
namespace {

// With a known external acceleration (e.g. the wind estimate), hover_input() holds the model
// still: at a level-velocity state with the attitude the input asks for, v' = 0 and the
// attitude is at its equilibrium.
TEST(ThrustAttitude, HoverInputCancelsAnExternalAcceleration) {
  for (const Eigen::Vector3d& d : {Eigen::Vector3d(0.5, 0.0, 0.0), Eigen::Vector3d(-0.3, 0.8, 0.2),
                                  Eigen::Vector3d(0.0, -1.0, -0.5)}) {
    ThrustAttitude model;
    model.params.external_acceleration = d;
    const ThrustAttitude::Input u = model.hover_input();
    ThrustAttitude::State x = ThrustAttitude::State::Zero();
    x(6) = model.params.gain_roll * u(1);
    x(7) = model.params.gain_pitch * u(2);
    const ThrustAttitude::State dx = model.derivative(x, u);
    EXPECT_LT(dx.norm(), 1e-12) << "d = " << d.transpose();
  }
  ThrustAttitude level;
  EXPECT_EQ(level.hover_input(), ThrustAttitude::Input(kGravity, 0.0, 0.0));
  // An acceleration that cancels gravity: no thrust, level (asin(0 / 0) gave a NaN roll).
  ThrustAttitude weightless;
  weightless.params.external_acceleration = Eigen::Vector3d(0.0, 0.0, kGravity);
  EXPECT_EQ(weightless.hover_input(), ThrustAttitude::Input(0.0, 0.0, 0.0));
}

}  // namespace
}  // namespace sidestep
