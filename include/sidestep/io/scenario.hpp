#pragma once
// A validated scenario (SPEC 2). Built only by the loader (io/scenario_loader.hpp), which
// guarantees every invariant documented here; immutable afterwards.

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "sidestep/model/discrete_model.hpp"
#include "sidestep/model/sphere.hpp"

namespace sidestep {

enum class ModelKind { ThrustAttitude, DoubleIntegrator };
enum class ControllerKind { Nmpc, LinearMpc };
enum class EstimatorKind { None, Ekf };
/// The NMPC's inner solver (controller.solver.method): projected Newton with a Riccati QP,
/// or PANOC (solver/gauss_newton.hpp, solver/panoc.hpp).
enum class SolverMethod { Newton, Panoc };

struct CostWeights {
  double position = 1.0;           ///< qp, stage weight on ||p_k - p*||^2
  double velocity = 0.0;           ///< qv, stage weight on ||v_k||^2
  double input = 0.0;              ///< r, stage weight on ||u_k - u_ref||^2
  double terminal_position = 1.0;  ///< qN
  double terminal_velocity = 0.0;  ///< qvN
};

struct SolverSettings {
  double tolerance = 1e-5;      ///< solver tolerance (fixed-point residual / constraint violation)
  int max_iterations = 500;     ///< inner iteration budget per solve
  double time_limit = 0.05;     ///< wall-clock budget per solve (s)
  SolverMethod method = SolverMethod::Newton;  ///< NMPC inner solver (an extension of SPEC 2)
};

struct ControllerConfig {
  ControllerKind type = ControllerKind::Nmpc;
  int horizon = 20;                              ///< N, 1..1000
  Integrator integrator = Integrator::Euler;     ///< prediction integrator
  CostWeights weights{};
  Eigen::Vector3d input_min{5.0, -0.35, -0.35};  ///< u_min
  Eigen::Vector3d input_max{13.5, 0.35, 0.35};   ///< u_max
  SolverSettings solver{};
};

struct GnssGlitch {
  double start = 0.0;  ///< s
  double end = 0.0;    ///< s, > start; the offset applies on [start, end)
  Eigen::Vector3d offset{Eigen::Vector3d::Zero()};  ///< m
};

struct GnssConfig {
  double rate = 20.0;   ///< Hz, > 0
  double sigma = 0.1;   ///< m, std of each axis, > 0
  std::vector<std::pair<double, double>> outages;  ///< [start, end) intervals with no fix (s)
  std::vector<GnssGlitch> glitches;
};

struct EstimatorConfig {
  EstimatorKind type = EstimatorKind::None;
  double process_noise = 0.1;        ///< std of the acceleration noise the filter assumes (m/s^2)
  double initial_std_position = 0.5;  ///< m
  double initial_std_velocity = 0.5;  ///< m/s
  double initial_std_attitude = 0.1;  ///< rad
  GnssConfig gnss{};
};

struct DisturbanceConfig {
  double process_noise = 0.0;  ///< std of the true random acceleration (m/s^2)
  Eigen::Vector3d wind{Eigen::Vector3d::Zero()};  ///< constant unknown acceleration (m/s^2)
};

struct SensingConfig {
  double range = 8.0;   ///< m, an obstacle is seen while its surface is this close
  double sigma = 0.05;  ///< m, std of each detected centre coordinate
};

enum class GuidanceKind { None, Route };

/// Beyond SPEC 2: `guidance: {type: route | none, speed: 3.0, deceleration: 2.0}` (NMPC only;
/// the linear MPC flies straight to its target).
struct GuidanceConfig {
  /// route: the NMPC's per-stage references follow a shortest route around the inflated
  /// spheres (guidance/route_planner.hpp); none: every stage is pulled to the target (SPEC 1).
  GuidanceKind type = GuidanceKind::Route;
  double speed = 3.0;  ///< m/s, > 0: how fast the reference moves along the route
  /// m/s^2, >= 0: the reference slows on its approach to the target as if braking at this rate
  /// (RoutePlanner::reference), so the NMPC's short horizon brings the drone in without an
  /// overshoot; 0 keeps `speed` up to the target.
  double deceleration = 2.0;
  /// Work one route search may spend per control step (RoutePlannerParams::max_search_work,
  /// whose default this is; guidance/route_planner.hpp has the units): a dense field whose
  /// route needs more gets the straight reference. Larger budgets plan such fields, at their
  /// cost in solve_ms.
  long long max_search_work = 10'000'000;
  /// Plans after a search that found no route that test only the straight segment before
  /// the next search (RoutePlannerParams::no_path_retry, whose default this is): an enclosed
  /// target is searched for every 11th step instead of at every step. 0 searches at every
  /// step.
  int no_path_retry = 10;
};

struct SimulationConfig {
  int substeps = 10;       ///< truth RK4 steps per dt, >= 1
  std::uint64_t seed = 1;  ///< noise seed
};

struct Scenario {
  std::string name;         ///< [A-Za-z0-9_-]+
  std::string description;
  std::string source_file;  ///< where it was read from ("" when built in memory)
  ModelKind model = ModelKind::ThrustAttitude;
  double dt = 0.05;         ///< controller sample time ts (s)
  double duration = 25.0;   ///< s
  Eigen::Vector3d start_position{Eigen::Vector3d::Zero()};
  Eigen::Vector3d start_velocity{Eigen::Vector3d::Zero()};
  Eigen::Vector2d start_attitude{Eigen::Vector2d::Zero()};  ///< roll, pitch (rad)
  Eigen::Vector3d target_position{Eigen::Vector3d::Zero()};
  double target_tolerance = 0.2;  ///< m
  std::vector<Sphere> obstacles;
  double safety_margin = 0.5;     ///< r_s (m)
  ControllerConfig controller{};
  EstimatorConfig estimator{};
  DisturbanceConfig disturbance{};
  std::optional<SensingConfig> sensing;  ///< empty: every obstacle known exactly at all times
  GuidanceConfig guidance{};
  SimulationConfig simulation{};

  /// K = duration / dt rounded to the nearest integer (SPEC 5); -1 when that is no count of
  /// steps (a NaN, a negative quotient or one beyond int), which the loader never gives.
  int steps() const {
    const double k = duration / dt + 0.5;
    return k >= 0.0 && k < 2147483647.0 ? static_cast<int>(k) : -1;
  }
};

}  // namespace sidestep
