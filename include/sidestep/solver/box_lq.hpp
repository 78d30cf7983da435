#pragma once
// Exact solver for the box-input-constrained, time-invariant linear-quadratic OCP (the
// linear MPC's QP):
//
//   minimise  sum_{k=0}^{N-1} [ 1/2 x_k'Q x_k + q'x_k + 1/2 u_k'R u_k + r'u_k ]
//             + 1/2 x_N'Q_N x_N + q_N'x_N
//   s.t.      x_{k+1} = A x_k + B u_k,   x_0 given,   u_min <= u_k <= u_max.
//
// Method: a primal projected-Newton method on the inputs alone (Bertsekas 1982, in the
// form of Tassa, Mansard and Todorov's boxQP, 2014) whose Newton step is a Riccati sweep.
// Why this one:
// - With the states eliminated by the dynamics the feasible set is a box, so projection is
//   exact and every iterate is feasible: a solve cut short still returns usable inputs.
// - The Newton step on the current face (components at a bound with the gradient pushing
//   outwards held fixed, the rest free) is an equality-constrained LQ problem, solved by
//   one Riccati recursion over the free components of each stage: O(N (nx^3 + nu^3)) per
//   iteration instead of the O((N nu)^3) of a condensed dense QP (N = 50, nu = 3 would
//   mean factorising a 150 x 150 Hessian at every active-set change).
// - The projected line search moves many components onto or off their bounds in one
//   iteration (a classical active-set method changes one per iteration), so a cold start
//   with whole stretches of saturated inputs takes a handful of iterations and a shifted
//   warm start usually one.
// - It terminates exactly: once the face is right, the full Newton step lands on the
//   minimiser of that face; if every held component still has a multiplier of the right
//   sign, the point satisfies the KKT conditions exactly (to rounding) and the solve ends.
// - The Riccati factorisation depends only on which components are free at each stage,
//   not on x_0, the linear terms or the bound values. It is cached stage by stage (stage k
//   is reused while the free sets of stages k..N-1 are unchanged), across iterations and
//   across solves: in a closed loop with a steady active set a solve is products only.
//
// Setup (the constructor) validates and allocates; solve() allocates nothing, throws
// nothing and returns a status.

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "sidestep/solver/status.hpp"

namespace sidestep {

/// Added to R's diagonal when R is singular or nearly so (an input weight of 0), so that
/// every Riccati step has a positive definite input Hessian. The problem solved is then the
/// regularised one; the optimal inputs move by O(1e-9) relative.
inline constexpr double kBoxLqInputRegularisation = 1e-9;

struct BoxLqParams {
  /// Stop when ||u - P(u - grad f(u))||_inf <= tolerance (the projected-gradient KKT
  /// residual, in units of the cost per unit input). The exact active-set check may stop
  /// the solve earlier, with a residual at rounding level.
  double tolerance = 1e-10;
  /// Newton steps (Riccati sweeps) per solve, >= 1.
  int max_iterations = 100;
};

struct BoxLqStats {
  SolverStatus status = SolverStatus::MaxIterations;
  int iterations = 0;           ///< Newton steps taken
  double kkt_residual = std::numeric_limits<double>::infinity();  ///< as in BoxLqParams
  double cost = std::numeric_limits<double>::quiet_NaN();         ///< objective at the result
};

/// Solver for one problem size. NX states, NU inputs (NU <= 32).
template <int NX, int NU>
class BoxLqSolver {
  static_assert(NX >= 1 && NU >= 1 && NU <= 32, "sizes out of range");

 public:
  static constexpr int kNx = NX;
  static constexpr int kNu = NU;
  using State = Eigen::Matrix<double, NX, 1>;
  using Input = Eigen::Matrix<double, NU, 1>;
  using StateMatrix = Eigen::Matrix<double, NX, NX>;
  using InputMatrix = Eigen::Matrix<double, NX, NU>;
  using InputWeight = Eigen::Matrix<double, NU, NU>;
  using GainMatrix = Eigen::Matrix<double, NU, NX>;
  using Params = BoxLqParams;
  using Stats = BoxLqStats;

