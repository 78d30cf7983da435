// What the report needs from a run and how the page is put together: horizon.csv and
// scenario.json hold the plan and the scenario as flown; the page inlines the bundle and the
// run's files so that nothing can end its <script> early; a run folder's report appears with
// it or not at all; the CLI writes, skips and rebuilds reports, and says once when it cannot.
// (The page itself is tested in a browser: tests/viewer/.)

#include "sidestep/io/report_writer.hpp"

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "sidestep/io/run_writer.hpp"
#include "sidestep/io/scenario_loader.hpp"
#include "sidestep/sim/closed_loop.hpp"

namespace sidestep {
namespace {

namespace fs = std::filesystem;

const std::string kBinary = std::string(SIDESTEP_BINARY_DIR) + "/sidestep";
const std::string kScenarios = std::string(SIDESTEP_SOURCE_DIR) + "/scenarios";

std::string read_text(const fs::path& path) {
  std::ifstream file(path, std::ios::binary);
  std::stringstream buffer;
  buffer << file.rdbuf();
  return buffer.str();
}

void write_text(const fs::path& path, const std::string& text) {
  std::ofstream(path, std::ios::binary) << text;
}

std::vector<std::vector<std::string>> parse_csv(const std::string& text) {
  std::vector<std::vector<std::string>> rows;
  std::stringstream lines(text);
  std::string line;
  while (std::getline(lines, line)) {
    std::vector<std::string> cells;
    std::size_t begin = 0;
    while (true) {
      const std::size_t end = line.find(',', begin);
      cells.push_back(line.substr(begin, end == std::string::npos ? std::string::npos : end - begin));
      if (end == std::string::npos) break;
      begin = end + 1;
    }
    rows.push_back(cells);
  }
  return rows;
}

int column(const std::vector<std::string>& header, const std::string& name) {
  for (std::size_t i = 0; i < header.size(); ++i) {
    if (header[i] == name) return static_cast<int>(i);
  }
  return -1;
}

std::size_t count(const std::string& text, const std::string& needle) {
  std::size_t n = 0;
  for (std::size_t at = text.find(needle); at != std::string::npos; at = text.find(needle, at + 1)) ++n;
  return n;
}

// The JSON of the page's <script type="application/json" id="sidestep-data"> element.
nlohmann::json page_data(const std::string& html) {
  const std::string open = "<script type=\"application/json\" id=\"sidestep-data\">";
  const std::size_t begin = html.find(open);
  if (begin == std::string::npos) return nullptr;
  const std::size_t end = html.find("</script>", begin);
  return nlohmann::json::parse(html.substr(begin + open.size(), end - begin - open.size()));
}

class ReportWriter : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    scenario_ = new Scenario(load_scenario(kScenarios + "/static-obstacle.yaml"));
    result_ = new RunResult(simulate(*scenario_));
  }
  static void TearDownTestSuite() {
    delete result_;
    delete scenario_;
  }
  void SetUp() override {
    std::random_device entropy;
    dir_ = fs::temp_directory_path() / ("sidestep-report-" + std::to_string(entropy()));
    fs::create_directories(dir_);
    // A stand-in bundle whose script and style try to close their elements early.
    bundle_dir_ = dir_ / "bundle";
    fs::create_directories(bundle_dir_);
    write_text(bundle_dir_ / kViewerScript, "window.marker = '</script><b>x</b>';");
    write_text(bundle_dir_ / kViewerStyle, "b::after { content: '</STYLE>'; }");
  }
  void TearDown() override { fs::remove_all(dir_); }

  struct Outcome {
    int exit_code;
    std::string out, err;
  };
  Outcome cli(const std::string& env, const std::string& args) {
    const fs::path out = dir_ / "stdout.txt", err = dir_ / "stderr.txt";
    const std::string command =
        env + " " + kBinary + " " + args + " >" + out.string() + " 2>" + err.string();
    const int status = std::system(command.c_str());
    return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, read_text(out), read_text(err)};
  }
  std::string with_bundle() const { return "SIDESTEP_VIEWER_DIR=" + bundle_dir_.string(); }

  static Scenario* scenario_;
  static RunResult* result_;
  fs::path dir_, bundle_dir_;
};

