#pragma once
// The nonlinear MPC's optimal control problem (SPEC 1 "Optimal control problem" and
// "Obstacles") in single-shooting form, as an AlmProblem (solver/problem.hpp).
//
// Variables: the stacked inputs z = [u_0; ...; u_{N-1}] (n = nu N). The states are not
// variables: x_0 is given and x_{k+1} = f_d(x_k, u_k) (DiscreteModel).
//
//   f(z) = sum_{k=0}^{N-1} [ qp ||p_k - p*_k||^2 + qv ||v_k||^2 + r ||u_k - u_ref||^2 ]
//          + qN ||p_N - p*_N||^2 + qvN ||v_N||^2
//   lo <= z <= hi      (u_min <= u_k <= u_max, repeated per stage)
//   c(z) <= 0 with     c_i = (r_j + r_s)^2 - ||p_k - c_j(t0 + k ts)||^2,
//                      i = (k - 1) M + j,   stage k = 1..N,  active sphere j = 0..M-1
//
// so the constraints are stored k-major: the M spheres of stage 1, then those of stage 2,
// ... (m = N M). p_k, v_k are the first six states (both models put p, v first).
//
// A deviation from SPEC 1 ("every stage k = 1..N ... exactly"): a stage whose position no
// input can change is data, not a decision. With explicit Euler p_1 = p_0 + ts v_0 whatever
// u_0 is (first_stage_fixed()). When x_0 already takes p_1 inside a shell (an estimate on
// the shell, a sphere closing in), c_1j > 0 for every z: the problem as SPEC 1 states it has
// no solution, and an augmented Lagrangian raises rho without bound on a violation it cannot
// reduce. Stage 1 then takes min(c_i, 0) <= 0 instead (it stays where x_0 puts it); every
// later stage keeps the exact constraint, which can itself have no solution when the inputs
// cannot move p_2, p_3 far enough in time (the attitude lags its reference). On the seed's
// dynamic-obstacle run, whose sphere drifts over the target, 82 of 500 steps did not
// converge before this and 60 with it; the rest were such steps (30 remain since the
// controller forgets an unconverged solve's multipliers, ocp/nmpc.hpp). At a fixed stage 1 the
// penalty's gradient and Gauss-Newton terms for p_1 are still formed as for any stage; they
// change nothing, since B_0's position rows, through which alone they reach z, are zero.
//
// psi and grad psi come from one forward simulation and one reverse (adjoint) sweep, O(N):
//   lambda_N = dPhi/dx_N + sum_j mu_Nj dc_Nj/dx_N
//   lambda_k = dl_k/dx_k + sum_j mu_kj dc_kj/dx_k + A_k' lambda_{k+1}      (k = N-1..1)
//   grad_{u_k} psi = dl_k/du_k + B_k' lambda_{k+1}                         (k = N-1..0)
// with mu_kj = max(0, y_i + rho c_i) and A_k, B_k the Jacobians of f_d stored by the
// forward pass. Every evaluation is allocation-free: the workspaces are sized once in the
// constructor and are `mutable` because the AlmProblem calls are const.
//
// Not thread-safe: one problem object per controller (its evaluations share workspaces).

#include <Eigen/Core>
#include <algorithm>
#include <cassert>
#include <cmath>
#include <limits>
#include <span>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include "sidestep/io/scenario.hpp"
#include "sidestep/model/checks.hpp"
#include "sidestep/model/discrete_model.hpp"
#include "sidestep/model/sphere.hpp"
#include "sidestep/model/thrust_attitude.hpp"
#include "sidestep/solver/problem.hpp"
#include "sidestep/solver/set_zero.hpp"

namespace sidestep {

namespace detail {

/// The trigonometric functions of a thrust-attitude state's roll phi and pitch theta, with
/// the angles they belong to: the NMPC problem evaluates them once per stage state and
/// reuses them where the same angles come back (see NmpcProblem::step_with_jacobians).
struct AttitudeTrig {
  double phi = std::numeric_limits<double>::quiet_NaN();  // NaN: equal to no angle
  double theta = std::numeric_limits<double>::quiet_NaN();
  double cphi = 0.0, sphi = 0.0, cth = 0.0, sth = 0.0;