  /// The fixed data: everything but x_0 and the linear cost terms.
  struct Problem {
    int horizon = 1;                                   ///< N, input stages, >= 1
    StateMatrix a = StateMatrix::Identity();           ///< A, nx x nx
    InputMatrix b = InputMatrix::Zero();               ///< B, nx x nu
    StateMatrix q = StateMatrix::Identity();           ///< Q, symmetric PSD, nx x nx
    InputWeight r = InputWeight::Identity();           ///< R, symmetric PSD, nu x nu
    StateMatrix q_terminal = StateMatrix::Identity();  ///< Q_N, symmetric PSD, nx x nx
    Input u_min = Input::Constant(-std::numeric_limits<double>::infinity());  ///< may be -inf
    Input u_max = Input::Constant(std::numeric_limits<double>::infinity());   ///< may be +inf
  };

  /// The terms that may change at every solve (e.g. with the target).
  struct LinearCost {
    State q = State::Zero();           ///< q, stage, nx
    Input r = Input::Zero();           ///< r, stage, nu
    State q_terminal = State::Zero();  ///< q_N, nx
  };

  /// Validates and sizes every workspace for problem.horizon. Throws std::invalid_argument
  /// for a horizon < 1, non-finite data, a non-symmetric or indefinite weight, crossed or
  /// NaN bounds, or bad params.
  explicit BoxLqSolver(const Problem& problem, const Params& params = {})
      : problem_(problem), params_(params) {
    validate_and_regularise();
    const auto n = static_cast<std::size_t>(problem_.horizon);
    inputs_.resize(n);
    states_.resize(n + 1);
    gradient_.resize(n);
    free_mask_.resize(n);
    newton_inputs_.resize(n);
    newton_states_.resize(n + 1);
    trial_inputs_.resize(n);
    feedforward_.resize(n);
    cost_to_go_.resize(n + 1);
    hessian_.resize(n);
    hessian_inverse_.resize(n);
    cross_.resize(n);
    gain_.resize(n);
    factor_mask_.resize(n);
    cost_to_go_[n] = problem_.q_terminal;
    factor_valid_from_ = problem_.horizon;
    for (auto& x : states_) x.setZero();
    cold_start();
  }

  /// Solves from the stored initial guess (the last solution, or what cold_start,
  /// warm_start or shift_warm_start left), projected onto the box. Afterwards inputs(),
  /// states() and gradient() hold the result. Never throws, never allocates.
  Stats solve(const State& x0, const LinearCost& linear) noexcept {
    Stats stats;
    if (bounds_crossed_) {
      stats.status = SolverStatus::Infeasible;
      return stats;
    }
    if (!x0.allFinite() || !linear.q.allFinite() || !linear.r.allFinite() ||
        !linear.q_terminal.allFinite()) {
      stats.status = SolverStatus::NotFinite;
      return stats;
    }
    for (auto& u : inputs_) u = project(u.allFinite() ? u : Input::Zero());
    rollout(x0);
    evaluate_gradient(linear);

    bool exact = false;
    for (int iteration = 0;; ++iteration) {
      stats.iterations = iteration;
      stats.kkt_residual = kkt_residual();
      if (!std::isfinite(stats.kkt_residual)) {
        stats.status = SolverStatus::NotFinite;
        return stats;
      }
      if (exact || stats.kkt_residual <= params_.tolerance) {
        stats.status = SolverStatus::Converged;
        break;
      }
      if (iteration >= params_.max_iterations) {
        stats.status = SolverStatus::MaxIterations;
        break;
      }
      update_free_sets();
      if (!factorise()) {
        stats.status = SolverStatus::NotFinite;
        return stats;
      }
      newton_point(x0, linear);
      const Step step = line_search(x0);
      if (step == Step::NotFinite) {
        stats.status = SolverStatus::NotFinite;
        return stats;
      }
      if (step == Step::Failed) {
        // No decrease is representable in floating point along this direction: the
        // iterate is feasible and as good as this method gets.
        stats.status = SolverStatus::MaxIterations;
        break;
      }
      evaluate_gradient(linear);
      exact = step == Step::FullNewton && held_components_optimal();
    }
    stats.cost = cost(linear);
    return stats;
  }

