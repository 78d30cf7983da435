#pragma once
// Point-mass double integrator (SPEC 1, seed section II): x = [p(3), v(3)], u = a(3).

#include <Eigen/Core>

namespace sidestep {

struct DoubleIntegrator {
  static constexpr int kNx = 6;
  static constexpr int kNu = 3;
  /// Zero-order-hold discretisation exists in closed form.
  static constexpr bool kHasExactDiscretization = true;

  using State = Eigen::Matrix<double, kNx, 1>;        // [p (m), v (m/s)]
  using Input = Eigen::Matrix<double, kNu, 1>;        // a (m/s^2)
  using StateMatrix = Eigen::Matrix<double, kNx, kNx>;
  using InputMatrix = Eigen::Matrix<double, kNx, kNu>;

  /// No parameters, so nothing can be wrong with them (see ThrustAttitude::parameter_error).
  const char* parameter_error() const { return nullptr; }

  /// x' = f(x, u).
  State derivative(const State& x, const Input& u) const {
    State dx;
    dx << x.tail<3>(), u;
    return dx;
  }

  /// df/dx (nx x nx) and df/du (nx x nu); constant for this model.
  void derivative_jacobians(const State& /*x*/, const Input& /*u*/, StateMatrix& dfdx,
                            InputMatrix& dfdu) const {
    dfdx.setZero();
    dfdx.topRightCorner<3, 3>().setIdentity();
    dfdu.setZero();
    dfdu.bottomRows<3>().setIdentity();
  }

  /// Zero-order hold over ts: A = [I ts I; 0 I], B = [ts^2/2 I; ts I].
  void exact_discretization(double ts, StateMatrix& a, InputMatrix& b) const {
    a.setIdentity();
    a.topRightCorner<3, 3>() = ts * Eigen::Matrix3d::Identity();
    b.setZero();
    b.topRows<3>() = 0.5 * ts * ts * Eigen::Matrix3d::Identity();
    b.bottomRows<3>() = ts * Eigen::Matrix3d::Identity();
  }

  /// The input that holds the model still: zero acceleration.
  Input hover_input() const { return Input::Zero(); }
};

}  // namespace sidestep
