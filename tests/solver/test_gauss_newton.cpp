// The (Gauss-)Newton inner solver on the NMPC's problem, against PANOC (an independent
// first-order method) run to a tight tolerance on the same problems: the same minimiser,
// the KKT residual recomputed here from the adjoint gradient, the box held, quadratic
// convergence near the solution; and with obstacles, through the ALM, the same constrained
// plan as the ALM around PANOC. Also: budgets, non-finite data and a bad box end a solve
// with the right status.

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "sidestep/model/discrete_model.hpp"
#include "sidestep/model/thrust_attitude.hpp"
#include "sidestep/ocp/nmpc_problem.hpp"
#include "sidestep/solver/alm.hpp"
#include "sidestep/solver/gauss_newton.hpp"
#include "sidestep/solver/panoc.hpp"

namespace sidestep {
namespace {

using Problem = NmpcProblem<ThrustAttitude>;
using Solver = GaussNewtonSolver<ThrustAttitude::kNx, ThrustAttitude::kNu>;
static_assert(GaussNewtonProblem<Problem>);
static_assert(GaussNewtonProblem<NmpcProblem<DoubleIntegrator>>);

constexpr int kHorizon = 20;

std::string scientific(double value) {
  char text[32];
  std::snprintf(text, sizeof text, "%.2e", value);
  return text;
}

/// The seed's weights (no input weight: the degenerate case) or all weights non-zero.
CostWeights weights(bool seed) {
  CostWeights w;
  w.position = 3.0;
  w.terminal_position = 10.0;
  if (!seed) {
    w.velocity = 0.3;
    w.input = 0.1;
    w.terminal_velocity = 1.0;
  }
  return w;
}

Problem make_problem(bool seed_weights, int max_spheres, int horizon = kHorizon) {
  return Problem(DiscreteModel<ThrustAttitude>(ThrustAttitude{}, Integrator::Euler, 0.05),
                 horizon, weights(seed_weights), Eigen::Vector3d(5.0, -0.35, -0.35),
                 Eigen::Vector3d(13.5, 0.35, 0.35), max_spheres);
}

/// A flight-like state: p within 6 m of the origin, |v| up to ~2 m/s, attitude up to 1 rad
/// (the seed starts at roll 1, pitch 0.5), and a target up to 12 m away.
void random_case(std::mt19937& rng, Problem& problem) {
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  ThrustAttitude::State x;
  for (int i = 0; i < 8; ++i) x(i) = unit(rng);
  x.head<3>() *= 6.0;
  x.segment<3>(3) *= 1.2;
  x.tail<2>() *= 1.0;
  problem.set_initial_state(x);
  // One draw per statement: the order of draws in one call's arguments is unspecified, and
  // another compiler would test another instance.
  Eigen::Vector3d target;
  for (int i = 0; i < 3; ++i) target(i) = unit(rng);
  problem.set_reference(target.cwiseProduct(Eigen::Vector3d(12.0, 12.0, 5.0)));
}

Eigen::VectorXd hover_plan(const Problem& problem) {
  Eigen::VectorXd z(problem.num_variables());
  for (int k = 0; k < problem.horizon(); ++k) {
    z.segment<3>(3 * k) = problem.model().model().hover_input();
  }
  return z;
}

double projected_gradient_residual(const Problem& problem, const Eigen::VectorXd& z) {
  Eigen::VectorXd g(z.size());
  const Eigen::VectorXd y(0);
  problem.augmented_cost_gradient(z, y, 1.0, g);
  const Eigen::VectorXd projected =
      (z - g).cwiseMax(problem.lower_bounds()).cwiseMin(problem.upper_bounds());
  return (z - projected).cwiseAbs().maxCoeff();
}

struct Objective {  // psi with no constraints, for PANOC
  const Problem& problem;
  double cost(ConstVectorRef z) const { return problem.cost(z); }
  double cost_gradient(ConstVectorRef z, VectorRef g) const {
    const Eigen::VectorXd y(0);
    return problem.augmented_cost_gradient(z, y, 1.0, g);
  }
};

// From hover, on random flight-like cases with both weight sets: Converged to 1e-8, in the
// box, the residual recomputed here, and the cost PANOC reaches with 100000 iterations to a
// 1e-7 residual (Newton's is not higher than PANOC's by more than rounding).
TEST(GaussNewton, MatchesPanocOnRandomUnconstrainedCases) {
  std::mt19937 rng(5);
  int max_iterations = 0, saturated_cases = 0;
  double worst_gap = 0.0;
  for (int trial = 0; trial < 24; ++trial) {
    const bool seed = trial % 2 == 0;
    Problem problem = make_problem(seed, 0);
    random_case(rng, problem);
    Solver solver(kHorizon);
    Eigen::VectorXd z = hover_plan(problem);
    const Eigen::VectorXd y(0);
    const PanocStats stats = solver.solve(problem, y, 1.0, z, PanocLimits{1e-8, 500, 10.0});
    ASSERT_EQ(stats.status, SolverStatus::Converged)
        << "trial " << trial << ": " << stats.iterations << " iterations, residual "
        << stats.residual << ", cost " << stats.cost << ", rejected "
        << stats.line_search_backtracks;
    EXPECT_TRUE((z.array() >= problem.lower_bounds().array()).all());
    EXPECT_TRUE((z.array() <= problem.upper_bounds().array()).all());
    EXPECT_LE(projected_gradient_residual(problem, z), 1e-8);
    max_iterations = std::max(max_iterations, stats.iterations);
    if (((z.array() == problem.lower_bounds().array()) ||
         (z.array() == problem.upper_bounds().array())).any()) {
      ++saturated_cases;
    }

    PanocParams panoc_params;
    PanocSolver panoc(problem.num_variables(), panoc_params);
    Eigen::VectorXd w = hover_plan(problem);
    const PanocStats reference = panoc.solve(Objective{problem}, problem.lower_bounds(),
                                             problem.upper_bounds(), w,
                                             PanocLimits{1e-7, 100000, 60.0});
    ASSERT_EQ(reference.status, SolverStatus::Converged) << "trial " << trial;
    const double f = problem.cost(z), f_ref = problem.cost(w);
    const double gap = (f - f_ref) / std::max(1.0, std::abs(f_ref));
    EXPECT_LE(gap, 1e-9) << "trial " << trial << ": " << f << " vs PANOC " << f_ref;
    worst_gap = std::max(worst_gap, gap);
  }
  EXPECT_GE(saturated_cases, 4) << "the input bounds must bind in some cases";
  RecordProperty("max_iterations", max_iterations);
  RecordProperty("worst_cost_gap_over_panoc", scientific(worst_gap));
}

// The QPs stop at the solve's tolerance (qp_tolerance_fraction 1, the default) instead of
// solving exactly (0): inexact Newton steps, with the solve's own stopping test unchanged.
// On random cases with both weight sets (the seed's zero input weight: bang-bang plans) at the
// NMPC's tolerance, both end Converged with the projected gradient, recomputed here, within
// the tolerance, and at the same cost to well within what that residual allows.
TEST(GaussNewton, InexactQpsEndWithinTheSolvesToleranceAtTheExactQpsCost) {
  std::mt19937 rng(17);
  constexpr double kTolerance = 1e-5;
  double worst_gap = 0.0;
  for (int trial = 0; trial < 16; ++trial) {
    const bool seed = trial % 2 == 0;
    Problem problem = make_problem(seed, 0);
    random_case(rng, problem);
    const Eigen::VectorXd y(0);
    double costs[2] = {0.0, 0.0};
    for (const double fraction : {1.0, 0.0}) {
      GaussNewtonParams params;
      params.qp_tolerance_fraction = fraction;
      Solver solver(kHorizon, params);
      Eigen::VectorXd z = hover_plan(problem);
      const PanocStats stats = solver.solve(problem, y, 1.0, z, PanocLimits{kTolerance, 500, 10.0});
      ASSERT_EQ(stats.status, SolverStatus::Converged) << "trial " << trial << ", fraction " << fraction;
      EXPECT_LE(projected_gradient_residual(problem, z), kTolerance)
          << "trial " << trial << ", fraction " << fraction;
      EXPECT_TRUE((z.array() >= problem.lower_bounds().array()).all());
      EXPECT_TRUE((z.array() <= problem.upper_bounds().array()).all());
      costs[fraction == 0.0 ? 1 : 0] = problem.cost(z);
    }
    const double gap = std::abs(costs[0] - costs[1]) / std::max(1.0, std::abs(costs[1]));
    EXPECT_LE(gap, 1e-6) << "trial " << trial << ": " << costs[0] << " vs exact QPs " << costs[1];
    worst_gap = std::max(worst_gap, gap);
  }
  RecordProperty("worst_cost_gap", scientific(worst_gap));
}

// Started near a solution (one solve, then a perturbation of 1e-3 per input), it converges
// back to a 1e-10 residual in a few iterations (QP solves, the retries with more damping
// included); the Gauss-Newton model without the dynamics' curvature converged linearly and
// needed hundreds on such problems.
TEST(GaussNewton, ReconvergesFromAPerturbedSolutionInAFewIterations) {
  std::mt19937 rng(9);
  for (int trial = 0; trial < 6; ++trial) {
    Problem problem = make_problem(false, 0);
    random_case(rng, problem);
    Solver solver(kHorizon);
    Eigen::VectorXd z = hover_plan(problem);
    const Eigen::VectorXd y(0);
    ASSERT_EQ(solver.solve(problem, y, 1.0, z, PanocLimits{1e-10, 500, 10.0}).status,
              SolverStatus::Converged);
    std::normal_distribution<double> noise(0.0, 1e-3);
    for (int i = 0; i < z.size(); ++i) z(i) += noise(rng);
    z = z.cwiseMax(problem.lower_bounds()).cwiseMin(problem.upper_bounds());
    const PanocStats stats = solver.solve(problem, y, 1.0, z, PanocLimits{1e-10, 500, 10.0});
    EXPECT_EQ(stats.status, SolverStatus::Converged);
    EXPECT_LE(stats.iterations, 20) << "trial " << trial;  // 13..17 measured
  }
}

/// The NMPC problem, recording every model the solver asks for: its curvature, the iterate
/// and the solver's damping at that moment.
struct ModelRecorder {
  static constexpr int kNx = Problem::kNx;
  static constexpr int kNu = Problem::kNu;
  struct Call {
    ModelCurvature curvature;
    Eigen::VectorXd z;
    double damping;
  };
  const Problem& problem;
  const Solver& solver;
  mutable std::vector<Call> calls;

