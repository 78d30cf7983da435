// Scenario loader (SPEC 2, 3): the seed files, defaults, every kind of error with its line
// and key path, and hostile input that must fail fast.

#include <gtest/gtest.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "sidestep/io/scenario_loader.hpp"

namespace sidestep {
namespace {

const std::string kSourceDir = SIDESTEP_SOURCE_DIR;

std::string seed_path(const std::string& name) { return kSourceDir + "/scenarios/" + name + ".yaml"; }

/// The issues a text raises; fails the test when it parses.
std::vector<ScenarioIssue> issues_of(const std::string& yaml) {
  try {
    parse_scenario(yaml, "t.yaml");
  } catch (const ScenarioError& error) {
    return error.issues();
  }
  ADD_FAILURE() << "expected a ScenarioError for:\n" << yaml;
  return {};
}

std::vector<ScenarioIssue> issues_of_file(const std::string& path) {
  try {
    load_scenario(path);
  } catch (const ScenarioError& error) {
    return error.issues();
  }
  ADD_FAILURE() << "expected a ScenarioError for " << path;
  return {};
}

std::string all_messages(const std::vector<ScenarioIssue>& issues) {
  std::string out;
  for (const auto& issue : issues) out += issue.to_string() + "\n";
  return out;
}

/// The one issue at `key_path`; fails unless there is exactly one.
ScenarioIssue issue_at(const std::vector<ScenarioIssue>& issues, const std::string& key_path) {
  const ScenarioIssue* found = nullptr;
  int count = 0;
  for (const auto& issue : issues) {
    if (issue.key_path == key_path) {
      found = &issue;
      ++count;
    }
  }
  EXPECT_EQ(count, 1) << "issues at '" << key_path << "' in:\n" << all_messages(issues);
  return found ? *found : ScenarioIssue{};
}

bool contains(const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; }

// A valid file built from top-level sections, so a test can change or add exactly one.
using Sections = std::vector<std::pair<std::string, std::string>>;

Sections base_sections() {
  return {{"name", "name: t\n"},
          {"model", "model: thrust_attitude\n"},
          {"dt", "dt: 0.05\n"},
          {"duration", "duration: 1.0\n"},
          {"start", "start:\n  position: [0, 0, 1]\n"},
          {"target", "target:\n  position: [5, 0, 1]\n"},
          {"controller", "controller:\n  type: nmpc\n"}};
}

/// The base file with section `key` replaced by `text` (appended if new, removed if empty).
std::string base_with(const std::string& key, const std::string& text) {
  Sections sections = base_sections();
  bool replaced = false;
  for (auto& [name, body] : sections) {
    if (name == key) {
      body = text;
      replaced = true;
    }
  }
  if (!replaced) sections.emplace_back(key, text);
  std::string out;
  for (const auto& [name, body] : sections) out += body;
  return out;
}

const std::string kDoubleIntegratorBase =
    "name: t\nmodel: double_integrator\ndt: 0.1\nduration: 1\n"
    "start: {position: [0, 0, 0]}\ntarget: {position: [1, 0, 0]}\n";

// ---------------------------------------------------------------------------------------
// The seed scenarios (SPEC 3)

void expect_vector(const Eigen::Vector3d& actual, double x, double y, double z) {
  EXPECT_DOUBLE_EQ(actual.x(), x);
  EXPECT_DOUBLE_EQ(actual.y(), y);
  EXPECT_DOUBLE_EQ(actual.z(), z);
}

/// What nonlinear-free, static-obstacle and dynamic-obstacle share (SPEC 3, 2).
void expect_nonlinear_seed(const Scenario& s) {
  EXPECT_EQ(s.model, ModelKind::ThrustAttitude);
  EXPECT_DOUBLE_EQ(s.dt, 0.05);
  EXPECT_DOUBLE_EQ(s.duration, 25.0);
  EXPECT_EQ(s.steps(), 500);
  expect_vector(s.start_position, 0, -2, 1);
  expect_vector(s.start_velocity, 0.2, 0.2, 0.1);
  expect_vector(s.target_position, 2, 10, 5);
  EXPECT_DOUBLE_EQ(s.target_tolerance, 0.2);
  EXPECT_EQ(s.controller.type, ControllerKind::Nmpc);
  EXPECT_EQ(s.controller.horizon, 14);
  EXPECT_EQ(s.controller.integrator, Integrator::Euler);
  EXPECT_DOUBLE_EQ(s.controller.weights.position, 3.0);
  EXPECT_DOUBLE_EQ(s.controller.weights.velocity, 0.0);
  EXPECT_DOUBLE_EQ(s.controller.weights.input, 0.0);
  EXPECT_DOUBLE_EQ(s.controller.weights.terminal_position, 10.0);
  EXPECT_DOUBLE_EQ(s.controller.weights.terminal_velocity, 0.0);
  expect_vector(s.controller.input_min, 5, -0.35, -0.35);
  expect_vector(s.controller.input_max, 13.5, 0.35, 0.35);
  EXPECT_DOUBLE_EQ(s.controller.solver.tolerance, 1e-5);
  EXPECT_EQ(s.controller.solver.max_iterations, 500);
  EXPECT_DOUBLE_EQ(s.controller.solver.time_limit, 0.05);
  EXPECT_EQ(s.estimator.type, EstimatorKind::Ekf);
  EXPECT_DOUBLE_EQ(s.estimator.process_noise, 0.1);
  EXPECT_DOUBLE_EQ(s.estimator.initial_std_position, 0.5);
  EXPECT_DOUBLE_EQ(s.estimator.initial_std_velocity, 0.5);
  EXPECT_DOUBLE_EQ(s.estimator.initial_std_attitude, 0.1);
  EXPECT_DOUBLE_EQ(s.estimator.gnss.rate, 20.0);
  EXPECT_DOUBLE_EQ(s.estimator.gnss.sigma, 0.1);
  EXPECT_TRUE(s.estimator.gnss.outages.empty());
  EXPECT_TRUE(s.estimator.gnss.glitches.empty());
  EXPECT_DOUBLE_EQ(s.disturbance.process_noise, 0.1);
  expect_vector(s.disturbance.wind, 0, 0, 0);
  EXPECT_FALSE(s.sensing.has_value());
  EXPECT_EQ(s.simulation.substeps, 10);
  EXPECT_EQ(s.simulation.seed, 1u);
  EXPECT_FALSE(s.description.empty());
}

TEST(ScenarioLoader, SeedLinearFreeHasSpec3Values) {
  const Scenario s = load_scenario(seed_path("linear-free"));
  EXPECT_EQ(s.name, "linear-free");
  EXPECT_EQ(s.source_file, seed_path("linear-free"));
  EXPECT_FALSE(s.description.empty());
  EXPECT_EQ(s.model, ModelKind::DoubleIntegrator);
  EXPECT_DOUBLE_EQ(s.dt, 0.2);
  EXPECT_DOUBLE_EQ(s.duration, 60.0);
  EXPECT_EQ(s.steps(), 300);
  expect_vector(s.start_position, 6, 3, 5);
  expect_vector(s.start_velocity, 0.6241, 0.6791, 0.3955);
  expect_vector(s.target_position, 0, 0, 0);
  EXPECT_DOUBLE_EQ(s.target_tolerance, 0.05);
  EXPECT_TRUE(s.obstacles.empty());
  EXPECT_EQ(s.controller.type, ControllerKind::LinearMpc);
  EXPECT_EQ(s.controller.horizon, 8);
  EXPECT_EQ(s.controller.integrator, Integrator::Euler);
  EXPECT_DOUBLE_EQ(s.controller.weights.position, 1.0);
  EXPECT_DOUBLE_EQ(s.controller.weights.velocity, 1.0);
  EXPECT_DOUBLE_EQ(s.controller.weights.input, 1.0);
  EXPECT_DOUBLE_EQ(s.controller.weights.terminal_position, 1.0);
  EXPECT_DOUBLE_EQ(s.controller.weights.terminal_velocity, 1.0);
  expect_vector(s.controller.input_min, -0.7349, -1.9760, -0.0755);
  expect_vector(s.controller.input_max, 0.7349, 1.9760, 0.0755);
  EXPECT_EQ(s.estimator.type, EstimatorKind::None);
  EXPECT_DOUBLE_EQ(s.disturbance.process_noise, 0.0);
  EXPECT_FALSE(s.sensing.has_value());
  EXPECT_EQ(s.simulation.substeps, 10);
  EXPECT_EQ(s.simulation.seed, 1u);
}

TEST(ScenarioLoader, SeedNonlinearFreeHasSpec3Values) {
  const Scenario s = load_scenario(seed_path("nonlinear-free"));
  EXPECT_EQ(s.name, "nonlinear-free");
  expect_nonlinear_seed(s);
  EXPECT_DOUBLE_EQ(s.start_attitude.x(), 1.0);
  EXPECT_DOUBLE_EQ(s.start_attitude.y(), 0.5);
  EXPECT_TRUE(s.obstacles.empty());
}

TEST(ScenarioLoader, SeedStaticObstacleHasSpec3Values) {
  const Scenario s = load_scenario(seed_path("static-obstacle"));
  EXPECT_EQ(s.name, "static-obstacle");
  expect_nonlinear_seed(s);
  EXPECT_DOUBLE_EQ(s.start_attitude.x(), 1.0);
  EXPECT_DOUBLE_EQ(s.start_attitude.y(), 0.5);
  ASSERT_EQ(s.obstacles.size(), 1u);
  expect_vector(s.obstacles[0].center, 0, 8, 2);
  expect_vector(s.obstacles[0].velocity, 0, 0, 0);
  EXPECT_DOUBLE_EQ(s.obstacles[0].radius, 2.0);
  EXPECT_DOUBLE_EQ(s.safety_margin, 0.5);
}

TEST(ScenarioLoader, SeedDynamicObstacleHasSpec3Values) {
  const Scenario s = load_scenario(seed_path("dynamic-obstacle"));
  EXPECT_EQ(s.name, "dynamic-obstacle");
  expect_nonlinear_seed(s);
  EXPECT_DOUBLE_EQ(s.start_attitude.x(), 1.0);
  EXPECT_DOUBLE_EQ(s.start_attitude.y(), 1.0);
  ASSERT_EQ(s.obstacles.size(), 1u);
  expect_vector(s.obstacles[0].center, 2, 0, 0);
  expect_vector(s.obstacles[0].velocity, -0.05, 0.6, 0.2);
  EXPECT_DOUBLE_EQ(s.obstacles[0].radius, 2.0);
  EXPECT_DOUBLE_EQ(s.safety_margin, 0.5);
}

// ---------------------------------------------------------------------------------------
// Defaults and optional sections

TEST(ScenarioLoader, MinimalFileGetsSpec2Defaults) {
  const Scenario s = parse_scenario(base_with("", ""));
  EXPECT_EQ(s.name, "t");
  EXPECT_EQ(s.description, "");
  EXPECT_EQ(s.source_file, "");  // parsed from memory
  expect_vector(s.start_velocity, 0, 0, 0);
  EXPECT_DOUBLE_EQ(s.start_attitude.x(), 0.0);
  EXPECT_DOUBLE_EQ(s.start_attitude.y(), 0.0);
  EXPECT_DOUBLE_EQ(s.target_tolerance, 0.2);
  EXPECT_TRUE(s.obstacles.empty());
  EXPECT_DOUBLE_EQ(s.safety_margin, 0.5);
  EXPECT_EQ(s.controller.horizon, 20);
  EXPECT_EQ(s.controller.integrator, Integrator::Euler);
  EXPECT_DOUBLE_EQ(s.controller.weights.position, 1.0);
  EXPECT_DOUBLE_EQ(s.controller.weights.velocity, 0.0);
  EXPECT_DOUBLE_EQ(s.controller.weights.input, 0.0);
  EXPECT_DOUBLE_EQ(s.controller.weights.terminal_position, 1.0);
  EXPECT_DOUBLE_EQ(s.controller.weights.terminal_velocity, 0.0);
  expect_vector(s.controller.input_min, 5, -0.35, -0.35);
  expect_vector(s.controller.input_max, 13.5, 0.35, 0.35);
  EXPECT_DOUBLE_EQ(s.controller.solver.tolerance, 1e-5);
  EXPECT_EQ(s.controller.solver.max_iterations, 500);
  EXPECT_DOUBLE_EQ(s.controller.solver.time_limit, 0.05);
  EXPECT_EQ(s.estimator.type, EstimatorKind::None);
  EXPECT_DOUBLE_EQ(s.disturbance.process_noise, 0.0);
  expect_vector(s.disturbance.wind, 0, 0, 0);
  EXPECT_FALSE(s.sensing.has_value());
  EXPECT_EQ(s.simulation.substeps, 10);
  EXPECT_EQ(s.simulation.seed, 1u);
}

TEST(ScenarioLoader, EmptyOptionalSectionsGetTheirDefaults) {
  std::string yaml = base_with("estimator", "estimator: {type: ekf}\n");
  yaml += "sensing: {}\nsimulation: {}\ndisturbance: {}\nobstacles: []\n";
  const Scenario s = parse_scenario(yaml);
  EXPECT_EQ(s.estimator.type, EstimatorKind::Ekf);
  EXPECT_DOUBLE_EQ(s.estimator.process_noise, 0.1);
  EXPECT_DOUBLE_EQ(s.estimator.initial_std_position, 0.5);
  EXPECT_DOUBLE_EQ(s.estimator.initial_std_velocity, 0.5);
  EXPECT_DOUBLE_EQ(s.estimator.initial_std_attitude, 0.1);
  EXPECT_DOUBLE_EQ(s.estimator.gnss.rate, 20.0);
  EXPECT_DOUBLE_EQ(s.estimator.gnss.sigma, 0.1);
  ASSERT_TRUE(s.sensing.has_value());  // present, even empty: obstacles are sensed
  EXPECT_DOUBLE_EQ(s.sensing->range, 8.0);
  EXPECT_DOUBLE_EQ(s.sensing->sigma, 0.05);
  EXPECT_EQ(s.simulation.substeps, 10);
  EXPECT_EQ(s.simulation.seed, 1u);
  EXPECT_TRUE(s.obstacles.empty());
}

TEST(ScenarioLoader, EveryOptionalValueIsRead) {
  std::string yaml = base_with("estimator",
                               "estimator:\n"
                               "  type: ekf\n"
                               "  process_noise: 0.3\n"
                               "  initial_std: {position: 1.5, velocity: 0.25, attitude: 0.05}\n"
                               "  gnss:\n"
                               "    rate: 5\n"
                               "    sigma: 0.4\n"
                               "    outages: [[8.0, 11.0], [12, 12.5]]\n"
                               "    glitches:\n"
                               "      - {start: 5.0, end: 6.0, offset: [30, 0, -1]}\n");
  yaml += "description: a test\n"
          "safety_margin: 0\n"
          "obstacles:\n  - {center: [10, 0, 0], radius: 1.5, velocity: [0, 1, 0]}\n"
          "disturbance: {process_noise: 0.2, wind: [1, -2, 0.5]}\n"
          "sensing: {range: 4, sigma: 0}\n"
          "simulation: {substeps: 3, seed: 18446744073709551615}\n";
  const Scenario s = parse_scenario(yaml);
  EXPECT_EQ(s.description, "a test");
  EXPECT_DOUBLE_EQ(s.safety_margin, 0.0);
  ASSERT_EQ(s.obstacles.size(), 1u);
  expect_vector(s.obstacles[0].center, 10, 0, 0);
  expect_vector(s.obstacles[0].velocity, 0, 1, 0);
  EXPECT_DOUBLE_EQ(s.obstacles[0].radius, 1.5);
  EXPECT_DOUBLE_EQ(s.estimator.process_noise, 0.3);
  EXPECT_DOUBLE_EQ(s.estimator.initial_std_position, 1.5);
  EXPECT_DOUBLE_EQ(s.estimator.initial_std_velocity, 0.25);
  EXPECT_DOUBLE_EQ(s.estimator.initial_std_attitude, 0.05);
  EXPECT_DOUBLE_EQ(s.estimator.gnss.rate, 5.0);
  EXPECT_DOUBLE_EQ(s.estimator.gnss.sigma, 0.4);
  ASSERT_EQ(s.estimator.gnss.outages.size(), 2u);
  EXPECT_DOUBLE_EQ(s.estimator.gnss.outages[0].first, 8.0);
  EXPECT_DOUBLE_EQ(s.estimator.gnss.outages[0].second, 11.0);
  EXPECT_DOUBLE_EQ(s.estimator.gnss.outages[1].first, 12.0);
  EXPECT_DOUBLE_EQ(s.estimator.gnss.outages[1].second, 12.5);
  ASSERT_EQ(s.estimator.gnss.glitches.size(), 1u);
  EXPECT_DOUBLE_EQ(s.estimator.gnss.glitches[0].start, 5.0);
  EXPECT_DOUBLE_EQ(s.estimator.gnss.glitches[0].end, 6.0);
  expect_vector(s.estimator.gnss.glitches[0].offset, 30, 0, -1);
  EXPECT_DOUBLE_EQ(s.disturbance.process_noise, 0.2);
  expect_vector(s.disturbance.wind, 1, -2, 0.5);
  ASSERT_TRUE(s.sensing.has_value());
  EXPECT_DOUBLE_EQ(s.sensing->range, 4.0);
  EXPECT_DOUBLE_EQ(s.sensing->sigma, 0.0);
  EXPECT_EQ(s.simulation.substeps, 3);
  EXPECT_EQ(s.simulation.seed, std::numeric_limits<std::uint64_t>::max());
}

TEST(ScenarioLoader, IntegralFloatsAreAcceptedWhereIntegersAreExpected) {
  const Scenario s =
      parse_scenario(base_with("controller", "controller:\n  type: nmpc\n  horizon: 14.0\n"
                                             "  solver: {max_iterations: 1e6}\n"));
  EXPECT_EQ(s.controller.horizon, 14);
  EXPECT_EQ(s.controller.solver.max_iterations, 1000000);
  EXPECT_EQ(parse_scenario(base_with("simulation", "simulation: {substeps: +7e2, seed: +0}\n")).simulation.substeps,
            700);
}

TEST(ScenarioLoader, NmpcOnDoubleIntegratorWithExactIntegratorIsAllowed) {
  const Scenario s = parse_scenario(kDoubleIntegratorBase +
                                    "controller:\n  type: nmpc\n  integrator: exact\n"
                                    "  input_bounds: {min: [-1, -1, -1], max: [1, 1, 1]}\n");
  EXPECT_EQ(s.model, ModelKind::DoubleIntegrator);
  EXPECT_EQ(s.controller.type, ControllerKind::Nmpc);
  EXPECT_EQ(s.controller.integrator, Integrator::Exact);
  expect_vector(s.controller.input_min, -1, -1, -1);
}

// ---------------------------------------------------------------------------------------
// Messages

TEST(ScenarioLoader, IssueToStringIsFileLineKeyPathMessage) {
  EXPECT_EQ((ScenarioIssue{"a.yaml", 7, "controller.input_bounds.min", "bad"}).to_string(),
            "a.yaml:7: controller.input_bounds.min: bad");
  EXPECT_EQ((ScenarioIssue{"a.yaml", 0, "dt", "bad"}).to_string(), "a.yaml: dt: bad");
  EXPECT_EQ((ScenarioIssue{"a.yaml", 3, "", "bad"}).to_string(), "a.yaml:3: bad");
  EXPECT_EQ((ScenarioIssue{"a.yaml", 0, "", "bad"}).to_string(), "a.yaml: bad");
}

TEST(ScenarioLoader, ErrorWhatListsEveryIssueOnItsOwnLine) {
  const ScenarioError error({{"f", 1, "a", "x"}, {"f", 2, "b", "y"}});
  EXPECT_STREQ(error.what(), "f:1: a: x\nf:2: b: y");
  EXPECT_EQ(error.issues().size(), 2u);
}

TEST(ScenarioLoader, MultiErrorFileReportsEveryProblemWithLineAndKeyPath) {
  const std::string yaml =
      "name: bad name!\n"                      // 1
      "model: thrust_attitude\n"               // 2
      "dt: fast\n"                             // 3
      "duration: .inf\n"                       // 4
      "start:\n"                               // 5
      "  position: [0, 0]\n"                   // 6
      "  velocty: [0, 0, 0]\n"                 // 7
      "target:\n"                              // 8
      "  position: [1, 2, 3]\n"                // 9
      "  tolerance: 0\n"                       // 10
      "obstacles:\n"                           // 11
      "  - center: [9, 9, 9]\n"                // 12
      "    radius: 1\n"                        // 13
      "  - center: [0, 0, 0]\n"                // 14
      "    radius: -2\n"                       // 15
      "controller:\n"                          // 16
      "  type: linear_mpc\n"                   // 17
      "  horizon: 1e9\n"                       // 18
      "  integrator: exact\n"                  // 19
      "  input_bounds: {min: [5, -0.35, 0.5], max: [13.5, 0.35, 0.35]}\n"  // 20
      "simulation: {substeps: 10, seed: 1}\n"  // 21
      "simulation: {substeps: 5}\n"            // 22
      "colour: red\n";                         // 23
  const auto issues = issues_of(yaml);
  const std::vector<std::pair<int, std::string>> expected = {
      {1, "name"},
      {3, "dt"},
      {4, "duration"},
      {6, "start.position"},
      {7, "start.velocty"},
      {10, "target.tolerance"},
      {15, "obstacles[1].radius"},
      {17, "controller.type"},
      {18, "controller.horizon"},
      {19, "controller.integrator"},
      {20, "controller.input_bounds.min"},
      {22, "simulation"},
      {23, "colour"},
  };
  ASSERT_EQ(issues.size(), expected.size()) << all_messages(issues);
  for (const auto& [line, key_path] : expected) {
    const ScenarioIssue issue = issue_at(issues, key_path);
    EXPECT_EQ(issue.line, line) << key_path;
    EXPECT_EQ(issue.file, "t.yaml");
  }
  EXPECT_TRUE(contains(issue_at(issues, "start.velocty").message, "did you mean 'velocity'"));
  EXPECT_TRUE(contains(issue_at(issues, "simulation").message, "duplicate key (first given on line 21)"));
  EXPECT_TRUE(contains(issue_at(issues, "controller.input_bounds.min").message, "min[2] = 0.5 is above max[2] = 0.35"));
  EXPECT_EQ(issue_at(issues, "dt").to_string(), "t.yaml:3: dt: expected a number, got 'fast'");
}

TEST(ScenarioLoader, OneProblemInEverySectionIsEachReported) {
  const std::string yaml =
      "name: t\n"                                                         // 1
      "description: [x]\n"                                                // 2
      "model: double_integrator\n"                                        // 3
      "dt: 0\n"                                                           // 4
      "duration: -1\n"                                                    // 5
      "start: {position: [0, 0, 0], attitude: [0, 0]}\n"                  // 6
      "target: {position: [1, 0, 0], tolerance: .nan}\n"                  // 7
      "obstacles: [{center: [9, 9, 9], radius: 1, colour: red}]\n"        // 8
      "safety_margin: -1\n"                                               // 9
      "controller: {type: nmpc, integrator: rk4, input_bounds: {min: [1, 1, 1], max: [0, 1, 1]}}\n"  // 10
      "estimator: {type: ekf, gnss: {sigma: 0, outages: [[2, 1]]}}\n"     // 11
      "disturbance: {wind: [0, 0]}\n"                                     // 12
      "sensing: {range: -8}\n"                                            // 13
      "simulation: {substeps: 0, seed: 1.5}\n";                           // 14
  const auto issues = issues_of(yaml);
  const std::vector<std::pair<int, std::string>> expected = {
      {2, "description"},
      {4, "dt"},
      {5, "duration"},
      {6, "start.attitude"},
      {7, "target.tolerance"},
      {8, "obstacles[0].colour"},
      {9, "safety_margin"},
      {10, "controller.integrator"},
      {10, "controller.input_bounds.min"},
      {11, "estimator.gnss.sigma"},
      {11, "estimator.gnss.outages[0][1]"},
      {12, "disturbance.wind"},
      {13, "sensing.range"},
      {14, "simulation.substeps"},
      {14, "simulation.seed"},
  };
  ASSERT_EQ(issues.size(), expected.size()) << all_messages(issues);
  for (const auto& [line, key_path] : expected) EXPECT_EQ(issue_at(issues, key_path).line, line) << key_path;
}

TEST(ScenarioLoader, MoreThanAHundredProblemsAreCappedWithASummaryLine) {
  std::string yaml = base_with("", "");
  for (int i = 0; i < 150; ++i) yaml += "unknown_" + std::to_string(i) + ": 1\n";
  const auto issues = issues_of(yaml);
  ASSERT_EQ(issues.size(), 101u);
  EXPECT_TRUE(contains(issues.back().message, "50 more problem(s) not shown"));
}

// ---------------------------------------------------------------------------------------
// Unreadable, oversized, not YAML, wrong top level

TEST(ScenarioLoader, MissingFileIsReportedAsUnreadable) {
  const std::string path = kSourceDir + "/scenarios/no-such-file.yaml";
  const auto issues = issues_of_file(path);
  ASSERT_EQ(issues.size(), 1u);
  EXPECT_EQ(issues[0].file, path);
  EXPECT_EQ(issues[0].line, 0);
  EXPECT_TRUE(contains(issues[0].message, "cannot open the file: No such file or directory"));
}

TEST(ScenarioLoader, DirectoryIsReportedAsUnreadable) {
  const auto issues = issues_of_file(kSourceDir + "/scenarios");
  ASSERT_EQ(issues.size(), 1u);
  EXPECT_TRUE(contains(issues[0].message, "Is a directory")) << issues[0].message;
}

class ScenarioLoaderFile : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = std::filesystem::temp_directory_path() /
            ("sidestep_loader_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) +
             ".yaml");
  }
  void TearDown() override { std::filesystem::remove(path_); }
  void write(const std::string& text) {
    std::ofstream out(path_, std::ios::binary);
    out << text;
  }
  std::filesystem::path path_;
};

