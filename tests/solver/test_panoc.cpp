// PANOC against independent references: the known minimiser of Rosenbrock, a long projected
// gradient run for Rosenbrock cut by a box, and an exact active-set enumeration for random
// strictly convex box QPs. Every converged solve is checked for its fixed-point residual,
// recomputed here from the objective, and for KKT signs. Also: budgets (iterations, time)
// and non-finite values end a solve with the right status and a finite point.

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "sidestep/solver/panoc.hpp"

namespace sidestep {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

/// Chained Rosenbrock: sum_i 100 (z_{i+1} - z_i^2)^2 + (1 - z_i)^2, minimiser (1, ..., 1).
struct Rosenbrock {
  double cost(ConstVectorRef z) const {
    double f = 0.0;
    for (Eigen::Index i = 0; i + 1 < z.size(); ++i) {
      const double a = z(i + 1) - z(i) * z(i);
      const double b = 1.0 - z(i);
      f += 100.0 * a * a + b * b;
    }
    return f;
  }
  double cost_gradient(ConstVectorRef z, VectorRef grad) const {
    grad.setZero();
    double f = 0.0;
    for (Eigen::Index i = 0; i + 1 < z.size(); ++i) {
      const double a = z(i + 1) - z(i) * z(i);
      const double b = 1.0 - z(i);
      f += 100.0 * a * a + b * b;
      grad(i) += -400.0 * a * z(i) - 2.0 * b;
      grad(i + 1) += 200.0 * a;
    }
    return f;
  }
};

/// 1/2 z'Qz + q'z.
struct Quadratic {
  Eigen::MatrixXd q_matrix;
  Eigen::VectorXd q_vector;
  double cost(ConstVectorRef z) const { return 0.5 * z.dot(q_matrix * z) + q_vector.dot(z); }
  double cost_gradient(ConstVectorRef z, VectorRef grad) const {
    grad.noalias() = q_matrix * z;
    const double f = 0.5 * z.dot(grad) + q_vector.dot(z);
    grad += q_vector;
    return f;
  }
};

template <class F>
Eigen::VectorXd gradient_of(const F& f, const Eigen::VectorXd& z) {
  Eigen::VectorXd g(z.size());
  f.cost_gradient(z, g);
  return g;
}

/// ||z - P(z - gamma grad f(z))||_inf / gamma, recomputed from the objective.
template <class F>
double fixed_point_residual(const F& f, const Eigen::VectorXd& z, const Eigen::VectorXd& lo,
                            const Eigen::VectorXd& hi, double gamma) {
  const Eigen::VectorXd g = gradient_of(f, z);
  const Eigen::VectorXd projected = (z - gamma * g).cwiseMax(lo).cwiseMin(hi);
  return (z - projected).lpNorm<Eigen::Infinity>() / gamma;
}

bool in_box(const Eigen::VectorXd& z, const Eigen::VectorXd& lo, const Eigen::VectorXd& hi) {
  return (z.array() >= lo.array()).all() && (z.array() <= hi.array()).all();
}

/// The Hessian of chained Rosenbrock (n x n, tridiagonal), for the Newton polish below.
Eigen::MatrixXd rosenbrock_hessian(const Eigen::VectorXd& z) {
  const Eigen::Index n = z.size();
  Eigen::MatrixXd h = Eigen::MatrixXd::Zero(n, n);
  for (Eigen::Index i = 0; i + 1 < n; ++i) {
    h(i, i) += 1200.0 * z(i) * z(i) - 400.0 * z(i + 1) + 2.0;
    h(i + 1, i + 1) += 200.0;
    h(i, i + 1) -= 400.0 * z(i);
    h(i + 1, i) -= 400.0 * z(i);
  }
  return h;
}

/// The reference for boxed Rosenbrock, independent of PANOC: a long projected-gradient run
/// with Armijo backtracking along the projection arc (slow but simple and monotone) finds
/// the active set, then Newton's method on the free variables (exact Hessian, bounds fixed)
/// polishes the point to round-off. The polish is needed: near the minimiser the Armijo
/// test compares decreases of phi far below eps |phi|, so projected gradient alone stalls
/// at a fixed-point residual of about 1e-7 however long it runs.
Eigen::VectorXd projected_gradient_reference(const Rosenbrock& f, Eigen::VectorXd z,
                                             const Eigen::VectorXd& lo,
                                             const Eigen::VectorXd& hi) {
  z = z.cwiseMax(lo).cwiseMin(hi);
  const Eigen::Index n = z.size();
  Eigen::VectorXd g(n);
  double fz = f.cost_gradient(z, g);
  double step = 1.0;
  for (int it = 0; it < 20'000; ++it) {
    if ((z - (z - g).cwiseMax(lo).cwiseMin(hi)).lpNorm<Eigen::Infinity>() < 1e-6) break;
    step *= 2.0;
    for (;;) {
      const Eigen::VectorXd trial = (z - step * g).cwiseMax(lo).cwiseMin(hi);
      const double ft = f.cost(trial);
      if (ft <= fz - 1e-4 / step * (trial - z).squaredNorm() || step < 1e-20) {
        z = trial;
        break;
      }
      step *= 0.5;
    }
    fz = f.cost_gradient(z, g);
  }
  // Active: at a bound with the gradient pushing out of the box. Free: the rest.
  std::vector<Eigen::Index> free;
  for (Eigen::Index i = 0; i < n; ++i) {
    const bool active = (z(i) == hi(i) && g(i) < 0.0) || (z(i) == lo(i) && g(i) > 0.0);
    if (!active) free.push_back(i);
  }
  const Eigen::Index nf = static_cast<Eigen::Index>(free.size());
  for (int it = 0; it < 20 && nf > 0; ++it) {
    const Eigen::MatrixXd h = rosenbrock_hessian(z);
    Eigen::MatrixXd hff(nf, nf);
    Eigen::VectorXd gf(nf);
    for (Eigen::Index a = 0; a < nf; ++a) {
      gf(a) = g(free[a]);
      for (Eigen::Index b = 0; b < nf; ++b) hff(a, b) = h(free[a], free[b]);
    }
    const Eigen::VectorXd dz = hff.llt().solve(-gf);
    for (Eigen::Index a = 0; a < nf; ++a) z(free[a]) += dz(a);
    f.cost_gradient(z, g);
    if (dz.lpNorm<Eigen::Infinity>() < 1e-15) break;
  }
  return z;
}

/// The exact minimiser of a strictly convex box QP: tries every assignment of each variable
/// to free / lower / upper and keeps the one that satisfies the KKT conditions.
Eigen::VectorXd box_qp_by_enumeration(const Quadratic& qp, const Eigen::VectorXd& lo,
                                      const Eigen::VectorXd& hi) {
  const int n = static_cast<int>(lo.size());
  int combinations = 1;
  for (int i = 0; i < n; ++i) combinations *= 3;
  for (int code = 0; code < combinations; ++code) {
    std::vector<int> state(n);  // 0 free, 1 at lo, 2 at hi
    std::vector<int> free;
    Eigen::VectorXd z = Eigen::VectorXd::Zero(n);
    for (int i = 0, c = code; i < n; ++i, c /= 3) {
      state[i] = c % 3;
      if (state[i] == 0) free.push_back(i);
      if (state[i] == 1) z(i) = lo(i);
      if (state[i] == 2) z(i) = hi(i);
    }
    const int nf = static_cast<int>(free.size());
    if (nf > 0) {
      // Q_FF z_F = -(q_F + Q_F,fixed z_fixed), with z_F = 0 in z while forming the rhs.
      Eigen::MatrixXd qff(nf, nf);
      Eigen::VectorXd rhs(nf);
      const Eigen::VectorXd fixed_part = qp.q_matrix * z + qp.q_vector;
      for (int a = 0; a < nf; ++a) {
        rhs(a) = -fixed_part(free[a]);
        for (int b = 0; b < nf; ++b) qff(a, b) = qp.q_matrix(free[a], free[b]);
      }
      const Eigen::VectorXd zf = qff.llt().solve(rhs);
      for (int a = 0; a < nf; ++a) z(free[a]) = zf(a);
    }
    const Eigen::VectorXd g = qp.q_matrix * z + qp.q_vector;
    bool kkt = true;
    for (int i = 0; i < n && kkt; ++i) {
      if (state[i] == 0) kkt = z(i) >= lo(i) - 1e-12 && z(i) <= hi(i) + 1e-12;
      if (state[i] == 1) kkt = g(i) >= -1e-12;  // multiplier of z >= lo
      if (state[i] == 2) kkt = g(i) <= 1e-12;   // multiplier of z <= hi
    }
    if (kkt) return z;
  }
  ADD_FAILURE() << "no KKT point found";
  return Eigen::VectorXd::Zero(n);
}

PanocParams tight(double tolerance, int max_iterations = 2000) {
  PanocParams params;
  params.tolerance = tolerance;
  params.max_iterations = max_iterations;
  return params;
}

Eigen::VectorXd rosenbrock_start(int n) {
  Eigen::VectorXd z = Eigen::VectorXd::Ones(n);
  for (int i = 0; i < n; i += 2) z(i) = -1.2;
  return z;
}

TEST(Panoc, ConvergesOnRosenbrockToKnownMinimiserWithinTolerance) {
  for (int n : {2, 10}) {
    const Rosenbrock f;
    const Eigen::VectorXd lo = Eigen::VectorXd::Constant(n, -kInf);
    const Eigen::VectorXd hi = Eigen::VectorXd::Constant(n, kInf);
    Eigen::VectorXd z = rosenbrock_start(n);
    PanocSolver solver(n, tight(1e-10));
    const PanocStats stats = solver.solve(f, lo, hi, z);
    ASSERT_EQ(stats.status, SolverStatus::Converged) << "n = " << n;
    EXPECT_LE(stats.residual, 1e-10);
    EXPECT_LE(fixed_point_residual(f, z, lo, hi, stats.step_size), 1e-10);
    EXPECT_LT((z - Eigen::VectorXd::Ones(n)).lpNorm<Eigen::Infinity>(), 1e-8) << "n = " << n;
    EXPECT_NEAR(stats.cost, f.cost(z), 1e-15);
    std::printf("[ panoc ] rosenbrock n=%d: %d iterations, residual %.2e, |z-1| %.2e, "
                "%d gradients, %d costs, %d L-BFGS rejected\n",
                n, stats.iterations, stats.residual,
                (z - Eigen::VectorXd::Ones(n)).lpNorm<Eigen::Infinity>(),
                stats.gradient_evaluations, stats.cost_evaluations, stats.lbfgs_rejected);
  }
}

TEST(Panoc, ConvergesOnRosenbrockWithBoxToAnalyticMinimiser) {
  // z1 <= 0.5 cuts off (1, 1): the minimiser is z1 = 0.5 (active, d f/d z1 = -1 < 0), and
  // z2 = z1^2 = 0.25 where the first term vanishes.
  const Rosenbrock f;
  const Eigen::Vector2d lo(-2.0, -2.0), hi(0.5, 2.0);
  Eigen::VectorXd z = rosenbrock_start(2);
  PanocSolver solver(2, tight(1e-10));
  const PanocStats stats = solver.solve(f, lo, hi, z);
  ASSERT_EQ(stats.status, SolverStatus::Converged);
  EXPECT_TRUE(in_box(z, lo, hi));
  EXPECT_LE(fixed_point_residual(f, z, lo, hi, stats.step_size), 1e-10);
  EXPECT_NEAR(z(0), 0.5, 1e-12);
  EXPECT_NEAR(z(1), 0.25, 1e-9);
  const Eigen::VectorXd g = gradient_of(f, z);
  EXPECT_NEAR(g(0), -1.0, 1e-6);  // the upper bound's multiplier, -g(0) = 1 > 0
  std::printf("[ panoc ] boxed rosenbrock n=2: %d iterations, residual %.2e\n", stats.iterations,
              stats.residual);
}

TEST(Panoc, ConvergesOnRosenbrockWithBoxToLongProjectedGradientReference) {
  const int n = 10;
  const Rosenbrock f;
  const Eigen::VectorXd lo = Eigen::VectorXd::Constant(n, -2.0);
  const Eigen::VectorXd hi = Eigen::VectorXd::Constant(n, 0.8);
  const Eigen::VectorXd start = Eigen::VectorXd::Zero(n);
  const Eigen::VectorXd reference = projected_gradient_reference(f, start, lo, hi);
  // The reference is a KKT point: in the box (the polish kept its free variables inside),
  // stationary to round-off.
  ASSERT_TRUE(in_box(reference, lo, hi));
  ASSERT_LT(fixed_point_residual(f, reference, lo, hi, 1.0), 1e-12);
  // The box must really cut the unconstrained minimiser off.
  ASSERT_GT((reference - Eigen::VectorXd::Ones(n)).lpNorm<Eigen::Infinity>(), 0.1);

  Eigen::VectorXd z = start;
  PanocSolver solver(n, tight(1e-10));
  const PanocStats stats = solver.solve(f, lo, hi, z);
  ASSERT_EQ(stats.status, SolverStatus::Converged);
  EXPECT_TRUE(in_box(z, lo, hi));
  EXPECT_LE(fixed_point_residual(f, z, lo, hi, stats.step_size), 1e-10);
  EXPECT_LT((z - reference).lpNorm<Eigen::Infinity>(), 1e-8);
  // KKT signs: at an active upper bound the gradient points out (g <= 0), elsewhere g = 0.
  const Eigen::VectorXd g = gradient_of(f, z);
  int active = 0;
  for (int i = 0; i < n; ++i) {
    if (hi(i) - z(i) < 1e-9) {
      ++active;
      EXPECT_LE(g(i), 1e-10) << i;
    } else {
      EXPECT_LE(std::abs(g(i)), 1e-10) << i;
    }
  }
  EXPECT_GT(active, 0);
  std::printf("[ panoc ] boxed rosenbrock n=10: %d iterations, residual %.2e, |z-ref| %.2e, "
              "%d active\n",
              stats.iterations, stats.residual, (z - reference).lpNorm<Eigen::Infinity>(), active);
}

/// 20 random strictly convex box QPs (n = 6) against the exact active-set solution, with
/// the given direction and, if `scaled`, a random diagonal scaling s in [0.1, 10].
void solve_random_box_qps(bool structured, bool scaled) {
  std::mt19937 rng(2024);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  const int n = 6;
  int total_iterations = 0;
  double worst_error = 0.0;
  PanocParams params = tight(1e-9);
  params.structured = structured;
  PanocSolver solver(n, params);
  for (int trial = 0; trial < 20; ++trial) {
    Quadratic qp;
    Eigen::MatrixXd m(n, n);
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < n; ++j) m(i, j) = uniform(rng);
    }
    qp.q_matrix = m * m.transpose() + 0.1 * Eigen::MatrixXd::Identity(n, n);
    qp.q_vector = Eigen::VectorXd(n);
    Eigen::VectorXd lo(n), hi(n), scaling(n);
    for (int i = 0; i < n; ++i) {
      qp.q_vector(i) = 3.0 * uniform(rng);
      lo(i) = -0.55 + 0.45 * uniform(rng);  // in [-1, -0.1]
      hi(i) = 0.55 + 0.45 * uniform(rng);   // in [0.1, 1]
      scaling(i) = std::pow(10.0, uniform(rng));
    }
    if (scaled) {
      solver.set_scaling(scaling);
    } else {
      solver.clear_scaling();
    }
    const Eigen::VectorXd exact = box_qp_by_enumeration(qp, lo, hi);
    Eigen::VectorXd z = Eigen::VectorXd::Zero(n);
    const PanocStats stats = solver.solve(qp, lo, hi, z);
    ASSERT_EQ(stats.status, SolverStatus::Converged) << "trial " << trial;
    EXPECT_TRUE(in_box(z, lo, hi));
    // With a scaling too, the residual of z recomputed with the reported step is within
    // the tolerance (the solver's criterion bounds it).
    EXPECT_LE(fixed_point_residual(qp, z, lo, hi, stats.step_size), 1e-9);
    // Error bound of a strongly convex problem: ||z - z*|| <= residual (1 + gamma L) / (gamma mu)
    // roughly; with mu >= 0.1 and gamma L = 0.95 this is < 1e-6 for a 1e-9 residual.
    const double error = (z - exact).lpNorm<Eigen::Infinity>();
    EXPECT_LT(error, 1e-7) << "trial " << trial;
    worst_error = std::max(worst_error, error);
    // Multiplier signs of the exact active set, read from PANOC's gradient.
    const Eigen::VectorXd g = gradient_of(qp, z);
    for (int i = 0; i < n; ++i) {
      if (exact(i) == lo(i)) {
        EXPECT_GE(g(i), -1e-9);
      } else if (exact(i) == hi(i)) {
        EXPECT_LE(g(i), 1e-9);
      } else {
        EXPECT_LE(std::abs(g(i)), 1e-9);
      }
    }
    total_iterations += stats.iterations;
  }
  std::printf("[ panoc ] 20 box QPs n=6 (%s%s): %.1f iterations on average, worst |z - z*| %.2e\n",
              structured ? "structured" : "plain", scaled ? ", scaled" : "",
              total_iterations / 20.0, worst_error);
}

