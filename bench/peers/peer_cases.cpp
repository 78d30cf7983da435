// The sidestep side of the peer benchmark (bench/peers/run):
//
//   peer_cases record OUT.json [--smoke | --case field-16-n20]
//       flies sidestep's closed loop (sidestep::simulate) once per case and writes every
//       case's OCP (model, N, ts, weights, bounds, spheres, safety margin, solver settings,
//       as nmpc_params(scenario) gives them) and the recorded sequence of TRUE states and
//       times to OUT.json; the peers (bench/peers/peers.py) replay exactly these problems.
//   peer_cases replay CASES.json OUT.json [--repeats R]
//       replays every case (R times, default 1; each step's time is the fastest of the R) through one Nmpc<ThrustAttitude> per case (shifted warm start
//       from step to step, as in the loop; cold hover start at the first step) and writes,
//       per step, the wall and thread-CPU time of Nmpc::step (ms), its status, iteration
//       count, the plan u_0..u_{N-1} (planned_inputs()) and, untimed, its cost f(z) and
//       violation as sidestep computes them (to check the shared scoring in ocp.py).
//
// Cases (SPEC 1 problem, no route guidance: every stage is pulled to the target):
//   static-obstacle   the seed's static case at N = 20 (one sphere)
//   dynamic-obstacle  the seed's moving sphere at N = 20
//   field-4           the static case plus 3 spheres around its path, N = 20
//   field-16          the static case plus 15 spheres around its path, N = 40
// The extra spheres are placed by bench/replay_spheres.hpp, as in bench/bench_nmpc.cpp: a
// third of them reach 0.3 m into their keep-out shell, so that their constraints are active;
// the rest stand 1 m clear, off to alternating sides.
// --smoke records only the static case and only its first 10 steps. --case field-16-n20
// records only bench_nmpc's BM_Replay/N:20/spheres:16 problems (the static case at N = 20
// plus 15 spheres around its path), which are not one of the four: some of its steps have
// no feasible plan (bench/peers/feasibility.py shows which).
//
// Exit codes: 0 done, 2 usage or bad input (message on stderr, nothing written).

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <exception>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "../replay_spheres.hpp"
#include "sidestep/io/scenario_loader.hpp"
#include "sidestep/ocp/nmpc.hpp"
#include "sidestep/sim/closed_loop.hpp"
#include "sidestep/sim/controller_factory.hpp"