  /// Initial guess u_k = P(0) for every stage.
  void cold_start() noexcept {
    for (auto& u : inputs_) u = project(Input::Zero());
  }

  /// Initial guess from a given input sequence (and so the active set it sits on). Takes
  /// the first N entries; a shorter sequence is padded with its last entry; an empty one
  /// means cold_start().
  void warm_start(std::span<const Input> inputs) noexcept {
    if (inputs.empty()) {
      cold_start();
      return;
    }
    for (std::size_t k = 0; k < inputs_.size(); ++k) {
      inputs_[k] = inputs[std::min(k, inputs.size() - 1)];
    }
  }

  /// The MPC's warm start: the last solution moved one stage earlier, the last stage
  /// repeated (u_k <- u_{k+1}, u_{N-1} kept).
  void shift_warm_start() noexcept {
    for (std::size_t k = 0; k + 1 < inputs_.size(); ++k) inputs_[k] = inputs_[k + 1];
  }

  /// Changes the box without re-validating; crossed or NaN bounds make the next solve
  /// return SolverStatus::Infeasible (the constructor throws for them instead).
  void set_input_bounds(const Input& u_min, const Input& u_max) noexcept {
    problem_.u_min = u_min;
    problem_.u_max = u_max;
    bounds_crossed_ = !bounds_ordered(u_min, u_max);
  }

  int horizon() const { return problem_.horizon; }
  /// The problem solved: R carries the regularisation if it was added.
  const Problem& problem() const { return problem_; }
  const Params& params() const { return params_; }
  bool input_weight_regularised() const { return regularised_; }

  const std::vector<Input>& inputs() const { return inputs_; }    ///< u_0..u_{N-1} (N)
  const std::vector<State>& states() const { return states_; }    ///< x_0..x_N (N + 1)
  /// grad_{u_k} f at inputs() (N). At an optimum the bound multipliers are its positive
  /// part at lower bounds and its negative part at upper bounds.
  const std::vector<Input>& gradient() const { return gradient_; }

 private:
  using Mask = std::uint32_t;  // bit i set: input component i is free at that stage

  enum class Step { FullNewton, Projected, Failed, NotFinite };

  static constexpr double kArmijo = 1e-4;  // sufficient decrease fraction along the arc
  static constexpr int kMaxHalvings = 60;  // 2^-60 ~ 1e-18: below rounding of any step

  static bool is_free(Mask mask, int i) { return ((mask >> i) & 1u) != 0; }

  static bool bounds_ordered(const Input& lo, const Input& hi) {
    for (int i = 0; i < NU; ++i) {
      if (!(lo(i) <= hi(i))) return false;  // false for NaN too
    }
    return true;
  }

  void validate_and_regularise() {
    if (problem_.horizon < 1) throw std::invalid_argument("box_lq: horizon must be >= 1");
    if (!problem_.a.allFinite() || !problem_.b.allFinite()) {
      throw std::invalid_argument("box_lq: A and B must be finite");
    }
    problem_.q = checked_weight(problem_.q, "Q");
    problem_.q_terminal = checked_weight(problem_.q_terminal, "Q_N");
    problem_.r = checked_weight(problem_.r, "R");
    const double r_min = Eigen::SelfAdjointEigenSolver<InputWeight>(
                             problem_.r, Eigen::EigenvaluesOnly).eigenvalues().minCoeff();
    if (r_min < kBoxLqInputRegularisation) {
      problem_.r += kBoxLqInputRegularisation * InputWeight::Identity();
      regularised_ = true;
    }
    for (int i = 0; i < NU; ++i) {
      if (std::isnan(problem_.u_min(i)) || std::isnan(problem_.u_max(i))) {
        throw std::invalid_argument("box_lq: input bounds must not be NaN");
      }
      if (problem_.u_min(i) == std::numeric_limits<double>::infinity() ||
          problem_.u_max(i) == -std::numeric_limits<double>::infinity()) {
        throw std::invalid_argument("box_lq: input bounds leave no feasible value");
      }
    }
    if (!bounds_ordered(problem_.u_min, problem_.u_max)) {
      throw std::invalid_argument("box_lq: crossed input bounds (u_min > u_max)");
    }
    if (!(params_.tolerance >= 0.0) || !std::isfinite(params_.tolerance)) {
      throw std::invalid_argument("box_lq: tolerance must be finite and >= 0");
    }
    if (params_.max_iterations < 1) {
      throw std::invalid_argument("box_lq: max_iterations must be >= 1");
    }
  }

