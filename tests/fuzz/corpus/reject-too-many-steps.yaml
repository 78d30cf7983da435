name: fuzz-base
model: thrust_attitude
dt: 1e-6
duration: 1e9
start:
  position: [0, 0, 1]
target:
  position: [5, 0, 1]
controller:
  type: nmpc
  horizon: 10
