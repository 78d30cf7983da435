#include "sidestep/io/run_writer.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <system_error>

namespace sidestep {
namespace {

// Shortest text that reads back to the same double: exact and deterministic.
void append_number(std::string& out, double value) {
  char buffer[32];
  const auto [end, ec] = std::to_chars(buffer, buffer + sizeof(buffer), value);
  if (ec != std::errc()) throw std::runtime_error("cannot format a number");
  out.append(buffer, end);
}

void append_numbers(std::string& out, const Eigen::Ref<const Eigen::VectorXd>& values) {
  for (Eigen::Index i = 0; i < values.size(); ++i) {
    out.push_back(',');
    append_number(out, values(i));
  }
}

void append_empty(std::string& out, int count) { out.append(static_cast<std::size_t>(count), ','); }

// The reason of a failed stream operation: errno of the system call that failed, when the
// library left one (it does for open, write and close on Linux), else nothing.
std::string stream_error() {
  return errno != 0 ? std::string(": ") + std::strerror(errno) : std::string();
}

void write_file(const std::filesystem::path& path, const std::string& text) {
  errno = 0;
  std::ofstream file(path, std::ios::binary | std::ios::trunc);
  if (!file) throw std::runtime_error("cannot open " + path.string() + " for writing" + stream_error());
  file.write(text.data(), static_cast<std::streamsize>(text.size()));
  file.close();
  if (!file) throw std::runtime_error("cannot write " + path.string() + stream_error());
}

/// ".<name>.<kind>-<pid>-<n>": hidden (`sidestep report` skips dot folders), beside the
/// destination so that a rename moves it, unique per process and per call.
std::string sibling_name(const std::string& name, const char* kind) {
  static std::atomic<unsigned> counter{0};
  return "." + name + "." + kind + "-" + std::to_string(::getpid()) + "-" + std::to_string(counter++);
}

/// Puts the complete folder `temp` at `destination`, replacing what is there. On Linux the two
/// are swapped in one step (renameat2 RENAME_EXCHANGE), so `destination` is never missing; where
/// the file system cannot, the old folder is renamed away, the new one in, the old one removed
/// (and put back if the second rename fails). Throws std::runtime_error.
void replace_directory(const std::filesystem::path& temp, const std::filesystem::path& destination) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (::rename(temp.c_str(), destination.c_str()) == 0) return;  // nothing there, or an empty folder
  if (errno != EEXIST && errno != ENOTEMPTY && errno != ENOTDIR && errno != EISDIR) {
    throw std::runtime_error("cannot rename " + temp.string() + " to " + destination.string() + ": " +
                             std::strerror(errno));
  }
#ifdef RENAME_EXCHANGE
  if (::renameat2(AT_FDCWD, temp.c_str(), AT_FDCWD, destination.c_str(), RENAME_EXCHANGE) == 0) {
    fs::remove_all(temp, ec);  // now the old run
    return;
  }
#endif
  const fs::path old = destination.parent_path() / sibling_name(destination.filename().string(), "old");
  if (::rename(destination.c_str(), old.c_str()) != 0) {
    throw std::runtime_error("cannot move the old " + destination.string() + " away: " + std::strerror(errno));
  }
  if (::rename(temp.c_str(), destination.c_str()) != 0) {
    const int error = errno;
    ::rename(old.c_str(), destination.c_str());
    throw std::runtime_error("cannot rename " + temp.string() + " to " + destination.string() + ": " +
                             std::strerror(error));
  }
  fs::remove_all(old, ec);
}

nlohmann::json optional_number(const std::optional<double>& value) {
  return value ? nlohmann::json(*value) : nlohmann::json(nullptr);
}

}  // namespace