  // Symmetric (to rounding) and positive semidefinite; returns the symmetrised matrix.
  template <class Matrix>
  static Matrix checked_weight(const Matrix& w, const char* name) {
    if (!w.allFinite()) throw std::invalid_argument(std::string("box_lq: ") + name + " must be finite");
    const double scale = std::max(1.0, w.cwiseAbs().maxCoeff());
    if ((w - w.transpose()).cwiseAbs().maxCoeff() > 1e-12 * scale) {
      throw std::invalid_argument(std::string("box_lq: ") + name + " must be symmetric");
    }
    const Matrix symmetric = 0.5 * (w + w.transpose());
    const double min_eig = Eigen::SelfAdjointEigenSolver<Matrix>(
                               symmetric, Eigen::EigenvaluesOnly).eigenvalues().minCoeff();
    if (min_eig < -1e-12 * scale) {
      throw std::invalid_argument(std::string("box_lq: ") + name +
                                  " must be positive semidefinite");
    }
    return symmetric;
  }

  Input project(const Input& u) const {
    return u.cwiseMax(problem_.u_min).cwiseMin(problem_.u_max);
  }

  // states_ from x0 and inputs_.
  void rollout(const State& x0) {
    states_[0] = x0;
    for (std::size_t k = 0; k < inputs_.size(); ++k) {
      states_[k + 1] = problem_.a * states_[k] + problem_.b * inputs_[k];
    }
  }

  // gradient_ = grad_u f at (inputs_, states_) by the adjoint (costate) recursion
  // lambda_N = Q_N x_N + q_N, lambda_k = Q x_k + q + A' lambda_{k+1},
  // grad_{u_k} f = R u_k + r + B' lambda_{k+1}.
  void evaluate_gradient(const LinearCost& linear) {
    const std::size_t n = inputs_.size();
    State costate = problem_.q_terminal * states_[n] + linear.q_terminal;
    for (std::size_t k = n; k-- > 0;) {
      gradient_[k] = problem_.r * inputs_[k] + linear.r + problem_.b.transpose() * costate;
      const State previous = problem_.q * states_[k] + linear.q + problem_.a.transpose() * costate;
      costate = previous;
    }
  }

  // ||u - P(u - g)||_inf over all stages.
  double kkt_residual() const {
    double residual = 0.0;
    for (std::size_t k = 0; k < inputs_.size(); ++k) {
      const Input& u = inputs_[k];
      residual = std::max(residual, (u - project(u - gradient_[k])).cwiseAbs().maxCoeff());
    }
    return residual;
  }

  // A component is held when it sits on a bound and the gradient pushes it outwards (or is
  // zero there); all others are free for the Newton step.
  void update_free_sets() {
    for (std::size_t k = 0; k < inputs_.size(); ++k) {
      Mask mask = 0;
      for (int i = 0; i < NU; ++i) {
        if (!held(k, i)) mask |= Mask{1} << i;
      }
      free_mask_[k] = mask;
    }
  }

  bool held(std::size_t k, int i) const {
    const double u = inputs_[k](i);
    const double g = gradient_[k](i);
    return (u <= problem_.u_min(i) && g >= 0.0) || (u >= problem_.u_max(i) && g <= 0.0);
  }

  // After a full Newton step the free gradient is zero; the point is the exact optimum if
  // every held component still has a multiplier of the right sign.
  bool held_components_optimal() const {
    for (std::size_t k = 0; k < inputs_.size(); ++k) {
      for (int i = 0; i < NU; ++i) {
        if (!is_free(free_mask_[k], i) && !held(k, i)) return false;
      }
    }
    return true;
  }

