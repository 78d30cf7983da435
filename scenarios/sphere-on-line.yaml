# Issue 5: the perfectly symmetric case, a sphere centred exactly on the straight line.
name: sphere-on-line
description: >-
  A sphere of radius 1.5 m centred exactly on the straight line from [0, 0, 2] to [0, 12, 2]: a local NMPC alone stalls in front of it; the route planner picks a side and keeps it.
model: thrust_attitude
dt: 0.05                  # s
duration: 20            # s
start:
  position: [0, 0, 2]        # m
  velocity: [0, 0, 0]        # m/s
  attitude: [0, 0]        # roll, pitch [rad]
target:
  position: [0, 12, 2]
  tolerance: 0.2              # m
obstacles:
  - center: [0, 6, 2]
    radius: 1.5
safety_margin: 0.5          # m
controller:
  type: nmpc
  horizon: 20
  integrator: euler
  weights: {position: 3, velocity: 0.3, input: 0.1, terminal_position: 10, terminal_velocity: 1}
  input_bounds:               # [thrust m/s^2, roll ref rad, pitch ref rad]
    min: [5, -0.35, -0.35]
    max: [13.5, 0.35, 0.35]
  solver: {tolerance: 1.0e-5, max_iterations: 500, time_limit: 0.05}
estimator:
  type: ekf
  process_noise: 0.1          # m/s^2
  gnss: {rate: 20.0, sigma: 0.1}
disturbance:
  process_noise: 0.1          # m/s^2
simulation: {substeps: 10, seed: 1}