TEST(Panoc, SolvesRandomStrictlyConvexBoxQpsToExactActiveSetSolution) {
  solve_random_box_qps(/*structured=*/true, /*scaled=*/false);
}

TEST(Panoc, PlainLbfgsDirectionSolvesRandomBoxQpsToExactActiveSetSolution) {
  solve_random_box_qps(/*structured=*/false, /*scaled=*/false);
}

TEST(Panoc, ScaledSolveReachesExactBoxQpSolutionWithResidualOfUnscaledZ) {
  solve_random_box_qps(/*structured=*/true, /*scaled=*/true);
  solve_random_box_qps(/*structured=*/false, /*scaled=*/true);
}

TEST(Panoc, ScaledSolveOfBadlyScaledRosenbrockConvergesToKnownMinimiser) {
  // phi(w) = rosenbrock(w ./ d) has its minimiser at d; scaling by s = d undoes it exactly.
  const int n = 10;
  const Rosenbrock f;
  Eigen::VectorXd d(n);
  for (int i = 0; i < n; ++i) d(i) = std::pow(10.0, (i % 5) - 2.0);  // 1e-2 .. 1e2
  struct Stretched {
    const Rosenbrock& f;
    const Eigen::VectorXd& d;
    double cost(ConstVectorRef z) const { return f.cost(z.cwiseQuotient(d)); }
    double cost_gradient(ConstVectorRef z, VectorRef grad) const {
      const double value = f.cost_gradient(z.cwiseQuotient(d), grad);
      grad = grad.cwiseQuotient(d);
      return value;
    }
  } stretched{f, d};
  const Eigen::VectorXd lo = Eigen::VectorXd::Constant(n, -kInf);
  const Eigen::VectorXd hi = Eigen::VectorXd::Constant(n, kInf);
  Eigen::VectorXd z = rosenbrock_start(n).cwiseProduct(d);
  PanocSolver solver(n, tight(1e-10));
  solver.set_scaling(d);
  const PanocStats stats = solver.solve(stretched, lo, hi, z);
  ASSERT_EQ(stats.status, SolverStatus::Converged);
  // Recomputed outside the solver, the residual carries the gradient's rounding: near the
  // minimiser d phi / d z_i is a cancellation of terms up to 400 |w|^3 / d_i = 4e4, so
  // ~1e-11 per term (an FMA build, SIDESTEP_NATIVE, can round differently from the solver's
  // own evaluation: 1.16e-10 was measured against the tolerance 1e-10 with the compiler
  // free to fuse a * b + c). The bound allows for that rounding; the solver's own residual
  // is at most the tolerance (Converged).
  EXPECT_LE(fixed_point_residual(stretched, z, lo, hi, stats.step_size), 2e-10);
  EXPECT_LT((z.cwiseQuotient(d) - Eigen::VectorXd::Ones(n)).lpNorm<Eigen::Infinity>(), 1e-8);
  // Without the scaling the stretched problem (curvatures 1e-4 .. 1e4 times Rosenbrock's)
  // is far harder.
  Eigen::VectorXd z_unscaled = rosenbrock_start(n).cwiseProduct(d);
  const PanocStats unscaled =
      PanocSolver(n, tight(1e-10, 20 * stats.iterations)).solve(stretched, lo, hi, z_unscaled);
  EXPECT_GT(unscaled.iterations, 5 * stats.iterations);
  std::printf("[ panoc ] stretched rosenbrock n=10: %d iterations scaled, %d unscaled (%s)\n",
              stats.iterations, unscaled.iterations,
              std::string(to_string(unscaled.status)).c_str());
  EXPECT_THROW(solver.set_scaling(Eigen::VectorXd::Zero(n)), std::invalid_argument);
  EXPECT_THROW(solver.set_scaling(Eigen::VectorXd::Ones(n + 1)), std::invalid_argument);
}