TEST_F(ScenarioLoaderFile, FileLargerThanOneMebibyteIsRejectedBeforeParsing) {
  // Broken YAML first: the size check must answer before any parse error could.
  write("name: [\n" + std::string((1 << 20) + 1, '#'));
  const auto issues = issues_of_file(path_.string());
  ASSERT_EQ(issues.size(), 1u);
  EXPECT_TRUE(contains(issues[0].message, "larger than 1 MiB")) << issues[0].message;
}

TEST_F(ScenarioLoaderFile, LoadedScenarioRemembersItsPath) {
  write(base_with("", ""));
  const Scenario s = load_scenario(path_.string());
  EXPECT_EQ(s.source_file, path_.string());
  EXPECT_EQ(s.name, "t");
}

TEST_F(ScenarioLoaderFile, ProblemsInALoadedFileNameThatFile) {
  write(base_with("dt", "dt: -1\n"));
  const auto issues = issues_of_file(path_.string());
  ASSERT_EQ(issues.size(), 1u);
  EXPECT_EQ(issues[0].to_string(), path_.string() + ":3: dt: must be in (0, 1000], got -1");
}

TEST(ScenarioLoader, TextLargerThanOneMebibyteIsRejectedBeforeParsing) {
  const auto issues = issues_of("name: [\n" + std::string(1 << 20, ' '));
  ASSERT_EQ(issues.size(), 1u);
  EXPECT_TRUE(contains(issues[0].message, "limited to 1 MiB")) << issues[0].message;
}

