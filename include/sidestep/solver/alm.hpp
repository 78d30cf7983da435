#pragma once
// The augmented Lagrangian method around PANOC, for an AlmProblem (solver/problem.hpp):
//
//   minimise f(z)  subject to  lo <= z <= hi,  c(z) <= 0.
//
// Outer iteration k, from multipliers y >= 0 and penalty rho:
//   1. z <- PANOC on psi(.; y, rho) over the box, to the inner tolerance eps_k, warm-started
//      from the previous z (eps_0 = initial_inner_tolerance, eps_{k+1} = max(tolerance,
//      inner_tolerance_factor eps_k));
//   2. violation e_k = ||max(c(z), -y/rho)||_inf  (= ||y+ - y||_inf / rho);
//   3. y <- y+ = max(0, y + rho c(z)), so that grad f + sum_i y+_i grad c_i = grad psi and
//      the inner residual is the KKT stationarity residual with the new multipliers;
//   4. stop (Converged) when the inner solve reached `tolerance` and e_k <=
//      constraint_tolerance; otherwise, if e_k > sufficient_decrease e_{k-1}, multiply rho by
//      penalty_factor (capped at max_penalty).
// An inner solve that stops on its budget or clock ends the outer loop without touching y
// (a half-solved inner problem gives poor multipliers, and y is the next call's warm start).
// An inner solve that returns at its start (0 iterations: a warm start already met eps_k)
// only tightens eps: z did not move, so the round says nothing about (y, rho), and
// comparing the next round's violation with its (the previous problem's) would grow rho for
// nothing. Rounds after the first keep PANOC's L-BFGS pairs (PanocWarmStart): psi changed
// only through y and rho.
//
// A problem may precondition the inner solves: if it has `bool variable_scaling(VectorRef s)
// const`, each solve passes the s it writes to PanocSolver::set_scaling (when it returns
// true; s must be finite and > 0, or it is ignored).
//
// y and rho are state: the next solve() starts from them (reset() forgets them). An MPC may
// shift them by a stage through multipliers(). With m == 0 a solve is one PANOC solve.
//
// Header-only: generic over the problem type. Workspaces are sized in the constructor;
// solve() allocates nothing and never throws.

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>
#include <variant>

#include "sidestep/solver/gauss_newton.hpp"
#include "sidestep/solver/panoc.hpp"
#include "sidestep/solver/problem.hpp"
#include "sidestep/solver/status.hpp"

