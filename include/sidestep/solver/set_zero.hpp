#pragma once
// Zeroing a small fixed-size matrix without a memset call.
//
// Why: GCC 12 at -O3 turns the zeroing loop of an Eigen fixed-size matrix of more than a few
// packets (m.setZero(), Matrix::Zero(): an 8 x 8 cost-to-go, a 3 x 8 cross weight) into a
// call to memset, which costs more than the 2 to 16 vector stores it replaces when it is made
// per stage of a Riccati sweep or of a model write. Assigning a zero column at a time keeps
// the stores inline. Measured on the seed's static replay at N = 20 (callgrind, one replay):
// memset ran 83 M of its 2.04 G instructions before StageMatrix stopped clearing its products
// (stage_matrix.hpp has the wall times) and NmpcProblem's model writes used these, 1 M after;
// the replay's memcpy calls (9.7 M, from the copies the model write's zeroed-then-assigned Q
// made) went too. For column-major matrices (Eigen's default); a row-major one is zeroed
// correctly, with strided stores.
//
// Header-only; nothing allocates, nothing throws.

#include <Eigen/Core>

namespace sidestep {

/// m = 0 for a matrix with a fixed number of rows, one column at a time.
template <class Derived>
inline void set_zero(Eigen::MatrixBase<Derived>& m) noexcept {
  static_assert(Derived::RowsAtCompileTime != Eigen::Dynamic, "for fixed-size columns");
  using Column = Eigen::Matrix<typename Derived::Scalar, Derived::RowsAtCompileTime, 1>;
  for (Eigen::Index j = 0; j < m.cols(); ++j) m.col(j) = Column::Zero();
}

/// A zero matrix of a fixed-size type, made as set_zero does.
template <class Matrix>
inline Matrix zeros() noexcept {
  static_assert(Matrix::ColsAtCompileTime != Eigen::Dynamic, "for fixed-size matrices");
  Matrix m;
  set_zero(m);
  return m;
}

}  // namespace sidestep
