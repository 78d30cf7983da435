#include "sidestep/solver/linalg.hpp"

#include <Eigen/Eigenvalues>
#include <limits>

namespace sidestep {
namespace {

/// The eigenvalues of m in increasing order, or an empty vector (see the header's NaN cases).
Eigen::VectorXd symmetric_eigenvalues(const Eigen::Ref<const Eigen::MatrixXd>& m) {
  if (m.rows() == 0 || m.rows() != m.cols()) return {};
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> solver(m, Eigen::EigenvaluesOnly);
  if (solver.info() != Eigen::Success) return {};
  return solver.eigenvalues();
}

}  // namespace

double min_symmetric_eigenvalue(const Eigen::Ref<const Eigen::MatrixXd>& m) {
  const Eigen::VectorXd eigenvalues = symmetric_eigenvalues(m);
  return eigenvalues.size() == 0 ? std::numeric_limits<double>::quiet_NaN() : eigenvalues(0);
}

double max_symmetric_eigenvalue(const Eigen::Ref<const Eigen::MatrixXd>& m) {
  const Eigen::VectorXd eigenvalues = symmetric_eigenvalues(m);
  return eigenvalues.size() == 0 ? std::numeric_limits<double>::quiet_NaN()
                                 : eigenvalues(eigenvalues.size() - 1);
}

}  // namespace sidestep
