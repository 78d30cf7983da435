// sidestep: the command line (SPEC 4). Thin: parse arguments, call the library, print,
// map errors to exit codes (0 ran, 1 --strict and a run failed, 2 bad input or usage,
// 3 could not write the output, 128 + the signal when SIGINT/SIGTERM stopped `run`: 130, 143).
// `run` also writes each run's report.html (and index.html for several runs) when the viewer
// bundle is there; `report` rebuilds them from run folders.

#include <signal.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <atomic>
#include <charconv>
#include <cstdint>
#include <cerrno>
#include <csignal>
#include <cstring>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <limits>
#include <iostream>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "sidestep/io/report_writer.hpp"
#include "sidestep/io/run_writer.hpp"
#include "sidestep/io/scenario_loader.hpp"
#include "sidestep/sim/closed_loop.hpp"

#ifndef SIDESTEP_SCENARIO_DIR
#define SIDESTEP_SCENARIO_DIR ""
#endif
#ifndef SIDESTEP_VIEWER_DIR
#define SIDESTEP_VIEWER_DIR ""
#endif

namespace fs = std::filesystem;

namespace {

constexpr int kExitOk = 0;
constexpr int kExitRunFailed = 1;
constexpr int kExitBadInput = 2;
constexpr int kExitOutputError = 3;

// SIGINT/SIGTERM during `run`: the handler only records the signal (a lock-free atomic store
// and a sig_atomic_t are async-signal-safe); the simulator reads the flag before each step and
// stops, and the run's temporary folder is removed, so an interrupted run leaves nothing.
std::atomic<bool> g_interrupted{false};
volatile std::sig_atomic_t g_signal = 0;
static_assert(std::atomic<bool>::is_always_lock_free);

extern "C" void on_interrupt(int signal_number) {
  g_signal = signal_number;
  g_interrupted.store(true, std::memory_order_relaxed);
}

void install_interrupt_handlers() {
  struct sigaction action {};
  action.sa_handler = on_interrupt;
  sigemptyset(&action.sa_mask);
  action.sa_flags = SA_RESTART;  // file writes in progress go on; the flag is read between steps
  ::sigaction(SIGINT, &action, nullptr);
  ::sigaction(SIGTERM, &action, nullptr);
}

/// 128 + the signal, as a shell reports a process it stopped (130 SIGINT, 143 SIGTERM).
int report_interrupt(const std::string& what) {
  const int signal_number = g_signal != 0 ? static_cast<int>(g_signal) : SIGINT;
  std::cerr << "interrupted (" << (signal_number == SIGTERM ? "SIGTERM" : "SIGINT") << "): " << what << '\n';
  return 128 + signal_number;
}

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

// Where the report viewer's bundle (report.js, report.css) is: only SIDESTEP_VIEWER_DIR when
// set; else beside the binary in a build tree (build/viewer), under share/ when installed,
// and the build tree this binary was compiled for.
std::vector<fs::path> viewer_bundle_candidates() {
  if (const char* env = std::getenv("SIDESTEP_VIEWER_DIR")) return {fs::path(env)};
  std::vector<fs::path> candidates;
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    candidates.push_back(exe.parent_path() / "viewer");
    candidates.push_back(exe.parent_path().parent_path() / "share" / "sidestep" / "viewer");
  }
  candidates.emplace_back(SIDESTEP_VIEWER_DIR);
  return candidates;
}

std::string describe(const std::vector<fs::path>& candidates) {
  std::string text;
  for (const fs::path& dir : candidates) {
    if (dir.empty()) continue;
    if (!text.empty()) text += ", ";
    text += dir.string();
  }
  return text.empty() ? "(nowhere)" : text;
}

// The bundle, or empty after printing why (once per command).
std::optional<sidestep::ViewerBundle> find_bundle(const char* consequence) {
  const std::vector<fs::path> candidates = viewer_bundle_candidates();
  const std::optional<fs::path> dir = sidestep::find_viewer_bundle(candidates);
  if (!dir) {
    std::cerr << "warning: no report viewer (" << sidestep::kViewerScript << ", "
              << sidestep::kViewerStyle << ") in " << describe(candidates) << "; " << consequence
              << ". Build it with scripts/build (needs node and npm) or set SIDESTEP_VIEWER_DIR.\n";
    return std::nullopt;
  }
  try {
    return sidestep::load_viewer_bundle(*dir);
  } catch (const sidestep::ReportError& error) {
    std::cerr << "warning: " << error.what() << "; " << consequence << ".\n";
    return std::nullopt;
  }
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
  // Valid but suspect (e.g. a target inside a safety shell): said here, and in summary.json.
  for (const sidestep::Scenario& s : scenarios) {
    for (const sidestep::ScenarioIssue& warning : sidestep::scenario_warnings(s)) {
      std::cerr << "warning: " << warning.to_string() << '\n';
    }
  }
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
  std::fflush(stdout);
}