namespace {

using nlohmann::json;
using sidestep::Nmpc;
using sidestep::NmpcParams;
using sidestep::Scenario;
using sidestep::Sphere;
using sidestep::ThrustAttitude;

/// A bad input file or value (exit 2).
struct InputError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

json vec_json(const Eigen::Ref<const Eigen::VectorXd>& v) {
  json a = json::array();
  for (Eigen::Index i = 0; i < v.size(); ++i) a.push_back(v(i));
  return a;
}

/// A scenario of the benchmark: the seed's file, SPEC 1's problem (no guidance), horizon N.
Scenario seed_scenario(const std::string& file, int horizon) {
  Scenario s = sidestep::load_scenario(std::string(SIDESTEP_SOURCE_DIR) + "/scenarios/" + file);
  s.guidance.type = sidestep::GuidanceKind::None;
  s.controller.horizon = horizon;
  return s;
}

using sidestep::bench::add_spheres;  // bench/replay_spheres.hpp

/// One case: the OCP as the NMPC poses it, and the recorded closed loop.
json record_case(const std::string& name, const Scenario& s, const sidestep::RunResult& run,
                 std::size_t max_steps) {
  const NmpcParams p = sidestep::nmpc_params(s);
  const sidestep::ThrustAttitudeParams model{};
  json c;
  c["name"] = name;
  c["N"] = p.horizon;
  c["dt"] = p.sample_time;
  c["integrator"] = "euler";
  c["model"] = {{"name", "thrust_attitude"},
                {"drag", {model.drag_x, model.drag_y, model.drag_z}},
                {"gain", {model.gain_roll, model.gain_pitch}},
                {"tau", {model.tau_roll, model.tau_pitch}},
                {"gravity", model.gravity}};
  c["weights"] = {{"position", p.weights.position},
                  {"velocity", p.weights.velocity},
                  {"input", p.weights.input},
                  {"terminal_position", p.weights.terminal_position},
                  {"terminal_velocity", p.weights.terminal_velocity}};
  c["input_min"] = vec_json(p.input_min);
  c["input_max"] = vec_json(p.input_max);
  c["input_reference"] = vec_json(ThrustAttitude{}.hover_input());
  c["safety_margin"] = p.safety_margin;
  json spheres = json::array();
  for (const Sphere& sphere : s.obstacles) {
    spheres.push_back({{"center", vec_json(sphere.center)},
                       {"velocity", vec_json(sphere.velocity)},
                       {"radius", sphere.radius}});
  }
  c["spheres"] = spheres;
  c["target"] = vec_json(s.target_position);
  c["solver"] = {{"tolerance", p.tolerance},
                 {"constraint_tolerance", p.constraint_tolerance},
                 {"max_iterations", p.max_iterations},
                 {"time_limit", p.time_limit},
                 {"method", p.method == sidestep::InnerMethod::Panoc ? "panoc" : "newton"}};
  const sidestep::RunSummary& sum = run.summary;
  c["recording"] = {{"reached", sum.reached},
                    {"collision", sum.collision},
                    {"min_clearance", sum.min_clearance.value_or(-1.0)},
                    {"steps_not_converged", sum.steps_not_converged}};
  json times = json::array(), states = json::array();
  for (std::size_t k = 0; k < run.log.steps.size() && k < max_steps; ++k) {
    const sidestep::StepRecord& row = run.log.steps[k];
    ThrustAttitude::State x;
    x << row.position, row.velocity, row.attitude;
    times.push_back(row.t);
    states.push_back(vec_json(x));
  }
  c["times"] = times;
  c["states"] = states;
  std::fprintf(stderr,
               "peer_cases: recorded %-16s N=%d spheres=%zu steps=%zu: reached %d, collision %d, "
               "min clearance %.3f m\n",
               name.c_str(), p.horizon, s.obstacles.size(), times.size(), sum.reached ? 1 : 0,
               sum.collision ? 1 : 0, sum.min_clearance.value_or(-1.0));
  return c;
}

std::vector<Eigen::Vector3d> positions(const sidestep::RunResult& run) {
  std::vector<Eigen::Vector3d> path;
  for (const sidestep::StepRecord& row : run.log.steps) path.push_back(row.position);
  return path;
}

/// Writes `doc` to `path` atomically (a temporary beside it, then renamed).
void write_json(const std::string& path, const json& doc) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp);
    if (!out) throw std::runtime_error("cannot write " + tmp);
    out << doc.dump() << '\n';
    if (!out) throw std::runtime_error("cannot write " + tmp);
  }
  std::filesystem::rename(tmp, path);
}

/// What record() writes: the four cases, the smoke run's 10 static steps, or the one
/// field-16-n20 case.
enum class Record { All, Smoke, Field16N20 };

int record(const std::string& out, Record what) {
  const std::size_t all = static_cast<std::size_t>(-1);
  const bool smoke = what == Record::Smoke;
  json cases = json::array();
  const Scenario stat20 = seed_scenario("static-obstacle.yaml", 20);
  const sidestep::RunResult stat20_run = sidestep::simulate(stat20);
  if (what == Record::Field16N20) {
    Scenario field16 = stat20;
    add_spheres(field16, 16, positions(stat20_run));
    cases.push_back(record_case("field-16-n20", field16, sidestep::simulate(field16), all));
    write_json(out, json{{"cases", cases}});
    return 0;
  }
  cases.push_back(record_case("static-obstacle", stat20, stat20_run, smoke ? 10 : all));
  if (!smoke) {
    const Scenario dyn20 = seed_scenario("dynamic-obstacle.yaml", 20);
    cases.push_back(record_case("dynamic-obstacle", dyn20, sidestep::simulate(dyn20), all));

    Scenario field4 = stat20;
    add_spheres(field4, 4, positions(stat20_run));
    cases.push_back(record_case("field-4", field4, sidestep::simulate(field4), all));

    const Scenario stat40 = seed_scenario("static-obstacle.yaml", 40);
    Scenario field16 = stat40;
    add_spheres(field16, 16, positions(sidestep::simulate(stat40)));
    cases.push_back(record_case("field-16", field16, sidestep::simulate(field16), all));
  }
  write_json(out, json{{"cases", cases}});
  return 0;
}

