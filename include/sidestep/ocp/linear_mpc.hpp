#pragma once
// Linear MPC for the double integrator (SPEC 1, seed section II). At every step it solves
//
//   minimise  sum_{k=0}^{N-1} [ qp ||p_k - p*||^2 + qv ||v_k||^2 + r ||u_k||^2 ]
//             + qN ||p_N - p*||^2 + qvN ||v_N||^2
//   s.t.      x_{k+1} = A x_k + B u_k,  u_min <= u_k <= u_max
//
// exactly (to a KKT residual of 1e-10) at every step, warm-started from the previous
// solution shifted by one stage. In the solver's 1/2 form Q = 2 diag(qp I, qv I),
// R = 2 r I, Q_N = 2 diag(qN I, qvN I), q = -2 qp [p*; 0], q_N = -2 qN [p*; 0], r = 0
// (u_ref = 0 for this model); the constant is dropped. With r = 0 the solver adds
// kBoxLqInputRegularisation to R (see box_lq.hpp).
//
// Why this QP method (BoxLqSolver: an active-set method whose steps are Riccati sweeps,
// with projected-Newton steps that change many bounds at once; box_lq.hpp says more):
// - The QP has a stage-wise (banded) structure and only box constraints on the inputs.
//   Eliminating the states leaves a box-constrained QP in the inputs alone, so every
//   iterate is feasible and the bounds hold exactly, even for a solve cut short.
// - Each step is one Riccati recursion over the free inputs, O(N (nx^3 + nu^3)): linear in
//   the horizon, where a condensed dense QP costs O((N nu)^3) per factorisation and a
//   sparse interior-point or ADMM method (OSQP) reaches the answer only to a tolerance
//   after tens of iterations. An active-set method ends at the exact optimum (the KKT
//   residual is rounding), which the tests check to 1e-8.
// - The closed loop changes the active set slowly, and the shifted previous solution
//   brings it along: a step typically takes one or two Riccati sweeps, and the solver's
//   cached factorisation is reused for the stages whose free set did not change.

#include <Eigen/Core>
#include <vector>

#include "sidestep/io/scenario.hpp"
#include "sidestep/model/discrete_model.hpp"
#include "sidestep/model/double_integrator.hpp"
#include "sidestep/solver/box_lq.hpp"
#include "sidestep/solver/status.hpp"

namespace sidestep {

struct LinearMpcParams {
  int horizon = 8;                            ///< N, input stages, >= 1
  double sample_time = 0.2;                   ///< ts (s), > 0
  Integrator integrator = Integrator::Euler;  ///< Euler (the seed's) or Exact (ZOH)
  CostWeights weights{};                      ///< qp, qv, r, qN, qvN, each finite and >= 0
  Eigen::Vector3d input_min{-0.7349, -1.9760, -0.0755};  ///< u_min (m/s^2), the seed's
  Eigen::Vector3d input_max{0.7349, 1.9760, 0.0755};     ///< u_max (m/s^2), >= u_min
  double tolerance = 1e-10;   ///< KKT residual (see BoxLqParams), finite and >= 0
  int max_iterations = 500;   ///< solver iterations per solve, >= 1 (see BoxLqParams)
};

class LinearMpc {
 public:
  using State = DoubleIntegrator::State;  // [p (m), v (m/s)]
  using Input = DoubleIntegrator::Input;  // a (m/s^2)
  using Qp = BoxLqSolver<DoubleIntegrator::kNx, DoubleIntegrator::kNu>;

  /// Throws std::invalid_argument on bad params (horizon < 1, ts <= 0, Rk4, negative or
  /// non-finite weights, crossed or non-finite bounds, bad tolerance or iteration budget).
  explicit LinearMpc(const LinearMpcParams& params);

  struct Result {
    /// u_0 of the plan (m/s^2), always within the bounds. On Fallback it is P(0), the
    /// input nearest to zero acceleration.
    Input u = Input::Zero();
    /// The QP's status; Fallback when the solver's answer was unusable (non-finite state or
    /// target), in which case the warm start is forgotten.
    SolverStatus status = SolverStatus::Converged;
    int iterations = 0;         ///< Newton steps of this solve
    double kkt_residual = 0.0;  ///< ||u - P(u - grad J)||_inf of the plan
  };

  /// One MPC step from state x0 towards the position target (m). Allocation-free, never
  /// throws; warm-starts from the previous solve shifted by one stage.
  Result solve(const State& x0, const Eigen::Vector3d& target);

  /// Forget the warm start: the next solve starts cold from u_k = P(0).
  void reset();

  /// The last plan: inputs u_0..u_{N-1} (N) and predicted states x_0..x_N (N + 1). Not
  /// meaningful after a Fallback.
  const std::vector<Input>& planned_inputs() const { return qp_.inputs(); }
  const std::vector<State>& planned_states() const { return qp_.states(); }

  const LinearMpcParams& params() const { return params_; }
  const DiscreteModel<DoubleIntegrator>& model() const { return model_; }
  /// The QP's fixed data (A, B, Q, R, Q_N, bounds), for inspection and tests.
  const Qp::Problem& qp_problem() const { return qp_.problem(); }

 private:
  LinearMpcParams params_;
  DiscreteModel<DoubleIntegrator> model_;
  Qp qp_;
  bool warm_ = false;  // qp_ holds a solution to shift
};

}  // namespace sidestep
