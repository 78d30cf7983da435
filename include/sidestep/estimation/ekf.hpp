#pragma once
// Extended Kalman filter on GNSS position fixes (SPEC 1/2 `estimator`, seed section IV),
// generic over a model whose state starts with [p (m), v (m/s)]; any states beyond the
// first six are attitude (rad), as in ThrustAttitude's [phi, theta].
//
// Filter state z = [x (nx), d (3)]: the model's state and, when EkfParams.estimate_wind is
// set, an unknown constant acceleration d (m/s^2, "wind", SPEC 2 disturbance.wind) the model
// lacks, as a random walk. Prediction over one sample time ts:
//     x+ = f_d(x, u) + G d,   d+ = d,   G = [ts^2/2 I3; ts I3; 0]  (nx x 3),
// i.e. d held constant over the step, entering where the process noise does. With the wind
// off, d stays exactly 0 with zero covariance and the filter is the plain nx-state EKF.
//
// Process noise: a white acceleration w ~ N(0, q^2 I3) (m/s^2) held constant over one
// sample time ts (the "discrete white-noise acceleration" model), entering through G, so
// Qd = q^2 G G'. The attitude states get a small random walk of density q_att
// (rad/sqrt(s)), Qd_att = q_att^2 ts I; it keeps P positive definite where attitude is only
// weakly observable through the velocity. The wind gets a random walk of density q_d
// (m/s^2/sqrt(s)), Qd_d = q_d^2 ts I3. For the double integrator with the exact
// discretisation this Qd and G are exact; for the nonlinear model with drag they are the
// usual first-order approximation (the drag acts on the wind's velocity within one step:
// a relative error of drag * ts / 2 = 0.25 % at 0.1 1/s and 0.05 s).
//
// Outliers and resets (PX4 EKF2's pattern). A fix whose NIS exceeds nis_gate is rejected and
// the filter keeps predicting. Once no fix has been accepted for reset_after seconds (PX4:
// 7 s of dead reckoning, reset_timeout_max), the next rejected fix resets the position to it
// instead: p = z, P_pp = R, the position decorrelated from the rest, and the velocity (and
// wind) variance raised to at least its initial value, since a filter the GNSS has
// contradicted for that long has drifted through them. Such a reset is bounded (P returns
// to the prior's size, not to infinity) and reported (EkfUpdateResult::reset, reset_count).
//
// Why a NIS gate holds a 20 m, 2 s glitch: converged on 20 Hz fixes of sigma 0.1 m with
// q = 0.1 m/s^2 (ThrustAttitude, hover), the position std is 0.032 m; 2 s of pure prediction
// grow it to 0.14 m (0.17 m with the wind states, q_d = 0.01), so S ~ 0.03 m^2 and a 20 m
// innovation has NIS ~ 1e4 against a 99.9 % gate of 16.27. The gate would pass a 20 m offset
// only once the position std reached ~5 m: after ~99 s of prediction without the wind states
// (drag bounds the velocity variance) and ~22 s with them. The reset timeout (a few s) acts
// long before either; tests/estimation/test_ekf_gnss.cpp checks the 2 s case.
//
// A covariance that has lost its meaning (a non-finite entry, or a variance that rounding
// made <= 0: the Joseph update of a prior of ~1e30 m^2 down to a fix's 0.01 m^2 cancels to
// noise) is restarted at the next valid fix: p = z, P_pp = R, every other variance at its
// initial value, no correlations (the velocity, attitude and wind estimates are kept), and
// reported as a reset. Before, its NaN made every later innovation covariance fail to
// factorise and the filter ignored all fixes for good (a run at dt = 10 s, whose Euler
// prediction diverges, kept an estimate 211 km from the truth for 2900 s).
// A prior that is meaningful but enormous (a diverged prediction far from the fix, with a
// P wide enough to cover it) passes the NIS gate; its gain's position block P_pp S^-1
// rounds to I, and p + K (z - p) then kept the rounding of z - p, eps |z - p|: in that run
// 19 of 40 seeds ended 1 m to 3.8 km from the fixes. The position is updated as
// z - R S^-1 (z - p), the same value in exact arithmetic and exact in this limit, and the
// position block of I - K H is R S^-1 likewise.
//
// Allocation-free: every matrix is fixed-size (nz = nx + 3 = 9 or 11) and the 3x3
// innovation covariance is factorised with a fixed-size LLT. No step throws.

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>

