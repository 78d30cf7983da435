// Planner time for 1, 10 and 50 spheres (issue 5): a fresh plan (graph search + smoothing)
// and a replan from a slightly moved start (the hysteresis path: search + repaired route).
// Fields are random but seeded; every sphere is placed so that the start-target line is
// blocked by at least the first one. The fresh plan also takes 150 and 400 spheres, which
// fill the field's box: there the search runs out of its work budget (status 3, NoPath), the
// price of a bound on each step's planning time. Then large fields whose route passes one
// sphere (1000 and 10000 spheres: the smoothing tests only the spheres near the route), a
// target no route reaches (one plan, and a flight's stream of plans, which search again only
// after a wait), and the shipped wall with one hole, whose route only the mission plan's
// larger budget finds.

#include <benchmark/benchmark.h>

#include <span>
#include <string>
#include <vector>

#include "../tests/support/sphere_fields.hpp"
#include "sidestep/guidance/route_planner.hpp"
#include "sidestep/io/scenario_loader.hpp"
#include "sidestep/sim/closed_loop.hpp"

namespace {

using sidestep::RoutePlanner;
using sidestep::RoutePlannerParams;
using sidestep::Sphere;
using Eigen::Vector3d;

using sidestep::fixtures::dense_field;      // tests/support/sphere_fields.hpp
using sidestep::fixtures::enclosing_shell;
using sidestep::fixtures::far_grid;

// Fresh plans (no kept route) from (0, 0, 0) to (30, 0, 0) through `spheres`.
void fresh_plans(benchmark::State& state, const std::vector<Sphere>& spheres) {
  RoutePlanner planner(RoutePlannerParams{.inflation = 0.7, .max_spheres = static_cast<int>(spheres.size())});
  const Vector3d start(0, 0, 0), target(30, 0, 0);
  for (auto _ : state) {
    planner.reset();
    benchmark::DoNotOptimize(planner.plan(start, target, spheres, 0.0).length);
  }
  state.counters["expansions"] = planner.stats().expansions;
  state.counters["edge_checks"] = planner.stats().edge_checks;
  state.counters["length_m"] = planner.route().length;
  state.counters["search_work"] = static_cast<double>(planner.stats().search_work);
  state.counters["smoothing_work"] = static_cast<double>(planner.stats().smoothing_work);
  state.counters["status"] = static_cast<double>(planner.stats().status);
}

void BM_RoutePlannerFreshPlan(benchmark::State& state) {
  fresh_plans(state, dense_field(static_cast<int>(state.range(0))));
}

void BM_RoutePlannerLargeField(benchmark::State& state) {
  fresh_plans(state, far_grid(static_cast<int>(state.range(0))));
}

// The worst case the work budget is for: a target inside a shell of 64 touching spheres, which
// no route reaches. The search stops at RoutePlannerParams::max_search_work (unbounded, 0.6 s).
void BM_RoutePlannerEnclosedTarget(benchmark::State& state) {
  const int n = 64;
  const std::vector<Sphere> shell = enclosing_shell(n);
  RoutePlanner planner(RoutePlannerParams{.max_spheres = n});
  for (auto _ : state) {
    planner.reset();
    benchmark::DoNotOptimize(planner.plan(Vector3d(20, 0, 0), Vector3d::Zero(), shell, 0.0).length);
  }
  state.counters["edge_checks"] = planner.stats().edge_checks;
  state.counters["search_work"] = static_cast<double>(planner.stats().search_work);
  state.counters["exhausted"] = planner.stats().search_exhausted;
}

// The same enclosure as a flight's steps see it: plan after plan from the same start, without
// a reset. After a search that finds no route, the next no_path_retry (10) plans wait and
// test only the straight segment, so one plan in 11 searches; the time is per plan.
void BM_RoutePlannerEnclosedTargetSteps(benchmark::State& state) {
  const int n = 64;
  const std::vector<Sphere> shell = enclosing_shell(n);
  RoutePlanner planner(RoutePlannerParams{.max_spheres = n});
  long long plans = 0, searches = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(planner.plan(Vector3d(20, 0, 0), Vector3d::Zero(), shell, 0.0).length);
    ++plans;
    if (!planner.stats().search_skipped) ++searches;
  }
  state.counters["searched_fraction"] = plans > 0 ? static_cast<double>(searches) / static_cast<double>(plans) : 0.0;
}

