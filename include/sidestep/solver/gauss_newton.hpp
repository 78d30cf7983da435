#pragma once
// Projected (Gauss-)Newton for box-constrained optimal control problems in single shooting,
// the NMPC's default inner solver beside PANOC (the ALM calls either):
//
//   minimise psi(u)  subject to  u_min <= u_k <= u_max,   u = [u_0; ...; u_{N-1}],
//
// where psi is a sum of stage terms of the states x_{k+1} = f_d(x_k, u_k) (x_0 given) and
// of the inputs. At an iterate u-bar the problem supplies psi, grad psi and a quadratic
// model of psi in stage form: the dynamics linearised along the rollout (A_k, B_k), the
// stage gradients and stage Hessians (Q_k, S_k, R_k). With Gauss-Newton Hessians (J'J of
// the residuals) the model is convex; with the curvature of the dynamics added (the NMPC
// does for its thrust-attitude Euler model) it is Newton's model and may be indefinite. In
// the deviations X_k = x_k - x-bar_k it is a box-input LQ problem,
//
//   X_{k+1} = A_k X_k + B_k u_k - B_k u-bar_k,   X_0 = 0,
//   m(u) = sum_k [ 1/2 X_k'Q_k X_k + u_k'S_k X_k + 1/2 u_k'R_k u_k + q_k'X_k + r_k'u_k ]
//          + terminal,
//
// whose minimiser over the box BoxLqSolver finds exactly (an active-set method with
// Riccati steps, O(N) per step; a Riccati factorisation fails when the model is not convex
// on a face, which is how non-convexity is detected). The step d = u* - u-bar is a descent
// direction for psi, and every iterate stays in the box (the box is convex and u* is in it).
//
// Why: the NMPC's tracking cost is a sum of squares of residuals that are smooth in the
// inputs, so Newton converges in a few iterations where a first-order method (PANOC with
// L-BFGS) needs hundreds on this badly conditioned problem (the inputs reach the positions
// through two integrations): on the seed's replay at N = 20, PANOC left 140 of 500 steps at
// its 500-iteration budget, this solver none (bench/bench_nmpc.cpp). Plain Gauss-Newton was
// tried first and converged linearly and slowly from the seed's tilted start (the dropped
// curvature T d^2(attitude) lambda dominates where the position error is large). It is the
// structure acados exploits (SQP with a Riccati QP, Verschueren et al. 2021); here the
// obstacle constraints stay in the ALM, so the QP has only the input box.
//
// A Levenberg-Marquardt term lm/2 ||u - u-bar||^2 is added to the model (its gradient at
// u-bar is zero, so the model's gradient stays exact). With a zero input weight many
// directions barely enter the cost and the undamped step overshoots far along them; lm is
// adapted by the ratio of the actual to the predicted decrease (Nielsen 1999): a step is
// taken when psi decreased by at least `acceptance` of the prediction, lm shrinks when the
// prediction was good and grows (and the QP is solved again) when the step is rejected.
// lm is kept from one solve to the next (the MPC's problems are alike), and a solve starts
// no lower than 0.3 times the lm at which the previous solve's first Newton QP was convex;
// reset() forgets both. Every QP solve counts as an iteration of the budget.
//
// When Newton's damped model is not convex, the same iterate is tried once with the
// Gauss-Newton model (convex) at the same lm; only if that step is rejected too does lm
// grow, by 10 at once, on Newton's model again. The same holds when the QP of Newton's
// model converged (convex on every face it visited) but its step does not descend, which an
// indefinite model allows along a step that crosses faces (seen on the seed's static replay:
// the solver had stopped there, taking it for the rounding floor); that
// retry never takes the interior start below. (Either model switch rewrites the model at z
// from the problem's stored linearisation, which the trials' cost evaluations leave alone:
// the GaussNewtonProblem contract.) Why: the exact model is indefinite at many
// a step's first iterates (a costate still large along the shifted plan), and the lm that
// makes it convex (1..15 on the seed's replay) then has to fall by Nielsen's at most 3x per
// step to the ~1e-6 that the nearly flat late-stage attitude directions need, which is
// where the iterations went (about N/1.6 of them, so a solve grew as N^2). A Gauss-Newton
// step at the small lm is usually accepted, and Newton's model takes over once the costates
// are small. On the seed's static replay (bench/bench_nmpc.cpp, BM_Replay with 1 sphere)
// the mean number of QPs per step fell from 6.6 / 12.5 / 24.6 to 3.0 / 6.2 / 8.0 at
// N = 10 / 20 / 40, and the median step time at N = 20 from 0.40 to 0.28 ms.
//
// At long horizons (GaussNewtonParams::interior_start_horizon, N >= 24 by default) the
// Gauss-Newton QP that follows a non-convex first Newton QP, the one that moves furthest from
// the warm start (the shifted plan, against a new state), starts with interior-point
// iterations (BoxLqStart::Interior, about 10 full Riccati sweeps) that find most of its active
// set; the active-set method then finishes at the same exact minimiser, so the iterates do not
// change (to the QP's tolerance, when the QP converges within max_qp_iterations). With the
// seed's zero input weight the plan after arrival is bang-bang, and a long horizon's QP then
// has many bounds to change, each a re-factorisation from the changed stage back to stage 0;
// a short horizon's has few, and the interior iterations cost more than they save.
// Measured (build/bench/bench_nmpc --benchmark_filter=BM_InteriorStart, one run on this
// 2-core VM, 2026-12-14 18:40 UTC; median wall time per step over 3 replays of the 500
// recorded states, never / always the interior start, in ms):
//
//   N                    20           26           30           34           40
//   static-obstacle   0.194/0.199  0.321/0.275  0.376/0.329  0.459/0.385  0.539/0.461
//   dynamic-obstacle  0.230/0.212  0.395/0.339  0.519/0.371  0.624/0.440  0.847/0.611
//
// The static p99 fell at every N (N = 20: 0.64 / 0.47 ms, N = 40: 2.07 / 1.25 ms), the
// dynamic one moved by at most 6 %. With the start on at every N (an earlier run of all of
// bench_nmpc with the default flipped, the same day) the static medians rose by 60 % at
// N = 10 (0.037 / 0.059 ms) and 33 % at N = 14 (0.083 / 0.11 ms), 16 spheres at N = 10 2.5x
// (0.027 / 0.067 ms), and at N = 20 the static median by 20 % (3 % in the run above, where
// the dynamic one fell by 8 %). Hence the threshold of 24: between N = 20, where it did not
// pay in every run, and N = 26, the shortest horizon measured where it did. (The table's run
// is wall time and includes the interior phase's one-off nextafter, ddc7a4c; the README's
// 18:05 UTC figures precede that commit.) Those figures were taken with exact QPs. With the
// QPs stopping at the solve's tolerance (below), which cuts the same late active-set work,
// the start pays less: the same sweep (2026-12-25, 1b99605, two runs, never / always, ms)
// gave
//
//   N                    20           26           30           34           40
//   static-obstacle   0.157/0.175  0.177/0.248  0.246/0.311  0.267/0.341  0.339/0.407
//   dynamic-obstacle  0.142/0.187  0.241/0.270  0.331/0.317  0.391/0.378  0.493/0.461
//
// with the static p99 still lower with the start (N = 40: 1.10 / 0.90 ms), and the 16-sphere
// field at N = 40 0.40 ms without it against 0.44 ms with it (bench_nmpc's `16 spheres N=40
// no interior start` row). The threshold is kept until it is measured again over more cases:
// the medians now favour never on the static cases and the start on the dynamic ones.
//
// Inexact QPs (GaussNewtonParams::qp_tolerance_fraction, 1 by default): each QP stops once
// its own KKT residual (the damped model's projected gradient) is within the solve's
// tolerance, instead of at the exact minimiser (BoxLqParams' 1e-10). The solve's stopping
// test, on psi's projected gradient, is unchanged, so the plan meets the same tolerance; a
// step that leaves psi's residual above it is followed by another Newton step, whose QP then
// starts from a residual near the tolerance. Why: with the seed's zero input weight a hover
// step's first QP makes its decrease in a few projected steps and then spends most of its
// active-set iterations (33 of 41 on one step traced with a scratch copy of this solver)
// releasing and re-holding bounds of nearly degenerate late roll inputs one or two at a time,
// each changing the model's value by 1e-5..1e-10, while it drives the QP's residual from
// ~1e-5 to below 1e-6: precision the solve's 1e-5 does not ask for. Measured with
// build/bench/bench_nmpc --benchmark_filter='^replay/(static-obstacle N=20 1 sphere/|static-
// obstacle N=20 1 sphere exact|dynamic-obstacle)' (the same recorded states with exact and
// inexact QPs, 2026-12-25, one run), exact -> inexact: static-obstacle N = 20 median step
// 147 -> 115 us (after arrival 183 -> 135, before 64 -> 59), p99 488 -> 364 us, 5.60 -> 5.24
// QPs per step; dynamic-obstacle N = 20 173 -> 148 us, 18.9 -> 18.2 QPs, every step
// converged in both; N = 40 502 -> 480 us, 5 -> 7 of 500 steps at the iteration budget
// (those where the sphere sweeps over the hovering drone). Tried as well with the scratch
// copy, on the static N = 20 replay, and slower: a forcing term relative to the current
// residual (eta ||r||, inexact Newton in the style of Dembo, Eisenstat and Steihaug), since a
// first QP cut short left its active-set work to the later ones (after arrival 5.9 -> 10.9
// QPs per step at eta = 0.01, the median step there up 20 %), and a larger minimum damping,
// which shortens the first QP but slows the Newton steps after it (1e-4: the after-arrival
// median up 24 %).
//
// Stopping: ||u - P(u - grad psi)||_inf <= tolerance (the projected-gradient residual, the
// KKT stationarity residual of the box-constrained problem), the iteration budget
// (MaxIterations), the clock (TimeLimit), or a step whose slope g'd is within the rounding
// error of psi while the residual is above tolerance (Stalled: no descent is left in
// floating point, and more iterations would not change z). Statistics are returned in a
// PanocStats (iterations, residual, cost, elapsed, cost_evaluations, gradient_evaluations),
// so that the ALM treats both inner solvers alike.
//
// Header-only. Workspaces are sized in the constructor; solve() allocates nothing and
// never throws.

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <concepts>
#include <limits>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "sidestep/solver/box_lq.hpp"
#include "sidestep/solver/panoc.hpp"
#include "sidestep/solver/problem.hpp"
#include "sidestep/solver/status.hpp"

