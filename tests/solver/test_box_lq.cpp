// BoxLqSolver on random and strongly unstable instances against the KKT conditions computed
// by the reference code's own costate recursion (box_lq_reference.hpp). The DARE, warm-start
// and budget tests are in test_box_lq_lqr.cpp; enumeration, dense-solver and error tests in
// test_box_lq_cases.cpp.

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

#include "box_lq_reference.hpp"
#include "sidestep/solver/box_lq.hpp"

namespace sidestep {
namespace {

using namespace box_lq_test;

struct RandomSummary {
  int instances = 0;
  int unstable = 0;  // spectral radius of A > 1
  int with_active_bounds = 0;
  int with_free_components = 0;
  double worst_kkt = 0.0;
  int max_iterations = 0;
  int interior_iterations = 0;  // summed, with BoxLqStart::Interior
  int active_set_iterations = 0;            // summed, of the solves checked
  int reference_active_set_iterations = 0;  // summed, of the default start (Interior only)
  double worst_difference = 0.0;  // between the two starts' results (Interior only)
  int lower_only_on_bound = 0;    // lower-only components (u_max = +inf) ending on u_min
  int without_interior_iterations = 0;  // Interior only: solves whose interior phase did not run
  int decrease_checked = 0;  // warm starts whose decrease was checked and is not negligible
};

// Which one-sided bounds the instances have: random_instance's upper-only ones (Upper); each
// of them turned into a lower-only one, u_min = -u_max, u_max = +inf (Lower); or every
// component made lower-only: upper-only bounds mirrored as for Lower, a two-sided box or a
// fixed input keeping u_min, a free input getting u_min = -0.5 (AllLower; no fixed inputs
// are left).
enum class OneSided { Upper, Lower, AllLower };

template <int NX, int NU>
void check_random_instances(unsigned seed, int count, RandomSummary& summary,
                            BoxLqStart start = BoxLqStart::WarmStart,
                            OneSided one_sided = OneSided::Upper) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> horizon(1, 25);
  for (int trial = 0; trial < count; ++trial) {
    Instance<NX, NU> in = random_instance<NX, NU>(rng, horizon(rng));
    for (int i = 0; i < NU && one_sided != OneSided::Upper; ++i) {
      double& lo = in.problem.u_min(i);
      double& hi = in.problem.u_max(i);
      if (lo == -kInf && hi < kInf) {
        lo = -hi;
        hi = kInf;
      } else if (one_sided == OneSided::AllLower) {
        if (lo == -kInf) lo = -0.5;
        hi = kInf;
      }
    }
    BoxLqSolver<NX, NU> solver(in.problem);
    auto first_inputs = solver.inputs();  // the start, which solve() projects onto the box
    for (auto& u : first_inputs) u = u.cwiseMax(in.problem.u_min).cwiseMin(in.problem.u_max);
    const BoxLqStats stats = solver.solve(in.x0, in.linear, start);
    if (start == BoxLqStart::WarmStart && !solver.input_weight_regularised()) {
      // The decrease summed over the steps is the objective's, f(start) - f(result), here
      // evaluated independently (objective() simulates the states), up to the rounding of
      // that difference.
      const double f_start = objective(in, first_inputs);
      const double f_end = objective(in, solver.inputs());
      EXPECT_NEAR(stats.decrease, f_start - f_end,
                  1e-9 * (1.0 + std::abs(f_start) + std::abs(f_end)))
          << "trial " << trial;
      if (f_start - f_end > 1e-6 * (1.0 + std::abs(f_start))) ++summary.decrease_checked;
    }
    if (start == BoxLqStart::Interior) {
      EXPECT_TRUE(std::isnan(stats.decrease)) << "the interior phase is not tracked";
      // The same minimiser as from the default start (the problem is strictly convex: R is
      // regularised), to the KKT tolerance's effect on u.
      BoxLqSolver<NX, NU> reference(in.problem);
      const BoxLqStats reference_stats = reference.solve(in.x0, in.linear);
      ASSERT_EQ(reference_stats.status, SolverStatus::Converged);
      summary.reference_active_set_iterations += reference_stats.iterations;
      for (std::size_t k = 0; k < solver.inputs().size(); ++k) {
        summary.worst_difference = std::max(
            summary.worst_difference,
            (solver.inputs()[k] - reference.inputs()[k]).template lpNorm<Eigen::Infinity>());
      }
      summary.interior_iterations += stats.interior_iterations;
      if (stats.interior_iterations == 0) ++summary.without_interior_iterations;
    }
    ASSERT_EQ(stats.status, SolverStatus::Converged) << "trial " << trial;
    const Kkt kkt = kkt_conditions(in, solver.inputs());
    EXPECT_LE(kkt.worst(), 1e-8) << "trial " << trial << " stationarity " << kkt.stationarity
                                 << " complementarity " << kkt.complementarity;
    // (d) the bounds hold exactly, not to a tolerance.
    EXPECT_EQ(kkt.primal, 0.0) << "trial " << trial;
    EXPECT_LE(stats.kkt_residual, 1e-10);
    ++summary.instances;
    summary.active_set_iterations += stats.iterations;
    summary.unstable += spectral_radius(in.problem.a) > 1.0 ? 1 : 0;
    summary.with_active_bounds += kkt.active > 0 ? 1 : 0;
    summary.with_free_components += kkt.free > 0 ? 1 : 0;
    summary.worst_kkt = std::max(summary.worst_kkt, kkt.worst());
    summary.max_iterations = std::max(summary.max_iterations, stats.iterations);
    for (const auto& u : solver.inputs()) {
      for (int i = 0; i < NU; ++i) {
        const double lo = in.problem.u_min(i);
        if (lo > -kInf && in.problem.u_max(i) == kInf && u(i) == lo) ++summary.lower_only_on_bound;
      }
    }
  }
}

TEST(BoxLq, RandomInstancesSatisfyKktConditionsWithinOneEMinusEight) {
  RandomSummary summary;
  check_random_instances<6, 3>(1, 150, summary);
  check_random_instances<4, 2>(2, 150, summary);
  check_random_instances<3, 1>(3, 100, summary);
  check_random_instances<8, 4>(4, 60, summary);
  EXPECT_EQ(summary.instances, 460);
  // The instances exercise both bound-active and free components.
  EXPECT_GE(summary.with_active_bounds, summary.instances * 9 / 10);
  EXPECT_GE(summary.with_free_components, summary.instances * 8 / 10);
  // ... and open-loop unstable systems (spectral radius up to 1.1).
  EXPECT_GE(summary.unstable, summary.instances / 10);
  // BoxLqStats::decrease was checked against the objective on most of them.
  EXPECT_GE(summary.decrease_checked, summary.instances / 2);
  RecordProperty("worst_kkt", scientific(summary.worst_kkt));
  RecordProperty("max_iterations", summary.max_iterations);
  RecordProperty("decrease_checked", summary.decrease_checked);
}

struct UpdateSummary {
  int solves = 0;
  int factorisations = 0;            // with factor_updates
  int updates = 0;                   // stage updates, with factor_updates
  int reference_factorisations = 0;  // without
  double worst_kkt = 0.0;
  double worst_difference = 0.0;  // between the results with and without
};

// Each instance solved cold, then warm from that solution for a moved x0 (the MPC's pattern:
// the cached factors of the first solve are updated in the second), with and without
// BoxLqParams::factor_updates.
template <int NX, int NU>
void check_factor_updates(unsigned seed, int count, UpdateSummary& summary) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> horizon(1, 25);
  std::normal_distribution<double> normal(0.0, 1.0);
  for (int trial = 0; trial < count; ++trial) {
    Instance<NX, NU> in = random_instance<NX, NU>(rng, horizon(rng));
    BoxLqParams params;
    params.factor_updates = true;
    BoxLqSolver<NX, NU> solver(in.problem, params);
    BoxLqSolver<NX, NU> reference(in.problem);
    for (int solve = 0; solve < 2; ++solve) {
      if (solve == 1) {
        for (int i = 0; i < NX; ++i) in.x0(i) += 0.5 * normal(rng);
      }
      const BoxLqStats stats = solver.solve(in.x0, in.linear);
      const BoxLqStats reference_stats = reference.solve(in.x0, in.linear);
      ASSERT_EQ(stats.status, SolverStatus::Converged) << "trial " << trial << " solve " << solve;
      ASSERT_EQ(reference_stats.status, SolverStatus::Converged);
      const Kkt kkt = kkt_conditions(in, solver.inputs());
      EXPECT_LE(kkt.worst(), 1e-8) << "trial " << trial << " solve " << solve;
      EXPECT_EQ(kkt.primal, 0.0);
      summary.worst_kkt = std::max(summary.worst_kkt, kkt.worst());
      for (std::size_t k = 0; k < solver.inputs().size(); ++k) {
        summary.worst_difference = std::max(
            summary.worst_difference,
            (solver.inputs()[k] - reference.inputs()[k]).template lpNorm<Eigen::Infinity>());
      }
      EXPECT_EQ(reference_stats.factor_updates, 0);
      ++summary.solves;
      summary.factorisations += stats.factorisations;
      summary.updates += stats.factor_updates;
      summary.reference_factorisations += reference_stats.factorisations;
    }
  }
}

