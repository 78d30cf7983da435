// BoxLqSolver against references written here: the KKT conditions computed with this file's
// own costate recursion, a dense condensed Hessian solved by Eigen's LDLT, the DARE gain
// from iterating the Riccati equation, an enumeration of all active sets and a dense
// accelerated projected gradient.

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "sidestep/solver/box_lq.hpp"

namespace sidestep {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// For RecordProperty: std::to_string would print 1e-14 as 0.000000.
std::string scientific(double value) {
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

template <int N>
double spectral_radius(const Eigen::Matrix<double, N, N>& a) {
  return Eigen::EigenSolver<Eigen::Matrix<double, N, N>>(a, false).eigenvalues().cwiseAbs().maxCoeff();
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
  p.a *= radius / spectral_radius<NX>(p.a);
  p.b = random_gaussian<typename Solver::InputMatrix>(rng);
  p.q = random_weight<NX>(rng, uniform(rng) < 0.3 ? 0.0 : 0.1, uniform(rng) < 0.2);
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
struct DenseQp {
  Eigen::MatrixXd hessian;
  Eigen::VectorXd linear;
  Eigen::VectorXd lo, hi;
};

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
Eigen::VectorXd solve_by_enumeration(const DenseQp& qp) {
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

Eigen::VectorXd project(const DenseQp& qp, const Eigen::VectorXd& u) {
  return u.cwiseMax(qp.lo).cwiseMin(qp.hi);
}

// FISTA with adaptive restart on the dense QP, to a projected-gradient residual of 1e-13.
Eigen::VectorXd solve_by_projected_gradient(const DenseQp& qp, double* residual_out) {
  const double lipschitz =
      Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(qp.hessian).eigenvalues().maxCoeff();
  const double step = 1.0 / lipschitz;
  Eigen::VectorXd u = project(qp, Eigen::VectorXd::Zero(qp.linear.size()));
  Eigen::VectorXd y = u;
  double t = 1.0;
  double residual = kInf;
  for (int iteration = 0; iteration < 400000; ++iteration) {
    const Eigen::VectorXd u_next = project(qp, y - step * (qp.hessian * y + qp.linear));
    const double t_next = 0.5 * (1.0 + std::sqrt(1.0 + 4.0 * t * t));
    if ((y - u_next).dot(u_next - u) > 0.0) {  // restart when momentum points uphill
      y = u_next;
      t = 1.0;
    } else {
      y = u_next + ((t - 1.0) / t_next) * (u_next - u);
      t = t_next;
    }
    u = u_next;
    residual = (u - project(qp, u - (qp.hessian * u + qp.linear))).cwiseAbs().maxCoeff();
    if (residual < 1e-13) break;
  }
  *residual_out = residual;
  return u;
}

template <int NX, int NU>
Eigen::VectorXd stacked(const std::vector<Eigen::Matrix<double, NU, 1>>& u) {
  Eigen::VectorXd v(static_cast<Eigen::Index>(u.size()) * NU);
  for (std::size_t k = 0; k < u.size(); ++k) v.segment(static_cast<Eigen::Index>(k) * NU, NU) = u[k];
  return v;
}

struct RandomSummary {
  int instances = 0;
  int unstable = 0;  // spectral radius of A > 1
  int with_active_bounds = 0;
  int with_free_components = 0;
  double worst_kkt = 0.0;
  int max_iterations = 0;
};

template <int NX, int NU>
void check_random_instances(unsigned seed, int count, RandomSummary& summary) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> horizon(1, 25);
  for (int trial = 0; trial < count; ++trial) {
    const Instance<NX, NU> in = random_instance<NX, NU>(rng, horizon(rng));
    BoxLqSolver<NX, NU> solver(in.problem);
    const BoxLqStats stats = solver.solve(in.x0, in.linear);
    ASSERT_EQ(stats.status, SolverStatus::Converged) << "trial " << trial;
    const Kkt kkt = kkt_conditions(in, solver.inputs());
    EXPECT_LE(kkt.worst(), 1e-8) << "trial " << trial << " stationarity " << kkt.stationarity
                                 << " complementarity " << kkt.complementarity;
    // (d) the bounds hold exactly, not to a tolerance.
    EXPECT_EQ(kkt.primal, 0.0) << "trial " << trial;
    EXPECT_LE(stats.kkt_residual, 1e-10);
    ++summary.instances;
    summary.unstable += spectral_radius<NX>(in.problem.a) > 1.0 ? 1 : 0;
    summary.with_active_bounds += kkt.active > 0 ? 1 : 0;
    summary.with_free_components += kkt.free > 0 ? 1 : 0;
    summary.worst_kkt = std::max(summary.worst_kkt, kkt.worst());
    summary.max_iterations = std::max(summary.max_iterations, stats.iterations);
  }
}

TEST(BoxLq, RandomInstancesSatisfyKktConditionsWithinOneEMinusEight) {
  RandomSummary summary;
  check_random_instances<6, 3>(1, 150, summary);
  check_random_instances<4, 2>(2, 150, summary);
  check_random_instances<3, 1>(3, 100, summary);
  check_random_instances<8, 4>(4, 60, summary);
  EXPECT_EQ(summary.instances, 460);
  // The instances exercise both bound-active and free components.
  EXPECT_GE(summary.with_active_bounds, summary.instances * 9 / 10);
  EXPECT_GE(summary.with_free_components, summary.instances * 8 / 10);
  // ... and open-loop unstable systems (spectral radius up to 1.1).
  EXPECT_GE(summary.unstable, summary.instances / 10);
  RecordProperty("worst_kkt", scientific(summary.worst_kkt));
  RecordProperty("max_iterations", summary.max_iterations);
}

// Strongly unstable A (spectral radius 1.3..1.9) over up to 25 stages: the condensed
// Hessian H reaches norms of 1e9..1e14, and a gradient evaluated in double precision carries
// an error of order eps ||H|| |u| even at the exact optimum rounded to double (measured on
// one such instance with ||H|| = 1.7e9: the long-double optimum, rounded, has this file's
// KKT residual 4e-7). The solver must still converge (no crawl to the iteration limit) and
// reach that floor, up to a small multiple: 5e-14 ||H|| |u| (worst measured 1.0e-14).
template <int NX, int NU>
void check_unstable_instances(unsigned seed, int count, int& ill_conditioned, double& worst_relative) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> horizon(1, 25);
  for (int trial = 0; trial < count; ++trial) {
    const Instance<NX, NU> in = random_instance<NX, NU>(rng, horizon(rng), Dynamics::StronglyUnstable);
    BoxLqSolver<NX, NU> solver(in.problem);
    const BoxLqStats stats = solver.solve(in.x0, in.linear);
    ASSERT_EQ(stats.status, SolverStatus::Converged) << "seed " << seed << " trial " << trial;
    const double hessian_norm = condense(in).hessian.cwiseAbs().maxCoeff();
    const double input_size = std::max(1.0, stacked<NX, NU>(solver.inputs()).cwiseAbs().maxCoeff());
    const Kkt kkt = kkt_conditions(in, solver.inputs());
    EXPECT_LE(kkt.worst(), std::max(1e-8, 5e-14 * hessian_norm * input_size))
        << "seed " << seed << " trial " << trial << " ||H|| " << hessian_norm;
    EXPECT_EQ(kkt.primal, 0.0);
    ill_conditioned += hessian_norm > 1e7 ? 1 : 0;
    worst_relative = std::max(worst_relative, kkt.worst() / (hessian_norm * input_size));
  }
}

TEST(BoxLq, StronglyUnstableInstancesConvergeToTheRoundingFloor) {
  int ill_conditioned = 0;
  double worst_relative = 0.0;
  check_unstable_instances<6, 3>(1, 150, ill_conditioned, worst_relative);
  check_unstable_instances<4, 2>(2, 150, ill_conditioned, worst_relative);
  EXPECT_GE(ill_conditioned, 80) << "the instances must be badly conditioned (102 of 300)";
  RecordProperty("worst_kkt_over_hessian_norm", scientific(worst_relative));
}

// P <- Q + A'PA - A'PB (R + B'PB)^{-1} B'PA to convergence.
template <int NX, int NU>
Eigen::Matrix<double, NX, NX> dare_cost(const typename BoxLqSolver<NX, NU>::Problem& p) {
  Eigen::Matrix<double, NX, NX> cost = p.q;
  for (int iteration = 0; iteration < 100000; ++iteration) {
    const Eigen::Matrix<double, NU, NU> h = p.r + p.b.transpose() * cost * p.b;
    const Eigen::Matrix<double, NU, NX> g = p.b.transpose() * cost * p.a;
    const Eigen::Matrix<double, NX, NX> next =
        p.q + p.a.transpose() * cost * p.a - g.transpose() * h.ldlt().solve(g);
    const double change = (next - cost).cwiseAbs().maxCoeff();
    cost = 0.5 * (next + next.transpose());
    if (change < 1e-15 * std::max(1.0, cost.cwiseAbs().maxCoeff())) break;
  }
  return cost;
}

// K = -(R + B'PB)^{-1} B'PA with the DARE's P.
template <int NX, int NU>
Eigen::Matrix<double, NU, NX> dare_gain(const typename BoxLqSolver<NX, NU>::Problem& p) {
  const Eigen::Matrix<double, NX, NX> cost = dare_cost<NX, NU>(p);
  const Eigen::Matrix<double, NU, NU> h = p.r + p.b.transpose() * cost * p.b;
  return -h.ldlt().solve(p.b.transpose() * cost * p.a);
}

// u_0 is linear in x0 with zero linear terms and inactive bounds: column j of the first
// gain is u_0 for x0 = e_j.
template <int NX, int NU>
Eigen::Matrix<double, NU, NX> first_gain(BoxLqSolver<NX, NU>& solver) {
  Eigen::Matrix<double, NU, NX> gain;
  for (int j = 0; j < NX; ++j) {
    solver.cold_start();
    const BoxLqStats stats = solver.solve(BoxLqSolver<NX, NU>::State::Unit(j), {});
    EXPECT_EQ(stats.status, SolverStatus::Converged);
    gain.col(j) = solver.inputs().front();
  }
  return gain;
}

TEST(BoxLq, LongHorizonFirstGainMatchesTheDareLqrGain) {
  {
    // The double integrator at ts = 0.2 (Euler) with the seed's unit weights.
    BoxLqSolver<6, 3>::Problem p;
    p.horizon = 300;
    p.a.setIdentity();
    p.a.topRightCorner<3, 3>() = 0.2 * Eigen::Matrix3d::Identity();
    p.b.setZero();
    p.b.bottomRows<3>() = 0.2 * Eigen::Matrix3d::Identity();
    p.q = 2.0 * BoxLqSolver<6, 3>::StateMatrix::Identity();
    p.r = 2.0 * Eigen::Matrix3d::Identity();
    p.q_terminal = p.q;
    BoxLqSolver<6, 3> solver(p);
    const Eigen::Matrix<double, 3, 6> lqr = dare_gain<6, 3>(p);
    EXPECT_LE((first_gain(solver) - lqr).cwiseAbs().maxCoeff(), 1e-8);
  }
  {
    // A random open-loop unstable system.
    std::mt19937 rng(5);
    BoxLqSolver<4, 2>::Problem p;
    p.horizon = 400;
    p.a = random_gaussian<Eigen::Matrix4d>(rng) * (1.2 / 2.0);
    p.b = random_gaussian<Eigen::Matrix<double, 4, 2>>(rng);
    p.q = random_weight<4>(rng, 0.1, false);
    p.r = random_weight<2>(rng, 0.1, false);
    p.q_terminal = Eigen::Matrix4d::Zero();
    BoxLqSolver<4, 2> solver(p);
    const Eigen::Matrix<double, 2, 4> lqr = dare_gain<4, 2>(p);
    EXPECT_LE((first_gain(solver) - lqr).cwiseAbs().maxCoeff(), 1e-8 * std::max(1.0, lqr.cwiseAbs().maxCoeff()));
  }
}

TEST(BoxLq, ConstrainedTinyInstancesMatchActiveSetEnumeration) {
  std::mt19937 rng(21);
  int with_active = 0;
  for (int trial = 0; trial < 40; ++trial) {
    // 2 states, 2 inputs, N <= 4: at most 8 variables, 3^8 active sets.
    const Instance<2, 2> in = random_instance<2, 2>(rng, 1 + trial % 4);
    const Eigen::VectorXd reference = solve_by_enumeration(condense(in));
    BoxLqSolver<2, 2> solver(in.problem);
    ASSERT_EQ(solver.solve(in.x0, in.linear).status, SolverStatus::Converged);
    const Eigen::VectorXd u = stacked<2, 2>(solver.inputs());
    EXPECT_LE((u - reference).cwiseAbs().maxCoeff(), 1e-7) << "trial " << trial;
    with_active += kkt_conditions(in, solver.inputs()).active > 0 ? 1 : 0;
  }
  EXPECT_GE(with_active, 30);
}

TEST(BoxLq, ConstrainedInstancesMatchDenseAcceleratedProjectedGradient) {
  std::mt19937 rng(31);
  for (int trial = 0; trial < 20; ++trial) {
    const Instance<6, 3> in = random_instance<6, 3>(rng, 4 + trial % 8);
    double reference_residual = kInf;
    const Eigen::VectorXd reference = solve_by_projected_gradient(condense(in), &reference_residual);
    ASSERT_LE(reference_residual, 1e-11) << "the reference did not converge, trial " << trial;
    BoxLqSolver<6, 3> solver(in.problem);
    ASSERT_EQ(solver.solve(in.x0, in.linear).status, SolverStatus::Converged);
    const Eigen::VectorXd u = stacked<6, 3>(solver.inputs());
    EXPECT_LE((u - reference).cwiseAbs().maxCoeff(), 1e-7) << "trial " << trial;
  }
}

// A receding-horizon sequence: x0 moves by the first input of each solution.
//
// Not asserted per step: with these random problems (terminal weight unrelated to the
// cost-to-go, random linear terms) the optimal plan is not time-consistent, so even at a
// steady state the shifted plan is far from the new optimum (KKT residual ~5 where the
// solution's is 1e-15) and sits on a different face; an active-set method needs as many
// iterations as the face changes it must make, and from that guess it can need one more
// than from P(0) (21 of 200 steps here). What holds: the same answer, and fewer or equal
// iterations over the sequence. When the shift is right (the next test) it is one step.
TEST(BoxLq, ShiftedWarmStartGivesTheSameAnswerInNoMoreIterationsOverASequence) {
  std::mt19937 rng(41);
  int warm_total = 0, cold_total = 0;
  for (int sequence = 0; sequence < 10; ++sequence) {
    const Instance<6, 3> in = random_instance<6, 3>(rng, 15);
    BoxLqSolver<6, 3> warm(in.problem), cold(in.problem);
    Eigen::Matrix<double, 6, 1> x = in.x0;
    for (int step = 0; step < 20; ++step) {
      if (step > 0) warm.shift_warm_start();
      cold.cold_start();
      const BoxLqStats warm_stats = warm.solve(x, in.linear);
      const BoxLqStats cold_stats = cold.solve(x, in.linear);
      ASSERT_EQ(warm_stats.status, SolverStatus::Converged);
      ASSERT_EQ(cold_stats.status, SolverStatus::Converged);
      const Eigen::VectorXd difference = stacked<6, 3>(warm.inputs()) - stacked<6, 3>(cold.inputs());
      EXPECT_LE(difference.cwiseAbs().maxCoeff(), 1e-9) << "sequence " << sequence << " step " << step;
      warm_total += warm_stats.iterations;
      cold_total += cold_stats.iterations;
      x = (in.problem.a * x + in.problem.b * warm.inputs().front()).eval();
    }
  }
  EXPECT_LE(warm_total, cold_total);
  RecordProperty("warm_iterations", warm_total);
  RecordProperty("cold_iterations", cold_total);
}

// With the DARE solution P as terminal weight (and no linear terms) the shift is exact:
// if the last input of plan j and the LQR input K x_N at its final state are inside the
// box, plan j+1 is plan j's tail followed by K x_N (the principle of optimality, since
// x'Px is the unconstrained cost-to-go and a lower bound of the constrained one). The
// shifted guess then differs from the optimum only in a free component of the last stage
// and sits on the optimal face: one Newton step lands on the optimum.
TEST(BoxLq, ShiftedWarmStartWithTheLqrTerminalWeightTakesOneNewtonStep) {
  // The double integrator at ts = 0.2 (Euler) with tight acceleration bounds.
  BoxLqSolver<6, 3>::Problem p;
  p.horizon = 20;
  p.a.setIdentity();
  p.a.topRightCorner<3, 3>() = 0.2 * Eigen::Matrix3d::Identity();
  p.b.setZero();
  p.b.bottomRows<3>() = 0.2 * Eigen::Matrix3d::Identity();
  p.q = 2.0 * BoxLqSolver<6, 3>::StateMatrix::Identity();
  p.r = 2.0 * Eigen::Matrix3d::Identity();
  p.q_terminal = dare_cost<6, 3>(p);
  p.u_min = Eigen::Vector3d(-0.3, -0.5, -0.2);
  p.u_max = Eigen::Vector3d(0.3, 0.5, 0.2);
  const Eigen::Matrix<double, 3, 6> lqr = dare_gain<6, 3>(p);
  BoxLqSolver<6, 3> warm(p), cold(p);
  Eigen::Matrix<double, 6, 1> x;
  x << 6.0, 3.0, 5.0, 0.6, 0.7, 0.4;
  int exact_shifts = 0, cold_needed_more = 0;
  bool shift_is_exact = false;
  for (int step = 0; step < 150; ++step) {
    if (step > 0) warm.shift_warm_start();
    cold.cold_start();
    const BoxLqStats warm_stats = warm.solve(x, {});
    const BoxLqStats cold_stats = cold.solve(x, {});
    ASSERT_EQ(warm_stats.status, SolverStatus::Converged);
    ASSERT_EQ(cold_stats.status, SolverStatus::Converged);
    EXPECT_LE((stacked<6, 3>(warm.inputs()) - stacked<6, 3>(cold.inputs())).cwiseAbs().maxCoeff(), 1e-9);
    if (shift_is_exact) {
      ++exact_shifts;
      EXPECT_LE(warm_stats.iterations, 1) << "step " << step;
      cold_needed_more += cold_stats.iterations > 1 ? 1 : 0;
    }
    const Eigen::Vector3d last = warm.inputs().back();
    const Eigen::Vector3d next = lqr * warm.states().back();
    auto inside = [&](const Eigen::Vector3d& u) {
      return (u.array() > p.u_min.array()).all() && (u.array() < p.u_max.array()).all();
    };
    shift_is_exact = inside(last) && inside(next);
    x = (p.a * x + p.b * warm.inputs().front()).eval();
  }
  EXPECT_GE(exact_shifts, 80);  // 104 of 150
  EXPECT_GE(cold_needed_more, 10) << "the bounds must be active in some of these plans";
}

TEST(BoxLq, WarmStartFromTheSolutionConvergesWithoutANewtonStep) {
  std::mt19937 rng(43);
  const Instance<6, 3> in = random_instance<6, 3>(rng, 12);
  BoxLqSolver<6, 3> solver(in.problem);
  ASSERT_EQ(solver.solve(in.x0, in.linear).status, SolverStatus::Converged);
  const std::vector<Eigen::Vector3d> solution = solver.inputs();
  BoxLqSolver<6, 3> other(in.problem);
  other.warm_start(solution);
  const BoxLqStats stats = other.solve(in.x0, in.linear);
  EXPECT_EQ(stats.status, SolverStatus::Converged);
  EXPECT_EQ(stats.iterations, 0);
  EXPECT_EQ((stacked<6, 3>(other.inputs())), (stacked<6, 3>(solution)));
}

TEST(BoxLq, SingularInputWeightIsRegularisedAndSolvedExactly) {
  std::mt19937 rng(51);
  for (int trial = 0; trial < 10; ++trial) {
    Instance<4, 2> in = random_instance<4, 2>(rng, 6);
    in.problem.r.setZero();
    in.linear.r.setZero();
    BoxLqSolver<4, 2> solver(in.problem);
    EXPECT_TRUE(solver.input_weight_regularised());
    EXPECT_EQ(solver.problem().r, kBoxLqInputRegularisation * Eigen::Matrix2d::Identity());
    ASSERT_EQ(solver.solve(in.x0, in.linear).status, SolverStatus::Converged);
    in.problem.r = solver.problem().r;  // the problem actually solved
    EXPECT_LE(kkt_conditions(in, solver.inputs()).worst(), 1e-8);
  }
}

TEST(BoxLq, BudgetOfOneNewtonStepReturnsAFeasibleImprovedIterate) {
  std::mt19937 rng(61);
  int cut_short = 0;
  for (int trial = 0; trial < 20; ++trial) {
    const Instance<6, 3> in = random_instance<6, 3>(rng, 20);
    BoxLqParams params;
    params.max_iterations = 1;
    BoxLqSolver<6, 3> solver(in.problem, params);
    const BoxLqStats stats = solver.solve(in.x0, in.linear);
    if (stats.status != SolverStatus::MaxIterations) continue;
    ++cut_short;
    EXPECT_EQ(stats.iterations, 1);
    EXPECT_EQ(kkt_conditions(in, solver.inputs()).primal, 0.0);
    // Better than the cold start P(0), no better than the optimum.
    const std::vector<Eigen::Vector3d> cold(static_cast<std::size_t>(in.problem.horizon),
                                            Eigen::Vector3d::Zero().cwiseMax(in.problem.u_min).cwiseMin(in.problem.u_max));
    EXPECT_NEAR(stats.cost, objective(in, solver.inputs()), 1e-9 * std::max(1.0, std::abs(stats.cost)));
    EXPECT_LT(stats.cost, objective(in, cold));
    BoxLqSolver<6, 3> full(in.problem);
    const BoxLqStats optimum = full.solve(in.x0, in.linear);
    EXPECT_GE(stats.cost, optimum.cost - 1e-12 * std::abs(optimum.cost));
  }
  EXPECT_GE(cut_short, 5);
}

TEST(BoxLq, CrossedBoundsThrowAtSetupAndMakeASolveInfeasibleWhenSetLater) {
  BoxLqSolver<2, 1>::Problem p;
  p.horizon = 3;
  p.b << 0.0, 1.0;
  p.u_min << 1.0;
  p.u_max << -1.0;
  EXPECT_THROW((BoxLqSolver<2, 1>{p}), std::invalid_argument);
  p.u_min << -1.0;
  p.u_max << 1.0;
  BoxLqSolver<2, 1> solver(p);
  solver.set_input_bounds(Eigen::Matrix<double, 1, 1>(0.5), Eigen::Matrix<double, 1, 1>(0.25));
  EXPECT_EQ(solver.solve(Eigen::Vector2d(1.0, 0.0), {}).status, SolverStatus::Infeasible);
  solver.set_input_bounds(Eigen::Matrix<double, 1, 1>(-0.25), Eigen::Matrix<double, 1, 1>(0.25));
  EXPECT_EQ(solver.solve(Eigen::Vector2d(1.0, 0.0), {}).status, SolverStatus::Converged);
  EXPECT_LE(std::abs(solver.inputs().front()(0)), 0.25);
}

TEST(BoxLq, InvalidSetupDataThrows) {
  using Solver = BoxLqSolver<2, 1>;
  Solver::Problem good;
  good.b << 0.0, 1.0;
  auto bad = good;
  bad.horizon = 0;
  EXPECT_THROW(Solver{bad}, std::invalid_argument);
  bad = good;
  bad.q(0, 1) = 0.5;  // not symmetric
  EXPECT_THROW(Solver{bad}, std::invalid_argument);
  bad = good;
  bad.q_terminal(1, 1) = -1.0;  // indefinite
  EXPECT_THROW(Solver{bad}, std::invalid_argument);
  bad = good;
  bad.a(0, 0) = std::nan("");
  EXPECT_THROW(Solver{bad}, std::invalid_argument);
  bad = good;
  bad.u_min(0) = kInf;
  EXPECT_THROW(Solver{bad}, std::invalid_argument);
  BoxLqParams params;
  params.max_iterations = 0;
  EXPECT_THROW((Solver{good, params}), std::invalid_argument);
  EXPECT_NO_THROW(Solver{good});
}

TEST(BoxLq, NonFiniteInitialStateReturnsNotFiniteWithoutThrowing) {
  BoxLqSolver<2, 1>::Problem p;
  p.horizon = 5;
  p.b << 0.0, 1.0;
  p.u_min << -1.0;
  p.u_max << 1.0;
  BoxLqSolver<2, 1> solver(p);
  EXPECT_EQ(solver.solve(Eigen::Vector2d(std::nan(""), 0.0), {}).status, SolverStatus::NotFinite);
  // The next finite solve is unaffected.
  EXPECT_EQ(solver.solve(Eigen::Vector2d(1.0, 0.0), {}).status, SolverStatus::Converged);
}

}  // namespace
}  // namespace sidestep

