#pragma once
// The controller interface the simulator (and a flight stack) calls once per sample time.
// One virtual call per control step; everything inside a step is allocation-free.

#include <Eigen/Core>
#include <limits>
#include <span>

#include "sidestep/model/sphere.hpp"
#include "sidestep/solver/status.hpp"

namespace sidestep {

/// What a controller applied instead of its solver's answer.
enum class FallbackKind {
  None,         ///< the solver's plan
  ShiftedPlan,  ///< the previous plan shifted by one stage (still clear of the obstacles)
  Braking,      ///< a plan that brakes to hover where the drone is
};

inline const char* fallback_name(FallbackKind kind) {
  switch (kind) {
    case FallbackKind::None: return "none";
    case FallbackKind::ShiftedPlan: return "shifted_plan";
    case FallbackKind::Braking: return "braking";
  }
  return "none";
}

/// What one control step returns.
struct ControlCommand {
  Eigen::Vector3d u{Eigen::Vector3d::Zero()};  ///< input to apply from t to t + ts
  SolverStatus status = SolverStatus::Converged;
  int iterations = 0;                 ///< solver iterations of this step (inner, summed)
  double constraint_violation = 0.0;  ///< max obstacle constraint violation of the plan (m^2)
  /// Set (and status == Fallback) when the applied plan is not the solver's answer.
  FallbackKind fallback = FallbackKind::None;
  /// Predicted positions p_0..p_N of the plan (m); points into the controller's own buffer,
  /// valid until its next step.
  std::span<const Eigen::Vector3d> predicted_positions{};
};

template <class Model>
class Controller {
 public:
  using State = typename Model::State;
  virtual ~Controller() = default;

  /// One control step at time t (s) from state estimate x. `obstacles` are the spheres the
  /// controller knows (centre at t = 0 and constant velocity, so c(t') = c0 + w t').
  /// `target` is the position to reach (m). Never throws.
  virtual ControlCommand step(const State& x, double t, const Eigen::Vector3d& target,
                              std::span<const Sphere> obstacles) = 0;

  /// As step(), but the position the cost pulls each stage k = 0..N toward is given per
  /// stage (`references`, N + 1 points, e.g. a guidance route sampled ahead of the drone).
  /// Controllers without per-stage references fly to references.back(); an empty span is a
  /// target that is not finite (the controller's fallback for one), not a read before it.
  virtual ControlCommand step(const State& x, double t,
                              std::span<const Eigen::Vector3d> references,
                              std::span<const Sphere> obstacles) {
    const Eigen::Vector3d target = references.empty()
                                       ? Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN())
                                       : references.back();
    return step(x, t, target, obstacles);
  }

  /// Forget any warm start (e.g. after an estimator reset).
  virtual void reset() = 0;

  /// The wall-clock time (s) the next step() may take, from its start: a caller that spent
  /// part of the control period before the step (the simulator's guidance plan) passes what
  /// is left, so that plan and step together keep the period. The controller's own limit
  /// applies where it is smaller; <= 0 leaves no time to solve (the controller falls back at
  /// once); NaN is ignored. It applies to the next step only. Controllers without a clock
  /// ignore it. Allocation-free, never throws.
  virtual void set_step_budget(double /*seconds*/) {}

  /// A known acceleration the prediction model should add (m/s^2), e.g. the filter's wind
  /// estimate; zero by default. Controllers whose model cannot take one ignore it.
  /// Allocation-free, never throws.
  virtual void set_external_acceleration(const Eigen::Vector3d& /*acceleration*/) {}
};

}  // namespace sidestep
