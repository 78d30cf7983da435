#pragma once
// Small dense linear-algebra checks shared by the solvers' setup and the tests.
//
// Out of line (src/solver/linalg.cpp) and for one dynamic size: GCC 12 takes ~6 s to
// instantiate Eigen's SelfAdjointEigenSolver for each fixed size, and every file that made
// a BoxLqSolver of a new size paid it twice (tests/solver/test_box_lq.cpp, four sizes:
// 122 s at -O0), as did each test that checked a covariance with its own fixed-size solver.
// Not for a real-time path: they allocate.

#include <Eigen/Core>

namespace sidestep {

/// The smallest eigenvalue of a symmetric matrix (its lower triangle is read). NaN when m is
/// empty or not square, or when the eigenvalue iteration does not converge (non-finite
/// entries).
double min_symmetric_eigenvalue(const Eigen::Ref<const Eigen::MatrixXd>& m);

/// The largest eigenvalue, as min_symmetric_eigenvalue.
double max_symmetric_eigenvalue(const Eigen::Ref<const Eigen::MatrixXd>& m);

}  // namespace sidestep