void print_row(const sidestep::RunSummary& s, int width) {
  char solve[32];
  std::snprintf(solve, sizeof(solve), "%.3f/%.3f", s.solve_time_ms.median, s.solve_time_ms.p99);
  std::printf("%-*s %-7s %9s %9.3f %9s %-9s %8.2f %8s %14s %6d %9s\n", width, s.scenario.c_str(),
              s.reached ? "yes" : "NO", format_optional(s.time_to_target, "%.2f").c_str(),
              s.final_position_error, format_optional(s.min_clearance, "%.3f").c_str(),
              s.collision ? "YES" : "no", s.path_length,
              format_optional(s.shortest_path_length, "%.2f").c_str(), solve,
              s.deadline_misses,
              s.estimation ? format_optional(s.estimation->position_rmse, "%.3f").c_str() : "-");
  std::fflush(stdout);
}

/// A decimal integer in [0, 2^64 - 1], the whole text (no sign, no spaces); nullopt otherwise.
std::optional<std::uint64_t> parse_seed(const std::string& text) {
  std::uint64_t value = 0;
  const char* end = text.data() + text.size();
  const auto [stop, error] = std::from_chars(text.data(), end, value);
  if (text.empty() || error != std::errc() || stop != end) return std::nullopt;
  return value;
}

int command_run(std::vector<std::string> files, const std::string& out_dir,
                std::optional<std::uint64_t> seed, bool strict, bool quiet, bool no_report) {
  if (files.empty()) {
    const std::optional<fs::path> dir = seed_scenario_dir();
    if (!dir) {
      std::cerr << "error: cannot find the seed scenarios; pass scenario files or set "
                   "SIDESTEP_SCENARIOS\n";
      return kExitBadInput;
    }
    for (const std::string& name : kSeedScenarios) files.push_back((*dir / (name + ".yaml")).string());
  }
  if (out_dir.empty()) {
    std::cerr << "error: --out: the output folder is an empty path\n";
    return kExitBadInput;
  }
  install_interrupt_handlers();
  std::optional<std::vector<sidestep::Scenario>> scenarios = load_all(files);
  if (!scenarios) return kExitBadInput;
  if (g_interrupted.load()) return report_interrupt("nothing was run");
  // Every destination before any flight: a run must not fly for minutes and then find a
  // file (or a folder of the user's) where its folder goes.
  bool destinations_ok = true;
  for (const sidestep::Scenario& scenario : *scenarios) {
    try {
      sidestep::check_run_destination(out_dir, scenario.name);
    } catch (const std::exception& error) {
      std::cerr << "error: " << error.what() << '\n';
      destinations_ok = false;
    }
  }
  if (destinations_ok) {
    // The output folder too (a read-only parent, say), rather than after the first flight.
    std::error_code ec;
    fs::create_directories(out_dir, ec);
    if (ec) {
      std::cerr << "error: cannot create " << out_dir << ": " << ec.message() << '\n';
      destinations_ok = false;
    }
  }
  if (!destinations_ok) {
    std::cerr << "error: nothing was run\n";
    return kExitOutputError;
  }

  int width = 20;  // the name column fits the longest name
  for (const sidestep::Scenario& scenario : *scenarios) {
    width = std::max(width, static_cast<int>(scenario.name.size()));
  }
  // A missing viewer costs the report only: the runs are still flown and written.
  std::optional<sidestep::ViewerBundle> bundle;
  if (!no_report) bundle = find_bundle("runs are written without report.html");
  std::vector<fs::path> run_dirs;

  if (!quiet) print_header(width);
  bool all_good = true;
  for (sidestep::Scenario& scenario : *scenarios) {
    if (seed) scenario.simulation.seed = *seed;
    const auto not_written = [&] {
      return report_interrupt(scenario.name + " was not written (" + std::to_string(run_dirs.size()) + " of " +
                              std::to_string(scenarios->size()) + " run(s) written)");
    };
    std::optional<sidestep::RunResult> flown;
    try {
      flown.emplace(sidestep::simulate(scenario, &g_interrupted));
    } catch (const sidestep::SimulationCancelled&) {
      return not_written();
    }
    const sidestep::RunResult& result = *flown;
    try {
      // Runs in the run's temporary folder before it is renamed into place: the report appears
      // with the rest or not at all, and a signal until then discards the run.
      const auto finish = [&bundle](const fs::path& dir) {
        if (bundle) sidestep::write_report(dir, *bundle);
        if (g_interrupted.load()) throw sidestep::SimulationCancelled();
      };
      run_dirs.push_back(sidestep::write_run(scenario, result, out_dir, finish));
    } catch (const sidestep::SimulationCancelled&) {
      return not_written();
    } catch (const std::exception& error) {
      std::cerr << "error: " << error.what() << '\n';
      return kExitOutputError;
    }
    // Warnings from the flight itself (a diverged run), after those of the file (said at load).
    for (std::size_t i = result.summary.scenario_warnings; i < result.summary.warnings.size(); ++i) {
      std::cerr << "warning: " << scenario.source_file << ": " << result.summary.warnings[i] << '\n';
    }
    if (!quiet) print_row(result.summary, width);
    all_good = all_good && result.summary.reached && !result.summary.collision;
  }
  if (g_interrupted.load()) {
    return report_interrupt(bundle && run_dirs.size() > 1 ? "every run was written, index.html was not"
                                                          : "every run was written");
  }
  if (bundle && run_dirs.size() > 1) {
    try {
      sidestep::write_index(fs::path(out_dir) / "index.html", run_dirs, *bundle);
    } catch (const std::exception& error) {
      std::cerr << "error: " << error.what() << '\n';
      return kExitOutputError;
    }
  }
  if (!quiet) {
    std::printf("wrote %zu run(s) to %s/", scenarios->size(), out_dir.c_str());
    if (bundle) {
      std::printf(" with report.html in each%s", run_dirs.size() > 1 ? " and index.html" : "");
    }
    std::printf("\n");
  }
  return strict && !all_good ? kExitRunFailed : kExitOk;
}

