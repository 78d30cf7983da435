// BoxLqSolver against the DARE gain over long horizons, and its warm starts (shifted, from
// the solution), regularisation of a singular input weight and iteration budget. References:
// box_lq_reference.hpp.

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

// The double integrator at ts = 0.2 (Euler) with the seed's unit weights (Q = R = 2 I) and
// no input bounds; each caller sets the terminal weight.
BoxLqSolver<6, 3>::Problem double_integrator(int horizon) {
  BoxLqSolver<6, 3>::Problem p;
  p.horizon = horizon;
  p.a.setIdentity();
  p.a.topRightCorner<3, 3>() = 0.2 * Eigen::Matrix3d::Identity();
  p.b.setZero();
  p.b.bottomRows<3>() = 0.2 * Eigen::Matrix3d::Identity();
  p.q = 2.0 * BoxLqSolver<6, 3>::StateMatrix::Identity();
  p.r = 2.0 * Eigen::Matrix3d::Identity();
  return p;
}

// u_0 is linear in x0 with zero linear terms and inactive bounds: column j of the first
// gain is u_0 for x0 = e_j.
template <int NX, int NU>
Eigen::Matrix<double, NU, NX> first_gain(BoxLqSolver<NX, NU>& solver) {
  Eigen::Matrix<double, NU, NX> gain;
  for (int j = 0; j < NX; ++j) {
    solver.cold_start();
    const BoxLqStats stats = solver.solve(BoxLqSolver<NX, NU>::State::Unit(j), {});
    EXPECT_EQ(stats.status, SolverStatus::Converged);
    gain.col(j) = solver.inputs().front();
  }
  return gain;
}

TEST(BoxLq, LongHorizonFirstGainMatchesTheDareLqrGain) {
  {
    BoxLqSolver<6, 3>::Problem p = double_integrator(300);
    p.q_terminal = p.q;
    BoxLqSolver<6, 3> solver(p);
    const Eigen::Matrix<double, 3, 6> lqr = dare_gain<6, 3>(p);
    EXPECT_LE((first_gain(solver) - lqr).cwiseAbs().maxCoeff(), 1e-8);
  }
  {
    // A random open-loop unstable system.
    std::mt19937 rng(5);
    BoxLqSolver<4, 2>::Problem p;
    p.horizon = 400;
    p.a = random_gaussian<Eigen::Matrix4d>(rng) * (1.2 / 2.0);
    p.b = random_gaussian<Eigen::Matrix<double, 4, 2>>(rng);
    p.q = random_weight<4>(rng, 0.1, false);
    p.r = random_weight<2>(rng, 0.1, false);
    p.q_terminal = Eigen::Matrix4d::Zero();
    BoxLqSolver<4, 2> solver(p);
    const Eigen::Matrix<double, 2, 4> lqr = dare_gain<4, 2>(p);
    EXPECT_LE((first_gain(solver) - lqr).cwiseAbs().maxCoeff(), 1e-8 * std::max(1.0, lqr.cwiseAbs().maxCoeff()));
  }
}

// A receding-horizon sequence: x0 moves by the first input of each solution.
//
// Not asserted per step: with these random problems (terminal weight unrelated to the
// cost-to-go, random linear terms) the optimal plan is not time-consistent, so even at a
// steady state the shifted plan is far from the new optimum (KKT residual ~5 where the
// solution's is 1e-15) and sits on a different face; an active-set method needs as many
// iterations as the face changes it must make, and from that guess it can need one more
// than from P(0) (21 of 200 steps here). What holds: the same answer, and fewer or equal
// iterations over the sequence. When the shift is right (the next test) it is one step.
TEST(BoxLq, ShiftedWarmStartGivesTheSameAnswerInNoMoreIterationsOverASequence) {
  std::mt19937 rng(41);
  int warm_total = 0, cold_total = 0;
  for (int sequence = 0; sequence < 10; ++sequence) {
    const Instance<6, 3> in = random_instance<6, 3>(rng, 15);
    BoxLqSolver<6, 3> warm(in.problem), cold(in.problem);
    Eigen::Matrix<double, 6, 1> x = in.x0;
    for (int step = 0; step < 20; ++step) {
      if (step > 0) warm.shift_warm_start();
      cold.cold_start();
      const BoxLqStats warm_stats = warm.solve(x, in.linear);
      const BoxLqStats cold_stats = cold.solve(x, in.linear);
      ASSERT_EQ(warm_stats.status, SolverStatus::Converged);
      ASSERT_EQ(cold_stats.status, SolverStatus::Converged);
      const Eigen::VectorXd difference = stacked<6, 3>(warm.inputs()) - stacked<6, 3>(cold.inputs());
      EXPECT_LE(difference.cwiseAbs().maxCoeff(), 1e-9) << "sequence " << sequence << " step " << step;
      warm_total += warm_stats.iterations;
      cold_total += cold_stats.iterations;
      x = (in.problem.a * x + in.problem.b * warm.inputs().front()).eval();
    }
  }
  EXPECT_LE(warm_total, cold_total);
  RecordProperty("warm_iterations", warm_total);
  RecordProperty("cold_iterations", cold_total);
}

