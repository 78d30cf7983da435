#pragma once
// How the solvers see a problem: an interface of a few calls, never a drone (ARCHITECTURE).
//
//   minimise f(z)  subject to  lo <= z <= hi  and  c(z) <= 0   (z in R^n, c in R^m)
//
// The augmented Lagrangian (Rockafellar's form for inequalities) with multipliers y >= 0
// and penalty rho > 0 is
//
//   psi(z; y, rho) = f(z) + 1/(2 rho) * sum_i ( max(0, y_i + rho c_i(z))^2 - y_i^2 )
//   grad psi       = grad f(z) + sum_i max(0, y_i + rho c_i(z)) grad c_i(z)
//
// A problem evaluates psi and its gradient itself (so an optimal-control problem can do it
// in one forward and one adjoint sweep). None of these calls may allocate or throw.

#include <Eigen/Core>
#include <concepts>

namespace sidestep {

using VectorRef = Eigen::Ref<Eigen::VectorXd>;
using ConstVectorRef = Eigen::Ref<const Eigen::VectorXd>;

/// Which second derivatives a problem's quadratic model carries (GaussNewtonSolver): all of
/// psi's (Newton's model, which may be indefinite), or only those of the least-squares terms
/// and penalties (Gauss-Newton's, positive semidefinite).
enum class ModelCurvature { Newton, GaussNewton };

template <class P>
concept AlmProblem = requires(const P& p, ConstVectorRef z, ConstVectorRef y, double rho,
                              VectorRef out) {
  { p.num_variables() } -> std::convertible_to<int>;    // n
  { p.num_constraints() } -> std::convertible_to<int>;  // m (may be 0)
  { p.lower_bounds() } -> std::convertible_to<ConstVectorRef>;  // lo (n)
  { p.upper_bounds() } -> std::convertible_to<ConstVectorRef>;  // hi (n)
  /// psi(z; y, rho); with m == 0 this is f(z).
  { p.augmented_cost(z, y, rho) } -> std::convertible_to<double>;
  /// Writes grad psi (n) to `out` and returns psi.
  { p.augmented_cost_gradient(z, y, rho, out) } -> std::convertible_to<double>;
  /// Writes c(z) (m) to `out`.
  p.constraints(z, out);
};

}  // namespace sidestep