TEST(ScenarioLoader, SyntaxErrorGivesYamlCppLine) {
  const auto issues = issues_of("name: t\nmodel: thrust_attitude\ndt: 0.05: 0.1\n");
  ASSERT_EQ(issues.size(), 1u);
  EXPECT_EQ(issues[0].line, 3);
  EXPECT_TRUE(contains(issues[0].message, "not valid YAML: ")) << issues[0].message;
}

TEST(ScenarioLoader, UnclosedFlowListIsASyntaxError) {
  const auto issues = issues_of("name: t\nstart: {position: [0, 0, 0}\n");
  ASSERT_EQ(issues.size(), 1u);
  EXPECT_TRUE(contains(issues[0].message, "not valid YAML")) << issues[0].message;
  EXPECT_GE(issues[0].line, 2);
}

TEST(ScenarioLoader, TopLevelThatIsNotAMappingIsRejected) {
  for (const std::string yaml : {"- name: t\n- model: x\n", "just text\n", "42\n"}) {
    const auto issues = issues_of(yaml);
    ASSERT_EQ(issues.size(), 1u) << yaml;
    EXPECT_TRUE(contains(issues[0].message, "top level must be a mapping")) << issues[0].message;
  }
  for (const std::string yaml : {"", "# only a comment\n", "\n\n"}) {
    const auto issues = issues_of(yaml);
    ASSERT_EQ(issues.size(), 1u);
    EXPECT_TRUE(contains(issues[0].message, "the file is empty")) << issues[0].message;
  }
}

TEST(ScenarioLoader, MoreThanOneDocumentIsRejectedAtTheSecond) {
  const auto issues = issues_of(base_with("", "") + "---\nname: second\n");
  ASSERT_EQ(issues.size(), 1u);
  EXPECT_EQ(issues[0].line, 11);
  EXPECT_TRUE(contains(issues[0].message, "a second YAML document ('---')")) << issues[0].message;
}

// yaml-cpp 0.7 accepts some invalid text without an exception: it stops the document before a
// stray token and starts a "document" there (jbeder/yaml-cpp#1040, falcosecurity/falco#3281,
// where LoadAll then loops forever). Such text must be a syntax error with its line, not a
// second document, a hang or a scenario.
TEST(ScenarioLoader, StrayTextYamlCppLeavesUnreadIsASyntaxError) {
  const auto comma = issues_of(",");
  ASSERT_EQ(comma.size(), 1u);
  EXPECT_EQ(comma[0].to_string(),
            "t.yaml:1: not valid YAML: unexpected ',' after the end of the document's top-level value");

  const std::string falco =
      "- macro: m\n"                     // 1
      "  condition:\n"                   // 2
      "    (a in (\n"                    // 3
      "\"/usr/bin/x\",\n"                // 4
      "    \"-c rsync\"\n"               // 5
      "    )  )\n";                      // 6
  const auto issues = issues_of(falco);
  ASSERT_EQ(issues.size(), 1u) << all_messages(issues);
  EXPECT_EQ(issues[0].line, 4);
  EXPECT_TRUE(contains(issues[0].message, "not valid YAML: unexpected '\"/usr/bin/x\",'")) << issues[0].message;
}

TEST(ScenarioLoader, InputsThatBrokeYamlCppBeforeAreSyntaxErrors) {
  // "[[:" ran yaml-cpp 0.6 out of memory (jbeder/yaml-cpp#793); the others are fuzzer finds.
  for (const std::string yaml : {"[[:", "{!:", "- !+(.,.)", "<< : [:]ore-max-padding, *auto-init-128]",
                                 "a: [1, 2\nb: 3\n", "{a: 1, [2 b:, 3}"}) {
    SCOPED_TRACE(yaml);
    const auto issues = issues_of(yaml);
    ASSERT_EQ(issues.size(), 1u) << all_messages(issues);
    EXPECT_TRUE(contains(issues[0].message, "not valid YAML")) << issues[0].message;
    EXPECT_GE(issues[0].line, 1);
  }
}

// ---------------------------------------------------------------------------------------
// Keys

TEST(ScenarioLoader, SolverMethodDefaultsToNewtonAndTakesPanoc) {
  EXPECT_EQ(parse_scenario(base_with("", "")).controller.solver.method, SolverMethod::Newton);
  const Scenario s = parse_scenario(
      base_with("controller", "controller:\n  type: nmpc\n  solver: {method: panoc}\n"));
  EXPECT_EQ(s.controller.solver.method, SolverMethod::Panoc);
  const auto bad =
      issues_of(base_with("controller", "controller:\n  type: nmpc\n  solver: {method: ipopt}\n"));
  ASSERT_EQ(bad.size(), 1u);
  EXPECT_EQ(bad[0].key_path, "controller.solver.method");
  EXPECT_TRUE(contains(bad[0].message, "newton")) << bad[0].message;
}

