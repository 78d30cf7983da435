# Beyond the seed: the seed's static case with 15 more spheres along its path, flown with no
# guidance at N = 20, so that the obstacle constraints alone bend the flight. The spheres are
# the 16-sphere field of the replay benchmarks (bench/replay_spheres.hpp around the seed's own
# path at N = 20), written out to the millimetre: every third reaches 0.3 m into the keep-out
# shell of that path. Six spheres lie within 2 m of their keep-out shells at the start, two
# of them within 0.2 m. The start is level, not the seed's 1.0 / 0.5 rad tilt: tilted, the
# drone falls through them for its first second, the solver finds no plan that keeps out, and
# the flight came within 3 cm of a sphere (the safety margin is 0.5 m) both with a failed
# solve's multipliers kept for the next step (before commit 8362d73, noise seed 1) and with
# them forgotten (bench_nmpc's recording of this field at N = 20).
# The only shipped file with a `guidance` key: the others fly with the default route guidance.
name: dense-field
description: >-
  The seed's static case (sphere of radius 2 m at [0, 8, 2]) plus 15 spheres of radius 0.4-0.6 m
  on and beside its path, from a level start, no guidance, N = 20; EKF on 20 Hz GNSS fixes.
model: thrust_attitude
dt: 0.05                  # s
duration: 25.0            # s, 500 steps
start:
  position: [0, -2, 1]        # m
  velocity: [0.2, 0.2, 0.1]   # m/s
  attitude: [0, 0]            # roll, pitch [rad]: level (see above)
target:
  position: [2, 10, 5]
  tolerance: 0.2              # m
obstacles:                    # centres [m], radii [m]
  - center: [0.000, 8.000, 2.000]
    radius: 2.0
  - center: [0.507, -3.405, -0.086]
    radius: 0.4
  - center: [-0.154, -2.879, 1.744]
    radius: 0.6
  - center: [0.388, -1.022, 0.260]
    radius: 0.6
  - center: [1.839, -2.375, 0.213]
    radius: 0.4
  - center: [3.564, -3.460, 0.942]
    radius: 0.6
  - center: [1.468, -3.426, 2.951]
    radius: 0.6
  - center: [1.456, -1.262, 2.092]
    radius: 0.4
  - center: [2.349, 0.776, 1.210]
    radius: 0.6
  - center: [4.339, -0.036, 3.395]
    radius: 0.6
  - center: [2.282, 0.829, 4.727]
    radius: 0.4
  - center: [0.133, 2.288, 5.120]
    radius: 0.6
  - center: [2.119, 4.241, 3.735]
    radius: 0.6
  - center: [2.701, 4.673, 6.123]
    radius: 0.4
  - center: [2.059, 5.723, 8.476]
    radius: 0.6
  - center: [-0.060, 7.334, 6.452]
    radius: 0.6
safety_margin: 0.5          # m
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
guidance: {type: none}
simulation: {substeps: 10, seed: 1}