namespace sidestep {

/// The inner solver of the ALM's rounds.
enum class InnerMethod {
  Panoc,        ///< PANOC with L-BFGS over the box (any AlmProblem)
  GaussNewton,  ///< projected Gauss-Newton with a Riccati QP (a GaussNewtonProblem only)
};

struct AlmParams {
  /// Target inner tolerance: the fixed-point residual of psi, i.e. the KKT stationarity
  /// residual with the returned multipliers (> 0).
  double tolerance = 1e-5;
  /// Target constraint violation ||max(c(z), -y/rho)||_inf (> 0), in the units of c.
  double constraint_tolerance = 1e-4;
  /// Budget of inner solves (>= 1).
  int max_outer_iterations = 50;
  /// Budget of PANOC iterations over all inner solves (>= 0).
  int max_inner_iterations = 10000;
  /// Wall-clock budget of the whole solve [s] (> 0; infinity for none); each inner solve
  /// gets what is left.
  double time_limit = std::numeric_limits<double>::infinity();
  /// rho after construction or reset() (> 0).
  double initial_penalty = 10.0;
  /// Factor of a penalty increase (> 1).
  double penalty_factor = 5.0;
  /// Cap of rho (>= initial_penalty).
  double max_penalty = 1e8;
  /// The violation must drop below this fraction of the previous one, or rho grows (in (0, 1)).
  double sufficient_decrease = 0.25;
  /// eps_0, the first inner tolerance (> 0; a value below `tolerance` means `tolerance`).
  double initial_inner_tolerance = 1e-2;
  /// eps_{k+1} = max(tolerance, inner_tolerance_factor eps_k) (in (0, 1]).
  double inner_tolerance_factor = 0.1;
  /// Multipliers are kept in [0, max_multiplier] (> 0), a safeguard against divergence on
  /// infeasible problems (alpaqa's M).
  double max_multiplier = 1e12;
  /// Which solver minimises psi in each round.
  InnerMethod method = InnerMethod::Panoc;
  /// The inner PANOC's parameters (L-BFGS memory, line search, ...). Its tolerance,
  /// max_iterations and time_limit are ignored: the ALM sets them per inner solve.
  PanocParams inner;
  /// The inner Gauss-Newton's parameters (with method == GaussNewton).
  GaussNewtonParams gauss_newton;
};

/// Throws std::invalid_argument naming the first bad field.
inline void validate(const AlmParams& params) {
  auto fail = [](const char* field, const char* rule, double value) {
    throw std::invalid_argument(std::string("AlmParams.") + field + " must be " + rule +
                                " (got " + std::to_string(value) + ")");
  };
  if (!(params.tolerance > 0.0)) fail("tolerance", "> 0", params.tolerance);
  if (!(params.constraint_tolerance > 0.0))
    fail("constraint_tolerance", "> 0", params.constraint_tolerance);
  if (params.max_outer_iterations < 1)
    fail("max_outer_iterations", ">= 1", params.max_outer_iterations);
  if (params.max_inner_iterations < 0)
    fail("max_inner_iterations", ">= 0", params.max_inner_iterations);
  if (!(params.time_limit > 0.0)) fail("time_limit", "> 0", params.time_limit);
  if (!(params.initial_penalty > 0.0) || !std::isfinite(params.initial_penalty))
    fail("initial_penalty", "finite and > 0", params.initial_penalty);
  if (!(params.penalty_factor > 1.0) || !std::isfinite(params.penalty_factor))
    fail("penalty_factor", "finite and > 1", params.penalty_factor);
  if (!(params.max_penalty >= params.initial_penalty) || !std::isfinite(params.max_penalty))
    fail("max_penalty", "finite and >= initial_penalty", params.max_penalty);
  if (!(params.sufficient_decrease > 0.0 && params.sufficient_decrease < 1.0))
    fail("sufficient_decrease", "in (0, 1)", params.sufficient_decrease);
  if (!(params.initial_inner_tolerance > 0.0))
    fail("initial_inner_tolerance", "> 0", params.initial_inner_tolerance);
  if (!(params.inner_tolerance_factor > 0.0 && params.inner_tolerance_factor <= 1.0))
    fail("inner_tolerance_factor", "in (0, 1]", params.inner_tolerance_factor);
  if (!(params.max_multiplier > 0.0)) fail("max_multiplier", "> 0", params.max_multiplier);
  validate(params.gauss_newton);
  PanocParams inner = params.inner;
  // The ALM overrides these three per call; only the others must be valid.
  inner.tolerance = 1.0;
  inner.max_iterations = 0;
  inner.time_limit = 1.0;
  validate(inner);
}

struct AlmStats {
  /// Converged: inner residual <= tolerance and violation <= constraint_tolerance.
  /// MaxIterations: the inner iteration budget used up. MaxRounds: the outer rounds used up
  /// with a constraint still violated beyond its tolerance (or the inner residual above
  /// tolerance). Stalled: the inner solver ended at its rounding floor (Gauss-Newton).
  /// TimeLimit: clock. NotFinite: psi, its
  /// gradient or c became NaN/Inf (z is the inner solver's last finite iterate).
  /// Infeasible: lo > hi somewhere, or z.size() != n.
  SolverStatus status = SolverStatus::MaxIterations;
  int outer_iterations = 0;  ///< inner solves
  int inner_iterations = 0;  ///< PANOC iterations over all inner solves
  /// Fixed-point residual of the last inner solve (KKT stationarity with the multipliers).
  double residual = std::numeric_limits<double>::infinity();
  /// ||max(c(z), -y/rho)||_inf at the returned z, y and rho those the last inner solve used.
  double constraint_violation = std::numeric_limits<double>::infinity();
  double penalty = 0.0;  ///< rho at return (the next solve's)
  double augmented_cost = std::numeric_limits<double>::quiet_NaN();  ///< psi of the last inner solve
  /// f(z) at return, when the problem has a `cost(z)` member; NaN otherwise.
  double cost = std::numeric_limits<double>::quiet_NaN();
  double elapsed = 0.0;  ///< wall time of the solve [s]
  PanocStats last_inner;  ///< the last inner solve's statistics
};

namespace detail {
template <class P, bool = GaussNewtonProblem<P>>
struct GaussNewtonInner {
  using type = std::monostate;  // the problem has no Gauss-Newton model
};
template <class P>
struct GaussNewtonInner<P, true> {
  using type = std::optional<GaussNewtonSolver<P::kNx, P::kNu>>;
};
}  // namespace detail

template <AlmProblem P>
class AlmSolver {
 public:
  using Clock = std::chrono::steady_clock;