  // Riccati factorisation for the current free sets, reusing the cached tail: stage k is
  // valid while its free set and those of all later stages match the cached ones.
  bool factorise() {
    int k = problem_.horizon - 1;
    while (k >= factor_valid_from_ && free_mask_[static_cast<std::size_t>(k)] ==
                                          factor_mask_[static_cast<std::size_t>(k)]) {
      --k;
    }
    for (; k >= 0; --k) {
      const auto stage = static_cast<std::size_t>(k);
      if (!factorise_stage(stage)) {
        factor_valid_from_ = k + 1;
        return false;
      }
      factor_mask_[stage] = free_mask_[stage];
      factor_valid_from_ = k;
    }
    return true;
  }

  // With P = P_{k+1}:  H = R + B'PB (nu x nu), G = B'PA (nu x nx). On the free set F,
  // K = -H_FF^{-1} G_F (zero rows for held components) and
  // P_k = Q + A'PA - G_F' H_FF^{-1} G_F.
  bool factorise_stage(std::size_t k) {
    const StateMatrix& p_next = cost_to_go_[k + 1];
    const InputMatrix pb = p_next * problem_.b;
    const StateMatrix pa = p_next * problem_.a;
    const InputWeight h = problem_.r + problem_.b.transpose() * pb;
    const GainMatrix g = pb.transpose() * problem_.a;
    const Mask mask = free_mask_[k];

    // H with held rows/columns replaced by those of the identity: its inverse is H_FF^{-1}
    // on F and the identity on the held part, so fixed-size 3x3 algebra serves every F.
    InputWeight h_free = h;
    GainMatrix g_free = g;
    for (int i = 0; i < NU; ++i) {
      if (is_free(mask, i)) continue;
      h_free.row(i).setZero();
      h_free.col(i).setZero();
      h_free(i, i) = 1.0;
      g_free.row(i).setZero();
    }
    const Eigen::LLT<InputWeight> llt(h_free);
    if (llt.info() != Eigen::Success) return false;
    InputWeight h_inverse = llt.solve(InputWeight::Identity());
    for (int i = 0; i < NU; ++i) {
      if (is_free(mask, i)) continue;
      h_inverse.row(i).setZero();
      h_inverse.col(i).setZero();
    }
    const GainMatrix gain = -h_inverse * g_free;
    const StateMatrix p = problem_.q + problem_.a.transpose() * pa + g_free.transpose() * gain;
    cost_to_go_[k] = 0.5 * (p + p.transpose());
    hessian_[k] = h;
    hessian_inverse_[k] = h_inverse;
    cross_[k] = g;
    gain_[k] = gain;
    return true;
  }

  // The minimiser of f on the current face (held components at their values w_k, the free
  // ones unconstrained) into newton_inputs_ / newton_states_. Backward: with e = g + H w on
  // F (g = r + B'p_{k+1}), the feedforward is -H_FF^{-1} e and
  // p_k = q + A'p_{k+1} + G'w + K'e. Forward: u_k = K x_k + feedforward + w_k.
  void newton_point(const State& x0, const LinearCost& linear) {
    const std::size_t n = inputs_.size();
    State cost_to_go_linear = linear.q_terminal;  // p_{k+1}
    for (std::size_t k = n; k-- > 0;) {
      const Input held_values = held_part(k);
      Input e = linear.r + problem_.b.transpose() * cost_to_go_linear + hessian_[k] * held_values;
      for (int i = 0; i < NU; ++i) {
        if (!is_free(free_mask_[k], i)) e(i) = 0.0;
      }
      feedforward_[k] = -hessian_inverse_[k] * e;
      const State previous = linear.q + problem_.a.transpose() * cost_to_go_linear +
                             cross_[k].transpose() * held_values + gain_[k].transpose() * e;
      cost_to_go_linear = previous;
    }
    newton_states_[0] = x0;
    for (std::size_t k = 0; k < n; ++k) {
      newton_inputs_[k] = gain_[k] * newton_states_[k] + feedforward_[k] + held_part(k);
      newton_states_[k + 1] = problem_.a * newton_states_[k] + problem_.b * newton_inputs_[k];
    }
  }

  // inputs_[k] with the free components zeroed.
  Input held_part(std::size_t k) const {
    Input w = inputs_[k];
    for (int i = 0; i < NU; ++i) {
      if (is_free(free_mask_[k], i)) w(i) = 0.0;
    }
    return w;
  }

