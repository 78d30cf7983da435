#pragma once
// What a run writes (SPEC 5): DIR/<name>/trajectory.csv and DIR/<name>/summary.json.

#include <filesystem>
#include <string>

#include "sidestep/io/scenario.hpp"
#include "sidestep/sim/closed_loop.hpp"

namespace sidestep {

/// trajectory.csv text: header row, then one row per controller step.
std::string trajectory_csv(const Scenario& scenario, const RunLog& log);

/// summary.json text (pretty-printed, keys of SPEC 5 plus extras).
std::string summary_json(const RunSummary& summary);

/// Writes the run folder atomically: everything goes to a temporary folder beside it,
/// which is renamed to DIR/<name> once complete (an old folder of that name is replaced).
/// Returns the folder written. Throws std::runtime_error on I/O failure.
std::filesystem::path write_run(const Scenario& scenario, const RunResult& result,
                                const std::filesystem::path& out_dir);

}  // namespace sidestep