  static AttitudeTrig of(const ThrustAttitude::State& x) {
    const double phi = x(6), theta = x(7);
    return {phi, theta, std::cos(phi), std::sin(phi), std::cos(theta), std::sin(theta)};
  }
  /// Whether these are x's (bitwise the same angles; never after a NaN angle).
  bool belongs_to(const ThrustAttitude::State& x) const { return phi == x(6) && theta == x(7); }
};

/// One explicit-Euler step of the thrust-attitude model, x -> next, with the trigonometric
/// functions of x given (trig = AttitudeTrig::of(x)). Same equations and the same operations
/// as ThrustAttitude::derivative and DiscreteModel::step; the tests hold the two equal.
inline void thrust_attitude_euler_next(const ThrustAttitudeParams& prm, double ts,
                                       const ThrustAttitude::State& x,
                                       const ThrustAttitude::Input& u, const AttitudeTrig& trig,
                                       ThrustAttitude::State& next) {
  const double phi = x(6), theta = x(7), thrust = u(0);
  const double cphi = trig.cphi, sphi = trig.sphi, cth = trig.cth, sth = trig.sth;
  next.head<3>() = x.head<3>() + ts * x.segment<3>(3);
  const Eigen::Vector3d& d = prm.external_acceleration;
  next(3) = x(3) + ts * (cphi * sth * thrust - prm.drag_x * x(3) + d(0));
  next(4) = x(4) + ts * (-sphi * thrust - prm.drag_y * x(4) + d(1));
  next(5) = x(5) + ts * (cphi * cth * thrust - prm.drag_z * x(5) - prm.gravity + d(2));
  next(6) = phi + ts * (prm.gain_roll * u(1) - phi) / prm.tau_roll;
  next(7) = theta + ts * (prm.gain_pitch * u(2) - theta) / prm.tau_pitch;
}

/// thrust_attitude_euler_next with the Jacobians, the trigonometric functions evaluated once
/// for both (DiscreteModel evaluates them twice, in derivative() and derivative_jacobians()).
/// Writes only the entries of A = I + ts df/dx and B = ts df/du that depend on the state:
/// the constant ones are set once by init_thrust_attitude_euler_jacobians().
inline void thrust_attitude_euler_step(const ThrustAttitudeParams& prm, double ts,
                                       const ThrustAttitude::State& x,
                                       const ThrustAttitude::Input& u, const AttitudeTrig& trig,
                                       ThrustAttitude::State& next,
                                       ThrustAttitude::StateMatrix& a,
                                       ThrustAttitude::InputMatrix& b) {
  thrust_attitude_euler_next(prm, ts, x, u, trig, next);
  const double thrust = u(0);
  const double cphi = trig.cphi, sphi = trig.sphi, cth = trig.cth, sth = trig.sth;
  a(3, 6) = -ts * sphi * sth * thrust;
  a(3, 7) = ts * cphi * cth * thrust;
  a(4, 6) = -ts * cphi * thrust;
  a(5, 6) = -ts * sphi * cth * thrust;
  a(5, 7) = -ts * cphi * sth * thrust;
  b(3, 0) = ts * cphi * sth;
  b(4, 0) = -ts * sphi;
  b(5, 0) = ts * cphi * cth;
}

/// A' lambda and B' lambda for the thrust-attitude Euler Jacobians, reading only their
/// non-zeros: A is the identity plus a(i, i+3) = ts (i < 3), the drag terms a(3..5, 3..5)
/// on the diagonal and the attitude columns a(3..5, 6..7); B has b(3..5, 0), b(6, 1),
/// b(7, 2). 21 multiply-adds instead of 88 dense, and a short dependency chain between
/// stages, which is what bounds the adjoint sweep. The tests hold it to finite differences.
inline void thrust_attitude_euler_transposed_products(const ThrustAttitude::StateMatrix& a,
                                                      const ThrustAttitude::InputMatrix& b,
                                                      const ThrustAttitude::State& lambda,
                                                      ThrustAttitude::State& a_part,
                                                      ThrustAttitude::Input& b_part) {
  a_part(0) = lambda(0);
  a_part(1) = lambda(1);
  a_part(2) = lambda(2);
  a_part(3) = a(0, 3) * lambda(0) + a(3, 3) * lambda(3);
  a_part(4) = a(1, 4) * lambda(1) + a(4, 4) * lambda(4);
  a_part(5) = a(2, 5) * lambda(2) + a(5, 5) * lambda(5);
  a_part(6) = a(3, 6) * lambda(3) + a(4, 6) * lambda(4) + a(5, 6) * lambda(5) +
              a(6, 6) * lambda(6);
  a_part(7) = a(3, 7) * lambda(3) + a(5, 7) * lambda(5) + a(7, 7) * lambda(7);
  b_part(0) = b(3, 0) * lambda(3) + b(4, 0) * lambda(4) + b(5, 0) * lambda(5);
  b_part(1) = b(6, 1) * lambda(6);
  b_part(2) = b(7, 2) * lambda(7);
}

/// The state-independent entries of the thrust-attitude Euler Jacobians (see above).
inline void init_thrust_attitude_euler_jacobians(const ThrustAttitudeParams& prm, double ts,
                                                 ThrustAttitude::StateMatrix& a,
                                                 ThrustAttitude::InputMatrix& b) {
  a.setIdentity();
  a(0, 3) = ts;
  a(1, 4) = ts;
  a(2, 5) = ts;
  a(3, 3) = 1.0 - ts * prm.drag_x;
  a(4, 4) = 1.0 - ts * prm.drag_y;
  a(5, 5) = 1.0 - ts * prm.drag_z;
  a(6, 6) = 1.0 - ts / prm.tau_roll;
  a(7, 7) = 1.0 - ts / prm.tau_pitch;
  b.setZero();
  b(6, 1) = ts * prm.gain_roll / prm.tau_roll;
  b(7, 2) = ts * prm.gain_pitch / prm.tau_pitch;
}

}  // namespace detail

template <ContinuousModel Model>
class NmpcProblem {
 public:
  using Discrete = DiscreteModel<Model>;
  using State = typename Model::State;
  using Input = typename Model::Input;
  using StateMatrix = typename Model::StateMatrix;
  using InputMatrix = typename Model::InputMatrix;
  static constexpr int kNx = Model::kNx;
  static constexpr int kNu = Model::kNu;
  static_assert(kNx >= 6, "the cost and the obstacles need p (3) and v (3) as the first states");