void BM_RoutePlannerReplan(benchmark::State& state) {
  const auto spheres = dense_field(static_cast<int>(state.range(0)));
  RoutePlanner planner(RoutePlannerParams{.inflation = 0.7, .max_spheres = 64});
  const Vector3d target(30, 0, 0);
  planner.plan(Vector3d::Zero(), target, spheres, 0.0);
  int i = 0;
  for (auto _ : state) {
    const Vector3d start(0.01 * (i % 7), 0.01 * (i % 3), 0.0);
    ++i;
    benchmark::DoNotOptimize(planner.plan(start, target, spheres, 0.0).length);
  }
  state.counters["expansions"] = planner.stats().expansions;
}

// scenarios/wall-with-hole.yaml, planned as the simulator plans it (route_planner_params,
// the spheres as the scenario has them, without the run's uncertainty margin): the mission
// plan before the first step (mission_search_work, 4e8 units) finds the hole; a step's plan
// from the start (max_search_work, 1e7) runs out and has no route. The first costs once per
// flight, the second every step in which the kept route has to stand in.
void wall_plans(benchmark::State& state, bool mission) {
  const sidestep::Scenario s =
      sidestep::load_scenario(std::string(SIDESTEP_SOURCE_DIR) + "/scenarios/wall-with-hole.yaml");
  RoutePlanner planner(sidestep::route_planner_params(s));
  const std::span<const Sphere> spheres(s.obstacles);
  for (auto _ : state) {
    planner.reset();
    const sidestep::Route& route =
        mission ? planner.plan_with_budget(s.start_position, s.target_position, spheres, 0.0,
                                           sidestep::mission_search_work(s))
                : planner.plan(s.start_position, s.target_position, spheres, 0.0);
    benchmark::DoNotOptimize(route.length);
  }
  state.counters["search_work"] = static_cast<double>(planner.stats().search_work);
  state.counters["length_m"] = planner.route().length;
  state.counters["status"] = static_cast<double>(planner.stats().status);
}

void BM_RoutePlannerWallMissionPlan(benchmark::State& state) { wall_plans(state, true); }
void BM_RoutePlannerWallStepPlan(benchmark::State& state) { wall_plans(state, false); }

void BM_RoutePlannerReference(benchmark::State& state) {
  const auto spheres = dense_field(10);
  RoutePlanner planner(RoutePlannerParams{.inflation = 0.7, .max_spheres = 64});
  planner.plan(Vector3d::Zero(), Vector3d(30, 0, 0), spheres, 0.0);
  std::vector<Vector3d> refs(21);
  for (auto _ : state) {
    planner.reference(Vector3d(1.0, 0.1, 0.0), 2.0, 0.05, refs);
    benchmark::DoNotOptimize(refs.data());
  }
}

}  // namespace

BENCHMARK(BM_RoutePlannerFreshPlan)->Arg(1)->Arg(10)->Arg(50)->Arg(150)->Arg(400)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_RoutePlannerReplan)->Arg(1)->Arg(10)->Arg(50)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_RoutePlannerLargeField)->Arg(1000)->Arg(10000)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RoutePlannerEnclosedTarget)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RoutePlannerEnclosedTargetSteps)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RoutePlannerWallMissionPlan)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RoutePlannerWallStepPlan)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RoutePlannerReference)->Unit(benchmark::kMicrosecond);
BENCHMARK_MAIN();
