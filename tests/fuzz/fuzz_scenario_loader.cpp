// libFuzzer entry on the scenario loader + validator (scenario_fuzz.hpp); built with clang by
// scripts/fuzz, and with g++ into sidestep_fuzz_replay, which runs it over the corpus in ctest.

#include <Eigen/Core>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "scenario_fuzz.hpp"
#include "sidestep/io/run_writer.hpp"
#include "sidestep/io/scenario_loader.hpp"
#include "sidestep/model/double_integrator.hpp"
#include "sidestep/model/thrust_attitude.hpp"
#include "sidestep/sim/closed_loop.hpp"
#include "sidestep/sim/controller_factory.hpp"

namespace sidestep::fuzz {
namespace {

using namespace scenario_limits;

[[noreturn]] void broken(const char* promise, const std::string& detail = "") {
  std::fprintf(stderr, "fuzz: broken promise: %s%s%s\n", promise, detail.empty() ? "" : ": ", detail.c_str());
  std::abort();
}

void require(bool condition, const char* promise, const std::string& detail = "") {
  if (!condition) broken(promise, detail);
}

bool finite(double x) { return std::isfinite(x); }
template <class Derived>
bool finite(const Eigen::MatrixBase<Derived>& v) {
  return v.allFinite();
}

/// Valid UTF-8; `printable`: also without C0 control bytes or DEL (tab allowed).
bool utf8(std::string_view text, bool printable) {
  for (std::size_t i = 0; i < text.size();) {
    const auto c = static_cast<unsigned char>(text[i]);
    if (c < 0x80) {
      if (printable && ((c < 0x20 && c != '\t') || c == 0x7F)) return false;
      ++i;
      continue;
    }
    std::size_t length = 0;
    unsigned low = 0x80, high = 0xBF;
    if (c >= 0xC2 && c <= 0xDF) {
      length = 2;
    } else if (c >= 0xE0 && c <= 0xEF) {
      length = 3;
      if (c == 0xE0) low = 0xA0;
      if (c == 0xED) high = 0x9F;
    } else if (c >= 0xF0 && c <= 0xF4) {
      length = 4;
      if (c == 0xF0) low = 0x90;
      if (c == 0xF4) high = 0x8F;
    } else {
      return false;
    }
    if (i + length > text.size()) return false;
    const auto second = static_cast<unsigned char>(text[i + 1]);
    if (second < low || second > high) return false;
    for (std::size_t k = 2; k < length; ++k) {
      const auto next = static_cast<unsigned char>(text[i + k]);
      if (next < 0x80 || next > 0xBF) return false;
    }
    i += length;
  }
  return true;
}

bool printable_utf8(std::string_view text) { return utf8(text, true); }

bool valid_name(const std::string& name) {
  if (name.empty()) return false;
  for (const char c : name) {
    const bool ok = (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}

void check_issues(const ScenarioError& error, const char* file) {
  require(!error.issues().empty(), "a ScenarioError carries at least one issue");
  require(error.issues().size() <= kMaxIssues + 1, "at most kMaxIssues issues (+1 summary line)");
  for (const ScenarioIssue& issue : error.issues()) {
    require(issue.file == file, "every issue names the file", issue.file);
    require(issue.line >= 0, "lines are >= 0");
    require(!issue.message.empty(), "every issue says what is wrong", issue.key_path);
    require(printable_utf8(issue.message), "messages are printable UTF-8", issue.message);
    require(printable_utf8(issue.key_path), "key paths are printable UTF-8", issue.key_path);
    require(printable_utf8(issue.to_string()), "to_string() is printable UTF-8");
  }
}

/// What scenario.hpp says the loader guarantees.
void check_invariants(const Scenario& s) {
  require(valid_name(s.name), "name matches [A-Za-z0-9_-]+", s.name);
  require(utf8(s.description, false), "description is UTF-8 text");
  require(finite(s.dt) && s.dt > 0.0 && s.dt <= kMaxDt, "dt in (0, kMaxDt]");
  require(finite(s.duration) && s.duration > 0.0, "duration finite and > 0");
  require(s.steps() >= 1 && s.steps() <= kMaxSteps, "1 <= steps <= kMaxSteps", std::to_string(s.steps()));
  require(finite(s.start_position) && finite(s.start_velocity) && finite(s.start_attitude), "start finite");
  require(finite(s.target_position), "target finite");
  require(finite(s.target_tolerance) && s.target_tolerance > 0.0, "tolerance > 0");
  require(s.obstacles.size() <= static_cast<std::size_t>(kMaxObstacles), "at most kMaxObstacles spheres");
  for (const Sphere& sphere : s.obstacles) {
    require(finite(sphere.center) && finite(sphere.velocity), "sphere finite");
    require(finite(sphere.radius) && sphere.radius > 0.0, "radius > 0");
    require((s.start_position - sphere.center).norm() >= sphere.radius, "start outside every sphere at t = 0");
    require((s.target_position - sphere.center).norm() >= sphere.radius, "target outside every sphere at t = 0");
  }
  require(finite(s.safety_margin) && s.safety_margin >= 0.0, "safety_margin >= 0");

  const ControllerConfig& c = s.controller;
  require(c.horizon >= 1 && c.horizon <= kMaxHorizon, "1 <= horizon <= kMaxHorizon");
  require(c.type != ControllerKind::LinearMpc || s.model == ModelKind::DoubleIntegrator,
          "linear_mpc only on double_integrator");
  if (s.model == ModelKind::ThrustAttitude) {
    require(c.integrator == Integrator::Euler || c.integrator == Integrator::Rk4, "thrust_attitude: euler | rk4");
  } else {
    require(c.integrator == Integrator::Euler || c.integrator == Integrator::Exact,
            "double_integrator: euler | exact");
  }
  const CostWeights& w = c.weights;
  for (const double weight : {w.position, w.velocity, w.input, w.terminal_position, w.terminal_velocity}) {
    require(finite(weight) && weight >= 0.0, "weights finite and >= 0");
  }
  require(finite(c.input_min) && finite(c.input_max), "input bounds finite");
  require((c.input_min.array() <= c.input_max.array()).all(), "input_min <= input_max");
  require(finite(c.solver.tolerance) && c.solver.tolerance > 0.0, "solver.tolerance > 0");
  require(c.solver.max_iterations >= 1 && c.solver.max_iterations <= kMaxSolverIterations, "max_iterations in range");
  require(finite(c.solver.time_limit) && c.solver.time_limit > 0.0, "solver.time_limit > 0");
  const double n_spheres = static_cast<double>(s.obstacles.size());
  if (c.type == ControllerKind::Nmpc) {
    require(c.horizon * n_spheres <= static_cast<double>(kMaxObstacleConstraints), "N M <= kMaxObstacleConstraints");
  }
  require(s.steps() * (n_spheres + c.horizon + 1.0) <= kMaxLoggedPositions, "K (M + N + 1) <= kMaxLoggedPositions");

  const EstimatorConfig& e = s.estimator;
  require(finite(e.process_noise) && e.process_noise >= 0.0, "estimator.process_noise >= 0");
  for (const double std : {e.initial_std_position, e.initial_std_velocity, e.initial_std_attitude}) {
    require(finite(std) && std > 0.0, "initial_std > 0");
  }
  require(finite(e.gnss.rate) && e.gnss.rate > 0.0 && e.gnss.rate <= kMaxGnssRate, "gnss.rate in (0, kMaxGnssRate]");
  require(finite(e.gnss.sigma) && e.gnss.sigma > 0.0, "gnss.sigma > 0");
  require(e.gnss.outages.size() <= static_cast<std::size_t>(kMaxGnssIntervals), "at most kMaxGnssIntervals outages");
  for (const auto& [start, end] : e.gnss.outages) {
    require(finite(start) && finite(end) && start < end, "outage start < end");
  }
  require(e.gnss.glitches.size() <= static_cast<std::size_t>(kMaxGnssIntervals), "at most kMaxGnssIntervals glitches");
  for (const GnssGlitch& g : e.gnss.glitches) {
    require(finite(g.start) && finite(g.end) && g.start < g.end && finite(g.offset), "glitch start < end, finite");
  }
  require(finite(s.disturbance.process_noise) && s.disturbance.process_noise >= 0.0, "disturbance.process_noise >= 0");
  require(finite(s.disturbance.wind), "wind finite");
  if (s.sensing) {
    require(finite(s.sensing->range) && s.sensing->range > 0.0, "sensing.range > 0");
    require(finite(s.sensing->sigma) && s.sensing->sigma >= 0.0, "sensing.sigma >= 0");
  }
  require(finite(s.guidance.speed) && s.guidance.speed > 0.0 && s.guidance.speed <= kMaxGuidanceSpeed,
          "guidance.speed in (0, kMaxGuidanceSpeed]");
  require(s.simulation.substeps >= 1 && s.simulation.substeps <= kMaxSubsteps, "substeps in [1, kMaxSubsteps]");
}

/// What reads a Scenario must accept every one the loader returns.
void check_consumers(const Scenario& s) {
  for (const ScenarioIssue& warning : scenario_warnings(s)) {
    require(printable_utf8(warning.to_string()), "warnings are printable UTF-8");
  }
  const std::string json = scenario_json(s);  // throws on text nlohmann cannot encode
  require(nlohmann::json::accept(json), "scenario.json is JSON");

  // A controller for a small problem (setup may allocate; its size is bounded here so that
  // fuzzing stays fast); a tiny run is flown end to end and written to text.
  const double size = static_cast<double>(s.controller.horizon) * static_cast<double>(s.obstacles.size() + 1);
  if (size > 2000.0) return;
  if (s.model == ModelKind::ThrustAttitude) {
    require(make_controller<ThrustAttitude>(s) != nullptr, "a controller for every valid scenario");
  } else {
    require(make_controller<DoubleIntegrator>(s) != nullptr, "a controller for every valid scenario");
  }
  // ~1 ms under ASan: a fuzzer that makes many valid inputs still runs hundreds per second.
  const bool tiny = s.steps() <= 10 && s.controller.horizon <= 10 && s.obstacles.size() <= 4 &&
                    s.simulation.substeps <= 10 && s.controller.solver.max_iterations <= 200 &&
                    s.controller.solver.time_limit <= 0.01;
  if (!tiny) return;
  const RunResult result = simulate(s);
  require(result.summary.steps == s.steps(), "the run has K steps");
  require(nlohmann::json::accept(summary_json(result.summary)), "summary.json is JSON");
  const std::string csv = trajectory_csv(s, result.log);
  require(!csv.empty() && csv.back() == '\n', "trajectory.csv ends with a newline");
}

}  // namespace

Outcome fuzz_one(std::string_view bytes) {
  static constexpr const char* kFile = "<fuzz>";
  Scenario scenario;
  try {
    scenario = parse_scenario(std::string(bytes), kFile);
  } catch (const ScenarioError& error) {
    check_issues(error, kFile);
    return Outcome::Rejected;
  } catch (const std::exception& error) {
    broken("parse_scenario throws only ScenarioError", error.what());
  } catch (...) {
    broken("parse_scenario throws only ScenarioError", "a non-std exception");
  }
  check_invariants(scenario);
  try {
    check_consumers(scenario);
  } catch (const std::exception& error) {
    broken("a valid scenario is accepted by what reads it", error.what());
  }
  return Outcome::Accepted;
}

}  // namespace sidestep::fuzz

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  sidestep::fuzz::fuzz_one(std::string_view(reinterpret_cast<const char*>(data), size));
  return 0;
}
