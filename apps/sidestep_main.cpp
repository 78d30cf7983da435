// sidestep: the command line (SPEC 4). Thin: parse arguments, call the library, print,
// map errors to exit codes (0 ran, 1 --strict and a run failed, 2 bad input or usage,
// 3 could not write the output).

#include <CLI/CLI.hpp>
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "sidestep/io/run_writer.hpp"
#include "sidestep/io/scenario_loader.hpp"
#include "sidestep/sim/closed_loop.hpp"

#ifndef SIDESTEP_SCENARIO_DIR
#define SIDESTEP_SCENARIO_DIR ""
#endif

namespace fs = std::filesystem;

namespace {

constexpr int kExitOk = 0;
constexpr int kExitRunFailed = 1;
constexpr int kExitBadInput = 2;
constexpr int kExitOutputError = 3;

const std::vector<std::string> kSeedScenarios = {"linear-free", "nonlinear-free",
                                                 "static-obstacle", "dynamic-obstacle"};

// Where the seed scenarios are: beside the build folder in a checkout, under share/ when
// installed, or where SIDESTEP_SCENARIOS points.
std::optional<fs::path> seed_scenario_dir() {
  std::vector<fs::path> candidates;
  if (const char* env = std::getenv("SIDESTEP_SCENARIOS")) candidates.emplace_back(env);
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    candidates.push_back(exe.parent_path().parent_path() / "scenarios");
    candidates.push_back(exe.parent_path().parent_path() / "share" / "sidestep" / "scenarios");
  }
  candidates.emplace_back(SIDESTEP_SCENARIO_DIR);
  for (const fs::path& dir : candidates) {
    if (!dir.empty() && fs::exists(dir / (kSeedScenarios.front() + ".yaml"), ec)) return dir;
  }
  return std::nullopt;
}

// Reads and validates every file; prints every problem. Empty optional when any is bad.
std::optional<std::vector<sidestep::Scenario>> load_all(const std::vector<std::string>& files) {
  std::vector<sidestep::Scenario> scenarios;
  bool ok = true;
  for (const std::string& file : files) {
    try {
      scenarios.push_back(sidestep::load_scenario(file));
    } catch (const sidestep::ScenarioError& error) {
      ok = false;
      for (const sidestep::ScenarioIssue& issue : error.issues()) {
        std::cerr << "error: " << issue.to_string() << '\n';
      }
    }
  }
  std::map<std::string, std::string> names;
  for (const sidestep::Scenario& s : scenarios) {
    auto [it, inserted] = names.emplace(s.name, s.source_file);
    if (!inserted) {
      ok = false;
      std::cerr << "error: " << s.source_file << ": name: '" << s.name
                << "' is also the name of " << it->second
                << "; both runs would write the same folder\n";
    }
  }
  if (!ok) return std::nullopt;
  return scenarios;
}

std::string format_optional(const std::optional<double>& value, const char* format) {
  if (!value) return "-";
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), format, *value);
  return buffer;
}

void print_header(int width) {
  std::printf("%-*s %-7s %9s %9s %9s %-9s %8s %8s %14s %6s %9s\n", width, "scenario", "reached",
              "t_target", "final_err", "clearance", "collision", "path", "shortest",
              "solve med/p99", "misses", "est_rmse");
  std::printf("%-20s %-7s %9s %9s %9s %-9s %8s %8s %14s %6s %9s\n", "", "", "[s]", "[m]", "[m]",
              "", "[m]", "[m]", "[ms]", "", "[m]");
}

void print_row(const sidestep::RunSummary& s, int width) {
  char solve[32];
  std::snprintf(solve, sizeof(solve), "%.3f/%.3f", s.solve_time_ms.median, s.solve_time_ms.p99);
  std::printf("%-*s %-7s %9s %9.3f %9s %-9s %8.2f %8.2f %14s %6d %9s\n", width, s.scenario.c_str(),
              s.reached ? "yes" : "NO", format_optional(s.time_to_target, "%.2f").c_str(),
              s.final_position_error, format_optional(s.min_clearance, "%.3f").c_str(),
              s.collision ? "YES" : "no", s.path_length, s.shortest_path_length, solve,
              s.deadline_misses,
              s.estimation ? format_optional(s.estimation->position_rmse, "%.3f").c_str() : "-");
  std::fflush(stdout);
}

