# Beyond the seed: a wall of 221 spheres across the path with one hole, off the line. The
# spheres (radius 0.5 m) stand on a 15 x 15 grid of spacing 0.8 m in the plane x = 15, y and z
# from -5.6 to 5.6 m; the four about [15, 4.4, 0.4] are left out. Their keep-out shells (0.6
# m) overlap, so the hole is the one way through; round the wall's edge is longer. A step's
# route search (the default budget, 1e7 units: 18 ms here) runs out in this field; the
# mission plan before the first step (up to 40 times that budget) finds the hole with 1.1e8
# units in 0.25 s (bench/bench_route_planner --benchmark_filter=Wall), and the steps keep its
# route. Without the mission plan the drone stopped at the wall, 15 m short of the target.
name: wall-with-hole
description: >-
  A wall of 221 spheres of radius 0.5 m across the path from [0, 0, 0] to [30, 0, 0], with
  one hole 4.4 m off the line; NMPC with route guidance, N = 20; EKF on 20 Hz GNSS fixes.
model: thrust_attitude
dt: 0.05                  # s
duration: 20.0            # s, 400 steps
start:
  position: [0, 0, 0]         # m
  velocity: [0, 0, 0]         # m/s
  attitude: [0, 0]            # roll, pitch [rad]
target:
  position: [30, 0, 0]
  tolerance: 0.2              # m
