# SPEC 3, scenario 2: the seed's nonlinear MPC (section III) with no obstacle.
name: nonlinear-free
description: >-
  Thrust-attitude UAV flown by the NMPC from a tilted start at [0, -2, 1] to [2, 10, 5],
  no obstacles; EKF on 20 Hz GNSS fixes. Seed section VI.A.2.
model: thrust_attitude
dt: 0.05                  # s
duration: 25.0            # s, 500 steps
start:
  position: [0, -2, 1]        # m
  velocity: [0.2, 0.2, 0.1]   # m/s
  attitude: [1.0, 0.5]        # roll, pitch [rad]
target:
  position: [2, 10, 5]
  tolerance: 0.2              # m
controller:
  type: nmpc
  horizon: 14
  integrator: euler
  weights: {position: 3, velocity: 0, input: 0, terminal_position: 10, terminal_velocity: 0}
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