  int num_variables() const { return problem.num_variables(); }
  int num_constraints() const { return problem.num_constraints(); }
  int horizon() const { return problem.horizon(); }
  ConstVectorRef lower_bounds() const { return problem.lower_bounds(); }
  ConstVectorRef upper_bounds() const { return problem.upper_bounds(); }
  double augmented_cost(ConstVectorRef z, ConstVectorRef y, double rho) const {
    return problem.augmented_cost(z, y, rho);
  }
  double augmented_cost_gradient(ConstVectorRef z, ConstVectorRef y, double rho,
                                 VectorRef g) const {
    return problem.augmented_cost_gradient(z, y, rho, g);
  }
  void constraints(ConstVectorRef z, VectorRef c) const { problem.constraints(z, c); }
  template <class Qp>
  double gauss_newton_model(ConstVectorRef z, ConstVectorRef y, double rho, VectorRef grad,
                            Qp& qp, ModelCurvature curvature) const {
    calls.push_back({curvature, z, solver.damping()});
    return problem.gauss_newton_model(z, y, rho, grad, qp, curvature);
  }
  template <class Qp>
  void rewrite_model(ConstVectorRef z, ConstVectorRef y, double rho, Qp& qp,
                     ModelCurvature curvature) const {
    calls.push_back({curvature, z, solver.damping()});
    problem.rewrite_model(z, y, rho, qp, curvature);
  }
};
static_assert(GaussNewtonProblem<ModelRecorder>);

// Where Newton's damped model is not convex (the seed's weights from hover: the costates
// are large at the first iterates), the same iterate is tried with Gauss-Newton's model at
// the same damping before the damping grows; an accepted step returns to Newton's model.
// The solves still converge to the projected-gradient tolerance.
TEST(GaussNewton, ANonConvexNewtonModelIsRetriedWithGaussNewtonsAtTheSameDamping) {
  std::mt19937 rng(17);
  int fallbacks = 0;
  for (int trial = 0; trial < 8; ++trial) {
    Problem problem = make_problem(true, 0);
    random_case(rng, problem);
    Solver solver(kHorizon);
    const ModelRecorder recorder{problem, solver, {}};
    Eigen::VectorXd z = hover_plan(problem);
    const Eigen::VectorXd y(0);
    const PanocStats stats = solver.solve(recorder, y, 1.0, z, PanocLimits{1e-8, 500, 10.0});
    ASSERT_EQ(stats.status, SolverStatus::Converged) << "trial " << trial;
    EXPECT_LE(projected_gradient_residual(problem, z), 1e-8);
    const auto& calls = recorder.calls;
    ASSERT_FALSE(calls.empty());
    EXPECT_EQ(calls.front().curvature, ModelCurvature::Newton);
    for (std::size_t i = 1; i < calls.size(); ++i) {
      if (calls[i].curvature != ModelCurvature::GaussNewton) continue;
      ++fallbacks;
      // Right after Newton's model at the same iterate, with no more damping.
      EXPECT_EQ(calls[i - 1].curvature, ModelCurvature::Newton) << "trial " << trial;
      EXPECT_EQ(calls[i - 1].z, calls[i].z) << "trial " << trial;
      EXPECT_EQ(calls[i - 1].damping, calls[i].damping) << "trial " << trial;
      // Then Newton's again: at a new iterate (accepted) or at this one with more damping.
      if (i + 1 < calls.size()) {
        EXPECT_EQ(calls[i + 1].curvature, ModelCurvature::Newton) << "trial " << trial;
      }
    }
  }
  EXPECT_GT(fallbacks, 0) << "no case met a non-convex Newton model";
  RecordProperty("gauss_newton_fallbacks", fallbacks);
}

// The Gauss-Newton QP after a non-convex first Newton QP starts with interior-point
// iterations (interior_start_horizon 1: at every horizon); it ends at the same exact QP
// minimiser, so the solve takes the same iterates as without (INT_MAX: never), to rounding,
// when the QPs are solved exactly (qp_tolerance_fraction 0; inexact QPs stop where their
// paths take them, within the QP's tolerance of either).
TEST(GaussNewton, TheInteriorStartOfTheFirstGaussNewtonQpChangesNoIterate) {
  std::mt19937 rng(17);
  int interior_starts = 0;
  for (int trial = 0; trial < 8; ++trial) {
    Problem problem = make_problem(true, 0);
    random_case(rng, problem);
    GaussNewtonParams with, without;
    with.interior_start_horizon = 1;
    without.interior_start_horizon = std::numeric_limits<int>::max();
    with.qp_tolerance_fraction = without.qp_tolerance_fraction = 0.0;
    Solver solver_with(kHorizon, with), solver_without(kHorizon, without);
    const ModelRecorder recorder_with{problem, solver_with, {}};
    const ModelRecorder recorder_without{problem, solver_without, {}};
    Eigen::VectorXd z_with = hover_plan(problem), z_without = hover_plan(problem);
    const Eigen::VectorXd y(0);
    const PanocLimits limits{1e-8, 500, 10.0};
    const PanocStats a = solver_with.solve(recorder_with, y, 1.0, z_with, limits);
    const PanocStats b = solver_without.solve(recorder_without, y, 1.0, z_without, limits);
    ASSERT_EQ(a.status, SolverStatus::Converged) << "trial " << trial;
    ASSERT_EQ(b.status, SolverStatus::Converged) << "trial " << trial;
    EXPECT_EQ(a.iterations, b.iterations) << "trial " << trial;
    EXPECT_LE((z_with - z_without).lpNorm<Eigen::Infinity>(), 1e-8) << "trial " << trial;
    // The same models at the same iterates with the same damping.
    const auto& calls = recorder_with.calls;
    ASSERT_EQ(calls.size(), recorder_without.calls.size()) << "trial " << trial;
    for (std::size_t i = 0; i < calls.size(); ++i) {
      EXPECT_EQ(calls[i].curvature, recorder_without.calls[i].curvature) << trial << " " << i;
      // (The damping follows the ratio of actual to predicted decrease, which differs in
      // the last digits.)
      EXPECT_NEAR(calls[i].damping, recorder_without.calls[i].damping,
                  1e-6 * recorder_without.calls[i].damping)
          << trial << " " << i;
      EXPECT_LE((calls[i].z - recorder_without.calls[i].z).lpNorm<Eigen::Infinity>(), 1e-9)
          << trial << " " << i;
    }
    // The interior start ran exactly when the first model was Newton's and the second
    // Gauss-Newton's at the same point (the first QP was not convex), and never without the
    // option.
    const bool first_not_convex = calls.size() >= 2 &&
                                  calls[0].curvature == ModelCurvature::Newton &&
                                  calls[1].curvature == ModelCurvature::GaussNewton;
    EXPECT_EQ(solver_with.interior_qps(), first_not_convex ? 1 : 0) << "trial " << trial;
    EXPECT_EQ(solver_without.interior_qps(), 0) << "trial " << trial;
    interior_starts += solver_with.interior_qps();
  }
  EXPECT_GT(interior_starts, 0) << "no case started with a non-convex Newton QP";
  RecordProperty("interior_starts", interior_starts);
}

// By default the interior start runs from N = 24 on (interior_start_horizon): at N = 23 a
// solve never uses it, at N = 24 exactly when its first Newton QP was not convex.
TEST(GaussNewton, TheDefaultStartsInteriorFromHorizon24) {
  ASSERT_EQ(GaussNewtonParams{}.interior_start_horizon, 24);
  std::mt19937 rng(29);
  int interior_starts = 0, not_convex_below = 0;
  for (int trial = 0; trial < 8; ++trial) {
    for (const int horizon : {23, 24}) {
      Problem problem = make_problem(true, 0, horizon);
      random_case(rng, problem);
      Solver solver(horizon);
      const ModelRecorder recorder{problem, solver, {}};
      Eigen::VectorXd z = hover_plan(problem);
      const Eigen::VectorXd y(0);
      const PanocStats stats = solver.solve(recorder, y, 1.0, z, PanocLimits{1e-8, 500, 10.0});
      ASSERT_EQ(stats.status, SolverStatus::Converged) << "trial " << trial << " N " << horizon;
      EXPECT_LE(projected_gradient_residual(problem, z), 1e-8) << trial << " N " << horizon;
      const auto& calls = recorder.calls;
      const bool first_not_convex = calls.size() >= 2 &&
                                    calls[0].curvature == ModelCurvature::Newton &&
                                    calls[1].curvature == ModelCurvature::GaussNewton;
      EXPECT_EQ(solver.interior_qps(), horizon >= 24 && first_not_convex ? 1 : 0)
          << "trial " << trial << " N " << horizon;
      interior_starts += solver.interior_qps();
      if (horizon == 23 && first_not_convex) ++not_convex_below;
    }
  }
  // Both halves can fail: N = 24 started some QPs inside, and N = 23 had cases where it would
  // have, had the threshold been ignored.
  EXPECT_GT(interior_starts, 0) << "no N = 24 case started with a non-convex Newton QP";
  EXPECT_GT(not_convex_below, 0) << "no N = 23 case started with a non-convex Newton QP";
  RecordProperty("interior_starts", interior_starts);
  RecordProperty("not_convex_first_qps_at_23", not_convex_below);
}

// With spheres on the way, the ALM around either inner solver finds the same constrained
// plan (violation <= 1e-4 m^2, costs equal to 1e-4 relative) or another local minimum, and
// Newton's is the better one on all but at most one of the trials where they differ.
TEST(GaussNewton, AlmPlansMatchTheAlmAroundPanocWithObstacles) {
  std::mt19937 rng(13);
  int active_cases = 0, infeasible_cases = 0, same_plans = 0, newton_worse = 0;
  for (int trial = 0; trial < 10; ++trial) {
    Problem problem = make_problem(true, 2);
    random_case(rng, problem);
    ThrustAttitude::State x0 = problem.initial_state();  // mid-flight: slower, less tilted
    x0.segment<3>(3) *= 0.5;
    x0.tail<2>() *= 0.2;
    problem.set_initial_state(x0);
    // Two spheres near the unconstrained plan's path late in the horizon (stages 14 and 19:
    // earlier stages cannot move far enough with the tilt limits), one static and one
    // moving across it, so that the constrained plan must bend around them.
    {
      Solver free_solver(kHorizon);
      Eigen::VectorXd free_plan = hover_plan(problem);
      const Eigen::VectorXd none(0);
      free_solver.solve(problem, none, 1.0, free_plan, PanocLimits{1e-6, 500, 10.0});
      problem.cost(free_plan);  // leaves the predicted states of the free plan
    }
    const std::span<const ThrustAttitude::State> path = problem.predicted_states();
    std::vector<Sphere> spheres(2);
    spheres[0].center = path[14].head<3>() + Eigen::Vector3d(0.25, -0.2, 0.1);
    spheres[0].radius = 0.2;
    spheres[1].velocity = Eigen::Vector3d(0.3, -0.2, 0.0);
    spheres[1].center = path[19].head<3>() - 0.95 * spheres[1].velocity + Eigen::Vector3d(0, 0.3, 0.2);
    spheres[1].radius = 0.3;
    problem.set_obstacles(spheres, 0.0, 0.3);

    AlmParams newton;
    newton.method = InnerMethod::GaussNewton;
    newton.tolerance = 1e-7;
    newton.initial_inner_tolerance = 1e-7;
    newton.constraint_tolerance = 1e-5;
    AlmParams first_order = newton;
    first_order.method = InnerMethod::Panoc;
    first_order.initial_inner_tolerance = 1e-2;
    first_order.max_inner_iterations = 200000;
    AlmSolver<Problem> alm_newton(problem.num_variables(), problem.max_constraints(), newton);
    AlmSolver<Problem> alm_panoc(problem.num_variables(), problem.max_constraints(), first_order);
    Eigen::VectorXd z = hover_plan(problem), w = hover_plan(problem);
    const AlmStats a = alm_newton.solve(problem, z);
    const AlmStats b = alm_panoc.solve(problem, w);
    if (b.status != SolverStatus::Converged && b.constraint_violation > 1e-2) {
      // The sphere cannot be avoided within the tilt limits (both methods stop at the same
      // violation): not a case for comparing plans.
      EXPECT_NE(a.status, SolverStatus::Converged);
      EXPECT_NEAR(a.constraint_violation, b.constraint_violation, 1e-2 * b.constraint_violation);
      ++infeasible_cases;
      continue;
    }
    ASSERT_EQ(a.status, SolverStatus::Converged)
        << "trial " << trial << " (PANOC: " << to_string(b.status) << ", violation "
        << b.constraint_violation << ")" << ": " << a.outer_iterations << " rounds, " << a.inner_iterations
        << " iterations, residual " << a.residual << ", violation " << a.constraint_violation
        << ", rho " << a.penalty << ", last inner " << a.last_inner.iterations;
    ASSERT_EQ(b.status, SolverStatus::Converged) << "trial " << trial;
    Eigen::VectorXd c(problem.num_constraints());
    problem.constraints(z, c);
    EXPECT_LE(c.maxCoeff(), 1e-4);
    if (c.maxCoeff() > -1e-3) ++active_cases;
    // The problem is not convex (either side of a sphere), and which local minimum a local
    // method reaches depends on rounding: on trial 7 Newton's is not the worse with g++ and
    // 0.2% higher with clang (scripts/test-sanitizers). So one trial may end in a worse local
    // minimum, at most 1% above PANOC's cost.
    EXPECT_LE(a.cost, b.cost + 1e-2 * std::abs(b.cost)) << "trial " << trial;
    if (a.cost > b.cost + 1e-4 * std::abs(b.cost)) ++newton_worse;
    if (std::abs(a.cost - b.cost) <= 1e-4 * std::abs(b.cost)) ++same_plans;
  }
  EXPECT_GE(active_cases, 5) << "the spheres must bend the plans";
  EXPECT_LE(infeasible_cases, 3);
  EXPECT_GE(same_plans, 4);
  EXPECT_LE(newton_worse, 1);
  RecordProperty("same_plans", same_plans);
  RecordProperty("newton_worse", newton_worse);
}

// Budgets and bad data: the iteration budget and a zero clock end the solve with their
// status and a plan in the box; a non-finite state gives NotFinite; a box that differs
// between stages is refused (Infeasible).
TEST(GaussNewton, BudgetsAndBadDataEndWithTheirStatus) {
  std::mt19937 rng(3);
  Problem problem = make_problem(true, 0);
  random_case(rng, problem);
  Solver solver(kHorizon);
  const Eigen::VectorXd y(0);
  Eigen::VectorXd z = hover_plan(problem);
  PanocStats stats = solver.solve(problem, y, 1.0, z, PanocLimits{1e-12, 1, 10.0});
  EXPECT_EQ(stats.status, SolverStatus::MaxIterations);
  EXPECT_EQ(stats.iterations, 1);
  EXPECT_TRUE((z.array() >= problem.lower_bounds().array()).all());
  EXPECT_TRUE((z.array() <= problem.upper_bounds().array()).all());

  z = hover_plan(problem);
  stats = solver.solve(problem, y, 1.0, z, PanocLimits{1e-12, 500, 0.0});
  EXPECT_EQ(stats.status, SolverStatus::TimeLimit);

  ThrustAttitude::State bad = problem.initial_state();
  bad(3) = std::numeric_limits<double>::quiet_NaN();
  problem.set_initial_state(bad);
  z = hover_plan(problem);
  EXPECT_EQ(solver.solve(problem, y, 1.0, z, PanocLimits{1e-8, 500, 10.0}).status,
            SolverStatus::NotFinite);

  Eigen::VectorXd wrong_size(5);
  EXPECT_EQ(solver.solve(problem, y, 1.0, wrong_size, PanocLimits{1e-8, 500, 10.0}).status,
            SolverStatus::Infeasible);
}


/// psi(u) = 1/2 ||u - a||^2 over a box, with no constraints: the two test models below are
/// this with a quadratic model of their own.
struct DistanceToTarget {
  Eigen::VectorXd target;  // a, inside the box
  Eigen::VectorXd lower;
  Eigen::VectorXd upper;