// With the DARE solution P as terminal weight (and no linear terms) the shift is exact:
// if the last input of plan j and the LQR input K x_N at its final state are inside the
// box, plan j+1 is plan j's tail followed by K x_N (the principle of optimality, since
// x'Px is the unconstrained cost-to-go and a lower bound of the constrained one). The
// shifted guess then differs from the optimum only in a free component of the last stage
// and sits on the optimal face: one Newton step lands on the optimum.
TEST(BoxLq, ShiftedWarmStartWithTheLqrTerminalWeightTakesOneNewtonStep) {
  // The double integrator with tight acceleration bounds.
  BoxLqSolver<6, 3>::Problem p = double_integrator(20);
  p.q_terminal = dare_cost<6, 3>(p);
  p.u_min = Eigen::Vector3d(-0.3, -0.5, -0.2);
  p.u_max = Eigen::Vector3d(0.3, 0.5, 0.2);
  const Eigen::Matrix<double, 3, 6> lqr = dare_gain<6, 3>(p);
  BoxLqSolver<6, 3> warm(p), cold(p);
  Eigen::Matrix<double, 6, 1> x;
  x << 6.0, 3.0, 5.0, 0.6, 0.7, 0.4;
  int exact_shifts = 0, cold_needed_more = 0;
  bool shift_is_exact = false;
  for (int step = 0; step < 150; ++step) {
    if (step > 0) warm.shift_warm_start();
    cold.cold_start();
    const BoxLqStats warm_stats = warm.solve(x, {});
    const BoxLqStats cold_stats = cold.solve(x, {});
    ASSERT_EQ(warm_stats.status, SolverStatus::Converged);
    ASSERT_EQ(cold_stats.status, SolverStatus::Converged);
    EXPECT_LE((stacked<6, 3>(warm.inputs()) - stacked<6, 3>(cold.inputs())).cwiseAbs().maxCoeff(), 1e-9);
    if (shift_is_exact) {
      ++exact_shifts;
      EXPECT_LE(warm_stats.iterations, 1) << "step " << step;
      cold_needed_more += cold_stats.iterations > 1 ? 1 : 0;
    }
    const Eigen::Vector3d last = warm.inputs().back();
    const Eigen::Vector3d next = lqr * warm.states().back();
    auto inside = [&](const Eigen::Vector3d& u) {
      return (u.array() > p.u_min.array()).all() && (u.array() < p.u_max.array()).all();
    };
    shift_is_exact = inside(last) && inside(next);
    x = (p.a * x + p.b * warm.inputs().front()).eval();
  }
  EXPECT_GE(exact_shifts, 80);  // 104 of 150
  EXPECT_GE(cold_needed_more, 10) << "the bounds must be active in some of these plans";
}

TEST(BoxLq, WarmStartFromTheSolutionConvergesWithoutANewtonStep) {
  std::mt19937 rng(43);
  const Instance<6, 3> in = random_instance<6, 3>(rng, 12);
  BoxLqSolver<6, 3> solver(in.problem);
  ASSERT_EQ(solver.solve(in.x0, in.linear).status, SolverStatus::Converged);
  const std::vector<Eigen::Vector3d> solution = solver.inputs();
  BoxLqSolver<6, 3> other(in.problem);
  other.warm_start(solution);
  const BoxLqStats stats = other.solve(in.x0, in.linear);
  EXPECT_EQ(stats.status, SolverStatus::Converged);
  EXPECT_EQ(stats.iterations, 0);
  EXPECT_EQ((stacked<6, 3>(other.inputs())), (stacked<6, 3>(solution)));
}

