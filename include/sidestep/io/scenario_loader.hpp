#pragma once
// Scenario files (SPEC 2): parse and validate, reporting every problem at once.

#include <cstddef>
#include <stdexcept>
#include <string>
#include <vector>

#include "sidestep/io/scenario.hpp"

namespace sidestep {

/// What the loader accepts beyond the ranges of SPEC 2. A file is text before it is YAML and
/// YAML before it is a scenario, so the limits come in the order they are checked; each one
/// refused is an error (exit 2 from the CLI), never a crash, a hang or an exhausted memory.
/// They sit far above any real scenario (the seed files: under 1.4 KiB, 4 levels, at most
/// 115 values, 500 steps, N = 14, one sphere) and far below what would hurt a 2-core, 24 GiB
/// machine.
namespace scenario_limits {

// Text (checked before any YAML is parsed).
inline constexpr std::size_t kMaxFileBytes = std::size_t{1} << 20;  ///< 1 MiB; a larger file is refused unread
// YAML structure (checked on yaml-cpp's event stream, before a tree is built). The depth
// limit keeps yaml-cpp's recursive descent shallow (a flow of 100000 '[' would otherwise
// recurse that deep); aliases ('*a') are refused outright, so an alias bomb
// ("billion laughs") cannot expand.
inline constexpr int kMaxNesting = 64;     ///< lists/mappings inside each other (a scenario needs 4)
inline constexpr long kMaxValues = 100000; ///< scalars, lists and mappings in the file
inline constexpr std::size_t kMaxIssues = 100;  ///< issues reported; one line then counts the rest
/// Characters of `name`: it names the run folder, and the temporary folder beside it
/// (".<name>.tmp-<pid>-<n>", up to 24 characters more) must fit a file name (255 bytes).
inline constexpr std::size_t kMaxNameLength = 200;

// Sizes of the run. A run keeps in memory, per controller step, a ~240 B record, the true
// centre of every sphere and the N + 1 predicted positions of the plan (24 B each), and writes
// a CSV row of 27 + 3 M numbers; a solve handles N M obstacle constraints.
inline constexpr long kMaxSteps = 1000000;  ///< K = round(duration / dt) (SPEC 2)
inline constexpr int kMaxHorizon = 1000;    ///< N (SPEC 2)
inline constexpr int kMaxObstacles = 1000;  ///< M, spheres in `obstacles`
inline constexpr long kMaxObstacleConstraints = 100000;  ///< N M, constraints per solve
/// K (M + N + 1), positions logged by a run: at most ~1.2 GB of log and ~1.5 GB of CSV.
inline constexpr double kMaxLoggedPositions = 5e7;
inline constexpr int kMaxSubsteps = 1000;             ///< simulation.substeps (truth RK4 steps per dt)
inline constexpr double kMaxGuidanceSpeed = 100.0;   ///< guidance.speed (m/s)
inline constexpr double kMaxGuidanceDeceleration = 100.0;  ///< guidance.deceleration (m/s^2)
/// guidance.max_search_work, in [kMinRouteSearchWork, kMaxRouteSearchWork] (work units; at
/// 1-3 ns a unit the largest is up to ~30 s of planning per step, the smallest ~1 us).
inline constexpr long long kMinRouteSearchWork = 1000;
inline constexpr long long kMaxRouteSearchWork = 10'000'000'000;
/// guidance.no_path_retry, in [0, kMaxNoPathRetryPlans] (plans; RoutePlanner's bound).
inline constexpr int kMaxNoPathRetryPlans = 1000000;
inline constexpr int kMaxSolverIterations = 1000000;  ///< controller.solver.max_iterations
inline constexpr int kMaxGnssIntervals = 1000;        ///< entries of gnss.outages, and of gnss.glitches

// Magnitudes that keep time arithmetic exact enough and every cast in range
// (t * rate as a 64-bit epoch index: at most 1e9 s * 1e6 Hz = 1e15).
inline constexpr double kMaxDt = 1000.0;      ///< s, dt (the seeds use 0.05 and 0.2)
// Physical magnitudes, so that no allowed value overflows the simulation (a start at 1e300 m
// made every distance infinite, a wind of 1e200 m/s^2 every state): far beyond any flight,
// far below where double arithmetic breaks.
inline constexpr double kMaxCoordinate = 1e6;    ///< m: positions, centres, offsets, lengths (radius, sigma, ...)
inline constexpr double kMaxSpeed = 1e3;         ///< m/s: start and sphere velocities, initial_std.velocity
inline constexpr double kMaxAcceleration = 1e3;  ///< m/s^2: wind, process noise, input bounds
inline constexpr double kMaxGnssRate = 1e6;   ///< Hz, estimator.gnss.rate

}  // namespace scenario_limits

/// One problem found in a scenario file.
struct ScenarioIssue {
  std::string file;      ///< path as given ("<string>" for in-memory text)
  int line = 0;          ///< 1-based line, 0 when unknown
  std::string key_path;  ///< e.g. "controller.input_bounds.min"; "" for the whole file
  std::string message;   ///< what is wrong

  /// "file:line: key_path: message" (line and key path left out when unknown).
  std::string to_string() const;
};

/// Thrown by the loader when a file cannot be used; carries every problem found.
class ScenarioError : public std::runtime_error {
 public:
  explicit ScenarioError(std::vector<ScenarioIssue> issues);
  const std::vector<ScenarioIssue>& issues() const { return issues_; }

 private:
  std::vector<ScenarioIssue> issues_;
};

/// Parse YAML text. `file` names it in messages. Throws ScenarioError.
Scenario parse_scenario(const std::string& yaml_text, const std::string& file = "<string>");

/// Read and parse a file. Throws ScenarioError (unreadable, not YAML, schema violations).
Scenario load_scenario(const std::string& path);

/// What is allowed in a valid scenario but will not fly as its author may expect, one issue
/// each (file: scenario.source_file or "<string>"; line 0): a target inside the safety shell
/// of a sphere at t = 0 (||p* - c_j0|| < r_j + r_s), which the controller keeps out of, so it
/// may stop short of the target. (Inside the sphere itself is an error of the loader.) The CLI
/// prints these as warnings at validation and summary.json lists them under "warnings".
std::vector<ScenarioIssue> scenario_warnings(const Scenario& scenario);

}  // namespace sidestep
