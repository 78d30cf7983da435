name: fuzz-tiny
model: thrust_attitude
dt: 0.05
duration: 0.5
start:
  position: [0, 0, 1]
target:
  position: [5, 0, 1]
obstacles:
  - {center: [2.5, 0, 1], radius: 0.5, velocity: [0, 0.1, 0]}
controller:
  type: nmpc
  horizon: 5
  solver: {max_iterations: 100, time_limit: 0.01}
estimator: {type: ekf}
sensing: {range: 5, sigma: 0.05}
simulation: {substeps: 5}