  /// Sizes every workspace: the horizon N (>= 1) and at most `max_spheres` (>= 0) obstacles
  /// per solve. u_ref starts as the model's hover input; x0 and p*_k start at zero.
  /// Throws std::invalid_argument for N < 1, max_spheres < 0, a negative or non-finite
  /// weight, or input bounds that are non-finite or have min > max.
  NmpcProblem(const Discrete& model, int horizon, const CostWeights& weights,
              const Input& input_min, const Input& input_max, int max_spheres)
      : model_(model),
        horizon_(horizon),
        weights_(weights),
        sphere_capacity_(max_spheres),
        input_reference_(model.model().hover_input()) {
    if (horizon < 1) throw std::invalid_argument("NmpcProblem: horizon must be >= 1");
    if (max_spheres < 0) throw std::invalid_argument("NmpcProblem: max_spheres must be >= 0");
    for (const double w : {weights.position, weights.velocity, weights.input,
                           weights.terminal_position, weights.terminal_velocity}) {
      if (!finite_nonnegative(w)) {
        throw std::invalid_argument("NmpcProblem: cost weights must be finite and >= 0");
      }
    }
    if (!(input_min.allFinite() && input_max.allFinite())) {
      throw std::invalid_argument("NmpcProblem: input bounds must be finite");
    }
    if ((input_min.array() > input_max.array()).any()) {
      throw std::invalid_argument("NmpcProblem: input bounds need min <= max");
    }
    lower_ = input_min.replicate(horizon, 1);
    upper_ = input_max.replicate(horizon, 1);
    states_.assign(horizon + 1, State::Zero());
    trial_states_.assign(horizon + 1, State::Zero());
    references_.assign(horizon + 1, Eigen::Vector3d::Zero());
    state_gradients_.assign(horizon + 1, State::Zero());
    costates_.assign(horizon + 1, State::Zero());
    state_jacobians_.assign(horizon, StateMatrix::Identity());
    input_jacobians_.assign(horizon, InputMatrix::Zero());
    attitude_trig_.assign(horizon, detail::AttitudeTrig{});
    trial_trig_.assign(horizon, detail::AttitudeTrig{});
    keep_out_radius_sq_.assign(max_spheres, 0.0);
    stage_centers_.assign(static_cast<std::size_t>(horizon) * max_spheres,
                          Eigen::Vector3d::Zero());
    if constexpr (std::is_same_v<Model, ThrustAttitude>) {
      if (model.integrator() == Integrator::Euler) {
        for (int k = 0; k < horizon; ++k) {
          detail::init_thrust_attitude_euler_jacobians(model.model().params,
                                                       model.sample_time(), state_jacobians_[k],
                                                       input_jacobians_[k]);
        }
      }
    }
    update_input_scaling();
    update_first_stage_fixed();
  }

  // ---- sizes and bounds (AlmProblem) ----

  int horizon() const { return horizon_; }
  int num_variables() const { return kNu * horizon_; }
  /// m = N M for the M spheres of the last set_obstacles().
  int num_constraints() const { return horizon_ * num_spheres_; }
  /// The largest m any solve can have (N times the sphere capacity): size solvers by this.
  int max_constraints() const { return horizon_ * sphere_capacity_; }
  int num_spheres() const { return num_spheres_; }
  /// p_1 depends on no input (explicit Euler): stage 1's constraints are min(c_i, 0) <= 0.
  bool first_stage_fixed() const { return first_stage_fixed_; }
  int sphere_capacity() const { return sphere_capacity_; }
  const Eigen::VectorXd& lower_bounds() const { return lower_; }  // n
  const Eigen::VectorXd& upper_bounds() const { return upper_; }  // n
  const Discrete& model() const { return model_; }
  const CostWeights& weights() const { return weights_; }

  // ---- per-solve data (allocation-free) ----

  /// x_0, the state the prediction starts from.
  void set_initial_state(const State& x0) { states_[0] = trial_states_[0] = x0; }
  const State& initial_state() const { return states_[0]; }

  /// The same target position p* (m) for every stage k = 0..N.
  void set_reference(const Eigen::Vector3d& target) {
    std::fill(references_.begin(), references_.end(), target);
  }
  /// p*_k (m) for one stage, 0 <= stage <= N.
  void set_reference(int stage, const Eigen::Vector3d& target) {
    assert(stage >= 0 && stage <= horizon_);
    references_[stage] = target;
  }
  /// p*_0..p*_N (m) at once; `targets` holds N + 1 positions.
  void set_references(std::span<const Eigen::Vector3d> targets) {
    assert(static_cast<int>(targets.size()) == horizon_ + 1);
    std::copy(targets.begin(), targets.end(), references_.begin());
  }
  const Eigen::Vector3d& reference(int stage) const { return references_[stage]; }

  /// Replaces the prediction model's parameters (e.g. its external acceleration, the wind
  /// estimate) keeping N, ts and the integrator; u_ref becomes the new model's hover input.
  /// The constant Jacobian entries do not depend on an external acceleration, so they stay.
  void set_model(const Model& model) {
    model_.set_model(model);
    input_reference_ = model.hover_input();
    update_input_scaling();
    update_first_stage_fixed();
  }

  /// u_ref of the input cost (defaults to the model's hover input).
  void set_input_reference(const Input& u_ref) { input_reference_ = u_ref; }
  const Input& input_reference() const { return input_reference_; }