TEST(ScenarioLoader, UnknownKeysAreListedWithTheAllowedOnes) {
  const auto top = issues_of(base_with("", "") + "horizon: 20\n");
  EXPECT_EQ(issue_at(top, "horizon").line, 11);
  EXPECT_TRUE(contains(issue_at(top, "horizon").message,
                       "unknown key (allowed here: name, description, model, dt, duration, start, target, "
                       "obstacles, safety_margin, controller, estimator, disturbance, sensing, guidance, simulation)"));

  const auto nested = issues_of(base_with("controller", "controller:\n  type: nmpc\n  solver: {tol: 1}\n"));
  ASSERT_EQ(nested.size(), 1u);
  EXPECT_EQ(nested[0].key_path, "controller.solver.tol");
  EXPECT_EQ(nested[0].line, 11);
  EXPECT_TRUE(contains(nested[0].message, "allowed here: tolerance, max_iterations, time_limit"));

  const auto in_list = issues_of(base_with("obstacles", "obstacles:\n  - {center: [9, 9, 9], radius: 1, mass: 2}\n"));
  EXPECT_TRUE(contains(issue_at(in_list, "obstacles[0].mass").message, "allowed here: center, radius, velocity"));
}

TEST(ScenarioLoader, DuplicateKeysAreReportedWithBothLines) {
  const auto issues = issues_of(base_with("", "") + "dt: 0.1\n");
  const ScenarioIssue issue = issue_at(issues, "dt");
  EXPECT_EQ(issue.line, 11);
  EXPECT_TRUE(contains(issue.message, "duplicate key (first given on line 3)")) << issue.message;

  const auto nested = issues_of(base_with("start", "start:\n  position: [0, 0, 1]\n  position: [0, 0, 2]\n"));
  EXPECT_EQ(issue_at(nested, "start.position").line, 7);
}

TEST(ScenarioLoader, NonTextKeysAreRejected) {
  const auto issues = issues_of(base_with("", "") + "[1, 2]: 3\n");
  ASSERT_EQ(issues.size(), 1u);
  EXPECT_EQ(issues[0].key_path, "");
  EXPECT_TRUE(contains(issues[0].message, "a key must be a plain name")) << issues[0].message;
}

TEST(ScenarioLoader, MissingRequiredKeysAreEachReported) {
  const auto top = issues_of("{}\n");
  ASSERT_EQ(top.size(), 7u) << all_messages(top);
  for (const std::string key : {"name", "model", "dt", "duration", "start", "target", "controller"}) {
    EXPECT_EQ(issue_at(top, key).message, "required key is missing");
  }

  const auto nested = issues_of(
      "name: t\nmodel: thrust_attitude\ndt: 0.05\nduration: 1\n"
      "start:\n  velocity: [0, 0, 0]\n"          // 5-6
      "target: {tolerance: 1}\n"                 // 7
      "controller:\n  horizon: 5\n"              // 8-9
      "obstacles:\n  - {velocity: [0, 0, 0]}\n");  // 10-11
  ASSERT_EQ(nested.size(), 5u) << all_messages(nested);
  EXPECT_EQ(issue_at(nested, "start.position").line, 5);  // the line of "start:"
  EXPECT_EQ(issue_at(nested, "target.position").line, 7);
  EXPECT_EQ(issue_at(nested, "controller.type").line, 8);
  EXPECT_EQ(issue_at(nested, "obstacles[0].center").line, 11);
  EXPECT_EQ(issue_at(nested, "obstacles[0].radius").line, 11);
}

// ---------------------------------------------------------------------------------------
// Types and values

struct BadValueCase {
  std::string section;      // top-level section to replace or add
  std::string text;         // its new text
  std::string key_path;     // where the one issue must be reported
  std::string message_part; // what the message must say
};

void expect_single_issue(const BadValueCase& bad) {
  SCOPED_TRACE(bad.text);
  const auto issues = issues_of(base_with(bad.section, bad.text));
  ASSERT_EQ(issues.size(), 1u) << all_messages(issues);
  EXPECT_EQ(issues[0].key_path, bad.key_path);
  EXPECT_TRUE(contains(issues[0].message, bad.message_part)) << issues[0].message;
  EXPECT_GT(issues[0].line, 0);
}

TEST(ScenarioLoader, WrongTypesAreReported) {
  const std::vector<BadValueCase> cases = {
      {"dt", "dt: fast\n", "dt", "expected a number, got 'fast'"},
      {"dt", "dt: '0.05'\n", "dt", "expected a number, got the quoted text '0.05'"},
      {"dt", "dt: true\n", "dt", "expected a number, got 'true'"},
      {"dt", "dt: [0.05]\n", "dt", "expected a number, got a list of 1"},
      {"dt", "dt:\n", "dt", "expected a number, got nothing"},
      {"dt", "dt: 0x10\n", "dt", "expected a number, got '0x10'"},
      {"dt", "dt: +-5\n", "dt", "expected a number, got '+-5'"},
      {"dt", "dt: !!str 5\n", "dt", "expected a number, got '5' tagged tag:yaml.org,2002:str"},
      {"name", "name: [a]\n", "name", "expected text, got a list of 1"},
      {"start", "start: [0, 0, 1]\n", "start", "expected a mapping with keys position, velocity, attitude"},
      {"start", "start:\n  position: 5\n", "start.position", "expected a list of 3 numbers, got '5'"},
      {"start", "start:\n  position: [0, 0]\n", "start.position", "expected a list of 3 numbers, got 2 values"},
      {"start", "start:\n  position: [0, 0, 1, 2]\n", "start.position", "got 4 values"},
      {"start", "start:\n  position: [0, 0, 1]\n  attitude: [0, 0, 0]\n", "start.attitude",
       "expected a list of 2 numbers, got 3 values"},
      {"start", "start:\n  position: [0, x, 1]\n", "start.position[1]", "expected a number, got 'x'"},
      {"start", "start:\n  position: {x: 0}\n", "start.position", "got a mapping"},
      {"obstacles", "obstacles: {center: [9, 9, 9], radius: 1}\n", "obstacles", "expected a list, got a mapping"},
      {"obstacles", "obstacles:\n  - [9, 9, 9]\n", "obstacles[0]", "expected a mapping with keys center, radius"},
      {"controller", "controller:\n  type: [nmpc]\n", "controller.type", "expected one of nmpc, linear_mpc"},
      {"controller", "controller:\n  type: nmpc\n  horizon: '20'\n", "controller.horizon",
       "expected an integer, got the quoted text '20'"},
      {"controller", "controller:\n  type: nmpc\n  horizon: 10^30\n", "controller.horizon",
       "expected a number, got '10^30'"},
      {"estimator", "estimator:\n  gnss: {outages: [8]}\n  type: ekf\n", "estimator.gnss.outages[0]", "expected a list, got '8'"},
      {"estimator", "estimator:\n  gnss: {outages: [[8, 9, 11]]}\n  type: ekf\n", "estimator.gnss.outages[0]",
       "expected [start, end] (s), got a list of 3"},
      {"description", "description: [a, b]\n", "description", "expected text, got a list of 2"},
      {"model", "model: {kind: thrust_attitude}\n", "model", "expected one of thrust_attitude, double_integrator"},
      {"obstacles", "obstacles:\n  - {center: [9, 9, 9], radius: 1, velocity: [0, 1]}\n", "obstacles[0].velocity",
       "expected a list of 3 numbers, got 2 values"},
      {"obstacles", "obstacles:\n  - {center: [9, 9, 9], radius: [1]}\n", "obstacles[0].radius",
       "expected a number, got a list of 1"},
      {"safety_margin", "safety_margin: half\n", "safety_margin", "expected a number, got 'half'"},
      {"controller", "controller:\n  type: nmpc\n  weights: [3, 0, 0, 10, 0]\n", "controller.weights",
       "expected a mapping with keys position, velocity, input, terminal_position, terminal_velocity"},
      {"controller", "controller:\n  type: nmpc\n  input_bounds: {min: 5, max: [13.5, 0.35, 0.35]}\n",
       "controller.input_bounds.min", "expected a list of 3 numbers, got '5'"},
      {"controller", "controller:\n  type: nmpc\n  solver: {max_iterations: many}\n",
       "controller.solver.max_iterations", "expected a number, got 'many'"},
      {"estimator", "estimator: ekf\n", "estimator", "expected a mapping with keys type, process_noise"},
      {"estimator", "estimator:\n  gnss: {glitches: [[5, 6]]}\n  type: ekf\n", "estimator.gnss.glitches[0]",
       "expected a mapping with keys start, end, offset"},
      {"estimator", "estimator:\n  gnss: {glitches: [{start: 5, end: 6}]}\n  type: ekf\n", "estimator.gnss.glitches[0].offset",
       "required key is missing"},
      {"estimator", "estimator:\n  gnss: {glitches: [{start: 5, end: 6, offset: [1, 2]}]}\n  type: ekf\n",
       "estimator.gnss.glitches[0].offset", "expected a list of 3 numbers, got 2 values"},
      {"disturbance", "disturbance: {wind: 3}\n", "disturbance.wind", "expected a list of 3 numbers, got '3'"},
      {"sensing", "sensing: true\n", "sensing", "expected a mapping with keys range, sigma"},
      {"simulation", "simulation: {seed: abc}\n", "simulation.seed", "expected a number, got 'abc'"},
  };
  for (const auto& bad : cases) expect_single_issue(bad);
}

TEST(ScenarioLoader, NonFiniteNumbersAreRejected) {
  const std::vector<BadValueCase> cases = {
      {"dt", "dt: .nan\n", "dt", "must be a finite number, got .nan"},
      {"dt", "dt: .NaN\n", "dt", "must be a finite number"},
      {"dt", "dt: .inf\n", "dt", "must be a finite number, got .inf"},
      {"dt", "dt: -.Inf\n", "dt", "must be a finite number"},
      {"dt", "dt: 1e999\n", "dt", "must be a finite number, got 1e999 (overflows a double)"},
      {"dt", "dt: -1e999\n", "dt", "overflows a double"},
      {"dt", "dt: nan\n", "dt", "must be a finite number"},
      {"dt", "dt: 1e-999\n", "dt", "too close to zero"},
      {"start", "start:\n  position: [0, .inf, 0]\n", "start.position[1]", "must be a finite number"},
      {"disturbance", "disturbance: {wind: [0, 0, .nan]}\n", "disturbance.wind[2]", "must be a finite number"},
  };
  for (const auto& bad : cases) expect_single_issue(bad);
}