namespace sidestep {

struct GaussNewtonParams {
  /// Levenberg-Marquardt weight lm on ||u - u-bar||^2 / 2 at the first solve (and after
  /// reset()), in the units of the input Hessian; later solves start from the last one.
  double initial_damping = 1e-3;
  double min_damping = 1e-8;  ///< lower bound of lm (> 0)
  double max_damping = 1e8;   ///< upper bound of lm (>= min_damping)
  /// A step is taken when the actual decrease of psi is at least this fraction of the
  /// damped model's predicted decrease (in (0, 1)); otherwise lm grows and the QP is solved
  /// again.
  double acceptance = 1e-3;
  /// Active-set steps per QP (>= 1).
  int max_qp_iterations = 50;
  /// From this horizon on (>= 1; 1: always, INT_MAX: never), the Gauss-Newton QP that
  /// follows a non-convex first Newton QP of a solve starts with interior-point iterations
  /// (BoxLqStart::Interior). It pays at long horizons and costs at short ones (the header
  /// has the measurements).
  int interior_start_horizon = 24;
  /// BoxLqParams::release_fraction of the QPs, in [0, 1): at a face minimiser only the
  /// held components wrong-signed by at least this fraction of the most wrong-signed one are
  /// released (solver/box_lq.hpp has the measurements).
  double qp_release_fraction = 0.7;
  /// BoxLqParams::factor_updates of the QPs: a bound change updates the Riccati factors of
  /// the stages below it instead of re-factorising them (solver/box_lq.hpp, factorise()).
  bool qp_factor_updates = true;
  /// Each QP stops at a KKT residual of this fraction of the solve's tolerance (in [0, 1];
  /// never below BoxLqParams' 1e-10): an inexact Newton step, where the solve's own
  /// stopping test, on psi's projected gradient, is unchanged (the header has why and the
  /// measurements).
  double qp_tolerance_fraction = 1.0;
};

/// Throws std::invalid_argument naming the first bad field.
inline void validate(const GaussNewtonParams& params) {
  auto fail = [](const char* field, const char* rule, double value) {
    throw std::invalid_argument(std::string("GaussNewtonParams.") + field + " must be " + rule +
                                " (got " + std::to_string(value) + ")");
  };
  if (!(params.min_damping > 0.0) || !std::isfinite(params.min_damping))
    fail("min_damping", "finite and > 0", params.min_damping);
  if (!(params.max_damping >= params.min_damping) || !std::isfinite(params.max_damping))
    fail("max_damping", "finite and >= min_damping", params.max_damping);
  if (!(params.initial_damping >= params.min_damping && params.initial_damping <= params.max_damping))
    fail("initial_damping", "in [min_damping, max_damping]", params.initial_damping);
  if (!(params.acceptance > 0.0 && params.acceptance < 1.0))
    fail("acceptance", "in (0, 1)", params.acceptance);
  if (params.max_qp_iterations < 1) fail("max_qp_iterations", ">= 1", params.max_qp_iterations);
  if (params.interior_start_horizon < 1)
    fail("interior_start_horizon", ">= 1", params.interior_start_horizon);
  if (!(params.qp_release_fraction >= 0.0 && params.qp_release_fraction < 1.0))
    fail("qp_release_fraction", "in [0, 1)", params.qp_release_fraction);
  if (!(params.qp_tolerance_fraction >= 0.0 && params.qp_tolerance_fraction <= 1.0))
    fail("qp_tolerance_fraction", "in [0, 1]", params.qp_tolerance_fraction);
}

/// A problem Gauss-Newton can solve: an AlmProblem over stacked inputs (n = kNu N) that
/// also writes its quadratic model at z into a BoxLqSolver (set_stage for every stage,
/// set_terminal), returning psi and writing grad psi. The model is Newton's or
/// Gauss-Newton's as asked (a problem whose Newton model is its Gauss-Newton model may
/// ignore the argument); the Gauss-Newton one must be convex. rewrite_model writes the
/// last such model again with the other curvature, at the same point, reusing its rollout:
/// augmented_cost calls at other points (the solver's trials) may come in between.
template <class P>
concept GaussNewtonProblem =
    AlmProblem<P> && requires(const P& p, ConstVectorRef z, ConstVectorRef y, double rho,
                              VectorRef grad, BoxLqSolver<P::kNx, P::kNu>& model,
                              ModelCurvature curvature) {
      { p.gauss_newton_model(z, y, rho, grad, model, curvature) } -> std::convertible_to<double>;
      p.rewrite_model(z, y, rho, model, curvature);
      { p.horizon() } -> std::convertible_to<int>;
    };

template <int NX, int NU>
class GaussNewtonSolver {
 public:
  using Clock = std::chrono::steady_clock;
  using Qp = BoxLqSolver<NX, NU>;
  using State = typename Qp::State;
  using Input = typename Qp::Input;
  using InputWeight = typename Qp::InputWeight;

