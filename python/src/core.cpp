// sidestep._core: the C++ library bound to Python (pybind11). Thin, as ARCHITECTURE asks: the
// library's own loader, simulator, writers, controllers and filter; what only Python does
// well (campaigns, plots, the `mc` command) lives in python/sidestep/.
//
// Errors cross the boundary as values where Python needs their structure (a scenario's
// issues come back as a list, and sidestep.ScenarioError is raised in Python), and as
// ValueError (std::invalid_argument) for bad arguments to a controller or filter.

#include <Eigen/Cholesky>
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <future>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "sidestep/estimation/ekf.hpp"
#include "sidestep/io/run_writer.hpp"
#include "sidestep/io/scenario.hpp"
#include "sidestep/io/scenario_loader.hpp"
#include "sidestep/model/discrete_model.hpp"
#include "sidestep/model/double_integrator.hpp"
#include "sidestep/model/thrust_attitude.hpp"
#include "sidestep/ocp/controller.hpp"
#include "sidestep/sim/closed_loop.hpp"
#include "sidestep/sim/controller_factory.hpp"
#include "sidestep/solver/status.hpp"

namespace py = pybind11;

namespace sidestep::python {
namespace {

// ---------------------------------------------------------------------------------------
// Scenario <-> Python

template <class Vector>
py::list as_list(const Vector& v) {
  py::list out;
  for (Eigen::Index i = 0; i < v.size(); ++i) out.append(v(i));
  return out;
}

std::string model_word(ModelKind model) {
  return model == ModelKind::ThrustAttitude ? "thrust_attitude" : "double_integrator";
}

/// The scenario in the schema of SPEC 2, every default filled in: loading this dict gives the
/// same Scenario back (doubles print exactly through Python's repr and read back through the
/// loader's from_chars).
py::dict scenario_to_dict(const Scenario& s) {
  py::dict d;
  d["name"] = s.name;
  if (!s.description.empty()) d["description"] = s.description;
  d["model"] = model_word(s.model);
  d["dt"] = s.dt;
  d["duration"] = s.duration;
  py::dict start;
  start["position"] = as_list(s.start_position);
  start["velocity"] = as_list(s.start_velocity);
  if (s.model == ModelKind::ThrustAttitude) start["attitude"] = as_list(s.start_attitude);
  d["start"] = start;
  py::dict target;
  target["position"] = as_list(s.target_position);
  target["tolerance"] = s.target_tolerance;
  d["target"] = target;
  py::list obstacles;
  for (const Sphere& sphere : s.obstacles) {
    py::dict o;
    o["center"] = as_list(sphere.center);
    o["radius"] = sphere.radius;
    o["velocity"] = as_list(sphere.velocity);
    obstacles.append(o);
  }
  d["obstacles"] = obstacles;
  d["safety_margin"] = s.safety_margin;

  const ControllerConfig& c = s.controller;
  py::dict controller;
  controller["type"] = c.type == ControllerKind::Nmpc ? "nmpc" : "linear_mpc";
  controller["horizon"] = c.horizon;
  controller["integrator"] = std::string(to_string(c.integrator));
  py::dict weights;
  weights["position"] = c.weights.position;
  weights["velocity"] = c.weights.velocity;
  weights["input"] = c.weights.input;
  weights["terminal_position"] = c.weights.terminal_position;
  weights["terminal_velocity"] = c.weights.terminal_velocity;
  controller["weights"] = weights;
  py::dict bounds;
  bounds["min"] = as_list(c.input_min);
  bounds["max"] = as_list(c.input_max);
  controller["input_bounds"] = bounds;
  py::dict solver;
  solver["tolerance"] = c.solver.tolerance;
  solver["max_iterations"] = c.solver.max_iterations;
  solver["time_limit"] = c.solver.time_limit;
  solver["method"] = c.solver.method == sidestep::SolverMethod::Panoc ? "panoc" : "newton";
  controller["solver"] = solver;
  d["controller"] = controller;

  const EstimatorConfig& e = s.estimator;
  py::dict estimator;
  estimator["type"] = e.type == EstimatorKind::Ekf ? "ekf" : "none";
  estimator["process_noise"] = e.process_noise;
  py::dict initial_std;
  initial_std["position"] = e.initial_std_position;
  initial_std["velocity"] = e.initial_std_velocity;
  initial_std["attitude"] = e.initial_std_attitude;
  estimator["initial_std"] = initial_std;
  py::dict gnss;
  gnss["rate"] = e.gnss.rate;
  gnss["sigma"] = e.gnss.sigma;
  py::list outages;
  for (const auto& [begin, end] : e.gnss.outages) outages.append(py::make_tuple(begin, end));
  gnss["outages"] = outages;
  py::list glitches;
  for (const GnssGlitch& glitch : e.gnss.glitches) {
    py::dict g;
    g["start"] = glitch.start;
    g["end"] = glitch.end;
    g["offset"] = as_list(glitch.offset);
    glitches.append(g);
  }
  gnss["glitches"] = glitches;
  estimator["gnss"] = gnss;
  d["estimator"] = estimator;

  py::dict disturbance;
  disturbance["process_noise"] = s.disturbance.process_noise;
  disturbance["wind"] = as_list(s.disturbance.wind);
  d["disturbance"] = disturbance;
  if (s.sensing) {
    py::dict sensing;
    sensing["range"] = s.sensing->range;
    sensing["sigma"] = s.sensing->sigma;
    d["sensing"] = sensing;
  }
  py::dict guidance;
  guidance["type"] = s.guidance.type == GuidanceKind::Route ? "route" : "none";
  guidance["speed"] = s.guidance.speed;
  guidance["deceleration"] = s.guidance.deceleration;
  guidance["max_search_work"] = s.guidance.max_search_work;
  guidance["no_path_retry"] = s.guidance.no_path_retry;
  d["guidance"] = guidance;
  py::dict simulation;
  simulation["substeps"] = s.simulation.substeps;
  simulation["seed"] = s.simulation.seed;
  d["simulation"] = simulation;
  return d;
}

py::list issues_to_list(const ScenarioError& error) {
  py::list issues;
  for (const ScenarioIssue& issue : error.issues()) {
    issues.append(py::make_tuple(issue.file, issue.line, issue.key_path, issue.message));
  }
  return issues;
}

/// (scenario, None) or (None, [(file, line, key_path, message), ...]).
py::tuple parse_checked(const std::string& text, const std::string& file) {
  try {
    return py::make_tuple(parse_scenario(text, file), py::none());
  } catch (const ScenarioError& error) {
    return py::make_tuple(py::none(), issues_to_list(error));
  }
}

py::tuple load_checked(const std::string& path) {
  try {
    return py::make_tuple(load_scenario(path), py::none());
  } catch (const ScenarioError& error) {
    return py::make_tuple(py::none(), issues_to_list(error));
  }
}

// ---------------------------------------------------------------------------------------
// The simulator

/// simulate() on a thread of its own, with the GIL released, while this thread looks for
/// Python's signals every 50 ms: Ctrl-C (KeyboardInterrupt) stops the run between two steps,
/// as the CLI's SIGINT does, instead of after the whole flight. Nothing of a stopped run is
/// returned.
RunResult interruptible_simulation(const Scenario& scenario) {
  std::atomic<bool> cancel{false};
  py::gil_scoped_release release;
  std::future<RunResult> run =
      std::async(std::launch::async, [&scenario, &cancel] { return simulate(scenario, &cancel); });
  while (run.wait_for(std::chrono::milliseconds(50)) != std::future_status::ready) {
    py::gil_scoped_acquire acquire;
    if (PyErr_CheckSignals() != 0) {  // a handler raised (KeyboardInterrupt): stop, then re-raise
      cancel = true;
      {
        py::gil_scoped_release wait;
        run.wait();
      }
      throw py::error_already_set();
    }
  }
  return run.get();
}

/// One run: (summary.json text, trajectory.csv text or "", predictions K x (N+1) x 3 or None).
/// The texts are the CLI's own (run_writer), so Python and the CLI agree byte for byte.
py::tuple run_simulation(const Scenario& scenario, std::optional<std::uint64_t> seed, bool with_trajectory) {
  Scenario flown = scenario;
  if (seed) flown.simulation.seed = *seed;
  RunResult result = interruptible_simulation(flown);
  std::string summary = summary_json(result.summary);
  if (!with_trajectory) return py::make_tuple(summary, std::string(), py::none());
  std::string csv = trajectory_csv(flown, result.log);
  const RunLog& log = result.log;
  const auto steps = static_cast<py::ssize_t>(log.steps.size());
  const auto stages = static_cast<py::ssize_t>(log.prediction_length);
  py::array_t<double> predictions({steps, stages, py::ssize_t{3}});
  auto view = predictions.mutable_unchecked<3>();
  for (py::ssize_t k = 0; k < steps; ++k) {
    for (py::ssize_t i = 0; i < stages; ++i) {
      const auto index = static_cast<std::size_t>(k * stages + i);
      for (py::ssize_t axis = 0; axis < 3; ++axis) {
        view(k, i, axis) = index < log.predictions.size() ? log.predictions[index](axis) : 0.0;
      }
    }
  }
  return py::make_tuple(summary, csv, predictions);
}

// ---------------------------------------------------------------------------------------
// Controllers: exactly the simulator's (sim/controller_factory.hpp)

/// "(3,)", "(2, 7)": an array's shape as numpy prints it.
std::string shape_text(const py::array& a) {
  std::string out = "(";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) {
    if (i > 0) out += ", ";
    out += std::to_string(a.shape(i));
  }
  return out + (a.ndim() == 1 ? ",)" : ")");
}

template <class Model>
class ControllerHandle {
 public:
  using State = typename Model::State;