TEST(ScenarioLoader, OutOfRangeValuesAreRejected) {
  const std::string obstacle = "obstacles:\n  - center: [9, 9, 9]\n";
  const std::vector<BadValueCase> cases = {
      {"dt", "dt: 0\n", "dt", "must be in (0, 1000], got 0"},
      {"dt", "dt: -0.05\n", "dt", "must be in (0, 1000], got -0.05"},
      {"dt", "dt: 1000.5\n", "dt", "must be in (0, 1000], got 1000.5"},
      {"duration", "duration: 0\n", "duration", "must be > 0"},
      {"duration", "duration: 50001\n", "duration", "steps; at most 1000000 are allowed"},
      {"duration", "duration: 0.02\n", "duration", "shorter than one controller step"},
      {"target", "target:\n  position: [5, 0, 1]\n  tolerance: 0\n", "target.tolerance", "must be in (0, 1000000], got 0"},
      {"obstacles", obstacle + "    radius: 0\n", "obstacles[0].radius", "must be in (0, 1000000]"},
      {"obstacles", obstacle + "    radius: -1\n", "obstacles[0].radius", "must be in (0, 1000000]"},
      {"safety_margin", "safety_margin: -0.1\n", "safety_margin", "must be in [0, 1000000], got -0.1"},
      {"controller", "controller:\n  type: nmpc\n  horizon: 0\n", "controller.horizon",
       "must be an integer in [1, 1000], got 0"},
      {"controller", "controller:\n  type: nmpc\n  horizon: 1001\n", "controller.horizon", "in [1, 1000]"},
      {"controller", "controller:\n  type: nmpc\n  horizon: 2.5\n", "controller.horizon",
       "must be an integer, got 2.5"},
      {"controller", "controller:\n  type: nmpc\n  weights: {position: -1}\n", "controller.weights.position",
       "must be >= 0"},
      {"controller", "controller:\n  type: nmpc\n  weights: {velocity: -1}\n", "controller.weights.velocity",
       "must be >= 0"},
      {"controller", "controller:\n  type: nmpc\n  weights: {input: -1}\n", "controller.weights.input",
       "must be >= 0"},
      {"controller", "controller:\n  type: nmpc\n  weights: {terminal_position: -1}\n",
       "controller.weights.terminal_position", "must be >= 0"},
      {"controller", "controller:\n  type: nmpc\n  weights: {terminal_velocity: -1}\n",
       "controller.weights.terminal_velocity", "must be >= 0"},
      {"controller", "controller:\n  type: nmpc\n  solver: {tolerance: 0}\n", "controller.solver.tolerance",
       "must be > 0"},
      {"controller", "controller:\n  type: nmpc\n  solver: {max_iterations: 0}\n",
       "controller.solver.max_iterations", "in [1, 1000000]"},
      {"controller", "controller:\n  type: nmpc\n  solver: {max_iterations: 1000001}\n",
       "controller.solver.max_iterations", "in [1, 1000000]"},
      {"controller", "controller:\n  type: nmpc\n  solver: {time_limit: 0}\n", "controller.solver.time_limit",
       "must be > 0"},
      {"controller", "controller:\n  type: nmpc\n  input_bounds: {min: [5, 0.4, -0.35], max: [13.5, 0.35, 0.35]}\n",
       "controller.input_bounds.min", "min[1] = 0.4 is above max[1] = 0.35"},
      {"estimator", "estimator: {type: ekf, process_noise: -0.1}\n", "estimator.process_noise", "must be in [0, 1000]"},
      {"estimator", "estimator: {type: ekf, initial_std: {position: 0}}\n", "estimator.initial_std.position", "must be in (0, 1000000]"},
      {"estimator", "estimator: {type: ekf, initial_std: {velocity: -1}}\n", "estimator.initial_std.velocity", "must be in (0, 1000]"},
      {"estimator", "estimator: {type: ekf, initial_std: {attitude: 0}}\n", "estimator.initial_std.attitude", "must be in (0, 3.14159"},
      {"estimator", "estimator: {type: ekf, gnss: {rate: 0}}\n", "estimator.gnss.rate", "must be in (0, 1000000], got 0"},
      {"estimator", "estimator: {type: ekf, gnss: {rate: 1.5e6}}\n", "estimator.gnss.rate", "must be in (0, 1000000]"},
      {"estimator", "estimator: {type: ekf, gnss: {sigma: 0}}\n", "estimator.gnss.sigma", "must be in (0, 1000000]"},
      {"estimator", "estimator: {type: ekf, gnss: {outages: [[3, 2]]}}\n", "estimator.gnss.outages[0][1]",
       "interval end 2 must be after its start 3"},
      {"estimator", "estimator: {type: ekf, gnss: {outages: [[3, 3]]}}\n", "estimator.gnss.outages[0][1]", "must be after"},
      {"estimator", "estimator: {type: ekf, gnss: {glitches: [{start: 6, end: 5, offset: [1, 0, 0]}]}}\n",
       "estimator.gnss.glitches[0].end", "interval end 5 must be after its start 6"},
      {"disturbance", "disturbance: {process_noise: -1}\n", "disturbance.process_noise", "must be in [0, 1000]"},
      {"sensing", "sensing: {range: 0}\n", "sensing.range", "must be in (0, 1000000]"},
      {"sensing", "sensing: {sigma: -0.01}\n", "sensing.sigma", "must be in [0, 1000000]"},
      {"simulation", "simulation: {substeps: 0}\n", "simulation.substeps", "in [1, 1000]"},
      {"simulation", "simulation: {substeps: 1001}\n", "simulation.substeps", "in [1, 1000]"},
      {"simulation", "simulation: {seed: -1}\n", "simulation.seed", "must be an integer in [0, 18446744073709551615]"},
      {"simulation", "simulation: {seed: 0.5}\n", "simulation.seed", "must be an integer, got 0.5"},
      // Physical magnitudes (scenario_limits: kMaxCoordinate, kMaxSpeed, kMaxAcceleration).
      {"start", "start:\n  position: [0, 0, 1.0e300]\n", "start.position[2]", "must be in [-1000000, 1000000], got 1.0e300"},
      {"start", "start:\n  position: [0, 0, 1]\n  velocity: [0, -1001, 0]\n", "start.velocity[1]",
       "must be in [-1000, 1000]"},
      {"start", "start:\n  position: [0, 0, 1]\n  attitude: [3.2, 0]\n", "start.attitude[0]", "must be in [-3.14159"},
      {"target", "target:\n  position: [5, 0, 2e6]\n", "target.position[2]", "must be in [-1000000, 1000000]"},
      {"obstacles", "obstacles:\n  - {center: [1e308, 9, 9], radius: 1}\n", "obstacles[0].center[0]",
       "must be in [-1000000, 1000000]"},
      {"obstacles", obstacle + "    radius: 2e6\n", "obstacles[0].radius", "must be in (0, 1000000], got 2e6"},
      {"obstacles", "obstacles:\n  - {center: [9, 9, 9], radius: 1, velocity: [0, 0, 1e4]}\n",
       "obstacles[0].velocity[2]", "must be in [-1000, 1000]"},
      {"disturbance", "disturbance: {wind: [1e200, 0, 0]}\n", "disturbance.wind[0]", "must be in [-1000, 1000]"},
      {"disturbance", "disturbance: {process_noise: 1e200}\n", "disturbance.process_noise", "must be in [0, 1000]"},
      {"controller", "controller:\n  type: nmpc\n  input_bounds: {min: [5, -0.35, -0.35], max: [1e4, 0.35, 0.35]}\n",
       "controller.input_bounds.max[0]", "must be in [-1000, 1000]"},
      {"estimator", "estimator: {type: ekf, gnss: {sigma: 1e200}}\n", "estimator.gnss.sigma", "must be in (0, 1000000]"},
      {"estimator", "estimator: {type: ekf, gnss: {glitches: [{start: 5, end: 6, offset: [2e6, 0, 0]}]}}\n",
       "estimator.gnss.glitches[0].offset[0]", "must be in [-1000000, 1000000]"},
  };
  for (const auto& bad : cases) expect_single_issue(bad);
}

TEST(ScenarioLoader, HugeIntegersAreOutOfRangeNotOverflowed) {
  const std::vector<BadValueCase> cases = {
      {"controller", "controller:\n  type: nmpc\n  horizon: 1e9\n", "controller.horizon",
       "must be an integer in [1, 1000], got 1e9"},
      {"controller", "controller:\n  type: nmpc\n  horizon: 1000000000000000000000000000000\n",
       "controller.horizon", "must be an integer in [1, 1000]"},
      {"controller", "controller:\n  type: nmpc\n  horizon: 1e30\n", "controller.horizon", "in [1, 1000]"},
      {"controller", "controller:\n  type: nmpc\n  horizon: -4294967295\n", "controller.horizon", "in [1, 1000]"},
      {"controller", "controller:\n  type: nmpc\n  solver: {max_iterations: 4294967297}\n",
       "controller.solver.max_iterations", "in [1, 1000000]"},
      {"simulation", "simulation: {seed: 18446744073709551616}\n", "simulation.seed",
       "must be an integer in [0, 18446744073709551615]"},
      {"simulation", "simulation: {seed: 1.8446744073709552e19}\n", "simulation.seed", "must be an integer in"},
      {"simulation", "simulation: {substeps: 1e300}\n", "simulation.substeps", "in [1, 1000]"},
  };
  for (const auto& bad : cases) expect_single_issue(bad);
}

TEST(ScenarioLoader, BadEnumValuesListTheAllowedOnes) {
  const std::vector<BadValueCase> cases = {
      {"model", "model: quadrotor\n", "model", "expected one of thrust_attitude, double_integrator; got 'quadrotor'"},
      {"controller", "controller:\n  type: mpc\n", "controller.type", "expected one of nmpc, linear_mpc; got 'mpc'"},
      {"controller", "controller:\n  type: NMPC\n", "controller.type", "expected one of nmpc, linear_mpc"},
      {"controller", "controller:\n  type: nmpc\n  integrator: rk45\n", "controller.integrator",
       "expected one of euler, rk4; got 'rk45'"},
      {"estimator", "estimator: {type: ukf}\n", "estimator.type", "expected one of ekf, none; got 'ukf'"},
  };
  for (const auto& bad : cases) expect_single_issue(bad);
}

TEST(ScenarioLoader, NameMustMatchThePattern) {
  for (const std::string name : {"'bad name'", "a/b", "'..'", "café", "''"}) {
    expect_single_issue({"name", "name: " + name + "\n", "name", "must match [A-Za-z0-9_-]+"});
  }
  EXPECT_EQ(parse_scenario(base_with("name", "name: Static_obstacle-2\n")).name, "Static_obstacle-2");
}

// ---------------------------------------------------------------------------------------
// Combinations

TEST(ScenarioLoader, LinearMpcWithThrustAttitudeIsRejected) {
  expect_single_issue({"controller", "controller:\n  type: linear_mpc\n", "controller.type",
                       "linear_mpc needs model double_integrator"});
}

TEST(ScenarioLoader, IntegratorMustSuitTheModel) {
  expect_single_issue({"controller", "controller:\n  type: nmpc\n  integrator: exact\n", "controller.integrator",
                       "expected one of euler, rk4; got 'exact'"});
  const auto issues = issues_of(kDoubleIntegratorBase +
                                "controller:\n  type: linear_mpc\n  integrator: rk4\n"
                                "  input_bounds: {min: [-1, -1, -1], max: [1, 1, 1]}\n");
  ASSERT_EQ(issues.size(), 1u) << all_messages(issues);
  EXPECT_EQ(issues[0].key_path, "controller.integrator");
  EXPECT_TRUE(contains(issues[0].message, "expected one of euler, exact; got 'rk4'"));
  EXPECT_EQ(parse_scenario(base_with("controller", "controller:\n  type: nmpc\n  integrator: rk4\n"))
                .controller.integrator,
            Integrator::Rk4);
}