TEST(Panoc, LbfgsDirectionsNeedFarFewerIterationsThanProjectedGradient) {
  const int n = 10;
  const Rosenbrock f;
  const Eigen::VectorXd lo = Eigen::VectorXd::Constant(n, -kInf);
  const Eigen::VectorXd hi = Eigen::VectorXd::Constant(n, kInf);
  PanocParams with_lbfgs = tight(1e-6, 200000);
  PanocParams without = with_lbfgs;
  without.lbfgs_memory = 0;
  Eigen::VectorXd z1 = rosenbrock_start(n), z0 = rosenbrock_start(n);
  const PanocStats s1 = PanocSolver(n, with_lbfgs).solve(f, lo, hi, z1);
  const PanocStats s0 = PanocSolver(n, without).solve(f, lo, hi, z0);
  ASSERT_EQ(s1.status, SolverStatus::Converged);
  ASSERT_EQ(s0.status, SolverStatus::Converged);
  EXPECT_EQ(s0.line_search_backtracks, 0);  // no direction, no line search
  EXPECT_EQ(s0.forward_backward_steps, s0.iterations);
  EXPECT_LT(10 * s1.iterations, s0.iterations);
  std::printf("[ panoc ] rosenbrock n=10 to 1e-6: %d iterations with L-BFGS(10), %d without\n",
              s1.iterations, s0.iterations);
}