  /// The obstacles of this solve, seen at time t0 (s): stage k = 1..N keeps out of the
  /// sphere of radius r_j + safety_margin (m) around c_j(t0 + k ts). Takes the first
  /// sphere_capacity() usable spheres, in order, and returns how many it took (sphere j of
  /// the constraint layout is the j-th taken). Changes num_constraints().
  /// A sphere whose centre, velocity or radius is not finite says nowhere to keep out of, and
  /// is skipped: taken, its NaN constraints made the violation read 0 (max(0, NaN)) and hid
  /// the spheres after it from the fallback's check. A radius below 0 counts as 0 (the
  /// keep-out is then the safety margin alone), not as |r + margin|.
  int set_obstacles(std::span<const Sphere> spheres, double t0, double safety_margin) {
    const auto usable = [](const Sphere& sphere) {
      return sphere.center.allFinite() && sphere.velocity.allFinite() && std::isfinite(sphere.radius);
    };
    // First how many, since the constraint layout (constraint_index) depends on it.
    num_spheres_ = 0;
    for (const Sphere& sphere : spheres) {
      if (num_spheres_ == sphere_capacity_) break;
      if (usable(sphere)) ++num_spheres_;
    }
    const double ts = model_.sample_time();
    int j = 0;
    for (const Sphere& sphere : spheres) {
      if (j == num_spheres_) break;
      if (!usable(sphere)) continue;
      const double keep_out_radius = std::max(sphere.radius, 0.0) + safety_margin;
      keep_out_radius_sq_[j] = keep_out_radius * keep_out_radius;
      for (int k = 1; k <= horizon_; ++k) {
        stage_centers_[constraint_index(k, j)] = sphere.center_at(t0 + k * ts);
      }
      ++j;
    }
    return num_spheres_;
  }
  void clear_obstacles() { num_spheres_ = 0; }

  /// Index of the constraint of stage k (1..N) and active sphere j (0..M-1) in c and y.
  int constraint_index(int stage, int sphere) const {
    return (stage - 1) * num_spheres_ + sphere;
  }

  // ---- evaluations (AlmProblem; const, allocation-free, never throw) ----
  // Each one simulates from x_0 and leaves x_0..x_N in predicted_states(). The evaluations
  // without Jacobians (cost, augmented_cost, constraints) keep their rollout apart from the
  // last one with Jacobians, so that rewrite_model can follow cost evaluations at trials.
  // y must hold num_constraints() multipliers (>= 0); rho > 0.

  /// f(z), the plain cost.
  double cost(ConstVectorRef z) const { return rollout(z); }

  /// psi(z; y, rho); equals f(z) when m == 0. No Jacobians are computed.
  double augmented_cost(ConstVectorRef z, ConstVectorRef y, double rho) const {
    const double f = rollout(z);
    return f + penalty<false>(trial_states_, y, rho);
  }

  /// Writes grad psi (n) to `grad` and returns psi(z; y, rho).
  double augmented_cost_gradient(ConstVectorRef z, ConstVectorRef y, double rho,
                                 VectorRef grad) const {
    const double f = rollout_with_jacobians(z);
    const double psi = f + penalty<true>(states_, y, rho);
    adjoint_sweep(z, grad);
    return psi;
  }

  /// Writes c(z) (m, layout above) to `c`; c_i > 0 is a violation (m^2). A fixed first
  /// stage's entries are min(c_i, 0) (see the header).
  void constraints(ConstVectorRef z, VectorRef c) const {
    rollout(z);
    for (int k = 1; k <= horizon_; ++k) {
      const Eigen::Vector3d p = trial_states_[k].template head<3>();
      const bool relaxed = stage_relaxed(k);
      for (int j = 0; j < num_spheres_; ++j) {
        const int i = constraint_index(k, j);
        c(i) = keep_out_value(j, p - stage_centers_[i], relaxed);
      }
    }
  }

  // ---- the Gauss-Newton model (GaussNewtonSolver, solver/gauss_newton.hpp) ----

  /// Writes grad psi (n) to `grad`, the quadratic model of psi(.; y, rho) at z into `qp`
  /// (a BoxLqSolver<kNx, kNu>) and returns psi. In the state deviations X_k = x_k - x_k(z):
  ///   X_{k+1} = A_k X_k + B_k u_k - B_k u_k(z)   (A_k, B_k: f_d's Jacobians on the rollout)
  ///   Q_k = 2 diag(qp I3, qv I3, 0) + sum_{j active} 4 rho (p_k - c_kj)(p_k - c_kj)'
  ///   q_k = dpsi/dx_k without the dynamics (the adjoint sweep's stage gradient)
  ///   R = input_hessian() = 2 r I, plus the dynamics' curvature (add_dynamics_curvature)
  /// with the terminal weights at k = N; sphere j is active at stage k when
  /// y_i + rho c_i > 0, c_i as constraints() has it (the penalty term's Gauss-Newton Hessian
  /// rho grad c grad c'; the curvature of c, -2 mu I, is dropped). Stage 0's state terms do not depend on z
  /// (X_0 = 0) and are left out. With the thrust-attitude Euler model the dynamics'
  /// curvature is added (add_dynamics_curvature), which makes the model Newton's.
  /// ModelCurvature::GaussNewton leaves the dynamics' curvature out (a convex model).
  template <class Qp>
  double gauss_newton_model(ConstVectorRef z, ConstVectorRef y, double rho, VectorRef grad,
                            Qp& qp,
                            ModelCurvature curvature = ModelCurvature::Newton) const {
    const double f = rollout_with_jacobians(z);
    const double psi = f + penalty<true>(states_, y, rho);
    adjoint_sweep(z, grad);
    rewrite_model(z, y, rho, qp, curvature);
    return psi;
  }