  /// `capacity` spheres a step can take; the factory sizes the NMPC for the scenario's own
  /// obstacles, so the copy it sees holds `capacity` of them (only their count is used).
  ControllerHandle(const Scenario& scenario, int capacity) : horizon_(scenario.controller.horizon) {
    if (capacity < 0) throw std::invalid_argument("max_obstacles must be >= 0");
    Scenario sized = scenario;
    sized.obstacles.resize(static_cast<std::size_t>(capacity));
    controller_ = make_controller<Model>(sized);
    spheres_.resize(static_cast<std::size_t>(capacity));
    references_.resize(static_cast<std::size_t>(horizon_ + 1));
  }

  /// references: (3,) one target, or (N+1, 3) one per stage; obstacles: (M, 7) rows
  /// [cx, cy, cz, r, wx, wy, wz] (centre at t = 0, radius, velocity). Every value must be
  /// finite and every radius > 0 (ValueError otherwise: the controller would skip a sphere
  /// that is not finite, and fly a radius <= 0 as a point, the safety margin's shell alone).
  py::tuple step(const Eigen::VectorXd& x, double t,
                 const py::array_t<double, py::array::c_style | py::array::forcecast>& references,
                 const py::array_t<double, py::array::c_style | py::array::forcecast>& obstacles) {
    if (x.size() != Model::kNx) {
      throw std::invalid_argument("x must have " + std::to_string(Model::kNx) + " entries, got " +
                                  std::to_string(x.size()));
    }
    for (Eigen::Index i = 0; i < x.size(); ++i) {
      if (!std::isfinite(x(i))) throw std::invalid_argument("x[" + std::to_string(i) + "] is not finite");
    }
    if (!std::isfinite(t)) throw std::invalid_argument("t is not finite");
    const bool single_target = references.ndim() == 1 && references.shape(0) == 3;
    const bool per_stage = references.ndim() == 2 && references.shape(0) == horizon_ + 1 && references.shape(1) == 3;
    if (!single_target && !per_stage) {
      throw std::invalid_argument("target must be a 3-vector or an (N+1, 3) = (" + std::to_string(horizon_ + 1) +
                                  ", 3) array of per-stage references, got shape " + shape_text(references));
    }
    const double* reference_values = references.data();
    for (py::ssize_t i = 0; i < references.size(); ++i) {
      if (!std::isfinite(reference_values[i])) throw std::invalid_argument("target is not finite");
    }
    if (obstacles.ndim() != 2 || obstacles.shape(1) != 7) {
      throw std::invalid_argument("obstacles must be an (M, 7) array [cx, cy, cz, r, wx, wy, wz], got shape " +
                                  shape_text(obstacles));
    }
    const auto count = static_cast<std::size_t>(obstacles.shape(0));
    if (count > spheres_.size()) {
      throw std::invalid_argument(std::to_string(count) + " obstacles given; this controller takes at most " +
                                  std::to_string(spheres_.size()) + " (max_obstacles)");
    }
    const auto rows = obstacles.unchecked<2>();
    for (std::size_t j = 0; j < count; ++j) {
      const auto r = static_cast<py::ssize_t>(j);
      for (py::ssize_t column = 0; column < 7; ++column) {
        if (!std::isfinite(rows(r, column))) {
          throw std::invalid_argument("obstacles[" + std::to_string(j) + "] is not finite");
        }
      }
      if (!(rows(r, 3) > 0.0)) {
        throw std::invalid_argument("obstacles[" + std::to_string(j) + "]: radius must be > 0, got " +
                                    py::repr(py::float_(rows(r, 3))).cast<std::string>());
      }
    }
    // Another Python thread may be inside step() with the GIL released: the controller, its
    // warm start and the buffers below are this object's alone. The lock is taken with the GIL
    // released (a thread holding it waits for the GIL at the end of its solve).
    std::unique_lock<std::mutex> lock(mutex_, std::defer_lock);
    {
      py::gil_scoped_release release;
      lock.lock();
    }
    for (std::size_t j = 0; j < count; ++j) {
      const auto r = static_cast<py::ssize_t>(j);
      Sphere& sphere = spheres_[j];
      sphere.center = Eigen::Vector3d(rows(r, 0), rows(r, 1), rows(r, 2));
      sphere.radius = rows(r, 3);
      sphere.velocity = Eigen::Vector3d(rows(r, 4), rows(r, 5), rows(r, 6));
    }
    const State state = x;
    const std::span<const Sphere> known(spheres_.data(), count);
    ControlCommand command;
    if (single_target) {
      const auto p = references.unchecked<1>();
      const Eigen::Vector3d target(p(0), p(1), p(2));
      py::gil_scoped_release release;
      command = controller_->step(state, t, target, known);
    } else {
      const auto p = references.unchecked<2>();
      for (std::size_t k = 0; k < references_.size(); ++k) {
        const auto r = static_cast<py::ssize_t>(k);
        references_[k] = Eigen::Vector3d(p(r, 0), p(r, 1), p(r, 2));
      }
      py::gil_scoped_release release;
      command = controller_->step(state, t, std::span<const Eigen::Vector3d>(references_), known);
    }
    const auto stages = static_cast<py::ssize_t>(command.predicted_positions.size());
    py::array_t<double> predicted({stages, py::ssize_t{3}});
    auto view = predicted.mutable_unchecked<2>();
    for (py::ssize_t k = 0; k < stages; ++k) {
      for (py::ssize_t axis = 0; axis < 3; ++axis) {
        view(k, axis) = command.predicted_positions[static_cast<std::size_t>(k)](axis);
      }
    }
    const Eigen::Vector3d u = command.u;
    return py::make_tuple(u, std::string(to_string(command.status)), command.iterations,
                          command.constraint_violation, predicted);
  }