// factor_updates ends at the same exact minimiser, with stage updates in place of many of the
// stage factorisations (measured: 13706 factorisations and 10601 updates against 24307
// factorisations without).
TEST(BoxLq, FactorUpdatesReachTheSameMinimiserWithFewerFactorisations) {
  UpdateSummary summary;
  check_factor_updates<6, 3>(1, 150, summary);
  check_factor_updates<4, 2>(2, 150, summary);
  check_factor_updates<3, 1>(3, 100, summary);
  check_factor_updates<8, 4>(4, 60, summary);
  EXPECT_EQ(summary.solves, 920);
  EXPECT_LE(summary.worst_difference, 1e-9);
  // The updates run, and replace factorisations (measured: see RecordProperty).
  EXPECT_GE(summary.updates, summary.reference_factorisations / 10);
  EXPECT_LE(summary.factorisations, summary.reference_factorisations * 9 / 10);
  RecordProperty("worst_kkt", scientific(summary.worst_kkt));
  RecordProperty("worst_difference", scientific(summary.worst_difference));
  RecordProperty("factorisations", summary.factorisations);
  RecordProperty("updates", summary.updates);
  RecordProperty("reference_factorisations", summary.reference_factorisations);
}

// The interior start ends at the same exact minimiser, on the same instances (with one-sided,
// fixed and unbounded components among them); its interior-point iterations must have run.
TEST(BoxLq, InteriorStartReachesTheSameMinimiserOnRandomInstances) {
  RandomSummary summary;
  check_random_instances<6, 3>(1, 150, summary, BoxLqStart::Interior);
  check_random_instances<4, 2>(2, 150, summary, BoxLqStart::Interior);
  check_random_instances<3, 1>(3, 100, summary, BoxLqStart::Interior);
  check_random_instances<8, 4>(4, 60, summary, BoxLqStart::Interior);
  EXPECT_EQ(summary.instances, 460);
  EXPECT_GE(summary.interior_iterations, summary.instances);  // at least one each, on average
  EXPECT_LE(summary.worst_difference, 1e-9);
  // The interior-point phase finds most of the active set: the active-set phase after it
  // takes at most half the iterations the default start (the cold start P(0)) takes (measured:
  // 419 against 1384, after 3261 interior-point iterations).
  EXPECT_LE(2 * summary.active_set_iterations, summary.reference_active_set_iterations);
  RecordProperty("worst_kkt", scientific(summary.worst_kkt));
  RecordProperty("worst_difference", scientific(summary.worst_difference));
  RecordProperty("interior_iterations", summary.interior_iterations);
  RecordProperty("active_set_iterations", summary.active_set_iterations);
  RecordProperty("reference_active_set_iterations", summary.reference_active_set_iterations);
}