namespace sidestep {
namespace {

// ---- time-varying stages, cross terms, affine dynamics and the proximal term ----

template <int NX, int NU>
struct TimeVaryingInstance {
  using Solver = BoxLqSolver<NX, NU>;
  int horizon = 3;
  std::vector<typename Solver::StateMatrix> a, q;
  std::vector<typename Solver::InputMatrix> b;
  std::vector<typename Solver::State> c, q_linear;
  std::vector<typename Solver::GainMatrix> s;
  std::vector<typename Solver::InputWeight> r;
  std::vector<typename Solver::Input> r_linear, center;
  typename Solver::StateMatrix q_terminal;
  typename Solver::State q_terminal_linear, x0;
  typename Solver::Input u_min, u_max;
  double proximal = 0.0;

  // The objective, simulated directly (the reference).
  double objective(const Eigen::VectorXd& z) const {
    typename Solver::State x = x0;
    double f = 0.0;
    for (int k = 0; k < horizon; ++k) {
      const typename Solver::Input u = z.segment<NU>(NU * k);
      f += 0.5 * x.dot(q[k] * x) + u.dot(s[k] * x) + 0.5 * u.dot(r[k] * u) + q_linear[k].dot(x) +
           r_linear[k].dot(u) + 0.5 * proximal * (u - center[k]).squaredNorm();
      x = a[k] * x + b[k] * u + c[k];
    }
    return f + 0.5 * x.dot(q_terminal * x) + q_terminal_linear.dot(x);
  }
};

template <int NX, int NU>
TimeVaryingInstance<NX, NU> random_time_varying(std::mt19937& rng, int horizon) {
  TimeVaryingInstance<NX, NU> in;
  in.horizon = horizon;
  using Joint = Eigen::Matrix<double, NX + NU, NX + NU>;
  for (int k = 0; k < horizon; ++k) {
    in.a.push_back(Eigen::Matrix<double, NX, NX>::Identity() +
                   0.3 * random_gaussian<Eigen::Matrix<double, NX, NX>>(rng));
    in.b.push_back(random_gaussian<Eigen::Matrix<double, NX, NU>>(rng));
    in.c.push_back(random_gaussian<Eigen::Matrix<double, NX, 1>>(rng));
    // A PSD stage Hessian [Q S'; S R] with a coupling S.
    const Joint l = random_gaussian<Joint>(rng);
    Joint h = l * l.transpose();
    h.template bottomRightCorner<NU, NU>() += 0.2 * Eigen::Matrix<double, NU, NU>::Identity();
    in.q.push_back(h.template topLeftCorner<NX, NX>());
    in.s.push_back(h.template bottomLeftCorner<NU, NX>());
    in.r.push_back(h.template bottomRightCorner<NU, NU>());
    in.q_linear.push_back(random_gaussian<Eigen::Matrix<double, NX, 1>>(rng));
    in.r_linear.push_back(random_gaussian<Eigen::Matrix<double, NU, 1>>(rng));
    in.center.push_back(random_gaussian<Eigen::Matrix<double, NU, 1>>(rng));
  }
  in.q_terminal = random_weight<NX>(rng, 0.1, false);
  in.q_terminal_linear = random_gaussian<Eigen::Matrix<double, NX, 1>>(rng);
  in.x0 = random_gaussian<Eigen::Matrix<double, NX, 1>>(rng);
  in.u_min = -0.4 * Eigen::Matrix<double, NU, 1>::Ones();
  in.u_max = 0.5 * Eigen::Matrix<double, NU, 1>::Ones();
  in.proximal = std::uniform_real_distribution<double>(0.0, 1.0)(rng);
  return in;
}

// The condensed QP by probing the (quadratic) reference objective: exact up to rounding.
template <int NX, int NU>
DenseQp probe(const TimeVaryingInstance<NX, NU>& in) {
  const int n = NU * in.horizon;
  const Eigen::VectorXd zero = Eigen::VectorXd::Zero(n);
  const double f0 = in.objective(zero);
  DenseQp qp;
  qp.hessian.resize(n, n);
  qp.linear.resize(n);
  for (int i = 0; i < n; ++i) {
    const Eigen::VectorXd ei = Eigen::VectorXd::Unit(n, i);
    qp.linear(i) = 0.5 * (in.objective(ei) - in.objective(-ei));
    for (int j = 0; j < n; ++j) {
      const Eigen::VectorXd ej = Eigen::VectorXd::Unit(n, j);
      qp.hessian(i, j) = in.objective(ei + ej) - in.objective(ei) - in.objective(ej) + f0;
    }
  }
  qp.hessian = 0.5 * (qp.hessian + qp.hessian.transpose()).eval();
  qp.lo = in.u_min.replicate(in.horizon, 1);
  qp.hi = in.u_max.replicate(in.horizon, 1);
  return qp;
}

// set_stage (with S, R_k, c_k), set_terminal and set_proximal solve the QP they describe:
// the result equals the dense QP's solution found by enumerating the active sets.
TEST(BoxLq, TimeVaryingStagesWithCrossTermsMatchActiveSetEnumeration) {
  std::mt19937 rng(2024);
  constexpr int NX = 3, NU = 2;
  double worst = 0.0;
  int with_active = 0;
  for (int trial = 0; trial < 40; ++trial) {
    const auto in = random_time_varying<NX, NU>(rng, 3);
    typename BoxLqSolver<NX, NU>::Problem p;
    p.horizon = in.horizon;
    p.u_min = in.u_min;
    p.u_max = in.u_max;
    BoxLqSolver<NX, NU> solver(p);
    for (int k = 0; k < in.horizon; ++k) {
      solver.set_stage(k, in.a[k], in.b[k], in.c[k], in.q[k], in.s[k], in.r[k], in.q_linear[k],
                       in.r_linear[k]);
    }
    solver.set_terminal(in.q_terminal, in.q_terminal_linear);
    solver.set_proximal(in.proximal, in.center);
    // Twice: the second solve starts from the first's answer and cached factorisation.
    for (int repeat = 0; repeat < 2; ++repeat) {
      const BoxLqStats stats = solver.solve(in.x0);
      ASSERT_EQ(stats.status, SolverStatus::Converged);
      const DenseQp qp = probe(in);
      const Eigen::VectorXd expected = solve_by_enumeration(qp);
      const Eigen::VectorXd u = stacked<NX, NU>(solver.inputs());
      worst = std::max(worst, (u - expected).cwiseAbs().maxCoeff());
      EXPECT_LE((u - expected).cwiseAbs().maxCoeff(), 1e-8) << "trial " << trial;
      EXPECT_NEAR(stats.cost, in.objective(u), 1e-9 * (1.0 + std::abs(stats.cost)));
      if (repeat == 0 && ((expected.array() == qp.lo.array()) ||
                          (expected.array() == qp.hi.array())).any()) {
        ++with_active;
      }
    }
  }
  EXPECT_GE(with_active, 10) << "the bounds must bind in many instances";
  RecordProperty("worst_difference", scientific(worst));
}

}  // namespace
}  // namespace sidestep
