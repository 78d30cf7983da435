// summarize(): the SPEC 5 figures, checked on hand-made logs whose answers are known.

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>

#include "../support/sphere_fields.hpp"
#include "sidestep/guidance/route_planner.hpp"
#include "sidestep/io/run_writer.hpp"
#include "sidestep/io/scenario_loader.hpp"
#include "sidestep/sim/closed_loop.hpp"

namespace sidestep {
namespace {

Scenario straight_line_scenario() {
  Scenario s;
  s.name = "hand";
  s.model = ModelKind::DoubleIntegrator;
  s.dt = 1.0;
  s.duration = 5.0;
  s.start_position = Eigen::Vector3d(0, 0, 0);
  s.target_position = Eigen::Vector3d(4, 0, 0);
  s.target_tolerance = 0.5;
  s.controller.input_min = Eigen::Vector3d::Constant(-1.0);
  s.controller.input_max = Eigen::Vector3d::Constant(1.0);
  return s;
}

// Five steps along x at 0, 1, 2, 3.6, 3.9: the target ball (radius 0.5 around x = 4) is first
// entered at step 3 (t = 3).
RunLog straight_line_log() {
  RunLog log;
  const double xs[5] = {0.0, 1.0, 2.0, 3.6, 3.9};
  for (int k = 0; k < 5; ++k) {
    StepRecord row;
    row.t = k;
    row.position = Eigen::Vector3d(xs[k], 0, 0);
    row.solve_ms = 1.0 + k;  // 1..5 ms
    log.steps.push_back(row);
  }
  log.obstacle_centers.setZero(5, 0);
  return log;
}

TEST(Summary, TimeToTargetPathLengthAndFinalErrorFollowSpecDefinitions) {
  const RunSummary s = summarize(straight_line_scenario(), straight_line_log());
  EXPECT_EQ(s.steps, 5);
  ASSERT_TRUE(s.time_to_target.has_value());
  EXPECT_DOUBLE_EQ(*s.time_to_target, 3.0);
  EXPECT_TRUE(s.reached);
  EXPECT_NEAR(s.final_position_error, 0.1, 1e-12);
  EXPECT_NEAR(s.path_length, 3.6, 1e-12);  // up to time_to_target only
  EXPECT_DOUBLE_EQ(s.straight_line_distance, 4.0);
  EXPECT_FALSE(s.min_clearance.has_value());
  EXPECT_FALSE(s.collision);
  EXPECT_FALSE(s.estimation.has_value());
}

// A log whose true state, estimate or NEES stops being finite gets a warning naming the first
// such step (the run diverged); a finite log gets none.
TEST(Summary, ANonFiniteStateOrEstimateIsAWarningNamingItsFirstStep) {
  EXPECT_TRUE(summarize(straight_line_scenario(), straight_line_log()).warnings.empty());

  RunLog log = straight_line_log();
  log.steps[3].velocity.y() = std::numeric_limits<double>::quiet_NaN();
  log.steps[4].position.x() = std::numeric_limits<double>::infinity();
  const RunSummary state = summarize(straight_line_scenario(), log);
  ASSERT_EQ(state.warnings.size(), 1u);
  EXPECT_EQ(state.warnings[0].rfind("state: the true state is not finite from t = 3 s (step k = 3 of 5) on: "
                                    "the run diverged",
                                    0),
            0u)
      << state.warnings[0];

  RunLog estimated = straight_line_log();
  for (StepRecord& row : estimated.steps) {
    row.has_estimate = true;
    row.est_position = row.position;
  }
  estimated.steps[2].est_position_std.z() = -std::numeric_limits<double>::quiet_NaN();
  const RunSummary estimate = summarize(straight_line_scenario(), estimated);
  ASSERT_EQ(estimate.warnings.size(), 1u);
  EXPECT_EQ(estimate.warnings[0].rfind("estimator: the filter's estimate is not finite from t = 2 s (step k = 2 of 5)", 0),
            0u)
      << estimate.warnings[0];

  // A finite estimate whose NEES overflowed (a state or covariance run away) is one too.
  RunLog runaway = straight_line_log();
  for (StepRecord& row : runaway.steps) {
    row.has_estimate = true;
    row.est_position = row.position;
    row.nees = 8.0;
  }
  runaway.steps[3].nees = std::numeric_limits<double>::infinity();
  const RunSummary nees = summarize(straight_line_scenario(), runaway);
  ASSERT_EQ(nees.warnings.size(), 1u);
  EXPECT_EQ(nees.warnings[0].rfind("estimator: the filter's NEES is not finite from t = 3 s (step k = 3 of 5)", 0), 0u)
      << nees.warnings[0];
}

// summary.warnings holds the scenario's warnings first, then the flight's; scenario_warnings
// says where the flight's begin (the CLI prints only those after a flight: the scenario's were
// printed at load).
TEST(Summary, TheScenariosWarningsComeFirstAndAreCounted) {
  Scenario scenario = straight_line_scenario();
  scenario.controller.type = ControllerKind::LinearMpc;
  Sphere away;
  away.center = Eigen::Vector3d(2.0, 20.0, 0.0);
  scenario.obstacles.push_back(away);  // linear_mpc with obstacles: a warning
  const std::size_t from_scenario = scenario_warnings(scenario).size();
  ASSERT_GE(from_scenario, 1u);
  RunLog log = straight_line_log();
  log.steps[1].position.z() = std::numeric_limits<double>::quiet_NaN();
  log.obstacle_centers = away.center.transpose().replicate(static_cast<Eigen::Index>(log.steps.size()), 1);
  const RunSummary summary = summarize(scenario, log);
  EXPECT_EQ(summary.scenario_warnings, from_scenario);
  ASSERT_EQ(summary.warnings.size(), from_scenario + 1);
  EXPECT_EQ(summary.warnings.back().rfind("state: ", 0), 0u) << summary.warnings.back();
  EXPECT_EQ(summarize(straight_line_scenario(), log).scenario_warnings, 0u);
}

TEST(Summary, NotReachedWhenTheDroneLeavesTheTargetBallAgain) {
  RunLog log = straight_line_log();
  log.steps.back().position = Eigen::Vector3d(3.0, 0, 0);  // final error 1.0 > 0.5
  const RunSummary s = summarize(straight_line_scenario(), log);
  ASSERT_TRUE(s.time_to_target.has_value());
  EXPECT_FALSE(s.reached);
}

TEST(Summary, NeverReachedGivesNullTimeAndPathToTheEnd) {
  Scenario scenario = straight_line_scenario();
  scenario.target_position = Eigen::Vector3d(10, 0, 0);
  const RunSummary s = summarize(scenario, straight_line_log());
  EXPECT_FALSE(s.time_to_target.has_value());
  EXPECT_FALSE(s.reached);
  EXPECT_NEAR(s.path_length, 3.9, 1e-12);
}

TEST(Summary, ClearanceUsesTrueCentresPerStepAndFlagsCollision) {
  Scenario scenario = straight_line_scenario();
  scenario.obstacles.push_back(Sphere{Eigen::Vector3d(2, 1.5, 0), Eigen::Vector3d::Zero(), 1.0});
  RunLog log = straight_line_log();
  log.obstacle_centers.setZero(5, 3);
  for (int k = 0; k < 5; ++k) log.obstacle_centers.row(k) << 2, 1.5, 0;
  RunSummary s = summarize(scenario, log);
  ASSERT_TRUE(s.min_clearance.has_value());
  EXPECT_NEAR(*s.min_clearance, 0.5, 1e-12);  // at x = 2: distance 1.5 - radius 1
  EXPECT_FALSE(s.collision);
  log.obstacle_centers.row(2) << 2, 0.5, 0;  // the sphere swallows the drone at step 2
  s = summarize(scenario, log);
  EXPECT_NEAR(*s.min_clearance, -0.5, 1e-12);
  EXPECT_TRUE(s.collision);
}

// The summary's shortest path is searched once per run, with 40 times a control step's work
// budget: a field of 150 spheres filling a 24 x 12 x 12 m box across the line, on which the
// flight's per-step planner gives up (NoPath, the straight line), still gets the length of
// the way round it.
TEST(Summary, TheShortestPathOfADenseFieldIsSearchedBeyondAStepsBudget) {
  Scenario scenario = straight_line_scenario();
  scenario.target_position = Eigen::Vector3d(30, 0, 0);
  scenario.safety_margin = 0.5;
  scenario.obstacles = sidestep::fixtures::dense_field(150);  // tests/support/sphere_fields.hpp
  RoutePlanner per_step(RoutePlannerParams{.inflation = scenario.safety_margin, .max_spheres = 150, .lookahead = 0.0});
  per_step.plan(scenario.start_position, scenario.target_position, scenario.obstacles, 0.0);
  ASSERT_TRUE(per_step.stats().search_exhausted) << "the field no longer needs more than a step's budget";
  ASSERT_EQ(per_step.stats().status, RouteStatus::NoPath);

  const RunSummary s = summarize(scenario, RunLog{});
  ASSERT_TRUE(s.shortest_path_length);
  EXPECT_GT(*s.shortest_path_length, s.straight_line_distance + 0.1);
  EXPECT_LT(*s.shortest_path_length, 1.1 * s.straight_line_distance);
}

// A target inside a shell of 64 touching spheres: the planner proves there is no route
// (NoPath, within the summary's budget: work 2.1e8 of 4e8). The summary has no shortest path,
// and summary.json and the table say none (null, "-"); before, it gave the straight line
// through the shell, 12 m, as the shortest path. A flight that did not arrive gets a warning
// that says why.
TEST(Summary, AnEnclosedTargetHasNoShortestPath) {
  Scenario scenario = straight_line_scenario();
  scenario.start_position = Eigen::Vector3d(12, 0, 0);
  scenario.target_position = Eigen::Vector3d::Zero();
  scenario.safety_margin = 0.5;
  scenario.obstacles = sidestep::fixtures::enclosing_shell();  // tests/support/sphere_fields.hpp
  // A flight that stopped 5 m off, outside the shell: a warning says why it did not arrive.
  RunLog log;
  const int n = static_cast<int>(scenario.obstacles.size());
  log.obstacle_centers.setZero(5, 3 * n);
  for (int k = 0; k < 5; ++k) {
    StepRecord row;
    row.t = k;
    row.position = Eigen::Vector3d(12.0 - 1.2 * k, 0, 0);
    log.steps.push_back(row);
    for (int j = 0; j < n; ++j) log.obstacle_centers.row(k).segment<3>(3 * j) = scenario.obstacles[j].center.transpose();
  }
  const RunSummary s = summarize(scenario, log);
  EXPECT_FALSE(s.shortest_path_length.has_value()) << *s.shortest_path_length;
  EXPECT_FALSE(s.reached);
  ASSERT_EQ(s.warnings.size(), 1u);
  EXPECT_EQ(s.warnings[0].rfind("guidance: no route reaches the target around the spheres as they stand at t = 0", 0), 0u)
      << s.warnings[0];
  const nlohmann::json json = nlohmann::json::parse(summary_json(s));
  ASSERT_TRUE(json.contains("shortest_path_length"));
  EXPECT_TRUE(json["shortest_path_length"].is_null());

  scenario.obstacles.resize(40);  // a shell with holes: a route through one
  log.obstacle_centers.conservativeResize(Eigen::NoChange, 3 * 40);
  const RunSummary open = summarize(scenario, log);
  ASSERT_TRUE(open.shortest_path_length);
  EXPECT_TRUE(open.warnings.empty()) << open.warnings[0];  // not reached, but a route exists
  EXPECT_GE(*open.shortest_path_length, 12.0);
  EXPECT_DOUBLE_EQ(nlohmann::json::parse(summary_json(open))["shortest_path_length"].get<double>(),
                   *open.shortest_path_length);
}

// A scenario's own per-step route budget, when it is larger than the summary's 40 x the
// default, is the summary's too: a 300-sphere field whose route costs 1.6e9 work units has no
// shortest path within 4e8, and has one (longer than the straight line) with guidance's 2e9.
TEST(Summary, AScenariosLargerRouteBudgetIsTheSummarysToo) {
  Scenario scenario = straight_line_scenario();
  scenario.target_position = Eigen::Vector3d(30, 0, 0);
  scenario.safety_margin = 0.5;
  scenario.obstacles = sidestep::fixtures::dense_field(300);
  ASSERT_EQ(scenario.guidance.max_search_work, RoutePlannerParams{}.max_search_work);
  EXPECT_FALSE(summarize(scenario, RunLog{}).shortest_path_length.has_value())
      << "the field no longer needs more than 40 x a step's default budget";
  scenario.guidance.max_search_work = 2'000'000'000;
  const RunSummary s = summarize(scenario, RunLog{});
  ASSERT_TRUE(s.shortest_path_length);
  EXPECT_GT(*s.shortest_path_length, s.straight_line_distance + 0.1);
  EXPECT_LT(*s.shortest_path_length, 1.1 * s.straight_line_distance);
}

TEST(Summary, SolveTimesDeadlinesAndBoundViolationsAreCounted) {
  Scenario scenario = straight_line_scenario();
  scenario.dt = 0.003;  // 3 ms deadline: steps taking 4 and 5 ms miss it
  RunLog log = straight_line_log();
  log.steps[1].u = Eigen::Vector3d(0, 1.5, 0);
  log.steps[2].u = Eigen::Vector3d(-1.0, 1.0, 0);  // on the bound is not a violation
  log.steps[3].status = SolverStatus::MaxIterations;
  const RunSummary s = summarize(scenario, log);
  EXPECT_DOUBLE_EQ(s.solve_time_ms.median, 3.0);
  EXPECT_DOUBLE_EQ(s.solve_time_ms.p99, 5.0);
  EXPECT_DOUBLE_EQ(s.solve_time_ms.max, 5.0);
  EXPECT_EQ(s.deadline_misses, 2);
  EXPECT_EQ(s.input_bound_violations, 1);
  EXPECT_EQ(s.steps_not_converged, 1);
}

TEST(Summary, EstimationRmseComparesEstimateAndFixesWithTruth) {
  RunLog log = straight_line_log();
  for (StepRecord& row : log.steps) {
    row.has_estimate = true;
    row.est_position = row.position + Eigen::Vector3d(0.3, 0.4, 0);  // 0.5 m error each step
    row.nees = 2.0;
  }
  log.steps[0].has_gnss = true;
  log.steps[0].gnss = log.steps[0].position + Eigen::Vector3d(0, 0, 2.0);
  log.steps[4].has_gnss = true;
  log.steps[4].gnss = log.steps[4].position;
  const RunSummary s = summarize(straight_line_scenario(), log);
  ASSERT_TRUE(s.estimation.has_value());
  EXPECT_NEAR(s.estimation->position_rmse, 0.5, 1e-12);
  EXPECT_NEAR(s.estimation->gnss_rmse, std::sqrt(2.0), 1e-12);  // sqrt((4 + 0) / 2)
  EXPECT_NEAR(s.estimation->nees_mean, 2.0, 1e-12);
}

}  // namespace
}  // namespace sidestep
