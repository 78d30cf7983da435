#include "sidestep/ocp/linear_mpc.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include "sidestep/model/checks.hpp"

namespace sidestep {
namespace {

using Qp = LinearMpc::Qp;

void require(bool condition, const std::string& message) {
  if (!condition) throw std::invalid_argument("linear_mpc: " + message);
}

const LinearMpcParams& validated(const LinearMpcParams& p) {
  require(p.horizon >= 1, "horizon must be >= 1");
  require(finite_positive(p.sample_time), "sample_time must be > 0");
  require(p.integrator == Integrator::Euler || p.integrator == Integrator::Exact,
          "integrator must be euler or exact (for this linear model rk4 is the exact hold)");
  const CostWeights& w = p.weights;
  require(finite_nonnegative(w.position) && finite_nonnegative(w.velocity) &&
              finite_nonnegative(w.input) && finite_nonnegative(w.terminal_position) &&
              finite_nonnegative(w.terminal_velocity),
          "weights must be finite and >= 0");
  require(p.input_min.allFinite() && p.input_max.allFinite(), "input bounds must be finite");
  require((p.input_min.array() <= p.input_max.array()).all(),
          "crossed input bounds (input_min > input_max)");
  require(finite_nonnegative(p.tolerance), "tolerance must be >= 0");
  require(p.max_iterations >= 1, "max_iterations must be >= 1");
  return p;
}

// diag(position I3, velocity I3) (1 per m^2 and per (m/s)^2).
DoubleIntegrator::StateMatrix block_weight(double position, double velocity) {
  DoubleIntegrator::State diagonal;
  diagonal << position, position, position, velocity, velocity, velocity;
  return diagonal.asDiagonal();
}

Qp::Problem make_qp_problem(const LinearMpcParams& p, const DiscreteModel<DoubleIntegrator>& model) {
  Qp::Problem problem;
  problem.horizon = p.horizon;
  // The model is linear: the Jacobians at any point are the discrete A and B.
  DoubleIntegrator::State next;
  model.step_with_jacobians(DoubleIntegrator::State::Zero(), DoubleIntegrator::Input::Zero(),
                            next, problem.a, problem.b);
  const CostWeights& w = p.weights;
  problem.q = 2.0 * block_weight(w.position, w.velocity);
  problem.r = 2.0 * w.input * Qp::InputWeight::Identity();
  problem.q_terminal = 2.0 * block_weight(w.terminal_position, w.terminal_velocity);
  problem.u_min = p.input_min;
  problem.u_max = p.input_max;
  return problem;
}

Qp::Params make_qp_params(const LinearMpcParams& p) {
  Qp::Params params;
  params.tolerance = p.tolerance;
  params.max_iterations = p.max_iterations;
  return params;
}

}  // namespace

LinearMpc::LinearMpc(const LinearMpcParams& params)
    : params_(validated(params)),
      model_(DoubleIntegrator{}, params_.integrator, params_.sample_time),
      qp_(make_qp_problem(params_, model_), make_qp_params(params_)) {}

LinearMpc::Result LinearMpc::solve(const State& x0, const Eigen::Vector3d& target) {
  if (warm_) {
    qp_.shift_warm_start();
  } else {
    qp_.cold_start();
  }
  // Linear terms of qp ||p - p*||^2 = 1/2 p'(2 qp I)p - 2 qp p*'p + const.
  Qp::LinearCost linear;
  linear.q.head<3>() = -2.0 * params_.weights.position * target;
  linear.q.tail<3>().setZero();
  linear.q_terminal.head<3>() = -2.0 * params_.weights.terminal_position * target;
  linear.q_terminal.tail<3>().setZero();
  linear.r.setZero();

  const Qp::Stats stats = qp_.solve(x0, linear);
  Result result;
  result.iterations = stats.iterations;
  result.kkt_residual = stats.kkt_residual;
  if (stats.status == SolverStatus::NotFinite || stats.status == SolverStatus::Infeasible) {
    // Infeasible cannot happen (the bounds are validated at setup); NotFinite means x0 or
    // the target was not finite. Command the feasible input nearest to zero acceleration.
    result.u = Input::Zero().cwiseMax(params_.input_min).cwiseMin(params_.input_max);
    result.status = SolverStatus::Fallback;
    warm_ = false;
    return result;
  }
  // Converged, or MaxIterations with a feasible plan that improved on the warm start.
  result.u = qp_.inputs().front();
  result.status = stats.status;
  warm_ = true;
  return result;
}

void LinearMpc::reset() {
  warm_ = false;
  qp_.cold_start();
}

}  // namespace sidestep
