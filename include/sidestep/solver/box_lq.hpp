#pragma once
// Exact solver for the box-input-constrained linear-quadratic OCP (the linear MPC's QP,
// and the Gauss-Newton subproblem of the NMPC, solver/gauss_newton.hpp):
//
//   minimise  sum_{k=0}^{N-1} [ 1/2 x_k'Q_k x_k + u_k'S_k x_k + 1/2 u_k'R_k u_k
//                                + q_k'x_k + r_k'u_k ]  +  1/2 x_N'Q_N x_N + q_N'x_N
//   s.t.      x_{k+1} = A_k x_k + B_k u_k + c_k,   x_0 given,   u_min <= u_k <= u_max.
//
// The constructor takes a time-invariant problem (A, B, Q, R, S = 0, c = 0, as the linear
// MPC has); set_stage() and set_terminal() make it time-varying, stage by stage.
//
// Method: a primal active-set method on the inputs alone whose steps are Riccati sweeps,
// accelerated by projected-Newton steps (Bertsekas 1982; the boxQP of Tassa, Mansard and
// Todorov 2014) that change many bounds at once. Why this one:
// - With the states eliminated by the dynamics the feasible set is a box, so projection is
//   exact and every iterate is feasible: a solve cut short still returns usable inputs.
// - The Newton step on the current face (the held components fixed on their bounds, the
//   rest free) is an equality-constrained LQ problem, solved by one Riccati recursion over
//   the free components of each stage: O(N (nx^3 + nu^3)) per iteration instead of the
//   O((N nu)^3) of a condensed dense QP (N = 50, nu = 3 would mean factorising a 150 x 150
//   Hessian at every active-set change). It is computed from the gradient at the iterate
//   (an LQ problem in the step), so a second step refines the first's rounding.
// - Each iteration computes the Newton step d on the face and, if u + d leaves the box,
//   chooses between two steps along it:
//   (a) the best point of the projection arc P(u + beta d), beta = 1, 1/2, ..., which moves
//       every component that leaves the box onto its bound at once (a cold start with
//       stretches of saturated inputs then takes a handful of iterations, a shifted warm
//       start usually one or two), and
//   (b) the classical active-set step u + alpha d to the first bound met (alpha < 1),
//       which holds that component from then on. f is convex along d with its minimum at
//       alpha = 1, so (b) always decreases f.
//   (a) is taken only when it decreases f more than (b). The projected Newton method alone
//   is not robust: on ill-conditioned instances the projection bends the arc so much that
//   only tiny steps decrease f, and it crawls towards the iteration limit (random
//   instances ended there with KKT residuals of 1e-4..1e2). Step (b) cannot crawl: it
//   reaches the face minimiser or puts a component exactly on its bound and holds it,
//   and components are released only at a face minimiser (or after a step (a)), which is
//   the finitely terminating primal active-set method. Every iteration gains at least
//   what (b) gains; on those instances the solver now converges in at most ~50 iterations.
// - It terminates exactly: once the face is right, the full Newton step lands on the
//   minimiser of that face; if every held component has a multiplier of the right sign,
//   the point satisfies the KKT conditions exactly (to rounding) and the solve ends.
// - Not a primal-dual active-set method (Hintermueller, Ito and Kunisch 2002: take the face
//   minimiser, then hold every free component outside the box and release every held one
//   whose multiplier has the wrong sign, all at once), although each of its iterations is one
//   Riccati sweep and it often needs only a few: with the seed's zero input weight a face
//   minimiser overshoots far along the nearly flat directions, and the method does not
//   settle. A prototype run before the active-set phase (2026-12-25, not kept; the recorded
//   cases of bench/peers/run replayed by peer_cases, N = 20) solved the later QPs of a step in
//   one to three iterations but the first, the one that matters (20-40 active-set iterations
//   here), in none: allowed 30 iterations, it still changed 6 to 27 bounds in each of them.
//   Falling back after 10 iterations, the median step rose from 0.146 to
//   0.223 ms (static-obstacle) and 0.165 to 0.257 ms (dynamic-obstacle).
// - The Riccati factorisation depends only on which components are free at each stage,
//   not on x_0, the linear terms, c_k or the bound values. It is cached stage by stage
//   (stage k is reused while the free sets and data of stages k..N-1 are unchanged), across
//   iterations and across solves: in a closed loop with a steady active set a solve is
//   products only. set_stage(k) invalidates the cache of stages 0..k.
//   With BoxLqParams::factor_updates (the NMPC's QPs), a change of the free set at stage k
//   updates the factors of stages k-1..0 by rank-one terms instead of re-factorising them
//   (factorise() has the algebra and the measurements).
//
// Interior start (solve(x0, BoxLqStart::Interior)): before the active-set iterations, a few
// primal-dual interior-point iterations (Mehrotra's predictor-corrector) on the box, each one
// full Riccati factorisation with the barrier's curvature z/s added to R_k's diagonal and two
// sweeps of newton_step; the point is then snapped (a component whose bound multiplier
// exceeds its distance to the bound is put on it) and the active-set method finishes from
// there, so the result is the same exact minimiser. Why: the active-set method re-factorises
// from the changed stage back to stage 0 at every change of the held set, so a QP whose warm
// start has many bounds wrong costs many sweeps; the interior-point iterations find most of
// the active set in typically 7-10 iterations (at most max_interior_iterations). The NMPC's
// Gauss-Newton solver uses it from N = 24 on (GaussNewtonParams::interior_start_horizon) for
// the Gauss-Newton QP that follows a non-convex first Newton QP of a solve, the one that
// moves furthest from the warm start (solver/gauss_newton.hpp, with the measurements). The
// starting complementarity is 1e-2, in units of the cost: a badly scaled problem only takes
// more of the bounded iterations, the active-set phase still ends at the exact minimiser.
//
// Structure: A_k and B_k are kept as StageMatrix (solver/stage_matrix.hpp), dense and as
// their non-zero entries, so the Riccati products cost nnz column updates (the NMPC's 8 x 8
// A has 16 non-zeros). The other products with an nx x nx or nx-long operand are written
// lazyProduct(): Eigen sends products whose dimension reaches 8
// (EIGEN_CACHEFRIENDLY_PRODUCT_THRESHOLD), e.g. an 8 x 8 cost-to-go times a state, to its
// blocked GEMV/GEMM kernels with packing, which for such small fixed sizes cost several
// times the unrolled product (callgrind on the NMPC replay: 45% of all instructions were in
// those kernels). A lazy product must not alias its destination, hence the `next`
// temporaries. Together: 1.5x fewer instructions per NMPC step.
// A lazy product whose left operand is a transpose (a row-major view) has no packet path: in
// a sum with other terms Eigen then evaluates the whole sum coefficient by coefficient, each
// one a scalar dot product over a strided row, so the vectorised product beside it is lost as
// well (evaluate_gradient's Q_k x_k + S_k'u_k + q_k compiled to a scalar loop of ~40
// instructions per state component). Hence S_k' and the gain K_k' are stored column-major
// (s_transposed_, gain_transposed_: K' is what factorise_stage forms, what newton_step's
// backward sweep and update_stage multiply with, and K x is three contiguous dot products),
// and each product in such a sum is evaluated into its own temporary first. On the seed's
// dynamic-obstacle replay at N = 20 (no clock, callgrind, the same recorded states): 6.29 G
// -> 5.37 G instructions (-14.6 %), evaluate_gradient -52 %, newton_step -23 %, update_stage
// -28 %, the same iterations.
//
// Setup (the constructor) validates and allocates; solve() allocates nothing, throws
// nothing and returns a status.

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "sidestep/solver/linalg.hpp"  // min_symmetric_eigenvalue, for the setup's checks
#include "sidestep/solver/stage_matrix.hpp"
#include "sidestep/solver/status.hpp"