// Lower-only bounds (random_instance makes upper-only ones; here each is mirrored): both
// starts satisfy the KKT conditions, the interior start ends at the default's minimiser, and
// some of those bounds are active at the solution.
TEST(BoxLq, LowerOnlyBoundsAreSolvedFromBothStarts) {
  for (const BoxLqStart start : {BoxLqStart::WarmStart, BoxLqStart::Interior}) {
    RandomSummary summary;
    check_random_instances<6, 3>(5, 80, summary, start, OneSided::Lower);
    check_random_instances<3, 1>(6, 80, summary, start, OneSided::Lower);
    EXPECT_EQ(summary.instances, 160);
    EXPECT_GT(summary.lower_only_on_bound, 0) << "no lower-only bound was active";
    if (start == BoxLqStart::Interior) {
      EXPECT_GE(summary.interior_iterations, summary.instances);
      EXPECT_LE(summary.worst_difference, 1e-9);
    }
    RecordProperty(start == BoxLqStart::Interior ? "interior_lower_only_on_bound"
                                                 : "warm_lower_only_on_bound",
                   summary.lower_only_on_bound);
  }
}

// Every bound lower-only: the interior phase alone must find the active set (barriers on the
// lower bounds only, the hand-over snapping onto them), so that the active-set phase after it
// has little left to do. This fails if lower-only components are left out of the barriers
// or out of the hand-over, which the result (the active-set phase repairs it) would not show.
TEST(BoxLq, InteriorStartFindsTheActiveSetOfLowerOnlyBounds) {
  RandomSummary summary;
  check_random_instances<6, 3>(7, 80, summary, BoxLqStart::Interior, OneSided::AllLower);
  check_random_instances<3, 1>(8, 80, summary, BoxLqStart::Interior, OneSided::AllLower);
  EXPECT_EQ(summary.instances, 160);
  EXPECT_EQ(summary.without_interior_iterations, 0);
  EXPECT_GT(summary.lower_only_on_bound, summary.instances);
  EXPECT_LE(summary.worst_difference, 1e-9);
  // Measured: 153 active-set iterations after the interior phase, against 359 from the default
  // start; with the hand-over skipping lower-only bounds, 435 and three KKT failures, and with
  // them left out of the barriers the phase does not run at all.
  EXPECT_LE(summary.active_set_iterations, 200);
  RecordProperty("lower_only_on_bound", summary.lower_only_on_bound);
  RecordProperty("active_set_iterations", summary.active_set_iterations);
  RecordProperty("reference_active_set_iterations", summary.reference_active_set_iterations);
}