  void reset() {
    const std::unique_lock<std::mutex> lock = locked();
    controller_->reset();
  }
  void set_external_acceleration(const Eigen::Vector3d& a) {
    const std::unique_lock<std::mutex> lock = locked();
    controller_->set_external_acceleration(a);
  }
  int horizon() const { return horizon_; }
  int capacity() const { return static_cast<int>(spheres_.size()); }

 private:
  /// This object's lock, taken with the GIL released (see step()).
  std::unique_lock<std::mutex> locked() {
    py::gil_scoped_release release;
    return std::unique_lock<std::mutex>(mutex_);
  }

  std::mutex mutex_;
  int horizon_;
  std::unique_ptr<Controller<Model>> controller_;
  std::vector<Sphere> spheres_;               // capacity
  std::vector<Eigen::Vector3d> references_;   // N + 1 (m)
};

template <class Model>
void bind_controller(py::module_& m, const char* name) {
  using Handle = ControllerHandle<Model>;
  py::class_<Handle>(m, name)
      .def(py::init<const Scenario&, int>(), py::arg("scenario"), py::arg("capacity"))
      .def("step", &Handle::step, py::arg("x"), py::arg("t"), py::arg("references"), py::arg("obstacles"))
      .def("reset", &Handle::reset)
      .def("set_external_acceleration", &Handle::set_external_acceleration, py::arg("acceleration"))
      .def_property_readonly("horizon", &Handle::horizon)
      .def_property_readonly("capacity", &Handle::capacity);
}

// ---------------------------------------------------------------------------------------
// The filter

/// The simulator's filter settings for a scenario (as in sim/closed_loop.cpp, which sets them
/// inline): the scenario's noise and initial uncertainty, the 99.9 % chi-square gate, a reset
/// after 5 s of rejections, wind estimation, and a small attitude random walk.
EkfParams simulator_ekf_params(const Scenario& s) {
  EkfParams params;
  params.process_noise = s.estimator.process_noise;
  params.initial_std_position = s.estimator.initial_std_position;
  params.initial_std_velocity = s.estimator.initial_std_velocity;
  params.initial_std_attitude = s.estimator.initial_std_attitude;
  params.nis_gate = 16.27;
  params.reset_after = 5.0;
  params.estimate_wind = true;
  params.attitude_process_noise = 0.001;
  return params;
}

/// The simulator's filter integrator: exact ZOH where the model has one, else RK4.
Integrator simulator_ekf_integrator(ModelKind model) {
  return model == ModelKind::DoubleIntegrator ? Integrator::Exact : Integrator::Rk4;
}

template <class Model>
class EkfHandle {
 public:
  using State = typename Model::State;
  using Input = typename Model::Input;
  using Filter = Ekf<Model>;

