#include "sidestep/solver/linalg.hpp"

#include <Eigen/Eigenvalues>

namespace sidestep {

double min_symmetric_eigenvalue(const Eigen::Ref<const Eigen::MatrixXd>& m) {
  return Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(m, Eigen::EigenvaluesOnly).eigenvalues().minCoeff();
}

double max_symmetric_eigenvalue(const Eigen::Ref<const Eigen::MatrixXd>& m) {
  return Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(m, Eigen::EigenvaluesOnly).eigenvalues().maxCoeff();
}

}  // namespace sidestep
