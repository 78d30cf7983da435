name: fuzz-base
model: thrust_attitude
dt: 0.05
duration: 1.0
start:
  position: {x: 0}
target:
  position: [5, 0, 1]
controller:
  type: nmpc
  horizon: 10