  /// Sizes the workspaces for n variables and up to max_constraints constraints (a problem
  /// whose m varies between solves, like the NMPC's, passes its largest m). Throws
  /// std::invalid_argument on bad sizes or params.
  AlmSolver(int num_variables, int max_constraints, const AlmParams& params = {})
      : params_(params) {
    validate(params_);
    if (max_constraints < 0) {
      throw std::invalid_argument("AlmSolver: max_constraints must be >= 0 (got " +
                                  std::to_string(max_constraints) + ")");
    }
    panoc_ = PanocSolver(num_variables, params_.inner);
    multipliers_.setZero(max_constraints);
    scaling_.setOnes(num_variables);
    constraint_values_.setZero(max_constraints);
    num_multipliers_ = max_constraints;
    penalty_ = params_.initial_penalty;
    if (params_.method == InnerMethod::GaussNewton) {
      if constexpr (GaussNewtonProblem<P>) {
        if (num_variables % P::kNu != 0 || num_variables == 0) {
          throw std::invalid_argument("AlmSolver: Gauss-Newton needs n = nu N (got n = " +
                                      std::to_string(num_variables) + ")");
        }
        gauss_newton_.emplace(num_variables / P::kNu, params_.gauss_newton);
      } else {
        throw std::invalid_argument(
            "AlmSolver: method GaussNewton needs a problem with a Gauss-Newton model");
      }
    }
  }

  /// Sized for `problem` (n and its current m).
  explicit AlmSolver(const P& problem, const AlmParams& params = {})
      : AlmSolver(problem.num_variables(), problem.num_constraints(), params) {}

  const AlmParams& params() const { return params_; }
  int num_variables() const { return panoc_.num_variables(); }
  int max_constraints() const { return static_cast<int>(multipliers_.size()); }
  /// The Gauss-Newton inner solver (its counters, e.g. interior_qps()), or nullptr when the
  /// method is PANOC. (A deduced type: P::kNx exists only for such problems.)
  auto gauss_newton() const noexcept
    requires GaussNewtonProblem<P>
  {
    return gauss_newton_ ? &*gauss_newton_ : nullptr;
  }

  /// y = 0 and rho = initial_penalty: the next solve starts cold.
  void reset() {
    multipliers_.setZero();
    penalty_ = params_.initial_penalty;
    if constexpr (GaussNewtonProblem<P>) {
      if (gauss_newton_) gauss_newton_->reset();
    }
  }

  /// The multipliers y (>= 0) of the last solve's constraints (its m entries, in the
  /// problem's order), editable in place, e.g. to shift them by one stage. The next solve
  /// starts from them. If the next problem has a different m, it keeps the first
  /// min(old, new) entries and starts the others at 0.
  VectorRef multipliers() { return multipliers_.head(num_multipliers_); }
  ConstVectorRef multipliers() const { return multipliers_.head(num_multipliers_); }

