#include "sidestep/solver/box_lq.hpp"

#include <Eigen/Eigenvalues>

namespace sidestep {

double min_symmetric_eigenvalue(const Eigen::Ref<const Eigen::MatrixXd>& m) {
  return Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(m, Eigen::EigenvaluesOnly).eigenvalues().minCoeff();
}

// The double integrator's size (6 states, 3 inputs), used by the linear MPC.
template class BoxLqSolver<6, 3>;

}  // namespace sidestep