#include "sidestep/model/checks.hpp"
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
  /// Time without an accepted fix (s) after which a gated fix resets the position to it
  /// instead of being rejected; > 0. Infinity never resets (the default).
  double reset_after = std::numeric_limits<double>::infinity();
  /// Estimate an unknown constant acceleration d (wind, m/s^2) as three extra states.
  bool estimate_wind = false;
  /// q_d, density of the random walk on each wind axis (m/s^2/sqrt(s)); >= 0, 0: a constant.
  double wind_process_noise = 0.01;
  /// 1-sigma of P0 on each wind axis (m/s^2); > 0 when estimate_wind.
  double initial_std_wind = 0.5;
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
  bool accepted = false;  ///< the fix passed the gate and was fused (x and P updated)
  /// The fix failed the gate after reset_after s without an accepted fix, and the position
  /// was reset to it (accepted stays false); or the covariance had lost its meaning and the
  /// filter restarted from the fix (see the top).
  bool reset = false;
  /// nu = z - p_predicted (m), before any update or reset; zero when the fix was invalid or
  /// not finite.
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
  static constexpr int kNd = 3;        ///< number of wind states
  static constexpr int kNz = kNx + kNd;  ///< filter states [x, d]

  using FilterMatrix = Eigen::Matrix<double, kNz, kNz>;  ///< covariance of [x, d] (nz x nz)
  using GainMatrix = Eigen::Matrix<double, kNz, 3>;      ///< K (nz x 3)
  using WindInputMatrix = Eigen::Matrix<double, kNx, kNd>;  ///< G (nx x 3)

  /// Throws std::invalid_argument on a negative or non-finite noise, a non-positive
  /// initial std, gate or reset time (setup only). The state starts at zero with P0.
  Ekf(DiscreteModel<Model> model, const EkfParams& params) : model_(model), params_(params) {
    if (!finite_nonnegative(params.process_noise))
      throw std::invalid_argument("EkfParams.process_noise must be finite and >= 0");
    if (!finite_nonnegative(params.attitude_process_noise))
      throw std::invalid_argument("EkfParams.attitude_process_noise must be finite and >= 0");
    if (!finite_positive(params.initial_std_position) ||
        !finite_positive(params.initial_std_velocity) ||
        !finite_positive(params.initial_std_attitude))
      throw std::invalid_argument("EkfParams.initial_std_* must be finite and > 0");
    if (!(params.nis_gate > 0.0))
      throw std::invalid_argument("EkfParams.nis_gate must be > 0 (infinity: no gating)");
    if (!(params.reset_after > 0.0))
      throw std::invalid_argument("EkfParams.reset_after must be > 0 (infinity: no reset)");
    if (params.estimate_wind) {
      if (!finite_nonnegative(params.wind_process_noise))
        throw std::invalid_argument("EkfParams.wind_process_noise must be finite and >= 0");
      if (!finite_positive(params.initial_std_wind))
        throw std::invalid_argument("EkfParams.initial_std_wind must be finite and > 0");
    }
    const double ts = model_.sample_time();
    process_covariance_ = discrete_process_covariance(ts, params_);
    wind_input_.setZero();
    wind_input_.template topRows<3>().diagonal().setConstant(ts * ts / 2.0);
    wind_input_.template middleRows<3>(3).diagonal().setConstant(ts);
    if (params_.estimate_wind) wind_process_variance_ = square(params_.wind_process_noise) * ts;
    reset(State::Zero());
  }

  /// x = x0, d = 0, P = diag(initial_std^2) on position, velocity, attitude and wind (zero
  /// on the wind when it is not estimated); clock at time (s).
  void reset(const State& x0, double time = 0.0) {
    reset_with_wind(x0, Eigen::Vector3d::Zero(), initial_covariance(), time);
  }

  /// x = x0, P_xx = p0 (nx x nx, symmetric positive definite; the caller's responsibility),
  /// d = 0 with its initial variance, uncorrelated with x.
  void reset(const State& x0, const StateMatrix& p0, double time = 0.0) {
    FilterMatrix full = FilterMatrix::Zero();
    full.template topLeftCorner<kNx, kNx>() = p0;
    full.template bottomRightCorner<kNd, kNd>().diagonal().setConstant(initial_wind_variance());
    reset_with_wind(x0, Eigen::Vector3d::Zero(), full, time);
  }

  /// x = x0, d = wind0 (m/s^2), P = p0 (nz x nz). Without wind estimation d and its rows and
  /// columns of P are set to zero whatever is passed. Clears the rejection and reset counts.
  void reset_with_wind(const State& x0, const Eigen::Vector3d& wind0, const FilterMatrix& p0,
                       double time = 0.0) {
    state_ = x0;
    covariance_ = p0;
    if (params_.estimate_wind) {
      wind_ = wind0;
    } else {
      wind_.setZero();
      covariance_.template bottomRows<kNd>().setZero();
      covariance_.template rightCols<kNd>().setZero();
    }
    time_ = time;
    last_accepted_time_ = time;
    rejected_in_a_row_ = 0;
    reset_count_ = 0;
  }

  /// One sample time ts: x <- f_d(x, u) + G d, P <- F P F' + Qd with
  /// F = [A G; 0 I] (nz x nz), A = d f_d / dx at the prior x.
  /// Returns false for an input that is not finite or a prediction that overflows: x is then
  /// kept and P <- P + Qd (a step without motion, whose uncertainty still grows), so that
  /// the next fix can correct it; taken, one such step made x and P NaN for good (the
  /// innovation's LLT failed before the gate, so no fix was ever fused or reset it again).
  bool predict(const Input& u) {
    State next;
    StateMatrix a;
    InputMatrix b;
    FilterMatrix f = FilterMatrix::Identity();
    bool finite = u.allFinite();
    if (finite) {
      model_.step_with_jacobians(state_, u, next, a, b);
      next += wind_input_ * wind_;
      f.template topLeftCorner<kNx, kNx>() = a;
      if (params_.estimate_wind) f.template topRightCorner<kNx, kNd>() = wind_input_;
      finite = next.allFinite() && a.allFinite();
    }
    if (finite) {
      const FilterMatrix predicted = f * covariance_ * f.transpose();
      finite = predicted.allFinite();
      if (finite) {
        state_ = next;
        covariance_ = predicted;
      }
    }
    covariance_.template topLeftCorner<kNx, kNx>() += process_covariance_;
    covariance_.template bottomRightCorner<kNd, kNd>().diagonal().array() +=
        wind_process_variance_;
    symmetrise(covariance_);
    time_ += model_.sample_time();
    return finite;
  }

  /// Fuses a position fix taken at the filter's current time: H = [I3 0] (3 x nz),
  /// R = sigma^2 I3, K = P H' S^-1 with S = H P H' + R factorised by LLT, and the Joseph
  /// form P = (I - K H) P (I - K H)' + K R K', which stays symmetric positive semidefinite
  /// for any gain, unlike (I - K H) P. Ignores (accepted = false, x and P untouched) a fix
  /// that is invalid, not finite or has sigma <= 0, or a sigma whose variance is not finite
  /// (above ~1e154 m: such a fix carries no information, and inf * 0 in the Joseph form made
  /// P NaN for good). A fix past the NIS gate is rejected, or resets the position once no fix
  /// has been accepted for reset_after s (see the top).
  EkfUpdateResult update_position(const GnssFix& fix) {
    EkfUpdateResult result;
    if (!fix.valid || !fix.position.allFinite() || !std::isfinite(fix.sigma) || !(fix.sigma > 0.0))
      return result;

    const double variance = square(fix.sigma);  // R = variance I3 (m^2)
    if (!std::isfinite(variance)) return result;
    result.innovation = fix.position - state_.template head<3>();
    // P H' is the first three columns of P (nz x 3); H P H' its top 3x3 block.
    const GainMatrix p_ht = covariance_.template leftCols<3>();
    Eigen::Matrix3d innovation_cov = p_ht.template topRows<3>();
    innovation_cov.diagonal().array() += variance;
    const Eigen::LLT<Eigen::Matrix3d> s_factor(innovation_cov);
    // S = H P H' + R is positive definite for a meaningful P.
    if (s_factor.info() != Eigen::Success || !covariance_meaningful(covariance_)) {
      restart_from_fix(fix.position, variance);
      result.reset = true;
      return result;
    }
    result.nis = result.innovation.dot(s_factor.solve(result.innovation));
    if (!(result.nis <= params_.nis_gate)) {
      ++rejected_in_a_row_;
      if (time_since_accepted() >= params_.reset_after - kTimeTolerance) {
        reset_position(fix.position, variance);
        result.reset = true;
      }
      return result;
    }

    // K = P H' S^-1, i.e. K' = S^-1 (P H')' since S is symmetric. Its position rows are
    // P_pp S^-1 = I - R S^-1 (P_pp = S - R): the position's update and the position block of
    // I - K H are formed from R S^-1, which is exact where I - P_pp S^-1 would cancel (see
    // the top).
    const GainMatrix gain = s_factor.solve(p_ht.transpose()).transpose();
    const Eigen::Matrix3d r_s_inv = variance * s_factor.solve(Eigen::Matrix3d::Identity());
    FilterMatrix i_minus_kh = FilterMatrix::Identity();
    i_minus_kh.template leftCols<3>() -= gain;
    i_minus_kh.template topLeftCorner<3, 3>() = r_s_inv;
    FilterMatrix posterior = i_minus_kh * covariance_ * i_minus_kh.transpose() +
                             variance * gain * gain.transpose();
    symmetrise(posterior);
    if (!covariance_meaningful(posterior) || !gain.allFinite()) {
      restart_from_fix(fix.position, variance);
      result.reset = true;
      return result;
    }
    // p+ = p + (I - R S^-1) (z - p) = z - R S^-1 (z - p).
    state_.template head<3>() = fix.position - r_s_inv * result.innovation;
    state_.template tail<kNx - 3>() += gain.template middleRows<kNx - 3>(3) * result.innovation;
    if (params_.estimate_wind) wind_ += gain.template bottomRows<kNd>() * result.innovation;
    covariance_ = posterior;
    last_accepted_time_ = time_;
    rejected_in_a_row_ = 0;
    result.accepted = true;
    return result;
  }

  const State& state() const { return state_; }  ///< x (nx)
  /// P_xx (nx x nx), the model states' block of the filter covariance.
  StateMatrix covariance() const { return covariance_.template topLeftCorner<kNx, kNx>(); }
  /// P of [x, d] (nz x nz); the wind rows and columns are zero without wind estimation.
  const FilterMatrix& filter_covariance() const { return covariance_; }
  /// d, the estimated unknown acceleration (m/s^2); zero without wind estimation.
  const Eigen::Vector3d& wind_estimate() const { return wind_; }
  /// P_dd (3 x 3, (m/s^2)^2); zero without wind estimation.
  Eigen::Matrix3d wind_covariance() const {
    return covariance_.template bottomRightCorner<kNd, kNd>();
  }
  /// 1-sigma of each wind axis (m/s^2).
  Eigen::Vector3d wind_std() const {
    return covariance_.diagonal().template tail<kNd>().cwiseSqrt();
  }
  double time() const { return time_; }  ///< time of the estimate (s)
  const EkfParams& params() const { return params_; }
  const DiscreteModel<Model>& model() const { return model_; }
  const StateMatrix& process_covariance() const { return process_covariance_; }  ///< Qd (nx x nx)
  const WindInputMatrix& wind_input() const { return wind_input_; }  ///< G (nx x 3)

  /// Time of the last accepted fix, or of the last reset (s).
  double last_accepted_time() const { return last_accepted_time_; }
  /// time() - last_accepted_time() (s).
  double time_since_accepted() const { return time_ - last_accepted_time_; }
  /// Valid fixes rejected by the gate since the last accepted fix or reset.
  std::int64_t rejected_in_a_row() const { return rejected_in_a_row_; }
  /// Position resets after a rejection timeout since reset() / reset_with_wind().
  std::int64_t reset_count() const { return reset_count_; }

  /// 1-sigma of each position axis (m): sqrt of the diagonal of P's position block.
  Eigen::Vector3d position_std() const {
    return covariance_.diagonal().template head<3>().cwiseSqrt();
  }

  /// Normalised estimation error squared (x - truth)' P_xx^-1 (x - truth) (-) over the
  /// model's states, chi-square with nx dof for a consistent filter.
  double nees(const State& truth) const {
    const State error = state_ - truth;
    const Eigen::LDLT<StateMatrix> p_factor(covariance_.template topLeftCorner<kNx, kNx>());
    return error.dot(p_factor.solve(error));
  }

  /// NEES over [x, d] (nx + 3 dof) with the true wind (m/s^2); over x alone (nx dof) without
  /// wind estimation.
  double nees(const State& truth, const Eigen::Vector3d& true_wind) const {
    if (!params_.estimate_wind) return nees(truth);
    Eigen::Matrix<double, kNz, 1> error;
    error << state_ - truth, wind_ - true_wind;
    const Eigen::LDLT<FilterMatrix> p_factor(covariance_);
    return error.dot(p_factor.solve(error));
  }

  /// (d - true_wind)' P_dd^-1 (d - true_wind) (-), chi-square with 3 dof; NaN without wind
  /// estimation.
  double wind_nees(const Eigen::Vector3d& true_wind) const {
    if (!params_.estimate_wind) return std::numeric_limits<double>::quiet_NaN();
    const Eigen::Vector3d error = wind_ - true_wind;
    const Eigen::LDLT<Eigen::Matrix3d> p_factor(wind_covariance());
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
  /// Slack on the reset timeout (s), so that a timeout of k ts meets the k-th step although
  /// the clock is a floating-point sum of ts.
  static constexpr double kTimeTolerance = 1e-9;

  static double square(double v) { return v * v; }
  static void symmetrise(FilterMatrix& m) { m = 0.5 * (m + m.transpose()).eval(); }

  double initial_wind_variance() const {
    return params_.estimate_wind ? square(params_.initial_std_wind) : 0.0;
  }

  /// Finite, with every variance of the filter's states > 0 (the wind's only when estimated:
  /// without it its rows and columns are zero).
  bool covariance_meaningful(const FilterMatrix& p) const {
    if (!p.allFinite()) return false;
    const int states = params_.estimate_wind ? kNz : kNx;
    return (p.diagonal().head(states).array() > 0.0).all();
  }

  /// P0: diag(initial_std^2) on position, velocity, attitude and wind (zero on the wind when
  /// it is not estimated), no correlations.
  FilterMatrix initial_covariance() const {
    FilterMatrix p0 = FilterMatrix::Zero();
    auto variances = p0.diagonal();
    variances.template head<3>().setConstant(square(params_.initial_std_position));
    variances.template segment<3>(3).setConstant(square(params_.initial_std_velocity));
    if constexpr (kNa > 0) {
      variances.template segment<kNa>(6).setConstant(square(params_.initial_std_attitude));
    }
    variances.template tail<kNd>().setConstant(initial_wind_variance());
    return p0;
  }

  /// The covariance had lost its meaning (see the top): forgotten (P0), then the position
  /// reset to the fix; the other estimates are kept.
  void restart_from_fix(const Eigen::Vector3d& position, double variance) {
    covariance_ = initial_covariance();
    reset_position(position, variance);
  }

  /// p = measured position, P_pp = variance I3, position uncorrelated with the rest; the
  /// velocity and wind variances raised to at least their initial values.
  void reset_position(const Eigen::Vector3d& position, double variance) {
    state_.template head<3>() = position;
    covariance_.template topRows<3>().setZero();
    covariance_.template leftCols<3>().setZero();
    covariance_.diagonal().template head<3>().setConstant(variance);
    // Raising a diagonal entry adds a positive semidefinite matrix: P stays PSD.
    auto velocity_variance = covariance_.diagonal().template segment<3>(3);
    velocity_variance = velocity_variance.cwiseMax(square(params_.initial_std_velocity));
    if (params_.estimate_wind) {
      auto wind_variance = covariance_.diagonal().template tail<kNd>();
      wind_variance = wind_variance.cwiseMax(initial_wind_variance());
    }
    last_accepted_time_ = time_;
    rejected_in_a_row_ = 0;
    ++reset_count_;
  }

  DiscreteModel<Model> model_;
  EkfParams params_;
  StateMatrix process_covariance_ = StateMatrix::Zero();  ///< Qd (nx x nx), fixed by ts
  WindInputMatrix wind_input_ = WindInputMatrix::Zero();  ///< G (nx x 3), fixed by ts
  double wind_process_variance_ = 0.0;  ///< q_d^2 ts ((m/s^2)^2), 0 without wind estimation
  State state_ = State::Zero();                           ///< x (nx)
  Eigen::Vector3d wind_{Eigen::Vector3d::Zero()};         ///< d (m/s^2)
  FilterMatrix covariance_ = FilterMatrix::Identity();    ///< P of [x, d] (nz x nz)
  double time_ = 0.0;                                     ///< s
  double last_accepted_time_ = 0.0;                       ///< s
  std::int64_t rejected_in_a_row_ = 0;
  std::int64_t reset_count_ = 0;
};

}  // namespace sidestep