TEST(Panoc, StopsAtMaxIterationsWithFeasibleForwardBackwardPoint) {
  const int n = 10;
  const Rosenbrock f;
  const Eigen::VectorXd lo = Eigen::VectorXd::Constant(n, -0.5);
  const Eigen::VectorXd hi = Eigen::VectorXd::Constant(n, 0.9);
  Eigen::VectorXd z = Eigen::VectorXd::Zero(n);
  PanocSolver solver(n, tight(1e-12, 5));
  const PanocStats stats = solver.solve(f, lo, hi, z);
  EXPECT_EQ(stats.status, SolverStatus::MaxIterations);
  EXPECT_EQ(stats.iterations, 5);
  EXPECT_TRUE(in_box(z, lo, hi));
  EXPECT_DOUBLE_EQ(stats.cost, f.cost(z));
  EXPECT_LT(stats.cost, f.cost(Eigen::VectorXd::Zero(n)));  // it did descend
}

TEST(Panoc, StopsOnTinyTimeLimitWithinOneIteration) {
  const int n = 200000;  // one gradient takes far longer than the limit
  const Rosenbrock f;
  const Eigen::VectorXd lo = Eigen::VectorXd::Constant(n, -2.0);
  const Eigen::VectorXd hi = Eigen::VectorXd::Constant(n, 2.0);
  Eigen::VectorXd z = Eigen::VectorXd::Zero(n);
  PanocParams params = tight(1e-10, 1000);
  params.time_limit = 1e-6;
  PanocSolver solver(n, params);
  const PanocStats stats = solver.solve(f, lo, hi, z);
  EXPECT_EQ(stats.status, SolverStatus::TimeLimit);
  EXPECT_LE(stats.iterations, 1);
  EXPECT_TRUE(z.allFinite());
  EXPECT_TRUE(in_box(z, lo, hi));
}

