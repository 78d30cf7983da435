#pragma once
// PANOC (Stella, Themelis, Sopasakis, Patrinos, "A simple and efficient algorithm for
// nonlinear model predictive control", CDC 2017) for
//
//   minimise phi(z)  subject to  lo <= z <= hi      (z in R^n, phi smooth)
//
// Each iterate z carries its forward-backward (projected gradient) point and residual
//   zbar = P(z - gamma grad phi(z)),   r = z - zbar        (P: projection onto the box)
// and the forward-backward envelope (FBE), the merit function of the line search:
//   FBE(z) = phi(z) - grad phi(z)' r + ||r||^2 / (2 gamma).
// An iteration
//   1. checks the quadratic upper bound phi(zbar) <= phi(z) - grad' r + L/2 ||r||^2 and,
//      while it fails, doubles L and halves gamma = 0.95 / L (L starts from a finite
//      difference of the gradient at the initial point);
//   2. stops when ||r||_inf / gamma <= tolerance (OpEn's criterion) and z is in the box;
//   3. takes a quasi-Newton direction d (below);
//   4. tries z+ = z - (1 - tau) r + tau d for tau = 1, 1/2, ... until
//      FBE(z+) <= FBE(z) - sigma ||r||^2, sigma = (1 - gamma L) / (4 gamma); after
//      max_line_search trials it takes tau = 0, the plain forward-backward step z+ = zbar,
//      which always decreases the FBE by the upper bound of step 1.
// An iteration costs one gradient per trial plus one cost (phi(zbar+)); the accepted
// trial's gradient is the next iterate's.
//
// The direction (PanocParams::structured, default on):
// - structured (alpaqa's structured PANOC, Pas et al. 2022): J, the free variables, are
//   those whose forward step z - gamma grad stays strictly inside the box. On the others d
//   is the projected step -r; on J it is the L-BFGS step -H_J grad_J, H_J from pairs
//   s = z+ - z, y = grad(z+) - grad(z) cut to J (Lbfgs::apply_masked). Gradient pairs stay
//   valid when gamma changes, so an L doubling keeps them. With saturated inputs (a
//   bang-bang MPC plan) this is what makes the quasi-Newton step useful: the plain one
//   below spends its curvature pairs on the kinks of P.
// - plain (the CDC 2017 paper): d = -H r with pairs s = z+ - z, y = r(z+) - r(z), reset
//   when gamma changes.
// Either way the trial points are kept in the box: d is replaced by P(z + d) - z, so that
//   z+ is a convex combination of zbar and P(z + d). An iterate outside the box is never
//   better (its FBE pays ||r||^2 / (2 gamma) for the distance) and a long quasi-Newton step
//   out of it, common on flat problems, otherwise costs a cascade of halvings and L
//   doublings. Near a solution whose active set is identified P(z + d) = z + d, so the
//   local behaviour is the unprojected one.
//
// Variable scaling (set_scaling): with a diagonal s > 0 the solver works on w = z ./ s,
// i.e. phi_w(w) = phi(s .* w) over the box lo ./ s <= w <= hi ./ s: a diagonal
// preconditioner (the forward step of z becomes z - gamma s.^2 .* grad). The stopping
// criterion stays that of z: per component |z_i - zbar_i| / (gamma s_i^2), the residual of
// z with the component's own step gamma s_i^2, which bounds the residual of z with the
// single step gamma max_i s_i^2 reported in PanocStats::step_size (||x - P(x - t g)|| / t
// does not increase with t). A free component contributes |d phi / d z_i| either way.
//
// A solve may keep the previous solve's L-BFGS pairs (PanocWarmStart), as the ALM does
// between its rounds.
//
// Header-only: generic over the objective type (no virtual calls). Workspaces are sized
// in the constructor (or resize); solve() allocates nothing and never throws.

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <concepts>
#include <cstddef>
#include <limits>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "sidestep/solver/lbfgs.hpp"
#include "sidestep/solver/problem.hpp"
#include "sidestep/solver/status.hpp"

