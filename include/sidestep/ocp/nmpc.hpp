#pragma once
// The nonlinear MPC (SPEC 1, seed sections III-IV) behind the Controller interface: at every
// sample time it solves the single-shooting OCP of NmpcProblem with the augmented
// Lagrangian method around PANOC (AlmSolver), so that every predicted stage keeps out of
// every (moving) sphere inflated by the safety radius, to the solver tolerance.
//
// One step:
//   1. x0, p* and the obstacles (each stage k sees c_j(t + k ts)) go into the problem;
//   2. warm start: the previous inputs shifted by one stage (the last one repeated), and
//      the ALM multipliers shifted the same way when the sphere set has the same size; on
//      the first step (or after reset()) the inputs start at hover, clipped to the box;
//   3. the ALM solves within solver.time_limit and solver.max_iterations;
//   4. u_0 of the plan is applied. If the solve produced non-finite values (or the state
//      or target are not finite) the controller answers Fallback with the shifted previous
//      plan (hover on the first step) and forgets the multipliers, so that it never
//      warm-starts from a failed iterate.
//
// Everything is sized in the constructor; step() allocates nothing and never throws.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <span>
#include <stdexcept>
#include <vector>

#include "sidestep/io/scenario.hpp"
#include "sidestep/model/discrete_model.hpp"
#include "sidestep/model/sphere.hpp"
#include "sidestep/ocp/controller.hpp"
#include "sidestep/ocp/nmpc_problem.hpp"
#include "sidestep/solver/alm.hpp"
#include "sidestep/solver/status.hpp"

namespace sidestep {

struct NmpcParams {
  int horizon = 20;                           ///< N, >= 1
  double sample_time = 0.05;                  ///< ts (s), > 0
  Integrator integrator = Integrator::Euler;  ///< prediction integrator
  CostWeights weights{};
  Eigen::Vector3d input_min{5.0, -0.35, -0.35};  ///< u_min
  Eigen::Vector3d input_max{13.5, 0.35, 0.35};   ///< u_max
  double safety_margin = 0.5;  ///< r_s (m), >= 0
  int max_obstacles = 0;       ///< spheres a step can take (the first ones passed), >= 0
  /// PANOC fixed-point residual (the KKT stationarity residual), > 0.
  double tolerance = 1e-5;
  /// Obstacle constraint violation accepted, in the constraint's units (m^2): 1e-4 m^2 on a
  /// keep-out radius of 2.5 m is 0.02 mm inside the shell.
  double constraint_tolerance = 1e-4;
  int max_iterations = 500;  ///< PANOC iterations per step, over all ALM rounds
  double time_limit = 0.05;  ///< wall-clock budget per step (s)
  /// The ALM's inner solver: Gauss-Newton with a Riccati QP (few iterations) or PANOC.
  InnerMethod method = InnerMethod::GaussNewton;
  /// The ALM's schedule and PANOC's inner settings; its tolerances, budgets and clock are
  /// overridden by the fields above.
  AlmParams alm{};
};

template <ContinuousModel Model>
class Nmpc final : public Controller<Model> {
 public:
  using State = typename Model::State;
  using Input = typename Model::Input;
  using Problem = NmpcProblem<Model>;
  static constexpr int kNu = Model::kNu;

  /// Throws std::invalid_argument on bad params (see NmpcProblem, AlmParams).
  Nmpc(const Model& model, const NmpcParams& params)
      : params_(params),
        problem_(DiscreteModel<Model>(model, params.integrator, params.sample_time),
                 params.horizon, params.weights, params.input_min, params.input_max,
                 params.max_obstacles),
        solver_(problem_.num_variables(), problem_.max_constraints(), alm_params(params)) {
    if (!(params.safety_margin >= 0.0) || !std::isfinite(params.safety_margin)) {
      throw std::invalid_argument("NmpcParams.safety_margin must be finite and >= 0");
    }
    const int n = problem_.num_variables();
    hover_ = model.hover_input().cwiseMax(params.input_min).cwiseMin(params.input_max);
    inputs_.resize(n);
    previous_.resize(n);
    constraint_values_.resize(problem_.max_constraints());
    predicted_.assign(static_cast<std::size_t>(params.horizon + 1), Eigen::Vector3d::Zero());
    reset();
  }

  ControlCommand step(const State& x, double t, const Eigen::Vector3d& target,
                      std::span<const Sphere> obstacles) override {
    if (!target.allFinite()) return solve(x, t, obstacles, false);
    problem_.set_reference(target);
    return solve(x, t, obstacles, true);
  }

  /// Per-stage references p*_0..p*_N (N + 1 points; another count falls back to the last
  /// point as a single target).
  ControlCommand step(const State& x, double t, std::span<const Eigen::Vector3d> references,
                      std::span<const Sphere> obstacles) override {
    if (references.empty()) return solve(x, t, obstacles, false);
    bool finite = true;
    for (const Eigen::Vector3d& p : references) finite = finite && p.allFinite();
    if (!finite) return solve(x, t, obstacles, false);
    if (static_cast<int>(references.size()) == params_.horizon + 1) {
      problem_.set_references(references);
    } else {
      problem_.set_reference(references.back());
    }
    return solve(x, t, obstacles, true);
  }

