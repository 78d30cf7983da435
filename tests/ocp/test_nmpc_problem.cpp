// NmpcProblem (ocp/nmpc_problem.hpp) against independent references written here: a naive
// simulation with DiscreteModel::step, the sphere distances at the predicted centres, the
// Rockafellar formula, and central finite differences of psi for the gradient.

#include "sidestep/ocp/nmpc_problem.hpp"

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <random>
#include <string>
#include <utility>
#include <vector>

namespace sidestep {
namespace {

static_assert(AlmProblem<NmpcProblem<ThrustAttitude>>);
static_assert(AlmProblem<NmpcProblem<DoubleIntegrator>>);

constexpr int kHorizon = 12;
constexpr double kTimeNow = 3.7;  // t0 (s): non-zero so that moving centres depend on it

// Every weight non-zero so that every term of the cost is exercised.
CostWeights test_weights() {
  CostWeights w;
  w.position = 3.0;
  w.velocity = 0.5;
  w.input = 0.2;
  w.terminal_position = 10.0;
  w.terminal_velocity = 1.5;
  return w;
}

DiscreteModel<ThrustAttitude> thrust_attitude(Integrator integrator) {
  return DiscreteModel<ThrustAttitude>(ThrustAttitude{}, integrator, 0.05);
}

DiscreteModel<DoubleIntegrator> double_integrator(Integrator integrator) {
  return DiscreteModel<DoubleIntegrator>(DoubleIntegrator{}, integrator, 0.1);
}

NmpcProblem<ThrustAttitude> make_problem(const DiscreteModel<ThrustAttitude>& model,
                                         int max_spheres) {
  return NmpcProblem<ThrustAttitude>(model, kHorizon, test_weights(),
                                     Eigen::Vector3d(5.0, -0.35, -0.35),
                                     Eigen::Vector3d(13.5, 0.35, 0.35), max_spheres);
}

NmpcProblem<DoubleIntegrator> make_problem(const DiscreteModel<DoubleIntegrator>& model,
                                           int max_spheres) {
  return NmpcProblem<DoubleIntegrator>(model, kHorizon, test_weights(),
                                       Eigen::Vector3d(-2.0, -1.5, -1.0),
                                       Eigen::Vector3d(2.0, 1.5, 3.0), max_spheres);
}

/// A state with p, v (and the attitude, if any) drawn at random.
template <class State>
State random_state(std::mt19937& rng) {
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  State x;
  for (int i = 0; i < x.size(); ++i) x(i) = unit(rng);
  x.template head<3>() *= 5.0;                    // m
  x.template segment<3>(3) *= 2.0;                // m/s
  if (x.size() > 6) x.tail(x.size() - 6) *= 0.3;  // rad
  return x;
}

Eigen::VectorXd random_inputs(const Eigen::VectorXd& lo, const Eigen::VectorXd& hi,
                              std::mt19937& rng) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  Eigen::VectorXd z(lo.size());
  for (int i = 0; i < z.size(); ++i) z(i) = lo(i) + unit(rng) * (hi(i) - lo(i));
  return z;
}

/// x_0..x_N by repeated DiscreteModel::step (the reference simulation).
template <class Model>
std::vector<typename Model::State> simulate(const DiscreteModel<Model>& model,
                                            const typename Model::State& x0,
                                            const Eigen::VectorXd& z) {
  std::vector<typename Model::State> x{x0};
  for (int k = 0; k < kHorizon; ++k) {
    x.push_back(model.step(x.back(), z.segment<3>(3 * k)));
  }
  return x;
}

/// SPEC 1's cost, term by term, on the reference simulation.
template <class Model>
double naive_cost(const DiscreteModel<Model>& model, const typename Model::State& x0,
                  const Eigen::VectorXd& z, const std::vector<Eigen::Vector3d>& targets,
                  const Eigen::Vector3d& u_ref) {
  const CostWeights w = test_weights();
  const auto x = simulate(model, x0, z);
  double f = 0.0;
  for (int k = 0; k < kHorizon; ++k) {
    const Eigen::Vector3d p = x[k].template head<3>(), v = x[k].template segment<3>(3);
    const Eigen::Vector3d u = z.segment<3>(3 * k);
    f += w.position * (p - targets[k]).squaredNorm() + w.velocity * v.squaredNorm() +
         w.input * (u - u_ref).squaredNorm();
  }
  const Eigen::Vector3d p = x[kHorizon].template head<3>(), v = x[kHorizon].template segment<3>(3);
  return f + w.terminal_position * (p - targets[kHorizon]).squaredNorm() +
         w.terminal_velocity * v.squaredNorm();
}

/// Whether p_1 is the same for another u_0 (then no input moves it: explicit Euler).
template <class Model>
bool first_position_fixed(const DiscreteModel<Model>& model, const typename Model::State& x0) {
  const typename Model::Input u = model.model().hover_input();
  const typename Model::Input other = u + Model::Input::Constant(0.1);
  return model.step(x0, u).template head<3>() == model.step(x0, other).template head<3>();
}

/// c_{kj} = (r_j + r_s)^2 - ||p_k - c_j(t0 + k ts)||^2, laid out k-major; min(c_1j, 0) at
/// stage 1 where p_1 depends on no input (NmpcProblem's header).
template <class Model>
Eigen::VectorXd naive_constraints(const DiscreteModel<Model>& model,
                                  const typename Model::State& x0, const Eigen::VectorXd& z,
                                  const std::vector<Sphere>& spheres, double t0,
                                  double safety_margin) {
  const auto x = simulate(model, x0, z);
  const bool fixed = first_position_fixed(model, x0);
  const int m = static_cast<int>(spheres.size());
  Eigen::VectorXd c(kHorizon * m);
  for (int k = 1; k <= kHorizon; ++k) {
    const double t = t0 + k * model.sample_time();
    for (int j = 0; j < m; ++j) {
      const Sphere& s = spheres[j];
      const Eigen::Vector3d center = s.center + t * s.velocity;
      const double value = std::pow(s.radius + safety_margin, 2) -
                           (x[k].template head<3>() - center).squaredNorm();
      c((k - 1) * m + j) = k == 1 && fixed ? std::min(value, 0.0) : value;
    }
  }
  return c;
}

/// Three draws in order x, y, z. Not Vector3d(d(rng), d(rng), d(rng)): the order of draws
/// within one call's arguments is unspecified, and another compiler would test another instance.
Eigen::Vector3d draw3(std::uniform_real_distribution<double>& d, std::mt19937& rng) {
  Eigen::Vector3d v;
  for (int i = 0; i < 3; ++i) v(i) = d(rng);
  return v;
}

/// Stage-dependent targets p*_0..p*_N, as guidance would give them.
std::vector<Eigen::Vector3d> random_targets(std::mt19937& rng) {
  std::uniform_real_distribution<double> unit(-3.0, 3.0);
  std::vector<Eigen::Vector3d> targets;
  for (int k = 0; k <= kHorizon; ++k) targets.push_back(draw3(unit, rng));
  return targets;
}

/// Spheres around the nominal trajectory: sphere j is centred near p at an anchor stage and
/// reaches about two stages away, so some stages are inside it (c > 0) and the rest are not.
/// A moving sphere passes through the same point at the anchor time.
template <class State>
std::vector<Sphere> spheres_near(const std::vector<State>& x, int count, bool moving,
                                 double ts, double safety_margin, std::mt19937& rng) {
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::vector<Sphere> spheres;
  for (int j = 0; j < count; ++j) {
    const int anchor = 2 + (j * (kHorizon - 4)) / std::max(count - 1, 1);
    const double t_anchor = kTimeNow + anchor * ts;
    const Eigen::Vector3d center_at_anchor =
        x[anchor].template head<3>() + 0.02 * draw3(unit, rng);
    const double reach = (x[anchor + 2].template head<3>() - center_at_anchor).norm() + 1e-3;
    Sphere s;
    s.velocity = moving ? draw3(unit, rng) : Eigen::Vector3d::Zero();
    s.center = center_at_anchor - t_anchor * s.velocity;
    s.radius = std::max(reach - safety_margin, 1e-3);  // a sphere (r > 0) whose shell reaches that far
    spheres.push_back(s);
  }
  return spheres;
}

std::string scientific(double value) {
  char text[32];
  std::snprintf(text, sizeof text, "%.2e", value);
  return text;
}

/// grad psi by central differences of augmented_cost.
template <class Problem>
Eigen::VectorXd finite_difference_gradient(const Problem& problem, const Eigen::VectorXd& z,
                                           const Eigen::VectorXd& y, double rho) {
  Eigen::VectorXd gradient(z.size());
  Eigen::VectorXd probe = z;
  for (int i = 0; i < z.size(); ++i) {
    const double h = 1e-6 * std::max(1.0, std::abs(z(i)));
    probe(i) = z(i) + h;
    const double up = problem.augmented_cost(probe, y, rho);
    probe(i) = z(i) - h;
    const double down = problem.augmented_cost(probe, y, rho);
    probe(i) = z(i);
    gradient(i) = (up - down) / (2.0 * h);
  }
  return gradient;
}

/// For 0, 1 and 3 static or moving spheres, with some constraints active and some not:
/// the adjoint gradient against finite differences, and psi against the Rockafellar formula
/// evaluated on the naive constraints. Returns the worst relative gradient error.
template <class Model>
double check_gradient(const DiscreteModel<Model>& model, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  constexpr double kRho = 10.0;
  constexpr double kSafetyMargin = 0.05;
  double worst = 0.0;
  for (const int count : {0, 1, 3}) {
    for (const bool moving : {false, true}) {
      if (count == 0 && moving) continue;
      SCOPED_TRACE("spheres " + std::to_string(count) + (moving ? " moving" : " static"));
      auto problem = make_problem(model, 3);
      const auto x0 = random_state<typename Model::State>(rng);
      const auto targets = random_targets(rng);
      const Eigen::VectorXd z = random_inputs(problem.lower_bounds(), problem.upper_bounds(), rng);
      problem.set_initial_state(x0);
      for (int k = 0; k <= kHorizon; ++k) problem.set_reference(k, targets[k]);

      const auto nominal = simulate(model, x0, z);
      const auto spheres =
          spheres_near(nominal, count, moving, model.sample_time(), kSafetyMargin, rng);
      EXPECT_EQ(problem.set_obstacles(spheres, kTimeNow, kSafetyMargin), count);
      EXPECT_EQ(problem.num_constraints(), kHorizon * count);

      // Half the multipliers zero, half positive: active = y + rho c > 0.
      const Eigen::VectorXd c =
          naive_constraints(model, x0, z, spheres, kTimeNow, kSafetyMargin);
      Eigen::VectorXd y(c.size());
      int active = 0;
      double penalty = 0.0;
      for (int i = 0; i < y.size(); ++i) {
        y(i) = (i % 2 == 0) ? 0.0 : 2.0 * unit(rng);
        const double shifted = std::max(0.0, y(i) + kRho * c(i));
        active += shifted > 0.0 ? 1 : 0;
        penalty += (shifted * shifted - y(i) * y(i)) / (2.0 * kRho);
      }
      if (count > 0) {
        EXPECT_GT(active, 0);
        EXPECT_LT(active, y.size());
      }

      const double f = naive_cost(model, x0, z, targets, model.model().hover_input());
      const double psi = problem.augmented_cost(z, y, kRho);
      EXPECT_NEAR(psi, f + penalty, 1e-11 * std::abs(f + penalty));

      Eigen::VectorXd gradient(z.size());
      const double psi_from_gradient = problem.augmented_cost_gradient(z, y, kRho, gradient);
      EXPECT_NEAR(psi_from_gradient, psi, 1e-12 * std::abs(psi));
      const Eigen::VectorXd reference = finite_difference_gradient(problem, z, y, kRho);
      const double error = (gradient - reference).norm() / reference.norm();
      EXPECT_LE(error, 1e-6) << "adjoint " << gradient.transpose() << "\nfinite differences "
                             << reference.transpose();
      worst = std::max(worst, error);
    }
  }
  return worst;
}

TEST(NmpcProblem, GradientMatchesFiniteDifferencesDoubleIntegratorEuler) {
  const double error = check_gradient(double_integrator(Integrator::Euler), 11);
  RecordProperty("worst_relative_error", scientific(error));
  EXPECT_LE(error, 1e-6);
}

TEST(NmpcProblem, GradientMatchesFiniteDifferencesDoubleIntegratorExact) {
  const double error = check_gradient(double_integrator(Integrator::Exact), 12);
  RecordProperty("worst_relative_error", scientific(error));
  EXPECT_LE(error, 1e-6);
}

TEST(NmpcProblem, GradientMatchesFiniteDifferencesThrustAttitudeEuler) {
  const double error = check_gradient(thrust_attitude(Integrator::Euler), 13);
  RecordProperty("worst_relative_error", scientific(error));
  EXPECT_LE(error, 1e-6);
}

TEST(NmpcProblem, GradientMatchesFiniteDifferencesThrustAttitudeRk4) {
  const double error = check_gradient(thrust_attitude(Integrator::Rk4), 14);
  RecordProperty("worst_relative_error", scientific(error));
  EXPECT_LE(error, 1e-6);
}

/// cost() and the states it leaves behind against the naive simulation, for every model and
/// integrator, with per-stage targets and a non-hover input reference.
template <class Model>
void check_cost(const DiscreteModel<Model>& model, std::uint32_t seed) {
  std::mt19937 rng(seed);
  auto problem = make_problem(model, 0);
  const auto x0 = random_state<typename Model::State>(rng);
  const auto targets = random_targets(rng);
  const Eigen::Vector3d u_ref = model.model().hover_input() + Eigen::Vector3d(0.3, -0.1, 0.05);
  const Eigen::VectorXd z = random_inputs(problem.lower_bounds(), problem.upper_bounds(), rng);
  problem.set_initial_state(x0);
  problem.set_references(targets);
  problem.set_input_reference(u_ref);

  const double f = naive_cost(model, x0, z, targets, u_ref);
  EXPECT_NEAR(problem.cost(z), f, 1e-12 * std::abs(f));

  const auto x = simulate(model, x0, z);
  Eigen::VectorXd gradient(z.size());
  problem.augmented_cost_gradient(z, Eigen::VectorXd(), 1.0, gradient);
  ASSERT_EQ(problem.predicted_states().size(), x.size());
  for (int k = 0; k <= kHorizon; ++k) {
    EXPECT_LE((problem.predicted_states()[k] - x[k]).norm(), 1e-12 * (1.0 + x[k].norm()))
        << "stage " << k;
  }
}

TEST(NmpcProblem, CostAndPredictedStatesMatchNaiveSimulation) {
  check_cost(double_integrator(Integrator::Euler), 21);
  check_cost(double_integrator(Integrator::Exact), 22);
  check_cost(thrust_attitude(Integrator::Euler), 23);
  check_cost(thrust_attitude(Integrator::Rk4), 24);
}

TEST(NmpcProblem, AugmentedCostEqualsCostWithoutConstraints) {
  std::mt19937 rng(31);
  const auto model = thrust_attitude(Integrator::Euler);
  auto problem = make_problem(model, 4);
  problem.set_initial_state(random_state<ThrustAttitude::State>(rng));
  problem.set_reference(Eigen::Vector3d(2.0, 10.0, 5.0));
  const Eigen::VectorXd z = random_inputs(problem.lower_bounds(), problem.upper_bounds(), rng);
  ASSERT_EQ(problem.num_constraints(), 0);
  const Eigen::VectorXd no_multipliers;
  Eigen::VectorXd gradient(z.size());
  const double f = problem.cost(z);
  EXPECT_EQ(problem.augmented_cost(z, no_multipliers, 7.0), f);
  EXPECT_EQ(problem.augmented_cost_gradient(z, no_multipliers, 7.0, gradient), f);
}

/// The fused thrust-attitude Euler step (one sin/cos per stage) against DiscreteModel's
/// step_with_jacobians, over 20 random states and inputs.
void expect_fused_euler_step_matches(const DiscreteModel<ThrustAttitude>& model,
                                     std::uint32_t seed) {
  std::mt19937 rng(seed);
  ThrustAttitude::StateMatrix a, a_ref;
  ThrustAttitude::InputMatrix b, b_ref;
  detail::init_thrust_attitude_euler_jacobians(model.model().params, model.sample_time(), a, b);
  for (int trial = 0; trial < 20; ++trial) {
    const auto x = random_state<ThrustAttitude::State>(rng);
    const ThrustAttitude::Input u(rng() % 9 + 5.0, 0.3 * std::sin(trial), -0.2 * std::cos(trial));
    ThrustAttitude::State next, next_ref;
    detail::thrust_attitude_euler_step(model.model().params, model.sample_time(), x, u,
                                       detail::AttitudeTrig::of(x), next, a, b);
    model.step_with_jacobians(x, u, next_ref, a_ref, b_ref);
    EXPECT_LE((next - next_ref).norm(), 1e-14 * next_ref.norm()) << "trial " << trial;
    EXPECT_LE((a - a_ref).norm(), 1e-15 * a_ref.norm()) << "trial " << trial;
    EXPECT_LE((b - b_ref).norm(), 1e-15 * (1.0 + b_ref.norm())) << "trial " << trial;
  }
}

TEST(NmpcProblem, FusedThrustAttitudeEulerStepMatchesDiscreteModel) {
  expect_fused_euler_step_matches(thrust_attitude(Integrator::Euler), 41);
}

/// The same with an external acceleration (the wind estimate) in the model.
TEST(NmpcProblem, FusedThrustAttitudeEulerStepMatchesDiscreteModelWithExternalAcceleration) {
  ThrustAttitude continuous;
  continuous.params.external_acceleration = Eigen::Vector3d(0.7, -0.4, 0.25);
  expect_fused_euler_step_matches(DiscreteModel<ThrustAttitude>(continuous, Integrator::Euler, 0.05),
                                  43);
}

/// The diagonal d^2 f / d u_0i^2 of the Gauss-Newton Hessian at hover, by central finite
/// differences of the predicted positions and velocities (independent of the problem's
/// sensitivity propagation).
Eigen::Vector3d gauss_newton_diagonal_by_differences(const NmpcProblem<ThrustAttitude>& problem,
                                                     const CostWeights& w) {
  NmpcProblem<ThrustAttitude> copy = problem;
  copy.set_initial_state(ThrustAttitude::State::Zero());
  Eigen::VectorXd z = copy.input_reference().replicate(copy.horizon(), 1);
  Eigen::Vector3d diagonal;
  for (int i = 0; i < 3; ++i) {
    const double h = 1e-6;
    Eigen::VectorXd plus = z, minus = z;
    plus(i) += h;
    minus(i) -= h;
    copy.cost(plus);
    const std::vector<ThrustAttitude::State> x_plus(copy.predicted_states().begin(),
                                                    copy.predicted_states().end());
    copy.cost(minus);
    const std::vector<ThrustAttitude::State> x_minus(copy.predicted_states().begin(),
                                                     copy.predicted_states().end());
    double sum = w.input;
    for (int k = 1; k <= copy.horizon(); ++k) {
      const ThrustAttitude::State dx = (x_plus[k] - x_minus[k]) / (2.0 * h);
      const bool terminal = k == copy.horizon();
      sum += (terminal ? w.terminal_position : w.position) * dx.head<3>().squaredNorm() +
             (terminal ? w.terminal_velocity : w.velocity) * dx.segment<3>(3).squaredNorm();
    }
    diagonal(i) = 2.0 * sum;
  }
  return diagonal;
}

TEST(NmpcProblem, VariableScalingIsInverseSqrtOfGaussNewtonDiagonalAtHover) {
  for (const CostWeights& w : {test_weights(), CostWeights{3.0, 0.0, 0.0, 10.0, 0.0}}) {
    const auto model = thrust_attitude(Integrator::Euler);
    const NmpcProblem<ThrustAttitude> problem(model, kHorizon, w,
                                              Eigen::Vector3d(5.0, -0.35, -0.35),
                                              Eigen::Vector3d(13.5, 0.35, 0.35), 0);
    const Eigen::Vector3d diagonal = gauss_newton_diagonal_by_differences(problem, w);
    Eigen::Vector3d expected = diagonal.cwiseSqrt().cwiseInverse();
    expected /= expected.maxCoeff();
    Eigen::VectorXd s(problem.num_variables());
    ASSERT_TRUE(problem.variable_scaling(s));
    for (int k = 0; k < kHorizon; ++k) {
      EXPECT_LE((s.segment<3>(3 * k) - expected).lpNorm<Eigen::Infinity>(), 1e-6) << k;
    }
    // The attitude references reach p through g and the attitude loop, the thrust directly.
    EXPECT_EQ(s(0), 1.0);
    EXPECT_LT(s(1), 0.9);
    EXPECT_NEAR(s(1), s(2), 1e-12);
    std::printf("[ nmpc_problem ] input scaling (%.4f, %.4f, %.4f)\n", s(0), s(1), s(2));
  }
}

TEST(NmpcProblem, DoubleIntegratorNeedsNoVariableScaling) {
  // Its three accelerations reach the positions alike: no scaling, s is left untouched.
  const auto problem = make_problem(double_integrator(Integrator::Euler), 0);
  Eigen::VectorXd s = Eigen::VectorXd::Constant(problem.num_variables(), -1.0);
  EXPECT_FALSE(problem.variable_scaling(s));
  EXPECT_EQ(s, Eigen::VectorXd::Constant(problem.num_variables(), -1.0));
}

TEST(NmpcProblem, ConstraintsMatchSphereDistancesAtPredictedCentres) {
  std::mt19937 rng(51);
  const auto model = thrust_attitude(Integrator::Rk4);
  auto problem = make_problem(model, 3);
  const auto x0 = random_state<ThrustAttitude::State>(rng);
  const Eigen::VectorXd z = random_inputs(problem.lower_bounds(), problem.upper_bounds(), rng);
  problem.set_initial_state(x0);
  const auto spheres = spheres_near(simulate(model, x0, z), 3, true, model.sample_time(), 0.3, rng);
  ASSERT_EQ(problem.set_obstacles(spheres, kTimeNow, 0.3), 3);
  Eigen::VectorXd c(problem.num_constraints());
  problem.constraints(z, c);
  const Eigen::VectorXd reference = naive_constraints(model, x0, z, spheres, kTimeNow, 0.3);
  EXPECT_LE((c - reference).norm(), 1e-12 * reference.norm());
  for (int k = 1; k <= kHorizon; ++k) {
    for (int j = 0; j < 3; ++j) {
      EXPECT_EQ(c(problem.constraint_index(k, j)), c((k - 1) * 3 + j));
    }
  }
}

// GIVEN a double integrator resting at the origin, a sphere that was at the origin at t = 0
// and moves along x at 1 m/s, seen at t0 = 2 s with ts = 0.1 s
// WHEN the constraints are evaluated
// THEN stage k uses the centre at t0 + k ts, i.e. c_k = (r + r_s)^2 - (2 + 0.1 k)^2.
TEST(NmpcProblem, StageKUsesSphereCentreAtTimeT0PlusKTs) {
  auto problem = make_problem(double_integrator(Integrator::Exact), 1);
  problem.set_initial_state(DoubleIntegrator::State::Zero());
  Sphere sphere;
  sphere.center = Eigen::Vector3d::Zero();
  sphere.velocity = Eigen::Vector3d(1.0, 0.0, 0.0);
  sphere.radius = 2.5;
  ASSERT_EQ(problem.set_obstacles(std::span<const Sphere>(&sphere, 1), 2.0, 0.5), 1);
  Eigen::VectorXd c(problem.num_constraints());
  problem.constraints(Eigen::VectorXd::Zero(problem.num_variables()), c);
  ASSERT_EQ(c.size(), kHorizon);
  for (int k = 1; k <= kHorizon; ++k) {
    EXPECT_NEAR(c(k - 1), 9.0 - std::pow(2.0 + 0.1 * k, 2), 1e-12) << "stage " << k;
  }
}

/// At rest 2 cm inside the keep-out shell of a sphere below (keep-out radius 2.5 m), at the
/// hover input: c against the independent reference, c_1 relaxed to 0 where `fixed`, and
/// every later stage inside (hovering does not leave the shell).
template <class Model>
void expect_stage_one_relaxed(const DiscreteModel<Model>& model, bool fixed) {
  const Sphere sphere{Eigen::Vector3d(0.0, 0.0, -2.48), Eigen::Vector3d::Zero(), 2.0};
  auto problem = make_problem(model, 1);
  EXPECT_EQ(problem.first_stage_fixed(), fixed);
  const typename Model::State x0 = Model::State::Zero();
  problem.set_initial_state(x0);
  ASSERT_EQ(problem.set_obstacles(std::span<const Sphere>(&sphere, 1), 0.0, 0.5), 1);
  const Eigen::VectorXd z = model.model().hover_input().replicate(kHorizon, 1);
  Eigen::VectorXd c(problem.num_constraints());
  problem.constraints(z, c);
  const double stage_one = 2.5 * 2.5 - std::pow(2.48, 2);  // p_1 = p_0 at hover from rest
  EXPECT_NEAR(c(0), fixed ? 0.0 : stage_one, 1e-9);
  const Eigen::VectorXd reference =
      naive_constraints(model, x0, z, std::vector<Sphere>{sphere}, 0.0, 0.5);
  EXPECT_LE((c - reference).lpNorm<Eigen::Infinity>(), 1e-12);
  EXPECT_GT(reference.tail(kHorizon - 1).minCoeff(), 0.0) << "hovering stays inside";
}

// A stage whose position no input changes is data: p_1 = p_0 + ts v_0 with explicit Euler.
// Where it is inside a shell (c_1 > 0 for every z) its constraint reads min(c_1, 0) = 0, so
// the problem keeps a solution; later stages, and stage 1 where u_0 moves p_1 (RK4, the
// double integrator's exact discretisation), are as SPEC 1 states them.
TEST(NmpcProblem, AStageNoInputMovesIsRelaxedToWhereTheStateTakesIt) {
  {
    SCOPED_TRACE("thrust-attitude euler");
    expect_stage_one_relaxed(thrust_attitude(Integrator::Euler), true);
  }
  {
    SCOPED_TRACE("thrust-attitude rk4");
    expect_stage_one_relaxed(thrust_attitude(Integrator::Rk4), false);
  }
  {
    SCOPED_TRACE("double integrator euler");
    expect_stage_one_relaxed(double_integrator(Integrator::Euler), true);
  }
  {
    SCOPED_TRACE("double integrator exact");
    expect_stage_one_relaxed(double_integrator(Integrator::Exact), false);
  }
}

TEST(NmpcProblem, ShiftMultipliersMovesStageKPlusOneToK) {
  auto problem = make_problem(double_integrator(Integrator::Euler), 3);
  const std::vector<Sphere> spheres(3);
  ASSERT_EQ(problem.set_obstacles(spheres, 0.0, 0.5), 3);
  Eigen::VectorXd y(problem.num_constraints());
  for (int k = 1; k <= kHorizon; ++k) {
    for (int j = 0; j < 3; ++j) y(problem.constraint_index(k, j)) = 100.0 * k + j;
  }
  problem.shift_multipliers(y);
  for (int k = 1; k <= kHorizon; ++k) {
    const int source_stage = std::min(k + 1, kHorizon);  // the last stage keeps its own
    for (int j = 0; j < 3; ++j) {
      EXPECT_EQ(y(problem.constraint_index(k, j)), 100.0 * source_stage + j);
    }
  }
}

TEST(NmpcProblem, ShiftInputsMovesStageKPlusOneToKAndRepeatsTheLast) {
  auto problem = make_problem(thrust_attitude(Integrator::Euler), 0);
  Eigen::VectorXd z(problem.num_variables());
  for (int i = 0; i < z.size(); ++i) z(i) = i;
  problem.shift_inputs(z);
  for (int k = 0; k < kHorizon; ++k) {
    const int source_stage = std::min(k + 1, kHorizon - 1);
    for (int i = 0; i < 3; ++i) EXPECT_EQ(z(3 * k + i), 3.0 * source_stage + i);
  }
}

TEST(NmpcProblem, BoundsRepeatTheInputBoundsPerStage) {
  auto problem = make_problem(thrust_attitude(Integrator::Euler), 0);
  ASSERT_EQ(problem.num_variables(), 3 * kHorizon);
  for (int k = 0; k < kHorizon; ++k) {
    EXPECT_EQ(problem.lower_bounds().segment<3>(3 * k), Eigen::Vector3d(5.0, -0.35, -0.35));
    EXPECT_EQ(problem.upper_bounds().segment<3>(3 * k), Eigen::Vector3d(13.5, 0.35, 0.35));
  }
}

TEST(NmpcProblem, SetObstaclesTakesAtMostTheCapacity) {
  auto problem = make_problem(thrust_attitude(Integrator::Euler), 2);
  const std::vector<Sphere> spheres(5);
  EXPECT_EQ(problem.set_obstacles(spheres, 0.0, 0.5), 2);
  EXPECT_EQ(problem.num_constraints(), 2 * kHorizon);
  EXPECT_EQ(problem.max_constraints(), 2 * kHorizon);
  problem.clear_obstacles();
  EXPECT_EQ(problem.num_constraints(), 0);
}

TEST(NmpcProblem, RejectsInvalidSetup) {
  const auto model = thrust_attitude(Integrator::Euler);
  const Eigen::Vector3d lo(5.0, -0.35, -0.35), hi(13.5, 0.35, 0.35);
  EXPECT_THROW(NmpcProblem<ThrustAttitude>(model, 0, test_weights(), lo, hi, 1),
               std::invalid_argument);
  EXPECT_THROW(NmpcProblem<ThrustAttitude>(model, 10, test_weights(), hi, lo, 1),
               std::invalid_argument);
  EXPECT_THROW(NmpcProblem<ThrustAttitude>(model, 10, test_weights(), lo, hi, -1),
               std::invalid_argument);
  CostWeights negative = test_weights();
  negative.velocity = -1.0;
  EXPECT_THROW(NmpcProblem<ThrustAttitude>(model, 10, negative, lo, hi, 1),
               std::invalid_argument);
}

}  // namespace
}  // namespace sidestep