TEST(ScenarioLoader, StartAttitudeForDoubleIntegratorIsRejected) {
  const auto issues = issues_of(
      "name: t\nmodel: double_integrator\ndt: 0.1\nduration: 1\n"
      "start:\n  position: [0, 0, 0]\n  attitude: [0, 0]\n"
      "target: {position: [1, 0, 0]}\n"
      "controller:\n  type: linear_mpc\n  input_bounds: {min: [-1, -1, -1], max: [1, 1, 1]}\n");
  ASSERT_EQ(issues.size(), 1u) << all_messages(issues);
  EXPECT_EQ(issues[0].key_path, "start.attitude");
  EXPECT_EQ(issues[0].line, 7);
  EXPECT_TRUE(contains(issues[0].message, "double_integrator has no attitude"));
}

TEST(ScenarioLoader, InputBoundsAreRequiredForDoubleIntegrator) {
  const auto issues = issues_of(kDoubleIntegratorBase + "controller:\n  type: linear_mpc\n");
  ASSERT_EQ(issues.size(), 1u) << all_messages(issues);
  EXPECT_EQ(issues[0].key_path, "controller.input_bounds");
  EXPECT_EQ(issues[0].line, 7);  // the line of "controller:"
  EXPECT_TRUE(contains(issues[0].message, "required for double_integrator"));

  const auto half = issues_of(kDoubleIntegratorBase + "controller:\n  type: linear_mpc\n  input_bounds: {max: [1, 1, 1]}\n");
  ASSERT_EQ(half.size(), 1u) << all_messages(half);
  EXPECT_EQ(half[0].key_path, "controller.input_bounds.min");
  EXPECT_EQ(half[0].message, "required key is missing");
}

TEST(ScenarioLoader, StartOrTargetInsideAnObstacleAtTimeZeroIsRejected) {
  // Sphere at [3, 0, 1], radius 2: start [0, 0, 1] is 3 m away (outside), target [5, 0, 1] 2 m (on the surface).
  const auto on_surface = parse_scenario(base_with("obstacles", "obstacles:\n  - {center: [3, 0, 1], radius: 2}\n"));
  EXPECT_EQ(on_surface.obstacles.size(), 1u);

  // obstacles[0] is invalid: the message still names the file's index of the one the target is in.
  const auto inside = issues_of(base_with("obstacles", "obstacles:\n  - {center: [9, 9, 9], radius: 0}\n"
                                                       "  - {center: [4, 0, 1], radius: 2.5}\n"));
  ASSERT_EQ(inside.size(), 2u) << all_messages(inside);
  const ScenarioIssue target_issue = issue_at(inside, "target.position");
  EXPECT_EQ(target_issue.line, 8);
  EXPECT_TRUE(contains(target_issue.message, "inside obstacles[1] at t = 0 (1 m from its centre, radius 2.5 m)"))
      << target_issue.message;
  EXPECT_EQ(issue_at(inside, "obstacles[0].radius").line, 12);

  const auto start_inside = issues_of(base_with("obstacles", "obstacles:\n  - {center: [0, 0.5, 1], radius: 1}\n"));
  ASSERT_EQ(start_inside.size(), 1u) << all_messages(start_inside);
  EXPECT_EQ(start_inside[0].key_path, "start.position");
  EXPECT_EQ(start_inside[0].line, 6);

  // Only t = 0 counts: a sphere that reaches the start after 1 s is allowed.
  EXPECT_NO_THROW(parse_scenario(
      base_with("obstacles", "obstacles:\n  - {center: [0, -3, 1], radius: 1, velocity: [0, 3, 0]}\n")));
}

// ---------------------------------------------------------------------------------------
// Hostile input: each fails fast with one clear message

TEST(ScenarioLoader, DeepFlowNestingIsRejectedWithoutRecursingIntoIt) {
  const auto issues = issues_of(std::string(100000, '['));
  ASSERT_EQ(issues.size(), 1u);
  EXPECT_EQ(issues[0].line, 1);
  EXPECT_TRUE(contains(issues[0].message, "nested more than 64 levels deep")) << issues[0].message;
}

TEST(ScenarioLoader, DeepBlockNestingIsRejectedWithoutRecursingIntoIt) {
  std::string dashes;
  for (int i = 0; i < 100000; ++i) dashes += "- ";
  const auto issues = issues_of(dashes + "1\n");
  ASSERT_EQ(issues.size(), 1u);
  EXPECT_TRUE(contains(issues[0].message, "nested more than 64 levels deep")) << issues[0].message;

  std::string keys;
  for (int i = 0; i < 100000; ++i) keys += "? ";
  EXPECT_TRUE(contains(issues_of(keys)[0].message, "nested more than 64 levels deep"));
}

TEST(ScenarioLoader, NestingLimitIsSixtyFourLevels) {
  // The top-level mapping is level 1, so 63 brackets reach level 64.
  const auto at_limit = issues_of(base_with("", "") + "extra: " + std::string(63, '[') + std::string(63, ']') + "\n");
  ASSERT_EQ(at_limit.size(), 1u);
  EXPECT_EQ(at_limit[0].key_path, "extra");  // parsed; only the key is unknown
  const auto over = issues_of(base_with("", "") + "extra: " + std::string(64, '[') + std::string(64, ']') + "\n");
  ASSERT_EQ(over.size(), 1u);
  EXPECT_EQ(over[0].line, 11);
  EXPECT_TRUE(contains(over[0].message, "nested more than 64 levels deep"));
}

TEST(ScenarioLoader, AliasBombIsRejectedAtTheFirstAlias) {
  const std::string billion_laughs =
      "name: t\n"
      "a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n"
      "b: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]\n"
      "c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b]\n"
      "d: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c]\n"
      "e: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d]\n"
      "f: &f [*e, *e, *e, *e, *e, *e, *e, *e, *e]\n"
      "g: &g [*f, *f, *f, *f, *f, *f, *f, *f, *f]\n"
      "h: &h [*g, *g, *g, *g, *g, *g, *g, *g, *g]\n"
      "i: &i [*h, *h, *h, *h, *h, *h, *h, *h, *h]\n"
      "obstacles: *i\n";
  const auto issues = issues_of(billion_laughs);
  ASSERT_EQ(issues.size(), 1u);
  EXPECT_EQ(issues[0].line, 3);
  EXPECT_TRUE(contains(issues[0].message, "YAML aliases ('*name') are not allowed")) << issues[0].message;

  const auto single = issues_of(base_with("dt", "dt: &step 0.05\n") + "safety_margin: *step\n");
  ASSERT_EQ(single.size(), 1u);
  EXPECT_EQ(single[0].line, 11);
}

TEST(ScenarioLoader, HundredThousandValuesAreRejectedBeforeATreeIsBuilt) {
  std::string yaml = base_with("", "") + "extra: [";
  for (int i = 0; i < 100001; ++i) yaml += "1,";
  yaml += "1]\n";
  const auto issues = issues_of(yaml);
  ASSERT_EQ(issues.size(), 1u);
  EXPECT_TRUE(contains(issues[0].message, "more than 100000 YAML values")) << issues[0].message;
}

TEST(ScenarioLoader, NulBytesAreRejectedWithTheirLine) {
  const auto issues = issues_of(std::string("name: t\nmodel: thrust\0attitude\n", 31));
  ASSERT_EQ(issues.size(), 1u);
  EXPECT_EQ(issues[0].line, 2);
  EXPECT_TRUE(contains(issues[0].message, "NUL byte at offset 21")) << issues[0].message;
}

TEST(ScenarioLoader, Utf16FileIsRejectedAsNotUtf8) {
  const std::string utf16_le("\xFF\xFEn\0a\0m\0e\0:\0 \0t\0", 16);
  const auto issues = issues_of(utf16_le);
  ASSERT_EQ(issues.size(), 1u);
  EXPECT_TRUE(contains(issues[0].message, "must be UTF-8")) << issues[0].message;
}

TEST(ScenarioLoader, InvalidUtf8IsRejectedWithItsLine) {
  for (const std::string bad : {"caf\xE9", "\xC0\xAF", "\xED\xA0\x80", "\xF4\x90\x80\x80", "\xE2\x82"}) {
    const auto issues = issues_of("name: t\ndescription: " + bad + "\n");
    ASSERT_EQ(issues.size(), 1u);
    EXPECT_EQ(issues[0].line, 2);
    EXPECT_TRUE(contains(issues[0].message, "invalid UTF-8 at offset")) << issues[0].message;
  }
  // Valid multi-byte text is fine.
  EXPECT_EQ(parse_scenario(base_with("", "") + "description: \xC3\xA9t\xC3\xA9 \xE2\x86\x92 \xF0\x9F\x9A\x81\n")
                .description,
            "\xC3\xA9t\xC3\xA9 \xE2\x86\x92 \xF0\x9F\x9A\x81");
}

TEST(ScenarioLoader, ControlBytesAndBinaryJunkAreRejected) {
  const auto control = issues_of("name: t\x01\n");
  ASSERT_EQ(control.size(), 1u);
  EXPECT_TRUE(contains(control[0].message, "control byte 0x01 at offset 7")) << control[0].message;

  // A deterministic pseudo-random binary blob (an LCG), as from a corrupted download.
  std::string junk;
  std::uint32_t state = 12345;
  for (int i = 0; i < 4096; ++i) {
    state = state * 1664525u + 1013904223u;
    junk += static_cast<char>(state >> 24);
  }
  const auto issues = issues_of(junk);
  ASSERT_EQ(issues.size(), 1u);
  EXPECT_TRUE(contains(issues[0].message, "must be")) << issues[0].message;
}


// ---------------------------------------------------------------------------------------
// Sizes of the run (scenario_limits): each in range, but not all together

/// `count` spheres far from the base file's start and target (0.1 m radius, 1 m apart).
std::string far_obstacles(int count) {
  std::string out = "obstacles:\n";
  for (int j = 0; j < count; ++j) out += "  - {center: [" + std::to_string(100 + j) + ", 100, 100], radius: 0.1}\n";
  return out;
}

TEST(ScenarioLoader, ObstacleCountIsLimited) {
  EXPECT_EQ(parse_scenario(base_with("obstacles", far_obstacles(scenario_limits::kMaxObstacles))).obstacles.size(),
            1000u);
  const auto issues = issues_of(base_with("obstacles", far_obstacles(scenario_limits::kMaxObstacles + 1)));
  ASSERT_EQ(issues.size(), 1u) << all_messages(issues);
  EXPECT_EQ(issues[0].to_string(), "t.yaml:11: obstacles: 1001 spheres; at most 1000 are allowed");
}

