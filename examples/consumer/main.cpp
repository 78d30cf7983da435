// Flies the seed's linear case from an in-memory scenario through the installed library.
#include <cstdio>

#include "sidestep/io/scenario_loader.hpp"
#include "sidestep/sim/closed_loop.hpp"

int main() {
  const sidestep::Scenario scenario = sidestep::parse_scenario(R"(
name: consumer
model: double_integrator
dt: 0.2
duration: 60
start: {position: [6, 3, 5], velocity: [0.6241, 0.6791, 0.3955]}
target: {position: [0, 0, 0], tolerance: 0.05}
controller:
  type: linear_mpc
  horizon: 8
  weights: {position: 1, velocity: 1, input: 1, terminal_position: 1, terminal_velocity: 1}
  input_bounds: {min: [-0.7349, -1.9760, -0.0755], max: [0.7349, 1.9760, 0.0755]}
)");
  const sidestep::RunResult result = sidestep::simulate(scenario);
  std::printf("reached=%d final_error=%.4f steps=%d\n", result.summary.reached ? 1 : 0,
              result.summary.final_position_error, result.summary.steps);
  return result.summary.reached ? 0 : 1;
}