namespace sidestep {

/// What PANOC minimises: a smooth phi with its gradient. Both calls are const, must not
/// allocate or throw, and may return NaN/Inf (the solve then stops with NotFinite).
template <class F>
concept PanocObjective = requires(const F& f, ConstVectorRef z, VectorRef grad) {
  /// phi(z).
  { f.cost(z) } -> std::convertible_to<double>;
  /// Writes grad phi(z) (n) to `grad` and returns phi(z).
  { f.cost_gradient(z, grad) } -> std::convertible_to<double>;
};

/// The most L-BFGS pairs PanocParams::lbfgs_memory may ask for: far beyond what pays (OpEn's
/// default is 10), and low enough that the pairs' workspace is sized without fail.
inline constexpr int kMaxLbfgsMemory = 1000;

struct PanocParams {
  /// Stop when the fixed-point residual ||z - zbar||_inf / gamma <= tolerance (> 0).
  double tolerance = 1e-5;
  /// Budget of accepted steps (>= 0).
  int max_iterations = 1000;
  /// Wall-clock budget per solve [s] (> 0; infinity for none). Checked every iteration.
  double time_limit = std::numeric_limits<double>::infinity();
  /// L-BFGS pairs kept (in [0, kMaxLbfgsMemory]; 0 gives projected gradient with
  /// backtracking).
  int lbfgs_memory = Lbfgs::kDefaultMemory;
  /// L-BFGS safeguard: skip pairs with s'y <= lbfgs_curvature_epsilon ||s|| ||y|| (>= 0).
  double lbfgs_curvature_epsilon = Lbfgs::kDefaultCurvatureEpsilon;
  /// gamma = step_size_factor / L, in (0, 1).
  double step_size_factor = 0.95;
  /// Finite-difference step of the initial Lipschitz estimate:
  /// h_i = max(lipschitz_delta, lipschitz_epsilon |z_i|) (both > 0).
  double lipschitz_epsilon = 1e-6;
  double lipschitz_delta = 1e-12;
  /// Floor of the initial Lipschitz estimate (> 0), e.g. for an affine phi.
  double min_lipschitz = 1e-10;
  /// L-BFGS trials (tau = 1, 1/2, ...) before the forward-backward step (>= 1).
  int max_line_search = 10;
  /// Relative slack of the quadratic upper bound check, against round-off (>= 0):
  /// the bound is accepted when violated by at most this times |phi(z)|.
  double upper_bound_tolerance = 1e-12;
  /// Structured L-BFGS direction (quasi-Newton on the free variables, gradient pairs);
  /// false: the plain direction -H r on residual pairs. See the file comment.
  bool structured = true;
};

/// Throws std::invalid_argument naming the first bad field.
inline void validate(const PanocParams& params) {
  auto fail = [](const char* field, const char* rule, double value) {
    throw std::invalid_argument(std::string("PanocParams.") + field + " must be " + rule +
                                " (got " + std::to_string(value) + ")");
  };
  if (!(params.tolerance > 0.0)) fail("tolerance", "> 0", params.tolerance);
  if (params.max_iterations < 0) fail("max_iterations", ">= 0", params.max_iterations);
  if (!(params.time_limit > 0.0)) fail("time_limit", "> 0", params.time_limit);
  if (params.lbfgs_memory < 0 || params.lbfgs_memory > kMaxLbfgsMemory)
    fail("lbfgs_memory", "in [0, 1000]", params.lbfgs_memory);
  if (!(params.lbfgs_curvature_epsilon >= 0.0) || !std::isfinite(params.lbfgs_curvature_epsilon))
    fail("lbfgs_curvature_epsilon", "finite and >= 0", params.lbfgs_curvature_epsilon);
  if (!(params.step_size_factor > 0.0 && params.step_size_factor < 1.0))
    fail("step_size_factor", "in (0, 1)", params.step_size_factor);
  if (!(params.lipschitz_epsilon > 0.0) || !std::isfinite(params.lipschitz_epsilon))
    fail("lipschitz_epsilon", "finite and > 0", params.lipschitz_epsilon);
  if (!(params.lipschitz_delta > 0.0) || !std::isfinite(params.lipschitz_delta))
    fail("lipschitz_delta", "finite and > 0", params.lipschitz_delta);
  if (!(params.min_lipschitz > 0.0) || !std::isfinite(params.min_lipschitz))
    fail("min_lipschitz", "finite and > 0", params.min_lipschitz);
  if (params.max_line_search < 1) fail("max_line_search", ">= 1", params.max_line_search);
  if (!(params.upper_bound_tolerance >= 0.0) || !std::isfinite(params.upper_bound_tolerance))
    fail("upper_bound_tolerance", "finite and >= 0", params.upper_bound_tolerance);
}

/// The stopping criteria of one solve, separate from PanocParams so that an outer loop
/// (the ALM) can pass its own per call without touching the solver's setup.
/// A solve given a NaN tolerance or time limit ends at once with NotFinite, z unchanged (a
/// NaN time limit would compare false and never stop the solve, a NaN tolerance never let it
/// converge). Limits that are numbers but cannot be met are honoured as such: a tolerance
/// <= 0 is never met (the budget ends the solve), and max_iterations <= 0 or a time limit
/// <= 0 end it after the first evaluation (MaxIterations, TimeLimit) unless the start
/// already meets the tolerance.
struct PanocLimits {
  double tolerance = 1e-5;  ///< on ||z - zbar||_inf / gamma (> 0)
  int max_iterations = 1000;
  double time_limit = std::numeric_limits<double>::infinity();  ///< [s]
};

/// Whether a solve can run to `limits` (no NaN in them, see PanocLimits).
inline bool limits_defined(const PanocLimits& limits) noexcept {
  return !std::isnan(limits.tolerance) && !std::isnan(limits.time_limit);
}

/// What a solve may take over from the previous one, for an outer loop solving a sequence
/// of nearby problems (the ALM's rounds).
struct PanocWarmStart {
  /// Keep the L-BFGS pairs of the previous solve, as curvature information about a nearby
  /// objective (only with the structured direction, whose gradient pairs do not depend on
  /// gamma; the previous solve must have had the same n and scaling). The curvature
  /// safeguard still holds for every pair, so H stays positive definite.
  bool keep_lbfgs = false;
};

struct PanocStats {
  /// Converged: the returned z is in the box and its residual is <= tolerance.
  /// MaxIterations / TimeLimit: the returned z is the forward-backward point zbar of the
  /// last iterate (in the box, phi(zbar) <= FBE(last iterate)).
  /// NotFinite: the returned z is the last iterate whose phi and gradient were finite
  /// (it may lie outside the box). Infeasible: lo > hi somewhere (or a size mismatch).
  SolverStatus status = SolverStatus::MaxIterations;
  int iterations = 0;  ///< accepted steps
  /// ||z - zbar||_inf / gamma at the last iterate (the returned z when Converged); when
  /// scaled, max_i |z_i - zbar_i| / (gamma s_i^2) (file comment).
  double residual = std::numeric_limits<double>::infinity();
  double cost = std::numeric_limits<double>::quiet_NaN();  ///< phi at the returned z
  double elapsed = 0.0;                                    ///< wall time of the solve [s]
  /// Final estimate L of the gradient's Lipschitz constant (of phi_w when scaled).
  double lipschitz = 0.0;
  /// Final gamma = step_size_factor / L; times max_i s_i^2 when scaled, so that the
  /// residual of the returned z recomputed with this step is at most `residual`.
  double step_size = 0.0;
  int lbfgs_rejected = 0;  ///< pairs skipped by the curvature safeguard
  int line_search_backtracks = 0;    ///< tau halvings over the solve
  int forward_backward_steps = 0;    ///< iterations that took the tau = 0 step
  int lipschitz_updates = 0;         ///< doublings of L after the initial estimate
  int cost_evaluations = 0;          ///< calls of cost()
  int gradient_evaluations = 0;      ///< calls of cost_gradient()
};

class PanocSolver {
 public:
  using Clock = std::chrono::steady_clock;