  /// Sizes every workspace for N stages. Throws std::invalid_argument on horizon < 1 or
  /// bad params.
  GaussNewtonSolver(int horizon, const GaussNewtonParams& params = {})
      : params_((validate(params), params)), qp_(qp_problem(horizon), qp_params(params)) {
    const int n = NU * horizon;
    gradient_.setZero(n);
    trial_.setZero(n);
    warm_.resize(static_cast<std::size_t>(horizon));
    steps_.resize(static_cast<std::size_t>(horizon));
    damping_ = params_.initial_damping;
  }

  int horizon() const { return qp_.horizon(); }
  int num_variables() const { return NU * qp_.horizon(); }
  const GaussNewtonParams& params() const { return params_; }

  /// Minimises psi(.; y, rho) of `problem` from z (n, in/out) over the problem's box, which
  /// must repeat one input box per stage (else Infeasible). z returns in the box, psi(z) no
  /// larger than at the start, unless the status is NotFinite or Infeasible.
  template <GaussNewtonProblem P>
  PanocStats solve(const P& problem, ConstVectorRef y, double rho, VectorRef z,
                   const PanocLimits& limits) noexcept {
    const Clock::time_point start = Clock::now();
    auto elapsed = [&start] { return std::chrono::duration<double>(Clock::now() - start).count(); };
    PanocStats stats;
    auto finish = [&](SolverStatus status) {
      stats.status = status;
      stats.elapsed = elapsed();
      return stats;
    };
    const int n = num_variables();
    const ConstVectorRef lower = problem.lower_bounds();
    const ConstVectorRef upper = problem.upper_bounds();
    if (z.size() != n || problem.num_variables() != n || !set_box(lower, upper)) {
      return finish(SolverStatus::Infeasible);
    }
    if (!limits_defined(limits)) return finish(SolverStatus::NotFinite);  // see PanocLimits
    z = z.cwiseMax(lower).cwiseMin(upper);
    qp_.set_tolerance(std::max(kExactQpTolerance, params_.qp_tolerance_fraction * limits.tolerance));

    double psi = problem.gauss_newton_model(z, y, rho, gradient_, qp_, ModelCurvature::Newton);
    ++stats.gradient_evaluations;
    const State x0 = State::Zero();
    double growth = 2.0;  // Nielsen's nu: the factor of the next damping increase
    // Start no lower than just below where the previous solve's first convex QP was: the
    // MPC's problems are alike, and each non-convex QP is a wasted factorisation.
    damping_ = std::max(damping_, start_damping_);
    bool convex_seen = false;
    // The model in qp_ is Gauss-Newton's (tried after Newton's was not convex at this
    // iterate); tried_gauss_newton: it was tried at this iterate already.
    bool gauss_newton = false;
    bool tried_gauss_newton = false;
    // After a Newton QP that gave no usable step (its model not convex, or no descent):
    // Gauss-Newton's model at the same iterate and lm when not tried here yet (returns
    // true), else more damping.
    auto retry = [&] {
      ++stats.line_search_backtracks;
      if (!tried_gauss_newton) {
        gauss_newton = tried_gauss_newton = true;
        problem.rewrite_model(z, y, rho, qp_, ModelCurvature::GaussNewton);
        return true;
      }
      grow_damping_after_failed_newton();
      return false;
    };
    BoxLqStart qp_start = BoxLqStart::WarmStart;  // the next QP's
    for (;;) {
      stats.cost = psi;
      if (!std::isfinite(psi) || !gradient_.allFinite()) return finish(SolverStatus::NotFinite);
      stats.residual = (z - (z - gradient_).cwiseMax(lower).cwiseMin(upper))
                           .template lpNorm<Eigen::Infinity>();
      if (stats.residual <= limits.tolerance) return finish(SolverStatus::Converged);
      if (stats.iterations >= limits.max_iterations) return finish(SolverStatus::MaxIterations);
      if (elapsed() >= limits.time_limit) return finish(SolverStatus::TimeLimit);

      // The damped model: + lm/2 ||u - u-bar||^2, so that grad m(u-bar) = grad psi.
      const std::span<const Input> start_inputs = as_inputs(z);
      qp_.set_proximal(damping_, start_inputs);
      qp_.warm_start(start_inputs);
      if (qp_start == BoxLqStart::Interior) ++interior_qps_;
      const BoxLqStats qp_stats = qp_.solve(x0, qp_start);
      qp_start = BoxLqStart::WarmStart;
      ++stats.iterations;
      if (qp_stats.status != SolverStatus::NotFinite && !convex_seen && !gauss_newton) {
        convex_seen = true;
        start_damping_ = std::max(params_.min_damping, kStartFraction * damping_);
      }
      if (qp_stats.status == SolverStatus::Infeasible) return finish(SolverStatus::Infeasible);
      if (qp_stats.status == SolverStatus::NotFinite) {
        // The damped model is not convex on a face the QP visited (an indefinite curvature
        // of the dynamics), or its data are not finite: more damping, as for a rejection.
        if (!std::isfinite(psi) || damping_ >= params_.max_damping) {
          return finish(SolverStatus::NotFinite);
        }
        if (retry() && stats.iterations == 1 && horizon() >= params_.interior_start_horizon) {
          qp_start = BoxLqStart::Interior;
        }
        continue;
      }
      // Predicted decrease of the damped model, m(u-bar) - m(u*) = -(g'd + 1/2 d'Hd), from
      // the steps themselves (a difference of model values would cancel near the solution):
      // the QP's decrease, summed over its steps (BoxLqStats::decrease), or, after an
      // interior start, from d'Hd (one more simulation of the step).
      double slope = 0.0;  // g'd
      for (int k = 0; k < horizon(); ++k) {
        const auto stage = static_cast<std::size_t>(k);
        steps_[stage] = qp_.inputs()[stage] - z.template segment<NU>(NU * k);
        slope += gradient_.template segment<NU>(NU * k).dot(steps_[stage]);
        trial_.template segment<NU>(NU * k) = qp_.inputs()[stage];  // z + d, in the box
      }
      const double predicted = std::isfinite(qp_stats.decrease)
                                   ? qp_stats.decrease
                                   : -(slope + 0.5 * qp_.curvature(steps_));
      // The rounding error of psi (see the ratio test below).
      const double rounding = 1e3 * std::numeric_limits<double>::epsilon() * std::abs(psi);
      if (!(slope < 0.0) || !(predicted > 0.0)) {
        // Newton's model can be convex on every face the QP visited and not along the step
        // (negative curvature across faces), and then the step need not descend. Unless g'd
        // is within psi's rounding error (the floor below), that is handled as a non-convex
        // QP: Gauss-Newton's model (convex) at the same lm, then more damping on Newton's.
        const bool at_floor = !(std::abs(slope) > rounding) || !std::isfinite(predicted);
        if (!gauss_newton && !at_floor && damping_ < params_.max_damping) {
          retry();
          continue;
        }
        // No descent left in floating point: the residual's rounding floor.
        return finish(SolverStatus::Stalled);
      }
      const double psi_trial = problem.augmented_cost(trial_, y, rho);
      ++stats.cost_evaluations;
      // Near the solution the predicted decrease falls below the rounding error of psi, and
      // psi - psi_trial is noise: such a step is taken when it does not increase psi by more
      // than that error (Newton's step is then accurate; the residual keeps falling).
      double ratio = (psi - psi_trial) / predicted;
      if (predicted <= rounding && psi_trial <= psi + rounding) ratio = 1.0;
      if (!(std::isfinite(psi_trial) && ratio > params_.acceptance)) {
        ++stats.line_search_backtracks;
        if (gauss_newton) {
          // Gauss-Newton's step failed as well: back to Newton's model, damped as it would
          // have been had Gauss-Newton's not been tried.
          gauss_newton = false;
          problem.rewrite_model(z, y, rho, qp_, ModelCurvature::Newton);
          grow_damping_after_failed_newton();
          continue;
        }
        // Rejected: more damping (a shorter, more gradient-like step), the same model.
        damping_ = std::min(damping_ * growth, params_.max_damping);
        growth *= 2.0;
        continue;
      }
      // Accepted (Nielsen 1999): less damping the better the model predicted the decrease.
      const double shrink = 1.0 - std::pow(2.0 * std::min(ratio, 1.0) - 1.0, 3);
      damping_ = std::max(damping_ * std::max(1.0 / 3.0, shrink), params_.min_damping);
      growth = 2.0;
      z = trial_;
      gauss_newton = tried_gauss_newton = false;
      psi = problem.gauss_newton_model(z, y, rho, gradient_, qp_, ModelCurvature::Newton);
      ++stats.gradient_evaluations;
    }
  }

