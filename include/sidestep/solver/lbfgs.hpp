#pragma once
// Limited-memory BFGS: the two-loop recursion (Nocedal & Wright, Algorithm 7.4) over the
// last `memory` pairs (s, y), with H0 = (s'y / y'y) I from the newest pair.
//
// PANOC uses it on the fixed-point residual r(z) = z - zbar(z): s = z+ - z, y = r(z+) - r(z),
// and the direction d = -H r approximates a Newton step on r(z) = 0. r is not the gradient
// of anything, so s'y can be small or negative: a pair is skipped unless
//   s'y > curvature_epsilon * ||s|| ||y||,
// which keeps H positive definite (the safeguard of the PANOC papers).
//
// apply_masked() applies the L-BFGS matrix of the pairs cut to a subset J of the
// variables (structured PANOC: the quasi-Newton step on the free variables only), with the
// curvature of each cut pair rechecked.
//
// Storage is sized once (resize); update(), apply() and apply_masked() allocate nothing.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <span>
#include <stdexcept>
#include <string>

#include "sidestep/solver/problem.hpp"

namespace sidestep {

class Lbfgs {
 public:
  static constexpr int kDefaultMemory = 10;
  static constexpr double kDefaultCurvatureEpsilon = 1e-12;

  Lbfgs() = default;

  /// n variables, `memory` pairs kept (0 keeps none: H = I). Throws std::invalid_argument.
  Lbfgs(int num_variables, int memory = kDefaultMemory,
        double curvature_epsilon = kDefaultCurvatureEpsilon) {
    resize(num_variables, memory);
    set_curvature_epsilon(curvature_epsilon);
  }

  /// Sizes the storage (allocates) and forgets every pair. Throws std::invalid_argument.
  void resize(int num_variables, int memory) {
    if (num_variables < 0) {
      throw std::invalid_argument("Lbfgs: num_variables must be >= 0 (got " +
                                  std::to_string(num_variables) + ")");
    }
    if (memory < 0) {
      throw std::invalid_argument("Lbfgs: memory must be >= 0 (got " + std::to_string(memory) +
                                  ")");
    }
    steps_.resize(num_variables, memory);
    differences_.resize(num_variables, memory);
    inverse_curvatures_.resize(memory);
    step_norms_sq_.resize(memory);
    difference_norms_sq_.resize(memory);
    alphas_.resize(memory);
    masked_inverse_curvatures_.resize(memory);
    reset();
  }

  /// The safeguard's epsilon (>= 0). Throws std::invalid_argument.
  void set_curvature_epsilon(double curvature_epsilon) {
    if (!(curvature_epsilon >= 0.0) || !std::isfinite(curvature_epsilon)) {
      throw std::invalid_argument("Lbfgs: curvature_epsilon must be finite and >= 0 (got " +
                                  std::to_string(curvature_epsilon) + ")");
    }
    curvature_epsilon_ = curvature_epsilon;
  }

  /// Forgets every pair: H = I until the next accepted update.
  void reset() {
    num_pairs_ = 0;
    newest_ = -1;
    initial_scale_ = 1.0;
  }

  int num_variables() const { return static_cast<int>(steps_.rows()); }
  int memory() const { return static_cast<int>(steps_.cols()); }
  /// Pairs currently held (<= memory()).
  int num_pairs() const { return num_pairs_; }
  double curvature_epsilon() const { return curvature_epsilon_; }

  /// Adds the pair (s, y) (n each), dropping the oldest when full. Returns false, and changes
  /// nothing, when the pair fails the curvature safeguard (or is not finite, or memory is 0).
  bool update(ConstVectorRef s, ConstVectorRef y) {
    if (memory() == 0) return false;
    const double sy = s.dot(y);
    const double y_norm_sq = y.squaredNorm();
    const double bound = curvature_epsilon_ * std::sqrt(s.squaredNorm() * y_norm_sq);
    // Written so that NaN fails the test.
    if (!(sy > bound) || !std::isfinite(sy) || !std::isfinite(y_norm_sq)) return false;
    newest_ = (newest_ + 1) % memory();
    steps_.col(newest_) = s;
    differences_.col(newest_) = y;
    inverse_curvatures_(newest_) = 1.0 / sy;
    step_norms_sq_(newest_) = s.squaredNorm();
    difference_norms_sq_(newest_) = y_norm_sq;
    num_pairs_ = std::min(num_pairs_ + 1, memory());
    initial_scale_ = sy / y_norm_sq;
    return true;
  }

