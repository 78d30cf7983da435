name: fuzz-di
model: double_integrator
dt: 0.2
duration: 2.0
start: {position: [6, 3, 5]}
target: {position: [0, 0, 0], tolerance: 0.05}
controller:
  type: linear_mpc
  horizon: 8
  input_bounds: {min: [0.8, -0.7, -0.7], max: [0.7, 0.7, 0.7]}
