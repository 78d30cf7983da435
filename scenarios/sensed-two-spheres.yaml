# Issue 4: two spheres on the path, each seen only within 5 m.
name: sensed-two-spheres
description: >-
  Two spheres sit on the straight line from [0, 0, 2] to [0, 16, 2]; the drone sees each only once its surface is within 5 m (5 cm noise) and must pass both.
model: thrust_attitude
dt: 0.05                  # s
duration: 25            # s
start:
  position: [0, 0, 2]        # m
  velocity: [0, 0, 0]        # m/s
  attitude: [0, 0]        # roll, pitch [rad]
target:
  position: [0, 16, 2]
  tolerance: 0.2              # m
obstacles:
  - center: [0.3, 5, 2]
    radius: 1.0
  - center: [-0.3, 11, 2.2]
    radius: 1.2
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
