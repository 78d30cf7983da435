// The augmented Lagrangian solver on problems with known solutions: the point of a box
// nearest to a target outside a sphere (the projection onto the sphere's surface, with and
// without an active box face), several constraints with analytic multipliers, and a
// nonconvex union of two spheres checked by KKT and a brute-force search of the boundary.
// Every converged solve is checked for feasibility to constraint_tolerance and for KKT
// stationarity with the returned multipliers. Also: warm starts, budgets, m == 0.

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <vector>

#include "sidestep/solver/alm.hpp"

namespace sidestep {
namespace {

/// f = ||z - target||^2 over a box, with keep-out spheres c = R^2 - ||z - centre||^2 <= 0
/// and half-spaces c = offset - normal'z <= 0 (in that order in c).
struct DistanceProblem {
  Eigen::VectorXd target, lo, hi;
  std::vector<Eigen::VectorXd> centers;
  std::vector<double> radii;
  std::vector<Eigen::VectorXd> normals;
  std::vector<double> offsets;

  int num_variables() const { return static_cast<int>(target.size()); }
  int num_constraints() const { return static_cast<int>(centers.size() + normals.size()); }
  const Eigen::VectorXd& lower_bounds() const { return lo; }
  const Eigen::VectorXd& upper_bounds() const { return hi; }

  double cost(ConstVectorRef z) const { return (z - target).squaredNorm(); }

