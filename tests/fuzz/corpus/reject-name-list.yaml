name: [a, b]
model: thrust_attitude
dt: 0.05
duration: 1.0
start:
  position: [0, 0, 1]
target:
  position: [5, 0, 1]
controller:
  type: nmpc
  horizon: 10
