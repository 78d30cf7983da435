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
#include <vector>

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
    alphas_.resize(memory);
    cut_steps_.resize(num_variables, memory);
    cut_differences_.resize(num_variables, memory);
    cut_inverse_curvatures_.resize(memory);
    cut_scales_.resize(memory);
    cut_q_.resize(num_variables);
    cut_indices_.assign(static_cast<std::size_t>(num_variables), 0);
    cut_valid_.assign(static_cast<std::size_t>(memory), false);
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
    num_cut_ = -1;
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
    cut_valid_[static_cast<std::size_t>(newest_)] = false;
    num_pairs_ = std::min(num_pairs_ + 1, memory());
    initial_scale_ = sy / y_norm_sq;
    return true;
  }

  /// q <- H_J q in place (n), H_J the L-BFGS matrix of the pairs cut to the index set J:
  /// the two-loop recursion over (s_J, y_J), skipping the pairs whose cut curvature fails
  /// the safeguard, with H0 = (s_J'y_J / y_J'y_J) I from the newest pair that passes.
  /// J is given twice, as `free` (its indices, increasing) and `fixed` (the others); q is
  /// zero on `fixed` on return. Returns false when no pair passes (q then holds q_J).
  /// The cut pairs are kept in compact storage and reused while J stays the same, so that a
  /// steady active set costs one gather of the newest pair per call.
  bool apply_masked(VectorRef q, std::span<const int> fixed, std::span<const int> free) {
    for (const int i : fixed) q(i) = 0.0;
    if (num_pairs_ == 0 || free.empty()) return false;
    if (fixed.empty()) {
      apply(q);
      return true;
    }
    const int nf = static_cast<int>(free.size());
    if (nf != num_cut_ || !std::equal(free.begin(), free.end(), cut_indices_.begin())) {
      std::copy(free.begin(), free.end(), cut_indices_.begin());
      num_cut_ = nf;
      std::fill(cut_valid_.begin(), cut_valid_.end(), false);
    }
    const int m = memory();
    int index = newest_;
    for (int j = 0; j < num_pairs_; ++j, index = (index - 1 + m) % m) {
      if (cut_valid_[static_cast<std::size_t>(index)]) continue;
      auto s = cut_steps_.col(index).head(nf);
      auto y = cut_differences_.col(index).head(nf);
      for (int a = 0; a < nf; ++a) {
        s(a) = steps_(free[a], index);
        y(a) = differences_(free[a], index);
      }
      const double sy = s.dot(y);
      const double yy = y.squaredNorm();
      const bool passes = sy > curvature_epsilon_ * std::sqrt(s.squaredNorm() * yy) &&
                          sy > 0.0 && yy > 0.0 && std::isfinite(sy);
      cut_inverse_curvatures_(index) = passes ? 1.0 / sy : 0.0;
      cut_scales_(index) = passes ? sy / yy : 0.0;
      cut_valid_[static_cast<std::size_t>(index)] = true;
    }
    auto qc = cut_q_.head(nf);
    for (int a = 0; a < nf; ++a) qc(a) = q(free[a]);
    double scale = 0.0;
    index = newest_;
    for (int j = 0; j < num_pairs_; ++j, index = (index - 1 + m) % m) {  // newest to oldest
      const double rho = cut_inverse_curvatures_(index);
      if (rho == 0.0) continue;
      alphas_(index) = rho * cut_steps_.col(index).head(nf).dot(qc);
      qc -= alphas_(index) * cut_differences_.col(index).head(nf);
      if (scale == 0.0) scale = cut_scales_(index);
    }
    if (scale == 0.0) return false;
    qc *= scale;
    index = (newest_ - num_pairs_ + 1 + m) % m;
    for (int j = 0; j < num_pairs_; ++j, index = (index + 1) % m) {  // oldest to newest
      const double rho = cut_inverse_curvatures_(index);
      if (rho == 0.0) continue;
      const double beta = rho * cut_differences_.col(index).head(nf).dot(qc);
      qc += (alphas_(index) - beta) * cut_steps_.col(index).head(nf);
    }
    for (int a = 0; a < nf; ++a) q(free[a]) = qc(a);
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
  Eigen::MatrixXd steps_;               // n x memory: s_j, a ring buffer
  Eigen::MatrixXd differences_;         // n x memory: y_j
  Eigen::VectorXd inverse_curvatures_;  // memory: 1 / (s_j' y_j)
  Eigen::VectorXd alphas_;              // memory: two-loop workspace
  // apply_masked's compact pairs cut to J (first num_cut_ rows), valid per column while J
  // (cut_indices_) is unchanged and the column holds the same pair.
  Eigen::MatrixXd cut_steps_;               // n x memory: s_j,J
  Eigen::MatrixXd cut_differences_;         // n x memory: y_j,J
  Eigen::VectorXd cut_inverse_curvatures_;  // memory: 1 / (s_J' y_J), 0 when skipped
  Eigen::VectorXd cut_scales_;              // memory: s_J' y_J / y_J' y_J
  Eigen::VectorXd cut_q_;                   // n: q_J
  std::vector<int> cut_indices_;            // n capacity: J
  std::vector<bool> cut_valid_;             // memory
  int num_cut_ = -1;                        // |J| of the cached cut, -1: none
  double curvature_epsilon_ = kDefaultCurvatureEpsilon;
  double initial_scale_ = 1.0;  // H0 = initial_scale_ I
  int num_pairs_ = 0;
  int newest_ = -1;  // column of the newest pair
};

}  // namespace sidestep