// A stage whose curvature is negative (as a Newton model can be): the interior start reports
// NotFinite from its own phase (the active-set phase, which computes a finite residual first,
// does not run), neither throws, and the solver is clean afterwards: with the convex stages
// set back, a warm-started solve gives a fresh solver's result.
TEST(BoxLq, InteriorStartOnANonConvexStageReturnsNotFiniteAndLeavesNothingBehind) {
  using Solver = BoxLqSolver<4, 2>;
  std::mt19937 rng(11);
  const Instance<4, 2> in = random_instance<4, 2>(rng, 6);
  bool bounded = false;  // the interior phase needs a finite bound to run
  for (int i = 0; i < 2; ++i) {
    bounded = bounded || (in.problem.u_min(i) != in.problem.u_max(i) &&
                          (std::isfinite(in.problem.u_min(i)) || std::isfinite(in.problem.u_max(i))));
  }
  ASSERT_TRUE(bounded);
  Solver solver(in.problem);
  const Solver::StateMatrix q = -10.0 * Solver::StateMatrix::Identity();
  auto set_stages = [&](const Solver::StateMatrix& stage_q, const Solver::InputWeight& r) {
    for (int k = 0; k < 6; ++k) {
      solver.set_stage(k, in.problem.a, in.problem.b, Solver::State::Zero(), stage_q,
                       Solver::GainMatrix::Zero(), r, in.linear.q, in.linear.r);
    }
  };
  set_stages(q, -1.0 * in.problem.r);
  const BoxLqStats failed = solver.solve(in.x0, BoxLqStart::Interior);
  EXPECT_EQ(failed.status, SolverStatus::NotFinite);
  EXPECT_TRUE(std::isinf(failed.kkt_residual));
  EXPECT_GE(failed.factorisations, 1);
  set_stages(in.problem.q, in.problem.r);
  solver.set_terminal(in.problem.q_terminal, in.linear.q_terminal);
  solver.warm_start({});
  const BoxLqStats again = solver.solve(in.x0);
  Solver fresh(in.problem);
  ASSERT_EQ(fresh.solve(in.x0, in.linear).status, SolverStatus::Converged);
  ASSERT_EQ(again.status, SolverStatus::Converged);
  for (std::size_t k = 0; k < fresh.inputs().size(); ++k) {
    EXPECT_LE((solver.inputs()[k] - fresh.inputs()[k]).lpNorm<Eigen::Infinity>(), 1e-9) << k;
  }
}