TEST(ScenarioLoader, HorizonTimesObstaclesIsLimitedForTheNmpc) {
  // N M = 1000 x 100 = 100000 constraints per solve is the limit; 1000 x 101 is over it.
  const std::string long_horizon = "controller:\n  type: nmpc\n  horizon: 1000\n";
  std::string at_limit = base_with("controller", long_horizon) + far_obstacles(100);
  EXPECT_EQ(parse_scenario(at_limit).obstacles.size(), 100u);

  const auto issues = issues_of(base_with("controller", long_horizon) + far_obstacles(101));
  ASSERT_EQ(issues.size(), 1u) << all_messages(issues);
  EXPECT_EQ(issues[0].key_path, "obstacles");
  EXPECT_EQ(issues[0].line, 12);
  EXPECT_TRUE(contains(issues[0].message, "horizon x spheres = 1000 x 101 = 101000 obstacle constraints per solve; "
                                          "at most 100000 are allowed"))
      << issues[0].message;

  // The linear MPC takes no obstacle constraints, so the product does not apply to it.
  const Scenario linear = parse_scenario(kDoubleIntegratorBase +
                                         "controller:\n  type: linear_mpc\n  horizon: 1000\n"
                                         "  input_bounds: {min: [-1, -1, -1], max: [1, 1, 1]}\n" +
                                         far_obstacles(101));
  EXPECT_EQ(linear.obstacles.size(), 101u);
}

/// A thrust_attitude file with this timing and controller (lines 1-7), then `extra`.
std::string timed(const std::string& dt, const std::string& duration, const std::string& controller,
                  const std::string& extra = "") {
  return "name: t\nmodel: thrust_attitude\ndt: " + dt + "\nduration: " + duration +
         "\nstart: {position: [0, 0, 1]}\ntarget: {position: [5, 0, 1]}\ncontroller: " + controller + "\n" + extra;
}

TEST(ScenarioLoader, LoggedPositionsOfARunAreLimited) {
  // K (M + N + 1) <= 5e7: 1e6 steps with N = 49 and no sphere is the limit exactly.
  const Scenario at_limit = parse_scenario(timed("0.001", "1000", "{type: nmpc, horizon: 49}"));
  EXPECT_EQ(at_limit.steps(), 1000000);
  EXPECT_EQ(at_limit.controller.horizon, 49);

  const auto issues = issues_of(timed("0.001", "1000", "{type: nmpc, horizon: 50}"));
  ASSERT_EQ(issues.size(), 1u) << all_messages(issues);
  EXPECT_EQ(issues[0].key_path, "duration");
  EXPECT_EQ(issues[0].line, 4);
  EXPECT_TRUE(contains(issues[0].message, "steps x (spheres + horizon + 1) = 1000000 x 51 = 51000000 positions to "
                                          "log; at most 50000000"))
      << issues[0].message;

  // Spheres count as much as stages: N = 20 with 29 spheres is the limit, 30 is over.
  EXPECT_EQ(parse_scenario(timed("0.001", "1000", "{type: nmpc}", far_obstacles(29))).obstacles.size(), 29u);
  const auto spheres = issues_of(timed("0.001", "1000", "{type: nmpc}", far_obstacles(30)));
  ASSERT_EQ(spheres.size(), 1u) << all_messages(spheres);
  EXPECT_TRUE(contains(spheres[0].message, "= 1000000 x 51 = 51000000")) << spheres[0].message;
}

TEST(ScenarioLoader, StepLimitCountsStepsRoundedAsSpec5Does) {
  // K = round(duration / dt): 1000.0004 s of 1 ms is 1e6 steps (allowed), 1000.0006 s is 1e6 + 1.
  EXPECT_EQ(parse_scenario(timed("0.001", "1000.0004", "{type: nmpc, horizon: 10}")).steps(), 1000000);
  const auto issues = issues_of(timed("0.001", "1000.0006", "{type: nmpc, horizon: 10}"));
  ASSERT_EQ(issues.size(), 1u) << all_messages(issues);
  EXPECT_EQ(issues[0].key_path, "duration");
  EXPECT_TRUE(contains(issues[0].message, "steps; at most 1000000 are allowed")) << issues[0].message;

  // A ratio that overflows a double is refused, not cast to int.
  const auto overflow = issues_of(timed("1e-300", "1e300", "{type: nmpc}"));
  ASSERT_EQ(overflow.size(), 1u) << all_messages(overflow);
  EXPECT_TRUE(contains(overflow[0].message, "duration / dt = inf steps")) << overflow[0].message;
}

TEST(ScenarioLoader, DtAndGnssRateAtTheirUpperLimitsAreAccepted) {
  // 1000 s x 1e6 Hz: the GNSS epoch index t * rate stays far inside a 64-bit integer.
  const Scenario s = parse_scenario(timed("1000", "1000", "{type: nmpc}", "estimator: {type: ekf, gnss: {rate: 1e6}}\n"));
  EXPECT_DOUBLE_EQ(s.dt, 1000.0);
  EXPECT_EQ(s.steps(), 1);
  EXPECT_DOUBLE_EQ(s.estimator.gnss.rate, 1e6);
}

TEST(ScenarioLoader, GnssIntervalListsAreLimited) {
  const auto intervals = [](int count, const std::string& item) {
    std::string out = "[";
    for (int i = 0; i < count; ++i) out += (i ? ", " : "") + item;
    return out + "]";
  };
  const std::string outage = "[1, 2]", glitch = "{start: 1, end: 2, offset: [1, 0, 0]}";
  const Scenario at_limit = parse_scenario(
      base_with("estimator", "estimator:\n  gnss:\n    outages: " + intervals(1000, outage) + "\n    glitches: " +
                                 intervals(1000, glitch) + "\n  type: ekf\n"));
  EXPECT_EQ(at_limit.estimator.gnss.outages.size(), 1000u);
  EXPECT_EQ(at_limit.estimator.gnss.glitches.size(), 1000u);

  const auto issues = issues_of(
      base_with("estimator", "estimator:\n  gnss:\n    outages: " + intervals(1001, outage) + "\n    glitches: " +
                                 intervals(1001, glitch) + "\n  type: ekf\n"));
  ASSERT_EQ(issues.size(), 2u) << all_messages(issues);
  EXPECT_EQ(issue_at(issues, "estimator.gnss.outages").message, "1001 intervals; at most 1000 are allowed");
  EXPECT_EQ(issue_at(issues, "estimator.gnss.outages").line, 13);
  EXPECT_EQ(issue_at(issues, "estimator.gnss.glitches").line, 14);
}

// ---------------------------------------------------------------------------------------
// Hostile files on disk

TEST_F(ScenarioLoaderFile, SparseFileOfFourGibibytesIsRefusedUnread) {
  write("name: t\n");
  std::filesystem::resize_file(path_, std::uintmax_t{4} << 30);  // a hole: no disk, no memory
  const auto issues = issues_of_file(path_.string());
  ASSERT_EQ(issues.size(), 1u);
  EXPECT_TRUE(contains(issues[0].message, "larger than 1 MiB")) << issues[0].message;
}

TEST(ScenarioLoader, EndlessDeviceIsReadOnlyUpToTheLimit) {
  const auto zero = issues_of_file("/dev/zero");
  ASSERT_EQ(zero.size(), 1u);
  EXPECT_TRUE(contains(zero[0].message, "larger than 1 MiB")) << zero[0].message;
  const auto null = issues_of_file("/dev/null");
  ASSERT_EQ(null.size(), 1u);
  EXPECT_TRUE(contains(null[0].message, "the file is empty")) << null[0].message;
}

TEST_F(ScenarioLoaderFile, LongUnknownKeyIsShortenedInItsKeyPath) {
  // An explicit key ('? ') is not held to yaml-cpp's 1024-character limit on simple keys.
  const std::string key(100000, 'k');
  write(base_with("", "") + "? " + key + "\n: 1\n");
  const auto issues = issues_of_file(path_.string());
  ASSERT_EQ(issues.size(), 1u);
  EXPECT_EQ(issues[0].key_path, std::string(64, 'k') + "...");
  EXPECT_EQ(issues[0].line, 11);
  EXPECT_LT(issues[0].to_string().size(), 400u);
}

}  // namespace
}  // namespace sidestep

namespace sidestep {
namespace {

// `guidance` (beyond SPEC 2): route by default at 3 m/s; none switches it off; a bad type or
// speed is an error at its key path.
TEST(ScenarioLoader, GuidanceDefaultsToARouteAndRejectsBadValues) {
  const Scenario defaults = parse_scenario(base_with("", ""));
  EXPECT_EQ(defaults.guidance.type, GuidanceKind::Route);
  EXPECT_DOUBLE_EQ(defaults.guidance.speed, 3.0);
  EXPECT_DOUBLE_EQ(defaults.guidance.deceleration, 2.0);
  EXPECT_EQ(defaults.guidance.max_search_work, 10'000'000);
  const Scenario off = parse_scenario(base_with(
      "guidance", "guidance: {type: none, speed: 2.5, deceleration: 0, max_search_work: 4e8}\n"));
  EXPECT_EQ(off.guidance.type, GuidanceKind::None);
  EXPECT_DOUBLE_EQ(off.guidance.speed, 2.5);
  EXPECT_DOUBLE_EQ(off.guidance.deceleration, 0.0);
  EXPECT_EQ(off.guidance.max_search_work, 400'000'000);
  EXPECT_EQ(defaults.guidance.no_path_retry, 10);
  for (const int wait : {0, 25, 1000000}) {
    const std::string text = "guidance: {no_path_retry: " + std::to_string(wait) + "}\n";
    EXPECT_EQ(parse_scenario(base_with("guidance", text)).guidance.no_path_retry, wait) << text;
  }
  for (const char* bad : {"-1", "2.5", "1000001", "1e9", "never"}) {
    const std::string text = std::string("guidance: {no_path_retry: ") + bad + "}\n";
    SCOPED_TRACE(text);
    EXPECT_FALSE(issue_at(issues_of(base_with("guidance", text)), "guidance.no_path_retry").message.empty());
  }
  for (const char* bad : {"999", "1.5e10", "1500.5", "-1", "a lot"}) {
    const std::string text = std::string("guidance: {max_search_work: ") + bad + "}\n";
    const auto work_issues = issues_of(base_with("guidance", text));
    SCOPED_TRACE(text);
    EXPECT_FALSE(issue_at(work_issues, "guidance.max_search_work").message.empty());
  }
  const auto issues =
      issues_of(base_with("guidance", "guidance: {type: astar, speed: 0, deceleration: -1}\n"));
  EXPECT_NE(issue_at(issues, "guidance.type").message.find("route"), std::string::npos);
  EXPECT_FALSE(issue_at(issues, "guidance.speed").message.empty());
  EXPECT_NE(issue_at(issues, "guidance.deceleration").message.find("in [0, 100]"), std::string::npos);
  const auto unknown = issues_of(base_with("guidance", "guidance: {kind: route}\n"));
  EXPECT_FALSE(issue_at(unknown, "guidance.kind").message.empty());
}

}  // namespace
}  // namespace sidestep