  /// Forgets the damping learnt over the previous solves (back to initial_damping).
  void reset() noexcept {
    damping_ = params_.initial_damping;
    start_damping_ = 0.0;
  }
  double damping() const { return damping_; }
  /// QPs started with BoxLqStart::Interior since construction (interior_start_horizon).
  int interior_qps() const noexcept { return interior_qps_; }

  /// The gradient at the returned z (valid after a solve that did not end Infeasible).
  const Eigen::VectorXd& gradient() const { return gradient_; }

 private:
  /// lm's factor after a QP whose model was not convex (a few such retries per solve
  /// instead of many halvings: measured on the seed's replay, 16 iterations per step on
  /// average against 25 with a factor 2).
  static constexpr double kNotConvexGrowth = 10.0;
  /// The next solve starts at this fraction of the lm of this solve's first convex QP
  /// (measured on the seed's replay: 12.7 iterations per step on average, against 16.2
  /// starting from the lm the previous solve ended with; 0.1 gave 12.9, 1 gave 18.2).
  static constexpr double kStartFraction = 0.3;
  /// The QPs' tolerance floor: BoxLqParams' default, an exact solve.
  static constexpr double kExactQpTolerance = BoxLqParams{}.tolerance;

  /// lm *= kNotConvexGrowth (capped): Newton's model gave no usable step at this iterate
  /// and Gauss-Newton's was tried there already.
  void grow_damping_after_failed_newton() noexcept {
    damping_ = std::min(damping_ * kNotConvexGrowth, params_.max_damping);
  }

