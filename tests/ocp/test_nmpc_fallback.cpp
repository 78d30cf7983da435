// Nmpc's fallback (issue 9): a failed solve is replaced by the shifted previous plan when it
// keeps clear of the keep-out shells, else by a braking plan checked against them, and the
// controller warm-starts from what it applied, never from a rejected iterate, nor from an
// unconverged solve's multipliers. Also the warm start's penalty schedule (one factor back
// per step).

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <cmath>
#include <limits>
#include <vector>

#include "sidestep/model/thrust_attitude.hpp"
#include "sidestep/ocp/nmpc.hpp"

namespace sidestep {
namespace {

using State = ThrustAttitude::State;
const Eigen::Vector3d kTarget(10.0, 0.0, 5.0);
constexpr double kNan = std::numeric_limits<double>::quiet_NaN();

NmpcParams params(int max_obstacles, int max_iterations = 500) {
  NmpcParams p;
  p.horizon = 20;
  p.max_obstacles = max_obstacles;
  p.max_iterations = max_iterations;
  p.time_limit = std::numeric_limits<double>::infinity();
  p.weights.position = 1.0;
  return p;
}

/// At (0, 0, 5), flying at 2 m/s toward the target along x.
State cruising() {
  State x = State::Zero();
  x << 0.0, 0.0, 5.0, 2.0, 0.0, 0.0, 0.0, 0.0;
  return x;
}

/// params(max_obstacles) with a 0.1 m safety margin.
NmpcParams params_with_margin(int max_obstacles) {
  NmpcParams p = params(max_obstacles);
  p.safety_margin = 0.1;
  return p;
}

/// The first step of `nmpc` from cruising() (converged, no spheres), and a sphere of radius
/// 0.2 m on its plan's path 1.6 m ahead (stage 16): near enough that the next step must bend
/// or brake.
Sphere sphere_ahead_of_first_plan(Nmpc<ThrustAttitude>& nmpc) {
  const ControlCommand first = nmpc.step(cruising(), 0.0, kTarget, {});
  EXPECT_EQ(first.status, SolverStatus::Converged);
  return Sphere{first.predicted_positions[16], Eigen::Vector3d::Zero(), 0.2};
}

/// Max over stages k >= 1 of the keep-out violation of `predicted` for a static sphere.
double shell_violation(std::span<const Eigen::Vector3d> predicted, const Sphere& sphere,
                       double margin) {
  double worst = -std::numeric_limits<double>::infinity();
  for (std::size_t k = 1; k < predicted.size(); ++k) {
    const double keep_out = sphere.radius + margin;
    worst = std::max(worst, keep_out * keep_out - (predicted[k] - sphere.center).squaredNorm());
  }
  return worst;
}

TEST(NmpcFallback, ANonFiniteTargetAppliesTheShiftedPreviousPlanWhenItIsClear) {
  Nmpc<ThrustAttitude> nmpc(ThrustAttitude{}, params(0));
  const ControlCommand first = nmpc.step(cruising(), 0.0, kTarget, {});
  ASSERT_EQ(first.status, SolverStatus::Converged);
  EXPECT_EQ(first.fallback, FallbackKind::None);
  const Eigen::VectorXd plan = nmpc.planned_inputs();
  const ControlCommand second =
      nmpc.step(cruising(), 0.05, Eigen::Vector3d(kNan, 0.0, 0.0), {});
  EXPECT_EQ(second.status, SolverStatus::Fallback);
  EXPECT_EQ(second.fallback, FallbackKind::ShiftedPlan);
  EXPECT_EQ(second.u, Eigen::Vector3d(plan.segment<3>(3)));  // u_1 of the previous plan
  // The next warm start is the applied plan.
  EXPECT_EQ(nmpc.planned_inputs().head(57), plan.tail(57));
}

TEST(NmpcFallback, AShiftedPlanThroughANewSphereIsReplacedByABrakingPlanThatViolatesLess) {
  const NmpcParams p = params_with_margin(1);
  Nmpc<ThrustAttitude> nmpc(ThrustAttitude{}, p);
  // A sphere appears on the previous plan's path 1.6 m ahead (keep-out radius 0.3 m): the
  // shifted plan flies through it; the solve fails (a non-finite target), so the controller
  // must brake, which it can: from 2 m/s it stops within about 0.8 m.
  const Sphere sphere = sphere_ahead_of_first_plan(nmpc);
  const std::vector<Sphere> spheres{sphere};
  const ControlCommand second =
      nmpc.step(cruising(), 0.05, Eigen::Vector3d(kNan, 0.0, 0.0), spheres);
  EXPECT_EQ(second.status, SolverStatus::Fallback);
  ASSERT_EQ(second.fallback, FallbackKind::Braking) << "violation " << second.constraint_violation;
  const std::vector<Eigen::Vector3d> braking(second.predicted_positions.begin(),
                                             second.predicted_positions.end());
  // It stays out of the shell (checked here by its own rollout) and decelerates: the last
  // predicted step is much shorter than the first.
  EXPECT_LE(shell_violation(braking, sphere, p.safety_margin), 0.0);
  EXPECT_LT((braking[20] - braking[19]).norm(), 0.25 * (braking[1] - braking[0]).norm());
  EXPECT_LE(second.constraint_violation, 0.0);
  EXPECT_EQ(second.u, Eigen::Vector3d(nmpc.planned_inputs().head<3>()));
}

// A sphere with a NaN centre or radius says nowhere to keep out of: it is skipped, and the
// step is the one without it. (Taken, its NaN constraints made every step a fallback whose
// violation read max(0, NaN) = 0, so a shifted plan through the real sphere after it passed as
// clear.) A radius below 0 keeps out of the safety margin alone, as radius 0 does (it was
// |r + margin|, a keep-out of 2.9 m for r = -3).
TEST(NmpcObstacles, ANonFiniteSphereIsSkippedAndHidesNoOtherANegativeRadiusCountsAsZero) {
  const NmpcParams p = params_with_margin(2);
  Nmpc<ThrustAttitude> reference(ThrustAttitude{}, p);
  const Sphere real = sphere_ahead_of_first_plan(reference);
  const Sphere nan_radius{Eigen::Vector3d(3.0, 0.0, 5.0), Eigen::Vector3d::Zero(), kNan};
  const Sphere nan_centre{Eigen::Vector3d(kNan, 0.0, 5.0), Eigen::Vector3d::Zero(), 0.5};
  const Sphere nan_velocity{Eigen::Vector3d(3.0, 0.0, 5.0), Eigen::Vector3d(0.0, kNan, 0.0), 0.5};
  const auto second_step = [&](const std::vector<Sphere>& spheres) {
    Nmpc<ThrustAttitude> nmpc(ThrustAttitude{}, p);
    nmpc.step(cruising(), 0.0, kTarget, {});
    return nmpc.step(cruising(), 0.05, kTarget, spheres);
  };
  const ControlCommand alone = second_step({real});
  ASSERT_EQ(alone.status, SolverStatus::Converged);
  EXPECT_LE(alone.constraint_violation, p.constraint_tolerance);
  for (const Sphere& bad : {nan_radius, nan_centre, nan_velocity}) {
    for (const std::vector<Sphere>& spheres : {std::vector<Sphere>{bad, real}, std::vector<Sphere>{real, bad}}) {
      const ControlCommand with_bad = second_step(spheres);
      EXPECT_EQ(with_bad.status, alone.status);
      EXPECT_EQ(with_bad.fallback, alone.fallback);
      EXPECT_EQ(with_bad.u, alone.u);
      EXPECT_EQ(with_bad.constraint_violation, alone.constraint_violation);
    }
  }
  // Negative radius: the plan of radius 0, and it keeps the margin's shell.
  Sphere negative = real;
  negative.radius = -3.0;
  Sphere point = real;
  point.radius = 0.0;
  const ControlCommand from_negative = second_step({negative});
  const ControlCommand from_point = second_step({point});
  EXPECT_EQ(from_negative.u, from_point.u);
  EXPECT_EQ(from_negative.status, from_point.status);
  EXPECT_EQ(from_negative.constraint_violation, from_point.constraint_violation);
}

TEST(NmpcFallback, ASolveStoppedByItsBudgetWithTheShellViolatedFallsBack) {
  // One inner iteration cannot bend a straight plan around a sphere that appears on it.
  Nmpc<ThrustAttitude> nmpc(ThrustAttitude{}, params(1, 1));
  const ControlCommand first = nmpc.step(cruising(), 0.0, kTarget, {});
  const Sphere sphere{Eigen::Vector3d(first.predicted_positions[12].x(), 0.0, 5.0),
                      Eigen::Vector3d::Zero(), 0.4};
  const std::vector<Sphere> spheres{sphere};
  const ControlCommand second = nmpc.step(cruising(), 0.05, kTarget, spheres);
  ASSERT_EQ(second.status, SolverStatus::Fallback) << "the budget-limited solve must fail";
  EXPECT_NE(second.fallback, FallbackKind::None);
  // What was applied is the warm start of the next step, and it is no worse for the shells
  // than the shifted previous plan.
  EXPECT_EQ(second.u, Eigen::Vector3d(nmpc.planned_inputs().head<3>()));
  const double shifted = shell_violation(first.predicted_positions, sphere, params(1).safety_margin);
  EXPECT_LE(second.constraint_violation, shifted + 1e-12);
}

TEST(NmpcFallback, ANonFiniteStateKeepsTheShiftedPlanAndNeverPropagatesNan) {
  Nmpc<ThrustAttitude> nmpc(ThrustAttitude{}, params(0));
  nmpc.step(cruising(), 0.0, kTarget, {});
  State bad = cruising();
  bad(3) = kNan;
  const ControlCommand command = nmpc.step(bad, 0.05, kTarget, {});
  EXPECT_EQ(command.status, SolverStatus::Fallback);
  EXPECT_EQ(command.fallback, FallbackKind::ShiftedPlan);
  EXPECT_TRUE(command.u.allFinite());
  EXPECT_TRUE(nmpc.planned_inputs().allFinite());
  const ControlCommand next = nmpc.step(cruising(), 0.1, kTarget, {});
  EXPECT_EQ(next.status, SolverStatus::Converged);
}

// The warm start gives back the penalty a hard step grew, one penalty_factor per step (down
// to the initial penalty), and keeps the shifted multipliers: a sphere just ahead on the
// cruise line makes the ALM raise rho; with the sphere gone far aside the next solve needs
// no increase, so it ends at the reduced rho.
TEST(NmpcWarmStart, ThePenaltyFallsByOneFactorPerStep) {
  Nmpc<ThrustAttitude> nmpc(ThrustAttitude{}, params(1));
  const AlmParams& alm = nmpc.params().alm;
  const std::vector<Sphere> ahead{{Eigen::Vector3d(2.0, 0.0, 5.0), Eigen::Vector3d::Zero(), 0.6}};
  const ControlCommand first = nmpc.step(cruising(), 0.0, kTarget, ahead);
  ASSERT_EQ(first.status, SolverStatus::Converged);
  const double grown = nmpc.last_stats().penalty;
  ASSERT_GE(grown, alm.initial_penalty * alm.penalty_factor * alm.penalty_factor)
      << "the sphere must make the ALM grow rho twice";
  const std::vector<Sphere> aside{{Eigen::Vector3d(2.0, 50.0, 5.0), Eigen::Vector3d::Zero(), 0.6}};
  const ControlCommand second = nmpc.step(cruising(), 0.05, kTarget, aside);
  ASSERT_EQ(second.status, SolverStatus::Converged);
  EXPECT_DOUBLE_EQ(nmpc.last_stats().penalty, grown / alm.penalty_factor);
  // A different number of spheres starts cold: the initial penalty.
  nmpc.step(cruising(), 0.1, kTarget, ahead);
  nmpc.step(cruising(), 0.15, kTarget, {});
  EXPECT_EQ(nmpc.last_stats().penalty, alm.initial_penalty);
}

/// At rest at (0, 0, 5), `depth` (m) inside the keep-out shell of a sphere right below it
/// (radius 2 m, margin 0.5 m): with explicit Euler p_1 = p_0 whatever the inputs.
Sphere sphere_below(double depth) {
  return Sphere{Eigen::Vector3d(0.0, 0.0, 5.0 - 2.5 + depth), Eigen::Vector3d::Zero(), 2.0};
}
State at_rest() {
  State x = State::Zero();
  x(2) = 5.0;
  return x;
}

// An estimate just inside a shell (0.5 mm): stage 1 cannot leave it, since no input moves
// p_1 = p_0 + ts v_0, but stage 2 can. The solve converges (stage 1's constraint is relaxed
// to where the state takes it, NmpcProblem) and every later stage keeps out; SPEC 1's
// problem as stated has no solution here, and the ALM used to raise rho until its budget.
TEST(NmpcInfeasibleStart, AFirstStageNoInputCanTakeOutOfAShellDoesNotStopTheSolve) {
  const NmpcParams p = params(1);
  Nmpc<ThrustAttitude> nmpc(ThrustAttitude{}, p);
  const std::vector<Sphere> spheres{sphere_below(5e-4)};
  const ControlCommand command = nmpc.step(at_rest(), 0.0, kTarget, spheres);
  EXPECT_EQ(command.status, SolverStatus::Converged);
  EXPECT_EQ(command.fallback, FallbackKind::None);
  const std::vector<Eigen::Vector3d> plan(command.predicted_positions.begin() + 1,
                                          command.predicted_positions.end());
  const double keep_out = spheres[0].radius + p.safety_margin;
  EXPECT_LT((command.predicted_positions[1] - spheres[0].center).norm(), keep_out)
      << "stage 1 is inside";
  EXPECT_LE(shell_violation(plan, spheres[0], p.safety_margin), p.constraint_tolerance)
      << "stages 2..N keep out";
}

// A step with no solution (at rest 0.1 m inside a shell below: full thrust lifts the drone
// 9 mm by stage 2 and 91 mm by stage 5, so stages 2..5 cannot leave it) grows the multipliers
// without bound, and its plan, the least violating, is kept. The next step, one the solver
// can solve (the sphere now just at the shell), must not inherit those multipliers: it
// converges to the plan a fresh controller finds. (Kept, they made it run its 50 ALM rounds
// and apply a u_0 3.7 away.)
TEST(NmpcInfeasibleStart, AStepWithNoSolutionLeavesNothingToTheNextStepButItsPlan) {
  const NmpcParams p = params(1);
  Nmpc<ThrustAttitude> nmpc(ThrustAttitude{}, p);
  const std::vector<Sphere> deep{sphere_below(0.1)};
  const ControlCommand stuck = nmpc.step(at_rest(), 0.0, kTarget, deep);
  ASSERT_EQ(stuck.status, SolverStatus::MaxRounds) << "its 50 ALM rounds used up";
  ASSERT_EQ(stuck.fallback, FallbackKind::None) << "the solver's plan is kept";
  ASSERT_GT(stuck.constraint_violation, 0.1) << "no plan keeps out";
  ASSERT_EQ(nmpc.last_stats().penalty, p.alm.max_penalty) << "the penalty grew to its cap";
  EXPECT_TRUE(stuck.u == nmpc.planned_inputs().head<3>());
  ASSERT_EQ(nmpc.solver().multipliers().size(), p.horizon);
  EXPECT_EQ(nmpc.solver().multipliers().maxCoeff(), 0.0);
  EXPECT_EQ(nmpc.solver().penalty(), p.alm.initial_penalty);
  ASSERT_NE(nmpc.solver().gauss_newton(), nullptr);
  EXPECT_EQ(nmpc.solver().gauss_newton()->damping(), p.alm.gauss_newton.initial_damping);

  const std::vector<Sphere> at_shell{sphere_below(0.0)};
  const ControlCommand next = nmpc.step(at_rest(), 0.05, kTarget, at_shell);
  Nmpc<ThrustAttitude> fresh(ThrustAttitude{}, p);
  const ControlCommand cold = fresh.step(at_rest(), 0.05, kTarget, at_shell);
  ASSERT_EQ(cold.status, SolverStatus::Converged);
  EXPECT_EQ(next.status, SolverStatus::Converged);
  EXPECT_LE(next.constraint_violation, p.constraint_tolerance);
  EXPECT_LT((next.u - cold.u).lpNorm<Eigen::Infinity>(), 1e-6)
      << "next u_0 " << next.u.transpose() << ", fresh " << cold.u.transpose();
}

}  // namespace
}  // namespace sidestep