TEST(BoxLq, AnUnboundedSolveFactorisesEachStageOnceAndAWarmStartAtTheSolutionNone) {
  const int horizon = 30;
  BoxLqSolver<6, 3>::Problem p = double_integrator(horizon);
  p.q_terminal = 10.0 * BoxLqSolver<6, 3>::StateMatrix::Identity();
  BoxLqSolver<6, 3> solver(p);
  BoxLqSolver<6, 3>::State x0;
  x0 << 1.0, -2.0, 0.5, 0.3, 0.0, -0.4;
  const BoxLqStats cold = solver.solve(x0, {});
  ASSERT_EQ(cold.status, SolverStatus::Converged);
  EXPECT_EQ(cold.factorisations, horizon);  // one sweep; a refinement step reuses it
  BoxLqSolver<6, 3> other(p);
  other.warm_start(solver.inputs());
  const BoxLqStats warm = other.solve(x0, {});
  EXPECT_EQ(warm.status, SolverStatus::Converged);
  EXPECT_EQ(warm.factorisations, 0);
}

// One stage, no state cost, H = R = [1 0.9; 0.9 1], u in [0, 1]^2: the two-input QP of the
// working-set tests below (each gives its own r and start).
BoxLqSolver<1, 2>::Problem coupled_unit_box_problem() {
  BoxLqSolver<1, 2>::Problem p;
  p.horizon = 1;
  p.q.setZero();
  p.q_terminal.setZero();
  p.r << 1.0, 0.9, 0.9, 1.0;
  p.u_min << 0.0, 0.0;
  p.u_max << 1.0, 1.0;
  return p;
}

// min 1/2 u'Hu + r'u over [0, 1]^2 (one stage, no state cost), H = [1 0.9; 0.9 1],
// r = (-0.5, -1.2), from u = (0, 0.5): the solution is (0, 1), both on bounds, with
// multipliers g = Hu + r = (0.4, -0.2) of the right signs. At the start the gradient pushes
// u_0 inwards (g_0 = -0.05), but the Newton step with both inputs free, towards the
// unconstrained minimiser (-3.05, 3.95), pushes it straight out. Holding every component on
// a bound at the start (the warm start's active set) factorises once; releasing u_0 by the
// gradient's sign would factorise twice (the second time with u_0 held again).
TEST(BoxLq, AWarmStartHoldsItsComponentsOnBoundsUntilAFaceMinimiserReleasesThem) {
  const BoxLqSolver<1, 2>::Problem p = coupled_unit_box_problem();
  BoxLqSolver<1, 2> solver(p);
  BoxLqSolver<1, 2>::LinearCost linear;
  linear.r << -0.5, -1.2;
  const std::vector<Eigen::Vector2d> start{Eigen::Vector2d(0.0, 0.5)};
  solver.warm_start(start);
  const BoxLqStats stats = solver.solve(BoxLqSolver<1, 2>::State::Zero(), linear);
  ASSERT_EQ(stats.status, SolverStatus::Converged);
  EXPECT_EQ(solver.inputs().front(), Eigen::Vector2d(0.0, 1.0));
  EXPECT_NEAR(solver.gradient().front()(0), 0.4, 1e-12);
  EXPECT_NEAR(solver.gradient().front()(1), -0.2, 1e-12);
  EXPECT_EQ(stats.factorisations, 1);
}