  static typename Qp::Problem qp_problem(int horizon) {
    if (horizon < 1) throw std::invalid_argument("GaussNewtonSolver: horizon must be >= 1");
    typename Qp::Problem p;
    p.horizon = horizon;
    p.q = Qp::StateMatrix::Zero();
    p.q_terminal = Qp::StateMatrix::Zero();
    p.r = InputWeight::Identity();
    return p;
  }

  static BoxLqParams qp_params(const GaussNewtonParams& params) {
    BoxLqParams p;
    p.max_iterations = params.max_qp_iterations;
    p.release_fraction = params.qp_release_fraction;
    p.factor_updates = params.qp_factor_updates;
    return p;
  }

  /// The QP's box from the problem's stacked bounds, which must repeat per stage.
  bool set_box(ConstVectorRef lower, ConstVectorRef upper) noexcept {
    if (lower.size() != num_variables() || upper.size() != num_variables()) return false;
    const Input lo = lower.template head<NU>();
    const Input hi = upper.template head<NU>();
    for (int k = 1; k < horizon(); ++k) {
      if (lower.template segment<NU>(NU * k) != lo || upper.template segment<NU>(NU * k) != hi) {
        return false;
      }
    }
    // No point of the box: crossed or NaN bounds, a lower bound of +inf or an upper one of -inf.
    constexpr double kInf = std::numeric_limits<double>::infinity();
    if (!(lo.array() <= hi.array()).all() || (lo.array() == kInf).any() || (hi.array() == -kInf).any())
      return false;
    qp_.set_input_bounds(lo, hi);
    return true;
  }

  /// The QP warm start: u-bar itself (feasible), one stage per entry.
  std::span<const Input> as_inputs(ConstVectorRef z) noexcept {
    for (int k = 0; k < horizon(); ++k) {
      warm_[static_cast<std::size_t>(k)] = z.template segment<NU>(NU * k);
    }
    return warm_;
  }


  GaussNewtonParams params_;
  Qp qp_;
  Eigen::VectorXd gradient_;   // n: grad psi at z
  Eigen::VectorXd trial_;      // n: z + d = u*
  double damping_ = 0.0;       // lm, kept between solves (reset() forgets it)
  double start_damping_ = 0.0;  // the next solve starts at lm >= this
  int interior_qps_ = 0;        // see interior_qps()
  std::vector<Input> warm_;     // N: z as stages, the QP's warm start
  std::vector<Input> steps_;    // N: d as stages
};

}  // namespace sidestep
