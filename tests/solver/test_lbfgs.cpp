// L-BFGS: on a quadratic with A-conjugate steps, n updates give H = A^{-1} exactly (the
// hereditary property of BFGS); with any steps the newest secant condition H y = s holds;
// the curvature safeguard skips bad pairs; reset() gives H = I; apply_masked() equals the
// dense BFGS recursion of the pairs cut to the free set.

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <algorithm>
#include <random>
#include <vector>

#include "sidestep/solver/lbfgs.hpp"

namespace sidestep {
namespace {

Eigen::MatrixXd random_spd(int n, std::mt19937& rng) {
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  Eigen::MatrixXd m(n, n);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) m(i, j) = uniform(rng);
  }
  return m * m.transpose() + 0.5 * Eigen::MatrixXd::Identity(n, n);
}

Eigen::VectorXd random_vector(int n, std::mt19937& rng) {
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  Eigen::VectorXd v(n);
  for (int i = 0; i < n; ++i) v(i) = uniform(rng);
  return v;
}

/// n directions, pairwise A-conjugate (Gram-Schmidt in the A inner product).
Eigen::MatrixXd conjugate_directions(const Eigen::MatrixXd& a, std::mt19937& rng) {
  const int n = static_cast<int>(a.rows());
  Eigen::MatrixXd s(n, n);
  for (int j = 0; j < n; ++j) {
    Eigen::VectorXd v = random_vector(n, rng);
    for (int i = 0; i < j; ++i) {
      v -= (s.col(i).dot(a * v) / s.col(i).dot(a * s.col(i))) * s.col(i);
    }
    s.col(j) = v;
  }
  return s;
}

TEST(Lbfgs, ReproducesInverseHessianOfQuadraticAfterNConjugateUpdates) {
  std::mt19937 rng(7);
  for (int n : {2, 5, 8}) {
    const Eigen::MatrixXd a = random_spd(n, rng);
    const Eigen::MatrixXd s = conjugate_directions(a, rng);
    Lbfgs lbfgs(n, /*memory=*/10);
    for (int j = 0; j < n; ++j) {
      const Eigen::VectorXd y = a * s.col(j);  // gradient difference of 1/2 z'Az
      ASSERT_TRUE(lbfgs.update(s.col(j), y));
    }
    EXPECT_EQ(lbfgs.num_pairs(), n);
    const Eigen::LLT<Eigen::MatrixXd> llt(a);
    for (int trial = 0; trial < 5; ++trial) {
      const Eigen::VectorXd q = random_vector(n, rng);
      Eigen::VectorXd hq = q;
      lbfgs.apply(hq);
      const Eigen::VectorXd exact = llt.solve(q);
      EXPECT_LT((hq - exact).norm(), 1e-9 * exact.norm()) << "n = " << n;
    }
  }
}

TEST(Lbfgs, SatisfiesNewestSecantConditionAndKeepsOnlyMemoryPairs) {
  std::mt19937 rng(11);
  const int n = 6;
  const int memory = 3;
  const Eigen::MatrixXd a = random_spd(n, rng);
  Lbfgs lbfgs(n, memory);
  Eigen::VectorXd s, y;
  for (int j = 0; j < 7; ++j) {
    s = random_vector(n, rng);
    y = a * s;  // s'y = s'As > 0: always accepted
    ASSERT_TRUE(lbfgs.update(s, y));
  }
  EXPECT_EQ(lbfgs.num_pairs(), memory);
  Eigen::VectorXd hy = y;
  lbfgs.apply(hy);
  EXPECT_LT((hy - s).norm(), 1e-12 * s.norm());
}

TEST(Lbfgs, MatchesDenseBfgsRecursionWithScaledInitialMatrix) {
  // Independent reference: H_{j+1} = V' H_j V + rho s s', V = I - rho y s', from
  // H_0 = (s'y / y'y) I of the newest pair (what the two-loop recursion computes).
  std::mt19937 rng(3);
  const int n = 5;
  const int memory = 4;
  Lbfgs lbfgs(n, memory);
  std::vector<Eigen::VectorXd> steps, differences;
  for (int j = 0; j < memory; ++j) {
    const Eigen::VectorXd s = random_vector(n, rng);
    // y = s + noise keeps s'y > 0 while not coming from any quadratic.
    const Eigen::VectorXd y = s + 0.3 * random_vector(n, rng);
    ASSERT_GT(s.dot(y), 0.0);
    ASSERT_TRUE(lbfgs.update(s, y));
    steps.push_back(s);
    differences.push_back(y);
  }
  const Eigen::VectorXd& s_new = steps.back();
  const Eigen::VectorXd& y_new = differences.back();
  Eigen::MatrixXd h = (s_new.dot(y_new) / y_new.squaredNorm()) * Eigen::MatrixXd::Identity(n, n);
  for (int j = 0; j < memory; ++j) {
    const double rho = 1.0 / steps[j].dot(differences[j]);
    const Eigen::MatrixXd v =
        Eigen::MatrixXd::Identity(n, n) - rho * differences[j] * steps[j].transpose();
    h = v.transpose() * h * v + rho * steps[j] * steps[j].transpose();
  }
  const Eigen::VectorXd q = random_vector(n, rng);
  Eigen::VectorXd hq = q;
  lbfgs.apply(hq);
  EXPECT_LT((hq - h * q).norm(), 1e-12 * (h * q).norm());
}

