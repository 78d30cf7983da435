name: every_key-1
description: |
  Every key of SPEC 2 set, plus the extensions (guidance, solver.method).
model: thrust_attitude
dt: 0.05
duration: 0.5
start:
  position: [0, -2, 1]
  velocity: [0.2, 0.2, 0.1]
  attitude: [0.1, 0.05]
target:
  position: [2, 10, 5]
  tolerance: 0.2
obstacles:
  - center: [0, 8, 2]
    radius: 2.0
    velocity: [0, 0, 0]
  - {center: [3, 3, 3], radius: 0.5, velocity: [0.1, -0.2, 0]}
safety_margin: 0.5
controller:
  type: nmpc
  horizon: 14
  integrator: rk4
  weights: {position: 3, velocity: 0, input: 0, terminal_position: 10, terminal_velocity: 0}
  input_bounds: {min: [5, -0.35, -0.35], max: [13.5, 0.35, 0.35]}
  solver: {tolerance: 1.0e-5, max_iterations: 500, time_limit: 0.05, method: panoc}
estimator:
  type: ekf
  process_noise: 0.1
  initial_std: {position: 0.5, velocity: 0.5, attitude: 0.1}
  gnss:
    rate: 20.0
    sigma: 0.1
    outages: [[0.1, 0.2]]
    glitches:
      - {start: 0.3, end: 0.4, offset: [3, 0, 0]}
disturbance:
  process_noise: 0.1
  wind: [0.1, 0, 0]
sensing:
  range: 8.0
  sigma: 0.05
guidance: {type: route, speed: 3.0, deceleration: 2.0, max_search_work: 1.0e7, no_path_retry: 10}
simulation: {substeps: 10, seed: 18446744073709551615}