std::string trajectory_csv(const Scenario& s, const RunLog& log) {
  const bool attitude = s.model == ModelKind::ThrustAttitude;
  const int n_obstacles = static_cast<int>(s.obstacles.size());
  std::string out = "t,px,py,pz,vx,vy,vz";
  if (attitude) out += ",roll,pitch";
  out +=
      ",est_px,est_py,est_pz,est_vx,est_vy,est_vz,est_std_px,est_std_py,est_std_pz,"
      "u1,u2,u3,solve_ms,status,iterations,gnss_px,gnss_py,gnss_pz";
  for (int j = 0; j < n_obstacles; ++j) {
    const std::string prefix = ",obs" + std::to_string(j) + "_";
    out += prefix + "x" + prefix + "y" + prefix + "z";
  }
  // Beyond SPEC 5's columns: the filter's consistency figures (empty without a filter; nis
  // empty in steps without a fix) and whether the fix was used.
  out += ",nees,nis,gnss_accepted,gnss_reset,wind_x,wind_y,wind_z,known_obstacles,"
         "uncertainty_margin";
  // The GNSS innovation z - p_predicted of that step's fix (empty without a fix or filter).
  out += ",innov_x,innov_y,innov_z\n";
  out.reserve(out.size() + log.steps.size() * (260 + 60 * static_cast<std::size_t>(n_obstacles)));

  for (std::size_t k = 0; k < log.steps.size(); ++k) {
    const StepRecord& row = log.steps[k];
    append_number(out, row.t);
    append_numbers(out, row.position);
    append_numbers(out, row.velocity);
    if (attitude) append_numbers(out, row.attitude);
    if (row.has_estimate) {
      append_numbers(out, row.est_position);
      append_numbers(out, row.est_velocity);
      append_numbers(out, row.est_position_std);
    } else {
      append_empty(out, 9);
    }
    append_numbers(out, row.u);
    out.push_back(',');
    append_number(out, row.solve_ms);
    out.push_back(',');
    out += to_string(row.status);
    out.push_back(',');
    out += std::to_string(row.iterations);
    if (row.has_gnss) {
      append_numbers(out, row.gnss);
    } else {
      append_empty(out, 3);
    }
    if (n_obstacles > 0) {
      append_numbers(out, log.obstacle_centers.row(static_cast<Eigen::Index>(k)).transpose());
    }
    out.push_back(',');
    if (row.has_estimate) append_number(out, row.nees);
    out.push_back(',');
    if (row.has_estimate && row.has_gnss && std::isfinite(row.nis)) append_number(out, row.nis);
    out.push_back(',');
    if (row.has_estimate && row.has_gnss) out.push_back(row.gnss_accepted ? '1' : '0');
    out.push_back(',');
    if (row.has_estimate && row.has_gnss) out.push_back(row.gnss_reset ? '1' : '0');
    if (row.has_estimate) {
      append_numbers(out, row.wind_estimate);
    } else {
      append_empty(out, 3);
    }
    out.push_back(',');
    out += std::to_string(row.known_obstacles);
    out.push_back(',');
    append_number(out, row.uncertainty_margin);
    if (row.has_estimate && row.has_gnss) {
      append_numbers(out, row.gnss_innovation);
    } else {
      append_empty(out, 3);
    }
    out.push_back('\n');
  }
  return out;
}

std::string summary_json(const RunSummary& summary) {
  nlohmann::ordered_json j;
  j["scenario"] = summary.scenario;
  j["steps"] = summary.steps;
  j["reached"] = summary.reached;
  j["time_to_target"] = optional_number(summary.time_to_target);
  j["final_position_error"] = summary.final_position_error;
  j["collision"] = summary.collision;
  j["min_clearance"] = optional_number(summary.min_clearance);
  j["path_length"] = summary.path_length;
  j["straight_line_distance"] = summary.straight_line_distance;
  j["shortest_path_length"] = optional_number(summary.shortest_path_length);
  j["input_bound_violations"] = summary.input_bound_violations;
  j["solve_time_ms"] = {{"median", summary.solve_time_ms.median},
                        {"p99", summary.solve_time_ms.p99},
                        {"max", summary.solve_time_ms.max}};
  j["deadline_misses"] = summary.deadline_misses;
  if (summary.estimation) {
    j["estimation"] = {{"position_rmse", summary.estimation->position_rmse},
                       {"gnss_rmse", summary.estimation->gnss_rmse},
                       {"nees_mean", summary.estimation->nees_mean},
                       {"nis_mean", summary.estimation->nis_mean},
                       {"gnss_fixes", summary.estimation->gnss_fixes},
                       {"gnss_rejected", summary.estimation->gnss_rejected},
                       {"filter_resets", summary.estimation->filter_resets}};
  } else {
    j["estimation"] = nullptr;
  }
  j["steps_not_converged"] = summary.steps_not_converged;
  // Beyond SPEC 5: what replaced failed solves (status "fallback" in trajectory.csv), and the
  // solves the time limit stopped.
  j["fallbacks"] = {{"shifted_plan", summary.fallback_shifted_plan},
                    {"braking", summary.fallback_braking}};
  j["time_limit_hits"] = summary.time_limit_hits;
  j["max_constraint_violation"] = summary.max_constraint_violation;
  j["warnings"] = summary.warnings;
  return j.dump(2) + "\n";
}

