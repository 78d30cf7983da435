// LinearMpc (ocp/linear_mpc.hpp) against references written here from SPEC 1 alone: the
// double integrator's A and B, the cost as a dense least-squares problem in the stacked
// inputs (solved by Eigen's LDLT), the finite-horizon Riccati recursion, the KKT conditions
// of the dense condensed QP, and a dense accelerated projected gradient for the constrained
// case. Then the closed loop on the seed's linear-free scenario.

#include "sidestep/ocp/linear_mpc.hpp"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "../solver/dense_box_qp.hpp"
#include "sidestep/io/scenario_loader.hpp"
#include "sidestep/sim/closed_loop.hpp"

namespace sidestep {
namespace {

// For RecordProperty: std::to_string would print 1e-14 as 0.000000.
std::string scientific(double value) {
  char text[32];
  std::snprintf(text, sizeof text, "%.3e", value);
  return text;
}

using State = LinearMpc::State;
using Input = LinearMpc::Input;
using Matrix6 = Eigen::Matrix<double, 6, 6>;
using Matrix63 = Eigen::Matrix<double, 6, 3>;

// SPEC 1: euler A = [I, ts I; 0, I], B = [0; ts I]; exact B = [ts^2/2 I; ts I].
void spec_matrices(Integrator integrator, double ts, Matrix6& a, Matrix63& b) {
  a.setIdentity();
  a.topRightCorner<3, 3>() = ts * Eigen::Matrix3d::Identity();
  b.setZero();
  if (integrator == Integrator::Exact) b.topRows<3>() = 0.5 * ts * ts * Eigen::Matrix3d::Identity();
  b.bottomRows<3>() = ts * Eigen::Matrix3d::Identity();
}

// The OCP of SPEC 1 in the stacked inputs U = [u_0; ...; u_{N-1}] (3N):
//   J(U) = 1/2 U'HU + c'U + const, with the state prediction X = Phi x0 + Gamma U.
// hessian (3N x 3N), linear, lo, hi (3N) for the dense reference solver.
struct DenseMpc : test::DenseBoxQp {
  Matrix6 a;
  Matrix63 b;
};

DenseMpc dense_mpc(const LinearMpcParams& p, const State& x0, const Eigen::Vector3d& target) {
  const int n = p.horizon;
  DenseMpc d;
  spec_matrices(p.integrator, p.sample_time, d.a, d.b);
  // Rows of the weighted residual: sqrt(w) (x_k - x*) for k = 1..N and sqrt(r) u_k; the
  // k = 0 stage does not depend on U.
  const int rows = 6 * n + 3 * n;
  Eigen::MatrixXd m = Eigen::MatrixXd::Zero(rows, 3 * n);
  Eigen::VectorXd offset = Eigen::VectorXd::Zero(rows);  // residual at U = 0
  State reference = State::Zero();
  reference.head<3>() = target;
  std::vector<Matrix63> response(static_cast<std::size_t>(n));  // dx_k / du_j = A^(k-1-j) B
  State free_state = x0;
  for (int k = 1; k <= n; ++k) {
    free_state = (d.a * free_state).eval();
    const bool last = k == n;
    const double wp = std::sqrt(last ? p.weights.terminal_position : p.weights.position);
    const double wv = std::sqrt(last ? p.weights.terminal_velocity : p.weights.velocity);
    State weight;
    weight << wp, wp, wp, wv, wv, wv;
    Matrix6 power = Matrix6::Identity();  // A^(k-1-j), j from k-1 down to 0
    for (int j = k - 1; j >= 0; --j) {
      m.block(6 * (k - 1), 3 * j, 6, 3) = weight.asDiagonal() * (power * d.b);
      power = (d.a * power).eval();
    }
    offset.segment(6 * (k - 1), 6) = weight.asDiagonal() * (free_state - reference);
  }
  for (int k = 0; k < n; ++k) {
    m.block(6 * n + 3 * k, 3 * k, 3, 3) = std::sqrt(p.weights.input) * Eigen::Matrix3d::Identity();
  }
  // J = ||M U + offset||^2 (+ const): H = 2 M'M, c = 2 M' offset.
  d.hessian = 2.0 * m.transpose() * m;
  d.linear = 2.0 * m.transpose() * offset;
  d.lo.resize(3 * n);
  d.hi.resize(3 * n);
  for (int k = 0; k < n; ++k) {
    d.lo.segment(3 * k, 3) = p.input_min;
    d.hi.segment(3 * k, 3) = p.input_max;
  }
  return d;
}

// ||U - P(U - grad J(U))||_inf with the dense gradient HU + c.
double dense_kkt_residual(const DenseMpc& d, const Eigen::VectorXd& u) {
  return test::projected_gradient_residual(d, u);
}

// The dense reference solver (tests/solver/dense_box_qp.hpp), to a residual of 1e-13.
Eigen::VectorXd solve_by_projected_gradient(const DenseMpc& d, double* residual_out) {
  return test::solve_by_projected_gradient(d, 2000000, residual_out);
}

Eigen::VectorXd stacked(const std::vector<Input>& u) {
  Eigen::VectorXd v(3 * static_cast<Eigen::Index>(u.size()));
  for (std::size_t k = 0; k < u.size(); ++k) v.segment(3 * static_cast<Eigen::Index>(k), 3) = u[k];
  return v;
}

// Every planned input inside the box, exactly (no tolerance).
bool plan_within_bounds(const LinearMpc& mpc) {
  for (const Input& u : mpc.planned_inputs()) {
    if ((u.array() < mpc.params().input_min.array()).any() ||
        (u.array() > mpc.params().input_max.array()).any()) {
      return false;
    }
  }
  return true;
}

// The predicted states are the SPEC dynamics applied to the planned inputs.
double plan_dynamics_error(const LinearMpc& mpc, const State& x0) {
  Matrix6 a;
  Matrix63 b;
  spec_matrices(mpc.params().integrator, mpc.params().sample_time, a, b);
  const auto& x = mpc.planned_states();
  double error = (x.front() - x0).cwiseAbs().maxCoeff();
  for (std::size_t k = 0; k + 1 < x.size(); ++k) {
    error = std::max(error, (x[k + 1] - (a * x[k] + b * mpc.planned_inputs()[k])).cwiseAbs().maxCoeff());
  }
  return error;
}

struct RandomCase {
  LinearMpcParams params;
  State x0;
  Eigen::Vector3d target;
};

// Horizon 1..50, ts 0.05..0.5 s, either integrator, weights in [0, 5] (the input weight
// sometimes 0), bounds 0.05..2 m/s^2 that bind for a start a few metres away, sometimes
// asymmetric.
RandomCase random_case(std::mt19937& rng, bool bounded) {
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  RandomCase c;
  LinearMpcParams& p = c.params;
  p.horizon = 1 + static_cast<int>(uniform(rng) * 50.0);
  p.sample_time = 0.05 + 0.45 * uniform(rng);
  p.integrator = uniform(rng) < 0.5 ? Integrator::Euler : Integrator::Exact;
  p.weights.position = 5.0 * uniform(rng);
  p.weights.velocity = 5.0 * uniform(rng);
  p.weights.input = uniform(rng) < 0.15 ? 0.0 : 0.01 + 2.0 * uniform(rng);
  p.weights.terminal_position = 5.0 * uniform(rng);
  p.weights.terminal_velocity = 5.0 * uniform(rng);
  for (int i = 0; i < 3; ++i) {
    if (bounded) {
      p.input_max(i) = 0.05 + 2.0 * uniform(rng);
      p.input_min(i) = uniform(rng) < 0.7 ? -p.input_max(i) : -(0.05 + 2.0 * uniform(rng));
    } else {
      p.input_max(i) = 1e6;
      p.input_min(i) = -1e6;
    }
  }
  for (int i = 0; i < 6; ++i) c.x0(i) = (i < 3 ? 10.0 : 2.0) * (2.0 * uniform(rng) - 1.0);
  for (int i = 0; i < 3; ++i) c.target(i) = 5.0 * (2.0 * uniform(rng) - 1.0);
  return c;
}

TEST(LinearMpc, QpDataAreTheSpecMatricesForBothIntegrators) {
  for (Integrator integrator : {Integrator::Euler, Integrator::Exact}) {
    LinearMpcParams p;
    p.integrator = integrator;
    p.sample_time = 0.3;
    p.weights = {1.5, 0.5, 0.25, 4.0, 2.0};
    const LinearMpc mpc(p);
    Matrix6 a;
    Matrix63 b;
    spec_matrices(integrator, 0.3, a, b);
    EXPECT_LE((mpc.qp_problem().a - a).cwiseAbs().maxCoeff(), 1e-15) << to_string(integrator);
    EXPECT_LE((mpc.qp_problem().b - b).cwiseAbs().maxCoeff(), 1e-15) << to_string(integrator);
    // The solver's 1/2-form weights are twice the SPEC's.
    Eigen::Matrix<double, 6, 1> stage, terminal;
    stage << 3.0, 3.0, 3.0, 1.0, 1.0, 1.0;
    terminal << 8.0, 8.0, 8.0, 4.0, 4.0, 4.0;
    EXPECT_EQ(mpc.qp_problem().q, Matrix6(stage.asDiagonal()));
    EXPECT_EQ(mpc.qp_problem().q_terminal, Matrix6(terminal.asDiagonal()));
    EXPECT_EQ(mpc.qp_problem().r, Eigen::Matrix3d(0.5 * Eigen::Matrix3d::Identity()));
  }
}

// With bounds that never bind, the plan is the unconstrained minimiser: the dense
// least-squares solution, for both integrators.
TEST(LinearMpc, UnconstrainedPlanEqualsTheDenseLeastSquaresSolution) {
  std::mt19937 rng(7);
  int exact_cases = 0;
  for (int trial = 0; trial < 40; ++trial) {
    RandomCase c = random_case(rng, false);
    c.params.weights.input = std::max(c.params.weights.input, 0.05);  // unregularised R
    exact_cases += c.params.integrator == Integrator::Exact ? 1 : 0;
    LinearMpc mpc(c.params);
    const LinearMpc::Result result = mpc.solve(c.x0, c.target);
    ASSERT_EQ(result.status, SolverStatus::Converged) << "trial " << trial;
    const DenseMpc d = dense_mpc(c.params, c.x0, c.target);
    const Eigen::VectorXd reference = d.hessian.ldlt().solve(-d.linear);
    const Eigen::VectorXd plan = stacked(mpc.planned_inputs());
    EXPECT_LE((plan - reference).cwiseAbs().maxCoeff(), 1e-9 * std::max(1.0, reference.cwiseAbs().maxCoeff()))
        << "trial " << trial;
    EXPECT_EQ(result.u, mpc.planned_inputs().front());
    EXPECT_LE(plan_dynamics_error(mpc, c.x0), 1e-12 * (1.0 + c.x0.cwiseAbs().maxCoeff()));
  }
  EXPECT_GE(exact_cases, 10);
}

// The unconstrained plan is the finite-horizon LQR feedback in error coordinates
// e = x - [p*; 0] (an equilibrium of both discretisations): P_N = diag(qN, qvN),
// K_k = -(R + B'P_{k+1}B)^{-1} B'P_{k+1}A, P_k = Q + A'P_{k+1}(A + B K_k), u_k = K_k e_k.
TEST(LinearMpc, UnconstrainedPlanEqualsTheFiniteHorizonRiccatiFeedback) {
  for (Integrator integrator : {Integrator::Euler, Integrator::Exact}) {
    LinearMpcParams p;
    p.horizon = 30;
    p.sample_time = 0.2;
    p.integrator = integrator;
    p.weights = {1.0, 0.5, 0.3, 2.0, 1.0};
    p.input_min.setConstant(-1e6);
    p.input_max.setConstant(1e6);
    Matrix6 a;
    Matrix63 b;
    spec_matrices(integrator, p.sample_time, a, b);
    auto block = [](double position, double velocity) {
      Eigen::Matrix<double, 6, 1> diagonal;
      diagonal << position, position, position, velocity, velocity, velocity;
      return Matrix6(diagonal.asDiagonal());
    };
    const Matrix6 q = block(p.weights.position, p.weights.velocity);
    const Eigen::Matrix3d r = p.weights.input * Eigen::Matrix3d::Identity();
    std::vector<Eigen::Matrix<double, 3, 6>> gains(static_cast<std::size_t>(p.horizon));
    Matrix6 cost = block(p.weights.terminal_position, p.weights.terminal_velocity);
    for (int k = p.horizon - 1; k >= 0; --k) {
      const Eigen::Matrix<double, 3, 6> gain =
          -(r + b.transpose() * cost * b).ldlt().solve(b.transpose() * cost * a);
      gains[static_cast<std::size_t>(k)] = gain;
      cost = (q + a.transpose() * cost * (a + b * gain)).eval();
      cost = (0.5 * (cost + cost.transpose())).eval();
    }
    State x0;
    x0 << 6.0, 3.0, 5.0, 0.6241, 0.6791, 0.3955;
    const Eigen::Vector3d target(1.0, -2.0, 0.5);
    LinearMpc mpc(p);
    ASSERT_EQ(mpc.solve(x0, target).status, SolverStatus::Converged);
    State error = x0;
    error.head<3>() -= target;
    for (int k = 0; k < p.horizon; ++k) {
      const Input u = gains[static_cast<std::size_t>(k)] * error;
      EXPECT_LE((mpc.planned_inputs()[static_cast<std::size_t>(k)] - u).cwiseAbs().maxCoeff(), 1e-10)
          << to_string(integrator) << " stage " << k;
      error = (a * error + b * u).eval();
    }
  }
}

// Random constrained instances: the dense KKT conditions hold to 1e-8 at the plan, the
// solver's own residual agrees with the dense one, the plan never leaves the box, and the
// predicted states follow the SPEC dynamics.
TEST(LinearMpc, RandomConstrainedInstancesSatisfyTheDenseKktConditionsWithinOneEMinusEight) {
  std::mt19937 rng(17);
  int with_active = 0, with_free = 0;
  double worst = 0.0;
  for (int trial = 0; trial < 200; ++trial) {
    const RandomCase c = random_case(rng, true);
    LinearMpc mpc(c.params);
    const LinearMpc::Result result = mpc.solve(c.x0, c.target);
    ASSERT_EQ(result.status, SolverStatus::Converged) << "trial " << trial;
    const DenseMpc d = dense_mpc(c.params, c.x0, c.target);
    const Eigen::VectorXd plan = stacked(mpc.planned_inputs());
    const double residual = dense_kkt_residual(d, plan);
    EXPECT_LE(residual, 1e-8) << "trial " << trial << " N " << c.params.horizon;
    EXPECT_LE(result.kkt_residual, 1e-8);
    EXPECT_TRUE(plan_within_bounds(mpc)) << "trial " << trial;
    EXPECT_LE(plan_dynamics_error(mpc, c.x0), 1e-12 * (1.0 + c.x0.cwiseAbs().maxCoeff()));
    worst = std::max(worst, residual);
    bool active = false, free = false;
    for (Eigen::Index j = 0; j < plan.size(); ++j) {
      const bool on_bound = plan(j) == d.lo(j) || plan(j) == d.hi(j);
      active = active || on_bound;
      free = free || !on_bound;
    }
    with_active += active ? 1 : 0;
    with_free += free ? 1 : 0;
  }
  EXPECT_GE(with_active, 150) << "the bounds must bind in most instances";
  EXPECT_GE(with_free, 150);
  RecordProperty("worst_dense_kkt", scientific(worst));
}

// The constrained plan is the minimiser the dense accelerated projected gradient finds.
TEST(LinearMpc, ConstrainedPlanMatchesDenseAcceleratedProjectedGradient) {
  std::mt19937 rng(23);
  for (int trial = 0; trial < 15; ++trial) {
    RandomCase c = random_case(rng, true);
    c.params.horizon = 2 + trial % 12;  // keeps the dense reference cheap
    c.params.weights.input = std::max(c.params.weights.input, 0.05);
    LinearMpc mpc(c.params);
    ASSERT_EQ(mpc.solve(c.x0, c.target).status, SolverStatus::Converged);
    const DenseMpc d = dense_mpc(c.params, c.x0, c.target);
    double reference_residual = 1.0;
    const Eigen::VectorXd reference = solve_by_projected_gradient(d, &reference_residual);
    ASSERT_LE(reference_residual, 1e-11) << "the reference did not converge, trial " << trial;
    // Strong convexity turns the residuals into a distance bound; 1e-7 is far above both.
    EXPECT_LE((stacked(mpc.planned_inputs()) - reference).cwiseAbs().maxCoeff(), 1e-7) << "trial " << trial;
  }
}

// Receding horizon from one start: each warm-started step gives the same plan as a cold
// solve of the same problem, inside the bounds, and the warm starts save iterations.
TEST(LinearMpc, WarmStartedStepsGiveTheColdAnswerInFewerIterations) {
  for (Integrator integrator : {Integrator::Euler, Integrator::Exact}) {
    LinearMpcParams p;  // the seed's linear-free weights and bounds
    p.integrator = integrator;
    p.weights = {1.0, 1.0, 1.0, 1.0, 1.0};
    p.horizon = 20;
    LinearMpc warm(p), cold(p);
    Matrix6 a;
    Matrix63 b;
    spec_matrices(integrator, p.sample_time, a, b);
    State x;
    x << 6.0, 3.0, 5.0, 0.6241, 0.6791, 0.3955;
    const Eigen::Vector3d target = Eigen::Vector3d::Zero();
    int warm_total = 0, cold_total = 0;
    for (int step = 0; step < 300; ++step) {  // 60 s, as the seed's flight
      const LinearMpc::Result w = warm.solve(x, target);
      cold.reset();
      const LinearMpc::Result c = cold.solve(x, target);
      ASSERT_EQ(w.status, SolverStatus::Converged);
      ASSERT_EQ(c.status, SolverStatus::Converged);
      EXPECT_LE((stacked(warm.planned_inputs()) - stacked(cold.planned_inputs())).cwiseAbs().maxCoeff(), 1e-9);
      EXPECT_TRUE(plan_within_bounds(warm));
      warm_total += w.iterations;
      cold_total += c.iterations;
      x = (a * x + b * w.u).eval();
    }
    EXPECT_LT(warm_total, cold_total) << to_string(integrator);
    EXPECT_LE(x.head<3>().norm(), 0.05) << "the loop converges to the target";
    RecordProperty(std::string("warm_iterations_") + std::string(to_string(integrator)), warm_total);
    RecordProperty(std::string("cold_iterations_") + std::string(to_string(integrator)), cold_total);
  }
}

// A budget of one Newton step still returns an input inside the bounds.
TEST(LinearMpc, IterationBudgetCutShortStillRespectsTheBounds) {
  std::mt19937 rng(29);
  int cut_short = 0;
  for (int trial = 0; trial < 30; ++trial) {
    RandomCase c = random_case(rng, true);
    c.params.max_iterations = 1;
    LinearMpc mpc(c.params);
    const LinearMpc::Result result = mpc.solve(c.x0, c.target);
    ASSERT_TRUE(result.status == SolverStatus::Converged || result.status == SolverStatus::MaxIterations);
    cut_short += result.status == SolverStatus::MaxIterations ? 1 : 0;
    EXPECT_TRUE(plan_within_bounds(mpc));
    EXPECT_TRUE((result.u.array() >= c.params.input_min.array()).all() &&
                (result.u.array() <= c.params.input_max.array()).all());
  }
  EXPECT_GE(cut_short, 5);
}

TEST(LinearMpc, NonFiniteStateFallsBackToTheBoxedZeroInputAndRecovers) {
  LinearMpcParams p;
  p.input_min = Eigen::Vector3d(0.1, -1.0, -1.0);  // zero acceleration infeasible on axis 0
  p.input_max = Eigen::Vector3d(1.0, 1.0, 1.0);
  LinearMpc mpc(p);
  State x = State::Zero();
  x(2) = std::numeric_limits<double>::quiet_NaN();
  const LinearMpc::Result fallback = mpc.solve(x, Eigen::Vector3d::Zero());
  EXPECT_EQ(fallback.status, SolverStatus::Fallback);
  EXPECT_EQ(fallback.u, Eigen::Vector3d(0.1, 0.0, 0.0));
  EXPECT_EQ(mpc.solve(State::Zero(), Eigen::Vector3d(1.0, 1.0, 1.0)).status, SolverStatus::Converged);
  EXPECT_EQ(mpc.solve(State::Zero(), Eigen::Vector3d(1.0, std::nan(""), 1.0)).status, SolverStatus::Fallback);
}

TEST(LinearMpc, InvalidParamsThrowAtSetup) {
  const LinearMpcParams good;
  EXPECT_NO_THROW(LinearMpc{good});
  auto expect_throw = [&](auto change) {
    LinearMpcParams p = good;
    change(p);
    EXPECT_THROW(LinearMpc{p}, std::invalid_argument);
  };
  expect_throw([](LinearMpcParams& p) { p.horizon = 0; });
  expect_throw([](LinearMpcParams& p) { p.sample_time = 0.0; });
  expect_throw([](LinearMpcParams& p) { p.sample_time = std::nan(""); });
  expect_throw([](LinearMpcParams& p) { p.integrator = Integrator::Rk4; });
  expect_throw([](LinearMpcParams& p) { p.weights.velocity = -1.0; });
  expect_throw([](LinearMpcParams& p) { p.weights.terminal_position = INFINITY; });
  expect_throw([](LinearMpcParams& p) { p.input_min(1) = 3.0; });
  expect_throw([](LinearMpcParams& p) { p.input_max(2) = INFINITY; });
  expect_throw([](LinearMpcParams& p) { p.tolerance = -1.0; });
  expect_throw([](LinearMpcParams& p) { p.max_iterations = 0; });
}

// The seed's linear-free flight (SPEC 3.1) as `sidestep run` flies it: reaches the 0.05 m
// ball and ends in it, never commands an input outside the box, every step converged.
TEST(LinearMpc, LinearFreeScenarioReachesTheTargetWithinBoundsEveryStepConverged) {
  const Scenario s = load_scenario(std::string(SIDESTEP_SOURCE_DIR) + "/scenarios/linear-free.yaml");
  ASSERT_EQ(s.controller.type, ControllerKind::LinearMpc);
  const RunResult run = simulate(s);
  ASSERT_EQ(static_cast<int>(run.log.steps.size()), s.steps());
  EXPECT_TRUE(run.summary.reached);
  EXPECT_LE(run.summary.final_position_error, 0.05);
  EXPECT_EQ(run.summary.input_bound_violations, 0);
  EXPECT_EQ(run.summary.steps_not_converged, 0);
  int outside = 0, not_converged = 0;
  for (const StepRecord& row : run.log.steps) {
    outside += (row.u.array() < s.controller.input_min.array()).any() ||
                       (row.u.array() > s.controller.input_max.array()).any()
                   ? 1
                   : 0;
    not_converged += row.status == SolverStatus::Converged ? 0 : 1;
  }
  EXPECT_EQ(outside, 0);
  EXPECT_EQ(not_converged, 0);
  EXPECT_LE((run.log.steps.back().position - s.target_position).norm(), 0.05);
  // The inputs saturate early on (the bounds matter in this flight).
  const StepRecord& first = run.log.steps.front();
  EXPECT_TRUE(((first.u - s.controller.input_min).cwiseAbs().array() < 1e-12).any() ||
              ((first.u - s.controller.input_max).cwiseAbs().array() < 1e-12).any());
}

}  // namespace
}  // namespace sidestep