// ---- replay ----

template <class T>
T field(const json& j, const char* key, const std::string& where) {
  if (!j.contains(key)) throw InputError(where + ": missing key '" + key + "'");
  try {
    return j.at(key).get<T>();
  } catch (const json::exception& e) {
    throw InputError(where + "." + key + ": " + e.what());
  }
}

Eigen::VectorXd vector_field(const json& j, const char* key, const std::string& where,
                             Eigen::Index size) {
  const std::vector<double> v = field<std::vector<double>>(j, key, where);
  if (static_cast<Eigen::Index>(v.size()) != size) {
    throw InputError(where + "." + key + ": expected " + std::to_string(size) + " numbers");
  }
  return Eigen::Map<const Eigen::VectorXd>(v.data(), size);
}

double thread_cpu_seconds() {
  timespec now{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &now);
  return static_cast<double>(now.tv_sec) + 1e-9 * static_cast<double>(now.tv_nsec);
}

json replay_case(const json& c, const std::string& where, int repeats) {
  NmpcParams p;
  p.horizon = field<int>(c, "N", where);
  p.sample_time = field<double>(c, "dt", where);
  p.integrator = sidestep::Integrator::Euler;
  const json w = field<json>(c, "weights", where);
  p.weights.position = field<double>(w, "position", where + ".weights");
  p.weights.velocity = field<double>(w, "velocity", where + ".weights");
  p.weights.input = field<double>(w, "input", where + ".weights");
  p.weights.terminal_position = field<double>(w, "terminal_position", where + ".weights");
  p.weights.terminal_velocity = field<double>(w, "terminal_velocity", where + ".weights");
  p.input_min = vector_field(c, "input_min", where, 3);
  p.input_max = vector_field(c, "input_max", where, 3);
  p.safety_margin = field<double>(c, "safety_margin", where);
  const json solver = field<json>(c, "solver", where);
  p.tolerance = field<double>(solver, "tolerance", where + ".solver");
  p.constraint_tolerance = field<double>(solver, "constraint_tolerance", where + ".solver");
  p.max_iterations = field<int>(solver, "max_iterations", where + ".solver");
  p.time_limit = field<double>(solver, "time_limit", where + ".solver");
  const std::string method = field<std::string>(solver, "method", where + ".solver");
  if (method != "newton" && method != "panoc") {
    throw InputError(where + ".solver.method: expected newton or panoc, got " + method);
  }
  p.method = method == "panoc" ? sidestep::InnerMethod::Panoc : sidestep::InnerMethod::GaussNewton;

  std::vector<Sphere> spheres;
  for (const json& js : field<json>(c, "spheres", where)) {
    Sphere s;
    s.center = vector_field(js, "center", where + ".spheres", 3);
    s.velocity = vector_field(js, "velocity", where + ".spheres", 3);
    s.radius = field<double>(js, "radius", where + ".spheres");
    spheres.push_back(s);
  }
  p.max_obstacles = static_cast<int>(spheres.size());
  const Eigen::Vector3d target = vector_field(c, "target", where, 3);
  const std::vector<double> times = field<std::vector<double>>(c, "times", where);
  const json states = field<json>(c, "states", where);
  if (states.size() != times.size()) throw InputError(where + ": states and times differ in length");
  std::vector<ThrustAttitude::State> xs;
  for (const json& x : states) {
    if (!x.is_array() || x.size() != 8) throw InputError(where + ".states: expected 8 numbers");
    ThrustAttitude::State s;
    for (int i = 0; i < 8; ++i) s(i) = x[static_cast<std::size_t>(i)].get<double>();
    xs.push_back(s);
  }

  Nmpc<ThrustAttitude> controller(ThrustAttitude{}, p);  // throws invalid_argument on bad p
  sidestep::NmpcProblem<ThrustAttitude> scorer = controller.problem();  // f(z) of each plan
  scorer.set_reference(target);
  const std::span<const Sphere> obstacles(spheres);
  json status = json::array(), iterations = json::array(), inputs = json::array(),
       costs = json::array(), violations = json::array();
  std::vector<double> solve_ms(xs.size(), std::numeric_limits<double>::infinity());
  std::vector<double> cpu_ms(xs.size(), std::numeric_limits<double>::infinity());
  for (int repeat = 0; repeat < repeats; ++repeat) {
    controller.reset();  // every replay flies the same sequence from a cold start
    for (std::size_t k = 0; k < xs.size(); ++k) {
      const double cpu_started = thread_cpu_seconds();
      const auto started = std::chrono::steady_clock::now();
      const sidestep::ControlCommand command =
          controller.step(xs[k], times[k], target, obstacles);
      const auto finished = std::chrono::steady_clock::now();
      const double cpu = thread_cpu_seconds() - cpu_started;
      // The fastest of the repeats: the solve is deterministic, the machine's load is not.
      solve_ms[k] = std::min(solve_ms[k], 1e3 * std::chrono::duration<double>(finished - started).count());
      cpu_ms[k] = std::min(cpu_ms[k], 1e3 * cpu);
      if (repeat > 0) continue;
      status.push_back(std::string(sidestep::to_string(command.status)));
      iterations.push_back(command.iterations);
      inputs.push_back(vec_json(controller.planned_inputs()));
      // sidestep's own f(z) and max(0, max c) of the plan, to check ocp.py's scoring against.
      // On a copy with the target as reference: a braking fallback leaves the controller's
      // problem pulled to its stopping point (the next step sets the target again).
      scorer.set_initial_state(xs[k]);
      costs.push_back(scorer.cost(controller.planned_inputs()));
      violations.push_back(command.constraint_violation);
    }
  }
  return json{{"name", field<std::string>(c, "name", where)},
              {"solve_ms", solve_ms},
              {"cpu_ms", cpu_ms},
              {"status", status},
              {"iterations", iterations},
              {"inputs", inputs},
              {"cost", costs},
              {"violation", violations}};
}

