// One augmented_cost_gradient (forward simulation + adjoint sweep) of the NMPC problem,
// thrust_attitude / Euler, over the horizon N and the number of spheres: the inner loop of
// PANOC. Also the cost-only evaluation PANOC's line search calls.
//
//   build/bench/bench_nmpc_problem [--benchmark_filter=Gradient]

#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <algorithm>
#include <random>
#include <vector>

#include "sidestep/ocp/nmpc_problem.hpp"

namespace {

using sidestep::NmpcProblem;
using sidestep::ThrustAttitude;

/// The static-obstacle scenario's problem with `num_spheres` spheres strewn along the way
/// from the start to the target, so that a mix of constraints is active (y + rho c > 0).
struct Setup {
  NmpcProblem<ThrustAttitude> problem;
  Eigen::VectorXd z;
  Eigen::VectorXd y;
  Eigen::VectorXd gradient;

  Setup(int horizon, int num_spheres)
      : problem(sidestep::DiscreteModel<ThrustAttitude>(ThrustAttitude{},
                                                        sidestep::Integrator::Euler, 0.05),
                horizon, weights(), Eigen::Vector3d(5.0, -0.35, -0.35),
                Eigen::Vector3d(13.5, 0.35, 0.35), num_spheres) {
    std::mt19937 rng(1);
    std::uniform_real_distribution<double> unit(0.0, 1.0);
    ThrustAttitude::State x0;
    x0 << 0.0, -2.0, 1.0, 0.2, 0.2, 0.1, 1.0, 0.5;
    problem.set_initial_state(x0);
    problem.set_reference(Eigen::Vector3d(2.0, 10.0, 5.0));

    const Eigen::VectorXd& lo = problem.lower_bounds();
    const Eigen::VectorXd& hi = problem.upper_bounds();
    z.resize(problem.num_variables());
    for (int i = 0; i < z.size(); ++i) z(i) = lo(i) + unit(rng) * (hi(i) - lo(i));

    // Spheres near the predicted path: every other one reaches into it.
    problem.cost(z);
    const auto x = problem.predicted_states();
    std::vector<sidestep::Sphere> spheres(num_spheres);
    for (int j = 0; j < num_spheres; ++j) {
      const int stage = 1 + (j * (horizon - 1)) / std::max(num_spheres - 1, 1);
      spheres[j].center = x[stage].head<3>() + Eigen::Vector3d(0.3, 0.0, 0.0);
      spheres[j].velocity = Eigen::Vector3d(0.0, 0.1 * j, 0.0);
      spheres[j].radius = (j % 2 == 0) ? 0.4 : 0.1;
    }
    problem.set_obstacles(spheres, 0.0, 0.05);
    y = Eigen::VectorXd::Constant(problem.num_constraints(), 0.5);
    gradient.resize(problem.num_variables());
  }

  static sidestep::CostWeights weights() {
    sidestep::CostWeights w;
    w.position = 3.0;
    w.terminal_position = 10.0;
    return w;
  }
};

void BM_AugmentedCostGradient(benchmark::State& state) {
  Setup setup(static_cast<int>(state.range(0)), static_cast<int>(state.range(1)));
  for (auto _ : state) {
    benchmark::DoNotOptimize(
        setup.problem.augmented_cost_gradient(setup.z, setup.y, 10.0, setup.gradient));
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations());
}

void BM_AugmentedCost(benchmark::State& state) {
  Setup setup(static_cast<int>(state.range(0)), static_cast<int>(state.range(1)));
  for (auto _ : state) {
    benchmark::DoNotOptimize(setup.problem.augmented_cost(setup.z, setup.y, 10.0));
  }
  state.SetItemsProcessed(state.iterations());
}

// Args: {N, spheres}.
BENCHMARK(BM_AugmentedCostGradient)->ArgsProduct({{10, 20, 40}, {1, 4, 16}});
BENCHMARK(BM_AugmentedCost)->ArgsProduct({{10, 20, 40}, {1, 4, 16}});

}  // namespace

BENCHMARK_MAIN();
