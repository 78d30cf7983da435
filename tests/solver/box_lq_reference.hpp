#pragma once
// Reference code for the BoxLqSolver tests (tests/solver/test_box_lq*.cpp), written
// independently of the solver: random instances, the KKT conditions from this file's own
// costate recursion, the condensed dense QP solved by enumerating every active set or by an
// accelerated projected gradient, and the DARE by iterating the Riccati equation.
//
// The suite is split over several files so that its compilation runs in parallel: as one
// file it was the build's longest step (under the sanitizers' flags ~10 min and 10 GB alone).
// The eigen- and LDLT solvers here are dynamic-size, so one instantiation serves every size.

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "dense_box_qp.hpp"
#include "sidestep/solver/box_lq.hpp"

namespace sidestep::box_lq_test {

inline constexpr double kInf = std::numeric_limits<double>::infinity();

// For RecordProperty: std::to_string would print 1e-14 as 0.000000.
inline std::string scientific(double value) {
  char text[32];
  std::snprintf(text, sizeof text, "%.3e", value);
  return text;
}

template <int NX, int NU>
struct Instance {
  using Solver = BoxLqSolver<NX, NU>;
  typename Solver::Problem problem;
  typename Solver::State x0;
  typename Solver::LinearCost linear;
};

template <class Matrix>
Matrix random_gaussian(std::mt19937& rng) {
  std::normal_distribution<double> normal(0.0, 1.0);
  Matrix m;
  for (int i = 0; i < m.rows(); ++i) {
    for (int j = 0; j < m.cols(); ++j) m(i, j) = normal(rng);
  }
  return m;
}

// Symmetric PSD weight M M' / n + floor I; with floor 0 and rank 1 it is singular.
template <int N>
Eigen::Matrix<double, N, N> random_weight(std::mt19937& rng, double floor, bool rank_one) {
  Eigen::Matrix<double, N, N> m = random_gaussian<Eigen::Matrix<double, N, N>>(rng);
  if (rank_one) m.rightCols(N - 1).setZero();
  return m * m.transpose() / N + floor * Eigen::Matrix<double, N, N>::Identity();
}

// The reference code below (spectral radius, DARE) is written for dynamic sizes: one
// instantiation of Eigen's eigen- and LDLT solvers serves every (NX, NU) of this file, which
// under the sanitizers' flags took most of its compile time when instantiated per size.
inline double spectral_radius(const Eigen::MatrixXd& a) {
  return Eigen::EigenSolver<Eigen::MatrixXd>(a, false).eigenvalues().cwiseAbs().maxCoeff();
}

// How A is drawn: a Gaussian matrix rescaled to a spectral radius uniform in 0.6..1.1
// (stable to mildly unstable), or in 1.3..1.9 (strongly unstable: over 25 stages ||A^N||
// reaches ~1e7 and the condensed Hessian ~1e9 or more, so an absolute KKT bound of 1e-8 is
// below what double precision can evaluate even at the exactly rounded optimum; see the
// test that uses it).
enum class Dynamics { Moderate, StronglyUnstable };

// Random A, B, weights, bounds that bind for a state of a few units, and random linear
// terms.
template <int NX, int NU>
Instance<NX, NU> random_instance(std::mt19937& rng, int horizon, Dynamics dynamics = Dynamics::Moderate) {
  using Solver = BoxLqSolver<NX, NU>;
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  Instance<NX, NU> instance;
  auto& p = instance.problem;
  p.horizon = horizon;
  p.a = random_gaussian<typename Solver::StateMatrix>(rng);
  const double radius = dynamics == Dynamics::Moderate ? 0.6 + 0.5 * uniform(rng) : 1.3 + 0.6 * uniform(rng);
  p.a *= radius / spectral_radius(p.a);
  p.b = random_gaussian<typename Solver::InputMatrix>(rng);
  // Drawn one per statement: the order of draws within one call's arguments is unspecified.
  const double q_floor = uniform(rng) < 0.3 ? 0.0 : 0.1;
  const bool q_singular = uniform(rng) < 0.2;
  p.q = random_weight<NX>(rng, q_floor, q_singular);
  p.r = random_weight<NU>(rng, 0.1 + uniform(rng), false);
  p.q_terminal = random_weight<NX>(rng, uniform(rng) < 0.3 ? 0.0 : 0.5, false);
  for (int i = 0; i < NU; ++i) {
    const double kind = uniform(rng);
    if (kind < 0.6) {  // a box around zero
      p.u_min(i) = -(0.05 + uniform(rng));
      p.u_max(i) = 0.05 + uniform(rng);
    } else if (kind < 0.75) {  // a box away from zero
      p.u_min(i) = 0.1 + 0.5 * uniform(rng);
      p.u_max(i) = p.u_min(i) + 0.5 * uniform(rng);
    } else if (kind < 0.85) {  // one-sided
      p.u_min(i) = -kInf;
      p.u_max(i) = 0.2 * uniform(rng);
    } else if (kind < 0.92) {  // a fixed input
      p.u_min(i) = p.u_max(i) = uniform(rng) - 0.5;
    } else {  // no bound
      p.u_min(i) = -kInf;
      p.u_max(i) = kInf;
    }
  }
  instance.x0 = 3.0 * random_gaussian<typename Solver::State>(rng);
  instance.linear.q = random_gaussian<typename Solver::State>(rng);
  instance.linear.r = random_gaussian<typename Solver::Input>(rng);
  instance.linear.q_terminal = random_gaussian<typename Solver::State>(rng);
  return instance;
}

// The KKT conditions of the problem, with this file's own adjoint recursion:
//   lambda_N = Q_N x_N + q_N, lambda_k = Q x_k + q + A' lambda_{k+1}   (stationarity in x)
//   g_k = R u_k + r + B' lambda_{k+1} = mu_lo - mu_hi                  (stationarity in u)
//   mu_lo, mu_hi >= 0, mu_lo (u - u_min) = 0, mu_hi (u_max - u) = 0    (sign, complementarity)
//   u_min <= u <= u_max                                                (primal feasibility)
struct Kkt {
  double stationarity = 0.0;     // |g| off the bounds, wrong-signed multipliers on them
  double primal = 0.0;           // largest bound violation
  double complementarity = 0.0;  // largest |mu * slack|
  int active = 0;                // components on a bound
  int free = 0;                  // components strictly inside
  double worst() const { return std::max({stationarity, primal, complementarity}); }
};

template <int NX, int NU>
Kkt kkt_conditions(const Instance<NX, NU>& in,
                   const std::vector<typename BoxLqSolver<NX, NU>::Input>& u) {
  using Solver = BoxLqSolver<NX, NU>;
  const auto& p = in.problem;
  const int n = p.horizon;
  std::vector<typename Solver::State> x(static_cast<std::size_t>(n + 1));
  x[0] = in.x0;
  for (int k = 0; k < n; ++k) x[k + 1] = p.a * x[k] + p.b * u[k];
  typename Solver::State lambda = p.q_terminal * x[n] + in.linear.q_terminal;
  Kkt kkt;
  for (int k = n - 1; k >= 0; --k) {
    const typename Solver::Input g = p.r * u[k] + in.linear.r + p.b.transpose() * lambda;
    lambda = (p.q * x[k] + in.linear.q + p.a.transpose() * lambda).eval();
    for (int i = 0; i < NU; ++i) {
      const double lo = p.u_min(i), hi = p.u_max(i), ui = u[k](i), gi = g(i);
      kkt.primal = std::max({kkt.primal, lo - ui, ui - hi});
      const double near = 1e-12 * std::max(1.0, std::abs(ui));
      const bool at_lower = ui - lo <= near, at_upper = hi - ui <= near;
      const double mu_lo = std::max(gi, 0.0), mu_hi = std::max(-gi, 0.0);
      double violation = std::abs(gi);
      if (at_lower && at_upper) violation = 0.0;  // fixed input: any sign allowed
      else if (at_lower) violation = std::max(0.0, -gi);
      else if (at_upper) violation = std::max(0.0, gi);
      kkt.stationarity = std::max(kkt.stationarity, violation);
      if (std::isfinite(lo)) kkt.complementarity = std::max(kkt.complementarity, mu_lo * (ui - lo) * (at_upper ? 0.0 : 1.0));
      if (std::isfinite(hi)) kkt.complementarity = std::max(kkt.complementarity, mu_hi * (hi - ui) * (at_lower ? 0.0 : 1.0));
      if (at_lower || at_upper) ++kkt.active;
      else ++kkt.free;
    }
  }
  return kkt;
}

// f(u) summed stage by stage.
template <int NX, int NU>
double objective(const Instance<NX, NU>& in,
                 const std::vector<typename BoxLqSolver<NX, NU>::Input>& u) {
  const auto& p = in.problem;
  typename BoxLqSolver<NX, NU>::State x = in.x0;
  double total = 0.0;
  for (int k = 0; k < p.horizon; ++k) {
    total += 0.5 * x.dot(p.q * x) + in.linear.q.dot(x) + 0.5 * u[k].dot(p.r * u[k]) + in.linear.r.dot(u[k]);
    x = (p.a * x + p.b * u[k]).eval();
  }
  return total + 0.5 * x.dot(p.q_terminal * x) + in.linear.q_terminal.dot(x);
}

// The condensed QP in U = [u_0; ...; u_{N-1}]: f = 1/2 U'HU + c'U + const, built from
// X = [x_1; ...; x_N] = Phi x0 + Gamma U.
using DenseQp = test::DenseBoxQp;

template <int NX, int NU>
DenseQp condense(const Instance<NX, NU>& in) {
  const auto& p = in.problem;
  const int n = p.horizon;
  Eigen::MatrixXd gamma = Eigen::MatrixXd::Zero(n * NX, n * NU);
  Eigen::MatrixXd phi(n * NX, NX);
  Eigen::MatrixXd power = p.a;  // A^(k+1)
  for (int k = 0; k < n; ++k) {
    phi.block(k * NX, 0, NX, NX) = power;
    power = (p.a * power).eval();
    for (int j = 0; j <= k; ++j) {
      Eigen::MatrixXd a_power = Eigen::MatrixXd::Identity(NX, NX);
      for (int m = 0; m < k - j; ++m) a_power = (p.a * a_power).eval();
      gamma.block(k * NX, j * NU, NX, NU) = a_power * p.b;
    }
  }
  Eigen::MatrixXd q_bar = Eigen::MatrixXd::Zero(n * NX, n * NX);
  Eigen::VectorXd q_lin(n * NX);
  Eigen::MatrixXd r_bar = Eigen::MatrixXd::Zero(n * NU, n * NU);
  Eigen::VectorXd r_lin(n * NU);
  for (int k = 0; k < n; ++k) {
    const bool last = k == n - 1;
    q_bar.block(k * NX, k * NX, NX, NX) = last ? p.q_terminal : p.q;
    q_lin.segment(k * NX, NX) = last ? in.linear.q_terminal : in.linear.q;
    r_bar.block(k * NU, k * NU, NU, NU) = p.r;
    r_lin.segment(k * NU, NU) = in.linear.r;
  }
  DenseQp qp;
  qp.hessian = gamma.transpose() * q_bar * gamma + r_bar;
  qp.hessian = 0.5 * (qp.hessian + qp.hessian.transpose()).eval();
  const Eigen::VectorXd free_response = phi * in.x0;
  qp.linear = gamma.transpose() * (q_bar * free_response + q_lin) + r_lin;
  qp.lo.resize(n * NU);
  qp.hi.resize(n * NU);
  for (int k = 0; k < n; ++k) {
    qp.lo.segment(k * NU, NU) = p.u_min;
    qp.hi.segment(k * NU, NU) = p.u_max;
  }
  return qp;
}

// Every assignment of each variable to {lower, free, upper}; the unique one whose
// equality-constrained minimiser is feasible with correctly signed multipliers.
inline Eigen::VectorXd solve_by_enumeration(const DenseQp& qp) {
  const int n = static_cast<int>(qp.linear.size());
  int combinations = 1;
  for (int i = 0; i < n; ++i) combinations *= 3;
  for (int code = 0; code < combinations; ++code) {
    std::vector<int> role(static_cast<std::size_t>(n));  // 0 lower, 1 free, 2 upper
    bool usable = true;
    for (int i = 0, c = code; i < n; ++i, c /= 3) {
      role[i] = c % 3;
      if (role[i] == 0 && !std::isfinite(qp.lo(i))) usable = false;
      if (role[i] == 2 && !std::isfinite(qp.hi(i))) usable = false;
      if (role[i] == 2 && qp.lo(i) == qp.hi(i)) usable = false;  // same as lower
    }
    if (!usable) continue;
    Eigen::VectorXd u = Eigen::VectorXd::Zero(n);
    std::vector<int> free;
    for (int i = 0; i < n; ++i) {
      if (role[i] == 0) u(i) = qp.lo(i);
      else if (role[i] == 2) u(i) = qp.hi(i);
      else free.push_back(i);
    }
    const int nf = static_cast<int>(free.size());
    if (nf > 0) {
      Eigen::MatrixXd h_ff(nf, nf);
      Eigen::VectorXd rhs(nf);
      for (int a = 0; a < nf; ++a) {
        rhs(a) = -qp.linear(free[a]);
        for (int i = 0; i < n; ++i) {
          if (role[i] != 1) rhs(a) -= qp.hessian(free[a], i) * u(i);
        }
        for (int b = 0; b < nf; ++b) h_ff(a, b) = qp.hessian(free[a], free[b]);
      }
      const Eigen::VectorXd u_free = h_ff.ldlt().solve(rhs);
      for (int a = 0; a < nf; ++a) u(free[a]) = u_free(a);
    }
    const Eigen::VectorXd g = qp.hessian * u + qp.linear;
    bool kkt = true;
    for (int i = 0; i < n && kkt; ++i) {
      if (role[i] == 1) kkt = u(i) >= qp.lo(i) - 1e-12 && u(i) <= qp.hi(i) + 1e-12;
      else if (qp.lo(i) == qp.hi(i)) kkt = true;
      else if (role[i] == 0) kkt = g(i) >= -1e-12;
      else kkt = g(i) <= 1e-12;
    }
    if (kkt) return u;
  }
  ADD_FAILURE() << "enumeration found no KKT point";
  return Eigen::VectorXd::Zero(n);
}

// The dense reference solver, to a projected-gradient residual of 1e-13.
inline Eigen::VectorXd solve_by_projected_gradient(const DenseQp& qp, double* residual_out) {
  return test::solve_by_projected_gradient(qp, 400000, residual_out);
}

template <int NX, int NU>
Eigen::VectorXd stacked(const std::vector<Eigen::Matrix<double, NU, 1>>& u) {
  Eigen::VectorXd v(static_cast<Eigen::Index>(u.size()) * NU);
  for (std::size_t k = 0; k < u.size(); ++k) v.segment(static_cast<Eigen::Index>(k) * NU, NU) = u[k];
  return v;
}

// P <- Q + A'PA - A'PB (R + B'PB)^{-1} B'PA to convergence.
inline Eigen::MatrixXd dare_cost(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, const Eigen::MatrixXd& q,
                          const Eigen::MatrixXd& r) {
  Eigen::MatrixXd cost = q;
  for (int iteration = 0; iteration < 100000; ++iteration) {
    const Eigen::MatrixXd h = r + b.transpose() * cost * b;
    const Eigen::MatrixXd g = b.transpose() * cost * a;
    const Eigen::MatrixXd next = q + a.transpose() * cost * a - g.transpose() * h.ldlt().solve(g);
    const double change = (next - cost).cwiseAbs().maxCoeff();
    cost = 0.5 * (next + next.transpose());
    if (change < 1e-15 * std::max(1.0, cost.cwiseAbs().maxCoeff())) break;
  }
  return cost;
}

template <int NX, int NU>
Eigen::Matrix<double, NX, NX> dare_cost(const typename BoxLqSolver<NX, NU>::Problem& p) {
  return dare_cost(p.a, p.b, p.q, p.r);
}

// K = -(R + B'PB)^{-1} B'PA with the DARE's P.
template <int NX, int NU>
Eigen::Matrix<double, NU, NX> dare_gain(const typename BoxLqSolver<NX, NU>::Problem& p) {
  const Eigen::MatrixXd cost = dare_cost(p.a, p.b, p.q, p.r);
  const Eigen::MatrixXd h = p.r + p.b.transpose() * cost * p.b;
  const Eigen::MatrixXd b_cost_a = p.b.transpose() * cost * p.a;
  return -h.ldlt().solve(b_cost_a);
}

}  // namespace sidestep::box_lq_test