namespace sidestep {

/// Added to R's diagonal when R is singular or nearly so (an input weight of 0), so that
/// every Riccati step has a positive definite input Hessian. The problem solved is then the
/// regularised one; the optimal inputs move by O(1e-9) relative.
inline constexpr double kBoxLqInputRegularisation = 1e-9;

struct BoxLqParams {
  /// Stop when ||u - P(u - grad f(u))||_inf <= tolerance (the projected-gradient KKT
  /// residual, in units of the cost per unit input). The exact active-set check also stops
  /// the solve (Converged) at the optimal face when one refinement step cannot halve the
  /// residual: that residual is the rounding floor, ~eps ||H|| |u| for the condensed
  /// Hessian H, which exceeds 1e-10 only for very ill-conditioned problems (an unstable A
  /// over a long horizon).
  double tolerance = 1e-10;
  /// Iterations (Newton steps on a face, each one Riccati sweep) per solve, >= 1. A Newton
  /// step that would leave the box at once only grows the held set and is not counted.
  /// Typical solves take 1..15; a cold start of 150 nearly free inputs (zero input weight,
  /// R regularised) can take ~100.
  int max_iterations = 500;
  /// Interior start only: its iterations stop when the mean complementarity s'z / m is at most
  /// this (in units of the cost) and the stationarity residual at most 100 times it, or after
  /// max_interior_iterations.
  double interior_tolerance = 1e-8;
  int max_interior_iterations = 30;  ///< >= 1
  /// Which held components a face minimiser releases (in [0, 1)): those whose multiplier has
  /// the wrong sign by at least this fraction of the largest wrong-signed one (0: every
  /// wrong-signed one at once). The rest stay held until a later face minimiser, where they
  /// are released if still wrong. The NMPC's Gauss-Newton QPs use 0.7
  /// (GaussNewtonParams::qp_release_fraction); solve() has why, and why not by default.
  double release_fraction = 0.0;
  /// When a step changes the free set of stage k only (the stages after it keep theirs),
  /// update the cached factors of stages k-1..0 by the rank-one terms of the change of
  /// P_k instead of re-factorising them (see factorise()). Same minimiser; fewer
  /// instructions per bound change. The NMPC's Gauss-Newton QPs use it
  /// (GaussNewtonParams::qp_factor_updates); factorise() has why not by default.
  bool factor_updates = false;
};

/// Where a solve starts its active-set iterations (BoxLqSolver::solve).
enum class BoxLqStart {
  WarmStart,  ///< the stored inputs projected onto the box, their active set held
  Interior,   ///< interior-point iterations from the stored inputs first (see the header)
};

struct BoxLqStats {
  SolverStatus status = SolverStatus::MaxIterations;
  int iterations = 0;           ///< iterations (steps taken)
  /// Stage factorisations of the Riccati recursion (the dominant cost: a step re-factorises
  /// the stages from the last one whose free set changed back to stage 0).
  int factorisations = 0;
  /// Stage factors updated by rank-one terms instead (BoxLqParams::factor_updates).
  int factor_updates = 0;
  int interior_iterations = 0;  ///< with BoxLqStart::Interior (their factorisations count above)
  double kkt_residual = std::numeric_limits<double>::infinity();  ///< as in BoxLqParams
  double cost = std::numeric_limits<double>::quiet_NaN();         ///< objective at the result
  /// The objective at the start (the warm start projected onto the box) minus at the
  /// result, summed over the steps from each step's own change, so without the
  /// cancellation of a difference of two objective values; NaN after BoxLqStart::Interior
  /// (its phase is not tracked) or when the solve ended NotFinite or Infeasible.
  double decrease = std::numeric_limits<double>::quiet_NaN();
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
    input_stage_term_.resize(n);
    state_stage_term_.resize(n);
    free_mask_.resize(n);
    step_.resize(n);
    trial_inputs_.resize(n);
    projected_inputs_.resize(n);
    feedforward_.resize(n);
    cost_to_go_.resize(n + 1);
    hessian_inverse_.resize(n);
    gain_transposed_.resize(n);
    factor_mask_.resize(n);
    for (auto* v : {&barrier_curvature_, &barrier_gradient_, &lower_multiplier_, &upper_multiplier_,
                    &lower_multiplier_step_, &upper_multiplier_step_, &predictor_step_}) {
      v->assign(n, Input::Zero());
    }
    cost_to_go_[n] = problem_.q_terminal;
    factor_valid_from_ = problem_.horizon;
    a_.assign(n, StageMatrix<NX, NX>(problem_.a));
    b_.assign(n, StageMatrix<NX, NU>(problem_.b));
    q_.assign(n, problem_.q);
    r_.assign(n, problem_.r);
    proximal_center_.assign(n, Input::Zero());
    s_.assign(n, GainMatrix::Zero());
    s_transposed_.assign(n, InputMatrix::Zero());
    affine_.assign(n, State::Zero());
    q_linear_.assign(n, State::Zero());
    r_linear_.assign(n, Input::Zero());
    q_terminal_linear_.setZero();
    for (auto& x : states_) x.setZero();
    cold_start();
  }

  /// Solves from the stored initial guess (the last solution, or what cold_start,
  /// warm_start or shift_warm_start left), projected onto the box. Afterwards inputs(),
  /// states() and gradient() hold the result. Never throws, never allocates.
  /// The same linear terms q, r at every stage (the time-invariant problem's form).
  Stats solve(const State& x0, const LinearCost& linear,
              BoxLqStart start = BoxLqStart::WarmStart) noexcept {
    if (!linear.q.allFinite() || !linear.r.allFinite() || !linear.q_terminal.allFinite()) {
      Stats stats;
      stats.status = SolverStatus::NotFinite;
      return stats;
    }
    std::fill(q_linear_.begin(), q_linear_.end(), linear.q);
    std::fill(r_linear_.begin(), r_linear_.end(), linear.r);
    q_terminal_linear_ = linear.q_terminal;
    return solve(x0, start);
  }