  EkfHandle(Integrator integrator, double dt, const EkfParams& params)
      : ekf_(DiscreteModel<Model>(Model{}, integrator, dt), params) {}

  void reset(const Eigen::VectorXd& x0, double time, const std::optional<Eigen::MatrixXd>& p0) {
    const State x = checked_state(x0, "x0");
    if (!p0) {
      ekf_.reset(x, time);
      return;
    }
    if (p0->rows() != Model::kNx || p0->cols() != Model::kNx) {
      throw std::invalid_argument("covariance must be " + std::to_string(Model::kNx) + " x " +
                                  std::to_string(Model::kNx));
    }
    const typename Model::StateMatrix p(*p0);
    if (!p.allFinite()) throw std::invalid_argument("covariance is not finite");
    if ((p - p.transpose()).cwiseAbs().maxCoeff() > 1e-9 * p.cwiseAbs().maxCoeff()) {
      throw std::invalid_argument("covariance must be symmetric");
    }
    if (Eigen::LLT<typename Model::StateMatrix>(p).info() != Eigen::Success) {
      throw std::invalid_argument("covariance must be positive definite");
    }
    ekf_.reset(x, p, time);
  }

  void predict(const Eigen::VectorXd& u) {
    if (u.size() != Model::kNu) throw std::invalid_argument("u must have " + std::to_string(Model::kNu) + " entries");
    if (!u.allFinite()) throw std::invalid_argument("u is not finite");
    ekf_.predict(Input(u));
  }