namespace sidestep {
namespace {

// ---- the quadratic model for the (Gauss-)Newton solver ----

/// Records what gauss_newton_model writes (the BoxLqSolver interface it uses) and evaluates
/// the model m(u) itself by simulating the deviations X_k: an implementation independent of
/// BoxLqSolver's.
template <int NX, int NU>
struct RecordedModel {
  using StateMatrix = Eigen::Matrix<double, NX, NX>;
  using InputMatrix = Eigen::Matrix<double, NX, NU>;
  using Cross = Eigen::Matrix<double, NU, NX>;
  using InputWeight = Eigen::Matrix<double, NU, NU>;
  using State = Eigen::Matrix<double, NX, 1>;
  using Input = Eigen::Matrix<double, NU, 1>;
  std::vector<StateMatrix> a, q;
  std::vector<InputMatrix> b;
  std::vector<State> c, q_linear;
  std::vector<Cross> s;
  std::vector<InputWeight> r;
  std::vector<Input> r_linear;
  StateMatrix q_terminal = StateMatrix::Zero();
  State q_terminal_linear = State::Zero();

  explicit RecordedModel(int horizon)
      : a(horizon), q(horizon), b(horizon), c(horizon), q_linear(horizon), s(horizon),
        r(horizon), r_linear(horizon) {}
  void set_stage(int k, const StateMatrix& a_k, const InputMatrix& b_k, const State& c_k,
                 const StateMatrix& q_k, const Cross& s_k, const InputWeight& r_k,
                 const State& q_lin, const Input& r_lin) {
    a[k] = a_k, b[k] = b_k, c[k] = c_k, q[k] = q_k, s[k] = s_k, r[k] = r_k;
    q_linear[k] = q_lin, r_linear[k] = r_lin;
  }
  void set_terminal(const StateMatrix& q_n, const State& q_n_linear) {
    q_terminal = q_n, q_terminal_linear = q_n_linear;
  }
  double value(const Eigen::VectorXd& z) const {
    State x = State::Zero();
    double m = 0.0;
    for (std::size_t k = 0; k < a.size(); ++k) {
      const Input u = z.segment<NU>(NU * static_cast<int>(k));
      m += 0.5 * x.dot(q[k] * x) + u.dot(s[k] * x) + 0.5 * u.dot(r[k] * u) +
           q_linear[k].dot(x) + r_linear[k].dot(u);
      x = a[k] * x + b[k] * u + c[k];
    }
    return m + 0.5 * x.dot(q_terminal * x) + q_terminal_linear.dot(x);
  }
};

/// A thrust-attitude problem from a random state, with random stage targets and three
/// moving spheres near the rollout of the random inputs z (some stages inside them).
struct SpheresCase {
  NmpcProblem<ThrustAttitude> problem;
  ThrustAttitude::State x0;
  Eigen::VectorXd z;
  std::vector<Sphere> spheres;
};
SpheresCase moving_spheres_case(const DiscreteModel<ThrustAttitude>& model, std::mt19937& rng) {
  auto problem = make_problem(model, 3);
  const auto x0 = random_state<ThrustAttitude::State>(rng);
  problem.set_initial_state(x0);
  const auto targets = random_targets(rng);
  for (int k = 0; k <= kHorizon; ++k) problem.set_reference(k, targets[k]);
  Eigen::VectorXd z = random_inputs(problem.lower_bounds(), problem.upper_bounds(), rng);
  auto spheres = spheres_near(simulate(model, x0, z), 3, true, 0.05, 0.05, rng);
  problem.set_obstacles(spheres, kTimeNow, 0.05);
  return {std::move(problem), x0, std::move(z), std::move(spheres)};
}

/// |psi(z + e d) - psi(z) - (m(z + e d) - m(z))| for the model recorded at z.
template <class Problem, class Recorded>
double expansion_error(const Problem& problem, const Recorded& model, const Eigen::VectorXd& z,
                       const Eigen::VectorXd& d, const Eigen::VectorXd& y, double rho, double e) {
  const double psi = problem.augmented_cost(z, y, rho);
  const double psi_step = problem.augmented_cost(z + e * d, y, rho);
  return std::abs(psi_step - psi - (model.value(z + e * d) - model.value(z)));
}

// Without active constraints the thrust-attitude Euler model is Newton's: it agrees with psi
// to third order (the error falls 8x when the step halves), its gradient is grad psi, and it
// writes the gradient the adjoint sweep computes.
TEST(NmpcProblem, ThrustAttitudeEulerModelIsTheSecondOrderExpansion) {
  std::mt19937 rng(71);
  const auto model = thrust_attitude(Integrator::Euler);
  double worst_ratio = 1e300;
  for (int trial = 0; trial < 10; ++trial) {
    auto problem = make_problem(model, 0);
    problem.set_initial_state(random_state<ThrustAttitude::State>(rng));
    const auto targets = random_targets(rng);
    for (int k = 0; k <= kHorizon; ++k) problem.set_reference(k, targets[k]);
    const Eigen::VectorXd z = random_inputs(problem.lower_bounds(), problem.upper_bounds(), rng);
    const Eigen::VectorXd d = random_inputs(-Eigen::VectorXd::Ones(z.size()),
                                            Eigen::VectorXd::Ones(z.size()), rng);
    const Eigen::VectorXd y(0);
    RecordedModel<8, 3> recorded(kHorizon);
    Eigen::VectorXd gradient(z.size()), adjoint(z.size());
    const double psi = problem.gauss_newton_model(z, y, 1.0, gradient, recorded);
    EXPECT_NEAR(psi, problem.augmented_cost_gradient(z, y, 1.0, adjoint), 1e-12 * std::abs(psi));
    EXPECT_LE((gradient - adjoint).norm(), 1e-12 * adjoint.norm());
    // The model's directional derivative at z is grad psi'd (central differences of the
    // quadratic are exact up to rounding).
    const double h = 1e-3;
    const double model_slope = (recorded.value(z + h * d) - recorded.value(z - h * d)) / (2 * h);
    EXPECT_NEAR(model_slope, gradient.dot(d), 1e-7 * std::abs(gradient.dot(d)) + 1e-9);
    const double e1 = expansion_error(problem, recorded, z, d, y, 1.0, 2e-2);
    const double e2 = expansion_error(problem, recorded, z, d, y, 1.0, 1e-2);
    EXPECT_GT(e1 / e2, 6.0) << "second-order agreement would give 4, first-order 2";
    worst_ratio = std::min(worst_ratio, e1 / e2);
  }
  RecordProperty("worst_error_ratio_on_halving", scientific(worst_ratio));
}

// With obstacle terms active the model drops the constraints' own curvature (-2 mu I): it
// still has psi's gradient, and with the double integrator (linear dynamics) and no active
// constraint it is psi exactly.
TEST(NmpcProblem, ModelGradientIsExactWithActiveConstraintsAndExactForLinearDynamics) {
  std::mt19937 rng(72);
  {
    const auto model = thrust_attitude(Integrator::Euler);
    auto [problem, x0, z, spheres] = moving_spheres_case(model, rng);
    const Eigen::VectorXd c = naive_constraints(model, x0, z, spheres, kTimeNow, 0.05);
    const Eigen::VectorXd y = Eigen::VectorXd::Constant(c.size(), 0.5);
    ASSERT_GT(((y + 10.0 * c).array() > 0.0).count(), 0) << "some constraints must be active";
    RecordedModel<8, 3> recorded(kHorizon);
    Eigen::VectorXd gradient(z.size());
    problem.gauss_newton_model(z, y, 10.0, gradient, recorded);
    const Eigen::VectorXd reference = finite_difference_gradient(problem, z, y, 10.0);
    EXPECT_LE((gradient - reference).norm(), 1e-6 * reference.norm());
    const Eigen::VectorXd d = random_inputs(-Eigen::VectorXd::Ones(z.size()),
                                            Eigen::VectorXd::Ones(z.size()), rng);
    const double h = 1e-3;
    const double model_slope = (recorded.value(z + h * d) - recorded.value(z - h * d)) / (2 * h);
    EXPECT_NEAR(model_slope, gradient.dot(d), 1e-7 * std::abs(gradient.dot(d)));
  }
  {
    const auto model = double_integrator(Integrator::Exact);
    auto problem = make_problem(model, 0);
    problem.set_initial_state(random_state<DoubleIntegrator::State>(rng));
    const auto targets = random_targets(rng);
    for (int k = 0; k <= kHorizon; ++k) problem.set_reference(k, targets[k]);
    const Eigen::VectorXd z = random_inputs(problem.lower_bounds(), problem.upper_bounds(), rng);
    const Eigen::VectorXd d = random_inputs(-Eigen::VectorXd::Ones(z.size()),
                                            Eigen::VectorXd::Ones(z.size()), rng);
    RecordedModel<6, 3> recorded(kHorizon);
    Eigen::VectorXd gradient(z.size());
    const Eigen::VectorXd y(0);
    const double psi = problem.gauss_newton_model(z, y, 1.0, gradient, recorded);
    EXPECT_LE(expansion_error(problem, recorded, z, d, y, 1.0, 1.0), 1e-9 * std::abs(psi));
  }
}

/// Every entry the two recorded models hold is the same (==, not within a tolerance).
template <int NX, int NU>
bool same_model(const RecordedModel<NX, NU>& m1, const RecordedModel<NX, NU>& m2) {
  return m1.a == m2.a && m1.b == m2.b && m1.c == m2.c && m1.q == m2.q && m1.s == m2.s &&
         m1.r == m2.r && m1.q_linear == m2.q_linear && m1.r_linear == m2.r_linear &&
         m1.q_terminal == m2.q_terminal && m1.q_terminal_linear == m2.q_terminal_linear;
}

// The Gauss-Newton solver rewrites the model at its iterate after cost evaluations at trial
// points: rewrite_model must write what a fresh gauss_newton_model call at the iterate
// writes, with either curvature, however far the trials were; predicted_states() still
// follows the last evaluation. (With the trials' rollout in place of the iterate's, the
// active spheres, their offsets and the attitudes of the dynamics' curvature would differ.)
TEST(NmpcProblem, RewriteModelIsUndisturbedByCostEvaluationsAtOtherPoints) {
  std::mt19937 rng(73);
  const auto model = thrust_attitude(Integrator::Euler);
  auto [problem, x0, z, spheres] = moving_spheres_case(model, rng);
  const Eigen::VectorXd y = Eigen::VectorXd::Constant(problem.num_constraints(), 0.5);
  const double rho = 10.0;
  Eigen::VectorXd c(problem.num_constraints());
  problem.constraints(z, c);
  ASSERT_GT(((y + rho * c).array() > 0.0).count(), 0) << "some constraints must be active";
  const Eigen::VectorXd trial = random_inputs(problem.lower_bounds(), problem.upper_bounds(), rng);
  const auto trial_states = simulate(model, x0, trial);
  const ModelCurvature curvatures[] = {ModelCurvature::Newton, ModelCurvature::GaussNewton};
  for (const ModelCurvature curvature : curvatures) {
    const ModelCurvature other = curvature == ModelCurvature::Newton
                                     ? ModelCurvature::GaussNewton
                                     : ModelCurvature::Newton;
    RecordedModel<8, 3> fresh(kHorizon), rewritten(kHorizon);
    Eigen::VectorXd gradient(z.size());
    problem.gauss_newton_model(z, y, rho, gradient, fresh, curvature);
    problem.gauss_newton_model(z, y, rho, gradient, rewritten, other);
    problem.augmented_cost(trial, y, rho);
    problem.constraints(trial, c);
    problem.cost(trial);
    for (int k = 0; k <= kHorizon; ++k) {
      EXPECT_LE((problem.predicted_states()[k] - trial_states[k]).norm(),
                1e-12 * (1.0 + trial_states[k].norm()))
          << "stage " << k;
    }
    problem.rewrite_model(z, y, rho, rewritten, curvature);
    EXPECT_TRUE(same_model(fresh, rewritten));
  }
}

// The model rollout takes the roll and pitch functions from the trial rollout where the
// angles are the same (the Gauss-Newton solver's accepted trial) and evaluates them where
// they are not: after evaluations at other points, at points that share the first stages'
// angles with z and at z itself, gauss_newton_model at z writes (==) what a problem that
// saw only z writes, with the same psi and gradient.
TEST(NmpcProblem, ModelAfterTrialRolloutsIsTheModelOfAFreshProblem) {
  std::mt19937 rng(74);
  const auto model = thrust_attitude(Integrator::Euler);
  auto [problem, x0, z, spheres] = moving_spheres_case(model, rng);
  auto fresh_problem = problem;  // no evaluation yet
  const Eigen::VectorXd y = Eigen::VectorXd::Constant(problem.num_constraints(), 0.5);
  const double rho = 10.0;
  // The second half of z's attitude references changed: the first stages' angles are z's.
  Eigen::VectorXd late = z;
  for (int k = kHorizon / 2; k < kHorizon; ++k) {
    late.segment<2>(3 * k + 1) = -late.segment<2>(3 * k + 1);
  }
  const Eigen::VectorXd other = random_inputs(problem.lower_bounds(), problem.upper_bounds(), rng);
  RecordedModel<8, 3> expected(kHorizon);
  Eigen::VectorXd expected_gradient(z.size());
  const double expected_psi =
      fresh_problem.gauss_newton_model(z, y, rho, expected_gradient, expected);
  const Eigen::VectorXd* sequences[][3] = {{&other, &other, &other},  // nothing to reuse
                                           {&other, &late, &late},    // the first stages
                                           {&other, &late, &z},       // every stage
                                           {&z, &other, &z}};         // z's, then overwritten
  for (const auto& sequence : sequences) {
    RecordedModel<8, 3> before(kHorizon), written(kHorizon);
    Eigen::VectorXd gradient(z.size());
    problem.gauss_newton_model(*sequence[0], y, rho, gradient, before);
    problem.augmented_cost(*sequence[1], y, rho);
    problem.augmented_cost(*sequence[2], y, rho);
    const double psi = problem.gauss_newton_model(z, y, rho, gradient, written);
    EXPECT_EQ(psi, expected_psi);
    EXPECT_EQ(gradient, expected_gradient);
    EXPECT_TRUE(same_model(written, expected));
  }
}

}  // namespace
}  // namespace sidestep
