#include "sidestep/io/report_writer.hpp"

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string_view>
#include <system_error>

namespace sidestep {
namespace {

namespace fs = std::filesystem;

// Increase when the page's data changes shape; the viewer refuses data it does not know.
constexpr int kDataFormat = 1;
// The index draws each run's path from at most this many points (keeps the page small).
constexpr std::size_t kIndexPathPoints = 400;

// Appends, not operator+ on a literal and a temporary: GCC 12 reports a -Wrestrict false
// positive there under -O2 (the CLI test works round the same).
template <class... Parts>
std::string cat(const Parts&... parts) {
  std::string out;
  (out.append(std::string_view(parts)), ...);
  return out;
}

std::optional<std::string> read_text(const fs::path& path) {
  std::ifstream file(path, std::ios::binary);
  if (!file) return std::nullopt;
  std::ostringstream text;
  text << file.rdbuf();
  if (file.bad()) return std::nullopt;
  return std::move(text).str();
}

std::string read_required(const fs::path& path, const char* what) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) {
    throw ReportError(path.string() + ": missing (" + what + ")");
  }
  std::optional<std::string> text = read_text(path);
  if (!text) throw ReportError(path.string() + ": cannot read");
  return std::move(*text);
}

nlohmann::json parse_json(const std::string& text, const fs::path& path) {
  nlohmann::json value = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (value.is_discarded()) throw ReportError(path.string() + ": not valid JSON");
  if (!value.is_object()) throw ReportError(path.string() + ": not a JSON object");
  return value;
}

std::vector<std::string> split(std::string_view line, char separator) {
  std::vector<std::string> fields;
  std::size_t begin = 0;
  while (true) {
    const std::size_t end = line.find(separator, begin);
    fields.emplace_back(line.substr(begin, end == std::string_view::npos ? line.npos : end - begin));
    if (end == std::string_view::npos) break;
    begin = end + 1;
  }
  return fields;
}

// The lines of a CSV text, without the trailing newline (and any '\r').
std::vector<std::string_view> lines_of(std::string_view text) {
  std::vector<std::string_view> lines;
  std::size_t begin = 0;
  while (begin < text.size()) {
    std::size_t end = text.find('\n', begin);
    if (end == std::string_view::npos) end = text.size();
    std::string_view line = text.substr(begin, end - begin);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    lines.push_back(line);
    begin = end + 1;
  }
  return lines;
}

int column_index(const std::vector<std::string>& header, const std::string& name) {
  const auto it = std::find(header.begin(), header.end(), name);
  return it == header.end() ? -1 : static_cast<int>(it - header.begin());
}

// JSON for a <script type="application/json"> element: '<' only occurs inside JSON strings,
// where \u003c is the same character, so no "</script>" or "<!--" can end the element early.
std::string json_for_script(const nlohmann::json& value) {
  const std::string text = value.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  std::string out;
  out.reserve(text.size() + 64);
  for (const char c : text) {
    if (c == '<') {
      out += "\\u003c";
    } else {
      out.push_back(c);
    }
  }
  return out;
}

// Replaces every case-insensitive occurrence of `needle` ("</script", "</style") so inlined
// code cannot close its element; "<\/" means the same inside the JS strings and regexes and
// the CSS strings where such text could occur.
std::string escape_closing_tag(const std::string& code, const std::string& needle) {
  std::string out;
  out.reserve(code.size());
  std::size_t i = 0;
  while (i < code.size()) {
    bool match = i + needle.size() <= code.size();
    for (std::size_t k = 0; match && k < needle.size(); ++k) {
      match = std::tolower(static_cast<unsigned char>(code[i + k])) == needle[k];
    }
    if (match) {
      out += "<\\/";
      i += 2;
    } else {
      out.push_back(code[i]);
      ++i;
    }
  }
  return out;
}

std::string html_escape(const std::string& text) {
  std::string out;
  for (const char c : text) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      default: out.push_back(c);
    }
  }
  return out;
}

std::string page(const std::string& title, const nlohmann::json& data, const ViewerBundle& bundle) {
  std::string out;
  out.reserve(bundle.script.size() + bundle.style.size() + 4096);
  out += "<!doctype html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n";
  out += "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n";
  out += cat("<title>", html_escape(title), "</title>\n");
  out += cat("<style>\n", escape_closing_tag(bundle.style, "</style"), "\n</style>\n");
  out += "</head>\n<body>\n";
  out += "<noscript>This report needs JavaScript to draw the replay and the plots.</noscript>\n";
  out += "<div id=\"app\"></div>\n";
  out += "<script type=\"application/json\" id=\"sidestep-data\">";
  out += json_for_script(data);
  out += "</script>\n<script>\n";
  out += escape_closing_tag(bundle.script, "</script");
  out += "\n</script>\n</body>\n</html>\n";
  return out;
}