 private:
  /// One solve with the references already set (unless !references_finite).
  ControlCommand solve(const State& x, double t, std::span<const Sphere> obstacles,
                       bool references_finite) {
    const int previous_spheres = problem_.num_spheres();
    if (warm_) {
      problem_.shift_inputs(inputs_);
    }
    previous_ = inputs_;  // the plan to fall back on: shifted, or hover when cold

    ControlCommand command;
    if (!x.allFinite() || !references_finite || !std::isfinite(t)) {
      return fallback(command);
    }
    problem_.set_initial_state(x);
    const int spheres = problem_.set_obstacles(obstacles, t, params_.safety_margin);
    if (warm_ && spheres == previous_spheres && spheres > 0) {
      problem_.shift_multipliers(solver_.multipliers());
    } else if (spheres != previous_spheres) {
      solver_.reset();
    }

    last_stats_ = solver_.solve(problem_, inputs_);
    command.status = last_stats_.status;
    command.iterations = last_stats_.inner_iterations;
    if (last_stats_.status == SolverStatus::NotFinite ||
        last_stats_.status == SolverStatus::Infeasible || !inputs_.allFinite()) {
      return fallback(command);
    }
    warm_ = true;
    command.u = inputs_.template head<kNu>();
    command.constraint_violation = record_plan();
    command.predicted_positions = predicted_;
    return command;
  }


 public:
  /// The prediction model adds this acceleration (m/s^2) from the next step on, and the
  /// input reference becomes the hover input that cancels it. Only models with
  /// `params.external_acceleration` take it; non-finite values are ignored.
  void set_external_acceleration(const Eigen::Vector3d& acceleration) override {
    if constexpr (requires(Model m) { m.params.external_acceleration; }) {
      if (!acceleration.allFinite()) return;
      Model model = problem_.model().model();
      model.params.external_acceleration = acceleration;
      problem_.set_model(model);
    }
  }

  /// Cold start: hover inputs, zero multipliers, initial penalty.
  void reset() override {
    for (int k = 0; k < params_.horizon; ++k) inputs_.template segment<kNu>(kNu * k) = hover_;
    solver_.reset();
    warm_ = false;
  }

  const NmpcParams& params() const { return params_; }
  /// Statistics of the last solve (status, ALM rounds, residual, violation, penalty, time).
  const AlmStats& last_stats() const { return last_stats_; }
  /// The last plan u_0..u_{N-1}, stacked (nu N).
  const Eigen::VectorXd& planned_inputs() const { return inputs_; }
  /// The problem as last set up (x0, references, obstacles), e.g. for a benchmark replay.
  const Problem& problem() const { return problem_; }

 private:
  static AlmParams alm_params(const NmpcParams& p) {
    AlmParams alm = p.alm;
    alm.tolerance = p.tolerance;
    alm.constraint_tolerance = p.constraint_tolerance;
    alm.max_inner_iterations = p.max_iterations;
    alm.time_limit = p.time_limit;
    alm.method = p.method;
    // Newton's method converges fast near a solution: solving each round to the final
    // tolerance costs an iteration or two, where a loose first round would cost a whole
    // extra round when no constraint is active (most steps).
    if (p.method == InnerMethod::GaussNewton) alm.initial_inner_tolerance = p.tolerance;
    return alm;
  }

  /// Rolls the plan out once more (the ALM's last evaluation may be a trial point), copies
  /// the predicted positions and returns max(0, max_i c_i) (m^2).
  double record_plan() {
    const int m = problem_.num_constraints();
    auto c = constraint_values_.head(m);
    problem_.constraints(inputs_, c);
    const std::span<const State> states = problem_.predicted_states();
    for (std::size_t k = 0; k < predicted_.size(); ++k) predicted_[k] = states[k].template head<3>();
    return m == 0 ? 0.0 : std::max(0.0, c.maxCoeff());
  }

  ControlCommand& fallback(ControlCommand& command) {
    inputs_ = previous_;
    solver_.reset();
    command.status = SolverStatus::Fallback;
    command.u = inputs_.template head<kNu>();
    command.constraint_violation = 0.0;
    if (problem_.initial_state().allFinite()) {
      command.constraint_violation = record_plan();
    }
    command.predicted_positions = predicted_;
    return command;
  }

  NmpcParams params_;
  Problem problem_;
  AlmSolver<Problem> solver_;
  Input hover_;
  Eigen::VectorXd inputs_;             // nu N: the plan (warm start of the next step)
  Eigen::VectorXd previous_;           // nu N: the shifted previous plan, for a fallback
  Eigen::VectorXd constraint_values_;  // N M capacity
  std::vector<Eigen::Vector3d> predicted_;  // N + 1 positions (m)
  AlmStats last_stats_{};
  bool warm_ = false;
};

}  // namespace sidestep