  int num_variables() const { return static_cast<int>(target.size()); }
  int num_constraints() const { return 0; }
  ConstVectorRef lower_bounds() const { return lower; }
  ConstVectorRef upper_bounds() const { return upper; }
  double augmented_cost(ConstVectorRef z, ConstVectorRef, double) const {
    return 0.5 * (z - target).squaredNorm();
  }
  double augmented_cost_gradient(ConstVectorRef z, ConstVectorRef, double, VectorRef g) const {
    g = z - target;
    return 0.5 * (z - target).squaredNorm();
  }
  void constraints(ConstVectorRef, VectorRef) const {}
};

/// DistanceToTarget in N stages of one input (one state that no input moves), over
/// [-1, 1]^N, whose "Newton" model is convex but has the gradient's sign flipped, so that its
/// QP step climbs: a model that is convex on every face the QP visits yet gives no descent,
/// as Newton's indefinite model can along a step that crosses faces. Gauss-Newton's model is
/// the true one. (It breaks the solver's contract that the model's gradient at u-bar is
/// grad psi, on purpose: a real indefinite model's non-descent needs a step across faces,
/// which a small instance cannot be made to take reliably. Here g'd > 0 and the predicted
/// decrease < 0.)
struct AscentNewtonModel : DistanceToTarget {
  static constexpr int kNx = 1;
  static constexpr int kNu = 1;
  mutable int newton_models = 0;
  mutable int gauss_newton_models = 0;