  /// Replaces the multipliers (size <= max_constraints(); negative entries become 0).
  /// Throws std::invalid_argument on a bad size.
  void set_multipliers(ConstVectorRef multipliers) {
    if (multipliers.size() > multipliers_.size()) {
      throw std::invalid_argument("AlmSolver::set_multipliers: " +
                                  std::to_string(multipliers.size()) +
                                  " multipliers for a capacity of " +
                                  std::to_string(multipliers_.size()));
    }
    num_multipliers_ = static_cast<int>(multipliers.size());
    multipliers_.head(num_multipliers_) = multipliers.cwiseMax(0.0);
  }

  double penalty() const { return penalty_; }
  /// rho for the next solve (finite, > 0), capped at max_penalty. Throws
  /// std::invalid_argument otherwise.
  void set_penalty(double penalty) {
    if (!(penalty > 0.0) || !std::isfinite(penalty)) {
      throw std::invalid_argument("AlmSolver::set_penalty: rho must be finite and > 0 (got " +
                                  std::to_string(penalty) + ")");
    }
    penalty_ = std::min(penalty, params_.max_penalty);
  }

  /// Gives back one penalty increase: rho <- max(initial_penalty, rho / penalty_factor).
  /// An MPC calls it between solves, beside shifting the multipliers (Nmpc).
  void relax_penalty() noexcept {
    penalty_ = std::max(params_.initial_penalty, penalty_ / params_.penalty_factor);
  }

  /// Solves from z (n, in/out); z returns in the box unless the status is NotFinite.
  /// If n or m exceed the setup sizes the workspaces are resized first (that solve
  /// allocates).
  AlmStats solve(const P& problem, VectorRef z) { return solve(problem, z, params_.time_limit); }

  /// The same within min(time_limit, params().time_limit) seconds of wall clock: a caller
  /// that has spent part of its period already (a controller step after a guidance plan)
  /// passes what is left. A time_limit <= 0 ends the solve before its first round
  /// (TimeLimit, z only projected onto the box); NaN means params().time_limit.
  AlmStats solve(const P& problem, VectorRef z, double time_limit);

 private:
  /// psi(.; y, rho) as a PanocObjective.
  struct AugmentedObjective {
    const P& problem;
    ConstVectorRef y;
    double rho;
    double cost(ConstVectorRef z) const { return problem.augmented_cost(z, y, rho); }
    double cost_gradient(ConstVectorRef z, VectorRef grad) const {
      return problem.augmented_cost_gradient(z, y, rho, grad);
    }
  };

