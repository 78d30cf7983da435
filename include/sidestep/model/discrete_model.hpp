#pragma once
// Discretisation of a continuous model at the controller's sample time ts (SPEC 1):
// explicit Euler (the seed's), classic RK4, or the exact zero-order hold where the model
// has one. Each comes with its Jacobians, which the solvers' adjoint sweeps and the EKF use.

#include <cmath>
#include <stdexcept>
#include <string_view>

#include "sidestep/model/double_integrator.hpp"
#include "sidestep/model/thrust_attitude.hpp"

namespace sidestep {

enum class Integrator { Euler, Exact, Rk4 };

constexpr std::string_view to_string(Integrator integrator) {
  switch (integrator) {
    case Integrator::Euler: return "euler";
    case Integrator::Exact: return "exact";
    case Integrator::Rk4: return "rk4";
  }
  return "unknown";
}

/// A model type exposes fixed sizes, State/Input types and continuous dynamics.
template <class M>
concept ContinuousModel = requires(const M& m, const typename M::State& x,
                                   const typename M::Input& u, typename M::StateMatrix& a,
                                   typename M::InputMatrix& b) {
  { M::kNx } -> std::convertible_to<int>;
  { M::kNu } -> std::convertible_to<int>;
  { m.derivative(x, u) } -> std::same_as<typename M::State>;
  m.derivative_jacobians(x, u, a, b);
};

/// x_{k+1} = f_d(x_k, u_k) for one model, integrator and sample time. Cheap to copy.
template <ContinuousModel Model>
class DiscreteModel {
 public:
  using State = typename Model::State;
  using Input = typename Model::Input;
  using StateMatrix = typename Model::StateMatrix;
  using InputMatrix = typename Model::InputMatrix;
  static constexpr int kNx = Model::kNx;
  static constexpr int kNu = Model::kNu;

  /// Throws std::invalid_argument for a ts that is not finite and > 0, an integrator the
  /// model lacks, or parameters the model calls wrong (Model::parameter_error; setup only).
  DiscreteModel(Model model, Integrator integrator, double ts)
      : model_(model), integrator_(integrator), ts_(ts) {
    if (!(ts > 0.0) || !std::isfinite(ts)) throw std::invalid_argument("sample time must be finite and > 0");
    if (const char* error = model_.parameter_error()) throw std::invalid_argument(error);
    if (integrator == Integrator::Exact) {
      if constexpr (Model::kHasExactDiscretization) {
        model_.exact_discretization(ts_, exact_a_, exact_b_);
      } else {
        throw std::invalid_argument("this model has no exact discretisation");
      }
    }
  }

  const Model& model() const { return model_; }
  /// Replaces the continuous model's parameters (e.g. a new external-acceleration estimate),
  /// keeping the integrator and ts. Allocation-free; the exact discretisation is recomputed.
  void set_model(const Model& model) {
    model_ = model;
    if constexpr (Model::kHasExactDiscretization) {
      if (integrator_ == Integrator::Exact) model_.exact_discretization(ts_, exact_a_, exact_b_);
    }
  }
  Integrator integrator() const { return integrator_; }
  double sample_time() const { return ts_; }

  State step(const State& x, const Input& u) const {
    switch (integrator_) {
      case Integrator::Euler: return x + ts_ * model_.derivative(x, u);
      case Integrator::Exact: return exact_a_ * x + exact_b_ * u;
      case Integrator::Rk4: break;
    }
    const double h = ts_;
    const State k1 = model_.derivative(x, u);
    const State k2 = model_.derivative(x + 0.5 * h * k1, u);
    const State k3 = model_.derivative(x + 0.5 * h * k2, u);
    const State k4 = model_.derivative(x + h * k3, u);
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
  }

  /// next = f_d(x, u), a = d f_d / dx (nx x nx), b = d f_d / du (nx x nu).
  void step_with_jacobians(const State& x, const Input& u, State& next, StateMatrix& a,
                           InputMatrix& b) const {
    switch (integrator_) {
      case Integrator::Euler: {
        StateMatrix fx;
        InputMatrix fu;
        model_.derivative_jacobians(x, u, fx, fu);
        next = x + ts_ * model_.derivative(x, u);
        a = StateMatrix::Identity() + ts_ * fx;
        b = ts_ * fu;
        return;
      }
      case Integrator::Exact:
        next = exact_a_ * x + exact_b_ * u;
        a = exact_a_;
        b = exact_b_;
        return;
      case Integrator::Rk4: break;
    }
    // RK4 by the chain rule through the four stages.
    const double h = ts_;
    StateMatrix fx;
    InputMatrix fu;
    const State k1 = model_.derivative(x, u);
    model_.derivative_jacobians(x, u, fx, fu);
    const StateMatrix k1x = fx;
    const InputMatrix k1u = fu;

    const State x2 = x + 0.5 * h * k1;
    const State k2 = model_.derivative(x2, u);
    model_.derivative_jacobians(x2, u, fx, fu);
    const StateMatrix k2x = fx + 0.5 * h * fx * k1x;
    const InputMatrix k2u = fu + 0.5 * h * fx * k1u;

    const State x3 = x + 0.5 * h * k2;
    const State k3 = model_.derivative(x3, u);
    model_.derivative_jacobians(x3, u, fx, fu);
    const StateMatrix k3x = fx + 0.5 * h * fx * k2x;
    const InputMatrix k3u = fu + 0.5 * h * fx * k2u;

    const State x4 = x + h * k3;
    const State k4 = model_.derivative(x4, u);
    model_.derivative_jacobians(x4, u, fx, fu);
    const StateMatrix k4x = fx + h * fx * k3x;
    const InputMatrix k4u = fu + h * fx * k3u;

    next = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
    a = StateMatrix::Identity() + (h / 6.0) * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
    b = (h / 6.0) * (k1u + 2.0 * k2u + 2.0 * k3u + k4u);
  }

 private:
  Model model_;
  Integrator integrator_;
  double ts_;
  StateMatrix exact_a_ = StateMatrix::Identity();
  InputMatrix exact_b_ = InputMatrix::Zero();
};

}  // namespace sidestep