  explicit AscentNewtonModel(Eigen::VectorXd a)
      : DistanceToTarget{a, -Eigen::VectorXd::Ones(a.size()), Eigen::VectorXd::Ones(a.size())} {}
  int horizon() const { return num_variables(); }
  template <class Qp>
  double gauss_newton_model(ConstVectorRef z, ConstVectorRef y, double rho, VectorRef grad,
                            Qp& qp, ModelCurvature curvature) const {
    rewrite_model(z, y, rho, qp, curvature);
    return augmented_cost_gradient(z, y, rho, grad);
  }
  // In u: 1/2 u^2 + (s g - u-bar) u, the model's gradient at u-bar being s g (s = -1: Newton).
  template <class Qp>
  void rewrite_model(ConstVectorRef z, ConstVectorRef, double, Qp& qp,
                     ModelCurvature curvature) const {
    const double sign = curvature == ModelCurvature::Newton ? -1.0 : 1.0;
    (curvature == ModelCurvature::Newton ? newton_models : gauss_newton_models)++;
    using M = Eigen::Matrix<double, 1, 1>;
    for (int k = 0; k < horizon(); ++k) {
      const double gradient = z(k) - target(k);
      qp.set_stage(k, M::Ones(), M::Zero(), M::Zero(), M::Zero(), M::Zero(), M::Ones(),
                   M::Zero(), M::Constant(sign * gradient - z(k)));
    }
    qp.set_terminal(M::Zero(), M::Zero());
  }
};
static_assert(GaussNewtonProblem<AscentNewtonModel>);

// A NaN tolerance or time limit is not a budget: the solve ends NotFinite at once, z untouched
// (a NaN time limit compared false and never stopped it, a NaN tolerance ran the whole
// budget). A box with a lower bound of +inf (or an upper one of -inf) has no point: Infeasible.
TEST(GaussNewton, NanLimitsAreNotFiniteAndABoxWithNoPointIsInfeasible) {
  AscentNewtonModel problem(Eigen::VectorXd::LinSpaced(6, -0.5, 0.75));
  GaussNewtonSolver<1, 1> solver(problem.horizon());
  const Eigen::VectorXd y(0);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const Eigen::VectorXd start = Eigen::VectorXd::Constant(problem.num_variables(), 0.25);
  for (const PanocLimits& limits : {PanocLimits{nan, 50, 10.0}, PanocLimits{1e-10, 50, nan}}) {
    Eigen::VectorXd z = start;
    const PanocStats stats = solver.solve(problem, y, 1.0, z, limits);
    EXPECT_EQ(stats.status, SolverStatus::NotFinite);
    EXPECT_EQ(stats.iterations, 0);
    EXPECT_EQ(z, start);
  }
  const double inf = std::numeric_limits<double>::infinity();
  for (const bool lower : {true, false}) {
    AscentNewtonModel no_point = problem;
    (lower ? no_point.lower : no_point.upper).setConstant(lower ? inf : -inf);
    Eigen::VectorXd z = start;
    EXPECT_EQ(solver.solve(no_point, y, 1.0, z, PanocLimits{1e-10, 50, 10.0}).status,
              SolverStatus::Infeasible);
  }
  // The same solver, given its box again, still converges.
  Eigen::VectorXd z = start;
  EXPECT_EQ(solver.solve(problem, y, 1.0, z, PanocLimits{1e-10, 50, 10.0}).status,
            SolverStatus::Converged);
}

// Below the rounding floor: with a tolerance of 0 the residual cannot reach it, and the solve
// ends when the model's step changes psi by less than its rounding error. That is Stalled,
// well inside the budget, at a residual that is rounding (not the budget's MaxIterations,
// which is what it used to say, nor a failure). With all weights non-zero the minimiser has
// free inputs (with the seed's, a plan that saturates every input has an exactly zero
// residual and converges).
TEST(GaussNewton, NoDescentLeftInFloatingPointIsStalledNotTheBudget) {
  std::mt19937 rng(5);
  const Eigen::VectorXd y(0);
  for (int trial = 0; trial < 6; ++trial) {
    Problem problem = make_problem(false, 0);
    random_case(rng, problem);
    Solver solver(kHorizon);
    Eigen::VectorXd z = hover_plan(problem);
    const PanocStats stats = solver.solve(problem, y, 1.0, z, PanocLimits{0.0, 500, 10.0});
    SCOPED_TRACE("trial " + std::to_string(trial));
    EXPECT_EQ(stats.status, SolverStatus::Stalled);
    EXPECT_LT(stats.iterations, 200);
    EXPECT_GT(stats.residual, 0.0);
    EXPECT_LE(projected_gradient_residual(problem, z), 1e-7);
  }
}

// A Newton QP that converged (convex on its faces) but whose step does not descend is
// retried with Gauss-Newton's model at the same iterate, not taken for the rounding floor:
// the solve reaches the minimiser instead of stopping at the start with MaxIterations.
TEST(GaussNewton, ANewtonStepThatDoesNotDescendIsRetriedWithGaussNewtonsModel) {
  AscentNewtonModel problem(Eigen::VectorXd::LinSpaced(6, -0.5, 0.75));
  GaussNewtonSolver<1, 1> solver(problem.horizon());
  Eigen::VectorXd z = Eigen::VectorXd::Zero(problem.num_variables());
  const Eigen::VectorXd y(0);
  const PanocStats stats = solver.solve(problem, y, 1.0, z, PanocLimits{1e-10, 50, 10.0});
  EXPECT_EQ(stats.status, SolverStatus::Converged);
  EXPECT_LE((z - problem.target).lpNorm<Eigen::Infinity>(), 1e-8);
  EXPECT_GT(problem.gauss_newton_models, 0);
  EXPECT_GE(problem.newton_models, 2);  // Newton's model again at each accepted iterate
  EXPECT_GE(stats.line_search_backtracks, 1);
}

/// DistanceToTarget in two inputs (one stage, one state that no input moves), whose
/// "Newton" model has the curvature diag(1, 0.1) and the gradient diag(-1, 0.5) g (the
/// contract broken on purpose, as above). At a small lm its step descends but overshoots and
/// is rejected; at lm > 0.8 (for g along (1, 1)) it stops descending. So a solve meets a
/// non-descending Newton step after rejected trials and switches models by rewrite_model,
/// with trial evaluations in between. Counts the rewrites at a point other than that of the
/// last gauss_newton_model call, which the contract forbids.
struct OvershootingNewtonModel : DistanceToTarget {
  static constexpr int kNx = 1;
  static constexpr int kNu = 2;
  mutable Eigen::Vector2d model_point = Eigen::Vector2d::Constant(std::numeric_limits<double>::quiet_NaN());
  mutable int misplaced_rewrites = 0;
  mutable int rewrites = 0;
  mutable int gauss_newton_models = 0;  // written by either call

