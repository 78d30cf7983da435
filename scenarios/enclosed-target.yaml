# Beyond the seed: a target no route reaches. 64 spheres of radius 1.2 m on a golden spiral
# over a sphere of radius 5 m about the target [0, 0, 0]; with r_s = 0.5 m their keep-out
# shells close every way in. The planner finds no route (every step's search would spend its
# whole budget), so the carrot stops where the straight line enters the first inflated sphere
# (RoutePlanner::reference_end) and the drone stops in front of the shell, and a search runs
# again only every 10th step (RoutePlannerParams::no_path_retry). Not reached, by design.
name: enclosed-target
description: >-
  A target enclosed by 64 spheres of radius 1.2 m, started 20 m off: no route reaches it, and
  the drone stops in front of the shell; NMPC with route guidance, N = 20; EKF on 20 Hz GNSS.
model: thrust_attitude
dt: 0.05                  # s
duration: 15.0            # s, 300 steps
start:
  position: [20, 0, 0]        # m
  velocity: [0, 0, 0]         # m/s
  attitude: [0, 0]            # roll, pitch [rad]
target:
  position: [0, 0, 0]
  tolerance: 0.2              # m
obstacles:                    # centres [m], radii [m]
  - {center: [0.8804, 0.0000, 4.9219], radius: 1.2}
  - {center: [-1.1156, 1.0219, 4.7656], radius: 1.2}
  - {center: [0.1694, -1.9300, 4.6094], radius: 1.2}
  - {center: [1.3834, 1.8044, 4.4531], radius: 1.2}
  - {center: [-2.5176, -0.4453, 4.2969], radius: 1.2}
  - {center: [2.3648, -1.5043, 4.1406], radius: 1.2}
  - {center: [-0.7842, 2.9172, 3.9844], radius: 1.2}
  - {center: [-1.4825, -2.8544, 3.8281], radius: 1.2}
  - {center: [3.1878, 1.1642, 3.6719], radius: 1.2}
  - {center: [-3.2864, 1.3566, 3.5156], radius: 1.2}
  - {center: [1.5696, -3.3542, 3.3594], radius: 1.2}
  - {center: [1.1490, 3.6633, 3.2031], radius: 1.2}
  - {center: [-3.4301, -1.9878, 3.0469], radius: 1.2}
  - {center: [3.9846, -0.8760, 2.8906], radius: 1.2}
  - {center: [-2.4075, 3.4245, 2.7344], radius: 1.2}
  - {center: [-0.5505, -4.2485, 2.5781], radius: 1.2}
  - {center: [3.3448, 2.8190, 2.4219], radius: 1.2}
  - {center: [-4.4534, 0.1842, 2.2656], radius: 1.2}
  - {center: [3.2133, -3.1977, 2.1094], radius: 1.2}
  - {center: [-0.2126, 4.5978, 1.9531], radius: 1.2}
  - {center: [-2.9895, -3.5825, 1.7969], radius: 1.2}
  - {center: [4.6810, 0.6298, 1.6406], radius: 1.2}
  - {center: [-3.9193, 2.7269, 1.4844], radius: 1.2}
  - {center: [1.0580, -4.7028, 1.3281], radius: 1.2}
  - {center: [2.4167, 4.2174, 1.1719], radius: 1.2}
  - {center: [-4.6642, -1.4880, 1.0156], radius: 1.2}
  - {center: [4.4714, -2.0659, 0.8594], radius: 1.2}
  - {center: [-1.9111, 4.5665, 0.7031], radius: 1.2}
  - {center: [-1.6821, -4.6767, 0.5469], radius: 1.2}
  - {center: [4.4124, 2.3190, 0.3906], radius: 1.2}
  - {center: [-4.8295, 1.2731, 0.2344], radius: 1.2}
  - {center: [2.7039, -4.2051, 0.0781], radius: 1.2}
  - {center: [0.8468, 4.9272, -0.0781], radius: 1.2}
  - {center: [-3.9488, -3.0581, -0.2344], radius: 1.2}
  - {center: [4.9677, -0.4116, -0.3906], radius: 1.2}
  - {center: [-3.3750, 3.6483, -0.5469], radius: 1.2}
  - {center: [0.0241, -4.9503, -0.7031], radius: 1.2}
  - {center: [3.3094, 3.6482, -0.8594], radius: 1.2}
  - {center: [-4.8749, -0.4518, -1.0156], radius: 1.2}
  - {center: [3.8719, -2.9386, -1.1719], radius: 1.2}
  - {center: [-0.8628, 4.7425, -1.3281], radius: 1.2}
  - {center: [-2.5430, -4.0410, -1.4844], radius: 1.2}
  - {center: [4.5552, 1.2484, -1.6406], radius: 1.2}
  - {center: [-4.1512, 2.1304, -1.7969], radius: 1.2}
  - {center: [1.6000, -4.3157, -1.9531], radius: 1.2}
  - {center: [1.7092, 4.1987, -2.1094], radius: 1.2}
  - {center: [-4.0278, -1.9089, -2.2656], radius: 1.2}
  - {center: [4.1801, -1.2888, -2.4219], radius: 1.2}
  - {center: [-2.1661, 3.6961, -2.5781], radius: 1.2}
  - {center: [-0.8789, -4.0928, -2.7344], radius: 1.2}
  - {center: [3.3260, 2.3626, -2.8906], radius: 1.2}
  - {center: [-3.9340, 0.4903, -3.0469], radius: 1.2}
  - {center: [2.4885, -2.9236, -3.2031], radius: 1.2}
  - {center: [0.1350, 3.7009, -3.3594], radius: 1.2}
  - {center: [-2.4955, -2.5323, -3.5156], radius: 1.2}
  - {center: [3.3893, 0.1733, -3.6719], radius: 1.2}
  - {center: [-2.4796, 2.0487, -3.8281], radius: 1.2}
  - {center: [0.4174, -2.9917, -3.9844], radius: 1.2}
  - {center: [1.5895, 2.3084, -4.1406], radius: 1.2}
  - {center: [-2.4916, -0.5733, -4.2969], radius: 1.2}
  - {center: [1.9783, -1.1208, -4.4531], radius: 1.2}
  - {center: [-0.5979, 1.8429, -4.6094], radius: 1.2}
  - {center: [-0.6278, -1.3765, -4.7656], radius: 1.2}
  - {center: [0.8105, 0.3439, -4.9219], radius: 1.2}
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
simulation: {substeps: 10, seed: 1}