  AlmParams params_;
  PanocSolver panoc_;
  typename detail::GaussNewtonInner<P>::type gauss_newton_;  // engaged with method GaussNewton
  Eigen::VectorXd multipliers_;        // max_constraints: y (the first num_multipliers_ used)
  Eigen::VectorXd constraint_values_;  // max_constraints: c(z)
  Eigen::VectorXd scaling_;            // n: the problem's variable scaling, if it has one
  int num_multipliers_ = 0;            // m of the last solve (or set_multipliers)
  double penalty_ = 1.0;               // rho
};

template <AlmProblem P>
AlmStats AlmSolver<P>::solve(const P& problem, VectorRef z, double time_limit) {
  const Clock::time_point start = Clock::now();
  const double clock_limit =
      std::isnan(time_limit) ? params_.time_limit : std::min(time_limit, params_.time_limit);
  auto elapsed = [&start] { return std::chrono::duration<double>(Clock::now() - start).count(); };
  AlmStats stats;
  auto finish = [&](SolverStatus status) {
    stats.status = status;
    stats.penalty = penalty_;
    if constexpr (requires { problem.cost(ConstVectorRef(z)); }) {
      if (status != SolverStatus::Infeasible) stats.cost = problem.cost(z);
    }
    stats.elapsed = elapsed();
    return stats;
  };

  const int n = problem.num_variables();
  const int m = problem.num_constraints();
  if (z.size() != n) return finish(SolverStatus::Infeasible);
  if (n != panoc_.num_variables()) panoc_.resize(n);
  if (m > multipliers_.size()) {
    multipliers_.conservativeResize(m);
    constraint_values_.resize(m);
  }
  if (m > num_multipliers_) multipliers_.segment(num_multipliers_, m - num_multipliers_).setZero();
  num_multipliers_ = m;

  if constexpr (requires(const P& q, VectorRef out) {
                  { q.variable_scaling(out) } -> std::convertible_to<bool>;
                }) {
    // The problem's preconditioner for PANOC (a bad one is ignored: solve() never throws).
    if (scaling_.size() != n) scaling_.resize(n);
    if (problem.variable_scaling(scaling_) && scaling_.allFinite() &&
        (scaling_.array() > 0.0).all()) {
      panoc_.set_scaling(scaling_);
    } else {
      panoc_.clear_scaling();
    }
  }
  const ConstVectorRef lower = problem.lower_bounds();
  const ConstVectorRef upper = problem.upper_bounds();
  auto y = multipliers_.head(m);
  auto c = constraint_values_.head(m);

  double inner_tolerance =
      m == 0 ? params_.tolerance : std::max(params_.tolerance, params_.initial_inner_tolerance);
  double previous_violation = std::numeric_limits<double>::infinity();

  for (int outer = 0; outer < params_.max_outer_iterations; ++outer) {
    const double remaining_time = clock_limit - elapsed();
    const int remaining_iterations = params_.max_inner_iterations - stats.inner_iterations;
    if (remaining_time <= 0.0) {
      if (outer == 0) z = z.cwiseMax(lower).cwiseMin(upper);  // no round ran: still in the box
      return finish(SolverStatus::TimeLimit);
    }
    if (remaining_iterations <= 0 && outer > 0) return finish(SolverStatus::MaxIterations);

    const AugmentedObjective objective{problem, y, penalty_};
    // Later rounds keep the L-BFGS pairs: psi changed only through y and rho.
    PanocWarmStart warm;
    warm.keep_lbfgs = outer > 0;
    const PanocLimits limits{inner_tolerance, std::max(remaining_iterations, 0), remaining_time};
    PanocStats inner;
    bool solved = false;
    if constexpr (GaussNewtonProblem<P>) {
      if (gauss_newton_ && gauss_newton_->num_variables() == n) {
        inner = gauss_newton_->solve(problem, y, penalty_, z, limits);
        solved = true;
      }
    }
    if (!solved) inner = panoc_.solve(objective, lower, upper, z, limits, warm);
    ++stats.outer_iterations;
    stats.inner_iterations += inner.iterations;
    stats.residual = inner.residual;
    stats.augmented_cost = inner.cost;
    stats.last_inner = inner;
    if (inner.status == SolverStatus::NotFinite || inner.status == SolverStatus::Infeasible) {
      return finish(inner.status);
    }

    problem.constraints(z, c);
    if (!c.allFinite()) return finish(SolverStatus::NotFinite);
    stats.constraint_violation =
        m == 0 ? 0.0 : c.cwiseMax(-y / penalty_).template lpNorm<Eigen::Infinity>();
    if (inner.status != SolverStatus::Converged) return finish(inner.status);

    if (inner.iterations == 0 && inner_tolerance > params_.tolerance) {
      // The start already met eps_k (a warm start): z did not move, so this round says
      // nothing about (y, rho). Tighten eps and solve again, leaving y and the violation
      // the penalty rule compares with untouched.
      inner_tolerance =
          std::max(params_.tolerance, params_.inner_tolerance_factor * inner_tolerance);
      continue;
    }

    y = (y + penalty_ * c).cwiseMax(0.0).cwiseMin(params_.max_multiplier);
    if (inner.residual <= params_.tolerance &&
        stats.constraint_violation <= params_.constraint_tolerance) {
      return finish(SolverStatus::Converged);
    }
    if (stats.constraint_violation > params_.sufficient_decrease * previous_violation) {
      penalty_ = std::min(penalty_ * params_.penalty_factor, params_.max_penalty);
    }
    previous_violation = stats.constraint_violation;
    inner_tolerance = std::max(params_.tolerance, params_.inner_tolerance_factor * inner_tolerance);
  }
  return finish(SolverStatus::MaxRounds);
}

}  // namespace sidestep