std::string horizon_csv(const RunLog& log) {
  const std::size_t stages = static_cast<std::size_t>(std::max(log.prediction_length, 0));
  std::string out = "t";
  for (std::size_t i = 0; i < stages; ++i) {
    const std::string prefix = ",p" + std::to_string(i) + "_";
    out += prefix + "x" + prefix + "y" + prefix + "z";
  }
  out.push_back('\n');
  out.reserve(out.size() + log.steps.size() * (8 + stages * 24));
  for (std::size_t k = 0; k < log.steps.size(); ++k) {
    append_number(out, log.steps[k].t);
    for (std::size_t i = 0; i < stages && (k * stages + i) < log.predictions.size(); ++i) {
      const Eigen::Vector3d& p = log.predictions[k * stages + i];
      // 0.1 mm: round(x 1e4) / 1e4 is the double nearest that decimal, printed as it.
      for (int axis = 0; axis < 3; ++axis) {
        out.push_back(',');
        append_number(out, std::round(p(axis) * 1e4) / 1e4);
      }
    }
    out.push_back('\n');
  }
  return out;
}

std::string scenario_json(const Scenario& s) {
  const auto vec = [](const auto& v) {
    nlohmann::json a = nlohmann::json::array();
    for (Eigen::Index i = 0; i < v.size(); ++i) a.push_back(v(i));
    return a;
  };
  nlohmann::ordered_json j;
  j["name"] = s.name;
  j["description"] = s.description;
  j["model"] = s.model == ModelKind::ThrustAttitude ? "thrust_attitude" : "double_integrator";
  j["dt"] = s.dt;
  j["duration"] = s.duration;
  j["steps"] = s.steps();
  j["start"] = {{"position", vec(s.start_position)},
                {"velocity", vec(s.start_velocity)},
                {"attitude", vec(s.start_attitude)}};
  j["target"] = {{"position", vec(s.target_position)}, {"tolerance", s.target_tolerance}};
  nlohmann::json obstacles = nlohmann::json::array();
  for (const Sphere& sphere : s.obstacles) {
    obstacles.push_back({{"center", vec(sphere.center)},
                         {"radius", sphere.radius},
                         {"velocity", vec(sphere.velocity)}});
  }
  j["obstacles"] = obstacles;
  j["safety_margin"] = s.safety_margin;
  const ControllerConfig& c = s.controller;
  j["controller"] = {
      {"type", c.type == ControllerKind::Nmpc ? "nmpc" : "linear_mpc"},
      {"horizon", c.horizon},
      {"integrator", std::string(to_string(c.integrator))},
      {"weights",
       {{"position", c.weights.position},
        {"velocity", c.weights.velocity},
        {"input", c.weights.input},
        {"terminal_position", c.weights.terminal_position},
        {"terminal_velocity", c.weights.terminal_velocity}}},
      {"input_bounds", {{"min", vec(c.input_min)}, {"max", vec(c.input_max)}}},
      {"solver",
       {{"tolerance", c.solver.tolerance},
        {"max_iterations", c.solver.max_iterations},
        {"time_limit", c.solver.time_limit},
        {"method", c.solver.method == SolverMethod::Panoc ? "panoc" : "newton"}}}};
  if (s.estimator.type == EstimatorKind::Ekf) {
    const EstimatorConfig& e = s.estimator;
    nlohmann::json outages = nlohmann::json::array();
    for (const auto& [start, end] : e.gnss.outages) outages.push_back({start, end});
    nlohmann::json glitches = nlohmann::json::array();
    for (const GnssGlitch& g : e.gnss.glitches) {
      glitches.push_back({{"start", g.start}, {"end", g.end}, {"offset", vec(g.offset)}});
    }
    j["estimator"] = {{"type", "ekf"},
                      {"process_noise", e.process_noise},
                      {"initial_std",
                       {{"position", e.initial_std_position},
                        {"velocity", e.initial_std_velocity},
                        {"attitude", e.initial_std_attitude}}},
                      {"gnss",
                       {{"rate", e.gnss.rate},
                        {"sigma", e.gnss.sigma},
                        {"outages", outages},
                        {"glitches", glitches}}},
                      {"nis_gate", kGnssNisGate}};
  } else {
    j["estimator"] = {{"type", "none"}};
  }
  j["disturbance"] = {{"process_noise", s.disturbance.process_noise},
                      {"wind", vec(s.disturbance.wind)}};
  if (s.sensing) {
    j["sensing"] = {{"range", s.sensing->range}, {"sigma", s.sensing->sigma}};
  } else {
    j["sensing"] = nullptr;
  }
  j["guidance"] = {{"type", s.guidance.type == GuidanceKind::Route ? "route" : "none"},
                   {"speed", s.guidance.speed},
                   {"deceleration", s.guidance.deceleration},
                   {"max_search_work", s.guidance.max_search_work},
                   {"no_path_retry", s.guidance.no_path_retry}};
  j["simulation"] = {{"substeps", s.simulation.substeps}, {"seed", s.simulation.seed}};
  return j.dump(2) + "\n";
}

