// set_zero / zeros (solver/set_zero.hpp): every entry of a filled fixed-size matrix becomes
// zero, for the shapes the solvers zero (square, wide, tall, a column) and a block of one.

#include "sidestep/solver/set_zero.hpp"

#include <gtest/gtest.h>

#include <Eigen/Core>

namespace sidestep {
namespace {

template <int R, int C>
void expect_cleared() {
  using Matrix = Eigen::Matrix<double, R, C>;
  Matrix m = Matrix::Constant(3.5);
  set_zero(m);
  EXPECT_EQ(m, Matrix::Zero()) << R << " x " << C;
  EXPECT_EQ(zeros<Matrix>(), Matrix::Zero()) << R << " x " << C;
}

TEST(SetZero, ClearsEveryEntryOfEachShape) {
  expect_cleared<8, 8>();
  expect_cleared<3, 8>();
  expect_cleared<8, 3>();
  expect_cleared<3, 3>();
  expect_cleared<8, 1>();
}

TEST(SetZero, ClearsOnlyTheBlockItIsGiven) {
  Eigen::Matrix<double, 8, 8> m = Eigen::Matrix<double, 8, 8>::Constant(-1.0);
  auto block = m.block<3, 2>(2, 4);
  set_zero(block);
  for (int j = 0; j < 8; ++j) {
    for (int i = 0; i < 8; ++i) {
      const bool inside = i >= 2 && i < 5 && j >= 4 && j < 6;
      EXPECT_EQ(m(i, j), inside ? 0.0 : -1.0) << i << ", " << j;
    }
  }
}

}  // namespace
}  // namespace sidestep
