#include "sidestep/sim/closed_loop.hpp"

#include <algorithm>
#include <chrono>
#include <vector>
#include <random>
#include <stdexcept>
#include <string>

#include "sidestep/estimation/ekf.hpp"
#include "sidestep/estimation/obstacle_tracker.hpp"
#include "sidestep/guidance/obstacle_margins.hpp"
#include "sidestep/guidance/route_planner.hpp"
#include "sidestep/io/scenario_loader.hpp"  // kMaxSteps
#include "sidestep/model/discrete_model.hpp"
#include "sidestep/sim/controller_factory.hpp"
#include "sidestep/sim/gnss_sensor.hpp"
#include "sidestep/sim/obstacle_sensor.hpp"
#include "sidestep/sim/truth.hpp"

namespace sidestep {
namespace {


// Each random source gets its own stream, so adding a sensor does not change the others.
enum class RandomSource : std::uint64_t {
  ProcessNoise = 1,
  EstimatorInit = 2,
  Gnss = 3,
  ObstacleSensor = 4
};

std::uint64_t derive_seed(std::uint64_t seed, RandomSource source) {
  std::seed_seq sequence{static_cast<std::uint32_t>(seed), static_cast<std::uint32_t>(seed >> 32),
                         static_cast<std::uint32_t>(source)};
  std::uint32_t words[2];
  sequence.generate(words, words + 2);
  return (static_cast<std::uint64_t>(words[0]) << 32) | words[1];
}

template <class Model>
typename Model::State initial_state(const Scenario& s) {
  typename Model::State x = Model::State::Zero();
  x.template head<3>() = s.start_position;
  x.template segment<3>(3) = s.start_velocity;
  if constexpr (Model::kNx == 8) x.template tail<2>() = s.start_attitude;
  return x;
}

template <class Model>
Model make_model() {
  return Model{};
}

static_assert(GuidanceConfig{}.max_search_work == RoutePlannerParams{}.max_search_work,
              "the scenario's default route budget is the planner's");
static_assert(GuidanceConfig{}.no_path_retry == RoutePlannerParams{}.no_path_retry &&
                  scenario_limits::kMaxNoPathRetryPlans == kMaxNoPathRetry,
              "the scenario's no-route wait is the planner's, with its bound");

template <class Model>
RunResult run_closed_loop(const Scenario& s, const std::atomic<bool>* cancel) {
  // An in-memory scenario may not have been through the loader's checks: a count of steps
  // it would refuse is not sized (a NaN duration cast to int was undefined behaviour).
  const int steps = s.steps();
  constexpr long kMaxSteps = scenario_limits::kMaxSteps;
  if (steps < 0 || steps > kMaxSteps) {
    throw std::invalid_argument("simulate: duration / dt must give 0 to " + std::to_string(kMaxSteps) +
                                " steps (duration " + std::to_string(s.duration) + " s, dt " +
                                std::to_string(s.dt) + " s)");
  }
  using State = typename Model::State;
  const Model model = make_model<Model>();
  // The filter predicts with the controller's model equations, but integrated accurately
  // (RK4, or the exact ZOH where the model has one): at dt = 0.05 s an Euler step misses
  // a ts^2 / 2 ~ 1 cm of position per step in a hard manoeuvre, a hundred times what the
  // assumed process noise covers, and the filter would be overconfident (NEES >> nx).
  constexpr Integrator kFilterIntegrator =
      Model::kHasExactDiscretization ? Integrator::Exact : Integrator::Rk4;
  const DiscreteModel<Model> filter_model(model, kFilterIntegrator, s.dt);
  std::unique_ptr<Controller<Model>> controller = make_controller<Model>(s);

  const int n_obstacles = static_cast<int>(s.obstacles.size());
  RunResult result;
  RunLog& log = result.log;
  log.steps.resize(static_cast<std::size_t>(steps));
  log.obstacle_centers.setZero(steps, 3 * n_obstacles);

  State x = initial_state<Model>(s);

  std::mt19937_64 process_rng(derive_seed(s.simulation.seed, RandomSource::ProcessNoise));
  std::normal_distribution<double> standard_normal(0.0, 1.0);

  const bool use_ekf = s.estimator.type == EstimatorKind::Ekf;
  std::optional<GnssSensor> gnss;
  std::optional<Ekf<Model>> ekf;
  if (use_ekf) {
    gnss.emplace(s.estimator.gnss, derive_seed(s.simulation.seed, RandomSource::Gnss));
    EkfParams params;
    params.process_noise = s.estimator.process_noise;
    params.initial_std_position = s.estimator.initial_std_position;
    params.initial_std_velocity = s.estimator.initial_std_velocity;
    params.initial_std_attitude = s.estimator.initial_std_attitude;
    // Innovation gate: chi-square, 3 dof, 99.9 %; a filter contradicted by every fix for 5 s
    // (longer than any glitch it should ride out, shorter than PX4's 7 s) resets to GNSS.
    params.nis_gate = kGnssNisGate;
    params.reset_after = 5.0;
    // Wind the model lacks is estimated as three extra states and fed to the controller.
    params.estimate_wind = true;
    // The truth's attitude loop is exactly the model's: a small random walk only keeps P
    // well-conditioned (0.01 made the filter markedly underconfident, NEES 4.5 of 8).
    params.attitude_process_noise = 0.001;
    ekf.emplace(filter_model, params);
    // The filter starts from the true state perturbed by its own initial uncertainty, so that
    // its first covariance is honest.
    std::mt19937_64 init_rng(derive_seed(s.simulation.seed, RandomSource::EstimatorInit));
    State x0 = x;
    for (int i = 0; i < Model::kNx; ++i) {
      const double std = i < 3   ? params.initial_std_position
                         : i < 6 ? params.initial_std_velocity
                                 : params.initial_std_attitude;
      x0(i) += std * standard_normal(init_rng);
    }
    ekf->reset(x0);
  }

  // Perception: with `sensing`, the controller knows an obstacle only through its track;
  // without, it knows every sphere exactly. Either way each sphere is then inflated by the
  // uncertainty of the relative position (guidance/obstacle_margins.hpp).
  std::optional<ObstacleSensor> obstacle_sensor;
  std::optional<ObstacleTracker> tracker;
  const int sphere_capacity = std::max(1, n_obstacles);
  if (s.sensing) {
    obstacle_sensor.emplace(*s.sensing, derive_seed(s.simulation.seed, RandomSource::ObstacleSensor),
                            sphere_capacity);
    TrackerParams tracker_params;
    tracker_params.capacity = sphere_capacity;
    tracker_params.max_detections = sphere_capacity;
    tracker_params.measurement_sigma = std::max(s.sensing->sigma, 1e-3);
    tracker.emplace(tracker_params);
  }
  std::vector<Sphere> known_spheres(static_cast<std::size_t>(sphere_capacity));
  std::vector<Eigen::Matrix3d> known_covariances(static_cast<std::size_t>(sphere_capacity),
                                                 Eigen::Matrix3d::Zero());
  std::vector<Sphere> inflated(static_cast<std::size_t>(sphere_capacity));
  const UncertaintyMargin margin{};

  // Guidance (NMPC only): a shortest route around the inflated spheres, sampled ahead of the
  // drone at the guidance speed, gives the NMPC a reference per stage, so a short horizon
  // neither stalls in front of a sphere nor picks its side by chance.
  const bool use_guidance =
      s.controller.type == ControllerKind::Nmpc && s.guidance.type == GuidanceKind::Route;
  std::optional<RoutePlanner> planner;
  std::vector<Eigen::Vector3d> references(static_cast<std::size_t>(s.controller.horizon + 1));
  if (use_guidance) planner.emplace(route_planner_params(s));

  for (int k = 0; k < steps; ++k) {
    if (cancel != nullptr && cancel->load(std::memory_order_relaxed)) throw SimulationCancelled();
    const double t = k * s.dt;
    StepRecord& row = log.steps[static_cast<std::size_t>(k)];
    row.t = t;
    row.position = x.template head<3>();
    row.velocity = x.template segment<3>(3);
    if constexpr (Model::kNx == 8) row.attitude = x.template tail<2>();
    for (int j = 0; j < n_obstacles; ++j) {
      log.obstacle_centers.row(k).segment<3>(3 * j) =
          s.obstacles[static_cast<std::size_t>(j)].center_at(t).transpose();
    }

    State x_for_controller = x;
    if (use_ekf) {
      if (const std::optional<GnssFix> fix = gnss->poll(t, x.template head<3>())) {
        row.has_gnss = true;
        row.gnss = fix->position;
        const EkfUpdateResult update = ekf->update_position(*fix);
        row.nis = update.nis;
        row.gnss_innovation = update.innovation;
        row.gnss_accepted = update.accepted;
        row.gnss_reset = update.reset;
      }
      x_for_controller = ekf->state();
      row.has_estimate = true;
      row.est_position = x_for_controller.template head<3>();
      row.est_velocity = x_for_controller.template segment<3>(3);
      row.est_position_std = ekf->position_std();
      row.nees = ekf->nees(x);
      row.wind_estimate = ekf->wind_estimate();
      controller->set_external_acceleration(ekf->wind_estimate());
    }

    std::span<const Sphere> known(s.obstacles);
    std::span<const Eigen::Matrix3d> known_cov{};
    if (tracker) {
      tracker->step(t, obstacle_sensor->detect(t, x.template head<3>(), s.obstacles));
      const std::span<const ObstacleTrack> tracks = tracker->tracks();
      const std::span<const Sphere> track_spheres = tracker->spheres();
      for (std::size_t j = 0; j < tracks.size(); ++j) {
        known_spheres[j] = track_spheres[j];
        known_covariances[j] = tracks[j].position_covariance();
      }
      known = std::span<const Sphere>(known_spheres.data(), tracks.size());
      known_cov = std::span<const Eigen::Matrix3d>(known_covariances.data(), tracks.size());
    }
    const Eigen::Matrix3d drone_covariance =
        use_ekf ? Eigen::Matrix3d(ekf->covariance().template topLeftCorner<3, 3>())
                : Eigen::Matrix3d::Zero();
    const int n_known = inflate_for_uncertainty(known, known_cov, drone_covariance, margin, inflated);
    row.known_obstacles = n_known;
    row.uncertainty_margin = n_known > 0 ? inflated[0].radius - known[0].radius : 0.0;

    const std::span<const Sphere> avoid(inflated.data(), static_cast<std::size_t>(n_known));
    if (use_guidance && k == 0) {
      // The mission plan, before the first step and outside its time: a larger budget, so
      // that a field which defeats a step's search (a wall with a hole) still gets a route,
      // which the steps' plans then keep while it is free.
      planner->plan_with_budget(x_for_controller.template head<3>(), s.target_position, avoid, t,
                                mission_search_work(s));
    }
    const auto started = std::chrono::steady_clock::now();
    ControlCommand command;
    if (use_guidance) {
      const Eigen::Vector3d here = x_for_controller.template head<3>();
      planner->plan(here, s.target_position, avoid, t);
      planner->reference(here, s.guidance.speed, s.dt, references, s.guidance.deceleration);
      // The step's clock (solver.time_limit, the period dt by default) covers the plan too:
      // the controller gets what the plan left of it, so that a searching plan (up to ~28 ms
      // here) and a solve that runs into its limit do not add up to more than that clock.
      const double planned =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
      controller->set_step_budget(s.controller.solver.time_limit - planned);
      command = controller->step(x_for_controller, t, std::span<const Eigen::Vector3d>(references), avoid);
    } else {
      command = controller->step(x_for_controller, t, s.target_position, avoid);
    }
    const auto finished = std::chrono::steady_clock::now();
    row.solve_ms = std::chrono::duration<double, std::milli>(finished - started).count();
    row.u = command.u;
    row.status = command.status;
    row.fallback = command.fallback;
    row.iterations = command.iterations;
    row.constraint_violation = command.constraint_violation;
    if (k == 0) {
      log.prediction_length = static_cast<int>(command.predicted_positions.size());
      log.predictions.reserve(static_cast<std::size_t>(steps * log.prediction_length));
    }
    if (static_cast<int>(command.predicted_positions.size()) == log.prediction_length) {
      log.predictions.insert(log.predictions.end(), command.predicted_positions.begin(),
                             command.predicted_positions.end());
    } else {
      log.predictions.insert(log.predictions.end(), static_cast<std::size_t>(log.prediction_length),
                             row.position);
    }

    // Truth: the unknown part of the acceleration is wind plus white noise held over dt.
    Eigen::Vector3d disturbance = s.disturbance.wind;
    if (s.disturbance.process_noise > 0.0) {
      for (int i = 0; i < 3; ++i) {
        disturbance(i) += s.disturbance.process_noise * standard_normal(process_rng);
      }
    }
    x = integrate_truth(model, x, typename Model::Input(command.u), disturbance, s.dt,
                        s.simulation.substeps);
    if (use_ekf) ekf->predict(typename Model::Input(command.u));
  }

  result.summary = summarize(s, log);
  return result;
}

}  // namespace

RunResult simulate(const Scenario& scenario) { return simulate(scenario, nullptr); }

RoutePlannerParams route_planner_params(const Scenario& scenario) {
  RoutePlannerParams params;
  params.inflation = scenario.safety_margin + 0.3;
  params.max_spheres = std::max(1, static_cast<int>(scenario.obstacles.size()));  // as sphere_capacity
  params.lookahead = scenario.controller.horizon * scenario.dt;
  params.max_search_work = scenario.guidance.max_search_work;
  params.no_path_retry = scenario.guidance.no_path_retry;
  return params;
}

long long mission_search_work(const Scenario& scenario) {
  return std::max(40 * RoutePlannerParams{}.max_search_work, scenario.guidance.max_search_work);
}

RunResult simulate(const Scenario& scenario, const std::atomic<bool>* cancel) {
  switch (scenario.model) {
    case ModelKind::DoubleIntegrator: return run_closed_loop<DoubleIntegrator>(scenario, cancel);
    case ModelKind::ThrustAttitude: return run_closed_loop<ThrustAttitude>(scenario, cancel);
  }
  throw std::invalid_argument("unknown model");
}

}  // namespace sidestep
