# Beyond the seed: the five-sphere field, but each sphere is known only once seen (4 m range).
name: sensed-field
description: >-
  The five spheres of sphere-field, seen only within 4 m of their surface with 5 cm noise and tracked; the controller avoids the tracks, not the truth.
model: thrust_attitude
dt: 0.05                  # s
duration: 25            # s
start:
  position: [0, 0, 2]        # m
  velocity: [0, 0, 0]        # m/s
  attitude: [0, 0]        # roll, pitch [rad]
target:
  position: [3, 15, 3]
  tolerance: 0.2              # m
obstacles:
  - center: [0.5, 4, 2]
    radius: 1.0
  - center: [3, 7, 2.5]
    radius: 1.2
  - center: [-1, 9, 3]
    radius: 1.0
  - center: [2, 11.5, 3.5]
    radius: 0.8
  - center: [4.5, 12, 2]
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
sensing: {range: 4.0, sigma: 0.05}   # m
simulation: {substeps: 10, seed: 1}