Scenario* ReportWriter::scenario_ = nullptr;
RunResult* ReportWriter::result_ = nullptr;

TEST_F(ReportWriter, HorizonCsvHoldsEveryStepsPlanToATenthOfAMillimetre) {
  const RunLog& log = result_->log;
  const int stages = scenario_->controller.horizon + 1;
  ASSERT_EQ(log.prediction_length, stages);
  const auto rows = parse_csv(horizon_csv(log));
  ASSERT_EQ(rows.size(), log.steps.size() + 1);
  ASSERT_EQ(rows[0].size(), static_cast<std::size_t>(1 + 3 * stages));
  EXPECT_EQ(rows[0][1], "p0_x");
  EXPECT_EQ(rows[0].back(), "p" + std::to_string(stages - 1) + "_z");
  for (std::size_t k = 0; k < log.steps.size(); k += 37) {
    EXPECT_DOUBLE_EQ(std::stod(rows[k + 1][0]), log.steps[k].t);
    for (int i = 0; i < stages; ++i) {
      for (int axis = 0; axis < 3; ++axis) {
        const double logged = std::stod(rows[k + 1][static_cast<std::size_t>(1 + 3 * i + axis)]);
        ASSERT_NEAR(logged, log.predictions[k * static_cast<std::size_t>(stages) + static_cast<std::size_t>(i)](axis), 0.5e-4 + 1e-12)
            << "step " << k << " stage " << i;
      }
    }
  }
  // Stage 0 is where the controller started from: the estimate (the NMPC sees the EKF).
  EXPECT_NEAR(std::stod(rows[101][1]), log.steps[100].est_position.x(), 1e-3);
}

TEST_F(ReportWriter, ScenarioJsonHoldsWhatThePageDrawsAsFlown) {
  const nlohmann::json j = nlohmann::json::parse(scenario_json(*scenario_));
  EXPECT_EQ(j["name"], "static-obstacle");
  EXPECT_EQ(j["steps"], 500);
  EXPECT_DOUBLE_EQ(j["dt"].get<double>(), 0.05);
  ASSERT_EQ(j["obstacles"].size(), 1u);
  EXPECT_DOUBLE_EQ(j["obstacles"][0]["radius"].get<double>(), 2.0);
  EXPECT_DOUBLE_EQ(j["obstacles"][0]["center"][1].get<double>(), 8.0);
  EXPECT_DOUBLE_EQ(j["safety_margin"].get<double>(), 0.5);
  EXPECT_DOUBLE_EQ(j["controller"]["input_bounds"]["max"][0].get<double>(), 13.5);
  EXPECT_DOUBLE_EQ(j["controller"]["solver"]["time_limit"].get<double>(), 0.05);
  EXPECT_EQ(j["controller"]["horizon"], 14);
  EXPECT_DOUBLE_EQ(j["target"]["tolerance"].get<double>(), 0.2);
  EXPECT_DOUBLE_EQ(j["estimator"]["gnss"]["sigma"].get<double>(), 0.1);
  EXPECT_DOUBLE_EQ(j["estimator"]["nis_gate"].get<double>(), kGnssNisGate);
  EXPECT_EQ(j["sensing"], nullptr);
}