// min 1/2 u'Hu + r'u over [0, 1]^2 (one stage), H = [1 0.9; 0.9 1], r = (-1, -0.2), from
// u = (0, 0): the solution is (1, 0), u_1 on its lower bound with multiplier g_1 = 0.9 - 0.2 =
// 0.7 and u_0 on its upper one with g_0 = 0. At the start both are held (the warm start's
// active set) and both multipliers have the wrong sign, -1 and -0.2. Releasing both, the
// Newton step goes towards the unconstrained minimiser (4.32, -3.68) and pushes u_1 straight
// out again: a third factorisation with u_1 held. Releasing only the strongly wrong u_0
// (release_fraction 0.7: u_1's 0.2 is less than 70 % of u_0's 1, so u_1 stays held), its
// step ends at the solution, where u_1's multiplier is right-signed.
TEST(BoxLq, AFaceMinimiserReleasesTheStronglyWrongSignedBoundsFirst) {
  const BoxLqSolver<1, 2>::Problem p = coupled_unit_box_problem();
  BoxLqSolver<1, 2>::LinearCost linear;
  linear.r << -1.0, -0.2;
  const std::vector<Eigen::Vector2d> start{Eigen::Vector2d(0.0, 0.0)};
  for (const double fraction : {0.0, 0.7}) {
    BoxLqParams params;
    params.release_fraction = fraction;
    BoxLqSolver<1, 2> solver(p, params);
    solver.warm_start(start);
    const BoxLqStats stats = solver.solve(BoxLqSolver<1, 2>::State::Zero(), linear);
    ASSERT_EQ(stats.status, SolverStatus::Converged) << "release_fraction " << fraction;
    EXPECT_EQ(solver.inputs().front(), Eigen::Vector2d(1.0, 0.0)) << fraction;
    EXPECT_NEAR(solver.gradient().front()(0), 0.0, 1e-12) << fraction;
    EXPECT_NEAR(solver.gradient().front()(1), 0.7, 1e-12) << fraction;
    EXPECT_EQ(stats.factorisations, fraction == 0.0 ? 3 : 2) << fraction;
  }
  EXPECT_EQ(BoxLqParams{}.release_fraction, 0.0);
}

TEST(BoxLq, SingularInputWeightIsRegularisedAndSolvedExactly) {
  std::mt19937 rng(51);
  for (int trial = 0; trial < 10; ++trial) {
    Instance<4, 2> in = random_instance<4, 2>(rng, 6);
    in.problem.r.setZero();
    in.linear.r.setZero();
    BoxLqSolver<4, 2> solver(in.problem);
    EXPECT_TRUE(solver.input_weight_regularised());
    EXPECT_EQ(solver.problem().r, kBoxLqInputRegularisation * Eigen::Matrix2d::Identity());
    ASSERT_EQ(solver.solve(in.x0, in.linear).status, SolverStatus::Converged);
    in.problem.r = solver.problem().r;  // the problem actually solved
    EXPECT_LE(kkt_conditions(in, solver.inputs()).worst(), 1e-8);
  }
}

TEST(BoxLq, BudgetOfOneNewtonStepReturnsAFeasibleImprovedIterate) {
  std::mt19937 rng(61);
  int cut_short = 0;
  for (int trial = 0; trial < 20; ++trial) {
    const Instance<6, 3> in = random_instance<6, 3>(rng, 20);
    BoxLqParams params;
    params.max_iterations = 1;
    BoxLqSolver<6, 3> solver(in.problem, params);
    const BoxLqStats stats = solver.solve(in.x0, in.linear);
    if (stats.status != SolverStatus::MaxIterations) continue;
    ++cut_short;
    EXPECT_EQ(stats.iterations, 1);
    EXPECT_EQ(kkt_conditions(in, solver.inputs()).primal, 0.0);
    // Better than the cold start P(0), no better than the optimum.
    const std::vector<Eigen::Vector3d> cold(static_cast<std::size_t>(in.problem.horizon),
                                            Eigen::Vector3d::Zero().cwiseMax(in.problem.u_min).cwiseMin(in.problem.u_max));
    EXPECT_NEAR(stats.cost, objective(in, solver.inputs()), 1e-9 * std::max(1.0, std::abs(stats.cost)));
    EXPECT_LT(stats.cost, objective(in, cold));
    BoxLqSolver<6, 3> full(in.problem);
    const BoxLqStats optimum = full.solve(in.x0, in.linear);
    EXPECT_GE(stats.cost, optimum.cost - 1e-12 * std::abs(optimum.cost));
  }
  EXPECT_GE(cut_short, 5);
}

}  // namespace
}  // namespace sidestep
