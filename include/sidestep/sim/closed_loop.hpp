#pragma once
// The closed-loop simulator (ARCHITECTURE): truth, sensors, estimator, controller, logging.
// sim/ owns time and every random number; one seed gives one trajectory.

#include <Eigen/Core>
#include <atomic>
#include <cstddef>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "sidestep/guidance/route_planner.hpp"
#include "sidestep/io/scenario.hpp"
#include "sidestep/ocp/controller.hpp"
#include "sidestep/solver/status.hpp"

namespace sidestep {

/// One controller step, one row of trajectory.csv (SPEC 5).
struct StepRecord {
  double t = 0.0;                                     ///< s, k * dt
  Eigen::Vector3d position{Eigen::Vector3d::Zero()};  ///< true p (m)
  Eigen::Vector3d velocity{Eigen::Vector3d::Zero()};  ///< true v (m/s)
  Eigen::Vector2d attitude{Eigen::Vector2d::Zero()};  ///< true roll, pitch (rad); thrust_attitude
  bool has_estimate = false;
  Eigen::Vector3d est_position{Eigen::Vector3d::Zero()};      ///< m
  Eigen::Vector3d est_velocity{Eigen::Vector3d::Zero()};      ///< m/s
  Eigen::Vector3d est_position_std{Eigen::Vector3d::Zero()};  ///< 1-sigma (m)
  double nees = 0.0;  ///< filter NEES over its full state at this step
  /// NIS of this step's GNSS update, chi-square with 3 dof for a consistent filter; only
  /// meaningful when has_gnss.
  double nis = 0.0;
  bool gnss_accepted = false;  ///< the filter used this step's fix (has_gnss only)
  bool gnss_reset = false;     ///< the filter reset its position to this step's fix
  Eigen::Vector3d wind_estimate{Eigen::Vector3d::Zero()};  ///< the filter's wind (m/s^2)
  Eigen::Vector3d u{Eigen::Vector3d::Zero()};  ///< applied from t to t + dt
  double solve_ms = 0.0;                       ///< wall time of the controller call (ms)
  SolverStatus status = SolverStatus::Converged;
  FallbackKind fallback = FallbackKind::None;  ///< what replaced a failed solve (status Fallback)
  int iterations = 0;
  double constraint_violation = 0.0;  ///< of the plan (m^2)
  int known_obstacles = 0;  ///< spheres the controller was given (tracks, with sensing)
  /// Radius added to the (first) known sphere for the uncertainty of the relative position (m).
  double uncertainty_margin = 0.0;
  bool has_gnss = false;
  Eigen::Vector3d gnss{Eigen::Vector3d::Zero()};  ///< the fix that arrived in this step (m)
  /// z - p_predicted of this step's fix, before the update (m); has_estimate && has_gnss only.
  Eigen::Vector3d gnss_innovation{Eigen::Vector3d::Zero()};
};

/// The filter's GNSS innovation gate: chi-square with 3 dof at 99.9 % (NIS above is rejected).
inline constexpr double kGnssNisGate = 16.27;

/// A whole run, in memory. Obstacle centres are kept flat: row k, obstacle j at (k, 3j..3j+2).
struct RunLog {
  std::vector<StepRecord> steps;
  Eigen::MatrixXd obstacle_centers;  ///< K x 3J true centres (m)
  /// Predicted positions of each step's plan, (N+1) per step, flattened (m); for the report.
  std::vector<Eigen::Vector3d> predictions;
  int prediction_length = 0;  ///< N + 1 (0 when the controller gives none)
};

struct SolveTimeStats {
  double median = 0.0, p99 = 0.0, max = 0.0;  ///< ms
};

struct EstimationSummary {
  double position_rmse = 0.0;  ///< m, estimate vs truth over all steps
  double gnss_rmse = 0.0;      ///< m, fixes vs truth (3D error per fix)
  double nees_mean = 0.0;      ///< over all steps
  double nis_mean = 0.0;       ///< over the accepted fixes (3 for a consistent filter)
  int gnss_fixes = 0;          ///< fixes that arrived
  int gnss_rejected = 0;       ///< fixes the filter did not fuse (its gate's, and those it reset to)
  /// Position resets to a fix: after a long rejection, or a restart from a covariance that
  /// lost its meaning (estimation/ekf.hpp).
  int filter_resets = 0;
};

/// The figures of SPEC 5 summary.json.
struct RunSummary {
  std::string scenario;
  int steps = 0;
  bool reached = false;
  std::optional<double> time_to_target;  ///< s
  double final_position_error = 0.0;     ///< m, at the last logged step
  bool collision = false;
  std::optional<double> min_clearance;   ///< m; empty without obstacles
  double path_length = 0.0;              ///< m, up to time_to_target (or the end)
  double straight_line_distance = 0.0;   ///< m, start to target
  /// m, the planner's shortest path from the start around the spheres at t = 0 inflated by
  /// r_s (guidance/route_planner.hpp); the straight line when nothing blocks it. Empty when
  /// the planner finds no route (an enclosed target, or a field beyond its search budget).
  std::optional<double> shortest_path_length;
  int input_bound_violations = 0;        ///< steps with any input outside its bounds
  SolveTimeStats solve_time_ms{};
  int deadline_misses = 0;               ///< steps with solve_ms > dt * 1000
  std::optional<EstimationSummary> estimation;
  int steps_not_converged = 0;           ///< steps whose status was not `converged`
  int fallback_shifted_plan = 0;         ///< steps that applied the shifted previous plan
  int fallback_braking = 0;              ///< steps that applied a braking plan
  /// Steps whose solve the time limit stopped (status time_limit), beside deadline_misses.
  int time_limit_hits = 0;
  double max_constraint_violation = 0.0; ///< over all steps' plans (m^2)
  /// The scenario's validation warnings ("key.path: message", io/scenario_loader.hpp's
  /// scenario_warnings), e.g. a target inside a safety shell, then the flight's own (a state
  /// or estimate that stopped being finite); empty for a clean scenario and flight.
  std::vector<std::string> warnings;
  /// How many of `warnings`, from the first, are the scenario's (the rest: the flight's).
  std::size_t scenario_warnings = 0;
};

struct RunResult {
  RunLog log;
  RunSummary summary;
};

/// Thrown by simulate() when its `cancel` flag was set: the run stopped between two steps and
/// nothing of it is returned (so nothing half-flown can be written).
class SimulationCancelled : public std::runtime_error {
 public:
  SimulationCancelled() : std::runtime_error("simulation cancelled") {}
};

/// Fly a validated scenario. Throws std::invalid_argument only for a scenario the loader
/// would have rejected (e.g. linear_mpc on thrust_attitude).
RunResult simulate(const Scenario& scenario);

/// As above; `cancel` (when not null) is read before every step, and once it is true the run
/// stops with SimulationCancelled. A signal handler may set it (a lock-free atomic store is
/// async-signal-safe), e.g. the CLI's on SIGINT/SIGTERM.
RunResult simulate(const Scenario& scenario, const std::atomic<bool>* cancel);

/// The route planner's settings the simulator flies `scenario` with (guidance: route): the
/// spheres inflated by the safety margin + 0.3 m (the route keeps off the NMPC's
/// constraint), room for every sphere, moving spheres swept over the horizon, the scenario's
/// work budget.
RoutePlannerParams route_planner_params(const Scenario& scenario);

/// The search budget of the plans made once per run, outside the control steps: the route
/// planned before the first step (RoutePlanner::plan_with_budget, which the flight keeps while
/// it is free) and the summary's shortest path. 40 times the default per-step budget (up to
/// ~1 s of planning, where a field defeats the per-step search), or the scenario's own
/// per-step budget where that is larger.
long long mission_search_work(const Scenario& scenario);

/// The summary figures of a log (SPEC 5); pure function of the scenario and the log.
RunSummary summarize(const Scenario& scenario, const RunLog& log);

}  // namespace sidestep