  /// (accepted, reset, nis (NaN when not computed), innovation (3,)). A non-finite position
  /// is a bad fix, which the filter ignores (as the simulator's glitches); a sigma that is
  /// not finite and > 0 is a bad argument.
  py::tuple update(const Eigen::Vector3d& position, double sigma, bool valid) {
    if (!(sigma > 0.0) || !std::isfinite(sigma)) {
      throw std::invalid_argument("sigma must be finite and > 0, got " + py::repr(py::float_(sigma)).cast<std::string>());
    }
    GnssFix fix;
    fix.time = ekf_.time();
    fix.position = position;
    fix.sigma = sigma;
    fix.valid = valid;
    const EkfUpdateResult result = ekf_.update_position(fix);
    const Eigen::Vector3d innovation = result.innovation;
    return py::make_tuple(result.accepted, result.reset, result.nis, innovation);
  }

  State state() const { return ekf_.state(); }
  typename Model::StateMatrix covariance() const { return ekf_.covariance(); }
  typename Filter::FilterMatrix filter_covariance() const { return ekf_.filter_covariance(); }
  Eigen::Vector3d position_std() const { return ekf_.position_std(); }
  Eigen::Vector3d wind_estimate() const { return ekf_.wind_estimate(); }
  double time() const { return ekf_.time(); }
  double nees(const Eigen::VectorXd& truth) const { return ekf_.nees(checked_state(truth, "truth")); }
  std::int64_t reset_count() const { return ekf_.reset_count(); }
  std::int64_t rejected_in_a_row() const { return ekf_.rejected_in_a_row(); }

 private:
  static State checked_state(const Eigen::VectorXd& x, const char* what) {
    if (x.size() != Model::kNx) {
      throw std::invalid_argument(std::string(what) + " must have " + std::to_string(Model::kNx) + " entries, got " +
                                  std::to_string(x.size()));
    }
    if (!x.allFinite()) throw std::invalid_argument(std::string(what) + " is not finite");
    return State(x);
  }

