# Beyond the seed: moving spheres known only through noisy detections within 5 m.
name: sensed-moving
description: >-
  The three moving spheres of moving-spheres, seen only within 5 m with 5 cm noise; their velocities come from the tracker.
model: thrust_attitude
dt: 0.05                  # s
duration: 25            # s
start:
  position: [0, 0, 2]        # m
  velocity: [0, 0, 0]        # m/s
  attitude: [0, 0]        # roll, pitch [rad]
target:
  position: [0, 15, 3]
  tolerance: 0.2              # m
obstacles:
  - center: [-5, 5, 2]
    radius: 1.0
    velocity: [0.8, 0, 0]
  - center: [5, 9, 2.5]
    radius: 1.2
    velocity: [-0.6, 0, 0.05]
  - center: [0, 13, -3]
    radius: 1.0
    velocity: [0, 0, 0.6]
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
sensing: {range: 5.0, sigma: 0.05}   # m
simulation: {substeps: 10, seed: 1}
