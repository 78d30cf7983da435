name: fuzz-tiny-linear
model: double_integrator
dt: 0.2
duration: 2.0
start: {position: [6, 3, 5], velocity: [0.6, 0.7, 0.4]}
target: {position: [0, 0, 0], tolerance: 0.05}
controller:
  type: linear_mpc
  horizon: 8
  integrator: exact
  input_bounds: {min: [-0.7, -0.7, -0.7], max: [0.7, 0.7, 0.7]}
  solver: {max_iterations: 100, time_limit: 0.01}
disturbance: {process_noise: 0.1, wind: [0.1, 0, 0]}
simulation: {substeps: 2}