  /// Writes the model of the last gauss_newton_model call again, with `curvature`, from
  /// the rollout, Jacobians and gradients that call stored: z, y and rho must be the same.
  /// Evaluations without Jacobians since (augmented_cost, cost, constraints) do not touch
  /// what it reads; one with Jacobians (augmented_cost_gradient) does.
  template <class Qp>
  void rewrite_model(ConstVectorRef z, ConstVectorRef y, double rho, Qp& qp,
                     ModelCurvature curvature) const {
    using CrossMatrix = Eigen::Matrix<double, kNu, kNx>;
    for (int k = 0; k < horizon_; ++k) {
      const Input u = input(z, k);
      const State c = -(input_jacobians_[k] * u);
      StateMatrix q = k > 0 ? gauss_newton_state_hessian(k, weights_.position,
                                                          weights_.velocity, y, rho)
                            : zeros<StateMatrix>();
      CrossMatrix cross = zeros<CrossMatrix>();
      Eigen::Matrix<double, kNu, kNu> r = input_hessian();
      if (curvature == ModelCurvature::Newton) add_dynamics_curvature(k, u, q, cross, r);
      // The model is quadratic in the deviations (X_k, u_k - u_k(z)); in (X_k, u_k) its
      // linear terms are the gradients minus the Hessian blocks times u_k(z).
      const State q_linear =
          (k > 0 ? state_gradients_[k] : State::Zero()) - cross.transpose() * u;
      const Input r_input = input_gradient(u) - r * u;
      qp.set_stage(k, state_jacobians_[k], input_jacobians_[k], c, q, cross, r, q_linear,
                   r_input);
    }
    qp.set_terminal(gauss_newton_state_hessian(horizon_, weights_.terminal_position,
                                               weights_.terminal_velocity, y, rho),
                    state_gradients_[horizon_]);
  }

  /// The input cost's gradient 2 r (u - u_ref).
  Input input_gradient(const Input& u) const {
    return (2.0 * weights_.input) * (u - input_reference_);
  }

  /// The input cost's Hessian 2 r I (kNu x kNu): exact, the input cost is quadratic.
  Eigen::Matrix<double, kNu, kNu> input_hessian() const {
    return (2.0 * weights_.input) * Eigen::Matrix<double, kNu, kNu>::Identity();
  }

  // ---- preconditioning (the ALM hands it to PANOC) ----

  /// The diagonal scaling s of z for PANOC (solver/panoc.hpp "Variable scaling"): per input
  /// channel i, s_i = 1 / sqrt(H_ii), H the Gauss-Newton Hessian of f at hover (x = 0 at
  /// level attitude, u = u_ref) for the input of stage 0, normalised to max_i s_i = 1 and
  /// repeated over the stages. For the thrust-attitude model this weighs the attitude
  /// references (rad, which reach the acceleration through g and the attitude loop) against
  /// the thrust (m/s^2): about 0.2 for the seed's weights. Writes s (n) and returns true, or
  /// returns false (s untouched) when the channels need no scaling (all within 1%, e.g. the
  /// double integrator's three accelerations) or some channel does not enter the cost.
  bool variable_scaling(VectorRef s) const {
    if (!use_input_scaling_) return false;
    for (int k = 0; k < horizon_; ++k) s.template segment<kNu>(kNu * k) = input_scaling_;
    return true;
  }
  /// The per-channel scaling of variable_scaling() (ones when it returns false).
  const Input& input_scaling() const { return input_scaling_; }

  /// x_0..x_N (N + 1 states) of the last evaluation, for logging and the warm start.
  std::span<const State> predicted_states() const {
    return last_rollout_plain_ ? trial_states_ : states_;
  }

  // ---- warm start between controller steps ----

  /// z <- [u_1; ...; u_{N-1}; u_{N-1}]: the previous solution advanced by one stage.
  void shift_inputs(VectorRef z) const {
    for (int k = 0; k + 1 < horizon_; ++k) {
      z.template segment<kNu>(kNu * k) = z.template segment<kNu>(kNu * (k + 1));
    }
  }

  /// y <- the multipliers advanced by one stage: stage k takes those of stage k + 1 and
  /// stage N keeps its own. Only meaningful if the spheres are passed in the same order.
  void shift_multipliers(VectorRef y) const {
    const int shifted = (horizon_ - 1) * num_spheres_;
    for (int i = 0; i < shifted; ++i) y(i) = y(i + num_spheres_);
  }

 private:
  static Input input(ConstVectorRef z, int k) { return z.template segment<kNu>(kNu * k); }