/// ||z - 3||^2, but NaN where z_0 > 1 (e.g. outside the domain of a model).
struct NanBeyondOne {
  double cost(ConstVectorRef z) const {
    if (z(0) > 1.0) return std::numeric_limits<double>::quiet_NaN();
    return (z.array() - 3.0).square().sum();
  }
  double cost_gradient(ConstVectorRef z, VectorRef grad) const {
    grad = 2.0 * (z.array() - 3.0).matrix();
    return cost(z);
  }
};

TEST(Panoc, NonFiniteCostGivesNotFiniteAndLastFiniteIterate) {
  // From 0 the first forward-backward point is 0.475 * 6 = 2.85 > 1: phi is NaN there.
  const NanBeyondOne f;
  const Eigen::VectorXd lo = Eigen::VectorXd::Constant(2, -10.0);
  const Eigen::VectorXd hi = Eigen::VectorXd::Constant(2, 10.0);
  Eigen::VectorXd z = Eigen::VectorXd::Zero(2);
  PanocSolver solver(2, tight(1e-8));
  const PanocStats stats = solver.solve(f, lo, hi, z);
  EXPECT_EQ(stats.status, SolverStatus::NotFinite);
  ASSERT_TRUE(z.allFinite());
  EXPECT_LE(z(0), 1.0);
  EXPECT_TRUE(std::isfinite(f.cost(z)));
  EXPECT_DOUBLE_EQ(stats.cost, f.cost(z));
}

