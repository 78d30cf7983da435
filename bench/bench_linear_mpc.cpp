// One linear MPC step (LinearMpc::solve: shifted warm start + BoxLqSolver to KKT 1e-10) on
// the seed's linear-free scenario at N = 8 (the seed's) and N = 50. The states replayed are
// those of the closed-loop run with that horizon (sidestep::simulate), in order, so every
// warm start is the one the real loop gets; after the last state the sequence restarts
// cold, as a new flight would. Besides Google Benchmark's mean time per step, each run
// times every step on its own and reports the median, p90, p99 and max over all steps
// (counters *_us), and the mean Newton steps per solve.
//
//   build/bench/bench_linear_mpc --benchmark_repetitions=5 --benchmark_report_aggregates_only=true

#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cstddef>
#include <string>
#include <vector>

#include "sidestep/io/scenario_loader.hpp"
#include "sidestep/ocp/linear_mpc.hpp"
#include "sidestep/sim/closed_loop.hpp"

namespace {

using sidestep::LinearMpc;

struct Replay {
  sidestep::LinearMpcParams params;
  Eigen::Vector3d target;
  std::vector<LinearMpc::State> states;  // true state at every step of the run
};

Replay linear_free_replay(int horizon) {
  sidestep::Scenario s =
      sidestep::load_scenario(std::string(SIDESTEP_SOURCE_DIR) + "/scenarios/linear-free.yaml");
  s.controller.horizon = horizon;
  const sidestep::RunResult run = sidestep::simulate(s);
  Replay replay;
  // As src/sim/controller_factory.cpp builds it.
  replay.params.horizon = horizon;
  replay.params.sample_time = s.dt;
  replay.params.integrator = s.controller.integrator;
  replay.params.weights = s.controller.weights;
  replay.params.input_min = s.controller.input_min;
  replay.params.input_max = s.controller.input_max;
  replay.target = s.target_position;
  for (const sidestep::StepRecord& row : run.log.steps) {
    LinearMpc::State x;
    x << row.position, row.velocity;
    replay.states.push_back(x);
  }
  return replay;
}

double percentile(std::vector<double> sorted, double fraction) {
  std::sort(sorted.begin(), sorted.end());
  const auto index = static_cast<std::size_t>(fraction * static_cast<double>(sorted.size() - 1) + 0.5);
  return sorted[std::min(index, sorted.size() - 1)];
}

void BM_LinearMpcStep(benchmark::State& state) {
  const Replay replay = linear_free_replay(static_cast<int>(state.range(0)));
  LinearMpc mpc(replay.params);
  std::vector<double> step_us;
  step_us.reserve(1 << 20);
  std::size_t next = 0;
  long newton_steps = 0, not_converged = 0;
  for (auto _ : state) {
    if (next == replay.states.size()) {
      next = 0;
      mpc.reset();
    }
    const auto start = std::chrono::steady_clock::now();
    const LinearMpc::Result result = mpc.solve(replay.states[next], replay.target);
    const auto stop = std::chrono::steady_clock::now();
    benchmark::DoNotOptimize(result.u.data());
    if (step_us.size() < step_us.capacity()) {
      step_us.push_back(std::chrono::duration<double, std::micro>(stop - start).count());
    }
    newton_steps += result.iterations;
    not_converged += result.status == sidestep::SolverStatus::Converged ? 0 : 1;
    ++next;
  }
  if (step_us.empty()) return;
  state.counters["median_us"] = percentile(step_us, 0.5);
  state.counters["p90_us"] = percentile(step_us, 0.9);
  state.counters["p99_us"] = percentile(step_us, 0.99);
  state.counters["max_us"] = *std::max_element(step_us.begin(), step_us.end());
  state.counters["newton_steps"] =
      static_cast<double>(newton_steps) / static_cast<double>(state.iterations());
  state.counters["not_converged"] = static_cast<double>(not_converged);
}
BENCHMARK(BM_LinearMpcStep)->Arg(8)->Arg(50)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