  /// Computes input_scaling_ (see variable_scaling): the diagonal of the Gauss-Newton
  /// Hessian 2 (r I + sum_k J_k' W_k J_k) for u_0, J_k = d(p_k, v_k) / du_0 propagated along
  /// the hover rollout. Fixed-size arithmetic only: allocation-free (set_model calls it).
  void update_input_scaling() {
    State x = State::Zero();
    const Input u = input_reference_;
    State next;
    StateMatrix a;
    InputMatrix b;
    model_.step_with_jacobians(x, u, next, a, b);
    Eigen::Matrix<double, kNx, kNu> sensitivity = b;  // d x_1 / d u_0
    Input diagonal = Input::Constant(2.0 * weights_.input);
    for (int k = 1; k <= horizon_; ++k) {
      const bool terminal = k == horizon_;
      const double wp = terminal ? weights_.terminal_position : weights_.position;
      const double wv = terminal ? weights_.terminal_velocity : weights_.velocity;
      diagonal += 2.0 * (wp * sensitivity.template topRows<3>().colwise().squaredNorm() +
                         wv * sensitivity.template middleRows<3>(3).colwise().squaredNorm())
                            .transpose();
      if (terminal) break;
      x = next;
      model_.step_with_jacobians(x, u, next, a, b);
      sensitivity = a * sensitivity;
    }
    input_scaling_.setOnes();
    use_input_scaling_ = false;
    if (!(diagonal.array() > 0.0).all() || !diagonal.allFinite()) return;
    const Input inverse_sqrt = diagonal.cwiseSqrt().cwiseInverse();
    const Input scaling = inverse_sqrt / inverse_sqrt.maxCoeff();
    if (scaling.minCoeff() > 0.99) return;
    input_scaling_ = scaling;
    use_input_scaling_ = true;
  }

  /// l_k (k < N) or Phi (k == N) at x = x_k; u enters only through l_k.
  double state_cost(const State& x, int k, double position_weight, double velocity_weight) const {
    return position_weight * (x.template head<3>() - references_[k]).squaredNorm() +
           velocity_weight * x.template segment<3>(3).squaredNorm();
  }

  double input_cost(const Input& u) const {
    return weights_.input * (u - input_reference_).squaredNorm();
  }

  double terminal_cost(const State& x_n) const {
    return state_cost(x_n, horizon_, weights_.terminal_position, weights_.terminal_velocity);
  }

  /// Simulates x_1..x_N from x_0 into trial_states_ and returns f(z).
  double rollout(ConstVectorRef z) const {
    std::vector<State>& x = trial_states_;
    double f = 0.0;
    for (int k = 0; k < horizon_; ++k) {
      const Input u = input(z, k);
      f += state_cost(x[k], k, weights_.position, weights_.velocity) + input_cost(u);
      plain_step(k, u);
    }
    last_rollout_plain_ = true;
    return f + terminal_cost(x[horizon_]);
  }

  /// d l_k / dx_k (k < N) or dPhi/dx_N (k == N) at the stored state x_k.
  void store_state_cost_gradient(int k, double position_weight, double velocity_weight) const {
    const State& x = states_[k];
    State& gradient = state_gradients_[k];
    gradient.template head<3>() = (2.0 * position_weight) * (x.template head<3>() - references_[k]);
    gradient.template segment<3>(3) = (2.0 * velocity_weight) * x.template segment<3>(3);
    gradient.template tail<kNx - 6>().setZero();
  }

  /// As rollout(), also storing A_k = df_d/dx and B_k = df_d/du at (x_k, u_k) and the
  /// state-cost gradients (k = 1..N), so that the adjoint sweep is products and sums only.
  double rollout_with_jacobians(ConstVectorRef z) const {
    double f = 0.0;
    for (int k = 0; k < horizon_; ++k) {
      const Input u = input(z, k);
      f += state_cost(states_[k], k, weights_.position, weights_.velocity) + input_cost(u);
      if (k > 0) store_state_cost_gradient(k, weights_.position, weights_.velocity);
      step_with_jacobians(k, u);
    }
    store_state_cost_gradient(horizon_, weights_.terminal_position, weights_.terminal_velocity);
    last_rollout_plain_ = false;
    return f + terminal_cost(states_[horizon_]);
  }

  /// x's trigonometric functions: one of the two stored for stage k if it belongs to x (x_0 at
  /// every rollout, the accepted trial's states at the Jacobian rollout that follows it, the
  /// stages a trial did not change), else evaluated.
  static detail::AttitudeTrig reused_trig(const ThrustAttitude::State& x,
                                          const detail::AttitudeTrig& first,
                                          const detail::AttitudeTrig& second) {
    if (first.belongs_to(x)) return first;
    if (second.belongs_to(x)) return second;
    return detail::AttitudeTrig::of(x);
  }

  /// trial_states_[k + 1] from trial_states_[k] (rollout()), keeping the thrust-attitude
  /// Euler model's trigonometric functions for step_with_jacobians.
  void plain_step(int k, const Input& u) const {
    if constexpr (std::is_same_v<Model, ThrustAttitude>) {
      if (model_.integrator() == Integrator::Euler) {
        const State& x = trial_states_[k];
        detail::AttitudeTrig& trig = trial_trig_[k];
        trig = reused_trig(x, trig, attitude_trig_[k]);
        detail::thrust_attitude_euler_next(model_.model().params, model_.sample_time(), x, u,
                                           trig, trial_states_[k + 1]);
        return;
      }
    }
    trial_states_[k + 1] = model_.step(trial_states_[k], u);
  }

