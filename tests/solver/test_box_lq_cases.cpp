// BoxLqSolver against active-set enumeration and a dense projected gradient on constrained
// instances (time-invariant and time-varying with cross terms, affine dynamics and the
// proximal term), and its errors: crossed bounds, invalid setup data, a non-finite state.
// References: box_lq_reference.hpp.

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

#include "box_lq_reference.hpp"
#include "sidestep/solver/box_lq.hpp"

namespace sidestep {
namespace {

using namespace box_lq_test;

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
  for (double tolerance : {0.0, -1.0, std::nan(""), kInf}) {
    params = BoxLqParams{};
    params.interior_tolerance = tolerance;
    EXPECT_THROW((Solver{good, params}), std::invalid_argument) << tolerance;
  }
  params = BoxLqParams{};
  params.max_interior_iterations = 0;
  EXPECT_THROW((Solver{good, params}), std::invalid_argument);
  for (double fraction : {-0.1, 1.0, std::nan("")}) {
    params = BoxLqParams{};
    params.release_fraction = fraction;
    EXPECT_THROW((Solver{good, params}), std::invalid_argument) << fraction;
  }
  params = BoxLqParams{};
  params.release_fraction = 0.0;
  EXPECT_NO_THROW((Solver{good, params}));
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
