#pragma once
// The nonlinear MPC (SPEC 1, seed sections III-IV) behind the Controller interface: at every
// sample time it solves the single-shooting OCP of NmpcProblem with the augmented
// Lagrangian method around PANOC (AlmSolver), so that every predicted stage keeps out of
// every (moving) sphere inflated by the safety radius, to the solver tolerance (a first
// stage no input can move keeps out as far as the state allows: NmpcProblem's header).
//
// One step:
//   1. x0, p* and the obstacles (each stage k sees c_j(t + k ts)) go into the problem;
//   2. warm start: the previous inputs shifted by one stage (the last one repeated), and
//      the ALM multipliers shifted the same way when the sphere set has the same size (and
//      the penalty divided by the ALM's penalty_factor, down to its initial value), unless
//      the last solve did not converge (5.); on the first step (or after reset()) the inputs
//      start at hover, clipped to the box;
//   3. the ALM solves within solver.max_iterations and, of the step's clock (solver.time_limit,
//      or less when the caller's set_step_budget() leaves less), all but the fifth kept for
//      the fallback's braking solve, so that the whole step keeps the clock (to an
//      iteration);
//   4. u_0 of the plan is applied, unless the solve failed: non-finite values (or a state or
//      target that is not finite), an infeasible problem, or a solve stopped by its budget
//      or clock whose plan violates the obstacle constraints by more than their tolerance.
//      Then the controller answers Fallback with, in this order,
//      - the previous plan shifted by one stage (hover on the first step), if its rollout
//        from the current state keeps out of every keep-out shell (to the tolerance);
//      - else a braking plan: the obstacle-free problem of holding the current position
//        (decelerate to hover here), solved by a second, small solver within what is left of
//        the step's clock (the fifth kept for it, more when the solve ended early), and
//        checked against the obstacles: whichever of the two plans violates the shells least
//        is applied;
//      ControlCommand::fallback says which, and the applied plan becomes the next warm
//      start, so the controller never warm-starts from a rejected iterate. A plan stopped
//      by the budget or clock is kept (status max_iterations / time_limit, no fallback) when
//      its violation is within the tolerance, or when both replacements violate the shells
//      more than it does: then it is the best escape there is (a sphere sweeping over the
//      drone).
//   5. After every solve that did not converge, kept plan or not, the ALM forgets its
//      multipliers, penalty and Gauss-Newton damping: the next step starts them cold.
//
// Everything is sized in the constructor; step() allocates nothing and never throws.

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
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
  /// Wall-clock budget per step (s), the fallback's braking solve included: the plan's
  /// solve gets (1 - kBrakingShare) of it (Nmpc).
  double time_limit = 0.05;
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
  /// The share of a step's clock kept for the fallback's braking solve; the plan's solve
  /// gets the rest. A fifth, as the braking solve had on top of the limit before the step
  /// kept its clock as a whole.
  static constexpr double kBrakingShare = 0.2;

  /// Throws std::invalid_argument on bad params (see NmpcProblem, AlmParams).
  Nmpc(const Model& model, const NmpcParams& params)
      : params_(params),
        problem_(DiscreteModel<Model>(model, params.integrator, params.sample_time),
                 params.horizon, params.weights, params.input_min, params.input_max,
                 params.max_obstacles),
        solver_(problem_.num_variables(), problem_.max_constraints(), alm_params(params)),
        brake_solver_(problem_.num_variables(), problem_.max_constraints(),
                      braking_params(params)) {
    if (!(params.safety_margin >= 0.0) || !std::isfinite(params.safety_margin)) {
      throw std::invalid_argument("NmpcParams.safety_margin must be finite and >= 0");
    }
    const int n = problem_.num_variables();
    hover_ = model.hover_input().cwiseMax(params.input_min).cwiseMin(params.input_max);
    inputs_.resize(n);
    previous_.resize(n);
    braking_.resize(n);
    rejected_.resize(n);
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
    // The step's clock: the params' limit, or the caller's budget for this step if smaller.
    step_start_ = Clock::now();
    step_budget_ = std::min(params_.time_limit, pending_budget_);
    pending_budget_ = std::numeric_limits<double>::infinity();
    const int previous_spheres = problem_.num_spheres();
    if (warm_) {
      problem_.shift_inputs(inputs_);
    }
    previous_ = inputs_;  // the plan to fall back on: shifted, or hover when cold

    ControlCommand command;
    if (!x.allFinite() || !std::isfinite(t)) return fallback(command, x, t, obstacles);
    problem_.set_initial_state(x);
    const int spheres = problem_.set_obstacles(obstacles, t, params_.safety_margin);
    if (!references_finite) return fallback(command, x, t, obstacles);
    if (warm_ && spheres == previous_spheres && spheres > 0) {
      problem_.shift_multipliers(solver_.multipliers());
      // The penalty a hard step grew is given back one factor per step: the shifted
      // multipliers carry what the constraints need, and a large rho makes every later
      // Gauss-Newton model poor where a constraint may switch on (the dynamic-obstacle
      // replay at N = 20 kept rho = 6.2e3 for its last 10 s and averaged 45.6 QPs per step;
      // 29.3 with this alone, 19.9 with the Gauss-Newton retry of solver/gauss_newton.hpp
      // too, bench/bench_nmpc.cpp).
      solver_.relax_penalty();
    } else if (spheres != previous_spheres) {
      solver_.reset();
    }

    last_stats_ = solver_.solve(problem_, inputs_, (1.0 - kBrakingShare) * step_budget_);
    if (last_stats_.status != SolverStatus::Converged) {
      // Forget what the failed solve learnt, even when its plan is applied (as is below, or
      // by fallback()): on a problem with no solution (an estimate inside a shell that the
      // next stages cannot leave) the multipliers grow without bound (y 1e9, rho at its
      // cap), and shifted into the next, solvable problem they stopped it too (its 50 rounds
      // used up, u_0 3.7 away from a cold solve's: tests/ocp/test_nmpc_fallback.cpp).
      // Measured over noise seeds 1-12 with no clock (sidestep::simulate with time_limit
      // 1e9, as bench/seed_sweep.py flies them; it gives the second figures exactly),
      // before -> after: dynamic-obstacle 56-74 -> 29-43 unconverged steps of 500 and its
      // total solve time halved, sphere-crossing-target 5-19 -> 4-13, the smallest margin
      // over the safety radius less the estimation error unchanged to 6 mm on both; the
      // other shipped obstacle scenarios (3 seeds) unchanged but for 2 -> 1 unconverged
      // steps on one; scenarios/dense-field.yaml 309 -> 328 unconverged steps over the 12
      // seeds, its smallest margin +0.097 -> +0.085 m. From the seed's tilted start that
      // field has no plan that keeps out for its first second, and either rule came within
      // 3 cm of a sphere there (the scenario file's header).
      solver_.reset();
    }
    command.status = last_stats_.status;
    command.iterations = last_stats_.inner_iterations;
    if (last_stats_.status == SolverStatus::NotFinite ||
        last_stats_.status == SolverStatus::Infeasible || !inputs_.allFinite()) {
      return fallback(command, x, t, obstacles);
    }
    command.constraint_violation = record_plan();
    if (last_stats_.status != SolverStatus::Converged &&
        command.constraint_violation > params_.constraint_tolerance) {
      return fallback(command, x, t, obstacles, command.constraint_violation);
    }
    warm_ = true;
    command.u = inputs_.template head<kNu>();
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

  /// The next step's clock is min(time_limit, seconds) (Controller::set_step_budget).
  void set_step_budget(double seconds) override {
    if (!std::isnan(seconds)) pending_budget_ = seconds;
  }

  /// Cold start: hover inputs, zero multipliers, initial penalty.
  void reset() override {
    for (int k = 0; k < params_.horizon; ++k) inputs_.template segment<kNu>(kNu * k) = hover_;
    solver_.reset();
    warm_ = false;
  }

  const NmpcParams& params() const { return params_; }
  /// Statistics of the last solve (status, ALM rounds, residual, violation, penalty, time).
  /// Its penalty is rho at the end of that solve, also when the solve did not converge and
  /// the next one starts at the initial penalty (step 5 of the header).
  const AlmStats& last_stats() const { return last_stats_; }
  /// The last plan u_0..u_{N-1}, stacked (nu N).
  const Eigen::VectorXd& planned_inputs() const { return inputs_; }
  /// The problem as last set up (x0, references, obstacles), e.g. for a benchmark replay.
  const Problem& problem() const { return problem_; }
  /// The solver of the plan (not of the fallback's braking plan), e.g. for its counters.
  const AlmSolver<Problem>& solver() const { return solver_; }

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
  /// the predicted positions and returns max(0, max_i c_i) (m^2), infinite when any c_i is
  /// NaN (a plan whose rollout is not finite clears nothing).
  double record_plan() {
    const int m = problem_.num_constraints();
    auto c = constraint_values_.head(m);
    problem_.constraints(inputs_, c);
    const std::span<const State> states = problem_.predicted_states();
    for (std::size_t k = 0; k < predicted_.size(); ++k) predicted_[k] = states[k].template head<3>();
    double worst = 0.0;
    for (Eigen::Index i = 0; i < m; ++i) {
      worst = std::isnan(c(i)) ? std::numeric_limits<double>::infinity() : std::max(worst, c(i));
    }
    return worst;
  }

  /// The braking solver's settings: no obstacles, so one inner solve; a small budget.
  static AlmParams braking_params(const NmpcParams& p) {
    AlmParams alm = alm_params(p);
    alm.max_outer_iterations = 1;
    alm.max_inner_iterations = kBrakingIterations;
    return alm;  // its clock is what the step has left (fallback())
  }

  /// The failed solve's replacement (see the header): the shifted previous plan if it is
  /// clear, else the better of it and a braking plan.
  /// solver_violation: that of the solver's own (unconverged but finite) plan, which is
  /// kept, as the least bad, when both replacements violate the shells more.
  ControlCommand& fallback(ControlCommand& command, const State& x, double t,
                           std::span<const Sphere> obstacles,
                           double solver_violation = std::numeric_limits<double>::infinity()) {
    // Whatever is applied, the next solve starts cold (after a solve, solve() has already
    // reset the ALM; a fallback before any solve, on a non-finite x or reference, has not).
    solver_.reset();
    const bool solver_plan_usable = std::isfinite(solver_violation);
    if (solver_plan_usable) rejected_ = inputs_;
    command.status = SolverStatus::Fallback;
    command.fallback = FallbackKind::ShiftedPlan;
    inputs_ = previous_;
    command.constraint_violation = 0.0;
    const bool state_finite = x.allFinite() && std::isfinite(t);  // then x is the problem's x0
    if (state_finite) command.constraint_violation = record_plan();
    if (state_finite && command.constraint_violation > params_.constraint_tolerance) {
      // Brake: stop at the point a constant deceleration of kBrakingDeceleration reaches
      // (the plan would otherwise overshoot a reference at the current position and fly
      // back), from hover inputs, without the obstacles; then measure the plan against them.
      const Eigen::Vector3d v = x.template segment<3>(3);
      problem_.set_reference(x.template head<3>() + v * (v.norm() / (2.0 * kBrakingDeceleration)));
      problem_.set_obstacles(std::span<const Sphere>{}, t, params_.safety_margin);
      for (int k = 0; k < params_.horizon; ++k) braking_.template segment<kNu>(kNu * k) = hover_;
      brake_solver_.reset();
      const double left =
          step_budget_ - std::chrono::duration<double>(Clock::now() - step_start_).count();
      const AlmStats braking = brake_solver_.solve(problem_, braking_, left);
      problem_.set_obstacles(obstacles, t, params_.safety_margin);
      if (braking.status != SolverStatus::NotFinite && braking_.allFinite()) {
        inputs_.swap(braking_);
        const double braking_violation = record_plan();
        if (braking_violation <= command.constraint_violation) {
          command.fallback = FallbackKind::Braking;
          command.constraint_violation = braking_violation;
        } else {
          inputs_.swap(braking_);  // the shifted plan violates the shells less
          record_plan();
        }
      }
    }
    if (solver_plan_usable && command.constraint_violation > solver_violation) {
      // E.g. a sphere sweeping over the drone: the solver's escape, cut short, is still the
      // best plan; keep it (not its multipliers: solve() has forgotten them).
      inputs_.swap(rejected_);
      command.status = last_stats_.status;
      command.fallback = FallbackKind::None;
      command.constraint_violation = record_plan();
      warm_ = true;
    }
    command.u = inputs_.template head<kNu>();
    command.predicted_positions = predicted_;
    return command;
  }

  using Clock = std::chrono::steady_clock;

  /// Inner iterations of the braking solve (a Newton solve of the obstacle-free problem
  /// takes a handful).
  static constexpr int kBrakingIterations = 30;
  /// The braking plan's stopping point assumes this deceleration (m/s^2): about two thirds
  /// of what the thrust-attitude model's 0.35 rad tilt bound gives (g tan 0.35 = 3.6).
  static constexpr double kBrakingDeceleration = 2.5;

  NmpcParams params_;
  Problem problem_;
  AlmSolver<Problem> solver_;
  AlmSolver<Problem> brake_solver_;    // the fallback's braking plan (no obstacles)
  Input hover_;
  Eigen::VectorXd inputs_;             // nu N: the plan (warm start of the next step)
  Eigen::VectorXd previous_;           // nu N: the shifted previous plan, for a fallback
  Eigen::VectorXd braking_;            // nu N: the fallback's braking plan
  Eigen::VectorXd rejected_;           // nu N: the solver's plan while a fallback is tried
  Eigen::VectorXd constraint_values_;  // N M capacity
  std::vector<Eigen::Vector3d> predicted_;  // N + 1 positions (m)
  AlmStats last_stats_{};
  bool warm_ = false;
  double pending_budget_ = std::numeric_limits<double>::infinity();  // set_step_budget's
  double step_budget_ = std::numeric_limits<double>::infinity();     // this step's clock (s)
  Clock::time_point step_start_{};
};

}  // namespace sidestep