namespace sidestep {
namespace {

// Hard starts (issue 9, item 3): inside a sphere at t = 0, static or moving, is an error;
// a target in the safety shell r_j + r_s around it is a warning (scenario_warnings).
TEST(ScenarioLoader, StartOrTargetInsideAMovingSphereAtTimeZeroIsRejected) {
  // The sphere moves away at 5 m/s, but at t = 0 it holds the start [0, 0, 1] (0.5 m from its centre).
  const auto start = issues_of(
      base_with("obstacles", "obstacles:\n  - {center: [0, 0.5, 1], radius: 1, velocity: [0, 5, 0]}\n"));
  ASSERT_EQ(start.size(), 1u) << all_messages(start);
  EXPECT_EQ(start[0].key_path, "start.position");
  EXPECT_TRUE(contains(start[0].message, "inside obstacles[0] at t = 0 (0.5 m from its centre, radius 1 m)"))
      << start[0].message;
  const auto target = issues_of(
      base_with("obstacles", "obstacles:\n  - {center: [5, 0, 1.5], radius: 1, velocity: [0, 0, 2]}\n"));
  ASSERT_EQ(target.size(), 1u) << all_messages(target);
  EXPECT_EQ(target[0].key_path, "target.position");
  EXPECT_EQ(target[0].line, 8);
}

TEST(ScenarioLoader, TargetInsideASafetyShellIsAWarningNotAnError) {
  // Target [5, 0, 1]; sphere radius 1 with r_s 0.5 (default): the shell reaches 1.5 m from the centre.
  const Scenario in_shell = parse_scenario(
      base_with("obstacles", "obstacles:\n  - {center: [9, 9, 9], radius: 1}\n  - {center: [5, 1.25, 1], radius: 1}\n"),
      "shell.yaml");
  const std::vector<ScenarioIssue> warnings = scenario_warnings(in_shell);
  ASSERT_EQ(warnings.size(), 1u) << all_messages(warnings);
  EXPECT_EQ(warnings[0].file, "<string>");  // parse_scenario sets no source_file
  EXPECT_EQ(warnings[0].line, 0);
  EXPECT_EQ(warnings[0].key_path, "target.position");
  EXPECT_TRUE(contains(warnings[0].message, "inside the safety shell of obstacles[1] at t = 0 (1.25 m from its "
                                            "centre; radius + safety_margin = 1.5 m)"))
      << warnings[0].message;

  // A moving sphere counts where it is at t = 0; the file is named when the scenario has one.
  const Scenario moving = parse_scenario(
      base_with("obstacles", "obstacles:\n  - {center: [5, 0, 2.2], radius: 1, velocity: [0, 0, 3]}\n"));
  Scenario from_file = moving;
  from_file.source_file = "moving.yaml";
  ASSERT_EQ(scenario_warnings(from_file).size(), 1u);
  EXPECT_EQ(scenario_warnings(from_file)[0].to_string().rfind("moving.yaml: target.position: inside the safety shell", 0),
            0u);

  // On the shell (1.5 m) or with r_s = 0 there is nothing to warn about; nor without spheres.
  EXPECT_TRUE(scenario_warnings(parse_scenario(
                  base_with("obstacles", "obstacles:\n  - {center: [5, 1.5, 1], radius: 1}\n")))
                  .empty());
  EXPECT_TRUE(scenario_warnings(parse_scenario(
                  base_with("obstacles", "obstacles:\n  - {center: [5, 1.25, 1], radius: 1}\nsafety_margin: 0\n")))
                  .empty());
  EXPECT_TRUE(scenario_warnings(parse_scenario(base_with("", ""))).empty());
}

// linear_mpc plans without the obstacles (SPEC: the controller of the obstacle-free case):
// valid, but a warning says so; nmpc with the same spheres has none.
TEST(ScenarioLoader, LinearMpcWithObstaclesIsAWarning) {
  const std::string linear = kDoubleIntegratorBase +
                             "controller:\n  type: linear_mpc\n  input_bounds: {min: [-1, -1, -1], max: [1, 1, 1]}\n";
  const std::string spheres = "obstacles:\n  - {center: [9, 9, 9], radius: 1}\n  - {center: [-9, 9, 9], radius: 1}\n";
  const std::vector<ScenarioIssue> warnings = scenario_warnings(parse_scenario(linear + spheres));
  ASSERT_EQ(warnings.size(), 1u) << all_messages(warnings);
  EXPECT_EQ(warnings[0].key_path, "controller.type");
  EXPECT_TRUE(contains(warnings[0].message, "linear_mpc plans as if there were no obstacles")) << warnings[0].message;
  EXPECT_TRUE(contains(warnings[0].message, "the 2 sphere(s) are only logged and scored")) << warnings[0].message;
  EXPECT_TRUE(scenario_warnings(parse_scenario(linear)).empty());
  EXPECT_TRUE(scenario_warnings(parse_scenario(base_with("obstacles", spheres))).empty());  // nmpc
}

// Roll and pitch follow x' = (u - x) / tau with tau = 0.5 s: an explicit prediction step of
// dt is stable up to 2 tau (Euler) or 2.785 tau (RK4). Beyond it, a warning.
TEST(ScenarioLoader, ADtAboveTheAttitudePredictionsStabilityLimitIsAWarning) {
  const auto warnings_at = [](const std::string& dt, const std::string& integrator) {
    std::string yaml = base_with("controller", "controller:\n  type: nmpc\n  integrator: " + integrator + "\n");
    yaml.replace(yaml.find("dt: 0.05"), 8, "dt: " + dt);
    return scenario_warnings(parse_scenario(yaml));
  };
  EXPECT_TRUE(warnings_at("1.0", "euler").empty());
  const std::vector<ScenarioIssue> euler = warnings_at("1.01", "euler");
  ASSERT_EQ(euler.size(), 1u) << all_messages(euler);
  EXPECT_EQ(euler[0].key_path, "dt");
  EXPECT_EQ(euler[0].message,
            "above 1 s, where the euler prediction of roll and pitch (time constant 0.5 s) is unstable: the "
            "controller's plans and the filter diverge");
  EXPECT_TRUE(warnings_at("1.39", "rk4").empty());
  ASSERT_EQ(warnings_at("1.4", "rk4").size(), 1u);
  // The double integrator has no attitude loop.
  std::string double_integrator = kDoubleIntegratorBase +
                                  "controller:\n  type: linear_mpc\n  input_bounds: {min: [-1, -1, -1], max: [1, 1, 1]}\n";
  double_integrator.replace(double_integrator.find("dt: 0.1\nduration: 1\n"), 20, "dt: 5\nduration: 10\n");
  EXPECT_TRUE(scenario_warnings(parse_scenario(double_integrator)).empty());
}

// With Euler, roll and pitch reach the position three stages later (the velocity two): a
// shorter horizon without a velocity weight cannot steer, a warning. So is a thrust range
// without hover in it, and a start inside a safety shell.
TEST(ScenarioLoader, AHorizonNoInputCanSteerAThrustRangeWithoutHoverAndAStartInAShellAreWarnings) {
  const auto warnings_for = [](const std::string& controller) {
    return scenario_warnings(parse_scenario(base_with("controller", "controller:\n  type: nmpc\n" + controller)));
  };
  const std::vector<ScenarioIssue> short_horizon = warnings_for("  horizon: 2\n");
  ASSERT_EQ(short_horizon.size(), 1u) << all_messages(short_horizon);
  EXPECT_EQ(short_horizon[0].key_path, "controller.horizon");
  EXPECT_TRUE(contains(short_horizon[0].message, "2 with euler: no roll or pitch input reaches a weighted state"))
      << short_horizon[0].message;
  EXPECT_TRUE(contains(short_horizon[0].message, "N >= 3 with these weights")) << short_horizon[0].message;
  EXPECT_TRUE(warnings_for("  horizon: 3\n").empty());
  EXPECT_TRUE(warnings_for("  horizon: 2\n  weights: {terminal_velocity: 1}\n").empty());
  ASSERT_EQ(warnings_for("  horizon: 1\n  weights: {velocity: 1}\n").size(), 1u);
  EXPECT_TRUE(warnings_for("  horizon: 1\n  integrator: rk4\n").empty());

  const std::vector<ScenarioIssue> no_hover =
      warnings_for("  input_bounds: {min: [5, -0.35, -0.35], max: [9.5, 0.35, 0.35]}\n");
  ASSERT_EQ(no_hover.size(), 1u) << all_messages(no_hover);
  EXPECT_EQ(no_hover[0].key_path, "controller.input_bounds.max");
  EXPECT_TRUE(contains(no_hover[0].message, "the thrust range [5, 9.5] m/s^2 excludes hover")) << no_hover[0].message;
  ASSERT_EQ(warnings_for("  input_bounds: {min: [10, -0.35, -0.35], max: [13.5, 0.35, 0.35]}\n").size(), 1u);

  // Start [0, 0, 1]; a sphere of radius 1 at 1.25 m, inside its 1.5 m shell (r_s 0.5).
  const std::vector<ScenarioIssue> start = scenario_warnings(
      parse_scenario(base_with("obstacles", "obstacles:\n  - {center: [0, 1.25, 1], radius: 1}\n")));
  ASSERT_EQ(start.size(), 1u) << all_messages(start);
  EXPECT_EQ(start[0].key_path, "start.position");
  EXPECT_TRUE(contains(start[0].message, "inside the safety shell of obstacles[0] at t = 0 (1.25 m from its centre"))
      << start[0].message;
}

// An estimator block must say which filter: without `type` the filter would be off (the
// default when the block is absent) and the block's settings unused.
TEST(ScenarioLoader, EstimatorBlockWithoutTypeIsRejected) {
  const auto issues = issues_of(base_with("estimator", "estimator:\n  process_noise: 0.2\n  gnss: {rate: 10, sigma: 0.2}\n"));
  ASSERT_EQ(issues.size(), 1u) << all_messages(issues);
  EXPECT_EQ(issues[0].key_path, "estimator.type");
  EXPECT_EQ(issues[0].message, "required key is missing");
  EXPECT_EQ(issues[0].line, 11);  // the line of "estimator:"
  EXPECT_EQ(parse_scenario(base_with("estimator", "estimator: {type: none}\n")).estimator.type, EstimatorKind::None);
}

// The name is also a folder's name, and the temporary folder beside it adds up to 24
// characters: at most kMaxNameLength (200) characters.
TEST(ScenarioLoader, NameLongerThanTwoHundredCharactersIsRejected) {
  const std::string longest(scenario_limits::kMaxNameLength, 'a');
  EXPECT_EQ(parse_scenario(base_with("name", "name: " + longest + "\n")).name, longest);
  const auto issues = issues_of(base_with("name", "name: " + longest + "b\n"));
  ASSERT_EQ(issues.size(), 1u) << all_messages(issues);
  EXPECT_EQ(issues[0].key_path, "name");
  EXPECT_EQ(issues[0].line, 1);
  EXPECT_EQ(issues[0].message, "is 201 characters long; at most 200 (it names the output folder)");
}

TEST(ScenarioLoader, NoShippedScenarioHasAWarning) {
  for (const auto& entry : std::filesystem::directory_iterator(kSourceDir + "/scenarios")) {
    if (entry.path().extension() != ".yaml") continue;
    const Scenario s = load_scenario(entry.path().string());
    EXPECT_TRUE(scenario_warnings(s).empty()) << all_messages(scenario_warnings(s));
  }
}

}  // namespace
}  // namespace sidestep