// The innovation columns are z - p_predicted of each fix: with 0.1 m GNSS noise their spread
// is the noise plus the filter's prior spread, and |nu|^2 / sigma^2 tracks the logged NIS.
TEST_F(ReportWriter, TrajectoryInnovationColumnsAreTheFixesInnovations) {
  const auto rows = parse_csv(trajectory_csv(*scenario_, result_->log));
  const auto& header = rows[0];
  const int ix = column(header, "innov_x"), gx = column(header, "gnss_px"), nis = column(header, "nis");
  ASSERT_GE(ix, 0);
  ASSERT_EQ(static_cast<std::size_t>(ix + 3), header.size()) << "appended after SPEC 5's columns";
  const double sigma = scenario_->estimator.gnss.sigma;
  double sum_sq = 0.0, sum_scaled = 0.0, sum_nis = 0.0;
  int fixes = 0;
  for (std::size_t r = 1; r < rows.size(); ++r) {
    ASSERT_EQ(rows[r].size(), header.size());
    const bool has_fix = !rows[r][static_cast<std::size_t>(gx)].empty();
    ASSERT_EQ(has_fix, !rows[r][static_cast<std::size_t>(ix)].empty()) << "row " << r;
    if (!has_fix || r < 40) continue;  // after the filter has converged from its initial spread
    double norm_sq = 0.0;
    for (int a = 0; a < 3; ++a) {
      const double nu = std::stod(rows[r][static_cast<std::size_t>(ix + a)]);
      norm_sq += nu * nu;
    }
    sum_sq += norm_sq;
    sum_scaled += norm_sq / (sigma * sigma);
    sum_nis += std::stod(rows[r][static_cast<std::size_t>(nis)]);
    ++fixes;
  }
  ASSERT_GT(fixes, 400);
  const double rms_per_axis = std::sqrt(sum_sq / (3.0 * fixes));
  EXPECT_GT(rms_per_axis, 0.9 * sigma);
  EXPECT_LT(rms_per_axis, 1.6 * sigma);
  // S = sigma^2 I + P_prior >= sigma^2 I, so NIS <= |nu|^2 / sigma^2, and close to it once P is small.
  EXPECT_LE(sum_nis, sum_scaled * 1.0001);
  EXPECT_GT(sum_nis, 0.5 * sum_scaled);
}

TEST_F(ReportWriter, PageInlinesBundleAndRunFilesSoNothingClosesItsElementEarly) {
  const fs::path run_dir = write_run(*scenario_, *result_, dir_ / "runs");
  RunFiles run = read_run_folder(run_dir);
  run.scenario_json = nlohmann::json::parse(run.scenario_json).dump();
  nlohmann::json scenario = nlohmann::json::parse(run.scenario_json);
  scenario["description"] = "around </script><!-- a sphere";
  run.scenario_json = scenario.dump();
  const std::string html = report_html(run, load_viewer_bundle(bundle_dir_));

  EXPECT_EQ(html.rfind("<!doctype html>", 0), 0u);
  EXPECT_EQ(count(html, "</script>"), 2u) << "the data element and the script element only";
  EXPECT_EQ(count(html, "</style>"), 1u);
  EXPECT_EQ(count(html, "<!--"), 0u);
  EXPECT_NE(html.find("window.marker = '<\\/script><b>x</b>';"), std::string::npos);
  EXPECT_NE(html.find("content: '<\\/STYLE>'"), std::string::npos);
  EXPECT_EQ(html.find("http://"), std::string::npos) << "nothing fetched";
  EXPECT_EQ(html.find("https://"), std::string::npos) << "nothing fetched";

  const nlohmann::json data = page_data(html);
  EXPECT_EQ(data["kind"], "report");
  EXPECT_EQ(data["trajectory_csv"], run.trajectory_csv);
  EXPECT_EQ(data["horizon_csv"], run.horizon_csv);
  EXPECT_EQ(data["summary"], nlohmann::json::parse(run.summary_json));
  EXPECT_EQ(data["scenario"]["description"], "around </script><!-- a sphere");
}