  /// q <- H_J q in place (n), H_J the L-BFGS matrix of the pairs cut to the index set J:
  /// the two-loop recursion over (s_J, y_J), skipping the pairs whose cut curvature fails
  /// the safeguard, with H0 = (s_J'y_J / y_J'y_J) I from the newest pair that passes.
  /// J is given twice, as its complement `fixed` (the indices not in J, any order) and as
  /// `free` (those in J); the cut inner products are computed over the shorter of the two.
  /// q is zero on `fixed` on return. Returns false when no pair passes (q then holds the
  /// cut input q_J, unscaled).
  bool apply_masked(VectorRef q, std::span<const int> fixed, std::span<const int> free) {
    for (const int i : fixed) q(i) = 0.0;
    if (num_pairs_ == 0 || free.empty()) return false;
    if (fixed.empty()) {
      apply(q);
      return true;
    }
    const bool subtract = fixed.size() <= free.size();
    const int m = memory();
    double scale = 0.0;
    int index = newest_;
    for (int j = 0; j < num_pairs_; ++j) {  // newest to oldest
      const auto s = steps_.col(index);
      const auto y = differences_.col(index);
      // s_J'y_J, s_J's_J, y_J'y_J: the full products minus the fixed part, or summed over J.
      double sy = 0.0, ss = 0.0, yy = 0.0;
      for (const int i : subtract ? fixed : free) {
        sy += s(i) * y(i);
        ss += s(i) * s(i);
        yy += y(i) * y(i);
      }
      if (subtract) {
        const double sy_fixed = sy;
        sy = 1.0 / inverse_curvatures_(index) - sy_fixed;
        ss = std::max(step_norms_sq_(index) - ss, 0.0);
        yy = std::max(difference_norms_sq_(index) - yy, 0.0);
        // The subtraction cancels: trust a cut curvature only well above its round-off.
        if (!(sy > kCancellationGuard * (std::abs(sy_fixed) + 1.0 / inverse_curvatures_(index)))) {
          sy = 0.0;
        }
      }
      if (sy > curvature_epsilon_ * std::sqrt(ss * yy) && sy > 0.0 && yy > 0.0) {
        masked_inverse_curvatures_(index) = 1.0 / sy;
        alphas_(index) = s.dot(q) / sy;  // q is zero off J
        q -= alphas_(index) * y;
        for (const int i : fixed) q(i) = 0.0;
        if (scale == 0.0) scale = sy / yy;
      } else {
        masked_inverse_curvatures_(index) = 0.0;
      }
      index = (index - 1 + m) % m;
    }
    if (scale == 0.0) return false;
    q *= scale;
    index = (newest_ - num_pairs_ + 1 + m) % m;
    for (int j = 0; j < num_pairs_; ++j) {  // oldest to newest
      const double rho = masked_inverse_curvatures_(index);
      if (rho != 0.0) {
        const double beta = rho * differences_.col(index).dot(q);
        q += (alphas_(index) - beta) * steps_.col(index);
        for (const int i : fixed) q(i) = 0.0;
      }
      index = (index + 1) % m;
    }
    return true;
  }

  /// q <- H q in place (n): the two-loop recursion. Identity when no pair is held.
  void apply(VectorRef q) {
    if (num_pairs_ == 0) return;
    const int m = memory();
    int index = newest_;
    for (int j = 0; j < num_pairs_; ++j) {  // newest to oldest
      alphas_(index) = inverse_curvatures_(index) * steps_.col(index).dot(q);
      q -= alphas_(index) * differences_.col(index);
      index = (index - 1 + m) % m;
    }
    q *= initial_scale_;
    index = (newest_ - num_pairs_ + 1 + m) % m;
    for (int j = 0; j < num_pairs_; ++j) {  // oldest to newest
      const double beta = inverse_curvatures_(index) * differences_.col(index).dot(q);
      q += (alphas_(index) - beta) * steps_.col(index);
      index = (index + 1) % m;
    }
  }

 private:
  /// Relative size below which a cut curvature computed by subtraction is not trusted.
  static constexpr double kCancellationGuard = 1e-10;

  Eigen::MatrixXd steps_;               // n x memory: s_j, a ring buffer
  Eigen::MatrixXd differences_;         // n x memory: y_j
  Eigen::VectorXd inverse_curvatures_;  // memory: 1 / (s_j' y_j)
  Eigen::VectorXd step_norms_sq_;       // memory: s_j' s_j
  Eigen::VectorXd difference_norms_sq_; // memory: y_j' y_j
  Eigen::VectorXd alphas_;              // memory: two-loop workspace
  Eigen::VectorXd masked_inverse_curvatures_;  // memory: apply_masked's 1 / (s_J' y_J), 0 skipped
  double curvature_epsilon_ = kDefaultCurvatureEpsilon;
  double initial_scale_ = 1.0;  // H0 = initial_scale_ I
  int num_pairs_ = 0;
  int newest_ = -1;  // column of the newest pair
};

}  // namespace sidestep
