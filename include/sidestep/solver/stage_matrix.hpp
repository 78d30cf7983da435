#pragma once
// A small fixed-size matrix kept both dense and as a list of its non-zero entries, for the
// stage Jacobians A_k, B_k of an optimal control problem, which are mostly zeros: the
// thrust-attitude model's 8 x 8 A has 16 non-zeros (an identity-like diagonal, the
// position-velocity coupling and the attitude-to-acceleration block), its 8 x 3 B five.
// The Riccati recursion multiplies them with dense cost-to-go matrices at every stage
// (P A, (P A)'A, P B, B'(P B), (P A)'B); over the entry list these cost nnz column (or
// row) updates instead of a dense product's Rows x Cols of them, a third to a quarter of
// the work for these models. Products with a vector are dense (see times()).
//
// Why not Eigen::SparseMatrix: it allocates on assignment and its kernels are made for
// large matrices; here the storage is a fixed array and a product is one short loop. A
// matrix with more non-zeros than a third of its entries is multiplied densely (with
// lazyProduct: see box_lq.hpp for why not operator*). Non-finite entries are kept as
// non-zeros, so a NaN propagates exactly as in the dense product.
//
// A sparse product is built one result column at a time from that column's entries, the
// first one assigned, so that each column's sum stays in registers and nothing clears the
// result first: out.setZero() on an 8 x 8 result compiles to a memset call (GCC 12, -O3; see
// solver/set_zero.hpp), two per Riccati stage. Against clearing and then adding entry by
// entry (with the NMPC's model writes rid of their memset calls too, set_zero.hpp), the
// median NMPC step fell from 193 to 181 us on the seed's static replay at N = 20 and from 246
// to 217 us on the dynamic one (bench/bench_nmpc.cpp, rows replay/static-obstacle N=20 and
// replay/dynamic-obstacle N=20; the median of 6 interleaved runs, which varied by up to 15 %,
// so the static 6 % is within one run's noise, 2026-12-14); memset's 83 M of the static
// replay's 2.04 G instructions went (callgrind). The results are the same up to the sign of
// a zero (0 + (-0) was +0, now -0; equal, and harmless in later sums): the sums are taken in
// the same order.
//
// The entry list is kept while it covers the matrix: assign() rebuilds it only when the new
// matrix has a non-zero (or a NaN or infinity) where the list has no entry, and the products
// read the values from the dense copy, so that a matrix with the same structure as the last
// one (the NMPC writes each stage's Jacobians again at every Gauss-Newton iterate, with the
// same structure) costs a copy and one vectorised test instead of a branch per entry. Entries
// of the list that have become zero then add exact zeros. Why: the per-entry scan was ~5 % of
// the NMPC's instructions. On the seed's dynamic-obstacle replay at N = 20 (callgrind, no
// clock, the same recorded states): 5.35 G -> 5.04 G instructions (-5.8 %), the model writes
// (NmpcProblem::rewrite_model with the QP's set_stage) 0.58 G -> 0.30 G, the same iterations.
//
// Header-only; nothing allocates, nothing throws.

#include <Eigen/Core>
#include <array>
#include <cstdint>

namespace sidestep {

template <int Rows, int Cols>
class StageMatrix {
  static_assert(Rows >= 1 && Cols >= 1 && Rows <= 127 && Cols <= 127, "sizes out of range");

 public:
  using Dense = Eigen::Matrix<double, Rows, Cols>;
  using ColumnVector = Eigen::Matrix<double, Rows, 1>;
  using RowVector = Eigen::Matrix<double, Cols, 1>;

  StageMatrix() noexcept { assign(Dense::Zero()); }
  explicit StageMatrix(const Dense& m) noexcept { assign(m); }

  /// Stores m; its entry list (column by column) is rebuilt unless the current one covers
  /// m's non-zeros (see the header).
  void assign(const Dense& m) noexcept {
    dense_ = m;
    // |m| is zero wherever the list has no entry; NaN or infinity anywhere gives NaN: rebuilt.
    if ((m.array().abs() * outside_.array()).sum() == 0.0) return;
    count_ = 0;
    for (int j = 0; j < Cols; ++j) {
      column_start_[static_cast<std::size_t>(j)] = static_cast<std::int16_t>(count_);
      for (int i = 0; i < Rows; ++i) {
        const bool listed = m(i, j) != 0.0;  // true for NaN: kept
        outside_(i, j) = listed ? 0.0 : 1.0;
        if (listed) {
          entries_[static_cast<std::size_t>(count_++)] = {static_cast<std::int8_t>(i),
                                                          static_cast<std::int16_t>(j * Rows + i)};
        }
      }
    }
    column_start_[static_cast<std::size_t>(Cols)] = static_cast<std::int16_t>(count_);
    sparse_ = 3 * count_ <= Rows * Cols;
  }

