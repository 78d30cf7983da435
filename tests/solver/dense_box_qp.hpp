#pragma once
// The dense reference solver of the box-constrained QP tests (BoxLqSolver's in
// tests/solver/, LinearMpc's in tests/ocp/):
//
//   minimise 1/2 u'Hu + c'u  subject to  lo <= u <= hi,
//
// by FISTA with adaptive restart (O'Donoghue and Candes 2015) on the condensed problem, to a
// projected-gradient residual of 1e-13. Slow and simple on purpose: it shares nothing with
// the Riccati solvers it checks.

#include <Eigen/Core>
#include <cmath>
#include <limits>

#include "sidestep/solver/linalg.hpp"  // max_symmetric_eigenvalue

namespace sidestep::test {

struct DenseBoxQp {
  Eigen::MatrixXd hessian;  // H, symmetric positive definite
  Eigen::VectorXd linear;   // c
  Eigen::VectorXd lo, hi;   // the box
};

inline Eigen::VectorXd project(const DenseBoxQp& qp, const Eigen::VectorXd& u) {
  return u.cwiseMax(qp.lo).cwiseMin(qp.hi);
}

/// ||u - P(u - (Hu + c))||_inf: zero exactly at the minimiser.
inline double projected_gradient_residual(const DenseBoxQp& qp, const Eigen::VectorXd& u) {
  return (u - project(qp, u - (qp.hessian * u + qp.linear))).cwiseAbs().maxCoeff();
}

/// The minimiser, after at most max_iterations steps; the residual reached goes to
/// *residual_out (a caller asserts it is small before trusting the answer).
inline Eigen::VectorXd solve_by_projected_gradient(const DenseBoxQp& qp, int max_iterations,
                                                   double* residual_out) {
  const double lipschitz = max_symmetric_eigenvalue(qp.hessian);
  const double step = 1.0 / lipschitz;
  Eigen::VectorXd u = project(qp, Eigen::VectorXd::Zero(qp.linear.size()));
  Eigen::VectorXd y = u;
  double t = 1.0;
  double residual = std::numeric_limits<double>::infinity();
  for (int iteration = 0; iteration < max_iterations && residual >= 1e-13; ++iteration) {
    const Eigen::VectorXd u_next = project(qp, y - step * (qp.hessian * y + qp.linear));
    const double t_next = 0.5 * (1.0 + std::sqrt(1.0 + 4.0 * t * t));
    if ((y - u_next).dot(u_next - u) > 0.0) {  // restart when momentum points uphill
      y = u_next;
      t = 1.0;
    } else {
      y = u_next + ((t - 1.0) / t_next) * (u_next - u);
      t = t_next;
    }
    u = u_next;
    residual = projected_gradient_residual(qp, u);
  }
  *residual_out = residual;
  return u;
}

}  // namespace sidestep::test
