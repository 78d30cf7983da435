# SPEC 3, scenario 1: the seed's linear MPC (section II) on the double integrator.
name: linear-free
description: >-
  Double integrator flown by the linear MPC from [6, 3, 5] to the origin, no obstacles,
  no estimator (the controller sees the true state). Seed section VI.A.1.
model: double_integrator
dt: 0.2                   # s
duration: 60.0            # s, 300 steps
start:
  position: [6, 3, 5]                     # m
  velocity: [0.6241, 0.6791, 0.3955]      # m/s
target:
  position: [0, 0, 0]
  tolerance: 0.05                         # m
controller:
  type: linear_mpc
  horizon: 8
  integrator: euler
  weights: {position: 1, velocity: 1, input: 1, terminal_position: 1, terminal_velocity: 1}
  input_bounds:                           # acceleration [m/s^2]
    min: [-0.7349, -1.9760, -0.0755]
    max: [0.7349, 1.9760, 0.0755]
  solver: {tolerance: 1.0e-5, max_iterations: 500, time_limit: 0.05}
estimator:
  type: none
simulation: {substeps: 10, seed: 1}