  /// Solves with the stage data and linear terms last given to set_stage() / set_terminal()
  /// (or the constructor's and the last LinearCost). Non-finite stage data give NotFinite.
  Stats solve(const State& x0, BoxLqStart start = BoxLqStart::WarmStart) noexcept {
    Stats stats;
    if (bounds_crossed_) {
      stats.status = SolverStatus::Infeasible;
      return stats;
    }
    if (!x0.allFinite()) {
      stats.status = SolverStatus::NotFinite;
      return stats;
    }
    stage_factorisations_ = 0;
    stage_updates_ = 0;
    for (auto& u : inputs_) u = project(u.allFinite() ? u : Input::Zero());
    if (start == BoxLqStart::Interior) {
      const bool finite = interior_phase(x0, stats.interior_iterations);
      // On every exit, success or not: no barrier terms, no factors cached with them.
      for (std::size_t k = 0; k < inputs_.size(); ++k) {
        barrier_curvature_[k].setZero();
        barrier_gradient_[k].setZero();
      }
      factor_valid_from_ = problem_.horizon;
      stats.factorisations = stage_factorisations_;
      stats.factor_updates = stage_updates_;
      if (!finite) {
        stats.status = SolverStatus::NotFinite;
        return stats;
      }
    }
    rollout(x0);
    evaluate_gradient();

    // The working set starts as every component on a bound, so a warm start brings its
    // active set with it; the first face minimiser releases those whose multipliers have the
    // wrong sign (Hold::ByGradient after a full step). Why not only those that the gradient
    // pushes outwards: at a warm start that is not a face minimiser (a Gauss-Newton iterate)
    // the gradient's sign is not the multiplier's, and the Newton step on the larger face
    // pushed many of the released components straight out again, each a re-factorisation
    // (take_step's redo). On the NMPC replays (bench/bench_nmpc.cpp) this cut the stage
    // factorisations per step by 7% (static N = 20) to 30% (dynamic N = 40).
    // The same holds at a face minimiser: releasing every wrong-signed component at once,
    // the Newton step on the larger face pushed the weakly wrong ones straight out again, and
    // each redo re-factorises from its stage back to stage 0. Releasing only those within
    // release_fraction of the strongest (the classical rule releases the single most negative
    // multiplier) leaves the others to a later face minimiser, where most are right-signed by
    // then. On the NMPC replays at N = 20 (the seed's zero input weight: a bang-bang plan at
    // hover, where a step's first QP takes 20-30 active-set iterations), release_fraction
    // 0 -> 0.7 cut the stage factorisations by 25 % (static-obstacle) and 13 % (dynamic), and
    // the median step by 8 % and 10 %; at N = 10 and 40, on the dense field and on
    // sphere-crossing-target the factorisations fell by 3-23 % and no median rose (the
    // measurement is in the commit message: "Box QP: release the strongly wrong-signed
    // bounds first"). 0.5-0.95 did about as well; 1 would release nothing. Not the default:
    // on one of the 300 strongly unstable instances of tests/solver/test_box_lq.cpp (||H||
    // 2e11, the x86-64 baseline build) 0.7 led to a face whose Riccati recursion met a
    // non-positive pivot in rounding, and the solve ended NotFinite where releasing every
    // wrong-signed component converged; the NMPC treats such a QP as non-convex (more
    // damping), the default solver should not fail on a convex problem.
    set_working_set(Hold::OnBound);
    // After a full Newton step the iterate is the minimiser of its face up to rounding. If
    // the residual is still above tolerance (tolerance 0, or a badly scaled problem) one
    // refinement step is allowed; a residual it cannot halve is the rounding floor.
    bool exact = false;
    double residual_after_exact = std::numeric_limits<double>::infinity();
    // The objective's change so far (decrease: see BoxLqStats), not tracked through the
    // interior phase.
    double change = start == BoxLqStart::Interior ? std::numeric_limits<double>::quiet_NaN() : 0.0;
    for (int iteration = 0;; ++iteration) {
      stats.iterations = iteration;
      stats.kkt_residual = kkt_residual();
      if (!std::isfinite(stats.kkt_residual)) {
        stats.status = SolverStatus::NotFinite;
        return stats;
      }
      if (stats.kkt_residual <= params_.tolerance) {
        stats.status = SolverStatus::Converged;
        break;
      }
      if (exact) {
        if (stats.kkt_residual > 0.5 * residual_after_exact) {
          stats.status = SolverStatus::Converged;
          break;
        }
        residual_after_exact = stats.kkt_residual;
      }
      if (iteration >= params_.max_iterations) {
        stats.status = SolverStatus::MaxIterations;
        break;
      }
      double step_change = 0.0;
      const Step step = take_step(x0, step_change);
      stats.factorisations = stage_factorisations_;
      stats.factor_updates = stage_updates_;
      if (step == Step::NotFinite) {
        stats.status = SolverStatus::NotFinite;
        return stats;
      }
      change += step_change;
      evaluate_gradient();
      // A face minimiser whose held components all have right-signed multipliers is the
      // optimum. Otherwise the working set follows the step taken: after a full Newton
      // step or a projected one it is re-derived from the gradient (releasing the wrong-
      // signed components), after an active-set step it keeps its components plus the one
      // just met.
      exact = step == Step::FullNewton && held_components_optimal();
      if (step != Step::ToBound) set_working_set(Hold::ByGradient);
    }
    stats.cost = cost();
    stats.decrease = -change;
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

  /// Makes stage k (0..N-1) x_{k+1} = A x_k + B u_k + c with the stage cost
  /// 1/2 x'Q x + q'x + 1/2 u'R u + r'u (R stays the problem's). Not validated: Q must be
  /// symmetric positive semidefinite; non-finite data make the next solve return NotFinite.
  /// Invalidates the cached factorisation of stages 0..k.
  void set_stage(int k, const StateMatrix& a, const InputMatrix& b, const State& c,
                 const StateMatrix& q, const State& q_linear, const Input& r_linear) noexcept {
    set_stage(k, a, b, c, q, GainMatrix::Zero(), problem_.r, q_linear, r_linear);
  }

  /// The same with a cross term u'S x (S: nu x nx) and a stage input weight R_k; the stage
  /// Hessian [Q S'; S R_k] must be PSD and R_k + B'P B positive definite.
  void set_stage(int k, const StateMatrix& a, const InputMatrix& b, const State& c,
                 const StateMatrix& q, const GainMatrix& s, const InputWeight& r,
                 const State& q_linear, const Input& r_linear) noexcept {
    const auto stage = static_cast<std::size_t>(k);
    s_[stage] = s;
    s_transposed_[stage] = s.transpose();
    r_[stage] = r;
    a_[stage].assign(a);
    b_[stage].assign(b);
    affine_[stage] = c;
    q_[stage] = q;
    q_linear_[stage] = q_linear;
    r_linear_[stage] = r_linear;
    factor_valid_from_ = std::max(factor_valid_from_, k + 1);
  }

  /// The terminal cost 1/2 x_N'Q_N x_N + q_N'x_N (Q_N symmetric PSD, not validated).
  /// Invalidates the whole cached factorisation.
  void set_terminal(const StateMatrix& q_terminal, const State& q_terminal_linear) noexcept {
    problem_.q_terminal = q_terminal;
    q_terminal_linear_ = q_terminal_linear;
    cost_to_go_[inputs_.size()] = q_terminal;
    factor_valid_from_ = problem_.horizon;
  }

  /// Adds the proximal term weight/2 sum_k ||u_k - center_k||^2 to the objective (weight >= 0,
  /// N centres; weight 0 removes it): a Levenberg-Marquardt damping that leaves the
  /// gradient at the centre unchanged. A new weight invalidates the cached factorisation.
  void set_proximal(double weight, std::span<const Input> center) noexcept {
    if (weight != proximal_weight_) factor_valid_from_ = problem_.horizon;
    proximal_weight_ = weight;
    for (std::size_t k = 0; k < proximal_center_.size() && k < center.size(); ++k) {
      proximal_center_[k] = center[k];
    }
  }

  /// s'H s for a step s of the inputs (N stages), H the QP's Hessian in the inputs (with the
  /// proximal term), by simulating the step's own state response: no cancellation, unlike a
  /// difference of two objective values.
  double curvature(std::span<const Input> step) const noexcept {
    return step_curvature(std::min(inputs_.size(), step.size()),
                          [&](std::size_t k) -> const Input& { return step[k]; });
  }


  /// Changes the box without re-validating; crossed or NaN bounds make the next solve
  /// return SolverStatus::Infeasible (the constructor throws for them instead).
  void set_input_bounds(const Input& u_min, const Input& u_max) noexcept {
    problem_.u_min = u_min;
    problem_.u_max = u_max;
    bounds_crossed_ = !bounds_ordered(u_min, u_max);
  }

  /// The KKT residual at which the next solves stop (BoxLqParams::tolerance), e.g. an outer
  /// Newton method's inexact steps (solver/gauss_newton.hpp). A value that is negative or
  /// not finite leaves it unchanged.
  void set_tolerance(double tolerance) noexcept {
    if (tolerance >= 0.0 && std::isfinite(tolerance)) params_.tolerance = tolerance;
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

  enum class Step { FullNewton, Projected, ToBound, NotFinite };

  static constexpr int kMaxArcHalvings = 30;  // arc points tried per iteration
  // Rank-one terms a factor update carries (factor_updates): measured with 3, 5 and 8 on the
  // NMPC replays, 5 and 8 alike, 3 within 0.5 %; at 5 terms an update costs about what a
  // stage factorisation does.
  static constexpr int kMaxChangeTerms = 5;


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
    double r_min = 0.0;
    problem_.r = checked_weight(problem_.r, "R", &r_min);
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
    if (!(params_.interior_tolerance > 0.0) || !std::isfinite(params_.interior_tolerance)) {
      throw std::invalid_argument("box_lq: interior_tolerance must be finite and > 0");
    }
    if (params_.max_interior_iterations < 1) {
      throw std::invalid_argument("box_lq: max_interior_iterations must be >= 1");
    }
    if (!(params_.release_fraction >= 0.0 && params_.release_fraction < 1.0)) {
      throw std::invalid_argument("box_lq: release_fraction must be in [0, 1)");
    }
  }

  // Symmetric (to rounding) and positive semidefinite; returns the symmetrised matrix, and its
  // smallest eigenvalue in min_eigenvalue if given.
  template <class Matrix>
  static Matrix checked_weight(const Matrix& w, const char* name,
                               double* min_eigenvalue = nullptr) {
    if (!w.allFinite()) {
      throw std::invalid_argument(std::string("box_lq: ") + name + " must be finite");
    }
    const double scale = std::max(1.0, w.cwiseAbs().maxCoeff());
    if ((w - w.transpose()).cwiseAbs().maxCoeff() > 1e-12 * scale) {
      throw std::invalid_argument(std::string("box_lq: ") + name + " must be symmetric");
    }
    const Matrix symmetric = 0.5 * (w + w.transpose());
    const double min_eig = min_symmetric_eigenvalue(symmetric);
    if (min_eigenvalue != nullptr) *min_eigenvalue = min_eig;
    if (!(min_eig >= -1e-12 * scale)) {  // NaN too: the eigenvalues could not be computed
      throw std::invalid_argument(std::string("box_lq: ") + name +
                                  " must be positive semidefinite");
    }
    return symmetric;
  }

  // x'Mx for an nx x nx M, the product formed first: inside a dot, Eigen would compute each
  // coefficient of Mx as a strided row sum.
  static double quadratic_form(const StateMatrix& m, const State& x) {
    const State mx = m.lazyProduct(x);
    return x.dot(mx);
  }

  Input project(const Input& u) const {
    return u.cwiseMax(problem_.u_min).cwiseMin(problem_.u_max);
  }

  // states_ from x0 and inputs_.
  void rollout(const State& x0) {
    states_[0] = x0;
    for (std::size_t k = 0; k < inputs_.size(); ++k) {
      states_[k + 1] = a_[k].times(states_[k]) + b_[k].times(inputs_[k]) + affine_[k];
    }
  }

  // gradient_ = grad_u f at (inputs_, states_) by the adjoint (costate) recursion
  // lambda_N = Q_N x_N + q_N, lambda_k = Q_k x_k + q_k + A_k' lambda_{k+1},
  // grad_{u_k} f = R u_k + r_k + B_k' lambda_{k+1}. The stage parts (the terms without
  // lambda) are kept for newton_step(), which runs at the same iterate.
  void evaluate_gradient() {
    const std::size_t n = inputs_.size();
    State costate = problem_.q_terminal.lazyProduct(states_[n]) + q_terminal_linear_;
    terminal_stage_term_ = costate;
    for (std::size_t k = n; k-- > 0;) {
      input_stage_term_[k] = r_[k] * inputs_[k] + s_[k].lazyProduct(states_[k]) + r_linear_[k] +
                           proximal_weight_ * (inputs_[k] - proximal_center_[k]);
      const State qx = q_[k].lazyProduct(states_[k]);
      const State su = s_transposed_[k].lazyProduct(inputs_[k]);
      state_stage_term_[k] = qx + su + q_linear_[k];
      gradient_[k] = input_stage_term_[k] + b_[k].transpose_times(costate);
      const State previous = state_stage_term_[k] + a_[k].transpose_times(costate);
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

  // Which components a working set holds on their bounds (fixed inputs, u_min = u_max,
  // always).
  enum class Hold {
    OnBound,     // every component on a bound (a warm start's active set)
    // those on a bound that the gradient pushes outwards (or is zero there), and those it
    // pushes inwards by less than release_fraction of the largest such push
    ByGradient,
  };

  // How hard the gradient pushes component i of stage k into the box from the bound it is
  // on: -g at u_min, g at u_max (> 0: its multiplier has the wrong sign); NaN off the
  // bounds, so that every comparison with it is false. For u_min < u_max (the callers skip
  // fixed components). The one sign test of largest_inward_gradient, set_working_set and
  // held_components_optimal.
  double inward_push(std::size_t k, int i) const {
    const double u = inputs_[k](i), g = gradient_[k](i);
    if (u == problem_.u_min(i)) return -g;
    if (u == problem_.u_max(i)) return g;
    return std::numeric_limits<double>::quiet_NaN();
  }

  // The largest inward push of a component on a bound: the most wrong-signed multiplier, 0
  // when there is none.
  double largest_inward_gradient() const {
    double largest = 0.0;
    for (std::size_t k = 0; k < inputs_.size(); ++k) {
      for (int i = 0; i < NU; ++i) {
        if (problem_.u_min(i) == problem_.u_max(i)) continue;
        largest = std::max(largest, inward_push(k, i));  // a NaN push leaves it
      }
    }
    return largest;
  }

  void set_working_set(Hold rule) {
    // Inward pushes up to this stay held (0 for release_fraction 0: none does).
    const double kept = rule == Hold::ByGradient && params_.release_fraction > 0.0
                            ? params_.release_fraction * largest_inward_gradient()
                            : 0.0;
    for (std::size_t k = 0; k < inputs_.size(); ++k) {
      Mask mask = 0;
      for (int i = 0; i < NU; ++i) {
        const double lo = problem_.u_min(i), hi = problem_.u_max(i);
        const double u = inputs_[k](i);
        const bool held = rule == Hold::OnBound ? u == lo || u == hi
                                                : lo == hi || inward_push(k, i) <= kept;
        if (!held) mask |= Mask{1} << i;
      }
      free_mask_[k] = mask;
    }
  }

  // At a face minimiser the free gradient is zero (to rounding); the point is the optimum
  // if every held component has a multiplier of the right sign (gradient >= 0 at a lower
  // bound, <= 0 at an upper one).
  bool held_components_optimal() const {
    for (std::size_t k = 0; k < inputs_.size(); ++k) {
      for (int i = 0; i < NU; ++i) {
        if (is_free(free_mask_[k], i) || problem_.u_min(i) == problem_.u_max(i)) continue;
        if (!(inward_push(k, i) <= 0.0)) return false;
      }
    }
    return true;
  }

  // Whether u + alpha step_ takes free component i of stage k onto (or past) a bound; the
  // bound is returned in bound. The same test serves step_to_first_bound, hold_blocking and
  // trial_change, so the component that limits alpha is the one held and put on its bound.
  bool reaches_bound(std::size_t k, int i, double alpha, double& bound) const {
    const double d = step_[k](i);
    if (!is_free(free_mask_[k], i) || d == 0.0) return false;
    bound = d < 0.0 ? problem_.u_min(i) : problem_.u_max(i);
    return (bound - inputs_[k](i)) / d <= alpha;  // -inf bound: -inf / d = +inf, never
  }

  // Largest alpha in [0, 1] with u + alpha step_ inside the box (the held components do
  // not move).
  double step_to_first_bound() const {
    double alpha = 1.0;
    for (std::size_t k = 0; k < inputs_.size(); ++k) {
      for (int i = 0; i < NU; ++i) {
        double bound = 0.0;
        if (reaches_bound(k, i, alpha, bound)) {
          alpha = std::max(0.0, (bound - inputs_[k](i)) / step_[k](i));
        }
      }
    }
    return alpha;
  }

  // Hold every free component that u + alpha step_ takes onto a bound; returns whether any
  // was added. The iterate is not moved.
  bool hold_blocking(double alpha) {
    bool added = false;
    for (std::size_t k = 0; k < inputs_.size(); ++k) {
      for (int i = 0; i < NU; ++i) {
        double bound = 0.0;
        if (reaches_bound(k, i, alpha, bound)) {
          free_mask_[k] &= ~(Mask{1} << i);
          added = true;
        }
      }
    }
    return added;
  }

  // trial_inputs_ = P(u + alpha step_), with the components that alpha takes onto a bound
  // put exactly there. Returns the change of f, g's + 1/2 s'Hs for s = trial - u, computed
  // by simulating the step's own state response, which has no cancellation, unlike
  // f(u + s) - f(u). With on_face (alpha no larger than the step to the first bound, so
  // that s = alpha d on the face up to the bounds it meets), s'Hs is -alpha g's: d is the
  // face's Newton step, H_FF d_F = -g_F, and s is zero off F. That saves the simulation:
  // the arc's and the step to the bound's were 7.3 % of the NMPC's instructions, the
  // latter's 2.1 % (callgrind, the seed's dynamic replay at N = 20).
  double trial_change(double alpha, bool on_face = false) {
    const std::size_t n = inputs_.size();
    double slope = 0.0;  // g's
    for (std::size_t k = 0; k < n; ++k) {
      const Input& u = inputs_[k];
      trial_inputs_[k] = project(u + alpha * step_[k]);
      for (int i = 0; i < NU; ++i) {
        double bound = 0.0;
        if (reaches_bound(k, i, alpha, bound)) trial_inputs_[k](i) = bound;
      }
      slope += gradient_[k].dot(trial_inputs_[k] - u);
    }
    if (on_face) return slope * (1.0 - 0.5 * alpha);
    const double curvature =
        step_curvature(n, [&](std::size_t k) -> Input { return trial_inputs_[k] - inputs_[k]; });
    return slope + 0.5 * curvature;
  }

  // s'Hs for the input step s_k = input_step(k) of stages 0..stages-1 (zero after them), H
  // the QP's Hessian in the inputs with the proximal term, from the step's own state
  // response (curvature() and trial_change()).
  template <class InputStep>
  double step_curvature(std::size_t stages, const InputStep& input_step) const noexcept {
    double total = 0.0;
    State state_step = State::Zero();
    for (std::size_t k = 0; k < stages; ++k) {
      const Input s = input_step(k);
      total += quadratic_form(q_[k], state_step) +
               s.dot(r_[k] * s + 2.0 * s_[k].lazyProduct(state_step)) +
               proximal_weight_ * s.squaredNorm();
      const State next = a_[k].times(state_step) + b_[k].times(s);
      state_step = next;
    }
    return total + quadratic_form(problem_.q_terminal, state_step);
  }

  // One iteration: the Newton step on the current face, then the full step if it stays in
  // the box, else the better of the projected Newton point (a) and the step to the first
  // bound (b). A Newton step that leaves the box at once (alpha = 0: a free component on
  // its bound with the step pointing out) only grows the working set and is redone; that
  // happens at most once per component. `change` returns f's change by the step taken
  // (unset after NotFinite).
  Step take_step(const State& x0, double& change) {
    double alpha = 0.0;
    for (;;) {
      if (!factorise()) return Step::NotFinite;
      newton_step();
      alpha = step_to_first_bound();
      if (alpha > 0.0 || !hold_blocking(0.0)) break;
    }
    if (alpha >= 1.0) {
      // The face minimiser is inside the box: no projection, f drops by 1/2 s'Hs = -1/2 g's.
      double slope = 0.0;  // g's
      for (std::size_t k = 0; k < inputs_.size(); ++k) {
        slope += gradient_[k].dot(step_[k]);
        inputs_[k] = project(inputs_[k] + step_[k]);
      }
      change = 0.5 * slope;
      rollout(x0);
      return Step::FullNewton;
    }
    // (a): the best point of the projection arc P(u + beta d), beta = 1, 1/2, ... > alpha,
    // searched until f stops improving.
    double change_projected = std::numeric_limits<double>::infinity();
    double beta = 1.0;
    for (int halving = 0; halving < kMaxArcHalvings && beta > alpha; ++halving, beta *= 0.5) {
      const double change = trial_change(beta);
      if (!std::isfinite(change)) return Step::NotFinite;
      if (change >= change_projected) break;
      change_projected = change;
      projected_inputs_.swap(trial_inputs_);
    }
    // (b), and the choice: (a) only if it decreases f more.
    const double change_to_bound = trial_change(alpha, /*on_face=*/true);
    if (!std::isfinite(change_to_bound)) return Step::NotFinite;
    if (change_projected < change_to_bound) {
      change = change_projected;
      inputs_.swap(projected_inputs_);
      rollout(x0);
      return Step::Projected;
    }
    change = change_to_bound;
    hold_blocking(alpha);
    inputs_.swap(trial_inputs_);
    rollout(x0);
    return Step::ToBound;
  }

  // Riccati factorisation for the current free sets, reusing the cached tail: stage k is
  // valid while its free set and those of all later stages match the cached ones.
  //
  // With factor_updates, a stage whose cached factors are valid for its free set but whose
  // P_{k+1} changed is updated instead of re-factorised. A change of P_{k+1} by sigma v v'
  // changes the stage's KKT matrix [R + B'PB, G; G', Q + A'PA] by sigma w w', w = (B'v, A'v),
  // and the Schur complement of a rank-one update is a rank-one update: with b = B'v (its
  // held entries dropped), h = H_FF^{-1} b, gamma = sigma / (1 + sigma b'h) and the
  // closed-loop z = (A + BK)'v = A'v + K'b,
  //   H_FF^{-1} -= gamma h h',   K -= gamma h z',   P_k += gamma z z',
  // and the next stage down sees the change gamma z z' (a Sherman-Morrison step; ~150
  // multiply-adds per term against ~700 for a stage factorisation). A stage whose free set
  // changed is factorised, and the change of its P_k (rank one per component freed or held,
  // plus the terms from above) is split into rank-one terms by symmetric pivoting on the
  // difference of the new and the cached P_k; more than kMaxChangeTerms of them, a
  // difference the terms do not reproduce to 1e-11 of P's size, or a pivot 1 + sigma b'h
  // <= 1e-12 (a downdate that would leave H_FF barely positive definite) end the updates:
  // the stages below are factorised as without them. Why: on the NMPC's hover QPs
  // (bench/bench_nmpc.cpp) a step changes one or two bounds and each change re-factorised
  // every stage below it. Over the seed's replays at N = 20 (no clock): -13.6 % instructions
  // (static-obstacle), -9.6 % (dynamic), -11.9 % (dense-field) under callgrind, the iterates
  // the same to rounding (replay checksums equal to 10 digits), and bench_nmpc's median step
  // -9 % (static) and -5 % (dynamic) in CPU time (the commit message has the commands:
  // "Box QP: update the Riccati factors by rank-one terms at a bound change"). Why not by
  // default: the updates carry the rounding of the factors they start
  // from through every later change of the solve, where a re-factorisation starts afresh;
  // the strongly unstable instances of tests/solver/test_box_lq.cpp (||H|| up to 2e11) are
  // solved without them, and the NMPC treats a QP that fails as non-convex (more damping).
  bool factorise() {
    int k = problem_.horizon - 1;
    while (k >= factor_valid_from_ && free_mask_[static_cast<std::size_t>(k)] ==
                                          factor_mask_[static_cast<std::size_t>(k)]) {
      --k;
    }
    if (params_.factor_updates) return factorise_with_updates(k);
    return factorise_from(k);
  }

  // Stages k..0 factorised afresh (the cache of those above is valid).
  bool factorise_from(int k) {
    for (; k >= 0; --k) {
      if (!factorise_and_cache(k)) return false;
    }
    return true;
  }

  // Stage k factorised, counted and cached (valid from k on), or false (valid from k + 1).
  bool factorise_and_cache(int k) {
    const auto stage = static_cast<std::size_t>(k);
    ++stage_factorisations_;
    if (!factorise_stage(stage)) {
      factor_valid_from_ = k + 1;
      return false;
    }
    factor_mask_[stage] = free_mask_[stage];
    factor_valid_from_ = k;
    return true;
  }

  // Stages k..0 with factor_updates (see factorise()): stage k's free set changed or its
  // cache is invalid; below it a valid stage with an unchanged free set is updated.
  bool factorise_with_updates(int k) {
    const int valid_from = factor_valid_from_;  // stages below it have no valid cache
    bool have_terms = false;  // change_terms_ hold the change of P_{k+1}
    for (; k >= 0; --k) {
      const auto stage = static_cast<std::size_t>(k);
      const bool cached = k >= valid_from;
      if (cached && have_terms && free_mask_[stage] == factor_mask_[stage]) {
        if (!update_stage(stage)) {
          // A pivot too small: the stage's factors are part-updated, re-factorise from here
          // (counted as factorisations, not as an update).
          return factorise_from(k);
        }
        ++stage_updates_;
        factor_valid_from_ = k;
        continue;
      }
      // Below valid_from no stage has a P_k before to take the change from: factorised as
      // without updates (copying P_k for nothing there cost 1 % of the NMPC's instructions,
      // a memcpy call per stage).
      if (!cached) return factorise_from(k);
      const StateMatrix cached_cost_to_go = cost_to_go_[stage];  // P_k before
      if (!factorise_and_cache(k)) return false;
      have_terms = split_change(cost_to_go_[stage] - cached_cost_to_go,
                                std::max(cost_to_go_[stage].cwiseAbs().maxCoeff(),
                                         cached_cost_to_go.cwiseAbs().maxCoeff()));
    }
    return true;
  }

  // change = sum_t sigma_t v_t v_t' (sigma_t = +-1) into change_terms_, by symmetric pivoting
  // on the largest diagonal entry; false if that needs more than kMaxChangeTerms terms or
  // leaves more than 1e-11 scale (scale: the size of P) unexplained.
  bool split_change(StateMatrix change, double scale) {
    num_change_terms_ = 0;
    if (!(scale > 0.0) || !std::isfinite(scale)) return false;
    for (int t = 0; t < NX; ++t) {
      int j = 0;
      change.diagonal().cwiseAbs().maxCoeff(&j);
      const double pivot = change(j, j);
      if (!(std::abs(pivot) > 1e-13 * scale)) break;
      if (num_change_terms_ == kMaxChangeTerms) return false;
      RankOneTerm& term = change_terms_[static_cast<std::size_t>(num_change_terms_++)];
      term.sigma = pivot > 0.0 ? 1.0 : -1.0;
      term.v = change.col(j) / std::sqrt(std::abs(pivot));
      change.noalias() -= term.sigma * term.v * term.v.transpose();
    }
    return change.cwiseAbs().maxCoeff() <= 1e-11 * scale;
  }

  // Stage k's factors after P_{k+1} changed by change_terms_ (see factorise()), the terms
  // replaced by those of P_k's change. false: a pivot 1 + sigma b'h was not > 1e-12.
  bool update_stage(std::size_t k) {
    InputWeight& h_inverse = hessian_inverse_[k];
    InputMatrix& gain_transposed = gain_transposed_[k];  // K'
    StateMatrix& p = cost_to_go_[k];
    for (int t = 0; t < num_change_terms_; ++t) {
      RankOneTerm& term = change_terms_[static_cast<std::size_t>(t)];
      const Input b = b_[k].transpose_times(term.v);  // held entries meet zero rows of H^{-1}
      const Input h = h_inverse * b;
      const double pivot = 1.0 + term.sigma * b.dot(h);
      if (!(pivot > 1e-12)) return false;
      const double gamma = term.sigma / pivot;
      const State z = a_[k].transpose_times(term.v) + gain_transposed * b;
      const Input gamma_h = gamma * h;
      gain_transposed.noalias() -= z * gamma_h.transpose();
      h_inverse.noalias() -= gamma_h * h.transpose();
      p.noalias() += (gamma * z) * z.transpose();  // z z' is exactly symmetric
      term.sigma = gamma;
      term.v = z;
    }
    return true;
  }

  // H^{-1} = L^{-T} L^{-1} from the Cholesky factor H = L L' (into `inverse`), or false if
  // a pivot is <= 0 (H not positive definite; a NaN pivot passes, as in Eigen::LLT, and the
  // solve then ends NotFinite). Written out because Eigen::LLT is an out-of-line call that
  // also computes H's L1 norm, and LLT::solve with a matrix right-hand side runs Eigen's
  // blocked triangular kernel, which for nu x nu cost more than the rest of a stage
  // (callgrind, NMPC replay).
  static bool inverse_by_cholesky(const InputWeight& h, InputWeight& inverse) {
    InputWeight l = InputWeight::Zero();
    for (int j = 0; j < NU; ++j) {
      double pivot = h(j, j);
      for (int m = 0; m < j; ++m) pivot -= l(j, m) * l(j, m);
      if (pivot <= 0.0) return false;
      l(j, j) = std::sqrt(pivot);
      for (int i = j + 1; i < NU; ++i) {
        double sum = h(i, j);
        for (int m = 0; m < j; ++m) sum -= l(i, m) * l(j, m);
        l(i, j) = sum / l(j, j);
      }
    }
    InputWeight l_inverse = InputWeight::Zero();
    for (int j = 0; j < NU; ++j) {
      l_inverse(j, j) = 1.0 / l(j, j);
      for (int i = j + 1; i < NU; ++i) {
        double sum = 0.0;
        for (int m = j; m < i; ++m) sum += l(i, m) * l_inverse(m, j);
        l_inverse(i, j) = -sum / l(i, i);
      }
    }
    inverse = l_inverse.transpose().lazyProduct(l_inverse);
    return true;
  }

  // With P = P_{k+1}:  H = R + B'PB (nu x nu), G = B'PA (nu x nx). On the free set F,
  // K = -H_FF^{-1} G_F (zero rows for held components) and
  // P_k = Q + A'PA - G_F' H_FF^{-1} G_F = Q + A'PA + G_F' K.
  // P is symmetric, so A'PA = (PA)'A and G' = (PA)'B: with (PA)' formed once, every product
  // with A or B is a sum of column updates (StageMatrix::left_multiplied), which vectorise;
  // A'(PA) directly would update strided rows. G is kept transposed (nx x nu) for the same
  // reason. Cost per stage for the NMPC (nx = 8, nu = 3, nnz(A) = 16, nnz(B) = 5): ~700
  // multiply-adds.
  bool factorise_stage(std::size_t k) {
    const StateMatrix& p_next = cost_to_go_[k + 1];
    const StageMatrix<NX, NX>& a = a_[k];
    const StageMatrix<NX, NU>& b = b_[k];
    const InputMatrix pb = b.left_multiplied(p_next);
    const StateMatrix pa_transposed = a.left_multiplied(p_next).transpose();  // A'P
    InputWeight h = r_[k] + b.transpose_multiplied(pb);
    h.diagonal().array() += proximal_weight_;
    h.diagonal() += barrier_curvature_[k];  // zero outside the interior start
    InputMatrix g_transposed = s_transposed_[k] + b.left_multiplied(pa_transposed);  // G'
    const Mask mask = free_mask_[k];

    // H with held rows/columns replaced by those of the identity: its inverse is H_FF^{-1}
    // on F and the identity on the held part, so fixed-size algebra serves every F. (When
    // every input is free, the common case, these loops change nothing.)
    for (int i = 0; i < NU; ++i) {
      if (is_free(mask, i)) continue;
      h.row(i).setZero();
      h.col(i).setZero();
      h(i, i) = 1.0;
      g_transposed.col(i).setZero();
    }
    InputWeight& h_inverse = hessian_inverse_[k];
    if (!inverse_by_cholesky(h, h_inverse)) return false;
    for (int i = 0; i < NU; ++i) {
      if (is_free(mask, i)) continue;
      h_inverse.row(i).setZero();
      h_inverse.col(i).setZero();
    }
    const InputMatrix gain_transposed = -g_transposed.lazyProduct(h_inverse);  // K'
    gain_transposed_[k] = gain_transposed;
    StateMatrix& p = cost_to_go_[k];
    p = q_[k] + a.left_multiplied(pa_transposed) +
        g_transposed.lazyProduct(gain_transposed.transpose());
    // Exactly symmetric: the upper triangle from the lower (the two differ by rounding).
    for (int j = 1; j < NX; ++j) {
      for (int i = 0; i < j; ++i) p(i, j) = p(j, i);
    }
    return true;
  }

  // The Newton step into step_: the minimiser of f on the current face (held components
  // fixed: zero rows of step_) minus the iterate. It solves the LQ problem in (dx, du) with
  // dx_0 = 0 and the linear terms of f's expansion at the iterate (Q x_k + q, R u_k + r,
  // Q_N x_N + q_N), so it is computed from the current gradient, not as an absolute point:
  // rounding errors scale with the step, and a second step refines a first (iterative
  // refinement). Backward: e = R u_k + r + B'p_{k+1} on F, feedforward -H_FF^{-1} e,
  // p_k = Q x_k + q + A'p_{k+1} + K'e. Forward: du_k = K dx_k + feedforward.
  // The stage terms are evaluate_gradient()'s, at the same iterate (every move of the
  // iterate is followed by evaluate_gradient()). Why p and not its difference from the
  // costate, which would need only the gradient: the costate follows the open-loop A',
  // p the closed loop, and on an unstable A over a long horizon the difference cancelled
  // to a 0.6 error in the first gain (test_box_lq_lqr.cpp's DARE test).
  void newton_step() {
    const std::size_t n = inputs_.size();
    State cost_to_go_linear = terminal_stage_term_;  // p_{k+1}
    for (std::size_t k = n; k-- > 0;) {
      Input e = input_stage_term_[k] + barrier_gradient_[k] +  // zero outside the interior start
                b_[k].transpose_times(cost_to_go_linear);
      for (int i = 0; i < NU; ++i) {
        if (!is_free(free_mask_[k], i)) e(i) = 0.0;
      }
      feedforward_[k] = -hessian_inverse_[k] * e;
      const State feedback = gain_transposed_[k].lazyProduct(e);  // K'e
      const State previous =
          state_stage_term_[k] + a_[k].transpose_times(cost_to_go_linear) + feedback;
      cost_to_go_linear = previous;
    }
    State state_step = State::Zero();
    for (std::size_t k = 0; k < n; ++k) {
      step_[k] = gain_transposed_[k].transpose().lazyProduct(state_step) + feedforward_[k];
      const State next = a_[k].times(state_step) + b_[k].times(step_[k]);
      state_step = next;
    }
  }

  // The interior start (see the header): Mehrotra predictor-corrector iterations on
  //   grad f(u) - z_lo + z_hi = 0,  (u - u_min) z_lo = mu,  (u_max - u) z_hi = mu,
  // with s_lo = u - u_min, s_hi = u_max - u > 0 and z >= 0 for each finite bound. Eliminating
  // dz, the step solves the LQ problem (H + diag(z_lo/s_lo + z_hi/s_hi)) du = -(grad f - t_lo/s_lo
  // + t_hi/s_hi), with t = sigma mu (corrector: minus the predictor's ds dz), which is
  // factorise() with the barrier curvature and newton_step() with the barrier gradient. Ends
  // with inputs_ strictly inside or snapped onto bounds; solve() then zeroes the barrier
  // terms and drops the cached factors (on every exit) and, after a true return, evaluates
  // states_ and gradient_ (which this reads only after its own rollout).
  // false: a factorisation failed (not convex on the box's interior) or a value is not
  // finite. Components with u_min = u_max stay fixed and out of the barrier. A box too narrow
  // (or too far from 0) to start strictly inside ends the phase at once: the active-set
  // phase then starts from the stored inputs, those of the stages before the one found too
  // narrow already moved inside (still in the box).
  bool interior_phase(const State& x0, int& iterations) {
    const std::size_t n = inputs_.size();
    const Input& lo = problem_.u_min;
    const Input& hi = problem_.u_max;
    Mask fixed = 0;
    Mask has_lower = 0, has_upper = 0;
    for (int i = 0; i < NU; ++i) {
      if (lo(i) == hi(i)) {
        fixed |= Mask{1} << i;
        continue;
      }
      if (std::isfinite(lo(i))) has_lower |= Mask{1} << i;
      if (std::isfinite(hi(i))) has_upper |= Mask{1} << i;
    }
    const int barriers =
        static_cast<int>(n) * (std::popcount(has_lower) + std::popcount(has_upper));
    iterations = 0;
    if (barriers == 0) return true;  // nothing to find: the active-set phase takes one step
    const Mask all = ~Mask{0} >> (32 - NU);
    for (auto& mask : free_mask_) mask = all & ~fixed;
    auto lower = [&](int i) { return is_free(has_lower, i); };
    auto upper = [&](int i) { return is_free(has_upper, i); };
    // The nearest doubles strictly inside each bound (the iterates are kept there against
    // rounding), computed once: std::nextafter is a library call, and per component and
    // iteration it cost 6 % of the phase's instructions (callgrind, static N = 20 replay
    // with the start forced on).
    constexpr double kInf = std::numeric_limits<double>::infinity();
    Input inside_lower, inside_upper;
    for (int i = 0; i < NU; ++i) {
      inside_lower(i) = std::nextafter(lo(i), kInf);
      inside_upper(i) = std::nextafter(hi(i), -kInf);
    }

    // Start strictly inside (1% of the box's width from a bound, or 0.01 for a one-sided one),
    // with multipliers that match the gradient's sign plus a complementarity of mu0 each.
    constexpr double kStartComplementarity = 1e-2;
    for (std::size_t k = 0; k < n; ++k) {
      for (int i = 0; i < NU; ++i) {
        const double width = hi(i) - lo(i);
        const double inset = std::isfinite(width) ? 1e-2 * width : 1e-2;
        double& u = inputs_[k](i);
        if (lower(i)) u = std::max(u, lo(i) + inset);
        if (upper(i)) u = std::min(u, hi(i) - inset);
        if ((lower(i) && !(u > lo(i))) || (upper(i) && !(u < hi(i)))) return true;
      }
    }
    rollout(x0);
    evaluate_gradient();
    for (std::size_t k = 0; k < n; ++k) {
      for (int i = 0; i < NU; ++i) {
        const double u = inputs_[k](i), g = gradient_[k](i);
        lower_multiplier_[k](i) =
            lower(i) ? std::max(g, 0.0) + kStartComplementarity / (u - lo(i)) : 0.0;
        upper_multiplier_[k](i) =
            upper(i) ? std::max(-g, 0.0) + kStartComplementarity / (hi(i) - u) : 0.0;
      }
    }
    // The longest step in (0, 1] keeping s and z >= 0 along (du, dz_lo, dz_hi).
    auto step_bound = [&](const std::vector<Input>& du) {
      double alpha = 1.0;
      for (std::size_t k = 0; k < n; ++k) {
        for (int i = 0; i < NU; ++i) {
          const double u = inputs_[k](i), d = du[k](i);
          if (lower(i)) {
            if (d < 0.0) alpha = std::min(alpha, (lo(i) - u) / d);
            const double dz = lower_multiplier_step_[k](i);
            if (dz < 0.0) alpha = std::min(alpha, -lower_multiplier_[k](i) / dz);
          }
          if (upper(i)) {
            if (d > 0.0) alpha = std::min(alpha, (hi(i) - u) / d);
            const double dz = upper_multiplier_step_[k](i);
            if (dz < 0.0) alpha = std::min(alpha, -upper_multiplier_[k](i) / dz);
          }
        }
      }
      return alpha;
    };
    // dz from du and the complementarity targets t_lo, t_hi (per component).
    auto multiplier_steps = [&](const std::vector<Input>& du, double target,
                                const std::vector<Input>* predictor) {
      for (std::size_t k = 0; k < n; ++k) {
        for (int i = 0; i < NU; ++i) {
          const double u = inputs_[k](i), d = du[k](i);
          double& dz_lo = lower_multiplier_step_[k](i);
          double& dz_hi = upper_multiplier_step_[k](i);
          if (lower(i)) {
            const double s = u - lo(i), z = lower_multiplier_[k](i);
            const double t = target - (predictor ? (*predictor)[k](i) * dz_lo : 0.0);
            dz_lo = (t - s * z - z * d) / s;
          }
          if (upper(i)) {
            const double s = hi(i) - u, z = upper_multiplier_[k](i);
            const double t = target + (predictor ? (*predictor)[k](i) * dz_hi : 0.0);
            dz_hi = (t - s * z + z * d) / s;
          }
        }
      }
    };

    for (; iterations < params_.max_interior_iterations; ++iterations) {
      double complementarity = 0.0, stationarity = 0.0;
      for (std::size_t k = 0; k < n; ++k) {
        for (int i = 0; i < NU; ++i) {
          if (is_free(fixed, i)) continue;
          const double u = inputs_[k](i);
          double r = gradient_[k](i);
          if (lower(i)) {
            complementarity += (u - lo(i)) * lower_multiplier_[k](i);
            r -= lower_multiplier_[k](i);
          }
          if (upper(i)) {
            complementarity += (hi(i) - u) * upper_multiplier_[k](i);
            r += upper_multiplier_[k](i);
          }
          if (!(std::abs(r) <= stationarity)) stationarity = std::abs(r);  // NaN sticks
        }
      }
      const double mu = complementarity / barriers;
      if (!std::isfinite(mu) || !std::isfinite(stationarity)) return false;
      if (mu <= params_.interior_tolerance && stationarity <= 1e2 * params_.interior_tolerance) {
        break;
      }

      for (std::size_t k = 0; k < n; ++k) {
        for (int i = 0; i < NU; ++i) {
          const double u = inputs_[k](i);
          double curvature = 0.0;
          if (lower(i)) curvature += lower_multiplier_[k](i) / (u - lo(i));
          if (upper(i)) curvature += upper_multiplier_[k](i) / (hi(i) - u);
          barrier_curvature_[k](i) = curvature;
        }
        barrier_gradient_[k].setZero();
      }
      factor_valid_from_ = problem_.horizon;  // the curvature changed at every stage
      if (!factorise()) return false;
      // Predictor (t = 0), then sigma = (mu_aff / mu)^3 and the corrector on the same factors.
      newton_step();
      for (const Input& d : step_) {
        if (!d.allFinite()) return false;
      }
      predictor_step_.swap(step_);
      multiplier_steps(predictor_step_, 0.0, nullptr);
      const double alpha_affine = step_bound(predictor_step_);
      double complementarity_affine = 0.0;
      for (std::size_t k = 0; k < n; ++k) {
        for (int i = 0; i < NU; ++i) {
          const double u = inputs_[k](i) + alpha_affine * predictor_step_[k](i);
          if (lower(i)) {
            complementarity_affine += (u - lo(i)) * (lower_multiplier_[k](i) +
                                                     alpha_affine * lower_multiplier_step_[k](i));
          }
          if (upper(i)) {
            complementarity_affine += (hi(i) - u) * (upper_multiplier_[k](i) +
                                                     alpha_affine * upper_multiplier_step_[k](i));
          }
        }
      }
      const double sigma = std::pow(std::min(1.0, complementarity_affine / barriers / mu), 3);
      const double target = sigma * mu;
      for (std::size_t k = 0; k < n; ++k) {
        for (int i = 0; i < NU; ++i) {
          const double u = inputs_[k](i), d = predictor_step_[k](i);
          double g = 0.0;
          if (lower(i)) g -= (target - d * lower_multiplier_step_[k](i)) / (u - lo(i));
          if (upper(i)) g += (target + d * upper_multiplier_step_[k](i)) / (hi(i) - u);
          barrier_gradient_[k](i) = g;
        }
      }
      newton_step();
      multiplier_steps(step_, target, &predictor_step_);
      for (std::size_t k = 0; k < n; ++k) {
        if (!step_[k].allFinite() || !lower_multiplier_step_[k].allFinite() ||
            !upper_multiplier_step_[k].allFinite()) {
          return false;
        }
      }
      const double alpha = 0.995 * step_bound(step_);  // step_bound <= 1
      for (std::size_t k = 0; k < n; ++k) {
        inputs_[k] += alpha * step_[k];
        lower_multiplier_[k] += alpha * lower_multiplier_step_[k];
        upper_multiplier_[k] += alpha * upper_multiplier_step_[k];
        for (int i = 0; i < NU; ++i) {  // strictly inside, against rounding
          double& u = inputs_[k](i);
          if (lower(i)) u = std::max(u, inside_lower(i));
          if (upper(i)) u = std::min(u, inside_upper(i));
        }
      }
      rollout(x0);
      evaluate_gradient();
    }
    // Hand over: a component whose multiplier exceeds its distance to the bound goes onto it.
    // (The rule compares a multiplier with a distance, so it depends on the inputs' scaling;
    // a wrong guess costs active-set iterations, not accuracy.)
    for (std::size_t k = 0; k < n; ++k) {
      for (int i = 0; i < NU; ++i) {
        double& u = inputs_[k](i);
        if (lower(i) && lower_multiplier_[k](i) > u - lo(i)) u = lo(i);
        if (upper(i) && upper_multiplier_[k](i) > hi(i) - u) u = hi(i);
      }
      if (!inputs_[k].allFinite()) return false;
    }
    return true;
  }

  // The objective at (inputs_, states_) from evaluate_gradient()'s stage terms at the same
  // iterate (solve() calls it only there): with t_x = Q x + S'u + q and t_u = R u + S x + r +
  // w (u - c), a stage's 1/2 x'Qx + u'Sx + q'x + 1/2 u'Ru + r'u is 1/2 x'(t_x + q) +
  // 1/2 u'(t_u - w (u - c) + r), and the terminal's 1/2 x'(t_N + q_N). Dot products instead
  // of the quadratic forms, which cost 1.4 % of the NMPC's instructions (callgrind, seed's
  // dynamic replay at N = 20), the same objective up to rounding.
  double cost() const {
    const std::size_t n = inputs_.size();
    double total = 0.0;
    for (std::size_t k = 0; k < n; ++k) {
      const State& x = states_[k];
      const Input& u = inputs_[k];
      const Input offset = u - proximal_center_[k];
      total += x.dot(state_stage_term_[k] + q_linear_[k]) +
               u.dot(input_stage_term_[k] - proximal_weight_ * offset + r_linear_[k]) +
               proximal_weight_ * offset.squaredNorm();
    }
    const State& x_n = states_[n];
    return 0.5 * (total + x_n.dot(terminal_stage_term_ + q_terminal_linear_));
  }

  Problem problem_;
  Params params_;
  bool regularised_ = false;
  bool bounds_crossed_ = false;

  // Stage data (time-varying after set_stage; the constructor's problem repeated otherwise)
  // and linear terms.
  std::vector<StageMatrix<NX, NX>> a_;  // A_k, N (dense, and sparse: stage_matrix.hpp)
  std::vector<StageMatrix<NX, NU>> b_;  // B_k, N
  std::vector<State> affine_;        // c_k, N
  std::vector<StateMatrix> q_;       // Q_k, N
  std::vector<InputWeight> r_;       // R_k, N
  std::vector<GainMatrix> s_;        // S_k (nu x nx), N
  // S_k' (nx x nu), N: see the header (Structure). S_k stays beside it for S_k x, which
  // evaluate_gradient, step_curvature and cost() take inside sums, where S_k'.transpose()
  // would be the row-major view that falls back to scalar code.
  std::vector<InputMatrix> s_transposed_;
  std::vector<Input> proximal_center_;  // N: the proximal term's centres
  double proximal_weight_ = 0.0;        // its weight (0: none)
  std::vector<State> q_linear_;      // q_k, N
  std::vector<Input> r_linear_;      // r_k, N
  State q_terminal_linear_ = State::Zero();  // q_N

  // Iterate and result.
  std::vector<Input> inputs_;     // u_k, N
  std::vector<State> states_;     // x_k, N + 1
  std::vector<Input> gradient_;   // grad_{u_k} f, N
  // The gradient's stage terms at the iterate (the parts without the costate): R u_k + S x_k
  // + r_k (+ the proximal term), Q x_k + S'u_k + q_k (N each), and Q_N x_N + q_N.
  std::vector<Input> input_stage_term_;
  std::vector<State> state_stage_term_;
  State terminal_stage_term_ = State::Zero();
  std::vector<Mask> free_mask_;   // free components of the current face, N

  // Newton step and the two candidate iterates.
  std::vector<Input> step_;              // du_k on the face, N
  std::vector<Input> trial_inputs_;      // N
  std::vector<Input> projected_inputs_;  // P(u + du), N
  std::vector<Input> feedforward_;    // Riccati feedforward on the free set, N

  // Riccati factorisation cache, valid for stages >= factor_valid_from_ with free sets
  // factor_mask_.
  std::vector<StateMatrix> cost_to_go_;       // P_k, nx x nx, N + 1 (P_N = Q_N)
  std::vector<InputWeight> hessian_inverse_;  // H_FF^{-1} embedded with zeros, nu x nu, N
  std::vector<InputMatrix> gain_transposed_;  // K_k' on the free set, nx x nu, N (header: why K')
  std::vector<Mask> factor_mask_;             // N
  int factor_valid_from_ = 0;
  int stage_factorisations_ = 0;  // in this solve (BoxLqStats::factorisations)
  int stage_updates_ = 0;         // in this solve (BoxLqStats::factor_updates)
  // The change of the cost-to-go below the stage factorise() is at, as rank-one terms
  // sum_t sigma_t v_t v_t' (factor_updates; at most NX of them).
  struct RankOneTerm {
    double sigma = 0.0;
    State v = State::Zero();
  };
  std::array<RankOneTerm, static_cast<std::size_t>(NX)> change_terms_{};
  int num_change_terms_ = 0;

  // The interior start's workspace (N each): the barrier's curvature z/s and gradient term,
  // added to the LQ problem only during it (zero otherwise); the bound multipliers, their
  // steps, and the predictor's input step.
  std::vector<Input> barrier_curvature_;
  std::vector<Input> barrier_gradient_;
  std::vector<Input> lower_multiplier_;
  std::vector<Input> upper_multiplier_;
  std::vector<Input> lower_multiplier_step_;
  std::vector<Input> upper_multiplier_step_;
  std::vector<Input> predictor_step_;
};

// The double integrator's instance is compiled once, in src/solver/box_lq.cpp.
extern template class BoxLqSolver<6, 3>;

}  // namespace sidestep
