// StageMatrix's products against Eigen's dense ones, for sparse matrices (the entry-list
// path) and dense ones (the lazyProduct path), and NaN propagation as in a dense product.

#include "sidestep/solver/stage_matrix.hpp"

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <cmath>
#include <limits>
#include <random>

namespace sidestep {
namespace {

template <int R, int C>
Eigen::Matrix<double, R, C> random_matrix(std::mt19937& rng, double density) {
  std::uniform_real_distribution<double> value(-2.0, 2.0), coin(0.0, 1.0);
  Eigen::Matrix<double, R, C> m = Eigen::Matrix<double, R, C>::Zero();
  for (int i = 0; i < R; ++i) {
    for (int j = 0; j < C; ++j) {
      if (coin(rng) < density) m(i, j) = value(rng);
    }
  }
  return m;
}

template <int R, int C>
void expect_products_match(const Eigen::Matrix<double, R, C>& dense, std::mt19937& rng) {
  const StageMatrix<R, C> m(dense);
  const auto x = random_matrix<C, 1>(rng, 1.0);
  const auto y = random_matrix<R, 1>(rng, 1.0);
  const auto p = random_matrix<5, R>(rng, 1.0);
  const auto n = random_matrix<R, 4>(rng, 1.0);
  const double tol = 1e-13;
  EXPECT_LE((m.times(x) - dense * x).cwiseAbs().maxCoeff(), tol);
  EXPECT_LE((m.transpose_times(y) - dense.transpose() * y).cwiseAbs().maxCoeff(), tol);
  EXPECT_LE((m.left_multiplied(p) - p * dense).cwiseAbs().maxCoeff(), tol);
  EXPECT_LE((m.transpose_multiplied(n) - dense.transpose() * n).cwiseAbs().maxCoeff(), tol);
  EXPECT_EQ(m.dense(), dense);
  EXPECT_EQ(m.non_zeros(), (dense.array() != 0.0).count());
}

TEST(StageMatrix, ProductsMatchDenseProductsForSparseAndDenseMatrices) {
  std::mt19937 rng(5);
  for (const double density : {0.0, 0.1, 0.25, 0.5, 1.0}) {
    for (int trial = 0; trial < 20; ++trial) {
      expect_products_match<8, 8>(random_matrix<8, 8>(rng, density), rng);
      expect_products_match<8, 3>(random_matrix<8, 3>(rng, density), rng);
      expect_products_match<6, 6>(random_matrix<6, 6>(rng, density), rng);
    }
  }
}

TEST(StageMatrix, ReassignReplacesTheEntries) {
  std::mt19937 rng(6);
  StageMatrix<8, 8> m(random_matrix<8, 8>(rng, 0.2));
  const Eigen::Matrix<double, 8, 8> identity = Eigen::Matrix<double, 8, 8>::Identity();
  m.assign(identity);
  const auto x = random_matrix<8, 1>(rng, 1.0);
  EXPECT_EQ(m.non_zeros(), 8);
  EXPECT_EQ(m.times(x), x);
  // The entry-list products read the new entries and column boundaries, not the old ones.
  const auto p = random_matrix<5, 8>(rng, 1.0);
  const auto n = random_matrix<8, 4>(rng, 1.0);
  EXPECT_EQ(m.left_multiplied(p), p);
  EXPECT_EQ(m.transpose_multiplied(n), n);
  Eigen::Matrix<double, 8, 8> one_column = Eigen::Matrix<double, 8, 8>::Zero();
  one_column(3, 6) = 2.0;  // every other column of the product must come out zero
  m.assign(one_column);
  EXPECT_EQ(m.left_multiplied(p), p * one_column);
  EXPECT_EQ(m.transpose_multiplied(n), one_column.transpose() * n);
}

// assign() keeps the entry list while it covers the new matrix (the same structure, some
// entries now zero) and reads the new values; a non-zero outside the list rebuilds it.
TEST(StageMatrix, AListThatCoversTheNewMatrixIsKeptWithItsNewValues) {
  std::mt19937 rng(7);
  const Eigen::Matrix<double, 8, 8> first = random_matrix<8, 8>(rng, 0.3);
  StageMatrix<8, 8> m(first);
  const int listed = m.non_zeros();
  ASSERT_GT(listed, 2);
  // New values on the same positions, two of them zero.
  Eigen::Matrix<double, 8, 8> second = first;
  int visited = 0;  // listed entries so far: the first two become zero
  for (int e = 0; e < 64; ++e) {
    if (second(e % 8, e / 8) == 0.0) continue;
    second(e % 8, e / 8) = visited < 2 ? 0.0 : 3.0 * second(e % 8, e / 8) - 1.0;
    ++visited;
  }
  m.assign(second);
  EXPECT_EQ(m.non_zeros(), listed) << "the list covers the new matrix: kept";
  const auto p = random_matrix<5, 8>(rng, 1.0);
  const auto n = random_matrix<8, 4>(rng, 1.0);
  const auto x = random_matrix<8, 1>(rng, 1.0);
  const double tol = 1e-13;
  EXPECT_LE((m.left_multiplied(p) - p * second).cwiseAbs().maxCoeff(), tol);
  EXPECT_LE((m.transpose_multiplied(n) - second.transpose() * n).cwiseAbs().maxCoeff(), tol);
  EXPECT_LE((m.times(x) - second * x).cwiseAbs().maxCoeff(), tol);
  // One non-zero where the list has none: rebuilt, to the new matrix's non-zeros exactly.
  Eigen::Matrix<double, 8, 8> third = second;
  for (int e = 0; e < 64; ++e) {
    if (first(e % 8, e / 8) == 0.0) {
      third(e % 8, e / 8) = 0.5;
      break;
    }
  }
  m.assign(third);
  EXPECT_EQ(m.non_zeros(), (third.array() != 0.0).count());
  EXPECT_LE((m.left_multiplied(p) - p * third).cwiseAbs().maxCoeff(), tol);
  EXPECT_LE((m.transpose_multiplied(n) - third.transpose() * n).cwiseAbs().maxCoeff(), tol);
  // A NaN on a listed position reaches the products as in a dense product.
  Eigen::Matrix<double, 8, 8> fourth = third;
  int listed_row = 0, listed_col = 0;
  for (int e = 0; e < 64; ++e) {
    if (third(e % 8, e / 8) != 0.0) {
      listed_row = e % 8, listed_col = e / 8;
      break;
    }
  }
  fourth(listed_row, listed_col) = std::numeric_limits<double>::quiet_NaN();
  m.assign(fourth);
  EXPECT_FALSE(m.left_multiplied(p).col(listed_col).allFinite());
  EXPECT_TRUE(m.left_multiplied(p).col((listed_col + 1) % 8).allFinite());
}

TEST(StageMatrix, ANanEntryPropagatesAsInADenseProduct) {
  Eigen::Matrix<double, 8, 8> a = Eigen::Matrix<double, 8, 8>::Identity();
  a(2, 5) = std::numeric_limits<double>::quiet_NaN();
  const StageMatrix<8, 8> m(a);
  const Eigen::Matrix<double, 8, 1> x = Eigen::Matrix<double, 8, 1>::Ones();
  const Eigen::Matrix<double, 8, 1> y = m.times(x);
  EXPECT_TRUE(std::isnan(y(2)));
  EXPECT_EQ(y(0), 1.0);
  EXPECT_TRUE(std::isnan(m.transpose_times(x)(5)));
  const Eigen::Matrix<double, 8, 8> p = Eigen::Matrix<double, 8, 8>::Ones();
  EXPECT_FALSE(m.left_multiplied(p).allFinite());
}

}  // namespace
}  // namespace sidestep
