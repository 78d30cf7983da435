// Per-step solve time of the NMPC (thrust_attitude, Euler) replaying a recorded closed-loop
// run: the static-obstacle scenario is flown once by sidestep::simulate with the horizon N
// and M spheres, and then its logged TRUE states are fed, in order, through one
// Nmpc<ThrustAttitude> that warm-starts from step to step as in the loop. Each step is
// timed on its own; the counters are over every step of every replay:
//
//   median_us, p99_us, max_us   per-step wall time of Nmpc::step (us; p99 nearest-rank)
//   cpu_median_us, cpu_p99_us   the same in thread CPU time (what a step costs when other
//                               processes share the cores; the wall figures then include
//                               waiting for one)
//   mean_iterations             inner iterations per step (Gauss-Newton QPs or PANOC
//                               iterations, summed over the ALM rounds)
//   max_violation               worst max_i c_i of a step's plan (m^2; 0 when feasible)
//   unconverged                 steps whose status was not `converged`
//   max_iteration_steps         steps that used up the iteration budget
//   active_steps                steps whose plan touches a keep-out shell (c_i >= -1e-3 m^2)
//   before_arrival_median_us,   the median wall time of the steps before and from the time
//   after_arrival_median_us     the recorded run reached the target (NaN when there are
//                               none; a run that does not end within the target's tolerance
//                               counts every step as before). After arrival the drone holds
//                               the target against the noise: with the seed's zero input
//                               weight each such problem is a bang-bang correction of a few
//                               centimetres. At N = 20 and 40 those steps are most of the
//                               500 and cost 2-3x the flight's (static, N = 20: 0.17 and
//                               0.066 ms on 2026-12-15, 6b23019); at N = 10 the run arrives
//                               only after ~20 s.
//   multi_round_steps,          steps whose solve took more than one ALM round (a
//   multi_round_median_us,      constraint that the shifted multipliers did not settle),
//   multi_round_mean_iterations their median wall time and their mean inner iterations. On
//                               the dynamic-obstacle replay they are the steps where the
//                               sphere sweeps over the hovering drone; they lie above the
//                               median, which the one-round steps after arrival set.
//
// Cases: N in {10, 20, 40} x M in {1, 4, 16} (M = 1 is the seed's sphere; the others are
// added around the path of the seed's run at that N, a third of them reaching into it so
// that their constraints are active, the rest off to the sides), "static-obstacle N=20
// 1 sphere", the seed's scenario exactly but for the horizon (also the seed's own N = 14),
// the seed's dynamic-obstacle scenario at N = 20 and 40, the static N = 20 and dynamic
// N = 20 and 40 states with exact QPs (GaussNewtonParams::qp_tolerance_fraction 0), 16
// spheres at N = 40 without the
// interior QP start (GaussNewtonParams::interior_start_horizon), the static N = 20 states
// with an input weight of 0.01 instead of the seed's 0 (what the steps after arrival cost
// with it), and BM_InteriorStart: the
// static and dynamic seed cases at N in {20, 26, 30, 34, 40} with the interior QP start
// always (interior:1) and never (interior:0), the figures behind its threshold.
//
//   build/bench/bench_nmpc [--benchmark_filter=static-obstacle]
//
// The recording depends on the controller (it flew the run), so a solver change also
// changes the replayed states a little; the summary line printed per case says whether
// the recorded run reached the target without collision.
//
// Not every replayed problem has a solution. In the N = 20, 16-sphere case, 10 consecutive
// steps (steps 7-16, t = 0.35-0.80 s) have no plan that IPOPT can find that keeps stages
// 1..N out of every shell: its least max_i c_i there is 0.050-0.125 m^2 (from 82 starts per
// step; bench/peers/feasibility.py's 7 default starts find the same values). The recorded
// flight has drifted 0.18-0.88 m from the 1-sphere run's path that the spheres were placed
// around, and the first added sphere (0.3 m into its shell on that path) can no longer be
// avoided within the input box. sidestep's plans there come within 1e-4 m^2 of IPOPT's
// least violation; the steps count as unconverged (max_iterations, then the controller's
// fallbacks). To see it (bench/peers/run makes bench/.venv):
//
//   build/bench/peers/peer_cases record /tmp/n20s16.json --case field-16-n20
//   build/bench/peers/peer_cases replay /tmp/n20s16.json /tmp/n20s16-sidestep.json
//   bench/.venv/bin/python bench/peers/feasibility.py /tmp/n20s16.json --steps 5-18
//       --sidestep /tmp/n20s16-sidestep.json        (one command)

#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <limits>
#include <map>
#include <span>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "replay_spheres.hpp"
#include "sidestep/io/scenario_loader.hpp"
#include "sidestep/ocp/nmpc.hpp"
#include "sidestep/sim/closed_loop.hpp"
#include "sidestep/sim/controller_factory.hpp"