  void step_with_jacobians(int k, const Input& u) const {
    if constexpr (std::is_same_v<Model, ThrustAttitude>) {
      if (model_.integrator() == Integrator::Euler) {
        // The trial rollout evaluated these angles already when the Gauss-Newton solver's
        // accepted trial comes back here (the same inputs from the same x_0: bitwise the same
        // states, plain_step and this step sharing thrust_attitude_euler_next); evaluating
        // them again was 2 % of the NMPC's instructions.
        const State& x = states_[k];
        detail::AttitudeTrig& trig = attitude_trig_[k];
        trig = reused_trig(x, trig, trial_trig_[k]);
        detail::thrust_attitude_euler_step(model_.model().params, model_.sample_time(), x, u,
                                           trig, states_[k + 1], state_jacobians_[k],
                                           input_jacobians_[k]);
        return;
      }
    }
    model_.step_with_jacobians(states_[k], u, states_[k + 1], state_jacobians_[k],
                               input_jacobians_[k]);
  }

  /// The curvature of the dynamics, lambda_{k+1}' d^2 f_d(x_k, u_k), for the thrust-attitude
  /// model with explicit Euler (its only second derivatives are those of the acceleration
  /// T (cos phi sin theta, -sin phi, cos phi cos theta) in (phi, theta, T)), added to Q_k,
  /// S_k and R_k as it is: the model is then the exact Hessian of the cost and dynamics
  /// (Newton's method, quadratic convergence) and may be indefinite, which the solver meets
  /// with more damping. Clipping its negative eigenvalues per stage was tried and converged
  /// slowly (hundreds of iterations on the seed's replay: the clipped curvature is too large
  /// in the mixed directions). Other models and integrators keep the Gauss-Newton model (the
  /// double integrator's is exact). Stage 0 would take only the T-T entry, which is zero.
  template <class CrossMatrix, class InputWeight>
  void add_dynamics_curvature(int k, const Input& u, StateMatrix& q, CrossMatrix& cross,
                              InputWeight& r) const {
    if constexpr (std::is_same_v<Model, ThrustAttitude>) {
      if (model_.integrator() != Integrator::Euler || k == 0) return;
      const Eigen::Vector3d lv = costates_[k + 1].template segment<3>(3);
      const double ts = model_.sample_time();
      // The trigonometric functions of x_k from the rollout that stored x_k (step_with_jacobians;
      // evaluating them again here was ~2 % of the NMPC's instructions).
      const detail::AttitudeTrig& trig = attitude_trig_[k];
      const double cphi = trig.cphi, sphi = trig.sphi, cth = trig.cth, sth = trig.sth;
      const double thrust = u(0);
      Eigen::Matrix3d m;  // in (phi, theta, T)
      m(0, 0) = ts * thrust * (-cphi * sth * lv(0) + sphi * lv(1) - cphi * cth * lv(2));
      m(1, 1) = ts * thrust * (-cphi * sth * lv(0) - cphi * cth * lv(2));
      m(0, 1) = ts * thrust * (-sphi * cth * lv(0) + sphi * sth * lv(2));
      m(0, 2) = ts * (-sphi * sth * lv(0) - cphi * lv(1) - sphi * cth * lv(2));
      m(1, 2) = ts * (cphi * cth * lv(0) - cphi * sth * lv(2));
      m(2, 2) = 0.0;
      m(1, 0) = m(0, 1);
      m(2, 0) = m(0, 2);
      m(2, 1) = m(1, 2);
      q.template block<2, 2>(6, 6) += m.template topLeftCorner<2, 2>();
      cross.template block<1, 2>(0, 6) += m.template block<1, 2>(2, 0);
      r(0, 0) += m(2, 2);
    } else {
      (void)k, (void)u, (void)q, (void)cross, (void)r;
    }
  }

  /// Q_k of gauss_newton_model at the stored state x_k (k >= 1).
  StateMatrix gauss_newton_state_hessian(int k, double position_weight, double velocity_weight,
                                         ConstVectorRef y, double rho) const {
    StateMatrix q = zeros<StateMatrix>();
    q.diagonal().template head<3>().setConstant(2.0 * position_weight);
    q.diagonal().template segment<3>(3).setConstant(2.0 * velocity_weight);
    const Eigen::Vector3d p = states_[k].template head<3>();
    const bool relaxed = stage_relaxed(k);
    for (int j = 0; j < num_spheres_; ++j) {
      const int i = constraint_index(k, j);
      const Eigen::Vector3d offset = p - stage_centers_[i];
      if (y(i) + rho * keep_out_value(j, offset, relaxed) > 0.0) {
        q.template topLeftCorner<3, 3>().noalias() += (4.0 * rho) * offset * offset.transpose();
      }
    }
    return q;
  }

  /// Whether stage k's constraints are relaxed to min(c_i, 0): a fixed first stage (see the
  /// header). Callers ask once per stage, outside their loop over the spheres.
  bool stage_relaxed(int k) const { return k == 1 && first_stage_fixed_; }

  /// c_i of sphere j at offset = p_k - c_kj: (r_j + r_s)^2 - ||offset||^2, or min of that
  /// and 0 at a relaxed stage (stage_relaxed).
  double keep_out_value(int j, const Eigen::Vector3d& offset, bool relaxed) const {
    const double c = keep_out_radius_sq_[j] - offset.squaredNorm();
    return relaxed ? std::min(c, 0.0) : c;
  }