TEST(Panoc, NonFiniteStartGivesNotFiniteWithoutTouchingZ) {
  const NanBeyondOne f;
  const Eigen::VectorXd lo = Eigen::VectorXd::Constant(2, -10.0);
  const Eigen::VectorXd hi = Eigen::VectorXd::Constant(2, 10.0);
  Eigen::VectorXd z(2);
  z << 5.0, 0.0;  // phi(z) = NaN
  PanocSolver solver(2);
  EXPECT_EQ(solver.solve(f, lo, hi, z).status, SolverStatus::NotFinite);
  EXPECT_EQ(z, Eigen::Vector2d(5.0, 0.0));
}

TEST(Panoc, CrossedBoundsGiveInfeasible) {
  const Rosenbrock f;
  const Eigen::Vector2d lo(0.0, 1.0), hi(1.0, 0.0);
  Eigen::VectorXd z = Eigen::VectorXd::Zero(2);
  PanocSolver solver(2);
  EXPECT_EQ(solver.solve(f, lo, hi, z).status, SolverStatus::Infeasible);
}

TEST(Panoc, ABoxWithNoPointIsInfeasible) {
  const Rosenbrock f;
  const double inf = std::numeric_limits<double>::infinity();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  PanocSolver solver(2);
  for (const auto& [lo, hi] : {std::pair{Eigen::Vector2d(inf, 0.0), Eigen::Vector2d(inf, 1.0)},
                               std::pair{Eigen::Vector2d(-1.0, -inf), Eigen::Vector2d(1.0, -inf)},
                               std::pair{Eigen::Vector2d(nan, 0.0), Eigen::Vector2d(1.0, 1.0)}}) {
    Eigen::VectorXd z = Eigen::VectorXd::Zero(2);
    EXPECT_EQ(solver.solve(f, lo, hi, z).status, SolverStatus::Infeasible);
    EXPECT_EQ(z, Eigen::Vector2d::Zero());
  }
}