  Filter ekf_;
};

template <class Model>
void bind_ekf(py::module_& m, const char* name) {
  using Handle = EkfHandle<Model>;
  py::class_<Handle>(m, name)
      .def(py::init<Integrator, double, const EkfParams&>(), py::arg("integrator"), py::arg("dt"), py::arg("params"))
      .def("reset", &Handle::reset, py::arg("x0"), py::arg("time") = 0.0, py::arg("covariance") = py::none())
      .def("predict", &Handle::predict, py::arg("u"))
      .def("update", &Handle::update, py::arg("position"), py::arg("sigma"), py::arg("valid") = true)
      .def_property_readonly("state", &Handle::state)
      .def_property_readonly("covariance", &Handle::covariance)
      .def_property_readonly("filter_covariance", &Handle::filter_covariance)
      .def_property_readonly("position_std", &Handle::position_std)
      .def_property_readonly("wind_estimate", &Handle::wind_estimate)
      .def_property_readonly("time", &Handle::time)
      .def_property_readonly("reset_count", &Handle::reset_count)
      .def_property_readonly("rejected_in_a_row", &Handle::rejected_in_a_row)
      .def("nees", &Handle::nees, py::arg("truth"));
}

}  // namespace
}  // namespace sidestep::python

PYBIND11_MODULE(_core, m) {
  namespace sp = sidestep::python;
  using sidestep::Scenario;
  m.doc() = "sidestep's C++ core (use the `sidestep` package, not this module)";

  py::enum_<sidestep::Integrator>(m, "Integrator")
      .value("euler", sidestep::Integrator::Euler)
      .value("exact", sidestep::Integrator::Exact)
      .value("rk4", sidestep::Integrator::Rk4);

  py::class_<Scenario>(m, "Scenario")
      .def_readonly("name", &Scenario::name)
      .def_readonly("description", &Scenario::description)
      .def_readonly("source_file", &Scenario::source_file)
      .def_property_readonly("model", [](const Scenario& s) { return sp::model_word(s.model); })
      .def_property_readonly("controller_type",
                             [](const Scenario& s) {
                               return s.controller.type == sidestep::ControllerKind::Nmpc ? "nmpc" : "linear_mpc";
                             })
      .def_property_readonly("has_estimator",
                             [](const Scenario& s) { return s.estimator.type == sidestep::EstimatorKind::Ekf; })
      .def_readonly("dt", &Scenario::dt)
      .def_readonly("duration", &Scenario::duration)
      .def_property_readonly("steps", &Scenario::steps)
      .def_property_readonly("horizon", [](const Scenario& s) { return s.controller.horizon; })
      .def_property_readonly("obstacle_count", [](const Scenario& s) { return s.obstacles.size(); })
      .def_property_readonly("seed", [](const Scenario& s) { return s.simulation.seed; })
      .def_property_readonly("ekf_integrator",
                             [](const Scenario& s) { return sp::simulator_ekf_integrator(s.model); })
      .def("to_dict", &sp::scenario_to_dict);

  m.def("parse_scenario_checked", &sp::parse_checked, py::arg("text"), py::arg("file"));
  m.def("load_scenario_checked", &sp::load_checked, py::arg("path"));
  m.def("simulate", &sp::run_simulation, py::arg("scenario"), py::arg("seed"), py::arg("with_trajectory"));

  sp::bind_controller<sidestep::ThrustAttitude>(m, "ControllerThrustAttitude");
  sp::bind_controller<sidestep::DoubleIntegrator>(m, "ControllerDoubleIntegrator");

  py::class_<sidestep::EkfParams>(m, "EkfParams")
      .def(py::init<>())
      .def_readwrite("process_noise", &sidestep::EkfParams::process_noise)
      .def_readwrite("attitude_process_noise", &sidestep::EkfParams::attitude_process_noise)
      .def_readwrite("initial_std_position", &sidestep::EkfParams::initial_std_position)
      .def_readwrite("initial_std_velocity", &sidestep::EkfParams::initial_std_velocity)
      .def_readwrite("initial_std_attitude", &sidestep::EkfParams::initial_std_attitude)
      .def_readwrite("nis_gate", &sidestep::EkfParams::nis_gate)
      .def_readwrite("reset_after", &sidestep::EkfParams::reset_after)
      .def_readwrite("estimate_wind", &sidestep::EkfParams::estimate_wind)
      .def_readwrite("wind_process_noise", &sidestep::EkfParams::wind_process_noise)
      .def_readwrite("initial_std_wind", &sidestep::EkfParams::initial_std_wind);
  m.def("simulator_ekf_params", &sp::simulator_ekf_params, py::arg("scenario"));

  sp::bind_ekf<sidestep::ThrustAttitude>(m, "EkfThrustAttitude");
  sp::bind_ekf<sidestep::DoubleIntegrator>(m, "EkfDoubleIntegrator");
}