/// The dense BFGS recursion of the pairs cut to the rows `free` (a compact matrix,
/// |free| x |free|), H0 = (s'y / y'y) I of the newest: the reference of apply_masked.
Eigen::MatrixXd dense_bfgs_cut(const std::vector<Eigen::VectorXd>& steps,
                               const std::vector<Eigen::VectorXd>& differences,
                               const std::vector<int>& free) {
  const int nf = static_cast<int>(free.size());
  std::vector<Eigen::VectorXd> s, y;
  for (std::size_t j = 0; j < steps.size(); ++j) {
    Eigen::VectorXd sj(nf), yj(nf);
    for (int a = 0; a < nf; ++a) {
      sj(a) = steps[j](free[a]);
      yj(a) = differences[j](free[a]);
    }
    s.push_back(sj);
    y.push_back(yj);
  }
  Eigen::MatrixXd h = (s.back().dot(y.back()) / y.back().squaredNorm()) *
                      Eigen::MatrixXd::Identity(nf, nf);
  for (std::size_t j = 0; j < s.size(); ++j) {
    const double rho = 1.0 / s[j].dot(y[j]);
    const Eigen::MatrixXd v = Eigen::MatrixXd::Identity(nf, nf) - rho * y[j] * s[j].transpose();
    h = v.transpose() * h * v + rho * s[j] * s[j].transpose();
  }
  return h;
}

TEST(Lbfgs, ApplyMaskedMatchesDenseBfgsOfPairsCutToFreeSet) {
  std::mt19937 rng(11);
  const int n = 8;
  const int memory = 4;
  Lbfgs lbfgs(n, memory);
  std::vector<Eigen::VectorXd> steps, differences;
  for (int j = 0; j < memory + 2; ++j) {  // the ring buffer wraps
    const Eigen::VectorXd s = random_vector(n, rng);
    const Eigen::VectorXd y = s + 0.2 * random_vector(n, rng).cwiseProduct(s);  // s_i y_i > 0
    ASSERT_TRUE(lbfgs.update(s, y));
    steps.push_back(s);
    differences.push_back(y);
  }
  steps.erase(steps.begin(), steps.begin() + 2);
  differences.erase(differences.begin(), differences.begin() + 2);
  // Few fixed (the cut products are the full ones minus the fixed part) and many fixed
  // (summed over the free ones): both ways of computing them.
  for (const std::vector<int>& fixed : {std::vector<int>{1, 6}, std::vector<int>{0, 2, 3, 5, 7}}) {
    std::vector<int> free;
    for (int i = 0; i < n; ++i) {
      if (std::find(fixed.begin(), fixed.end(), i) == fixed.end()) free.push_back(i);
    }
    const Eigen::MatrixXd h = dense_bfgs_cut(steps, differences, free);
    const Eigen::VectorXd q = random_vector(n, rng);
    Eigen::VectorXd q_free(free.size());
    for (std::size_t a = 0; a < free.size(); ++a) q_free(a) = q(free[a]);
    const Eigen::VectorXd expected = h * q_free;
    Eigen::VectorXd hq = q;
    ASSERT_TRUE(lbfgs.apply_masked(hq, fixed, free));
    for (const int i : fixed) EXPECT_EQ(hq(i), 0.0);
    for (std::size_t a = 0; a < free.size(); ++a) {
      EXPECT_NEAR(hq(free[a]), expected(a), 1e-12 * expected.norm()) << fixed.size();
    }
  }
  // The cut pairs are cached while J stays the same: a new pair, then J alternating, must
  // still match the reference of the pairs held at each call.
  const std::vector<int> fixed_a{1, 6}, fixed_b{0, 2, 3, 5, 7};
  for (const std::vector<int>* fixed : {&fixed_a, &fixed_a, &fixed_b, &fixed_a, &fixed_b}) {
    const Eigen::VectorXd s_new = random_vector(n, rng);
    const Eigen::VectorXd y_new = s_new + 0.2 * random_vector(n, rng).cwiseProduct(s_new);
    ASSERT_TRUE(lbfgs.update(s_new, y_new));
    steps.erase(steps.begin());
    differences.erase(differences.begin());
    steps.push_back(s_new);
    differences.push_back(y_new);
    for (int repeat = 0; repeat < 2; ++repeat) {  // the second call reuses the whole cut
      std::vector<int> free;
      for (int i = 0; i < n; ++i) {
        if (std::find(fixed->begin(), fixed->end(), i) == fixed->end()) free.push_back(i);
      }
      const Eigen::MatrixXd h = dense_bfgs_cut(steps, differences, free);
      const Eigen::VectorXd q = random_vector(n, rng);
      Eigen::VectorXd q_free(free.size());
      for (std::size_t a = 0; a < free.size(); ++a) q_free(a) = q(free[a]);
      const Eigen::VectorXd expected = h * q_free;
      Eigen::VectorXd hq = q;
      ASSERT_TRUE(lbfgs.apply_masked(hq, *fixed, free));
      for (std::size_t a = 0; a < free.size(); ++a) {
        EXPECT_NEAR(hq(free[a]), expected(a), 1e-12 * expected.norm());
      }
    }
  }
  // Nothing fixed: apply_masked is apply.
  std::vector<int> all(n);
  for (int i = 0; i < n; ++i) all[i] = i;
  const Eigen::VectorXd q = random_vector(n, rng);
  Eigen::VectorXd masked = q, plain = q;
  ASSERT_TRUE(lbfgs.apply_masked(masked, {}, all));
  lbfgs.apply(plain);
  EXPECT_LT((masked - plain).norm(), 1e-14 * plain.norm());
}