obstacles:                    # centres [m], radii [m]
  - {center: [15, -5.6, -5.6], radius: 0.5}
  - {center: [15, -5.6, -4.8], radius: 0.5}
  - {center: [15, -5.6, -4.0], radius: 0.5}
  - {center: [15, -5.6, -3.2], radius: 0.5}
  - {center: [15, -5.6, -2.4], radius: 0.5}
  - {center: [15, -5.6, -1.6], radius: 0.5}
  - {center: [15, -5.6, -0.8], radius: 0.5}
  - {center: [15, -5.6, 0.0], radius: 0.5}
  - {center: [15, -5.6, 0.8], radius: 0.5}
  - {center: [15, -5.6, 1.6], radius: 0.5}
  - {center: [15, -5.6, 2.4], radius: 0.5}
  - {center: [15, -5.6, 3.2], radius: 0.5}
  - {center: [15, -5.6, 4.0], radius: 0.5}
  - {center: [15, -5.6, 4.8], radius: 0.5}
  - {center: [15, -5.6, 5.6], radius: 0.5}
  - {center: [15, -4.8, -5.6], radius: 0.5}
  - {center: [15, -4.8, -4.8], radius: 0.5}
  - {center: [15, -4.8, -4.0], radius: 0.5}
  - {center: [15, -4.8, -3.2], radius: 0.5}
  - {center: [15, -4.8, -2.4], radius: 0.5}
  - {center: [15, -4.8, -1.6], radius: 0.5}
  - {center: [15, -4.8, -0.8], radius: 0.5}
  - {center: [15, -4.8, 0.0], radius: 0.5}
  - {center: [15, -4.8, 0.8], radius: 0.5}
  - {center: [15, -4.8, 1.6], radius: 0.5}
  - {center: [15, -4.8, 2.4], radius: 0.5}
  - {center: [15, -4.8, 3.2], radius: 0.5}
  - {center: [15, -4.8, 4.0], radius: 0.5}
  - {center: [15, -4.8, 4.8], radius: 0.5}
  - {center: [15, -4.8, 5.6], radius: 0.5}
  - {center: [15, -4.0, -5.6], radius: 0.5}
  - {center: [15, -4.0, -4.8], radius: 0.5}
  - {center: [15, -4.0, -4.0], radius: 0.5}
  - {center: [15, -4.0, -3.2], radius: 0.5}
  - {center: [15, -4.0, -2.4], radius: 0.5}
  - {center: [15, -4.0, -1.6], radius: 0.5}
  - {center: [15, -4.0, -0.8], radius: 0.5}
  - {center: [15, -4.0, 0.0], radius: 0.5}
  - {center: [15, -4.0, 0.8], radius: 0.5}
  - {center: [15, -4.0, 1.6], radius: 0.5}
  - {center: [15, -4.0, 2.4], radius: 0.5}
  - {center: [15, -4.0, 3.2], radius: 0.5}
  - {center: [15, -4.0, 4.0], radius: 0.5}
  - {center: [15, -4.0, 4.8], radius: 0.5}
  - {center: [15, -4.0, 5.6], radius: 0.5}
  - {center: [15, -3.2, -5.6], radius: 0.5}
  - {center: [15, -3.2, -4.8], radius: 0.5}
  - {center: [15, -3.2, -4.0], radius: 0.5}
  - {center: [15, -3.2, -3.2], radius: 0.5}
  - {center: [15, -3.2, -2.4], radius: 0.5}
  - {center: [15, -3.2, -1.6], radius: 0.5}
  - {center: [15, -3.2, -0.8], radius: 0.5}
  - {center: [15, -3.2, 0.0], radius: 0.5}
  - {center: [15, -3.2, 0.8], radius: 0.5}
  - {center: [15, -3.2, 1.6], radius: 0.5}
  - {center: [15, -3.2, 2.4], radius: 0.5}
  - {center: [15, -3.2, 3.2], radius: 0.5}
  - {center: [15, -3.2, 4.0], radius: 0.5}
  - {center: [15, -3.2, 4.8], radius: 0.5}
  - {center: [15, -3.2, 5.6], radius: 0.5}
  - {center: [15, -2.4, -5.6], radius: 0.5}
  - {center: [15, -2.4, -4.8], radius: 0.5}
  - {center: [15, -2.4, -4.0], radius: 0.5}
  - {center: [15, -2.4, -3.2], radius: 0.5}
  - {center: [15, -2.4, -2.4], radius: 0.5}
  - {center: [15, -2.4, -1.6], radius: 0.5}
  - {center: [15, -2.4, -0.8], radius: 0.5}
  - {center: [15, -2.4, 0.0], radius: 0.5}
  - {center: [15, -2.4, 0.8], radius: 0.5}
  - {center: [15, -2.4, 1.6], radius: 0.5}
  - {center: [15, -2.4, 2.4], radius: 0.5}
  - {center: [15, -2.4, 3.2], radius: 0.5}
  - {center: [15, -2.4, 4.0], radius: 0.5}
  - {center: [15, -2.4, 4.8], radius: 0.5}
  - {center: [15, -2.4, 5.6], radius: 0.5}
  - {center: [15, -1.6, -5.6], radius: 0.5}
  - {center: [15, -1.6, -4.8], radius: 0.5}
  - {center: [15, -1.6, -4.0], radius: 0.5}
  - {center: [15, -1.6, -3.2], radius: 0.5}
  - {center: [15, -1.6, -2.4], radius: 0.5}
  - {center: [15, -1.6, -1.6], radius: 0.5}
  - {center: [15, -1.6, -0.8], radius: 0.5}
  - {center: [15, -1.6, 0.0], radius: 0.5}
  - {center: [15, -1.6, 0.8], radius: 0.5}
  - {center: [15, -1.6, 1.6], radius: 0.5}
  - {center: [15, -1.6, 2.4], radius: 0.5}
  - {center: [15, -1.6, 3.2], radius: 0.5}
  - {center: [15, -1.6, 4.0], radius: 0.5}
  - {center: [15, -1.6, 4.8], radius: 0.5}
  - {center: [15, -1.6, 5.6], radius: 0.5}
  - {center: [15, -0.8, -5.6], radius: 0.5}
  - {center: [15, -0.8, -4.8], radius: 0.5}
  - {center: [15, -0.8, -4.0], radius: 0.5}
  - {center: [15, -0.8, -3.2], radius: 0.5}
  - {center: [15, -0.8, -2.4], radius: 0.5}
  - {center: [15, -0.8, -1.6], radius: 0.5}
  - {center: [15, -0.8, -0.8], radius: 0.5}
  - {center: [15, -0.8, 0.0], radius: 0.5}
  - {center: [15, -0.8, 0.8], radius: 0.5}
  - {center: [15, -0.8, 1.6], radius: 0.5}
  - {center: [15, -0.8, 2.4], radius: 0.5}
  - {center: [15, -0.8, 3.2], radius: 0.5}
  - {center: [15, -0.8, 4.0], radius: 0.5}
  - {center: [15, -0.8, 4.8], radius: 0.5}
  - {center: [15, -0.8, 5.6], radius: 0.5}
  - {center: [15, 0.0, -5.6], radius: 0.5}
  - {center: [15, 0.0, -4.8], radius: 0.5}
  - {center: [15, 0.0, -4.0], radius: 0.5}
  - {center: [15, 0.0, -3.2], radius: 0.5}
  - {center: [15, 0.0, -2.4], radius: 0.5}
  - {center: [15, 0.0, -1.6], radius: 0.5}
  - {center: [15, 0.0, -0.8], radius: 0.5}
  - {center: [15, 0.0, 0.0], radius: 0.5}
  - {center: [15, 0.0, 0.8], radius: 0.5}
  - {center: [15, 0.0, 1.6], radius: 0.5}
  - {center: [15, 0.0, 2.4], radius: 0.5}
  - {center: [15, 0.0, 3.2], radius: 0.5}
  - {center: [15, 0.0, 4.0], radius: 0.5}
  - {center: [15, 0.0, 4.8], radius: 0.5}
  - {center: [15, 0.0, 5.6], radius: 0.5}
  - {center: [15, 0.8, -5.6], radius: 0.5}
  - {center: [15, 0.8, -4.8], radius: 0.5}
  - {center: [15, 0.8, -4.0], radius: 0.5}
  - {center: [15, 0.8, -3.2], radius: 0.5}
  - {center: [15, 0.8, -2.4], radius: 0.5}
  - {center: [15, 0.8, -1.6], radius: 0.5}
  - {center: [15, 0.8, -0.8], radius: 0.5}
  - {center: [15, 0.8, 0.0], radius: 0.5}
  - {center: [15, 0.8, 0.8], radius: 0.5}
  - {center: [15, 0.8, 1.6], radius: 0.5}
  - {center: [15, 0.8, 2.4], radius: 0.5}
  - {center: [15, 0.8, 3.2], radius: 0.5}
  - {center: [15, 0.8, 4.0], radius: 0.5}
  - {center: [15, 0.8, 4.8], radius: 0.5}
  - {center: [15, 0.8, 5.6], radius: 0.5}
  - {center: [15, 1.6, -5.6], radius: 0.5}
  - {center: [15, 1.6, -4.8], radius: 0.5}
  - {center: [15, 1.6, -4.0], radius: 0.5}
  - {center: [15, 1.6, -3.2], radius: 0.5}
  - {center: [15, 1.6, -2.4], radius: 0.5}
  - {center: [15, 1.6, -1.6], radius: 0.5}
  - {center: [15, 1.6, -0.8], radius: 0.5}
  - {center: [15, 1.6, 0.0], radius: 0.5}
  - {center: [15, 1.6, 0.8], radius: 0.5}
  - {center: [15, 1.6, 1.6], radius: 0.5}
  - {center: [15, 1.6, 2.4], radius: 0.5}
  - {center: [15, 1.6, 3.2], radius: 0.5}
  - {center: [15, 1.6, 4.0], radius: 0.5}
  - {center: [15, 1.6, 4.8], radius: 0.5}
  - {center: [15, 1.6, 5.6], radius: 0.5}
  - {center: [15, 2.4, -5.6], radius: 0.5}
  - {center: [15, 2.4, -4.8], radius: 0.5}
  - {center: [15, 2.4, -4.0], radius: 0.5}
  - {center: [15, 2.4, -3.2], radius: 0.5}
  - {center: [15, 2.4, -2.4], radius: 0.5}
  - {center: [15, 2.4, -1.6], radius: 0.5}
  - {center: [15, 2.4, -0.8], radius: 0.5}
  - {center: [15, 2.4, 0.0], radius: 0.5}
  - {center: [15, 2.4, 0.8], radius: 0.5}
  - {center: [15, 2.4, 1.6], radius: 0.5}
  - {center: [15, 2.4, 2.4], radius: 0.5}
  - {center: [15, 2.4, 3.2], radius: 0.5}
  - {center: [15, 2.4, 4.0], radius: 0.5}
  - {center: [15, 2.4, 4.8], radius: 0.5}
  - {center: [15, 2.4, 5.6], radius: 0.5}
  - {center: [15, 3.2, -5.6], radius: 0.5}
  - {center: [15, 3.2, -4.8], radius: 0.5}
  - {center: [15, 3.2, -4.0], radius: 0.5}
  - {center: [15, 3.2, -3.2], radius: 0.5}
  - {center: [15, 3.2, -2.4], radius: 0.5}
  - {center: [15, 3.2, -1.6], radius: 0.5}
  - {center: [15, 3.2, -0.8], radius: 0.5}
  - {center: [15, 3.2, 0.0], radius: 0.5}
  - {center: [15, 3.2, 0.8], radius: 0.5}
  - {center: [15, 3.2, 1.6], radius: 0.5}
  - {center: [15, 3.2, 2.4], radius: 0.5}
  - {center: [15, 3.2, 3.2], radius: 0.5}
  - {center: [15, 3.2, 4.0], radius: 0.5}
  - {center: [15, 3.2, 4.8], radius: 0.5}
  - {center: [15, 3.2, 5.6], radius: 0.5}
  - {center: [15, 4.0, -5.6], radius: 0.5}
  - {center: [15, 4.0, -4.8], radius: 0.5}
  - {center: [15, 4.0, -4.0], radius: 0.5}
  - {center: [15, 4.0, -3.2], radius: 0.5}
  - {center: [15, 4.0, -2.4], radius: 0.5}
  - {center: [15, 4.0, -1.6], radius: 0.5}
  - {center: [15, 4.0, -0.8], radius: 0.5}
  - {center: [15, 4.0, 1.6], radius: 0.5}
  - {center: [15, 4.0, 2.4], radius: 0.5}
  - {center: [15, 4.0, 3.2], radius: 0.5}
  - {center: [15, 4.0, 4.0], radius: 0.5}
  - {center: [15, 4.0, 4.8], radius: 0.5}
  - {center: [15, 4.0, 5.6], radius: 0.5}
  - {center: [15, 4.8, -5.6], radius: 0.5}
  - {center: [15, 4.8, -4.8], radius: 0.5}
  - {center: [15, 4.8, -4.0], radius: 0.5}
  - {center: [15, 4.8, -3.2], radius: 0.5}
  - {center: [15, 4.8, -2.4], radius: 0.5}
  - {center: [15, 4.8, -1.6], radius: 0.5}
  - {center: [15, 4.8, -0.8], radius: 0.5}
  - {center: [15, 4.8, 1.6], radius: 0.5}
  - {center: [15, 4.8, 2.4], radius: 0.5}
  - {center: [15, 4.8, 3.2], radius: 0.5}
  - {center: [15, 4.8, 4.0], radius: 0.5}
  - {center: [15, 4.8, 4.8], radius: 0.5}
  - {center: [15, 4.8, 5.6], radius: 0.5}
  - {center: [15, 5.6, -5.6], radius: 0.5}
  - {center: [15, 5.6, -4.8], radius: 0.5}
  - {center: [15, 5.6, -4.0], radius: 0.5}
  - {center: [15, 5.6, -3.2], radius: 0.5}
  - {center: [15, 5.6, -2.4], radius: 0.5}
  - {center: [15, 5.6, -1.6], radius: 0.5}
  - {center: [15, 5.6, -0.8], radius: 0.5}
  - {center: [15, 5.6, 0.0], radius: 0.5}
  - {center: [15, 5.6, 0.8], radius: 0.5}
  - {center: [15, 5.6, 1.6], radius: 0.5}
  - {center: [15, 5.6, 2.4], radius: 0.5}
  - {center: [15, 5.6, 3.2], radius: 0.5}
  - {center: [15, 5.6, 4.0], radius: 0.5}
  - {center: [15, 5.6, 4.8], radius: 0.5}
  - {center: [15, 5.6, 5.6], radius: 0.5}
safety_margin: 0.1          # m
controller:
  type: nmpc
  horizon: 20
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