// A NaN tolerance or time limit ends the solve at once (NotFinite, z untouched): a NaN time
// limit compared false and never stopped it, a NaN tolerance ran the whole budget. Limits
// that are numbers but cannot be met end with their own status.
TEST(Panoc, NanLimitsAreNotFiniteAndUnmeetableOnesEndWithTheirStatus) {
  const Rosenbrock f;
  const Eigen::Vector2d lo(-2.0, -2.0), hi(2.0, 2.0);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  PanocSolver solver(2);
  const Eigen::Vector2d start(-1.2, 1.0);
  for (const PanocLimits& limits : {PanocLimits{nan, 100, 1.0}, PanocLimits{1e-8, 100, nan}}) {
    Eigen::VectorXd z = start;
    const PanocStats stats = solver.solve(f, lo, hi, z, limits);
    EXPECT_EQ(stats.status, SolverStatus::NotFinite);
    EXPECT_EQ(stats.iterations, 0);
    EXPECT_EQ(stats.gradient_evaluations, 0);
    EXPECT_EQ(z, start);
  }
  Eigen::VectorXd z = start;
  EXPECT_EQ(solver.solve(f, lo, hi, z, PanocLimits{-1.0, 20, 1.0}).status,
            SolverStatus::MaxIterations);
  z = start;
  EXPECT_EQ(solver.solve(f, lo, hi, z, PanocLimits{1e-8, 100, -1.0}).status,
            SolverStatus::TimeLimit);
}