std::string temp_name(const fs::path& file) {
  std::random_device entropy;
  return cat(".", file.filename().string(), ".partial-", std::to_string(entropy()));
}

// Every `stride`-th position of trajectory.csv (and the last), for the index's overview.
nlohmann::json path_overview(const RunFiles& run) {
  const std::vector<std::string_view> lines = lines_of(run.trajectory_csv);
  nlohmann::json points = nlohmann::json::array();
  if (lines.size() < 2) return points;
  const std::vector<std::string> header = split(lines[0], ',');
  const int px = column_index(header, "px");
  const std::size_t rows = lines.size() - 1;
  const std::size_t stride = std::max<std::size_t>(1, (rows + kIndexPathPoints - 1) / kIndexPathPoints);
  std::vector<std::size_t> picked;
  for (std::size_t r = 1; r <= rows; r += stride) picked.push_back(r);
  if (picked.back() != rows) picked.push_back(rows);  // end where the run ended
  for (const std::size_t r : picked) {
    const std::vector<std::string> fields = split(lines[r], ',');
    nlohmann::json point = nlohmann::json::array();
    for (int axis = 0; axis < 3; ++axis) {
      const std::string& field = fields[static_cast<std::size_t>(px + axis)];
      char* end = nullptr;
      const double value = std::strtod(field.c_str(), &end);
      if (field.empty() || end != field.c_str() + field.size()) {
        throw ReportError((run.dir / "trajectory.csv").string() + ":" + std::to_string(r + 1) +
                          ": position '" + field + "' is not a number");
      }
      point.push_back(value);
    }
    points.push_back(point);
  }
  return points;
}

}  // namespace

std::optional<fs::path> find_viewer_bundle(const std::vector<fs::path>& candidates) {
  for (const fs::path& dir : candidates) {
    if (dir.empty()) continue;
    std::error_code ec;
    if (fs::is_regular_file(dir / kViewerScript, ec) && fs::is_regular_file(dir / kViewerStyle, ec)) {
      return dir;
    }
  }
  return std::nullopt;
}

ViewerBundle load_viewer_bundle(const fs::path& dir) {
  ViewerBundle bundle;
  bundle.dir = dir;
  bundle.script = read_required(dir / kViewerScript, "the viewer's script");
  bundle.style = read_required(dir / kViewerStyle, "the viewer's style sheet");
  if (bundle.script.empty()) throw ReportError((dir / kViewerScript).string() + ": empty");
  return bundle;
}

RunFiles read_run_folder(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw ReportError(dir.string() + ": not a run folder (no such folder)");
  RunFiles run;
  run.dir = dir;
  run.trajectory_csv = read_required(dir / "trajectory.csv", "written by `sidestep run`");
  run.summary_json = read_required(dir / "summary.json", "written by `sidestep run`");
  run.scenario_json = read_required(
      dir / "scenario.json", "written by `sidestep run` since reports exist; fly the scenario again");
  if (std::optional<std::string> horizon = read_text(dir / "horizon.csv")) run.horizon_csv = *horizon;

  const nlohmann::json summary = parse_json(run.summary_json, dir / "summary.json");
  const nlohmann::json scenario = parse_json(run.scenario_json, dir / "scenario.json");
  if (!summary.contains("steps") || !summary["steps"].is_number_integer()) {
    throw ReportError((dir / "summary.json").string() + ": steps: missing or not an integer");
  }
  for (const char* key : {"name", "dt", "target", "obstacles", "safety_margin", "controller"}) {
    if (!scenario.contains(key)) {
      throw ReportError((dir / "scenario.json").string() + ": " + key + ": missing");
    }
  }

  const std::vector<std::string_view> lines = lines_of(run.trajectory_csv);
  const fs::path csv = dir / "trajectory.csv";
  if (lines.empty()) throw ReportError(csv.string() + ": empty");
  const std::vector<std::string> header = split(lines[0], ',');
  for (const char* column : {"t", "px", "py", "pz", "vx", "vy", "vz", "u1", "u2", "u3", "solve_ms"}) {
    if (column_index(header, column) < 0) {
      throw ReportError(csv.string() + ": header: no column '" + column + "'");
    }
  }
  const auto expected = summary["steps"].get<long long>();
  const auto rows = static_cast<long long>(lines.size()) - 1;
  if (rows != expected) {
    throw ReportError(csv.string() + ": " + std::to_string(rows) + " rows, summary.json says " +
                      std::to_string(expected) + " steps");
  }
  for (std::size_t r = 1; r < lines.size(); ++r) {
    const std::size_t fields = static_cast<std::size_t>(std::count(lines[r].begin(), lines[r].end(), ',')) + 1;
    if (fields != header.size()) {
      throw ReportError(csv.string() + ":" + std::to_string(r + 1) + ": " + std::to_string(fields) +
                        " fields, the header has " + std::to_string(header.size()));
    }
  }
  if (!run.horizon_csv.empty()) {
    const auto horizon_rows = static_cast<long long>(lines_of(run.horizon_csv).size()) - 1;
    if (horizon_rows != expected) {
      throw ReportError((dir / "horizon.csv").string() + ": " + std::to_string(horizon_rows) +
                        " rows, summary.json says " + std::to_string(expected) + " steps");
    }
  }
  return run;
}

