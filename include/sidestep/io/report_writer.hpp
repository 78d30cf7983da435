#pragma once
// The run's report: DIR/<name>/report.html, one self-contained page (the viewer's script and
// style and the run's files inlined, nothing fetched) with a 3D replay, linked plots and a
// summary panel; and index.html, one page comparing several runs. The page is the viewer
// (viewer/, bundled by the build); this file only finds the bundle and fills the page.
//
// The page is built from the files of a run folder and nothing else (ARCHITECTURE: the
// viewer reads the logged files): trajectory.csv, summary.json, scenario.json and, when the
// controller gave a plan, horizon.csv (io/run_writer.hpp).

#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace sidestep {

/// A run folder or a bundle that cannot be read or is not what it should be; the message
/// names the file and what is wrong.
class ReportError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// The viewer's build output: the script and the style sheet inlined into every page.
struct ViewerBundle {
  std::filesystem::path dir;  ///< where it was found
  std::string script;         ///< report.js (an IIFE; reads the page's JSON data)
  std::string style;          ///< report.css
};

/// The file names of a bundle folder.
inline constexpr const char* kViewerScript = "report.js";
inline constexpr const char* kViewerStyle = "report.css";

/// The first folder of `candidates` that holds both bundle files (empty paths are skipped).
std::optional<std::filesystem::path> find_viewer_bundle(
    const std::vector<std::filesystem::path>& candidates);

/// Reads report.js and report.css from `dir`. Throws ReportError.
ViewerBundle load_viewer_bundle(const std::filesystem::path& dir);

/// The texts of one run folder, as the page gets them.
struct RunFiles {
  std::filesystem::path dir;
  std::string trajectory_csv;  ///< trajectory.csv
  std::string summary_json;    ///< summary.json
  std::string scenario_json;   ///< scenario.json
  std::string horizon_csv;     ///< horizon.csv; empty when the run has none
};

/// Reads and checks a run folder (the files exist, the JSON parses, the CSV has the columns
/// the page draws, one row per step of summary.json). Throws ReportError.
RunFiles read_run_folder(const std::filesystem::path& dir);

/// report.html text for one run.
std::string report_html(const RunFiles& run, const ViewerBundle& bundle);

/// index.html text comparing runs; `links` are the hrefs of each run's report.html as seen
/// from the index (same order as `runs`).
std::string index_html(const std::vector<RunFiles>& runs, const std::vector<std::string>& links,
                       const ViewerBundle& bundle);

/// Writes `text` to `file` atomically: a temporary file beside it, renamed over it.
/// Throws ReportError.
void write_file_atomically(const std::filesystem::path& file, const std::string& text);

/// (Re)writes run_dir/report.html from the run folder's files. Returns the file written.
std::filesystem::path write_report(const std::filesystem::path& run_dir,
                                   const ViewerBundle& bundle);

/// Writes `index_file` comparing the run folders `run_dirs` (linked relatively).
void write_index(const std::filesystem::path& index_file,
                 const std::vector<std::filesystem::path>& run_dirs, const ViewerBundle& bundle);

}  // namespace sidestep