  /// An empty solver: the first solve() sizes it (and allocates).
  PanocSolver() { validate(params_); }

  /// Sizes every workspace for n variables. Throws std::invalid_argument on bad params.
  explicit PanocSolver(int num_variables, const PanocParams& params = {}) : params_(params) {
    validate(params_);
    resize(num_variables);
  }

  /// Sizes every workspace (allocates). Throws std::invalid_argument if n < 0. Clears the
  /// scaling.
  void resize(int num_variables) {
    if (num_variables < 0) {
      throw std::invalid_argument("PanocSolver: num_variables must be >= 0 (got " +
                                  std::to_string(num_variables) + ")");
    }
    for (Eigen::VectorXd* v :
         {&z_, &grad_, &zbar_, &residual_, &z_prev_, &grad_prev_, &residual_prev_, &direction_,
          &z_trial_, &grad_trial_, &zbar_trial_, &residual_trial_, &lbfgs_s_, &lbfgs_y_,
          &scale_, &z_work_, &lower_w_, &upper_w_}) {
      v->setZero(num_variables);
    }
    fixed_.assign(static_cast<std::size_t>(num_variables), 0);
    free_.assign(static_cast<std::size_t>(num_variables), 0);
    scaled_ = false;
    lbfgs_.resize(num_variables, params_.lbfgs_memory);
    lbfgs_.set_curvature_epsilon(params_.lbfgs_curvature_epsilon);
  }