  OvershootingNewtonModel()
      : DistanceToTarget{Eigen::Vector2d(0.25, -0.5), Eigen::VectorXd::Constant(2, -100.0),
                         Eigen::VectorXd::Constant(2, 100.0)} {}
  int horizon() const { return 1; }
  template <class Qp>
  double gauss_newton_model(ConstVectorRef z, ConstVectorRef y, double rho, VectorRef grad,
                            Qp& qp, ModelCurvature curvature) const {
    model_point = z;
    write(z, qp, curvature);
    return augmented_cost_gradient(z, y, rho, grad);
  }
  template <class Qp>
  void rewrite_model(ConstVectorRef z, ConstVectorRef, double, Qp& qp,
                     ModelCurvature curvature) const {
    ++rewrites;
    if (z != model_point) ++misplaced_rewrites;
    write(z, qp, curvature);
  }
  // In u: 1/2 u'Hu + (m - H u-bar)'u, the model's gradient at u-bar being m.
  template <class Qp>
  void write(ConstVectorRef z, Qp& qp, ModelCurvature curvature) const {
    const Eigen::Vector2d g = z - target;
    Eigen::Matrix2d h = Eigen::Matrix2d::Identity();
    Eigen::Vector2d m = g;
    if (curvature == ModelCurvature::Newton) {
      h(1, 1) = 0.1;
      m = Eigen::Vector2d(-g(0), 0.5 * g(1));
    } else {
      ++gauss_newton_models;
    }
    using One = Eigen::Matrix<double, 1, 1>;
    qp.set_stage(0, One::Ones(), Eigen::Matrix<double, 1, 2>::Zero(), One::Zero(), One::Zero(),
                 Eigen::Matrix<double, 2, 1>::Zero(), h, One::Zero(),
                 Eigen::Vector2d(m - h * Eigen::Vector2d(z)));
    qp.set_terminal(One::Zero(), One::Zero());
  }
};
static_assert(GaussNewtonProblem<OvershootingNewtonModel>);

// After rejected trials a model switch rewrites the model at the iterate (the problem keeps
// the iterate's rollout apart from the trials': NmpcProblem's test
// RewriteModelIsUndisturbedByCostEvaluationsAtOtherPoints), and the solve converges.
TEST(GaussNewton, AModelSwitchAfterRejectedTrialsRewritesTheModelAtTheIterate) {
  OvershootingNewtonModel problem;
  GaussNewtonSolver<1, 2> solver(1);
  Eigen::VectorXd z = problem.target + Eigen::Vector2d(1.0, 1.0);  // g = (1, 1)
  const Eigen::VectorXd y(0);
  const PanocStats stats = solver.solve(problem, y, 1.0, z, PanocLimits{1e-10, 1000, 10.0});
  EXPECT_EQ(stats.status, SolverStatus::Converged);
  EXPECT_LE((z - problem.target).lpNorm<Eigen::Infinity>(), 1e-9);
  EXPECT_GT(stats.cost_evaluations, stats.gradient_evaluations);  // trials were rejected
  EXPECT_GT(problem.gauss_newton_models, 0);
  EXPECT_GT(problem.rewrites, 0);
  EXPECT_EQ(problem.misplaced_rewrites, 0);
}

TEST(GaussNewton, RejectsBadParams) {
  GaussNewtonParams p;
  p.acceptance = 1.0;
  EXPECT_THROW(Solver(kHorizon, p), std::invalid_argument);
  p = {};
  p.min_damping = 0.0;
  EXPECT_THROW(Solver(kHorizon, p), std::invalid_argument);
  p = {};
  p.interior_start_horizon = 0;
  EXPECT_THROW(Solver(kHorizon, p), std::invalid_argument);
  for (const double fraction : {-0.1, 1.0, std::nan("")}) {
    p = {};
    p.qp_release_fraction = fraction;
    EXPECT_THROW(Solver(kHorizon, p), std::invalid_argument) << fraction;
  }
  // The QPs release only the strongly wrong-signed bounds (solver/box_lq.hpp), unlike
  // BoxLqSolver's default.
  EXPECT_EQ(GaussNewtonParams{}.qp_release_fraction, 0.7);
  for (const double fraction : {-0.1, 1.1, std::nan("")}) {
    p = {};
    p.qp_tolerance_fraction = fraction;
    EXPECT_THROW(Solver(kHorizon, p), std::invalid_argument) << fraction;
  }
  EXPECT_EQ(GaussNewtonParams{}.qp_tolerance_fraction, 1.0);  // inexact QPs by default
  EXPECT_THROW(Solver(0), std::invalid_argument);
  // The ALM refuses Gauss-Newton for a problem without a model.
  struct NoModel {
    int num_variables() const { return 1; }
    int num_constraints() const { return 0; }
    Eigen::VectorXd lower_bounds() const { return Eigen::VectorXd::Zero(1); }
    Eigen::VectorXd upper_bounds() const { return Eigen::VectorXd::Ones(1); }
    double augmented_cost(ConstVectorRef z, ConstVectorRef, double) const { return z(0); }
    double augmented_cost_gradient(ConstVectorRef z, ConstVectorRef, double, VectorRef g) const {
      g(0) = 1.0;
      return z(0);
    }
    void constraints(ConstVectorRef, VectorRef) const {}
  };
  AlmParams alm;
  alm.method = InnerMethod::GaussNewton;
  EXPECT_THROW(AlmSolver<NoModel>(1, 0, alm), std::invalid_argument);
}

}  // namespace
}  // namespace sidestep