  const Dense& dense() const noexcept { return dense_; }
  /// Entries in the list: the non-zeros of the matrix it was built for, which include the
  /// current matrix's (see the header).
  int non_zeros() const noexcept { return count_; }

  /// M x. Always dense: with SSE2 a fixed-size matrix-vector product costs about Cols
  /// (Rows / 2 + 2) instructions, the entry loop about 10 per non-zero (callgrind: ~85
  /// against ~160 for the NMPC's 8 x 8 A with 16 non-zeros), so the list pays off only for
  /// the matrix products below, whose entries update whole columns.
  ColumnVector times(const RowVector& x) const noexcept { return dense_.lazyProduct(x); }

  /// M' x (dense, as times()).
  RowVector transpose_times(const ColumnVector& x) const noexcept {
    return dense_.transpose().lazyProduct(x);
  }

  /// P M, for P with Rows columns.
  template <int R>
  Eigen::Matrix<double, R, Cols> left_multiplied(const Eigen::Matrix<double, R, Rows>& p) const noexcept {
    Eigen::Matrix<double, R, Cols> out;  // one return path, so it is built in place
    if (sparse_) {
      // Column by column, each column's sum kept in registers and its first term assigned:
      // no zeroing pass over the result (see the header).
      for (int j = 0; j < Cols; ++j) {
        combine_entries(j, out.col(j), [&p](int row) { return p.col(row); });
      }
    } else {
      out = p.lazyProduct(dense_);
    }
    return out;
  }

  /// M' N, for N with Rows rows.
  template <int C>
  Eigen::Matrix<double, Cols, C> transpose_multiplied(const Eigen::Matrix<double, Rows, C>& n) const noexcept {
    Eigen::Matrix<double, Cols, C> out;  // one return path, so it is built in place
    if (sparse_) {
      for (int j = 0; j < Cols; ++j) {  // row j of the result from column j of M
        combine_entries(j, out.row(j), [&n](int row) { return n.row(row); });
      }
    } else {
      out = dense_.transpose().lazyProduct(n);
    }
    return out;
  }

 private:
  struct Entry {
    std::int8_t row = 0;
    std::int16_t index = 0;  // of the value in dense_ (column-major)
  };

  const Entry& entry(int e) const noexcept { return entries_[static_cast<std::size_t>(e)]; }
  double value(const Entry& entry) const noexcept { return dense_.data()[entry.index]; }

  /// dst = sum over column j's entries of value * term(row): the first term assigned, the
  /// rest added (dst is zeroed only when the column has no entry). dst is a block of the
  /// result (a column or a row), term(row) the matching column or row of the other factor.
  template <class Dst, class Term>
  void combine_entries(int j, Dst dst, const Term& term) const noexcept {
    const int begin = column_start_[static_cast<std::size_t>(j)];
    const int end = column_start_[static_cast<std::size_t>(j) + 1];
    if (begin == end) {
      dst.setZero();
      return;
    }
    dst = value(entry(begin)) * term(entry(begin).row);
    for (int e = begin + 1; e < end; ++e) dst += value(entry(e)) * term(entry(e).row);
  }

  Dense dense_;
  /// 1 where the list has no entry, 0 where it has one (all ones: the empty list, which
  /// covers the zero matrix the constructor assigns first).
  Dense outside_ = Dense::Ones();
  /// The listed positions in column-major order; column j's are entries_[column_start_[j]]
  /// up to entries_[column_start_[j + 1]].
  std::array<Entry, static_cast<std::size_t>(Rows) * Cols> entries_{};
  std::array<std::int16_t, static_cast<std::size_t>(Cols) + 1> column_start_{};
  int count_ = 0;
  bool sparse_ = true;
};

}  // namespace sidestep
