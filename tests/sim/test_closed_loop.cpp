// Closed-loop outcomes of the shipped scenarios: each one is flown by sidestep::simulate as
// `sidestep run` flies it, and the test asserts what the flight must achieve — reached, no
// collision, clearance, input bounds, the filter doing better than raw GNSS.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "../support/sphere_fields.hpp"
#include "sidestep/guidance/route_planner.hpp"
#include "sidestep/io/scenario_loader.hpp"
#include "sidestep/sim/closed_loop.hpp"

namespace sidestep {
namespace {

Scenario load(const std::string& name) {
  return load_scenario(std::string(SIDESTEP_SOURCE_DIR) + "/scenarios/" + name + ".yaml");
}

/// Smallest true clearance ||p - c_j(t)|| - r_j over the run, and the largest distance
/// between the estimate and the truth (0 without an estimator).
struct Margins {
  double min_clearance = INFINITY;
  double max_estimation_error = 0.0;
};

Margins margins(const Scenario& s, const RunLog& log) {
  Margins m;
  for (std::size_t k = 0; k < log.steps.size(); ++k) {
    const StepRecord& row = log.steps[k];
    for (const Sphere& sphere : s.obstacles) {
      m.min_clearance = std::min(m.min_clearance, sphere.clearance(row.position, row.t));
    }
    if (row.has_estimate) {
      m.max_estimation_error =
          std::max(m.max_estimation_error, (row.est_position - row.position).norm());
    }
  }
  return m;
}

/// Every plan the solver called converged keeps its predicted stages out of the inflated
/// spheres to the constraint tolerance (NmpcParams::constraint_tolerance, m^2).
void expect_converged_plans_feasible(const RunLog& log) {
  for (const StepRecord& row : log.steps) {
    if (row.status == SolverStatus::Converged) {
      ASSERT_LE(row.constraint_violation, 1e-3) << "t = " << row.t;
    }
  }
}

class ObstacleFlight : public ::testing::TestWithParam<const char*> {};

// The seed's two obstacle cases and the harder ones written for sidestep: each reaches its
// target without collision; the true clearance falls below the safety radius by no more
// than the worst estimation error of the run (the controller only knows the estimate).
TEST_P(ObstacleFlight, ReachesTargetKeepingTheSafetyRadiusUpToTheEstimationError) {
  const Scenario s = load(GetParam());
  ASSERT_FALSE(s.obstacles.empty());
  const RunResult run = simulate(s);
  const RunSummary& summary = run.summary;
  const Margins m = margins(s, run.log);

  EXPECT_TRUE(summary.reached) << "final error " << summary.final_position_error;
  EXPECT_FALSE(summary.collision);
  EXPECT_GT(m.min_clearance, 0.0);
  EXPECT_GE(m.min_clearance, s.safety_margin - m.max_estimation_error)
      << "estimation error up to " << m.max_estimation_error;
  EXPECT_EQ(summary.input_bound_violations, 0);
  // Deadlines are wall-clock figures of the machine, not asserted here (tests run in
  // parallel on shared cores); the benchmark and `sidestep run` report them.
  ASSERT_TRUE(summary.min_clearance.has_value());
  EXPECT_NEAR(*summary.min_clearance, m.min_clearance, 1e-12);
  expect_converged_plans_feasible(run.log);
  ASSERT_TRUE(summary.estimation.has_value());
  EXPECT_LT(summary.estimation->position_rmse, summary.estimation->gnss_rmse);
}

INSTANTIATE_TEST_SUITE_P(Scenarios, ObstacleFlight,
                         ::testing::Values("static-obstacle", "dynamic-obstacle",
                                           "sphere-across-path", "sphere-crossing-target",
                                           "head-on", "sphere-field", "moving-spheres",
                                           "fast-start", "sensed-field", "sensed-moving",
                                           "sensed-two-spheres", "noisy-gnss", "gnss-outage",
                                           "gnss-glitch", "windy", "sphere-on-line",
                                           "dense-field"),
                         [](const auto& info) {
                           std::string name = info.param;
                           std::replace(name.begin(), name.end(), '-', '_');
                           return name;
                         });

// With `sensing`, the controller is told only of the spheres it has tracks for: at the start
// exactly those within range, later more as they come into range, and never all five at the
// start of the field.
TEST(ClosedLoop, WithSensingTheControllerKnowsOnlyTheSpheresItHasSeen) {
  const Scenario s = load("sensed-field");
  ASSERT_TRUE(s.sensing.has_value());
  const RunResult run = simulate(s);
  int in_range_at_start = 0;
  for (const Sphere& sphere : s.obstacles) {
    if (sphere.clearance(s.start_position, 0.0) <= s.sensing->range) ++in_range_at_start;
  }
  ASSERT_LT(in_range_at_start, static_cast<int>(s.obstacles.size()));
  EXPECT_EQ(run.log.steps.front().known_obstacles, in_range_at_start);
  int most = 0;
  for (const StepRecord& row : run.log.steps) most = std::max(most, row.known_obstacles);
  EXPECT_GT(most, in_range_at_start);
  EXPECT_TRUE(run.summary.reached);
  EXPECT_FALSE(run.summary.collision);
}

// The margin grows with the uncertainty: the same flight with GNSS ten times noisier keeps
// out of the sphere by more, not less, and still does not collide.
TEST(ClosedLoop, NoisierGnssGivesLargerMarginsAndStillNoCollision) {
  Scenario s = load("sphere-across-path");
  const RunResult nominal = simulate(s);
  s.estimator.gnss.sigma *= 10.0;
  const RunResult noisy = simulate(s);
  double nominal_margin = 0.0, noisy_margin = 0.0;
  for (const StepRecord& row : nominal.log.steps) nominal_margin += row.uncertainty_margin;
  for (const StepRecord& row : noisy.log.steps) noisy_margin += row.uncertainty_margin;
  EXPECT_GT(noisy_margin, 2.0 * nominal_margin);
  EXPECT_FALSE(noisy.summary.collision);
  ASSERT_TRUE(noisy.summary.min_clearance.has_value());
  EXPECT_GT(*noisy.summary.min_clearance, 0.0);
}

// GIVEN a 2 s GNSS outage as the drone goes round a sphere, WHEN no fix arrives, THEN the
// filter's position std grows, the estimate stays inside its 3-sigma bound on every axis,
// and the flight stays safe (ObstacleFlight holds it to the rest).
TEST(ClosedLoop, DuringAGnssOutageTheEstimateStaysInsideItsThreeSigmaBound) {
  const Scenario s = load("gnss-outage");
  ASSERT_EQ(s.estimator.gnss.outages.size(), 1u);
  const auto [start, end] = s.estimator.gnss.outages.front();
  const RunResult run = simulate(s);
  double std_before = 0.0, std_at_end = 0.0;
  int outage_steps = 0;
  for (const StepRecord& row : run.log.steps) {
    const bool in_outage = row.t >= start && row.t < end;
    if (in_outage) {
      ++outage_steps;
      EXPECT_FALSE(row.has_gnss) << "t = " << row.t;
      std_at_end = row.est_position_std.maxCoeff();
    } else if (row.t < start) {
      std_before = row.est_position_std.maxCoeff();
    }
    for (int i = 0; in_outage && i < 3; ++i) {
      EXPECT_LE(std::abs(row.est_position(i) - row.position(i)), 3.0 * row.est_position_std(i))
          << "t = " << row.t << " axis " << i;
    }
  }
  EXPECT_EQ(outage_steps, static_cast<int>(std::lround((end - start) / s.dt)));
  EXPECT_GT(std_at_end, 2.0 * std_before);
  EXPECT_TRUE(run.summary.reached);
  EXPECT_FALSE(run.summary.collision);
}

// GIVEN a 20 m GNSS glitch for 2 s as the drone comes round a sphere, WHEN the offset fixes
// arrive, THEN the innovation gate rejects every one of them from the first, the estimate
// never strays from the truth by more than 1 m, no reset happens, and fixes are used again
// as soon as the glitch ends.
TEST(ClosedLoop, AGnssGlitchIsRejectedFromItsFirstFixAndTheEstimateHolds) {
  const Scenario s = load("gnss-glitch");
  ASSERT_EQ(s.estimator.gnss.glitches.size(), 1u);
  const GnssGlitch glitch = s.estimator.gnss.glitches.front();
  ASSERT_GE(glitch.offset.norm(), 20.0);
  const RunResult run = simulate(s);
  int glitched = 0;
  double worst_error = 0.0;
  for (const StepRecord& row : run.log.steps) {
    worst_error = std::max(worst_error, (row.est_position - row.position).norm());
    if (!row.has_gnss) continue;
    EXPECT_FALSE(row.gnss_reset) << "t = " << row.t;
    if (row.t >= glitch.start && row.t < glitch.end) {
      ++glitched;
      EXPECT_FALSE(row.gnss_accepted) << "t = " << row.t;
    } else if (row.t >= glitch.end && row.t < glitch.end + 2.0 * s.dt) {
      EXPECT_TRUE(row.gnss_accepted) << "t = " << row.t;
    }
  }
  EXPECT_EQ(glitched, static_cast<int>(std::lround((glitch.end - glitch.start) / s.dt)));
  EXPECT_LE(worst_error, 1.0);
  ASSERT_TRUE(run.summary.estimation.has_value());
  EXPECT_EQ(run.summary.estimation->filter_resets, 0);
  EXPECT_GE(run.summary.estimation->gnss_rejected, glitched);
}

// GIVEN a constant 0.8 m/s^2 wind the model lacks, THEN the filter's wind states find it and
// the NMPC, predicting with it, settles within the 0.2 m tolerance instead of hanging off
// the target (without the estimate the same flight ends 0.8 m downwind).
TEST(ClosedLoop, WindIsEstimatedAndCompensatedSoTheTargetIsReached) {
  const Scenario s = load("windy");
  ASSERT_GE(s.disturbance.wind.norm(), 0.8);
  const RunResult run = simulate(s);
  EXPECT_TRUE(run.summary.reached);
  EXPECT_LE(run.summary.final_position_error, s.target_tolerance);
  const StepRecord& last = run.log.steps.back();
  EXPECT_LT((last.wind_estimate - s.disturbance.wind).norm(), 0.15)
      << "estimated " << last.wind_estimate.transpose();
  // And it stays there: the mean error over the last 5 s is inside the tolerance.
  double mean_error = 0.0;
  const int last_k = static_cast<int>(run.log.steps.size());
  const int window = static_cast<int>(5.0 / s.dt);
  for (int k = last_k - window; k < last_k; ++k) {
    mean_error += (run.log.steps[k].position - s.target_position).norm() / window;
  }
  EXPECT_LT(mean_error, s.target_tolerance);
}

/// The shortest path from a to b around one sphere (centre c, radius R) when the segment is
/// blocked: tangent, great-circle arc, tangent, all in the plane through a, b and c.
double tangent_arc_tangent(const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                           const Eigen::Vector3d& c, double radius) {
  const double da = (a - c).norm(), db = (b - c).norm();
  const double angle = std::acos(std::clamp((a - c).dot(b - c) / (da * db), -1.0, 1.0));
  const double arc = angle - std::acos(radius / da) - std::acos(radius / db);
  if (arc <= 0.0) return (b - a).norm();  // the straight segment clears the sphere
  return std::sqrt(da * da - radius * radius) + std::sqrt(db * db - radius * radius) + radius * arc;
}

// With guidance, a flight around one static sphere is within 10 % of the geometric shortest
// path around the sphere inflated by r_s (computed here analytically, not by the planner),
// including the perfectly symmetric case of a sphere centred on the straight line; and the
// summary's shortest_path_length agrees with the analytic length.
TEST(ClosedLoop, GuidedFlightsAroundOneSphereAreWithinTenPercentOfTheShortestPath) {
  for (const char* name : {"sphere-on-line", "sphere-across-path"}) {
    const Scenario s = load(name);
    ASSERT_EQ(s.obstacles.size(), 1u);
    ASSERT_EQ(s.guidance.type, GuidanceKind::Route);
    const double shortest = tangent_arc_tangent(s.start_position, s.target_position,
                                                s.obstacles[0].center,
                                                s.obstacles[0].radius + s.safety_margin);
    ASSERT_GT(shortest, (s.target_position - s.start_position).norm() + 0.1) << name;
    const RunResult run = simulate(s);
    EXPECT_TRUE(run.summary.reached) << name;
    EXPECT_FALSE(run.summary.collision) << name;
    EXPECT_LE(run.summary.path_length, 1.10 * shortest) << name;
    ASSERT_TRUE(run.summary.shortest_path_length) << name;
    EXPECT_NEAR(*run.summary.shortest_path_length, shortest, 0.01 * shortest) << name;
  }
}

// The seed's static case starts rolled 1.0 rad and pitched 0.5 rad, moving: no controller can
// fly its geometric shortest path (the 12.806 m straight line). The shortest path the model
// can fly there, from the minimum-path optimal control problem solved by CasADi + IPOPT
// (bench/minimum_path.py: same model, bounds, sphere and tolerance; every initial guess gives
// the same optimum), is 15.453 m = 1.207 x the line. The guided NMPC, with GNSS noise and
// process noise, must fly within 5 % of it and arrive, and with the approach deceleration
// switched off it overshoots and flies more than 8 % over.
TEST(ClosedLoop, TheSeedStaticCaseFliesWithinFivePercentOfTheShortestFlyablePath) {
  constexpr double kShortestFlyable = 15.453;  // m, bench/minimum_path.py
  Scenario s = load("static-obstacle");
  const RunResult run = simulate(s);
  EXPECT_TRUE(run.summary.reached);
  EXPECT_FALSE(run.summary.collision);
  ASSERT_TRUE(run.summary.shortest_path_length);
  EXPECT_NEAR(*run.summary.shortest_path_length, 12.806, 1e-3);
  EXPECT_GT(run.summary.path_length, kShortestFlyable);  // nothing flies shorter than the optimum
  EXPECT_LE(run.summary.path_length, 1.05 * kShortestFlyable);
  s.guidance.deceleration = 0.0;
  const RunResult overshooting = simulate(s);
  EXPECT_GT(overshooting.summary.path_length, 1.08 * kShortestFlyable);
}

// Guidance makes the path shorter than the NMPC alone on the symmetric case.
TEST(ClosedLoop, GuidanceShortensTheFlightAroundASphereOnTheLine) {
  Scenario s = load("sphere-on-line");
  const RunResult guided = simulate(s);
  s.guidance.type = GuidanceKind::None;
  const RunResult alone = simulate(s);
  EXPECT_TRUE(alone.summary.reached);
  EXPECT_LT(guided.summary.path_length, alone.summary.path_length - 1.0);
}

// guidance.max_search_work reaches the planner. The least budget the loader takes cannot
// route round the one sphere (the planner set up as the simulator sets it up runs out), and
// the flight differs: the route is the mission plan's (planned before the first step with its
// own budget), which the steps keep but can re-tighten only within their small share, still
// safely. A budget far above what the route costs flies the default's flight exactly.
TEST(ClosedLoop, TheRouteBudgetOfTheScenarioIsThePlannersBudget) {
  Scenario s = load("sphere-on-line");
  ASSERT_EQ(s.guidance.type, GuidanceKind::Route);
  const auto planner_with = [&](long long budget) {
    RoutePlannerParams params = route_planner_params(s);  // the simulator's
    params.max_search_work = budget;
    RoutePlanner planner(params);
    planner.plan(s.start_position, s.target_position, s.obstacles, 0.0);
    return planner.stats();
  };
  ASSERT_EQ(planner_with(s.guidance.max_search_work).status, RouteStatus::Planned);
  const RoutePlannerStats starved_plan = planner_with(scenario_limits::kMinRouteSearchWork);
  ASSERT_TRUE(starved_plan.search_exhausted);
  ASSERT_EQ(starved_plan.status, RouteStatus::NoPath);

  // Exact comparison: without a clock in the loop (on a slow build, such as the sanitizers',
  // a solve cut short by the time limit ends at another iterate; CI's failed at step 62).
  s.controller.solver.time_limit = std::numeric_limits<double>::infinity();
  const RunResult guided = simulate(s);
  s.guidance.max_search_work = scenario_limits::kMaxRouteSearchWork;
  const RunResult ample = simulate(s);
  ASSERT_EQ(ample.log.steps.size(), guided.log.steps.size());
  for (std::size_t k = 0; k < guided.log.steps.size(); ++k) {
    ASSERT_EQ(ample.log.steps[k].position, guided.log.steps[k].position) << "step " << k;
  }
  s.guidance.max_search_work = scenario_limits::kMinRouteSearchWork;
  const RunResult starved = simulate(s);
  EXPECT_TRUE(starved.summary.reached);
  EXPECT_FALSE(starved.summary.collision);
  double largest_difference = 0.0;
  for (std::size_t k = 0; k < guided.log.steps.size(); ++k) {
    largest_difference = std::max(
        largest_difference, (starved.log.steps[k].position - guided.log.steps[k].position).norm());
  }
  EXPECT_GT(largest_difference, 0.1);
}

// A wall of 117 spheres across the line with one hole off it (fixtures::wall_with_hole),
// with a step's route budget of 1e5, which the search spends without finding the hole: the
// mission plan before the first step finds it, and the drone flies through it to the target,
// without a collision and within 5 % of the shortest path. Without the mission plan it flew
// at the wall along the straight line, too fast to stop, and hit it (clearance -0.006 m);
// without the kept route's slack (RoutePlannerParams::keep_slack = 0), a millimetre's rise of
// the uncertainty margin made the kept route look blocked at step 5, and the same happened
// (-0.04 m).
TEST(ClosedLoop, AWallWithAHoleIsFlownThroughOnTheMissionPlansRoute) {
  Scenario s = load("nonlinear-free");
  s.duration = 8.0;
  s.start_position = Eigen::Vector3d::Zero();
  s.start_velocity = Eigen::Vector3d::Zero();
  s.start_attitude = Eigen::Vector2d::Zero();
  s.target_position = Eigen::Vector3d(12, 0, 0);
  s.obstacles = fixtures::wall_with_hole();
  s.safety_margin = 0.1;
  s.controller.horizon = 20;
  s.guidance.type = GuidanceKind::Route;
  s.guidance.max_search_work = 100'000;
  RoutePlanner step_only(route_planner_params(s));
  step_only.plan(s.start_position, s.target_position, s.obstacles, 0.0);
  ASSERT_EQ(step_only.stats().status, RouteStatus::NoPath);

  const RunResult run = simulate(s);
  EXPECT_TRUE(run.summary.reached);
  EXPECT_FALSE(run.summary.collision);
  ASSERT_TRUE(run.summary.min_clearance.has_value());
  EXPECT_GT(*run.summary.min_clearance, 0.05);
  ASSERT_TRUE(run.summary.shortest_path_length.has_value());
  EXPECT_LT(run.summary.path_length, 1.05 * *run.summary.shortest_path_length);
}

// A target boxed in by six spheres (radius 1.2 m, 1.5 m off it along each axis, so their
// keep-out shells close every way in): the planner finds no route, and the carrot stops where
// the straight line enters the first sphere inflated as the planner inflates it. The drone
// comes to a stop in front of the box, without a fallback and well outside the keep-out
// shells. Before, the carrot ran on into the box at the guidance speed, the NMPC was pulled
// into the shells, and its solves failed. The same with the spheres known only within 3 m
// (sensed and tracked, so that the box appears a sphere at a time): the drone stops beside
// the box, clear of it (0.25 m; with the old carrot 0.15 m, 15 fallbacks, and still moving at
// 0.37 m/s into a corner of the box at the end).
TEST(ClosedLoop, AnEnclosedTargetIsApproachedAndTheDroneStopsInFrontOfIt) {
  Scenario s = load("nonlinear-free");
  s.duration = 8.0;
  s.start_position = Eigen::Vector3d(-10, 0.3, 0.2);
  s.start_velocity = Eigen::Vector3d::Zero();
  s.start_attitude = Eigen::Vector2d::Zero();
  s.target_position = Eigen::Vector3d::Zero();
  s.safety_margin = 0.1;
  s.controller.horizon = 20;
  s.guidance.type = GuidanceKind::Route;
  // Without a clock in the loop: the sanitizers' slow build hit the time limit in three solves
  // of the sensed flight, which then took the fallback.
  s.controller.solver.time_limit = std::numeric_limits<double>::infinity();
  s.obstacles = fixtures::boxed_in(s.target_position);
  RoutePlanner planner(route_planner_params(s));
  planner.plan_with_budget(s.start_position, s.target_position, s.obstacles, 0.0, mission_search_work(s));
  ASSERT_EQ(planner.stats().status, RouteStatus::NoPath);

  const RunResult run = simulate(s);
  EXPECT_FALSE(run.summary.reached);
  EXPECT_FALSE(run.summary.collision);
  EXPECT_EQ(run.summary.fallback_shifted_plan + run.summary.fallback_braking, 0);
  ASSERT_TRUE(run.summary.min_clearance.has_value());
  EXPECT_GT(*run.summary.min_clearance, s.safety_margin + 0.2);
  // Stopped, in front of the near sphere (-1.5, 0, 0), outside its inflation by the planner.
  const StepRecord& last = run.log.steps.back();
  EXPECT_LT(last.velocity.norm(), 0.1);
  EXPECT_LT(last.position.x(), -2.7);
  EXPECT_GT(last.position.x(), -4.0);

  s.sensing = SensingConfig{.range = 3.0, .sigma = 0.05};
  const RunResult sensed = simulate(s);
  const StepRecord& end = sensed.log.steps.back();
  EXPECT_FALSE(sensed.summary.collision);
  EXPECT_EQ(sensed.summary.fallback_shifted_plan + sensed.summary.fallback_braking, 0);
  ASSERT_TRUE(sensed.summary.min_clearance.has_value());
  EXPECT_GT(*sensed.summary.min_clearance, s.safety_margin + 0.1);
  EXPECT_EQ(end.known_obstacles, 6);
  EXPECT_LT(end.velocity.norm(), 0.1);
}

// The shipped enclosure (scenarios/enclosed-target.yaml, 64 spheres about the target) as the
// simulator plans it: a step's search spends its budget without a route; the carrot stops on
// the straight line outside every inflated sphere, short of the shell; the next plan waits
// (no search) and so costs a small part of it. Flying it takes seconds; the box of six spheres
// above is the flown case.
TEST(ClosedLoop, TheShippedEnclosureHasNoRouteAndItsCarrotStopsOutsideIt) {
  const Scenario s = load("enclosed-target");
  ASSERT_EQ(s.guidance.type, GuidanceKind::Route);
  const RoutePlannerParams params = route_planner_params(s);
  RoutePlanner planner(params);
  planner.plan(s.start_position, s.target_position, s.obstacles, 0.0);
  ASSERT_EQ(planner.stats().status, RouteStatus::NoPath);
  EXPECT_TRUE(planner.stats().search_exhausted);
  const double to_shell = (s.start_position - s.target_position).norm() - 5.0;
  EXPECT_GT(planner.reference_end(), 0.0);
  EXPECT_LT(planner.reference_end(), to_shell);
  std::vector<Eigen::Vector3d> carrot(static_cast<std::size_t>(s.controller.horizon + 1));
  planner.reference(s.start_position, s.guidance.speed, s.dt, carrot, s.guidance.deceleration);
  for (const Eigen::Vector3d& point : carrot)
    for (const Sphere& sphere : s.obstacles)
      EXPECT_GE((point - sphere.center).norm(), sphere.radius + params.inflation - 1e-9);
  const long long searched = planner.stats().search_work;
  planner.plan(s.start_position + Eigen::Vector3d(-0.01, 0, 0), s.target_position, s.obstacles, s.dt);
  EXPECT_EQ(planner.stats().status, RouteStatus::NoPath);
  EXPECT_TRUE(planner.stats().search_skipped);
  EXPECT_LT(planner.stats().search_work + planner.stats().smoothing_work, searched / 100);
}

// guidance.no_path_retry reaches the planner: in the shipped enclosure, after the first plan's
// search finds no route, the next `wait` plans only test the straight segment and the one
// after them searches again; 0 searches at every plan.
TEST(ClosedLoop, TheScenariosNoRouteWaitIsThePlannersWait) {
  Scenario s = load("enclosed-target");
  for (const int wait : {0, 3}) {
    s.guidance.no_path_retry = wait;
    const RoutePlannerParams params = route_planner_params(s);
    EXPECT_EQ(params.no_path_retry, wait);
    RoutePlanner planner(params);
    std::vector<bool> skipped;
    for (int k = 0; k <= wait + 1; ++k) {
      const Eigen::Vector3d here = s.start_position - Eigen::Vector3d(0.01 * k, 0.0, 0.0);
      planner.plan(here, s.target_position, s.obstacles, s.dt * k);
      ASSERT_EQ(planner.stats().status, RouteStatus::NoPath) << "wait " << wait << ", plan " << k;
      skipped.push_back(planner.stats().search_skipped);
    }
    std::vector<bool> expected(static_cast<std::size_t>(wait + 2), true);
    expected.front() = expected.back() = false;  // the first search, and the one after the wait
    EXPECT_EQ(skipped, expected) << "wait " << wait;
  }
}

// The step's clock (solver.time_limit) covers the guidance plan as well as the solve: the
// controller gets what the plan left. In the shipped enclosure every eleventh plan searches
// (no_path_retry), for far longer (~28 ms here, its budget) than a 2 ms limit, so those
// steps' solves start with no time left and run no iteration, and apply the shifted plan or
// a fallback; the other steps' plans test the straight segment only and their solves run.
// With the plan's time not counted, every solve would get its 1.6 ms and iterate.
TEST(ClosedLoop, AStepsPlanSpendsItsSolversClock) {
  Scenario s = load("enclosed-target");
  s.duration = 3.0;  // 60 steps, all of them far from the shell (20 m away)
  s.controller.solver.time_limit = 2e-3;
  const RunResult run = simulate(s);
  int starved = 0, solved = 0;
  for (const StepRecord& row : run.log.steps) {
    EXPECT_TRUE(row.u.allFinite());
    if (row.iterations == 0 && row.status != SolverStatus::Converged) {
      ++starved;
      EXPECT_TRUE(row.status == SolverStatus::TimeLimit || row.status == SolverStatus::Fallback)
          << "t " << row.t << ": " << to_string(row.status);
    } else if (row.iterations > 0) {
      ++solved;
    }
  }
  EXPECT_GE(starved, 4) << "the searching steps (one in eleven)";
  EXPECT_LE(starved, 12);
  EXPECT_GE(solved, 40);
  EXPECT_FALSE(run.summary.collision);
}

// The shipped wall (scenarios/wall-with-hole.yaml, 221 spheres) is the case the mission plan
// is for at the default budget: planned as the simulator plans, a step's search runs out and
// the mission plan's finds the way through the hole (where its route crosses the wall's
// plane). Flying it takes seconds, so the flight itself is checked by the smaller wall above.
TEST(ClosedLoop, TheShippedWallNeedsTheMissionPlansBudget) {
  const Scenario s = load("wall-with-hole");
  ASSERT_EQ(s.guidance.type, GuidanceKind::Route);
  RoutePlanner planner(route_planner_params(s));
  planner.plan(s.start_position, s.target_position, s.obstacles, 0.0);
  EXPECT_EQ(planner.stats().status, RouteStatus::NoPath);
  EXPECT_TRUE(planner.stats().search_exhausted);
  planner.reset();
  const Route& route = planner.plan_with_budget(s.start_position, s.target_position, s.obstacles,
                                                0.0, mission_search_work(s));
  ASSERT_EQ(planner.stats().status, RouteStatus::Planned);
  EXPECT_LE(planner.stats().search_work, mission_search_work(s));
  const std::vector<Eigen::Vector3d> crossings = fixtures::plane_crossings(route, 15.0);
  EXPECT_EQ(crossings.size(), 1u);
  for (const Eigen::Vector3d& crossing : crossings) {
    EXPECT_NEAR(crossing.y(), 4.4, 0.4);
    EXPECT_NEAR(crossing.z(), 0.4, 0.4);
  }
}

TEST(ClosedLoop, NonlinearFreeReachesItsTargetAndStaysThere) {
  const Scenario s = load("nonlinear-free");
  const RunResult run = simulate(s);
  EXPECT_TRUE(run.summary.reached);
  EXPECT_LE(run.summary.final_position_error, s.target_tolerance);
  EXPECT_EQ(run.summary.input_bound_violations, 0);
  // The filter in the loop is consistent: the mean NIS of 500 fixes of a 3-dof chi-square
  // lies in [2.6, 3.4] (its std is sqrt(6/500) = 0.11), and the mean NEES over the 8 states
  // does not exceed 8 by more than its spread (a filter may be conservative, not
  // overconfident).
  ASSERT_TRUE(run.summary.estimation.has_value());
  EXPECT_EQ(run.summary.estimation->gnss_fixes, s.steps());
  EXPECT_NEAR(run.summary.estimation->nis_mean, 3.0, 0.4);
  EXPECT_LT(run.summary.estimation->nees_mean, 8.0 * 1.3);
  EXPECT_LT(run.summary.estimation->position_rmse, 0.6 * run.summary.estimation->gnss_rmse);
  // Once there, it hovers within the tolerance for the last 5 s.
  const int last = static_cast<int>(run.log.steps.size());
  for (int k = last - static_cast<int>(5.0 / s.dt); k < last; ++k) {
    EXPECT_LE((run.log.steps[k].position - s.target_position).norm(), 2.0 * s.target_tolerance)
        << "t = " << run.log.steps[k].t;
  }
}

TEST(ClosedLoop, TheSameSeedFliesTheSameNonlinearTrajectory) {
  Scenario s = load("dynamic-obstacle");
  // The same problems, solved to the same iterates: without a clock in the loop (a step
  // cut short by the time limit on a loaded machine would end at a different iterate).
  s.controller.solver.time_limit = std::numeric_limits<double>::infinity();
  const RunResult a = simulate(s);
  const RunResult b = simulate(s);
  ASSERT_EQ(a.log.steps.size(), b.log.steps.size());
  for (std::size_t k = 0; k < a.log.steps.size(); ++k) {
    ASSERT_EQ(a.log.steps[k].position, b.log.steps[k].position) << "step " << k;
    ASSERT_EQ(a.log.steps[k].u, b.log.steps[k].u) << "step " << k;
  }
}

// Issue 9, hard starts: a start inside a safety shell (halfway between the sphere and the
// shell) escapes the shell and flies on to the target, without touching the sphere; no
// failed solve is applied as it is (any such step falls back).
TEST(ClosedLoop, AStartInsideASafetyShellEscapesItAndReachesTheTarget) {
  Scenario s = load("static-obstacle");
  const Sphere& sphere = s.obstacles.front();
  const Eigen::Vector3d away = (s.start_position - sphere.center).normalized();
  s.start_position = sphere.center + (sphere.radius + 0.5 * s.safety_margin) * away;
  s.start_velocity.setZero();
  const RunResult run = simulate(s);
  EXPECT_TRUE(run.summary.reached);
  EXPECT_FALSE(run.summary.collision);
  const Margins m = margins(s, run.log);
  EXPECT_GT(m.min_clearance, 0.0);
  // Out of the shell within 2 s, and it stays out (to the estimation error) from then on.
  double last_inside = 0.0;
  for (const StepRecord& row : run.log.steps) {
    if (sphere.clearance(row.position, row.t) < s.safety_margin - m.max_estimation_error) {
      last_inside = row.t;
    }
  }
  EXPECT_LT(last_inside, 2.0);
}

TEST(ClosedLoop, ADifferentSeedGivesADifferentNoisyFlight) {
  Scenario s = load("static-obstacle");
  const RunResult a = simulate(s);
  s.simulation.seed += 1;
  const RunResult b = simulate(s);
  EXPECT_NE(a.log.steps.back().position, b.log.steps.back().position);
  EXPECT_TRUE(b.summary.reached);
  EXPECT_FALSE(b.summary.collision);
}

// dt = 10 s for a 0.5 s attitude loop (the loader warns: the Euler prediction is unstable).
// The filter's covariance loses its meaning within seconds (rounding at ~1e30); it restarts
// from the next fix each time, so the position estimate stays on the fixes. Before, it was
// NaN from t = 80 s and every later fix was ignored: the estimate stayed 211 km off. Over
// several seeds, because the flight is chaotic and one seed's luck proves little: the
// update's position, formed as p + K (z - p), kept eps |z - p| of predictions ~1e19 m away,
// and 19 of 40 seeds ended 1 m to 3.8 km off the fixes (CI's machine found one with the
// seed here, 2.5 m; this machine's libm had given 0.38 m). As z - R S^-1 (z - p) all 40
// stayed within 0.49 m (sigma 0.1 m).
TEST(ClosedLoop, AFilterWhoseCovarianceBreaksKeepsItsPositionOnTheFixes) {
  Scenario s = load("static-obstacle");
  s.dt = 10.0;
  s.duration = 1000.0;
  const std::uint64_t seed = s.simulation.seed;
  for (std::uint64_t offset = 0; offset < 8; ++offset) {
    s.simulation.seed = seed + offset;
    SCOPED_TRACE(s.simulation.seed);
    const RunResult run = simulate(s);
    ASSERT_EQ(run.log.steps.size(), 100u);
    double worst = 0.0;
    for (const StepRecord& row : run.log.steps) {
      ASSERT_TRUE(row.est_position.allFinite()) << "t = " << row.t;
      ASSERT_TRUE(row.est_position_std.allFinite()) << "t = " << row.t;
      if (row.t >= 30.0) worst = std::max(worst, (row.est_position - row.position).norm());
    }
    EXPECT_LT(worst, 1.0);
    EXPECT_GT(run.summary.estimation->filter_resets, 1);
  }
}

// An in-memory scenario (the library's and Python's callers build them) that the loader
// would refuse for its step count is refused by simulate with what is wrong, not sized: a
// NaN duration cast to int was undefined behaviour, a huge one a failed allocation.
TEST(ClosedLoop, ADurationThatGivesNoStepCountIsRefusedBeforeAnythingIsSized) {
  Scenario s = load("linear-free");
  ASSERT_EQ(s.steps(), static_cast<int>(s.duration / s.dt + 0.5));
  for (const double duration : {std::numeric_limits<double>::quiet_NaN(), -1.0, 1e12,
                                std::numeric_limits<double>::infinity()}) {
    s.duration = duration;
    SCOPED_TRACE(duration);
    EXPECT_THROW(simulate(s), std::invalid_argument);
  }
  s.duration = 2e6 * s.dt;  // within int, beyond kMaxSteps
  EXPECT_EQ(s.steps(), 2000000);
  EXPECT_THROW(simulate(s), std::invalid_argument);
  s.duration = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(s.steps(), -1);
  s.duration = 1.0;
  s.dt = 0.0;  // 1 / 0 = inf
  EXPECT_EQ(s.steps(), -1);
}

}  // namespace
}  // namespace sidestep
