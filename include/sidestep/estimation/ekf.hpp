#pragma once
// Extended Kalman filter on GNSS position fixes (SPEC 1/2 `estimator`, seed section IV),
// generic over a model whose state starts with [p (m), v (m/s)]; any states beyond the
// first six are attitude (rad), as in ThrustAttitude's [phi, theta].
//
// Process noise: a white acceleration w ~ N(0, q^2 I3) (m/s^2) held constant over one
// sample time ts (the "discrete white-noise acceleration" model), entering through
// G = [ts^2/2 I3; ts I3; 0], so Qd = q^2 G G'. The attitude states get a small random walk
// of density q_att (rad/sqrt(s)), Qd_att = q_att^2 ts I; it keeps P positive definite
// where attitude is only weakly observable through the velocity. For the double
// integrator with the exact discretisation this Qd is exact; for the nonlinear model with
// drag it is the usual first-order approximation.
//
// Allocation-free: every matrix is fixed-size (nx = 6 or 8) and the 3x3 innovation
// covariance is factorised with a fixed-size LLT. No step throws.

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "sidestep/model/discrete_model.hpp"

namespace sidestep {

struct EkfParams {
  /// q, std of the white acceleration the filter assumes on each axis, held over one ts (m/s^2).
  double process_noise = 0.1;
  /// q_att, density of the random walk on each attitude state (rad/sqrt(s)); >= 0.
  double attitude_process_noise = 0.01;
  double initial_std_position = 0.5;  ///< 1-sigma of P0 on each position axis (m), > 0
  double initial_std_velocity = 0.5;  ///< 1-sigma of P0 on each velocity axis (m/s), > 0
  double initial_std_attitude = 0.1;  ///< 1-sigma of P0 on each attitude state (rad), > 0
  /// A valid fix whose NIS exceeds this is rejected (chi-square, 3 dof: 11.34 at 99 %,
  /// 16.27 at 99.9 %). Infinity accepts every valid fix (the default: no gating).
  double nis_gate = std::numeric_limits<double>::infinity();
};

/// One GNSS position fix, as the receiver delivers it.
struct GnssFix {
  double time = 0.0;  ///< time of the position measured (s)
  Eigen::Vector3d position{Eigen::Vector3d::Zero()};  ///< inertial, z up (m)
  double sigma = 0.1;  ///< std of each position axis the receiver claims (m), > 0
  bool valid = true;   ///< false: the receiver has no fix; the filter ignores it
};

/// What one measurement update did.
struct EkfUpdateResult {
  bool accepted = false;  ///< the state and covariance were updated
  /// nu = z - p_predicted (m); zero when the fix was invalid or not finite.
  Eigen::Vector3d innovation{Eigen::Vector3d::Zero()};
  /// nu' S^-1 nu (-), chi-square with 3 dof for a consistent filter; NaN when not computed.
  double nis = std::numeric_limits<double>::quiet_NaN();
};

template <ContinuousModel Model>
class Ekf {
 public:
  using State = typename Model::State;
  using Input = typename Model::Input;
  using StateMatrix = typename Model::StateMatrix;
  using InputMatrix = typename Model::InputMatrix;
  static constexpr int kNx = Model::kNx;
  static_assert(kNx >= 6, "the EKF expects a state [p(3), v(3), attitude...]");
  static constexpr int kNa = kNx - 6;  ///< number of attitude states

  /// Measurement Jacobian shape: H = [I3 0] (3 x nx).
  using PositionJacobian = Eigen::Matrix<double, 3, kNx>;
  using GainMatrix = Eigen::Matrix<double, kNx, 3>;  ///< K (nx x 3)

  /// Throws std::invalid_argument on a negative or non-finite noise, a non-positive
  /// initial std or a non-positive gate (setup only). The state starts at zero with P0.
  Ekf(DiscreteModel<Model> model, const EkfParams& params) : model_(model), params_(params) {
    const auto finite_nonneg = [](double v) { return std::isfinite(v) && v >= 0.0; };
    const auto finite_pos = [](double v) { return std::isfinite(v) && v > 0.0; };
    if (!finite_nonneg(params.process_noise))
      throw std::invalid_argument("EkfParams.process_noise must be finite and >= 0");
    if (!finite_nonneg(params.attitude_process_noise))
      throw std::invalid_argument("EkfParams.attitude_process_noise must be finite and >= 0");
    if (!finite_pos(params.initial_std_position) || !finite_pos(params.initial_std_velocity) ||
        !finite_pos(params.initial_std_attitude))
      throw std::invalid_argument("EkfParams.initial_std_* must be finite and > 0");
    if (!(params.nis_gate > 0.0))
      throw std::invalid_argument("EkfParams.nis_gate must be > 0 (infinity: no gating)");
    process_covariance_ = discrete_process_covariance(model_.sample_time(), params_);
    reset(State::Zero());
  }

  /// x = x0, P = diag(initial_std^2) on position, velocity and attitude; clock at time (s).
  void reset(const State& x0, double time = 0.0) {
    StateMatrix p0 = StateMatrix::Zero();
    p0.diagonal().template head<3>().setConstant(square(params_.initial_std_position));
    p0.diagonal().template segment<3>(3).setConstant(square(params_.initial_std_velocity));
    if constexpr (kNa > 0) {
      p0.diagonal().template tail<kNa>().setConstant(square(params_.initial_std_attitude));
    }
    reset(x0, p0, time);
  }