// Strongly unstable A (spectral radius 1.3..1.9) over up to 25 stages: the condensed
// Hessian H reaches norms of 1e9..1e14, and a gradient evaluated in double precision carries
// an error of order eps ||H|| |u| even at the exact optimum rounded to double (measured on
// one such instance with ||H|| = 1.7e9: the long-double optimum, rounded, has this file's
// KKT residual 4e-7). The solver must still converge (no crawl to the iteration limit) and
// reach that floor, up to a small multiple: 5e-14 ||H|| |u| (worst measured 1.0e-14).
template <int NX, int NU>
void check_unstable_instances(unsigned seed, int count, int& ill_conditioned, double& worst_relative) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> horizon(1, 25);
  for (int trial = 0; trial < count; ++trial) {
    const Instance<NX, NU> in = random_instance<NX, NU>(rng, horizon(rng), Dynamics::StronglyUnstable);
    BoxLqSolver<NX, NU> solver(in.problem);
    const BoxLqStats stats = solver.solve(in.x0, in.linear);
    ASSERT_EQ(stats.status, SolverStatus::Converged) << "seed " << seed << " trial " << trial;
    const double hessian_norm = condense(in).hessian.cwiseAbs().maxCoeff();
    const double input_size = std::max(1.0, stacked<NX, NU>(solver.inputs()).cwiseAbs().maxCoeff());
    const Kkt kkt = kkt_conditions(in, solver.inputs());
    EXPECT_LE(kkt.worst(), std::max(1e-8, 5e-14 * hessian_norm * input_size))
        << "seed " << seed << " trial " << trial << " ||H|| " << hessian_norm;
    EXPECT_EQ(kkt.primal, 0.0);
    ill_conditioned += hessian_norm > 1e7 ? 1 : 0;
    worst_relative = std::max(worst_relative, kkt.worst() / (hessian_norm * input_size));
  }
}

TEST(BoxLq, StronglyUnstableInstancesConvergeToTheRoundingFloor) {
  int ill_conditioned = 0;
  double worst_relative = 0.0;
  check_unstable_instances<6, 3>(1, 150, ill_conditioned, worst_relative);
  check_unstable_instances<4, 2>(2, 150, ill_conditioned, worst_relative);
  EXPECT_GE(ill_conditioned, 80) << "the instances must be badly conditioned (102 of 300)";
  RecordProperty("worst_kkt_over_hessian_norm", scientific(worst_relative));
}

}  // namespace
}  // namespace sidestep