std::string report_html(const RunFiles& run, const ViewerBundle& bundle) {
  nlohmann::json data;
  data["kind"] = "report";
  data["format"] = kDataFormat;
  data["summary"] = parse_json(run.summary_json, run.dir / "summary.json");
  data["scenario"] = parse_json(run.scenario_json, run.dir / "scenario.json");
  data["trajectory_csv"] = run.trajectory_csv;
  data["horizon_csv"] = run.horizon_csv;
  const std::string name = data["scenario"].value("name", run.dir.filename().string());
  return page(cat("sidestep report: ", name), data, bundle);
}

std::string index_html(const std::vector<RunFiles>& runs, const std::vector<std::string>& links,
                       const ViewerBundle& bundle) {
  nlohmann::json data;
  data["kind"] = "index";
  data["format"] = kDataFormat;
  nlohmann::json entries = nlohmann::json::array();
  for (std::size_t i = 0; i < runs.size(); ++i) {
    entries.push_back({{"href", i < links.size() ? links[i] : std::string()},
                       {"summary", parse_json(runs[i].summary_json, runs[i].dir / "summary.json")},
                       {"scenario", parse_json(runs[i].scenario_json, runs[i].dir / "scenario.json")},
                       {"path", path_overview(runs[i])}});
  }
  data["runs"] = entries;
  return page(cat("sidestep runs (", std::to_string(runs.size()), ")"), data, bundle);
}

void write_file_atomically(const fs::path& file, const std::string& text) {
  const fs::path parent = file.has_parent_path() ? file.parent_path() : fs::path(".");
  const fs::path temp = parent / temp_name(file);
  {
    std::ofstream out(temp, std::ios::binary | std::ios::trunc);
    if (!out) throw ReportError(cat("cannot open ", temp.string(), " for writing"));
    out.write(text.data(), static_cast<std::streamsize>(text.size()));
    out.close();
    if (!out) {
      std::error_code ec;
      fs::remove(temp, ec);
      throw ReportError(cat("cannot write ", temp.string()));
    }
  }
  std::error_code ec;
  fs::rename(temp, file, ec);
  if (ec) {
    std::error_code ignored;
    fs::remove(temp, ignored);
    throw ReportError(cat("cannot rename ", temp.string(), " to ", file.string(), ": ", ec.message()));
  }
}

fs::path write_report(const fs::path& run_dir, const ViewerBundle& bundle) {
  const RunFiles run = read_run_folder(run_dir);
  const fs::path file = run_dir / "report.html";
  write_file_atomically(file, report_html(run, bundle));
  return file;
}

void write_index(const fs::path& index_file, const std::vector<fs::path>& run_dirs,
                 const ViewerBundle& bundle) {
  std::vector<RunFiles> runs;
  std::vector<std::string> links;
  const fs::path index_dir = fs::absolute(index_file).parent_path();
  for (const fs::path& dir : run_dirs) {
    runs.push_back(read_run_folder(dir));
    const fs::path relative = fs::absolute(dir / "report.html").lexically_normal().lexically_relative(
        index_dir.lexically_normal());
    links.push_back(relative.empty() ? (dir / "report.html").generic_string() : relative.generic_string());
  }
  write_file_atomically(index_file, index_html(runs, links, bundle));
}

}  // namespace sidestep