int replay(const std::string& cases_path, const std::string& out, int repeats) {
  std::ifstream in(cases_path);
  if (!in) throw InputError(cases_path + ": cannot read");
  json doc;
  try {
    doc = json::parse(in);
  } catch (const json::exception& e) {
    throw InputError(cases_path + ": not JSON: " + e.what());
  }
  const json cases = field<json>(doc, "cases", cases_path);
  json results = json::array();
  for (std::size_t i = 0; i < cases.size(); ++i) {
    results.push_back(
        replay_case(cases[i], cases_path + ": cases[" + std::to_string(i) + "]", repeats));
  }
  write_json(out, json{{"cases", results}});
  return 0;
}

int usage() {
  std::fprintf(stderr,
               "usage: peer_cases record OUT.json [--smoke | --case field-16-n20]\n"
               "       peer_cases replay CASES.json OUT.json [--repeats R]\n");
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  const std::vector<std::string> args(argv + 1, argv + argc);
  try {
    if (args.size() >= 2 && args[0] == "record") {
      if (args.size() == 2) return record(args[1], Record::All);
      if (args.size() == 3 && args[2] == "--smoke") return record(args[1], Record::Smoke);
      if (args.size() == 4 && args[2] == "--case" && args[3] == "field-16-n20") {
        return record(args[1], Record::Field16N20);
      }
      return usage();
    }
    if (args.size() == 3 && args[0] == "replay") return replay(args[1], args[2], 1);
    if (args.size() == 5 && args[0] == "replay" && args[3] == "--repeats") {
      const int repeats = std::atoi(args[4].c_str());
      if (repeats < 1) {
        std::fprintf(stderr, "peer_cases: --repeats must be an integer >= 1 (got %s)\n",
                     args[4].c_str());
        return 2;
      }
      return replay(args[1], args[2], repeats);
    }
    return usage();
  } catch (const InputError& e) {
    std::fprintf(stderr, "peer_cases: %s\n", e.what());
    return 2;
  } catch (const std::invalid_argument& e) {
    std::fprintf(stderr, "peer_cases: bad problem: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "peer_cases: %s\n", e.what());
    return 2;
  }
}
