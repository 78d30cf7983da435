// Issue 9, deadlines: solver.time_limit is honoured to within about an iteration at any
// horizon and tolerance, by both inner solvers. The budget of iterations is set so large
// (and the tolerance so tight) that only the clock can stop these solves early; the bound
// allows the solve's own mean iteration time three times over, or 10 ms for a preempted
// thread on a loaded machine, far below what an ignored limit would take (seconds).

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <algorithm>
#include <limits>
#include <vector>

#include "sidestep/model/thrust_attitude.hpp"
#include "sidestep/ocp/nmpc.hpp"

namespace sidestep {
namespace {

struct DeadlineCase {
  int horizon;
  double tolerance;
  InnerMethod method;
};

class NmpcDeadline : public testing::TestWithParam<DeadlineCase> {};

TEST_P(NmpcDeadline, EverySolveEndsWithinAboutOneIterationOfTheTimeLimit) {
  const DeadlineCase c = GetParam();
  NmpcParams p;
  p.horizon = c.horizon;
  p.tolerance = c.tolerance;
  p.constraint_tolerance = 1e-12;
  p.max_iterations = 1000000;
  p.time_limit = 3e-4;
  p.method = c.method;
  p.max_obstacles = 3;
  p.weights.position = 1.0;
  Nmpc<ThrustAttitude> nmpc(ThrustAttitude{}, p);
  // Three spheres on and beside the straight line to the target, from a moving start.
  const std::vector<Sphere> spheres{{Eigen::Vector3d(3.0, 0.0, 5.0), Eigen::Vector3d::Zero(), 0.8},
                                    {Eigen::Vector3d(5.0, 1.2, 5.0), Eigen::Vector3d(0.0, -0.3, 0.0), 0.6},
                                    {Eigen::Vector3d(6.0, -1.0, 5.5), Eigen::Vector3d::Zero(), 0.5}};
  ThrustAttitude::State x = ThrustAttitude::State::Zero();
  x << 0.0, 0.0, 5.0, 1.5, 0.0, 0.0, 0.1, 0.1;
  int stopped_by_clock = 0;
  for (int k = 0; k < 10; ++k) {
    const ControlCommand command = nmpc.step(x, 0.05 * k, Eigen::Vector3d(10.0, 0.0, 5.0), spheres);
    const AlmStats& stats = nmpc.last_stats();
    if (stats.status == SolverStatus::TimeLimit) ++stopped_by_clock;
    const double iteration = stats.elapsed / std::max(1, stats.inner_iterations);
    EXPECT_LE(stats.elapsed, p.time_limit + std::max(3.0 * iteration, 10e-3))
        << "step " << k << ": " << stats.inner_iterations << " iterations";
    EXPECT_TRUE(command.u.allFinite());
    x.head<3>() += 0.05 * x.segment<3>(3);  // drift on, so that every step is a new problem
  }
  EXPECT_GT(stopped_by_clock, 0) << "the clock must have stopped some of these solves";
}

INSTANTIATE_TEST_SUITE_P(
    HorizonsTolerancesMethods, NmpcDeadline,
    testing::Values(DeadlineCase{20, 1e-14, InnerMethod::GaussNewton},
                    DeadlineCase{40, 1e-14, InnerMethod::GaussNewton},
                    DeadlineCase{40, 1e-5, InnerMethod::GaussNewton},
                    DeadlineCase{20, 1e-14, InnerMethod::Panoc},
                    DeadlineCase{40, 1e-14, InnerMethod::Panoc}));

// set_step_budget(): the caller's budget binds the next step only, where it is below
// solver.time_limit (here none): with no time left the step runs no iteration and applies
// the shifted plan when it is clear (status time_limit), or falls back; NaN is ignored.
TEST(NmpcStepBudget, ABudgetWithNoTimeLeftStopsOneStepBeforeItsFirstIteration) {
  NmpcParams p;
  p.horizon = 20;
  p.max_obstacles = 1;
  p.time_limit = std::numeric_limits<double>::infinity();
  p.weights.position = 1.0;
  Nmpc<ThrustAttitude> nmpc(ThrustAttitude{}, p);
  const Eigen::Vector3d target(10.0, 0.0, 5.0);
  ThrustAttitude::State x = ThrustAttitude::State::Zero();
  x << 0.0, 0.0, 5.0, 2.0, 0.0, 0.0, 0.0, 0.0;
  const ControlCommand first = nmpc.step(x, 0.0, target, {});
  ASSERT_EQ(first.status, SolverStatus::Converged);
  ASSERT_GT(first.iterations, 0);
  const Eigen::Vector3d second_input = nmpc.planned_inputs().segment<3>(3);  // u_1

  x.head<3>() += 0.05 * x.segment<3>(3);
  nmpc.set_step_budget(0.0);
  const ControlCommand starved = nmpc.step(x, 0.05, target, {});
  EXPECT_EQ(nmpc.last_stats().status, SolverStatus::TimeLimit);
  EXPECT_EQ(nmpc.last_stats().outer_iterations, 0);
  EXPECT_EQ(starved.iterations, 0);
  EXPECT_EQ(starved.status, SolverStatus::TimeLimit);  // the clear shifted plan is kept
  EXPECT_EQ(starved.fallback, FallbackKind::None);
  EXPECT_EQ(starved.u, second_input);

  // One step only: the next has no budget again, and NaN sets none.
  x.head<3>() += 0.05 * x.segment<3>(3);
  nmpc.set_step_budget(std::numeric_limits<double>::quiet_NaN());
  const ControlCommand next = nmpc.step(x, 0.1, target, {});
  EXPECT_EQ(next.status, SolverStatus::Converged);
  EXPECT_GT(next.iterations, 0);

  // No time left where the shifted plan runs into a new sphere: a fallback, whose braking
  // solve has no time either (its plan is the hover plan it starts from), still finite.
  x.head<3>() += 0.05 * x.segment<3>(3);
  const Sphere ahead{Eigen::Vector3d(x(0) + 2.0, 0.0, 5.0), Eigen::Vector3d::Zero(), 0.3};
  const std::vector<Sphere> spheres{ahead};
  nmpc.set_step_budget(-1.0);
  const ControlCommand cornered = nmpc.step(x, 0.15, target, spheres);
  EXPECT_EQ(nmpc.last_stats().status, SolverStatus::TimeLimit);
  EXPECT_EQ(cornered.iterations, 0);
  EXPECT_EQ(cornered.status, SolverStatus::Fallback);
  EXPECT_TRUE(cornered.u.allFinite());
  // And with time again the same problem is solved.
  const ControlCommand solved = nmpc.step(x, 0.15, target, spheres);
  EXPECT_EQ(solved.status, SolverStatus::Converged);
}

}  // namespace
}  // namespace sidestep