TEST_F(ReportWriter, FinishHookAddsFilesBeforeTheRenameAndItsFailureLeavesNothing) {
  std::vector<std::string> seen;
  const fs::path written = write_run(*scenario_, *result_, dir_ / "runs", [&](const fs::path& temp) {
    EXPECT_NE(temp, dir_ / "runs" / "static-obstacle");
    EXPECT_FALSE(fs::exists(dir_ / "runs" / "static-obstacle")) << "not renamed yet";
    for (const char* file : {"trajectory.csv", "summary.json", "scenario.json", "horizon.csv"}) {
      if (fs::exists(temp / file)) seen.emplace_back(file);
    }
    write_report(temp, load_viewer_bundle(bundle_dir_));
  });
  EXPECT_EQ(seen.size(), 4u);
  EXPECT_TRUE(fs::exists(written / "report.html"));

  fs::remove_all(dir_ / "runs");
  EXPECT_THROW(write_run(*scenario_, *result_, dir_ / "runs",
                         [](const fs::path&) { throw ReportError("disk full"); }),
               ReportError);
  EXPECT_FALSE(fs::exists(dir_ / "runs" / "static-obstacle"));
  EXPECT_TRUE(fs::is_empty(dir_ / "runs")) << "no partial folder left behind";
}

TEST_F(ReportWriter, ReadRunFolderNamesTheFileAndWhatIsWrong) {
  const fs::path run_dir = write_run(*scenario_, *result_, dir_ / "runs");
  EXPECT_NO_THROW(read_run_folder(run_dir));
  const auto message = [&]() -> std::string {
    try {
      read_run_folder(run_dir);
    } catch (const ReportError& error) {
      return error.what();
    }
    return "";
  };

  const std::string csv = read_text(run_dir / "trajectory.csv");
  write_text(run_dir / "trajectory.csv", csv.substr(0, csv.rfind('\n', csv.size() - 2) + 1));
  EXPECT_NE(message().find("trajectory.csv: 499 rows, summary.json says 500 steps"), std::string::npos) << message();
  write_text(run_dir / "trajectory.csv", csv);

  write_text(run_dir / "summary.json", "{ not json");
  EXPECT_NE(message().find("summary.json: not valid JSON"), std::string::npos) << message();
  fs::remove(run_dir / "summary.json");
  EXPECT_NE(message().find("summary.json: missing"), std::string::npos) << message();
  EXPECT_THROW(read_run_folder(dir_ / "no-such-run"), ReportError);
}

TEST_F(ReportWriter, IndexLinksEachReportRelativelyAndCarriesItsSummary) {
  const fs::path a = write_run(*scenario_, *result_, dir_ / "runs");
  Scenario other = *scenario_;
  other.name = "copy";
  const fs::path b = write_run(other, *result_, dir_ / "runs");
  write_index(dir_ / "runs" / "index.html", {a, b}, load_viewer_bundle(bundle_dir_));
  const nlohmann::json data = page_data(read_text(dir_ / "runs" / "index.html"));
  EXPECT_EQ(data["kind"], "index");
  ASSERT_EQ(data["runs"].size(), 2u);
  EXPECT_EQ(data["runs"][0]["href"], "static-obstacle/report.html");
  EXPECT_EQ(data["runs"][1]["href"], "copy/report.html");
  EXPECT_EQ(data["runs"][0]["summary"]["steps"], 500);
  const nlohmann::json& path = data["runs"][0]["path"];
  ASSERT_GE(path.size(), 250u);
  ASSERT_LE(path.size(), 401u);
  EXPECT_DOUBLE_EQ(path[0][1].get<double>(), -2.0) << "starts at the start";
  EXPECT_NEAR(path.back()[1].get<double>(), result_->log.steps.back().position.y(), 1e-12) << "ends at the end";
}

TEST_F(ReportWriter, FindViewerBundleTakesTheFirstFolderHoldingBothFiles) {
  fs::create_directories(dir_ / "half");
  write_text(dir_ / "half" / kViewerScript, "x");
  EXPECT_EQ(find_viewer_bundle({"", dir_ / "none", dir_ / "half", bundle_dir_}), bundle_dir_);
  EXPECT_FALSE(find_viewer_bundle({dir_ / "half"}).has_value());
}

