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
};

template <int NX, int NU>
void check_random_instances(unsigned seed, int count, RandomSummary& summary) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> horizon(1, 25);
  for (int trial = 0; trial < count; ++trial) {
    const Instance<NX, NU> in = random_instance<NX, NU>(rng, horizon(rng));
    BoxLqSolver<NX, NU> solver(in.problem);
    const BoxLqStats stats = solver.solve(in.x0, in.linear);
    ASSERT_EQ(stats.status, SolverStatus::Converged) << "trial " << trial;
    const Kkt kkt = kkt_conditions(in, solver.inputs());
    EXPECT_LE(kkt.worst(), 1e-8) << "trial " << trial << " stationarity " << kkt.stationarity
                                 << " complementarity " << kkt.complementarity;
    // (d) the bounds hold exactly, not to a tolerance.
    EXPECT_EQ(kkt.primal, 0.0) << "trial " << trial;
    EXPECT_LE(stats.kkt_residual, 1e-10);
    ++summary.instances;
    summary.unstable += spectral_radius(in.problem.a) > 1.0 ? 1 : 0;
    summary.with_active_bounds += kkt.active > 0 ? 1 : 0;
    summary.with_free_components += kkt.free > 0 ? 1 : 0;
    summary.worst_kkt = std::max(summary.worst_kkt, kkt.worst());
    summary.max_iterations = std::max(summary.max_iterations, stats.iterations);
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
  RecordProperty("worst_kkt", scientific(summary.worst_kkt));
  RecordProperty("max_iterations", summary.max_iterations);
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
