#include "sidestep/sim/controller_factory.hpp"

#include <stdexcept>
#include <vector>

#include "sidestep/ocp/linear_mpc.hpp"
#include "sidestep/ocp/nmpc.hpp"

namespace sidestep {
namespace {

// The linear MPC behind the Controller interface. It knows no obstacles: the loader only
// allows it for the double integrator, and obstacles in such a scenario are ignored by it
// (they are still logged and scored).
class LinearMpcController final : public Controller<DoubleIntegrator> {
 public:
  using Controller<DoubleIntegrator>::step;

  explicit LinearMpcController(const LinearMpcParams& params) : mpc_(params) {
    predicted_.resize(static_cast<std::size_t>(params.horizon + 1));
  }

  ControlCommand step(const State& x, double /*t*/, const Eigen::Vector3d& target,
                      std::span<const Sphere> /*obstacles*/) override {
    const LinearMpc::Result result = mpc_.solve(x, target);
    const std::vector<State>& states = mpc_.planned_states();
    for (std::size_t k = 0; k < predicted_.size() && k < states.size(); ++k) {
      predicted_[k] = states[k].head<3>();
    }
    ControlCommand command;
    command.u = result.u;
    command.status = result.status;
    command.iterations = result.iterations;
    command.predicted_positions = predicted_;
    return command;
  }

  void reset() override { mpc_.reset(); }

 private:
  LinearMpc mpc_;
  std::vector<Eigen::Vector3d> predicted_;  // (N + 1) positions (m)
};

}  // namespace

NmpcParams nmpc_params(const Scenario& s) {
  NmpcParams p;
  p.horizon = s.controller.horizon;
  p.sample_time = s.dt;
  p.integrator = s.controller.integrator;
  p.weights = s.controller.weights;
  p.input_min = s.controller.input_min;
  p.input_max = s.controller.input_max;
  p.safety_margin = s.safety_margin;
  p.max_obstacles = static_cast<int>(s.obstacles.size());
  p.tolerance = s.controller.solver.tolerance;
  p.max_iterations = s.controller.solver.max_iterations;
  p.time_limit = s.controller.solver.time_limit;
  p.method = s.controller.solver.method == SolverMethod::Panoc ? InnerMethod::Panoc
                                                                : InnerMethod::GaussNewton;
  return p;
}

template <>
std::unique_ptr<Controller<DoubleIntegrator>> make_controller<DoubleIntegrator>(const Scenario& s) {
  if (s.controller.type == ControllerKind::LinearMpc) {
    LinearMpcParams p;
    p.horizon = s.controller.horizon;
    p.sample_time = s.dt;
    p.integrator = s.controller.integrator;
    p.weights = s.controller.weights;
    p.input_min = s.controller.input_min;
    p.input_max = s.controller.input_max;
    return std::make_unique<LinearMpcController>(p);
  }
  return std::make_unique<Nmpc<DoubleIntegrator>>(DoubleIntegrator{}, nmpc_params(s));
}

template <>
std::unique_ptr<Controller<ThrustAttitude>> make_controller<ThrustAttitude>(const Scenario& s) {
  if (s.controller.type == ControllerKind::LinearMpc) {
    throw std::invalid_argument("linear_mpc needs the double_integrator model");
  }
  return std::make_unique<Nmpc<ThrustAttitude>>(ThrustAttitude{}, nmpc_params(s));
}

}  // namespace sidestep