int command_run(std::vector<std::string> files, const std::string& out_dir,
                std::optional<std::uint64_t> seed, bool strict, bool quiet) {
  if (files.empty()) {
    const std::optional<fs::path> dir = seed_scenario_dir();
    if (!dir) {
      std::cerr << "error: cannot find the seed scenarios; pass scenario files or set "
                   "SIDESTEP_SCENARIOS\n";
      return kExitBadInput;
    }
    for (const std::string& name : kSeedScenarios) files.push_back((*dir / (name + ".yaml")).string());
  }
  std::optional<std::vector<sidestep::Scenario>> scenarios = load_all(files);
  if (!scenarios) return kExitBadInput;

  int width = 20;  // the name column fits the longest name
  for (const sidestep::Scenario& scenario : *scenarios) {
    width = std::max(width, static_cast<int>(scenario.name.size()));
  }
  if (!quiet) print_header(width);
  bool all_good = true;
  for (sidestep::Scenario& scenario : *scenarios) {
    if (seed) scenario.simulation.seed = *seed;
    const sidestep::RunResult result = sidestep::simulate(scenario);
    try {
      sidestep::write_run(scenario, result, out_dir);
    } catch (const std::exception& error) {
      std::cerr << "error: " << error.what() << '\n';
      return kExitOutputError;
    }
    if (!quiet) print_row(result.summary, width);
    all_good = all_good && result.summary.reached && !result.summary.collision;
  }
  if (!quiet) std::printf("wrote %zu run(s) to %s/\n", scenarios->size(), out_dir.c_str());
  return strict && !all_good ? kExitRunFailed : kExitOk;
}

int command_validate(const std::vector<std::string>& files, bool quiet) {
  const std::optional<std::vector<sidestep::Scenario>> scenarios = load_all(files);
  if (!scenarios) return kExitBadInput;
  if (!quiet) {
    for (const sidestep::Scenario& s : *scenarios) {
      std::printf("%s: ok (%s, %d steps)\n", s.source_file.c_str(), s.name.c_str(), s.steps());
    }
  }
  return kExitOk;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"sidestep: fly a UAV to its target around moving spheres (NMPC + EKF)"};
  app.require_subcommand(1);

  std::vector<std::string> run_files;
  std::string out_dir = "runs";
  std::optional<std::uint64_t> seed;
  bool strict = false, quiet = false;
  CLI::App* run = app.add_subcommand("run", "Fly scenarios (the four seed scenarios by default)");
  run->add_option("scenarios", run_files, "Scenario files (YAML)");
  run->add_option("--out", out_dir, "Output folder (default: runs)");
  run->add_option("--seed", seed, "Override every scenario's noise seed");
  run->add_flag("--strict", strict, "Exit 1 if any run collided or did not reach its target");
  run->add_flag("--quiet", quiet, "Print nothing but errors");

  std::vector<std::string> validate_files;
  bool validate_quiet = false;
  CLI::App* validate = app.add_subcommand("validate", "Check scenario files, run nothing");
  validate->add_option("scenarios", validate_files, "Scenario files (YAML)")->required();
  validate->add_flag("--quiet", validate_quiet, "Print nothing but errors");

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);
    return kExitBadInput;
  }

  try {
    if (run->parsed()) return command_run(run_files, out_dir, seed, strict, quiet);
    if (validate->parsed()) return command_validate(validate_files, validate_quiet);
  } catch (const std::exception& error) {
    std::cerr << "error: " << error.what() << '\n';
    return kExitBadInput;
  }
  return kExitBadInput;
}