  int num_variables() const { return static_cast<int>(z_.size()); }
  const PanocParams& params() const { return params_; }

  /// Validates and takes new parameters (may resize the L-BFGS storage). Throws
  /// std::invalid_argument.
  void set_params(const PanocParams& params) {
    validate(params);
    params_ = params;
    resize(num_variables());
  }

  /// The diagonal variable scaling s (n, finite, > 0) of the next solves (see the file
  /// comment). Allocation-free. Throws std::invalid_argument on a bad size or entry.
  void set_scaling(ConstVectorRef scaling) {
    if (scaling.size() != z_.size() || !scaling.allFinite() || !(scaling.array() > 0.0).all()) {
      throw std::invalid_argument("PanocSolver::set_scaling: need n finite entries > 0");
    }
    scale_ = scaling;
    scaled_ = true;
  }
  /// Back to s = 1.
  void clear_scaling() { scaled_ = false; }
  bool scaled() const { return scaled_; }

  /// Minimises phi over [lower, upper] from z (n, in/out) with the stopping criteria of
  /// params(). See PanocStats for what z holds on return.
  template <PanocObjective F>
  PanocStats solve(const F& objective, ConstVectorRef lower, ConstVectorRef upper, VectorRef z) {
    return solve(objective, lower, upper, z,
                 PanocLimits{params_.tolerance, params_.max_iterations, params_.time_limit});
  }

  /// As above with the stopping criteria of `limits`. If z.size() differs from
  /// num_variables() the workspaces are resized first (that solve allocates, and runs
  /// unscaled).
  template <PanocObjective F>
  PanocStats solve(const F& objective, ConstVectorRef lower, ConstVectorRef upper, VectorRef z,
                   const PanocLimits& limits, const PanocWarmStart& warm = {});