TEST(Lbfgs, ApplyMaskedSkipsPairsWhoseCutCurvatureFails) {
  const int n = 3;
  Lbfgs lbfgs(n, 3);
  // s'y = 2 - 1 = 1 > 0 in full, but cut to J = {1, 2} the curvature is -1.
  const Eigen::Vector3d s_bad(1.0, 1.0, 0.0), y_bad(2.0, -1.0, 0.0);
  const Eigen::Vector3d s_good(0.0, 1.0, 1.0), y_good(0.0, 2.0, 1.0);
  ASSERT_TRUE(lbfgs.update(s_good, y_good));
  ASSERT_TRUE(lbfgs.update(s_bad, y_bad));
  const std::vector<int> fixed{0}, free{1, 2};
  const Eigen::MatrixXd h = dense_bfgs_cut({s_good}, {y_good}, free);  // the bad pair skipped
  Eigen::VectorXd hq = Eigen::Vector3d(5.0, 0.3, -0.7);
  ASSERT_TRUE(lbfgs.apply_masked(hq, fixed, free));
  const Eigen::Vector2d expected = h * Eigen::Vector2d(0.3, -0.7);
  EXPECT_EQ(hq(0), 0.0);
  EXPECT_NEAR(hq(1), expected(0), 1e-14);
  EXPECT_NEAR(hq(2), expected(1), 1e-14);
  // Cut to J = {0} neither pair has curvature: no direction.
  Eigen::VectorXd q = Eigen::Vector3d(1.0, 2.0, 3.0);
  lbfgs.reset();
  ASSERT_TRUE(lbfgs.update(s_good, y_good));
  EXPECT_FALSE(lbfgs.apply_masked(q, std::vector<int>{1, 2}, std::vector<int>{0}));
}

TEST(Lbfgs, CurvatureSafeguardSkipsPairsWithSmallOrNegativeCurvature) {
  const int n = 3;
  Lbfgs lbfgs(n, 5, /*curvature_epsilon=*/1e-8);
  const Eigen::Vector3d s(1.0, 0.0, 0.0);
  EXPECT_FALSE(lbfgs.update(s, -s));                           // s'y < 0
  EXPECT_FALSE(lbfgs.update(s, Eigen::Vector3d(0, 1, 0)));     // s'y = 0
  EXPECT_FALSE(lbfgs.update(s, Eigen::Vector3d(1e-9, 1, 0)));  // s'y = 1e-9 <= 1e-8 |s||y|
  EXPECT_FALSE(lbfgs.update(s, Eigen::Vector3d(NAN, 1, 0)));
  EXPECT_EQ(lbfgs.num_pairs(), 0);
  EXPECT_TRUE(lbfgs.update(s, Eigen::Vector3d(1e-7, 1, 0)));  // 1e-7 > 1e-8 * sqrt(1 + 1e-14)
  EXPECT_EQ(lbfgs.num_pairs(), 1);
}

TEST(Lbfgs, ResetGivesIdentity) {
  std::mt19937 rng(5);
  const int n = 4;
  Lbfgs lbfgs(n, 3);
  ASSERT_TRUE(lbfgs.update(random_vector(n, rng).cwiseAbs(), random_vector(n, rng).cwiseAbs()));
  const Eigen::VectorXd q = random_vector(n, rng);
  Eigen::VectorXd hq = q;
  lbfgs.apply(hq);
  EXPECT_GT((hq - q).norm(), 1e-6);
  lbfgs.reset();
  EXPECT_EQ(lbfgs.num_pairs(), 0);
  hq = q;
  lbfgs.apply(hq);
  EXPECT_EQ(hq, q);
}

TEST(Lbfgs, RejectsNegativeSizesAtSetup) {
  EXPECT_THROW(Lbfgs(-1, 3), std::invalid_argument);
  EXPECT_THROW(Lbfgs(3, -1), std::invalid_argument);
  EXPECT_THROW(Lbfgs(3, 3, -1.0), std::invalid_argument);
}

}  // namespace
}  // namespace sidestep