  // Armijo search along the projection arc u(alpha) = P(u + alpha (u_newton - u)), alpha =
  // 1, 1/2, ... The change of f for a step s is computed as g's + 1/2 s'Hs by simulating
  // the step's own state response, which has no cancellation, unlike f(u + s) - f(u).
  Step line_search(const State& x0) {
    const std::size_t n = inputs_.size();
    bool inside = true;
    for (std::size_t k = 0; k < n && inside; ++k) {
      const Input& u = newton_inputs_[k];
      inside = (u.array() >= problem_.u_min.array()).all() &&
               (u.array() <= problem_.u_max.array()).all();
    }
    if (inside) {
      // The unclipped Newton step decreases f by -1/2 g'd > 0: no test needed.
      inputs_.swap(newton_inputs_);
      states_.swap(newton_states_);
      return Step::FullNewton;
    }
    double alpha = 1.0;
    for (int halving = 0; halving < kMaxHalvings; ++halving, alpha *= 0.5) {
      double slope = 0.0;      // g's
      double curvature = 0.0;  // s'Hs
      State state_step = State::Zero();
      for (std::size_t k = 0; k < n; ++k) {
        const Input& u = inputs_[k];
        trial_inputs_[k] = project(u + alpha * (newton_inputs_[k] - u));
        const Input input_step = trial_inputs_[k] - u;
        slope += gradient_[k].dot(input_step);
        curvature += state_step.dot(problem_.q * state_step) +
                     input_step.dot(problem_.r * input_step);
        state_step = problem_.a * state_step + problem_.b * input_step;
      }
      curvature += state_step.dot(problem_.q_terminal * state_step);
      const double change = slope + 0.5 * curvature;
      if (!std::isfinite(change)) return Step::NotFinite;
      if (slope < 0.0 && change <= kArmijo * slope) {
        inputs_.swap(trial_inputs_);
        rollout(x0);
        return Step::Projected;
      }
    }
    return Step::Failed;
  }

  double cost(const LinearCost& linear) const {
    const std::size_t n = inputs_.size();
    double total = 0.0;
    for (std::size_t k = 0; k < n; ++k) {
      const State& x = states_[k];
      const Input& u = inputs_[k];
      total += 0.5 * x.dot(problem_.q * x) + linear.q.dot(x) + 0.5 * u.dot(problem_.r * u) +
               linear.r.dot(u);
    }
    const State& x_n = states_[n];
    return total + 0.5 * x_n.dot(problem_.q_terminal * x_n) + linear.q_terminal.dot(x_n);
  }

  Problem problem_;
  Params params_;
  bool regularised_ = false;
  bool bounds_crossed_ = false;

  // Iterate and result.
  std::vector<Input> inputs_;     // u_k, N
  std::vector<State> states_;     // x_k, N + 1
  std::vector<Input> gradient_;   // grad_{u_k} f, N
  std::vector<Mask> free_mask_;   // free components of the current face, N

  // Newton point and line-search trial.
  std::vector<Input> newton_inputs_;  // N
  std::vector<State> newton_states_;  // N + 1
  std::vector<Input> trial_inputs_;   // N
  std::vector<Input> feedforward_;    // Riccati feedforward on the free set, N

  // Riccati factorisation cache, valid for stages >= factor_valid_from_ with free sets
  // factor_mask_.
  std::vector<StateMatrix> cost_to_go_;       // P_k, nx x nx, N + 1 (P_N = Q_N)
  std::vector<InputWeight> hessian_;          // R + B'P_{k+1}B, nu x nu, N
  std::vector<InputWeight> hessian_inverse_;  // H_FF^{-1} embedded with zeros, nu x nu, N
  std::vector<GainMatrix> cross_;             // B'P_{k+1}A, nu x nx, N
  std::vector<GainMatrix> gain_;              // K_k on the free set, nu x nx, N
  std::vector<Mask> factor_mask_;             // N
  int factor_valid_from_ = 0;
};

// The double integrator's instance is compiled once, in src/solver/box_lq.cpp.
extern template class BoxLqSolver<6, 3>;

}  // namespace sidestep