 private:
  PanocParams params_;
  Lbfgs lbfgs_;
  // Every vector is n, in the solver's variables w = z ./ s (w = z unscaled). The *_trial_
  // vectors hold a line-search candidate; accepting it swaps them with the iterate's (a
  // pointer swap, no copy, no allocation).
  Eigen::VectorXd z_;              // iterate
  Eigen::VectorXd grad_;           // grad phi(z)
  Eigen::VectorXd zbar_;           // P(z - gamma grad)
  Eigen::VectorXd residual_;       // r = z - zbar (OpEn's gamma * fpr)
  Eigen::VectorXd z_prev_;         // previous iterate
  Eigen::VectorXd grad_prev_;      // its gradient
  Eigen::VectorXd residual_prev_;  // its r
  Eigen::VectorXd direction_;      // d
  Eigen::VectorXd z_trial_;
  Eigen::VectorXd grad_trial_;
  Eigen::VectorXd zbar_trial_;
  Eigen::VectorXd residual_trial_;
  Eigen::VectorXd lbfgs_s_;  // z - z_prev
  Eigen::VectorXd lbfgs_y_;  // grad - grad_prev (structured) or r - r_prev
  Eigen::VectorXd scale_;    // s
  Eigen::VectorXd z_work_;   // s .* w, the point handed to the objective
  Eigen::VectorXd lower_w_;  // lo ./ s
  Eigen::VectorXd upper_w_;  // hi ./ s
  std::vector<int> fixed_;   // n capacity: indices off J (structured direction)
  std::vector<int> free_;    // n capacity: indices in J
  bool scaled_ = false;
};

template <PanocObjective F>
PanocStats PanocSolver::solve(const F& objective, ConstVectorRef lower, ConstVectorRef upper,
                              VectorRef z, const PanocLimits& limits,
                              const PanocWarmStart& warm) {
  const Clock::time_point start = Clock::now();
  auto elapsed = [&start] { return std::chrono::duration<double>(Clock::now() - start).count(); };
  PanocStats stats;
  auto finish = [&](SolverStatus status) {
    stats.status = status;
    stats.elapsed = elapsed();
    return stats;
  };

  const Eigen::Index n = z.size();
  // No point of the box: crossed or NaN bounds, a lower bound of +inf or an upper one of -inf.
  constexpr double kInf = std::numeric_limits<double>::infinity();
  if (lower.size() != n || upper.size() != n || !(lower.array() <= upper.array()).all() ||
      (lower.array() == kInf).any() || (upper.array() == -kInf).any()) {
    return finish(SolverStatus::Infeasible);
  }
  if (!z.allFinite() || !limits_defined(limits)) return finish(SolverStatus::NotFinite);
  if (n == 0) {
    // Nothing to choose: the empty point is optimal if phi is finite there.
    stats.cost = static_cast<double>(objective.cost(z));
    ++stats.cost_evaluations;
    stats.residual = 0.0;
    return finish(std::isfinite(stats.cost) ? SolverStatus::Converged : SolverStatus::NotFinite);
  }
  if (n != z_.size()) resize(static_cast<int>(n));
  if (!(warm.keep_lbfgs && params_.structured)) lbfgs_.reset();

  // ---- the solver's variables w = z ./ s and box lo ./ s <= w <= hi ./ s ----
  const bool scaled = scaled_;
  if (scaled) {
    lower_w_ = lower.cwiseQuotient(scale_);
    upper_w_ = upper.cwiseQuotient(scale_);
  }
  const ConstVectorRef lo = scaled ? ConstVectorRef(lower_w_) : lower;
  const ConstVectorRef hi = scaled ? ConstVectorRef(upper_w_) : upper;
  // Writes the z of w. In the box, s .* (lo ./ s) may miss lo by an ulp: `clip` puts it back.
  auto output = [&](const Eigen::VectorXd& w, bool clip) {
    if (!scaled) {
      z = w;
    } else if (clip) {
      z = w.cwiseProduct(scale_).cwiseMax(lower).cwiseMin(upper);
    } else {
      z = w.cwiseProduct(scale_);
    }
  };
  // The stopping criterion of z (file comment): |r_i| / (gamma s_i) in w.
  auto criterion = [&](const Eigen::VectorXd& r, double step) {
    return (scaled ? r.cwiseQuotient(scale_).lpNorm<Eigen::Infinity>()
                   : r.lpNorm<Eigen::Infinity>()) /
           step;
  };
  const double step_scale = scaled ? scale_.cwiseAbs2().maxCoeff() : 1.0;

  auto is_finite = [](double value) { return std::isfinite(value); };
  auto cost_gradient = [&](const Eigen::VectorXd& point, Eigen::VectorXd& gradient) {
    ++stats.gradient_evaluations;
    double value;
    if (scaled) {
      z_work_ = point.cwiseProduct(scale_);
      value = objective.cost_gradient(z_work_, gradient);
      gradient.array() *= scale_.array();
    } else {
      value = objective.cost_gradient(point, gradient);
    }
    return (is_finite(value) && gradient.allFinite())
               ? value
               : std::numeric_limits<double>::quiet_NaN();
  };
  auto cost = [&](const Eigen::VectorXd& point) {
    ++stats.cost_evaluations;
    if (scaled) {
      z_work_ = point.cwiseProduct(scale_);
      return static_cast<double>(objective.cost(z_work_));
    }
    return static_cast<double>(objective.cost(point));
  };

  // ---- the initial point and the Lipschitz estimate ----
  if (scaled) {
    z_ = z.cwiseQuotient(scale_);
  } else {
    z_ = z;
  }
  double cost_z = cost_gradient(z_, grad_);
  if (!is_finite(cost_z)) return finish(SolverStatus::NotFinite);

  // L ~ ||grad(z + h) - grad(z)|| / ||h||, h_i = max(delta, epsilon |z_i|).
  direction_ = (params_.lipschitz_epsilon * z_.cwiseAbs()).cwiseMax(params_.lipschitz_delta);
  z_trial_ = z_ + direction_;
  if (!is_finite(cost_gradient(z_trial_, grad_trial_))) {
    return finish(SolverStatus::NotFinite);
  }
  double lipschitz = (grad_trial_ - grad_).norm() / direction_.norm();
  if (!is_finite(lipschitz)) return finish(SolverStatus::NotFinite);
  lipschitz = std::max(lipschitz, params_.min_lipschitz);
  double gamma = params_.step_size_factor / lipschitz;
  // sigma = beta (1 - gamma L) / (2 gamma) with beta = 1/2 (OpEn's choice).
  auto fbe_decrease = [&] { return (1.0 - params_.step_size_factor) / (4.0 * gamma); };

  auto forward_backward = [&](const Eigen::VectorXd& point, const Eigen::VectorXd& gradient,
                              Eigen::VectorXd& fb_point, Eigen::VectorXd& fb_residual) {
    fb_point = (point - gamma * gradient).cwiseMax(lo).cwiseMin(hi);
    fb_residual = point - fb_point;
  };
  forward_backward(z_, grad_, zbar_, residual_);
  double cost_zbar = cost(zbar_);

  // z_prev_ and grad_prev_ (structured) or residual_prev_ (plain, for the current gamma)
  // hold the previous iterate's.
  bool have_previous = false;
  auto record = [&](double residual_norm) {
    stats.residual = residual_norm;
    stats.lipschitz = lipschitz;
    stats.step_size = gamma * step_scale;
  };

  for (int iteration = 0;; ++iteration) {
    // ---- 1. quadratic upper bound at z: back off gamma until it holds ----
    constexpr int kMaxDoublings = 64;  // a factor 2^64: only a broken phi gets there
    for (int doubling = 0; doubling < kMaxDoublings; ++doubling) {
      if (!is_finite(cost_zbar)) {
        record(criterion(residual_, gamma));
        output(z_, false);
        stats.cost = cost_z;
        return finish(SolverStatus::NotFinite);
      }
      const double upper_bound = cost_z - grad_.dot(residual_) +
                                 0.5 * lipschitz * residual_.squaredNorm() +
                                 params_.upper_bound_tolerance * std::abs(cost_z);
      if (cost_zbar <= upper_bound) break;
      lipschitz *= 2.0;
      gamma *= 0.5;
      ++stats.lipschitz_updates;
      if (!params_.structured) {
        // Residual pairs measured r with the old gamma: they no longer describe the map.
        lbfgs_.reset();
        have_previous = false;
      }
      forward_backward(z_, grad_, zbar_, residual_);
      cost_zbar = cost(zbar_);
    }

    // ---- 2. stopping criteria ----
    const double residual_norm = criterion(residual_, gamma);
    record(residual_norm);
    const bool small_residual = residual_norm <= limits.tolerance;
    if (small_residual && (z_.array() >= lo.array()).all() && (z_.array() <= hi.array()).all()) {
      output(z_, true);
      stats.cost = cost_z;
      return finish(SolverStatus::Converged);
    }
    if (iteration >= limits.max_iterations || elapsed() >= limits.time_limit) {
      output(zbar_, true);
      stats.cost = cost_zbar;
      return finish(iteration >= limits.max_iterations ? SolverStatus::MaxIterations
                                                       : SolverStatus::TimeLimit);
    }

    const double residual_sq = residual_.squaredNorm();
    const double fbe = cost_z - grad_.dot(residual_) + residual_sq / (2.0 * gamma);

    // ---- 3. the direction ----
    if (have_previous) {
      lbfgs_s_ = z_ - z_prev_;
      if (params_.structured) {
        lbfgs_y_ = grad_ - grad_prev_;
      } else {
        lbfgs_y_ = residual_ - residual_prev_;
      }
      if (!lbfgs_.update(lbfgs_s_, lbfgs_y_)) ++stats.lbfgs_rejected;
    }
    // With no pair H = I and every tau gives zbar; with a small residual the iterate is
    // outside the box and one projected step lands inside.
    bool use_direction = lbfgs_.num_pairs() > 0 && !small_residual;
    if (use_direction && params_.structured) {
      std::size_t num_fixed = 0, num_free = 0;
      for (Eigen::Index i = 0; i < n; ++i) {
        const double forward = z_(i) - gamma * grad_(i);
        if (forward > lo(i) && forward < hi(i)) {
          free_[num_free++] = static_cast<int>(i);
        } else {
          fixed_[num_fixed++] = static_cast<int>(i);
        }
      }
      const std::span<const int> fixed(fixed_.data(), num_fixed);
      direction_ = grad_;
      use_direction =
          lbfgs_.apply_masked(direction_, fixed, std::span<const int>(free_.data(), num_free));
      if (use_direction) {
        direction_ = -direction_;                      // -H_J grad_J on J
        for (const int i : fixed) direction_(i) = -residual_(i);  // the projected step off J
      }
    } else if (use_direction) {
      direction_ = residual_;
      lbfgs_.apply(direction_);
      direction_ = -direction_;
    }
    if (use_direction) {
      // Keep the trial points in the box (file comment).
      direction_ = (z_ + direction_).cwiseMax(lo).cwiseMin(hi) - z_;
      if (!direction_.allFinite()) {
        lbfgs_.reset();
        use_direction = false;
      }
    }

    // ---- 4. FBE line search on z+ = z - (1 - tau) r + tau d ----
    double cost_trial = 0.0;
    bool accepted = false;
    if (use_direction) {
      const double target = fbe - fbe_decrease() * residual_sq;
      double tau = 1.0;
      for (int trial = 0; trial < params_.max_line_search; ++trial, tau *= 0.5) {
        z_trial_ = z_ - (1.0 - tau) * residual_ + tau * direction_;
        cost_trial = cost_gradient(z_trial_, grad_trial_);
        if (is_finite(cost_trial)) {  // a non-finite trial only shortens the step
          forward_backward(z_trial_, grad_trial_, zbar_trial_, residual_trial_);
          const double fbe_trial = cost_trial - grad_trial_.dot(residual_trial_) +
                                   residual_trial_.squaredNorm() / (2.0 * gamma);
          if (fbe_trial <= target) {
            accepted = true;
            break;
          }
        }
        ++stats.line_search_backtracks;
      }
    }
    if (!accepted) {  // tau = 0: the forward-backward step
      ++stats.forward_backward_steps;
      z_trial_ = zbar_;
      cost_trial = cost_gradient(z_trial_, grad_trial_);
      if (!is_finite(cost_trial)) {
        output(z_, false);
        stats.cost = cost_z;
        return finish(SolverStatus::NotFinite);
      }
      forward_backward(z_trial_, grad_trial_, zbar_trial_, residual_trial_);
    }

    // ---- accept: the trial becomes the iterate ----
    z_prev_.swap(z_);
    z_.swap(z_trial_);
    residual_prev_.swap(residual_);
    residual_.swap(residual_trial_);
    grad_prev_.swap(grad_);
    grad_.swap(grad_trial_);
    zbar_.swap(zbar_trial_);
    cost_z = cost_trial;
    cost_zbar = cost(zbar_);
    have_previous = true;
    ++stats.iterations;
  }
}

}  // namespace sidestep