/// phi = 3 whatever z, for the empty problem.
struct Constant {
  double cost(ConstVectorRef) const { return 3.0; }
  double cost_gradient(ConstVectorRef, VectorRef) const { return 3.0; }
};

TEST(Panoc, AnEmptyProblemConvergesAtOnce) {
  PanocSolver solver(0);
  Eigen::VectorXd z(0);
  const Eigen::VectorXd none(0);
  const PanocStats stats = solver.solve(Constant{}, none, none, z);
  EXPECT_EQ(stats.status, SolverStatus::Converged);
  EXPECT_EQ(stats.residual, 0.0);
  EXPECT_EQ(stats.cost, 3.0);
}

TEST(Panoc, RejectsBadParamsAtSetup) {
  PanocParams params;
  params.tolerance = 0.0;
  EXPECT_THROW(PanocSolver(2, params), std::invalid_argument);
  params = {};
  params.step_size_factor = 1.0;
  EXPECT_THROW(PanocSolver(2, params), std::invalid_argument);
  params = {};
  params.lbfgs_memory = -1;
  EXPECT_THROW(PanocSolver(2, params), std::invalid_argument);
  // Beyond kMaxLbfgsMemory (a huge value threw bad_alloc sizing the pairs).
  params.lbfgs_memory = kMaxLbfgsMemory + 1;
  EXPECT_THROW(PanocSolver(2, params), std::invalid_argument);
  params.lbfgs_memory = std::numeric_limits<int>::max();
  EXPECT_THROW(PanocSolver(2, params), std::invalid_argument);
  params.lbfgs_memory = kMaxLbfgsMemory;
  EXPECT_NO_THROW(PanocSolver(2, params));
  EXPECT_THROW(PanocSolver(-1), std::invalid_argument);
}

}  // namespace
}  // namespace sidestep