  /// Whether p_1 depends on no input: explicit Euler, whose p_1 = p_0 + ts p'(x_0) depends
  /// on u_0 only if p' does, and B_0's position rows zero at hover, which holds for both
  /// models (p' = v) and guards a model whose p' would depend on u.
  void update_first_stage_fixed() {
    first_stage_fixed_ = false;
    if (model_.integrator() != Integrator::Euler) return;
    const State x = State::Zero();
    State next;
    StateMatrix a;
    InputMatrix b;
    model_.step_with_jacobians(x, input_reference_, next, a, b);
    first_stage_fixed_ = (b.template topRows<3>().array() == 0.0).all();
  }

  /// The augmented-Lagrangian term 1/(2 rho) sum_i (max(0, y_i + rho c_i)^2 - y_i^2) at
  /// the states x (x_0..x_N). With kAddGradient it also adds, per stage k, the gradient of
  /// that term with respect to p_k, sum_j mu_kj dc_kj/dp_k = -2 sum_j mu_kj (p_k - c_kj),
  /// into the stored state-cost gradient.
  template <bool kAddGradient>
  double penalty(const std::vector<State>& x, ConstVectorRef y, double rho) const {
    if (num_spheres_ == 0) return 0.0;
    double sum = 0.0;
    for (int k = 1; k <= horizon_; ++k) {
      const Eigen::Vector3d p = x[k].template head<3>();
      const bool relaxed = stage_relaxed(k);
      Eigen::Vector3d gradient = Eigen::Vector3d::Zero();
      for (int j = 0; j < num_spheres_; ++j) {
        const int i = constraint_index(k, j);
        const Eigen::Vector3d offset = p - stage_centers_[i];
        const double shifted = y(i) + rho * keep_out_value(j, offset, relaxed);
        if (shifted > 0.0) {
          sum += shifted * shifted;
          if constexpr (kAddGradient) gradient -= (2.0 * shifted) * offset;
        }
        sum -= y(i) * y(i);
      }
      if constexpr (kAddGradient) state_gradients_[k].template head<3>() += gradient;
    }
    return sum / (2.0 * rho);
  }

  /// grad psi from the stored Jacobians and state gradients.
  void adjoint_sweep(ConstVectorRef z, VectorRef grad) const {
    State lambda = state_gradients_[horizon_];  // dpsi/dx_{k+1}, from k = N-1 down to 0
    State state_part;  // A_k' lambda
    Input input_part;  // B_k' lambda
    costates_[horizon_] = lambda;
    for (int k = horizon_ - 1; k >= 0; --k) {
      costates_[k + 1] = lambda;
      transposed_products(k, lambda, state_part, input_part);
      grad.template segment<kNu>(kNu * k) =
          (2.0 * weights_.input) * (input(z, k) - input_reference_) + input_part;
      if (k == 0) break;
      lambda = state_part + state_gradients_[k];
    }
  }

  /// a_part = A_k' lambda, b_part = B_k' lambda.
  void transposed_products(int k, const State& lambda, State& a_part, Input& b_part) const {
    if constexpr (std::is_same_v<Model, ThrustAttitude>) {
      if (model_.integrator() == Integrator::Euler) {
        detail::thrust_attitude_euler_transposed_products(
            state_jacobians_[k], input_jacobians_[k], lambda, a_part, b_part);
        return;
      }
    }
    a_part.noalias() = state_jacobians_[k].transpose().lazyProduct(lambda);
    b_part.noalias() = input_jacobians_[k].transpose().lazyProduct(lambda);
  }

  Discrete model_;
  int horizon_;
  CostWeights weights_;
  int sphere_capacity_;
  int num_spheres_ = 0;  // M, active spheres of this solve
  Input input_reference_;
  Input input_scaling_ = Input::Ones();  // s per input channel (variable_scaling)
  bool use_input_scaling_ = false;
  bool first_stage_fixed_ = false;  // p_1 depends on no input (update_first_stage_fixed)
  Eigen::VectorXd lower_;  // n = nu N
  Eigen::VectorXd upper_;  // n
  std::vector<Eigen::Vector3d> references_;        // N + 1: p*_k (m)
  std::vector<double> keep_out_radius_sq_;         // capacity: (r_j + r_s)^2 (m^2)
  std::vector<Eigen::Vector3d> stage_centers_;     // N capacity, at constraint_index(k, j): c_j(t0 + k ts) (m)
  mutable std::vector<State> states_;              // N + 1: x_0..x_N of the last evaluation with Jacobians
  mutable std::vector<State> trial_states_;        // N + 1: x_0..x_N of the last one without
  mutable bool last_rollout_plain_ = false;        // the last evaluation was one without Jacobians
  mutable std::vector<StateMatrix> state_jacobians_;  // N: A_k (nx x nx)
  mutable std::vector<InputMatrix> input_jacobians_;  // N: B_k (nx x nu)
  // N: the roll and pitch functions of x_k (attitude_trig_, the Jacobians' states) and of
  // the trial states (trial_trig_); thrust-attitude Euler only (step_with_jacobians, rollout)
  mutable std::vector<detail::AttitudeTrig> attitude_trig_;
  mutable std::vector<detail::AttitudeTrig> trial_trig_;
  mutable std::vector<State> costates_;            // N + 1: lambda_k = dpsi/dx_k (index 0 unused), by the adjoint sweep
  mutable std::vector<State> state_gradients_;     // N + 1: dpsi/dx_k excluding the dynamics (index 0 unused)
};

}  // namespace sidestep