namespace {

using sidestep::Nmpc;
using sidestep::NmpcParams;
using sidestep::Scenario;
using sidestep::Sphere;
using sidestep::ThrustAttitude;

/// A seed scenario (scenarios/<name>.yaml), flown as SPEC 1 poses the problem: every stage
/// is pulled to the target (no route guidance), so that the recorded loop solved the
/// problems the replay solves.
Scenario seed_scenario(const std::string& name) {
  Scenario s =
      sidestep::load_scenario(std::string(SIDESTEP_SOURCE_DIR) + "/scenarios/" + name + ".yaml");
  s.guidance.type = sidestep::GuidanceKind::None;
  return s;
}

using sidestep::bench::add_spheres;  // bench/replay_spheres.hpp


struct Recording {
  Scenario scenario;
  std::vector<ThrustAttitude::State> states;  // K true states
  std::vector<double> times;                  // K (s)
  double arrival = std::numeric_limits<double>::infinity();  // time the run reached the target (s)
};

/// Flies the case once (cached per scenario, horizon and sphere count); more than one sphere
/// needs the scenario's own run at that horizon first, for the path the spheres are placed
/// around.
const Recording& recording(const std::string& name, int horizon, int num_spheres) {
  static std::map<std::tuple<std::string, int, int>, Recording> cache;
  const auto key = std::make_tuple(name, horizon, num_spheres);
  if (const auto it = cache.find(key); it != cache.end()) return it->second;
  Recording rec;
  rec.scenario = seed_scenario(name);
  rec.scenario.controller.horizon = horizon;
  if (num_spheres > 1) {
    std::vector<Eigen::Vector3d> path;
    for (const ThrustAttitude::State& x : recording(name, horizon, 1).states) {
      path.push_back(x.head<3>());
    }
    add_spheres(rec.scenario, num_spheres, path);
  }
  const sidestep::RunResult run = sidestep::simulate(rec.scenario);
  for (const sidestep::StepRecord& row : run.log.steps) {
    ThrustAttitude::State x;
    x << row.position, row.velocity, row.attitude;
    rec.states.push_back(x);
    rec.times.push_back(row.t);
  }
  const sidestep::RunSummary& sum = run.summary;
  if (sum.reached && sum.time_to_target) rec.arrival = *sum.time_to_target;
  std::fprintf(stderr,
               "[ recording ] %s N=%d spheres=%d: reached %d (t %.2f s), collision %d, min "
               "clearance %.3f m, closed-loop median %.3f ms p99 %.3f ms, %d steps not "
               "converged\n",
               name.c_str(), horizon, num_spheres, sum.reached ? 1 : 0, sum.time_to_target.value_or(-1.0),
               sum.collision ? 1 : 0, sum.min_clearance.value_or(-1.0), sum.solve_time_ms.median,
               sum.solve_time_ms.p99, sum.steps_not_converged);
  return cache.emplace(key, std::move(rec)).first->second;
}

/// CPU time of this thread (s): unlike the wall clock, it does not count the time the
/// thread waits for a core, which on a loaded machine is most of a step's wall time.
double thread_cpu_seconds() {
  timespec now{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &now);
  return static_cast<double>(now.tv_sec) + 1e-9 * static_cast<double>(now.tv_nsec);
}

double percentile(std::vector<double> values, double q) {  // nearest rank, as summary.cpp
  std::sort(values.begin(), values.end());
  const double rank = std::ceil(q * static_cast<double>(values.size()));
  const std::size_t index = static_cast<std::size_t>(std::max(rank, 1.0)) - 1;
  return values[std::min(index, values.size() - 1)];
}

// interior_start_horizon: GaussNewtonParams's (INT_MAX: never the interior QP start).
// input_weight: the replay's weight on (u - u_ref) when >= 0 (the recording keeps the
// scenario's); < 0, the scenario's.
void replay(benchmark::State& state, int horizon, int num_spheres,
            sidestep::InnerMethod method = sidestep::InnerMethod::GaussNewton,
            const char* scenario = "static-obstacle",
            int interior_start_horizon = sidestep::GaussNewtonParams{}.interior_start_horizon,
            double input_weight = -1.0,
            double qp_tolerance_fraction = sidestep::GaussNewtonParams{}.qp_tolerance_fraction) {
  const Recording& rec = recording(scenario, horizon, num_spheres);
  const Scenario& s = rec.scenario;
  NmpcParams params = sidestep::nmpc_params(s);
  params.method = method;
  params.alm.gauss_newton.interior_start_horizon = interior_start_horizon;
  params.alm.gauss_newton.qp_tolerance_fraction = qp_tolerance_fraction;
  if (input_weight >= 0.0) params.weights.input = input_weight;
  Nmpc<ThrustAttitude> controller(ThrustAttitude{}, params);
  const std::span<const Sphere> spheres(s.obstacles);

  std::vector<double> step_us, step_cpu_us, before_arrival_us, after_arrival_us;
  // Steps whose solve took more than one ALM round (a constraint the shifted multipliers did
  // not settle), and their times and QPs (Gauss-Newton) or PANOC iterations.
  std::vector<double> multi_round_us;
  double multi_round_iterations = 0.0;
  step_us.reserve(rec.states.size() * 8);
  multi_round_us.reserve(rec.states.size() * 8);
  step_cpu_us.reserve(rec.states.size() * 8);
  before_arrival_us.reserve(rec.states.size() * 8);
  after_arrival_us.reserve(rec.states.size() * 8);
  Eigen::VectorXd constraints(controller.problem().max_constraints());
  double iterations = 0.0, max_violation = 0.0;
  int unconverged = 0, budget_steps = 0, active_steps = 0;
  for (auto _ : state) {
    controller.reset();  // every replay flies the same sequence from a cold start
    double replay_seconds = 0.0;
    for (std::size_t k = 0; k < rec.states.size(); ++k) {
      const double cpu_started = thread_cpu_seconds();
      const auto started = std::chrono::steady_clock::now();
      const sidestep::ControlCommand command =
          controller.step(rec.states[k], rec.times[k], s.target_position, spheres);
      const auto finished = std::chrono::steady_clock::now();
      step_cpu_us.push_back(1e6 * (thread_cpu_seconds() - cpu_started));
      const double seconds = std::chrono::duration<double>(finished - started).count();
      benchmark::DoNotOptimize(command.u.data());
      replay_seconds += seconds;
      step_us.push_back(1e6 * seconds);
      (rec.times[k] < rec.arrival ? before_arrival_us : after_arrival_us).push_back(1e6 * seconds);
      iterations += command.iterations;
      if (controller.last_stats().outer_iterations > 1) {
        multi_round_us.push_back(1e6 * seconds);
        multi_round_iterations += command.iterations;
      }
      max_violation = std::max(max_violation, command.constraint_violation);
      if (command.status != sidestep::SolverStatus::Converged) ++unconverged;
      if (command.status == sidestep::SolverStatus::MaxIterations) ++budget_steps;
      // Not timed: does the plan touch a keep-out shell (c_i within 1e-3 m^2 of 0)?
      auto c = constraints.head(controller.problem().num_constraints());
      controller.problem().constraints(controller.planned_inputs(), c);
      if (c.size() > 0 && c.maxCoeff() >= -1e-3) ++active_steps;
    }
    state.SetIterationTime(replay_seconds);
  }
  const double steps = static_cast<double>(step_us.size());
  state.counters["median_us"] = percentile(step_us, 0.5);
  state.counters["p99_us"] = percentile(step_us, 0.99);
  state.counters["max_us"] = *std::max_element(step_us.begin(), step_us.end());
  state.counters["cpu_median_us"] = percentile(step_cpu_us, 0.5);
  state.counters["cpu_p99_us"] = percentile(step_cpu_us, 0.99);
  state.counters["mean_iterations"] = iterations / steps;
  state.counters["max_violation"] = max_violation;
  state.counters["unconverged"] = unconverged / static_cast<double>(state.iterations());
  state.counters["max_iteration_steps"] = budget_steps / static_cast<double>(state.iterations());
  state.counters["active_steps"] = active_steps / static_cast<double>(state.iterations());
  const double nan = std::numeric_limits<double>::quiet_NaN();
  state.counters["before_arrival_median_us"] =
      before_arrival_us.empty() ? nan : percentile(before_arrival_us, 0.5);
  state.counters["after_arrival_median_us"] =
      after_arrival_us.empty() ? nan : percentile(after_arrival_us, 0.5);
  const double multi_round_steps = static_cast<double>(multi_round_us.size());
  state.counters["multi_round_steps"] = multi_round_steps / static_cast<double>(state.iterations());
  state.counters["multi_round_median_us"] =
      multi_round_us.empty() ? nan : percentile(multi_round_us, 0.5);
  state.counters["multi_round_mean_iterations"] =
      multi_round_us.empty() ? nan : multi_round_iterations / multi_round_steps;
}

void BM_Replay(benchmark::State& state) {
  replay(state, static_cast<int>(state.range(0)), static_cast<int>(state.range(1)));
}

// Args: {N, spheres}. A replay is 500 steps; a few replays per case keep the run short.
BENCHMARK(BM_Replay)
    ->ArgNames({"N", "spheres"})
    ->ArgsProduct({{10, 20, 40}, {1, 4, 16}})
    ->UseManualTime()
    ->Iterations(3)
    ->Unit(benchmark::kMillisecond);

BENCHMARK_CAPTURE(replay, static-obstacle N=20 1 sphere, 20, 1)
    ->UseManualTime()
    ->Iterations(5)
    ->Unit(benchmark::kMillisecond);
// The same problems with PANOC as the ALM's inner solver (the method before Gauss-Newton).
BENCHMARK_CAPTURE(replay, static-obstacle N=20 1 sphere PANOC, 20, 1,
                  sidestep::InnerMethod::Panoc)
    ->UseManualTime()
    ->Iterations(3)
    ->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(replay, static-obstacle N=14 1 sphere (seed horizon), 14, 1)
    ->UseManualTime()
    ->Iterations(5)
    ->Unit(benchmark::kMillisecond);
// The seed's moving sphere (it crosses the path; the constraints stay active for seconds).
BENCHMARK_CAPTURE(replay, dynamic-obstacle N=20, 20, 1, sidestep::InnerMethod::GaussNewton,
                  "dynamic-obstacle")
    ->UseManualTime()
    ->Iterations(3)
    ->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(replay, dynamic-obstacle N=40, 40, 1, sidestep::InnerMethod::GaussNewton,
                  "dynamic-obstacle")
    ->UseManualTime()
    ->Iterations(3)
    ->Unit(benchmark::kMillisecond);
// The QPs solved exactly (GaussNewtonParams::qp_tolerance_fraction 0) instead of to the
// solve's tolerance, on the same recorded states as the rows without "exact QPs"
// (solver/gauss_newton.hpp has the measurements).
BENCHMARK_CAPTURE(replay, static-obstacle N=20 1 sphere exact QPs, 20, 1,
                  sidestep::InnerMethod::GaussNewton, "static-obstacle",
                  sidestep::GaussNewtonParams{}.interior_start_horizon, -1.0, 0.0)
    ->UseManualTime()
    ->Iterations(5)
    ->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(replay, dynamic-obstacle N=20 exact QPs, 20, 1,
                  sidestep::InnerMethod::GaussNewton, "dynamic-obstacle",
                  sidestep::GaussNewtonParams{}.interior_start_horizon, -1.0, 0.0)
    ->UseManualTime()
    ->Iterations(3)
    ->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(replay, dynamic-obstacle N=40 exact QPs, 40, 1,
                  sidestep::InnerMethod::GaussNewton, "dynamic-obstacle",
                  sidestep::GaussNewtonParams{}.interior_start_horizon, -1.0, 0.0)
    ->UseManualTime()
    ->Iterations(3)
    ->Unit(benchmark::kMillisecond);
// Without the interior QP start (GaussNewtonParams::interior_start_horizon), against the
// BM_Replay/N:40/spheres:16 row.
constexpr int kNever = std::numeric_limits<int>::max();
BENCHMARK_CAPTURE(replay, 16 spheres N=40 no interior start, 40, 16,
                  sidestep::InnerMethod::GaussNewton, "static-obstacle", kNever)
    ->UseManualTime()
    ->Iterations(3)
    ->Unit(benchmark::kMillisecond);

// The seed's recorded states with an input weight of 0.01 instead of its 0 (a different
// problem, not a setting to compare with the peers): the cost of the steps after arrival is
// the zero weight's. With it each of them is a bang-bang correction whose switching times
// move with every new state, and whose nearly free late inputs (with Euler, u_{N-1} and the
// angle setpoints of u_{N-2} reach no weighted state) make Newton's model indefinite and
// its last iterations linear; with 0.01 they cost what the flight's steps cost. Measured
// (this row against the N = 20 1-sphere one, e2502bd, 2026-12-22 16:51 UTC, one run, the
// VM shared with a build): after-arrival median 186 -> 47 us, median 149 -> 48 us, QPs per
// step 5.52 -> 3.72, both converged on every step.
BENCHMARK_CAPTURE(replay, static-obstacle N=20 1 sphere input weight 0.01, 20, 1,
                  sidestep::InnerMethod::GaussNewton, "static-obstacle",
                  sidestep::GaussNewtonParams{}.interior_start_horizon, 0.01)
    ->UseManualTime()
    ->Iterations(5)
    ->Unit(benchmark::kMillisecond);

// Args: {N, dynamic (0: static-obstacle, 1: dynamic-obstacle), interior (1: the interior QP
// start at every N, 0: never)}.
void BM_InteriorStart(benchmark::State& state) {
  replay(state, static_cast<int>(state.range(0)), 1, sidestep::InnerMethod::GaussNewton,
         state.range(1) != 0 ? "dynamic-obstacle" : "static-obstacle",
         state.range(2) != 0 ? 1 : kNever);
}
BENCHMARK(BM_InteriorStart)
    ->ArgNames({"N", "dynamic", "interior"})
    ->ArgsProduct({{20, 26, 30, 34, 40}, {0, 1}, {0, 1}})
    ->UseManualTime()
    ->Iterations(3)
    ->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