TEST_F(ReportWriter, CliRunWritesReportPerScenarioAndIndex) {
  const std::string out = (dir_ / "runs").string();
  const Outcome ran = cli(with_bundle(), "run " + kScenarios + "/linear-free.yaml " + kScenarios +
                                             "/static-obstacle.yaml --out " + out);
  ASSERT_EQ(ran.exit_code, 0) << ran.err;
  EXPECT_EQ(ran.err, "");
  for (const char* name : {"linear-free", "static-obstacle"}) {
    const std::string html = read_text(dir_ / "runs" / name / "report.html");
    EXPECT_NE(html.find("window.marker"), std::string::npos) << name;
    EXPECT_EQ(page_data(html)["scenario"]["name"], name);
  }
  // The linear MPC's plan too: N = 8 gives 9 stages.
  EXPECT_EQ(parse_csv(read_text(dir_ / "runs" / "linear-free" / "horizon.csv"))[0].size(), 1u + 3u * 9u);
  EXPECT_EQ(page_data(read_text(dir_ / "runs" / "index.html"))["runs"].size(), 2u);
}

TEST_F(ReportWriter, CliRunWithoutBundleWarnsOnceAndWritesRunsWithoutReport) {
  const std::string out = (dir_ / "runs").string();
  const Outcome ran = cli("SIDESTEP_VIEWER_DIR=" + (dir_ / "nowhere").string(),
                          "run " + kScenarios + "/linear-free.yaml " + kScenarios +
                              "/static-obstacle.yaml --out " + out);
  ASSERT_EQ(ran.exit_code, 0) << ran.err;
  EXPECT_EQ(count(ran.err, "warning:"), 1u) << ran.err;
  EXPECT_EQ(count(ran.err, "\n"), 1u) << ran.err;
  EXPECT_NE(ran.err.find((dir_ / "nowhere").string()), std::string::npos) << "says where it looked";
  EXPECT_NE(ran.err.find("without report.html"), std::string::npos) << ran.err;
  for (const char* name : {"linear-free", "static-obstacle"}) {
    EXPECT_TRUE(fs::exists(dir_ / "runs" / name / "summary.json")) << name;
    EXPECT_FALSE(fs::exists(dir_ / "runs" / name / "report.html")) << name;
  }
  EXPECT_FALSE(fs::exists(dir_ / "runs" / "index.html"));
}

TEST_F(ReportWriter, CliNoReportSkipsReportSilently) {
  const Outcome ran = cli(with_bundle(), "run " + kScenarios + "/static-obstacle.yaml --no-report --out " +
                                             (dir_ / "runs").string());
  ASSERT_EQ(ran.exit_code, 0) << ran.err;
  EXPECT_EQ(ran.err, "");
  EXPECT_TRUE(fs::exists(dir_ / "runs" / "static-obstacle" / "horizon.csv"));
  EXPECT_FALSE(fs::exists(dir_ / "runs" / "static-obstacle" / "report.html"));
}

TEST_F(ReportWriter, CliReportRebuildsReportsOfAFolderOfRunsAndRejectsABadOne) {
  const std::string out = (dir_ / "runs").string();
  ASSERT_EQ(cli("", "run " + kScenarios + "/linear-free.yaml " + kScenarios +
                        "/static-obstacle.yaml --no-report --quiet --out " + out).exit_code, 0);
  const Outcome rebuilt = cli(with_bundle(), "report " + out);
  ASSERT_EQ(rebuilt.exit_code, 0) << rebuilt.err;
  EXPECT_TRUE(fs::exists(dir_ / "runs" / "linear-free" / "report.html"));
  EXPECT_TRUE(fs::exists(dir_ / "runs" / "static-obstacle" / "report.html"));
  EXPECT_EQ(page_data(read_text(dir_ / "runs" / "index.html"))["runs"].size(), 2u);

  fs::remove(dir_ / "runs" / "static-obstacle" / "scenario.json");
  fs::remove(dir_ / "runs" / "linear-free" / "report.html");
  const Outcome bad = cli(with_bundle(), "report " + out + "/linear-free " + out + "/static-obstacle");
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("static-obstacle/scenario.json: missing"), std::string::npos) << bad.err;
  EXPECT_FALSE(fs::exists(dir_ / "runs" / "linear-free" / "report.html")) << "nothing written";
}

}  // namespace
}  // namespace sidestep