  double constraint(int i, ConstVectorRef z) const {
    const int spheres = static_cast<int>(centers.size());
    if (i < spheres) return radii[i] * radii[i] - (z - centers[i]).squaredNorm();
    return offsets[i - spheres] - normals[i - spheres].dot(z);
  }
  Eigen::VectorXd constraint_gradient(int i, ConstVectorRef z) const {
    const int spheres = static_cast<int>(centers.size());
    if (i < spheres) return -2.0 * (z - centers[i]);
    return -normals[i - spheres];
  }
  void constraints(ConstVectorRef z, VectorRef c) const {
    for (int i = 0; i < num_constraints(); ++i) c(i) = constraint(i, z);
  }
  double augmented_cost(ConstVectorRef z, ConstVectorRef y, double rho) const {
    double psi = cost(z);
    for (int i = 0; i < num_constraints(); ++i) {
      const double shifted = std::max(0.0, y(i) + rho * constraint(i, z));
      psi += (shifted * shifted - y(i) * y(i)) / (2.0 * rho);
    }
    return psi;
  }
  double augmented_cost_gradient(ConstVectorRef z, ConstVectorRef y, double rho,
                                 VectorRef grad) const {
    grad = 2.0 * (z - target);
    for (int i = 0; i < num_constraints(); ++i) {
      const double shifted = std::max(0.0, y(i) + rho * constraint(i, z));
      if (shifted > 0.0) grad += shifted * constraint_gradient(i, z);
    }
    return augmented_cost(z, y, rho);
  }
};
static_assert(AlmProblem<DistanceProblem>);

/// The KKT stationarity residual with the box: ||z - P(z - grad L)||_inf, with
/// grad L = grad f + sum_i y_i grad c_i. (The solver's residual uses gamma = 0.95 / L <= 1
/// here, and ||z - P(z - gamma g)|| / gamma does not increase with gamma, so this is at most
/// the solver's.)
double kkt_residual(const DistanceProblem& p, const Eigen::VectorXd& z, ConstVectorRef y) {
  Eigen::VectorXd g = 2.0 * (z - p.target);
  for (int i = 0; i < p.num_constraints(); ++i) g += y(i) * p.constraint_gradient(i, z);
  return (z - (z - g).cwiseMax(p.lo).cwiseMin(p.hi)).lpNorm<Eigen::Infinity>();
}

double max_constraint(const DistanceProblem& p, const Eigen::VectorXd& z) {
  double worst = -std::numeric_limits<double>::infinity();
  for (int i = 0; i < p.num_constraints(); ++i) worst = std::max(worst, p.constraint(i, z));
  return worst;
}

/// Feasible to constraint_tolerance, y >= 0, complementary, and stationary to tolerance.
void expect_kkt(const DistanceProblem& p, const Eigen::VectorXd& z, ConstVectorRef y,
                const AlmParams& params) {
  EXPECT_LE(max_constraint(p, z), params.constraint_tolerance);
  EXPECT_TRUE((z.array() >= p.lo.array()).all() && (z.array() <= p.hi.array()).all());
  for (int i = 0; i < p.num_constraints(); ++i) {
    EXPECT_GE(y(i), 0.0);
    // y_i c_i = 0 to the tolerances: an active multiplier has its constraint at zero.
    EXPECT_LE(y(i) * std::abs(p.constraint(i, z)), 10.0 * params.constraint_tolerance) << i;
  }
  EXPECT_LE(kkt_residual(p, z, y), params.tolerance);
}

DistanceProblem sphere_problem() {
  DistanceProblem p;
  p.target = Eigen::Vector3d(0.3, -0.2, 0.1);
  p.lo = Eigen::Vector3d::Constant(-2.0);
  p.hi = Eigen::Vector3d::Constant(2.0);
  p.centers = {Eigen::Vector3d(0.0, 0.1, 0.0)};
  p.radii = {1.5};
  return p;
}

TEST(Alm, ProjectsTargetInsideSphereOntoItsSurface) {
  const DistanceProblem p = sphere_problem();
  const Eigen::Vector3d offset = p.target - p.centers[0];
  const double d = offset.norm(), radius = p.radii[0];
  const Eigen::Vector3d expected = p.centers[0] + radius * offset / d;
  const double expected_multiplier = (radius - d) / radius;  // from 2(z - a) = 2 y (z - c)

  AlmParams params;
  AlmSolver<DistanceProblem> solver(p, params);
  Eigen::VectorXd z = p.target;
  const AlmStats stats = solver.solve(p, z);
  ASSERT_EQ(stats.status, SolverStatus::Converged);
  expect_kkt(p, z, solver.multipliers(), params);
  EXPECT_LE(stats.constraint_violation, params.constraint_tolerance);
  EXPECT_LE(stats.residual, params.tolerance);
  EXPECT_LT((z - expected).lpNorm<Eigen::Infinity>(), 1e-4);
  EXPECT_NEAR(solver.multipliers()(0), expected_multiplier, 1e-4);
  EXPECT_NEAR(stats.cost, p.cost(z), 1e-15);
  std::printf("[ alm ] sphere: %d outer, %d inner, |z - z*| %.2e, violation %.2e, residual "
              "%.2e, rho %.3g, y %.6f (exact %.6f)\n",
              stats.outer_iterations, stats.inner_iterations,
              (z - expected).lpNorm<Eigen::Infinity>(), stats.constraint_violation,
              stats.residual, stats.penalty, solver.multipliers()(0), expected_multiplier);
}

TEST(Alm, FindsSphereSurfacePointOnActiveBoxFace) {
  // Without the box the answer is c + R a/|a| = (0.894, 0.447, 0); x <= 0.5 cuts it off, so
  // z = (0.5, sqrt(1 - 0.25), 0), sphere multiplier y = 1 - 0.05 / z_y from the y-row of
  // the KKT system, and the box multiplier 2 * 0.5 y - 0.8 > 0 from the x-row.
  DistanceProblem p;
  p.target = Eigen::Vector3d(0.1, 0.05, 0.0);
  p.lo = Eigen::Vector3d::Constant(-2.0);
  p.hi = Eigen::Vector3d(0.5, 2.0, 2.0);
  p.centers = {Eigen::Vector3d::Zero()};
  p.radii = {1.0};
  const Eigen::Vector3d expected(0.5, std::sqrt(0.75), 0.0);
  const double expected_multiplier = 1.0 - 0.05 / std::sqrt(0.75);
  ASSERT_GT(expected_multiplier - 0.8, 0.0);

  AlmParams params;
  params.tolerance = 1e-7;
  params.constraint_tolerance = 1e-7;
  AlmSolver<DistanceProblem> solver(p, params);
  Eigen::VectorXd z = p.target;
  const AlmStats stats = solver.solve(p, z);
  ASSERT_EQ(stats.status, SolverStatus::Converged);
  expect_kkt(p, z, solver.multipliers(), params);
  EXPECT_EQ(z(0), 0.5);
  EXPECT_LT((z - expected).lpNorm<Eigen::Infinity>(), 1e-6);
  EXPECT_NEAR(solver.multipliers()(0), expected_multiplier, 1e-6);
  std::printf("[ alm ] sphere + box face: %d outer, %d inner, |z - z*| %.2e, violation %.2e\n",
              stats.outer_iterations, stats.inner_iterations,
              (z - expected).lpNorm<Eigen::Infinity>(), stats.constraint_violation);
}

TEST(Alm, SatisfiesSeveralConstraintsWithAnalyticMultipliers) {
  // Nearest point to (0, 0, 5) with z1 >= 1, z2 >= 1, z3 <= 2 (box) and a far sphere:
  // z = (1, 1, 2); the half-space multipliers are 2 (= -d f / d z_i = 2 (1 - 0)), the
  // sphere's is 0.
  DistanceProblem p;
  p.target = Eigen::Vector3d(0.0, 0.0, 5.0);
  p.lo = Eigen::Vector3d::Constant(-3.0);
  p.hi = Eigen::Vector3d::Constant(2.0);
  p.centers = {Eigen::Vector3d(5.0, 5.0, 5.0)};
  p.radii = {1.0};
  p.normals = {Eigen::Vector3d(1.0, 0.0, 0.0), Eigen::Vector3d(0.0, 1.0, 0.0)};
  p.offsets = {1.0, 1.0};

  AlmParams params;
  AlmSolver<DistanceProblem> solver(p, params);
  Eigen::VectorXd z = Eigen::VectorXd::Zero(3);
  const AlmStats stats = solver.solve(p, z);
  ASSERT_EQ(stats.status, SolverStatus::Converged);
  expect_kkt(p, z, solver.multipliers(), params);
  EXPECT_LT((z - Eigen::Vector3d(1.0, 1.0, 2.0)).lpNorm<Eigen::Infinity>(), 1e-4);
  EXPECT_EQ(solver.multipliers()(0), 0.0);
  EXPECT_NEAR(solver.multipliers()(1), 2.0, 1e-3);
  EXPECT_NEAR(solver.multipliers()(2), 2.0, 1e-3);
  std::printf("[ alm ] 3 constraints: %d outer, %d inner, violation %.2e, y = (%g, %.6f, %.6f)\n",
              stats.outer_iterations, stats.inner_iterations, stats.constraint_violation,
              solver.multipliers()(0), solver.multipliers()(1), solver.multipliers()(2));
}

TEST(Alm, SolvesUnionOfTwoSpheresToKktPointMatchingBruteForce) {
  // Nonconvex: keep out of two overlapping balls that both contain the target. The answer
  // lies on the boundary of their union; a fine search over both surfaces is the reference.
  DistanceProblem p;
  p.target = Eigen::Vector3d(0.0, 0.0, 0.0);
  p.lo = Eigen::Vector3d::Constant(-3.0);
  p.hi = Eigen::Vector3d::Constant(3.0);
  p.centers = {Eigen::Vector3d(0.5, 0.0, 0.1), Eigen::Vector3d(-0.4, 0.3, 0.0)};
  p.radii = {1.0, 0.9};

  double best = std::numeric_limits<double>::infinity();
  const int steps = 1000;
  for (int s = 0; s < 2; ++s) {
    for (int a = 0; a <= steps; ++a) {
      const double polar = std::numbers::pi * a / steps;
      for (int b = 0; b < 2 * steps; ++b) {
        const double azimuth = std::numbers::pi * b / steps;
        // Dynamic-size, as max_constraint takes it: with a fixed-size Vector3d, GCC 12 at -O3
        // with AVX warned -Wmaybe-uninitialized inside Eigen's 4-wide load in cost()'s
        // squaredNorm (inlined here), a false positive of the Eigen issue 2506 family.
        const Eigen::VectorXd point =
            p.centers[s] + p.radii[s] * Eigen::Vector3d(std::sin(polar) * std::cos(azimuth),
                                                        std::sin(polar) * std::sin(azimuth),
                                                        std::cos(polar));
        if (max_constraint(p, point) <= 1e-12) best = std::min(best, p.cost(point));
      }
    }
  }

  AlmParams params;
  AlmSolver<DistanceProblem> solver(p, params);
  Eigen::VectorXd z = Eigen::Vector3d(0.0, 0.0, 0.05);
  const AlmStats stats = solver.solve(p, z);
  ASSERT_EQ(stats.status, SolverStatus::Converged);
  expect_kkt(p, z, solver.multipliers(), params);
  // The grid's spacing is ~3e-3 rad: its best is above the true minimum by O(1e-5).
  EXPECT_LE(p.cost(z), best + 1e-3 * params.constraint_tolerance + 1e-9);
  EXPECT_GE(p.cost(z), best - 1e-3);
  std::printf("[ alm ] two spheres: %d outer, %d inner, f %.8f (grid %.8f), y = (%.4f, %.4f)\n",
              stats.outer_iterations, stats.inner_iterations, p.cost(z), best,
              solver.multipliers()(0), solver.multipliers()(1));
}

// An MPC-like sequence: the target moves a little per step; one solver keeps its multipliers
// and penalty from step to step (warm), the other is reset before every step (cold); both
// start from the warm solver's previous solution. Iteration counts of a single problem
// depend on where the inner tolerance schedule happens to land (a cold round may overshoot
// to the final tolerance early), so the comparison is over the whole sequence. Each step is
// checked against the cold solve: the same KKT point. And the warm penalty never grows: a
// warm start whose first inner solve returns at once (the previous solution already meets
// the loose first tolerance) must not feed that round's violation, which belongs to the
// previous problem, to the penalty rule (it used to, and rho grew 5x on the first step).
TEST(Alm, WarmStartOverNearbyProblemsTakesFewerIterationsAndKeepsPenalty) {
  DistanceProblem p = sphere_problem();
  AlmParams params;
  AlmSolver<DistanceProblem> warm(p, params), cold(p, params);
  Eigen::VectorXd z = p.target;
  ASSERT_EQ(warm.solve(p, z).status, SolverStatus::Converged);

  int warm_total = 0, cold_total = 0;
  for (int step = 0; step < 30; ++step) {
    p.target += Eigen::Vector3d(1e-3, -2e-3, 1e-3);  // the next MPC step's, slightly moved
    Eigen::VectorXd z_cold = z;
    const AlmStats w = warm.solve(p, z);
    cold.reset();
    const AlmStats c = cold.solve(p, z_cold);
    ASSERT_EQ(w.status, SolverStatus::Converged) << step;
    ASSERT_EQ(c.status, SolverStatus::Converged) << step;
    expect_kkt(p, z, warm.multipliers(), params);
    EXPECT_LT((z - z_cold).lpNorm<Eigen::Infinity>(), 1e-4) << step;
    EXPECT_NEAR(warm.multipliers()(0), cold.multipliers()(0), 1e-3) << step;
    EXPECT_EQ(w.penalty, params.initial_penalty) << step;
    warm_total += w.inner_iterations;
    cold_total += c.inner_iterations;
  }
  EXPECT_LT(warm_total, cold_total);
  std::printf("[ alm ] 30 nearby problems: %d inner iterations warm, %d cold\n", warm_total,
              cold_total);
}

/// Rosenbrock in 2-D with no constraints, as an AlmProblem.
struct UnconstrainedRosenbrock {
  Eigen::VectorXd lo = Eigen::Vector2d(-2.0, -2.0), hi = Eigen::Vector2d(0.5, 2.0);
  int num_variables() const { return 2; }
  int num_constraints() const { return 0; }
  const Eigen::VectorXd& lower_bounds() const { return lo; }
  const Eigen::VectorXd& upper_bounds() const { return hi; }
  double augmented_cost(ConstVectorRef z, ConstVectorRef, double) const {
    return 100.0 * std::pow(z(1) - z(0) * z(0), 2) + std::pow(1.0 - z(0), 2);
  }
  double augmented_cost_gradient(ConstVectorRef z, ConstVectorRef y, double rho,
                                 VectorRef grad) const {
    const double a = z(1) - z(0) * z(0);
    grad(0) = -400.0 * a * z(0) - 2.0 * (1.0 - z(0));
    grad(1) = 200.0 * a;
    return augmented_cost(z, y, rho);
  }
  void constraints(ConstVectorRef, VectorRef) const {}
};
static_assert(AlmProblem<UnconstrainedRosenbrock>);

/// The AlmProblem as a plain PanocObjective, for the reference solve.
struct RosenbrockObjective {
  const UnconstrainedRosenbrock& p;
  double cost(ConstVectorRef z) const { return p.augmented_cost(z, z.head(0), 1.0); }
  double cost_gradient(ConstVectorRef z, VectorRef g) const {
    return p.augmented_cost_gradient(z, z.head(0), 1.0, g);
  }
};

TEST(Alm, WithoutConstraintsIsOnePanocSolve) {
  const UnconstrainedRosenbrock p;
  AlmParams params;
  params.tolerance = 1e-9;
  AlmSolver<UnconstrainedRosenbrock> solver(p, params);
  Eigen::VectorXd z = Eigen::Vector2d(-1.2, 1.0);
  const AlmStats stats = solver.solve(p, z);
  ASSERT_EQ(stats.status, SolverStatus::Converged);
  EXPECT_EQ(stats.outer_iterations, 1);
  EXPECT_EQ(stats.constraint_violation, 0.0);

  PanocParams panoc_params;
  panoc_params.tolerance = 1e-9;
  PanocSolver panoc(2, panoc_params);
  Eigen::VectorXd z_panoc = Eigen::Vector2d(-1.2, 1.0);
  const PanocStats reference = panoc.solve(RosenbrockObjective{p}, p.lo, p.hi, z_panoc);
  EXPECT_EQ(stats.inner_iterations, reference.iterations);
  EXPECT_EQ(z, z_panoc);
  EXPECT_NEAR(z(0), 0.5, 1e-12);  // the box-cut minimiser (0.5, 0.25)
  EXPECT_NEAR(z(1), 0.25, 1e-8);
}

TEST(Alm, HonoursOuterAndInnerBudgetsAndTimeLimit) {
  const DistanceProblem p = sphere_problem();
  {
    AlmParams params;
    params.max_outer_iterations = 1;
    AlmSolver<DistanceProblem> solver(p, params);
    Eigen::VectorXd z = p.target;
    const AlmStats stats = solver.solve(p, z);
    EXPECT_EQ(stats.status, SolverStatus::MaxRounds);  // not the inner budget's word
    EXPECT_EQ(stats.outer_iterations, 1);
    EXPECT_TRUE((z.array() >= p.lo.array()).all() && (z.array() <= p.hi.array()).all());
  }
  {
    AlmParams params;
    params.max_inner_iterations = 3;
    AlmSolver<DistanceProblem> solver(p, params);
    Eigen::VectorXd z = p.target;
    const AlmStats stats = solver.solve(p, z);
    EXPECT_EQ(stats.status, SolverStatus::MaxIterations);
    EXPECT_LE(stats.inner_iterations, 3);
  }
  {
    AlmParams params;
    params.time_limit = 1e-9;
    AlmSolver<DistanceProblem> solver(p, params);
    Eigen::VectorXd z = p.target;
    const AlmStats stats = solver.solve(p, z);
    EXPECT_EQ(stats.status, SolverStatus::TimeLimit);
    EXPECT_LE(stats.outer_iterations, 1);
    EXPECT_TRUE(z.allFinite());
  }
}

// The per-solve clock (a controller step's budget after a guidance plan): the smaller of it
// and the params' limit applies; none left means no round at all, the start projected onto
// the box; NaN means the params' limit; the next solve without one has the params' again.
TEST(Alm, APerSolveTimeLimitBelowTheParamsOnesStopsTheSolve) {
  const DistanceProblem p = sphere_problem();
  AlmSolver<DistanceProblem> solver(p);  // params: no clock
  Eigen::VectorXd reference = p.target;
  const AlmStats converged = solver.solve(p, reference);
  ASSERT_EQ(converged.status, SolverStatus::Converged);

  for (double none_left : {0.0, -1.0}) {
    solver.reset();
    Eigen::VectorXd z = Eigen::Vector3d(10.0, -10.0, 0.5);  // outside the box
    const AlmStats stats = solver.solve(p, z, none_left);
    EXPECT_EQ(stats.status, SolverStatus::TimeLimit) << none_left;
    EXPECT_EQ(stats.outer_iterations, 0) << none_left;
    EXPECT_EQ(stats.inner_iterations, 0) << none_left;
    EXPECT_EQ(z, Eigen::Vector3d(10.0, -10.0, 0.5).cwiseMax(p.lo).cwiseMin(p.hi)) << none_left;
  }
  for (double unlimited : {std::numeric_limits<double>::quiet_NaN(),
                           std::numeric_limits<double>::infinity(), 1e6}) {
    solver.reset();
    Eigen::VectorXd z = p.target;
    const AlmStats stats = solver.solve(p, z, unlimited);
    EXPECT_EQ(stats.status, SolverStatus::Converged) << unlimited;
    EXPECT_EQ(z, reference) << unlimited;
  }
  {
    AlmParams params;
    params.time_limit = 1e-9;  // the params' limit is the smaller one
    AlmSolver<DistanceProblem> limited(p, params);
    Eigen::VectorXd z = p.target;
    EXPECT_EQ(limited.solve(p, z, 1e6).status, SolverStatus::TimeLimit);
  }
}

TEST(Alm, MultiplierStateCanBeSetShiftedAndResizedWithTheProblem) {
  DistanceProblem p;
  p.target = Eigen::Vector3d::Zero();
  p.lo = Eigen::Vector3d::Constant(-3.0);
  p.hi = Eigen::Vector3d::Constant(3.0);
  AlmSolver<DistanceProblem> solver(3, /*max_constraints=*/4);
  EXPECT_EQ(solver.multipliers().size(), 4);
  solver.set_multipliers(Eigen::Vector3d(1.0, -2.0, 3.0));
  EXPECT_EQ(solver.multipliers(), Eigen::Vector3d(1.0, 0.0, 3.0));
  // A shift by one entry in place, as an MPC shifts by one stage.
  auto y = solver.multipliers();
  y.head(2) = y.tail(2).eval();
  EXPECT_EQ(solver.multipliers(), Eigen::Vector3d(0.0, 3.0, 3.0));
  EXPECT_THROW(solver.set_multipliers(Eigen::VectorXd::Ones(5)), std::invalid_argument);
  EXPECT_THROW(solver.set_penalty(-1.0), std::invalid_argument);
  solver.set_penalty(1e20);
  EXPECT_EQ(solver.penalty(), solver.params().max_penalty);

  // Two half-spaces, inactive at 0 (z1 >= -1, z2 >= -1): the multipliers end at 0 and the
  // state follows the problem's m.
  p.normals = {Eigen::Vector3d(1.0, 0.0, 0.0), Eigen::Vector3d(0.0, 1.0, 0.0)};
  p.offsets = {-1.0, -1.0};
  Eigen::VectorXd z = Eigen::Vector3d(0.2, 0.1, 0.0);
  const AlmStats stats = solver.solve(p, z);
  ASSERT_EQ(stats.status, SolverStatus::Converged);
  EXPECT_EQ(solver.multipliers().size(), 2);
  EXPECT_EQ(solver.multipliers(), Eigen::Vector2d::Zero());
  EXPECT_LT(z.lpNorm<Eigen::Infinity>(), 1e-5);
}

TEST(Alm, RejectsBadParamsAtSetup) {
  AlmParams params;
  params.penalty_factor = 1.0;
  EXPECT_THROW(AlmSolver<DistanceProblem>(2, 1, params), std::invalid_argument);
  params = {};
  params.constraint_tolerance = 0.0;
  EXPECT_THROW(AlmSolver<DistanceProblem>(2, 1, params), std::invalid_argument);
  params = {};
  params.inner.lbfgs_memory = -3;
  EXPECT_THROW(AlmSolver<DistanceProblem>(2, 1, params), std::invalid_argument);
  EXPECT_THROW(AlmSolver<DistanceProblem>(2, -1), std::invalid_argument);
}

}  // namespace
}  // namespace sidestep
