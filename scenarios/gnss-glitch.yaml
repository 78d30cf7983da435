# Issue 4: a 20 m GNSS glitch for 2 s while passing a sphere.
name: gnss-glitch
description: >-
  The sphere-across-path flight, but from t = 3 s to 5 s, as it comes round the sphere, every GNSS fix is 20 m off along x: the filter must reject them all and fly on its prediction.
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
  - center: [0.4, 6, 2]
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
  initial_std: {position: 0.5, velocity: 0.5, attitude: 0.02}
  process_noise: 0.1          # m/s^2
  gnss:
    rate: 20.0
    sigma: 0.1
    glitches:
      - {start: 3.0, end: 5.0, offset: [20, 0, 0]}
disturbance:
  process_noise: 0.1          # m/s^2
simulation: {substeps: 10, seed: 1}
