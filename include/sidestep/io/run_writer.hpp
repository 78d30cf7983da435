#pragma once
// What a run writes (SPEC 5): DIR/<name>/trajectory.csv and DIR/<name>/summary.json.

#include <filesystem>
#include <functional>
#include <string>

#include "sidestep/io/scenario.hpp"
#include "sidestep/sim/closed_loop.hpp"

namespace sidestep {

/// trajectory.csv text: header row, then one row per controller step.
std::string trajectory_csv(const Scenario& scenario, const RunLog& log);

/// summary.json text (pretty-printed, keys of SPEC 5 plus extras).
std::string summary_json(const RunSummary& summary);

/// horizon.csv text: one row per controller step, `t` then the plan's predicted positions
/// p0_x,p0_y,p0_z .. pN_x,pN_y,pN_z (m, to 0.1 mm; stage 0 is where the controller started
/// from). Only written when the controller gives a plan (RunLog::prediction_length > 0).
std::string horizon_csv(const RunLog& log);

/// scenario.json text: the scenario as flown, every default filled in (what the report and
/// other readers of a run folder need without the YAML file: radii, bounds, limits).
std::string scenario_json(const Scenario& scenario);

/// Whether `dir` is a run folder: a folder holding a summary.json file (what `report` reads
/// and what a run may replace).
bool is_run_folder(const std::filesystem::path& dir);

/// Throws std::runtime_error naming the path when a run named `name` cannot be written into
/// `out_dir`: out_dir exists and is not a folder, or out_dir/<name> exists and is not a run
/// folder (a folder holding a summary.json file). A run replaces only an earlier run's folder;
/// anything else at that path (a plain file, a folder of the user's) is left alone. Creates
/// and changes nothing. write_run checks it before writing; the CLI checks every scenario's
/// destination before it flies the first.
void check_run_destination(const std::filesystem::path& out_dir, const std::string& name);

/// Writes the run folder atomically: everything goes to a temporary folder beside it,
/// DIR/.<name>.tmp-<pid>-<n>, which is renamed to DIR/<name> once complete. An old folder of
/// that name is replaced in one step where Linux allows (the two are exchanged, then the old
/// one is removed), else moved away, replaced and removed; anything at DIR/<name> that is not
/// a run folder is refused first (check_run_destination). Returns the folder written. Throws
/// std::runtime_error on I/O failure, after removing the temporary folder: a failed write
/// leaves DIR/<name> as it was.
std::filesystem::path write_run(const Scenario& scenario, const RunResult& result,
                                const std::filesystem::path& out_dir);

/// As above; `finish` (when set) is called with the temporary folder once trajectory.csv,
/// summary.json, scenario.json and horizon.csv are in it, before the rename, to add files
/// (the report) that appear atomically with the rest. An exception from it aborts the write.
std::filesystem::path write_run(const Scenario& scenario, const RunResult& result,
                                const std::filesystem::path& out_dir,
                                const std::function<void(const std::filesystem::path&)>& finish);

}  // namespace sidestep
