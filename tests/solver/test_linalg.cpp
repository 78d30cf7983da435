// The eigenvalue checks of solver/linalg.hpp against matrices with known spectra.

#include "sidestep/solver/linalg.hpp"

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>
#include <limits>
#include <numbers>

namespace sidestep {
namespace {

TEST(Linalg, EigenvalueBoundsOfARotatedDiagonalMatrix) {
  // Q diag(-0.5, 2, 7) Q' for a rotation Q: the spectrum is the diagonal's.
  const Eigen::Matrix3d q =
      Eigen::AngleAxisd(0.7, Eigen::Vector3d(1.0, -2.0, 0.5).normalized()).toRotationMatrix();
  const Eigen::Matrix3d m = q * Eigen::Vector3d(-0.5, 2.0, 7.0).asDiagonal() * q.transpose();
  EXPECT_NEAR(min_symmetric_eigenvalue(m), -0.5, 1e-14);
  EXPECT_NEAR(max_symmetric_eigenvalue(m), 7.0, 1e-14);
}

TEST(Linalg, EigenvalueBoundsOfTheSecondDifferenceMatrix) {
  // tridiag(-1, 2, -1) of size n: eigenvalues 2 - 2 cos(k pi / (n + 1)), k = 1..n.
  const int n = 11;
  Eigen::MatrixXd m = 2.0 * Eigen::MatrixXd::Identity(n, n);
  for (int i = 0; i + 1 < n; ++i) m(i, i + 1) = m(i + 1, i) = -1.0;
  const double pi = std::numbers::pi;
  EXPECT_NEAR(min_symmetric_eigenvalue(m), 2.0 - 2.0 * std::cos(pi / (n + 1)), 1e-13);
  EXPECT_NEAR(max_symmetric_eigenvalue(m), 2.0 - 2.0 * std::cos(n * pi / (n + 1)), 1e-13);
}

TEST(Linalg, OnlyTheLowerTriangleIsRead) {
  // Eigen's self-adjoint solver reads the lower triangle: garbage above it is ignored.
  Eigen::Matrix2d m;
  m << 3.0, 1e6, 1.0, 3.0;  // the lower triangle is [3 1; 1 3]: eigenvalues 2 and 4
  EXPECT_NEAR(min_symmetric_eigenvalue(m), 2.0, 1e-14);
  EXPECT_NEAR(max_symmetric_eigenvalue(m), 4.0, 1e-14);
}

TEST(Linalg, NoEigenvaluesGiveNaN) {
  EXPECT_TRUE(std::isnan(min_symmetric_eigenvalue(Eigen::MatrixXd(0, 0))));
  EXPECT_TRUE(std::isnan(max_symmetric_eigenvalue(Eigen::MatrixXd::Zero(2, 3))));
  Eigen::Matrix2d nan = Eigen::Matrix2d::Identity();
  nan(1, 0) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_TRUE(std::isnan(min_symmetric_eigenvalue(nan)));
}

}  // namespace
}  // namespace sidestep