// A run folder (sidestep::is_run_folder) is itself; another folder stands for the run folders in it.
std::vector<fs::path> expand_run_dirs(const std::vector<std::string>& args) {
  std::vector<fs::path> dirs;
  for (const std::string& arg : args) {
    const fs::path dir(arg);
    std::error_code ec;
    if (fs::is_directory(dir, ec) && !sidestep::is_run_folder(dir)) {
      std::vector<fs::path> children;
      for (const fs::directory_entry& entry : fs::directory_iterator(dir, ec)) {
        const std::string name = entry.path().filename().string();
        if (!name.starts_with(".") && sidestep::is_run_folder(entry.path())) {
          children.push_back(entry.path());
        }
      }
      std::sort(children.begin(), children.end());
      if (!children.empty()) {
        dirs.insert(dirs.end(), children.begin(), children.end());
        continue;
      }
    }
    dirs.push_back(dir);
  }
  return dirs;
}

int command_report(const std::vector<std::string>& args, std::string index_file, bool quiet) {
  const std::vector<fs::path> run_dirs = expand_run_dirs(args);
  // Check every folder before writing anything.
  bool ok = true;
  for (const fs::path& dir : run_dirs) {
    try {
      sidestep::read_run_folder(dir);
    } catch (const sidestep::ReportError& error) {
      std::cerr << "error: " << error.what() << '\n';
      ok = false;
    }
  }
  if (!ok) return kExitBadInput;
  if (index_file.empty() && run_dirs.size() > 1) {
    const fs::path parent = fs::absolute(run_dirs.front()).lexically_normal().parent_path();
    for (const fs::path& dir : run_dirs) {
      if (fs::absolute(dir).lexically_normal().parent_path() != parent) {
        std::cerr << "error: the run folders are not in one folder; say where the index goes "
                     "with --index FILE\n";
        return kExitBadInput;
      }
    }
    index_file = (parent / "index.html").string();
  }
  if (!index_file.empty()) {
    // Where the index goes, before any report.html is rewritten.
    std::error_code ec;
    const fs::path index(index_file);
    const fs::path parent = index.has_parent_path() ? index.parent_path() : fs::path(".");
    const char* problem = fs::is_directory(index, ec)     ? "it is a folder"
                          : !fs::is_directory(parent, ec) ? "its folder does not exist"
                                                          : nullptr;
    if (problem != nullptr) {
      std::cerr << "error: --index: cannot write " << index_file << ": " << problem << " (nothing was written)\n";
      return kExitOutputError;
    }
  }
  const std::optional<sidestep::ViewerBundle> bundle = find_bundle("no report written");
  if (!bundle) return kExitBadInput;
  try {
    for (const fs::path& dir : run_dirs) {
      const fs::path file = sidestep::write_report(dir, *bundle);
      if (!quiet) std::printf("wrote %s\n", file.c_str());
    }
    if (!index_file.empty()) {
      sidestep::write_index(index_file, run_dirs, *bundle);
      if (!quiet) std::printf("wrote %s\n", index_file.c_str());
    }
  } catch (const std::exception& error) {
    std::cerr << "error: " << error.what() << '\n';
    return kExitOutputError;
  }
  return kExitOk;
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

// `sidestep mc ARGS...` is the Python front end's campaign command: it becomes
// `python3 -m sidestep mc ARGS...` ($SIDESTEP_PYTHON picks the interpreter, e.g.
// build/venv/bin/python). Returns only if the interpreter cannot start.
int forward_to_python(int argc, char** argv) {
  const char* env = std::getenv("SIDESTEP_PYTHON");
  std::string python = (env != nullptr && *env != '\0') ? env : "python3";
  std::vector<std::string> words = {python, "-m", "sidestep"};
  for (int i = 1; i < argc; ++i) words.emplace_back(argv[i]);  // "mc" and the rest
  std::vector<char*> args;
  for (std::string& word : words) args.push_back(word.data());
  args.push_back(nullptr);
  std::fflush(stdout);
  ::execvp(args[0], args.data());
  std::cerr << "error: cannot run " << python << ": " << std::strerror(errno)
            << "; `sidestep mc` needs a Python with the sidestep package (pip install .), "
               "or SIDESTEP_PYTHON set to one\n";
  return kExitBadInput;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc >= 2 && std::string_view(argv[1]) == "mc") return forward_to_python(argc, argv);
  CLI::App app{"sidestep: fly a UAV to its target around moving spheres (NMPC + EKF)"};
  app.require_subcommand(1);

  std::vector<std::string> run_files;
  std::string out_dir = "runs";
  std::optional<std::string> seed_text;  // parsed below: CLI11 would wrap -1 to 2^64 - 1
  bool strict = false, quiet = false, no_report = false;
  CLI::App* run = app.add_subcommand("run", "Fly scenarios (the four seed scenarios by default)");
  run->add_option("scenarios", run_files, "Scenario files (YAML)");
  run->add_option("--out", out_dir, "Output folder (default: runs)");
  run->add_option("--seed", seed_text, "Override every scenario's noise seed (0 .. 2^64 - 1)");
  run->add_flag("--strict", strict, "Exit 1 if any run collided or did not reach its target");
  run->add_flag("--quiet", quiet, "Print nothing but errors");
  run->add_flag("--no-report", no_report, "Write no report.html (nor index.html)");

  std::vector<std::string> report_dirs;
  std::string index_file;
  bool report_quiet = false;
  CLI::App* report = app.add_subcommand(
      "report", "Rebuild report.html in run folders, and index.html comparing them");
  report->add_option("runs", report_dirs,
                     "Run folders (a folder of run folders stands for all of them)")
      ->required();
  report->add_option("--index", index_file,
                     "Where to write the index (default: beside the run folders, when more than one)");
  report->add_flag("--quiet", report_quiet, "Print nothing but errors");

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
    if (run->parsed()) {
      std::optional<std::uint64_t> seed;
      if (seed_text) {
        seed = parse_seed(*seed_text);
        if (!seed) {
          std::cerr << "error: --seed: '" << *seed_text << "' is not an integer in [0, "
                    << std::numeric_limits<std::uint64_t>::max() << "]\n";
          return kExitBadInput;
        }
      }
      return command_run(run_files, out_dir, seed, strict, quiet, no_report);
    }
    if (report->parsed()) return command_report(report_dirs, index_file, report_quiet);
    if (validate->parsed()) return command_validate(validate_files, validate_quiet);
  } catch (const std::exception& error) {
    std::cerr << "error: " << error.what() << '\n';
    return kExitBadInput;
  }
  return kExitBadInput;
}
