#pragma once
// Thrust + attitude model after Kamel et al. (SPEC 1, seed section III).
// x = [p(3), v(3), roll phi, pitch theta], u = [T, phi_ref, theta_ref],
// T mass-normalised thrust (m/s^2).

#include <Eigen/Core>
#include <algorithm>
#include <cmath>

#include "sidestep/model/checks.hpp"

namespace sidestep {

constexpr double kGravity = 9.81;  // m/s^2

struct ThrustAttitudeParams {
  double drag_x = 0.1;      ///< A_x, linear drag (1/s)
  double drag_y = 0.1;      ///< A_y (1/s)
  double drag_z = 0.2;      ///< A_z (1/s)
  double gain_roll = 1.0;   ///< K_phi, attitude loop DC gain (-)
  double gain_pitch = 1.0;  ///< K_theta (-)
  double tau_roll = 0.5;    ///< tau_phi, attitude loop time constant (s)
  double tau_pitch = 0.5;   ///< tau_theta (s)
  double gravity = kGravity;  ///< g (m/s^2)
  /// d, a known constant acceleration added to v' (m/s^2), e.g. the filter's wind estimate;
  /// zero in SPEC 1's model. The truth's wind is not this: it is the simulator's.
  Eigen::Vector3d external_acceleration{Eigen::Vector3d::Zero()};
};

struct ThrustAttitude {
  static constexpr int kNx = 8;
  static constexpr int kNu = 3;
  static constexpr bool kHasExactDiscretization = false;

  using State = Eigen::Matrix<double, kNx, 1>;  // [p (m), v (m/s), phi (rad), theta (rad)]
  using Input = Eigen::Matrix<double, kNu, 1>;  // [T (m/s^2), phi_ref (rad), theta_ref (rad)]
  using StateMatrix = Eigen::Matrix<double, kNx, kNx>;
  using InputMatrix = Eigen::Matrix<double, kNx, kNu>;

  ThrustAttitudeParams params{};

  /// What is wrong with params, or nullptr: drags finite and >= 0, gains finite and not 0
  /// (hover_input divides by them), time constants finite and > 0, gravity and the external
  /// acceleration finite. DiscreteModel checks it at setup; a NaN or a tau of 0 here made
  /// every prediction NaN, and every step a fallback, with nothing saying why.
  const char* parameter_error() const {
    if (!finite_nonnegative(params.drag_x) || !finite_nonnegative(params.drag_y) ||
        !finite_nonnegative(params.drag_z))
      return "ThrustAttitudeParams: drags must be finite and >= 0 (1/s)";
    if (!std::isfinite(params.gain_roll) || !std::isfinite(params.gain_pitch) || params.gain_roll == 0.0 ||
        params.gain_pitch == 0.0)
      return "ThrustAttitudeParams: attitude gains must be finite and not 0";
    if (!finite_positive(params.tau_roll) || !finite_positive(params.tau_pitch))
      return "ThrustAttitudeParams: attitude time constants must be finite and > 0 (s)";
    if (!std::isfinite(params.gravity)) return "ThrustAttitudeParams: gravity must be finite (m/s^2)";
    if (!params.external_acceleration.allFinite())
      return "ThrustAttitudeParams: external_acceleration must be finite (m/s^2)";
    return nullptr;
  }

  State derivative(const State& x, const Input& u) const {
    const double phi = x(6), theta = x(7), thrust = u(0);
    const double cphi = std::cos(phi), sphi = std::sin(phi);
    const double cth = std::cos(theta), sth = std::sin(theta);
    State dx;
    dx.head<3>() = x.segment<3>(3);
    const Eigen::Vector3d& d = params.external_acceleration;
    dx(3) = cphi * sth * thrust - params.drag_x * x(3) + d(0);
    dx(4) = -sphi * thrust - params.drag_y * x(4) + d(1);
    dx(5) = cphi * cth * thrust - params.drag_z * x(5) - params.gravity + d(2);
    dx(6) = (params.gain_roll * u(1) - phi) / params.tau_roll;
    dx(7) = (params.gain_pitch * u(2) - theta) / params.tau_pitch;
    return dx;
  }

  void derivative_jacobians(const State& x, const Input& u, StateMatrix& dfdx,
                            InputMatrix& dfdu) const {
    const double phi = x(6), theta = x(7), thrust = u(0);
    const double cphi = std::cos(phi), sphi = std::sin(phi);
    const double cth = std::cos(theta), sth = std::sin(theta);
    dfdx.setZero();
    dfdx(0, 3) = 1.0;
    dfdx(1, 4) = 1.0;
    dfdx(2, 5) = 1.0;
    dfdx(3, 3) = -params.drag_x;
    dfdx(4, 4) = -params.drag_y;
    dfdx(5, 5) = -params.drag_z;
    dfdx(3, 6) = -sphi * sth * thrust;
    dfdx(3, 7) = cphi * cth * thrust;
    dfdx(4, 6) = -cphi * thrust;
    dfdx(5, 6) = -sphi * cth * thrust;
    dfdx(5, 7) = -cphi * sth * thrust;
    dfdx(6, 6) = -1.0 / params.tau_roll;
    dfdx(7, 7) = -1.0 / params.tau_pitch;
    dfdu.setZero();
    dfdu(3, 0) = cphi * sth;
    dfdu(4, 0) = -sphi;
    dfdu(5, 0) = cphi * cth;
    dfdu(6, 1) = params.gain_roll / params.tau_roll;
    dfdu(7, 2) = params.gain_pitch / params.tau_pitch;
  }

  /// The input that holds the model still (SPEC 1's u_ref): thrust g and level attitude,
  /// or, with an external acceleration d, the thrust vector T [c(phi) s(theta), -s(phi),
  /// c(phi) c(theta)] = [-d_x, -d_y, g - d_z] that cancels it (divided by the attitude
  /// loop gains, which the references pass through).
  Input hover_input() const {
    const Eigen::Vector3d& d = params.external_acceleration;
    if (d.isZero(0.0)) return Input(params.gravity, 0.0, 0.0);
    const Eigen::Vector3d thrust_vector(-d(0), -d(1), params.gravity - d(2));
    const double thrust = thrust_vector.norm();
    // An acceleration that cancels gravity exactly needs no thrust, and any attitude does
    // (asin(0 / 0) was NaN, and every step after set_external_acceleration fell back).
    if (!(thrust > 0.0)) return Input(0.0, 0.0, 0.0);
    const double roll = std::asin(std::clamp(d(1) / thrust, -1.0, 1.0));
    const double pitch = std::atan2(thrust_vector(0), thrust_vector(2));
    return Input(thrust, roll / params.gain_roll, pitch / params.gain_pitch);
  }
};

}  // namespace sidestep