bool is_run_folder(const std::filesystem::path& dir) {
  std::error_code ec;
  return std::filesystem::is_directory(dir, ec) && std::filesystem::is_regular_file(dir / "summary.json", ec);
}

void check_run_destination(const std::filesystem::path& out_dir, const std::string& name) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (out_dir.empty()) throw std::runtime_error("the output folder is an empty path");
  const fs::file_status dir_status = fs::status(out_dir, ec);
  if (fs::exists(dir_status) && !fs::is_directory(dir_status)) {
    throw std::runtime_error("cannot write runs into " + out_dir.string() + ": it exists and is not a folder");
  }
  const fs::path destination = out_dir / name;
  const fs::file_status status = fs::symlink_status(destination, ec);
  if (!fs::exists(status)) return;
  // fs::is_directory(status): the path itself, not a symbolic link to a folder.
  if (fs::is_directory(status) && (is_run_folder(destination) || (fs::is_empty(destination, ec) && !ec))) return;
  const char* what = fs::is_directory(status) ? "a folder without summary.json"
                     : fs::is_symlink(status) ? "a symbolic link"
                                              : "a file";
  throw std::runtime_error("will not replace " + destination.string() + ": it is " + what +
                           ", not an earlier run's folder; move it, or write the runs elsewhere (--out)");
}

std::filesystem::path write_run(const Scenario& scenario, const RunResult& result,
                                const std::filesystem::path& out_dir) {
  return write_run(scenario, result, out_dir, {});
}

std::filesystem::path write_run(const Scenario& scenario, const RunResult& result,
                                const std::filesystem::path& out_dir,
                                const std::function<void(const std::filesystem::path&)>& finish) {
  namespace fs = std::filesystem;
  std::error_code ec;
  check_run_destination(out_dir, scenario.name);
  fs::create_directories(out_dir, ec);
  if (ec) throw std::runtime_error("cannot create " + out_dir.string() + ": " + ec.message());

  const fs::path final_dir = out_dir / scenario.name;
  const fs::path temp_dir = out_dir / sibling_name(scenario.name, "tmp");
  fs::remove_all(temp_dir, ec);  // left by a killed process that had this pid
  fs::create_directory(temp_dir, ec);
  if (ec) throw std::runtime_error("cannot create " + temp_dir.string() + ": " + ec.message());
  try {
    write_file(temp_dir / "trajectory.csv", trajectory_csv(scenario, result.log));
    write_file(temp_dir / "summary.json", summary_json(result.summary));
    write_file(temp_dir / "scenario.json", scenario_json(scenario));
    if (result.log.prediction_length > 0) {
      write_file(temp_dir / "horizon.csv", horizon_csv(result.log));
    }
    if (finish) finish(temp_dir);
    replace_directory(temp_dir, final_dir);
  } catch (...) {
    fs::remove_all(temp_dir, ec);
    throw;
  }
  return final_dir;
}

}  // namespace sidestep