  /// x = x0, P = p0 (nx x nx, symmetric positive definite; the caller's responsibility).
  void reset(const State& x0, const StateMatrix& p0, double time = 0.0) {
    state_ = x0;
    covariance_ = p0;
    time_ = time;
  }

  /// One sample time ts: x <- f_d(x, u), P <- A P A' + Qd, A = d f_d / dx at the prior x.
  void predict(const Input& u) {
    State next;
    StateMatrix a;
    InputMatrix b;
    model_.step_with_jacobians(state_, u, next, a, b);
    state_ = next;
    covariance_ = a * covariance_ * a.transpose() + process_covariance_;
    symmetrise(covariance_);
    time_ += model_.sample_time();
  }

  /// Fuses a position fix taken at the filter's current time: H = [I3 0], R = sigma^2 I3,
  /// K = P H' S^-1 with S = H P H' + R factorised by LLT, and the Joseph form
  /// P = (I - K H) P (I - K H)' + K R K', which stays symmetric positive semidefinite for
  /// any gain, unlike (I - K H) P. Rejects (accepted = false, x and P untouched) a fix that
  /// is invalid, not finite, has sigma <= 0, or exceeds the NIS gate.
  EkfUpdateResult update_position(const GnssFix& fix) {
    EkfUpdateResult result;
    if (!fix.valid || !fix.position.allFinite() || !std::isfinite(fix.sigma) || !(fix.sigma > 0.0))
      return result;

    const double variance = square(fix.sigma);  // R = variance I3 (m^2)
    result.innovation = fix.position - state_.template head<3>();
    // P H' is the first three columns of P (nx x 3); H P H' its top 3x3 block.
    const GainMatrix p_ht = covariance_.template leftCols<3>();
    Eigen::Matrix3d innovation_cov = p_ht.template topRows<3>();
    innovation_cov.diagonal().array() += variance;
    const Eigen::LLT<Eigen::Matrix3d> s_factor(innovation_cov);
    if (s_factor.info() != Eigen::Success) return result;
    result.nis = result.innovation.dot(s_factor.solve(result.innovation));
    if (!(result.nis <= params_.nis_gate)) return result;

    // K = P H' S^-1, i.e. K' = S^-1 (P H')' since S is symmetric.
    const GainMatrix gain = s_factor.solve(p_ht.transpose()).transpose();
    state_ += gain * result.innovation;

    StateMatrix i_minus_kh = StateMatrix::Identity();
    i_minus_kh.template leftCols<3>() -= gain;
    covariance_ = i_minus_kh * covariance_ * i_minus_kh.transpose() +
                  variance * gain * gain.transpose();
    symmetrise(covariance_);
    result.accepted = true;
    return result;
  }

  const State& state() const { return state_; }
  const StateMatrix& covariance() const { return covariance_; }  ///< P (nx x nx)
  double time() const { return time_; }  ///< time of the estimate (s)
  const EkfParams& params() const { return params_; }
  const DiscreteModel<Model>& model() const { return model_; }
  const StateMatrix& process_covariance() const { return process_covariance_; }  ///< Qd

  /// 1-sigma of each position axis (m): sqrt of the diagonal of P's position block.
  Eigen::Vector3d position_std() const {
    return covariance_.diagonal().template head<3>().cwiseSqrt();
  }

  /// Normalised estimation error squared (x - truth)' P^-1 (x - truth) (-), chi-square with
  /// nx dof for a consistent filter.
  double nees(const State& truth) const {
    const State error = state_ - truth;
    const Eigen::LDLT<StateMatrix> p_factor(covariance_);
    return error.dot(p_factor.solve(error));
  }

  /// Qd = q^2 G G' + q_att^2 ts I_att, G = [ts^2/2 I3; ts I3; 0] (nx x nx).
  static StateMatrix discrete_process_covariance(double ts, const EkfParams& params) {
    const double q2 = square(params.process_noise);
    const Eigen::Matrix3d eye = Eigen::Matrix3d::Identity();
    StateMatrix qd = StateMatrix::Zero();
    qd.template block<3, 3>(0, 0) = q2 * square(ts * ts / 2.0) * eye;
    qd.template block<3, 3>(0, 3) = q2 * (ts * ts / 2.0) * ts * eye;
    qd.template block<3, 3>(3, 0) = q2 * (ts * ts / 2.0) * ts * eye;
    qd.template block<3, 3>(3, 3) = q2 * ts * ts * eye;
    if constexpr (kNa > 0) {
      qd.diagonal().template tail<kNa>().setConstant(square(params.attitude_process_noise) * ts);
    }
    return qd;
  }

 private:
  static double square(double v) { return v * v; }
  static void symmetrise(StateMatrix& m) { m = 0.5 * (m + m.transpose()).eval(); }

  DiscreteModel<Model> model_;
  EkfParams params_;
  StateMatrix process_covariance_ = StateMatrix::Zero();  ///< Qd (nx x nx), fixed by ts
  State state_ = State::Zero();                           ///< x (nx)
  StateMatrix covariance_ = StateMatrix::Identity();      ///< P (nx x nx)
  double time_ = 0.0;                                     ///< s
};

}  // namespace sidestep
