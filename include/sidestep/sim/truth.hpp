#pragma once
// The simulator's truth: the model's continuous dynamics plus an unmodelled acceleration
// (wind and process noise) on the velocity states, integrated with RK4 substeps.

#include <Eigen/Core>

namespace sidestep {

/// x(t + dt) from x(t), input u held over dt, disturbance acceleration d (m/s^2) held over
/// dt, with `substeps` RK4 steps.
template <class Model>
typename Model::State integrate_truth(const Model& model, const typename Model::State& x,
                                      const typename Model::Input& u,
                                      const Eigen::Vector3d& disturbance, double dt,
                                      int substeps) {
  using State = typename Model::State;
  auto f = [&](const State& s) {
    State ds = model.derivative(s, u);
    ds.template segment<3>(3) += disturbance;
    return ds;
  };
  const double h = dt / substeps;
  State s = x;
  for (int i = 0; i < substeps; ++i) {
    const State k1 = f(s);
    const State k2 = f(s + 0.5 * h * k1);
    const State k3 = f(s + 0.5 * h * k2);
    const State k4 = f(s + h * k3);
    s += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
  }
  return s;
}

}  // namespace sidestep
