// The command line as a user meets it (SPEC 4): exit codes, messages, what is written.

#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace fs = std::filesystem;

namespace {

const std::string kBinary = std::string(SIDESTEP_BINARY_DIR) + "/sidestep";
const std::string kScenarios = std::string(SIDESTEP_SOURCE_DIR) + "/scenarios";

struct Outcome {
  int exit_code;
  std::string out;
  std::string err;
};

std::string read_text(const fs::path& path) {
  std::ifstream file(path, std::ios::binary);
  std::stringstream buffer;
  buffer << file.rdbuf();
  return buffer.str();
}

class Cli : public ::testing::Test {
 protected:
  void SetUp() override {
    std::random_device entropy;
    dir_ = fs::temp_directory_path() / ("sidestep-cli-" + std::to_string(entropy()));
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  Outcome run(const std::string& args) {
    const fs::path out = dir_ / "stdout.txt", err = dir_ / "stderr.txt";
    const std::string command = kBinary + " " + args + " >" + out.string() + " 2>" + err.string();
    const int status = std::system(command.c_str());
    return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, read_text(out), read_text(err)};
  }

  fs::path write(const std::string& name, const std::string& text) {
    const fs::path path = dir_ / name;
    std::ofstream(path) << text;
    return path;
  }

  fs::path dir_;
};

std::vector<std::vector<std::string>> read_csv(const fs::path& path) {
  std::vector<std::vector<std::string>> rows;
  std::ifstream file(path);
  std::string line;
  while (std::getline(file, line)) {
    std::vector<std::string> cells;
    std::stringstream stream(line);
    std::string cell;
    while (std::getline(stream, cell, ',')) cells.push_back(cell);
    if (!line.empty() && line.back() == ',') cells.emplace_back();
    rows.push_back(cells);
  }
  return rows;
}

int column(const std::vector<std::string>& header, const std::string& name) {
  for (std::size_t i = 0; i < header.size(); ++i) {
    if (header[i] == name) return static_cast<int>(i);
  }
  ADD_FAILURE() << "no column " << name;
  return 0;
}

const char* kLinearFreeShort = R"(
name: linear-short
model: double_integrator
dt: 0.2
duration: 2.0
start: {position: [6, 3, 5]}
target: {position: [0, 0, 0], tolerance: 0.05}
controller:
  type: linear_mpc
  horizon: 8
  input_bounds: {min: [-0.7, -0.7, -0.7], max: [0.7, 0.7, 0.7]}
)";

TEST_F(Cli, ValidateAcceptsTheFourSeedScenarios) {
  const Outcome outcome = run("validate " + kScenarios + "/linear-free.yaml " + kScenarios +
                              "/nonlinear-free.yaml " + kScenarios + "/static-obstacle.yaml " +
                              kScenarios + "/dynamic-obstacle.yaml");
  EXPECT_EQ(outcome.exit_code, 0) << outcome.err;
  EXPECT_NE(outcome.out.find("static-obstacle"), std::string::npos);
}

TEST_F(Cli, BadFileExitsTwoNamingFileLineAndKeyPathAndWritesNothing) {
  const fs::path good = write("good.yaml", kLinearFreeShort);
  const fs::path bad = write("bad.yaml", std::string(kLinearFreeShort) + "safety_margin: -1\n");
  const fs::path out = dir_ / "runs";
  const Outcome outcome = run("run " + good.string() + " " + bad.string() + " --out " + out.string());
  EXPECT_EQ(outcome.exit_code, 2);
  EXPECT_NE(outcome.err.find(bad.string() + ":12:"), std::string::npos) << outcome.err;
  EXPECT_NE(outcome.err.find("safety_margin"), std::string::npos) << outcome.err;
  EXPECT_FALSE(fs::exists(out)) << "nothing may be written when any file is bad";
}

TEST_F(Cli, UnreadableFileAndUsageErrorsExitTwo) {
  EXPECT_EQ(run("validate " + (dir_ / "missing.yaml").string()).exit_code, 2);
  EXPECT_EQ(run("fly").exit_code, 2);
  EXPECT_EQ(run("run --seed notanumber").exit_code, 2);
  EXPECT_EQ(run("").exit_code, 2);
}

// `sidestep mc ...` is handed to the Python front end unchanged ($SIDESTEP_PYTHON picks the
// interpreter; /bin/echo shows the command line it would get), and a missing interpreter is
// a clear error with exit 2.
TEST_F(Cli, McIsForwardedToPythonAndAMissingInterpreterIsAnError) {
  const std::string echo = "SIDESTEP_PYTHON=/bin/echo ";
  const fs::path out = dir_ / "mc.txt";
  int status = std::system((echo + kBinary + " mc a.yaml --runs 8 >" + out.string()).c_str());
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  EXPECT_EQ(read_text(out), "-m sidestep mc a.yaml --runs 8\n");
  const fs::path err = dir_ / "mc-err.txt";
  status = std::system(("SIDESTEP_PYTHON=/nonexistent/python " + kBinary + " mc x 2>" +
                        err.string()).c_str());
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 2);
  EXPECT_NE(read_text(err).find("SIDESTEP_PYTHON"), std::string::npos) << read_text(err);
}

TEST_F(Cli, TwoScenariosWithOneNameAreRejected) {
  const fs::path a = write("a.yaml", kLinearFreeShort);
  const fs::path b = write("b.yaml", kLinearFreeShort);
  const Outcome outcome = run("run " + a.string() + " " + b.string() + " --out " + (dir_ / "runs").string());
  EXPECT_EQ(outcome.exit_code, 2);
  EXPECT_NE(outcome.err.find("same folder"), std::string::npos) << outcome.err;
}

TEST_F(Cli, StrictExitsOneWhenTheTargetIsNotReached) {
  const fs::path scenario = write("short.yaml", kLinearFreeShort);
  const std::string out = (dir_ / "runs").string();
  EXPECT_EQ(run("run " + scenario.string() + " --quiet --out " + out).exit_code, 0);
  EXPECT_EQ(run("run " + scenario.string() + " --quiet --strict --out " + out).exit_code, 1);
}

TEST_F(Cli, LinearFreeReachesOriginWithinBoundsAndSummaryAgreesWithTrajectory) {
  const fs::path out = dir_ / "runs";
  const Outcome outcome = run("run " + kScenarios + "/linear-free.yaml --strict --out " + out.string());
  ASSERT_EQ(outcome.exit_code, 0) << outcome.err << outcome.out;
  EXPECT_NE(outcome.out.find("linear-free"), std::string::npos);

  const nlohmann::json summary = nlohmann::json::parse(read_text(out / "linear-free" / "summary.json"));
  const auto rows = read_csv(out / "linear-free" / "trajectory.csv");
  ASSERT_GT(rows.size(), 1u);
  const auto& header = rows.front();
  EXPECT_EQ(header.front(), "t");
  EXPECT_EQ(std::find(header.begin(), header.end(), "roll"), header.end()) << "no attitude for the double integrator";
  const std::size_t steps = rows.size() - 1;
  EXPECT_EQ(steps, 300u);  // 60 s / 0.2 s
  EXPECT_EQ(summary["steps"].get<std::size_t>(), steps);
  EXPECT_TRUE(summary["reached"].get<bool>());
  EXPECT_EQ(summary["input_bound_violations"].get<int>(), 0);
  EXPECT_TRUE(summary["estimation"].is_null());
  EXPECT_TRUE(summary["min_clearance"].is_null());

  const int px = column(header, "px"), u1 = column(header, "u1"), t = column(header, "t");
  const double bounds[3] = {0.7349, 1.9760, 0.0755};
  double first_reach = -1.0, path = 0.0;
  bool reached = false;
  for (std::size_t k = 1; k <= steps; ++k) {
    const auto& r = rows[k];
    EXPECT_TRUE(r[static_cast<std::size_t>(column(header, "est_px"))].empty());
    double err2 = 0.0;
    for (int i = 0; i < 3; ++i) {
      err2 += std::pow(std::stod(r[static_cast<std::size_t>(px + i)]), 2);
      EXPECT_LE(std::abs(std::stod(r[static_cast<std::size_t>(u1 + i)])), bounds[i]);
    }
    if (!reached && k > 1) {
      double step2 = 0.0;
      for (int i = 0; i < 3; ++i) {
        step2 += std::pow(std::stod(r[static_cast<std::size_t>(px + i)]) -
                              std::stod(rows[k - 1][static_cast<std::size_t>(px + i)]), 2);
      }
      path += std::sqrt(step2);
    }
    if (!reached && std::sqrt(err2) <= 0.05) {
      reached = true;
      first_reach = std::stod(r[static_cast<std::size_t>(t)]);
    }
    if (k == steps) {
      EXPECT_NEAR(summary["final_position_error"].get<double>(), std::sqrt(err2), 1e-12);
      EXPECT_LE(std::sqrt(err2), 0.05);
    }
  }
  ASSERT_TRUE(reached);
  EXPECT_NEAR(summary["time_to_target"].get<double>(), first_reach, 1e-12);
  EXPECT_NEAR(summary["path_length"].get<double>(), path, 1e-9);
  EXPECT_NEAR(summary["straight_line_distance"].get<double>(), std::sqrt(36.0 + 9.0 + 25.0), 1e-12);
}

TEST_F(Cli, OneSeedGivesTheSameTrajectoryApartFromSolveTime) {
  const std::string file = kScenarios + "/linear-free.yaml";
  ASSERT_EQ(run("run " + file + " --quiet --seed 5 --out " + (dir_ / "a").string()).exit_code, 0);
  ASSERT_EQ(run("run " + file + " --quiet --seed 5 --out " + (dir_ / "b").string()).exit_code, 0);
  auto a = read_csv(dir_ / "a" / "linear-free" / "trajectory.csv");
  auto b = read_csv(dir_ / "b" / "linear-free" / "trajectory.csv");
  ASSERT_EQ(a.size(), b.size());
  const int solve = column(a.front(), "solve_ms");
  for (std::size_t k = 0; k < a.size(); ++k) {
    if (k > 0) a[k][static_cast<std::size_t>(solve)] = b[k][static_cast<std::size_t>(solve)] = "";
    EXPECT_EQ(a[k], b[k]) << "row " << k;
  }
}

// ---------------------------------------------------------------------------------------
// Hostile input (issue 2, item 8): each file exits 2 naming itself, writes nothing, and
// ends quickly. The binary runs under `timeout`, so a hang ends as exit 124 and fails.

class CliHostile : public Cli {
 protected:
  Outcome run_bounded(const std::string& args) {
    const fs::path out = dir_ / "stdout.txt", err = dir_ / "stderr.txt";
    const std::string command =
        "timeout -k 10 120 " + kBinary + " " + args + " </dev/null >" + out.string() + " 2>" + err.string();
    const int status = std::system(command.c_str());
    return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, read_text(out), read_text(err)};
  }

  /// `validate` and `run` both exit 2 on `file`, name it with `message` on stderr, write nothing.
  void expect_refused(const std::string& file, const std::string& message) {
    SCOPED_TRACE(file);
    const Outcome validated = run_bounded("validate " + file);
    EXPECT_EQ(validated.exit_code, 2) << validated.err;
    EXPECT_NE(validated.err.find("error: " + file), std::string::npos) << validated.err;
    EXPECT_NE(validated.err.find(message), std::string::npos) << validated.err;
    EXPECT_TRUE(validated.out.empty()) << validated.out;

    const fs::path runs = dir_ / "runs";
    const fs::path good = write("good.yaml", kLinearFreeShort);
    const Outcome ran = run_bounded("run " + good.string() + " " + file + " --out " + runs.string());
    EXPECT_EQ(ran.exit_code, 2) << ran.err;
    EXPECT_NE(ran.err.find(message), std::string::npos) << ran.err;
    EXPECT_FALSE(fs::exists(runs)) << "nothing may be written when any file is bad";
  }

  fs::path write_bytes(const std::string& name, const std::string& bytes) {
    const fs::path path = dir_ / name;
    std::ofstream(path, std::ios::binary) << bytes;
    return path;
  }
};

TEST_F(CliHostile, DeeplyNestedFlowAndBlockListsAreRefused) {
  expect_refused(write("flow.yaml", "name: " + std::string(100000, '[')).string(), "nested more than 64 levels");
  std::string dashes;
  for (int i = 0; i < 100000; ++i) dashes += "- ";
  expect_refused(write("block.yaml", dashes + "1\n").string(), "nested more than 64 levels");
}

TEST_F(CliHostile, AliasBombIsRefused) {
  std::string yaml = "name: t\na0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol, lol]\n";
  for (int i = 1; i < 12; ++i) {
    // Appends, not operator+ on temporaries: GCC 12 reports a -Wrestrict false positive
    // (GCC PR 105329) on "literal" + std::string at -O3.
    std::string prev = "*a";
    prev.append(std::to_string(i - 1));
    const std::string index = std::to_string(i);
    yaml.append("a").append(index).append(": &a").append(index).append(" [").append(prev);
    for (int k = 0; k < 9; ++k) yaml.append(", ").append(prev);
    yaml.append("]\n");
  }
  expect_refused(write("laughs.yaml", yaml).string(), ":3: YAML aliases ('*name') are not allowed");
}

TEST_F(CliHostile, BinaryJunkNulBytesAndUtf16AreRefused) {
  std::string junk;
  std::uint32_t state = 2024;
  for (int i = 0; i < 65536; ++i) {
    state = state * 1664525u + 1013904223u;
    junk += static_cast<char>(state >> 24);
  }
  expect_refused(write_bytes("junk.bin", junk).string(), "a scenario file must be");
  expect_refused(write_bytes("nul.yaml", std::string("name: t\nmodel: thrust\0attitude\n", 31)).string(),
                 ":2: NUL byte at offset 21");
  expect_refused(write_bytes("utf16.yaml", std::string("\xFF\xFEn\0a\0m\0e\0:\0 \0t\0", 16)).string(), "UTF-8");
}

TEST_F(CliHostile, HugeSparseFileAndEndlessDeviceAreRefusedUnread) {
  const fs::path huge = write("huge.yaml", "name: t\n");
  fs::resize_file(huge, std::uintmax_t{8} << 30);  // 8 GiB of hole
  expect_refused(huge.string(), "larger than 1 MiB");
  expect_refused("/dev/zero", "larger than 1 MiB");
}

TEST_F(CliHostile, FifoWithoutAWriterIsReadAsEmptyInsteadOfWaiting) {
  const fs::path fifo = dir_ / "fifo.yaml";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  expect_refused(fifo.string(), "the file is empty");
}

TEST_F(CliHostile, SyntaxErrorsYamlCppMightMisreadAreRefused) {
  expect_refused(write("comma.yaml", ",").string(), ":1: not valid YAML");
  expect_refused(write("unclosed.yaml", "name: t\nstart: {position: [0, 0, 0}\n").string(), "not valid YAML");
  expect_refused(write("colon.yaml", "[[:").string(), "not valid YAML");
}

TEST_F(CliHostile, HorizonOfTenToTheNineIsRefused) {
  const std::string yaml = std::string(kLinearFreeShort).replace(std::string(kLinearFreeShort).find("horizon: 8"), 10,
                                                                 "horizon: 1e9");
  expect_refused(write("horizon.yaml", yaml).string(),
                 ":10: controller.horizon: must be an integer in [1, 1000], got 1e9");
}

TEST_F(CliHostile, RunsTooLongOrTooLargeForMemoryAreRefused) {
  // 1e9 s of 1 ms steps: 1e12 steps, against SPEC 2's 1e6.
  std::string steps = kLinearFreeShort;
  steps.replace(steps.find("dt: 0.2"), 7, "dt: 0.001").replace(steps.find("duration: 2.0"), 13, "duration: 1e9");
  expect_refused(write("steps.yaml", steps).string(), "duration: duration / dt = 1000000000000 steps; at most 1000000");

  // Each in range, together 1e6 steps x 1001 predicted positions (24 GB of log).
  std::string logged = kLinearFreeShort;
  logged.replace(logged.find("dt: 0.2"), 7, "dt: 0.001")
      .replace(logged.find("duration: 2.0"), 13, "duration: 1000")
      .replace(logged.find("horizon: 8"), 10, "horizon: 1000");
  expect_refused(write("logged.yaml", logged).string(), "positions to log; at most 50000000");

  // N = 1000 stages x 1000 spheres: 1e6 obstacle constraints in every NMPC solve.
  std::string spheres = "obstacles:\n";
  for (int j = 0; j < 1000; ++j) spheres += "  - {center: [" + std::to_string(100 + j) + ", 100, 100], radius: 0.1}\n";
  const std::string constraints = std::string(R"(
name: many-spheres
model: thrust_attitude
dt: 0.05
duration: 1
start: {position: [0, 0, 1]}
target: {position: [5, 0, 1]}
controller: {type: nmpc, horizon: 1000}
)") + spheres;
  expect_refused(write("constraints.yaml", constraints).string(),
                 "obstacles: horizon x spheres = 1000 x 1000 = 1000000 obstacle constraints per solve");
}

}  // namespace

// ---------------------------------------------------------------------------------------
// Hard starts and atomic output (issue 9, items 3 and 6)

extern char** environ;

namespace {

/// Long enough (200000 NMPC steps) that it is still flying when the test signals it.
const char* kLongRun = R"(
name: long-run
model: thrust_attitude
dt: 0.05
duration: 10000
start: {position: [0, 0, 1]}
target: {position: [5, 0, 1]}
controller: {type: nmpc, horizon: 10}
)";

/// Names in `dir` that start with '.' (temporary or old run folders).
std::vector<std::string> hidden_entries(const fs::path& dir) {
  std::vector<std::string> names;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string name = entry.path().filename().string();
    if (name.starts_with(".")) names.push_back(name);
  }
  return names;
}

class CliAtomic : public Cli {
 protected:
  /// Starts the binary with `args`, stdout and stderr into files of dir_; returns its pid.
  pid_t spawn(const std::vector<std::string>& args) {
    std::vector<std::string> words = {kBinary};
    words.insert(words.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (std::string& word : words) argv.push_back(word.data());
    argv.push_back(nullptr);
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 1, (dir_ / "stdout.txt").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_addopen(&actions, 2, (dir_ / "stderr.txt").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    pid_t pid = -1;
    const int error = posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    EXPECT_EQ(error, 0);
    return pid;
  }

  /// Waits until stdout holds `text` (the run has started), up to 60 s.
  bool wait_for_output(const std::string& text) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (std::chrono::steady_clock::now() < deadline) {
      if (read_text(dir_ / "stdout.txt").find(text) != std::string::npos) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return false;
  }

  /// Exit code of `pid` (-1 if a signal killed it, -2 if it did not end within 60 s).
  static int wait_exit(pid_t pid) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    int status = 0;
    while (std::chrono::steady_clock::now() < deadline) {
      if (::waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ::kill(pid, SIGKILL);
    ::waitpid(pid, &status, 0);
    return -2;
  }

  /// Starts `run` on the files, signals it once `seen` is on stdout and 0.3 s more have
  /// passed (it is flying the long run by then), and returns its exit code.
  int interrupt_run(const std::vector<std::string>& files, const fs::path& out, int signal_number,
                    const std::string& seen) {
    std::vector<std::string> args = {"run"};
    args.insert(args.end(), files.begin(), files.end());
    args.insert(args.end(), {"--out", out.string(), "--no-report"});
    const pid_t pid = spawn(args);
    if (pid <= 0) return -3;
    EXPECT_TRUE(wait_for_output(seen)) << read_text(dir_ / "stderr.txt");
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    ::kill(pid, signal_number);
    return wait_exit(pid);
  }
};

TEST_F(CliAtomic, SigintDuringARunExits130AndLeavesNoRunFolderNorTemporary) {
  const fs::path scenario = write("long.yaml", kLongRun);
  const fs::path out = dir_ / "runs";
  const auto started = std::chrono::steady_clock::now();
  EXPECT_EQ(interrupt_run({scenario.string()}, out, SIGINT, "scenario"), 130) << read_text(dir_ / "stderr.txt");
  EXPECT_LT(std::chrono::steady_clock::now() - started, std::chrono::seconds(30)) << "it must stop between steps";
  EXPECT_NE(read_text(dir_ / "stderr.txt").find("interrupted (SIGINT): long-run was not written"), std::string::npos)
      << read_text(dir_ / "stderr.txt");
  EXPECT_FALSE(fs::exists(out / "long-run"));
  EXPECT_TRUE(hidden_entries(out).empty()) << hidden_entries(out).front();
}

TEST_F(CliAtomic, SigtermDuringTheSecondRunExits143AndKeepsTheFirstComplete) {
  const fs::path first = write("short.yaml", kLinearFreeShort);
  const fs::path second = write("long.yaml", kLongRun);
  const fs::path out = dir_ / "runs";
  // The first run's result row is printed once its folder is in place.
  EXPECT_EQ(interrupt_run({first.string(), second.string()}, out, SIGTERM, "linear-short"), 143)
      << read_text(dir_ / "stderr.txt");
  EXPECT_NE(read_text(dir_ / "stderr.txt").find("(1 of 2 run(s) written)"), std::string::npos)
      << read_text(dir_ / "stderr.txt");
  const nlohmann::json summary = nlohmann::json::parse(read_text(out / "linear-short" / "summary.json"));
  EXPECT_EQ(summary["steps"].get<int>(), 10);
  EXPECT_EQ(read_csv(out / "linear-short" / "trajectory.csv").size(), 11u);
  EXPECT_FALSE(fs::exists(out / "long-run"));
  EXPECT_TRUE(hidden_entries(out).empty()) << hidden_entries(out).front();
}

TEST_F(CliAtomic, ACompletedRunReplacesAnOldFolderOfItsName) {
  const fs::path scenario = write("short.yaml", kLinearFreeShort);
  const fs::path out = dir_ / "runs";
  ASSERT_EQ(run("run " + scenario.string() + " --quiet --no-report --out " + out.string()).exit_code, 0);
  std::ofstream(out / "linear-short" / "stale.txt") << "from an older run\n";
  std::ofstream(out / "linear-short" / "summary.json") << "{}\n";
  const Outcome again = run("run " + scenario.string() + " --quiet --no-report --out " + out.string());
  ASSERT_EQ(again.exit_code, 0) << again.err;
  EXPECT_FALSE(fs::exists(out / "linear-short" / "stale.txt")) << "the old folder is replaced, not merged";
  const nlohmann::json summary = nlohmann::json::parse(read_text(out / "linear-short" / "summary.json"));
  EXPECT_EQ(summary["steps"].get<int>(), 10);
  EXPECT_TRUE(hidden_entries(out).empty()) << hidden_entries(out).front();
}

// A run replaces only an earlier run's folder (one that holds summary.json) or an empty one:
// a folder of the user's or a file at DIR/<name> stops `run` before it flies anything, exit 3,
// and each such path is named.
TEST_F(CliAtomic, ARunReplacesNothingButAnEarlierRunAndChecksEveryDestinationBeforeFlying) {
  const fs::path first = write("short.yaml", kLinearFreeShort);
  std::string text = kLinearFreeShort;
  const fs::path second = write("second.yaml", text.replace(text.find("linear-short"), 12, "linear-second"));
  text = kLinearFreeShort;
  const fs::path third = write("third.yaml", text.replace(text.find("linear-short"), 12, "linear-third"));
  const fs::path out = dir_ / "runs";
  fs::create_directories(out / "linear-short" / "thesis");
  std::ofstream(out / "linear-short" / "thesis" / "ch1.tex") << "years of work\n";
  std::ofstream(out / "linear-third") << "a file of the user's\n";

  const Outcome refused = run("run " + first.string() + " " + second.string() + " " + third.string() +
                              " --no-report --out " + out.string());
  EXPECT_EQ(refused.exit_code, 3) << refused.err;
  EXPECT_NE(refused.err.find("will not replace " + (out / "linear-short").string() +
                             ": it is a folder without summary.json"),
            std::string::npos)
      << refused.err;
  EXPECT_NE(refused.err.find("will not replace " + (out / "linear-third").string() + ": it is a file"),
            std::string::npos)
      << refused.err;
  EXPECT_NE(refused.err.find("nothing was run"), std::string::npos) << refused.err;
  EXPECT_EQ(refused.out, "") << "no run was flown, so no result row";
  EXPECT_EQ(read_text(out / "linear-short" / "thesis" / "ch1.tex"), "years of work\n");
  EXPECT_EQ(read_text(out / "linear-third"), "a file of the user's\n");
  EXPECT_FALSE(fs::exists(out / "linear-second")) << "checked before the first flight";
  EXPECT_TRUE(hidden_entries(out).empty()) << hidden_entries(out).front();

  // An empty folder is replaced; so is an earlier run's, as ACompletedRunReplacesAnOldFolderOfItsName shows.
  fs::remove_all(out / "linear-short");
  fs::remove(out / "linear-third");
  fs::create_directories(out / "linear-short");
  const Outcome ran = run("run " + first.string() + " --quiet --no-report --out " + out.string());
  EXPECT_EQ(ran.exit_code, 0) << ran.err;
  EXPECT_TRUE(fs::is_regular_file(out / "linear-short" / "summary.json"));

  // A folder without summary.json is refused by write_run itself too (the library's check).
  fs::remove(out / "linear-short" / "summary.json");
  const Outcome again = run("run " + first.string() + " --quiet --no-report --out " + out.string());
  EXPECT_EQ(again.exit_code, 3) << again.err;
  EXPECT_TRUE(fs::is_regular_file(out / "linear-short" / "trajectory.csv")) << "left as it was";
}

// `report --index` to a folder, or into a folder that does not exist, fails before any
// report.html is (re)written.
TEST_F(Cli, ReportChecksTheIndexPathBeforeWritingAnyReport) {
  const fs::path scenario = write("short.yaml", kLinearFreeShort);
  const fs::path out = dir_ / "runs";
  ASSERT_EQ(run("run " + scenario.string() + " --quiet --no-report --out " + out.string()).exit_code, 0);
  fs::create_directories(dir_ / "a-folder");
  for (const fs::path& index : {dir_ / "a-folder", dir_ / "missing" / "index.html"}) {
    const Outcome bad = run("report " + (out / "linear-short").string() + " --index " + index.string());
    EXPECT_EQ(bad.exit_code, 3) << bad.err;
    EXPECT_NE(bad.err.find("error: --index: cannot write " + index.string()), std::string::npos) << bad.err;
    EXPECT_FALSE(fs::exists(out / "linear-short" / "report.html")) << index;
  }
  EXPECT_TRUE(fs::is_empty(dir_ / "a-folder"));
  EXPECT_FALSE(fs::exists(dir_ / "missing"));
}

TEST_F(Cli, SeedOutsideItsRangeAndAnEmptyOutputPathAreUsageErrors) {
  const fs::path scenario = write("short.yaml", kLinearFreeShort);
  const fs::path out = dir_ / "runs";
  for (const std::string seed : {"-1", "18446744073709551616", "99999999999999999999999", "12abc", "' 7'", "''"}) {
    const Outcome bad = run("run " + scenario.string() + " --quiet --no-report --seed " + seed + " --out " + out.string());
    EXPECT_EQ(bad.exit_code, 2) << seed << ": " << bad.err;
    EXPECT_NE(bad.err.find("error: --seed:"), std::string::npos) << seed << ": " << bad.err;
    EXPECT_FALSE(fs::exists(out)) << seed;
  }
  // The largest seed is accepted and recorded as given.
  const Outcome largest =
      run("run " + scenario.string() + " --quiet --no-report --seed 18446744073709551615 --out " + out.string());
  ASSERT_EQ(largest.exit_code, 0) << largest.err;
  const nlohmann::json flown = nlohmann::json::parse(read_text(out / "linear-short" / "scenario.json"));
  EXPECT_EQ(flown["simulation"]["seed"].get<std::uint64_t>(), 18446744073709551615ull);

  const Outcome empty_out = run("run " + scenario.string() + " --quiet --no-report --out ''");
  EXPECT_EQ(empty_out.exit_code, 2) << empty_out.err;
  EXPECT_NE(empty_out.err.find("--out: the output folder is an empty path"), std::string::npos) << empty_out.err;
}

// The process may write at most 8 KiB per file (RLIMIT_FSIZE; SIGXFSZ ignored, so a write
// fails with EFBIG): trajectory.csv cannot be written. Nothing new appears, the old run stays.
TEST_F(CliAtomic, AWriteThatFailsExitsThreeLeavesNoTemporaryAndKeepsTheOldRun) {
  std::string text = kLinearFreeShort;
  text.replace(text.find("duration: 2.0"), 13, "duration: 60");  // 300 steps, ~90 KB of trajectory
  const fs::path scenario = write("free.yaml", text);
  const fs::path out = dir_ / "runs";
  ASSERT_EQ(run("run " + scenario.string() + " --quiet --no-report --out " + out.string()).exit_code, 0);
  const std::string old_summary = read_text(out / "linear-short" / "summary.json");
  ASSERT_GT(fs::file_size(out / "linear-short" / "trajectory.csv"), 16384u);

  const fs::path err = dir_ / "limited-err.txt";
  const std::string command = "sh -c \"trap '' XFSZ; ulimit -f 16; exec " + kBinary + " run " + scenario.string() +
                              " --quiet --no-report --out " + out.string() + "\" 2>" + err.string();
  const int status = std::system(command.c_str());
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 3) << read_text(err);
  EXPECT_NE(read_text(err).find("cannot write"), std::string::npos) << read_text(err);
  EXPECT_NE(read_text(err).find("trajectory.csv: File too large"), std::string::npos) << "the reason, errno's";
  EXPECT_EQ(read_text(out / "linear-short" / "summary.json"), old_summary);
  EXPECT_TRUE(hidden_entries(out).empty()) << hidden_entries(out).front();

  // An output folder that cannot be made (a file is in the way) is exit 3, and writes nothing.
  std::ofstream(dir_ / "blocked") << "a file\n";
  const Outcome blocked = run("run " + scenario.string() + " --quiet --no-report --out " + (dir_ / "blocked").string());
  EXPECT_EQ(blocked.exit_code, 3) << blocked.err;
  EXPECT_EQ(read_text(dir_ / "blocked"), "a file\n");
  // Nor one below a file: said before the flight (no result row), with the reason.
  const Outcome below = run("run " + scenario.string() + " --no-report --out " + (dir_ / "blocked" / "runs").string());
  EXPECT_EQ(below.exit_code, 3) << below.err;
  EXPECT_NE(below.err.find("cannot create " + (dir_ / "blocked" / "runs").string() + ": Not a directory"),
            std::string::npos)
      << below.err;
  EXPECT_EQ(below.out, "");
}

// A target in the shell r_j + r_s of a sphere is a warning at validation and in summary.json;
// in the sphere (static, or moving and at t = 0) an error that writes nothing.
TEST_F(Cli, TargetInsideASafetyShellIsAWarningAndTheRunStillFlies) {
  // A sphere of radius 0.7 with r_s = 0.5 whose centre is 1 m from the target [0, 0, 0]:
  // outside the sphere, inside its shell (0.7 <= 1 < 1.2).
  const std::string yaml = std::string(kLinearFreeShort) +
                           "obstacles:\n  - {center: [0, 1.0, 0], radius: 0.7}\nsafety_margin: 0.5\n";
  const fs::path scenario = write("shell.yaml", yaml);
  const Outcome validated = run("validate " + scenario.string());
  EXPECT_EQ(validated.exit_code, 0) << validated.err;
  const std::string expected = "warning: " + scenario.string() +
                               ": target.position: inside the safety shell of obstacles[0] at t = 0 (1 m from its "
                               "centre; radius + safety_margin = 1.2 m)";
  EXPECT_NE(validated.err.find(expected), std::string::npos) << validated.err;
  // linear_mpc with obstacles: it ignores them, and says so.
  const std::string ignored = "warning: " + scenario.string() +
                              ": controller.type: linear_mpc plans as if there were no obstacles";
  EXPECT_NE(validated.err.find(ignored), std::string::npos) << validated.err;

  const fs::path out = dir_ / "runs";
  const Outcome ran = run("run " + scenario.string() + " --quiet --no-report --out " + out.string());
  EXPECT_EQ(ran.exit_code, 0) << ran.err;
  EXPECT_NE(ran.err.find(expected), std::string::npos) << ran.err;
  const nlohmann::json summary = nlohmann::json::parse(read_text(out / "linear-short" / "summary.json"));
  ASSERT_EQ(summary["warnings"].size(), 2u) << summary.dump();
  EXPECT_EQ(summary["warnings"][0].get<std::string>().rfind("controller.type: linear_mpc plans as if", 0), 0u);
  EXPECT_EQ(summary["warnings"][1].get<std::string>().rfind("target.position: inside the safety shell of obstacles[0]", 0),
            0u);
  EXPECT_EQ(summary["steps"].get<int>(), 10);

  // Outside the shell (1.2 m): no shell warning, only linear_mpc's.
  const fs::path clear = write("clear.yaml", std::string(kLinearFreeShort) +
                                                 "obstacles:\n  - {center: [0, 1.2, 0], radius: 0.7}\n");
  const Outcome clear_run = run("run " + clear.string() + " --quiet --no-report --out " + out.string());
  EXPECT_EQ(clear_run.exit_code, 0) << clear_run.err;
  EXPECT_EQ(clear_run.err.find("warning: " + clear.string() + ": target.position"), std::string::npos) << clear_run.err;
  const nlohmann::json clear_summary = nlohmann::json::parse(read_text(out / "linear-short" / "summary.json"));
  ASSERT_EQ(clear_summary["warnings"].size(), 1u) << clear_summary.dump();
  EXPECT_EQ(clear_summary["warnings"][0].get<std::string>().rfind("controller.type: linear_mpc", 0), 0u);
  // Without obstacles: an empty list.
  const fs::path clean_file = write("clean.yaml", kLinearFreeShort);
  const Outcome clean = run("run " + clean_file.string() + " --quiet --no-report --out " + out.string());
  EXPECT_EQ(clean.exit_code, 0) << clean.err;
  EXPECT_EQ(clean.err.find("warning:"), std::string::npos) << clean.err;
  const nlohmann::json clean_summary = nlohmann::json::parse(read_text(out / "linear-short" / "summary.json"));
  EXPECT_TRUE(clean_summary["warnings"].is_array() && clean_summary["warnings"].empty()) << clean_summary.dump();
}

// dt = 10 s for a 0.5 s attitude loop: a warning at validation (the Euler prediction is
// unstable), and after the flight another naming where the filter stopped being finite (its
// attitude runs away, unobserved by the fixes, until the NEES overflows at ~t = 410 s; the
// position, restarted from the fixes, stays finite), on stderr and in summary.json.
TEST_F(Cli, ADivergingRunIsAWarningAtLoadAndAfterTheFlight) {
  const fs::path scenario = write("coarse.yaml", R"(
name: coarse
model: thrust_attitude
dt: 10
duration: 800
start: {position: [0, -2, 1], velocity: [0.2, 0.2, 0.1], attitude: [1.0, 0.5]}
target: {position: [2, 10, 5], tolerance: 0.2}
controller: {type: nmpc, horizon: 14}
estimator: {type: ekf, process_noise: 0.1, gnss: {rate: 20.0, sigma: 0.1}}
)");
  const fs::path out = dir_ / "runs";
  const Outcome ran = run("run " + scenario.string() + " --quiet --no-report --out " + out.string());
  EXPECT_EQ(ran.exit_code, 0) << ran.err;
  EXPECT_NE(ran.err.find("warning: " + scenario.string() + ": dt: above 1 s, where the euler prediction"),
            std::string::npos)
      << ran.err;
  const std::string diverged = "estimator: the filter's NEES is not finite from t = ";
  EXPECT_NE(ran.err.find("warning: " + scenario.string() + ": " + diverged), std::string::npos) << ran.err;
  const nlohmann::json summary = nlohmann::json::parse(read_text(out / "coarse" / "summary.json"));
  ASSERT_EQ(summary["warnings"].size(), 2u) << summary.dump();
  EXPECT_EQ(summary["warnings"][1].get<std::string>().rfind(diverged, 0), 0u) << summary.dump();
}

TEST_F(Cli, StartOrTargetInsideAStaticOrMovingSphereIsAnErrorAndWritesNothing) {
  const fs::path out = dir_ / "runs";
  // The target [0, 0, 0] inside a static sphere; the start [6, 3, 5] inside a moving one at t = 0.
  const fs::path target = write("target.yaml", std::string(kLinearFreeShort) +
                                                   "obstacles:\n  - {center: [0, 0.5, 0], radius: 1}\n");
  const Outcome target_run = run("run " + target.string() + " --out " + out.string());
  EXPECT_EQ(target_run.exit_code, 2);
  EXPECT_NE(target_run.err.find("error: " + target.string() + ":7: target.position: inside obstacles[0] at t = 0"),
            std::string::npos)
      << target_run.err;
  const fs::path start = write("start.yaml", std::string(kLinearFreeShort) +
                                                 "obstacles:\n  - {center: [6, 3, 4], radius: 1.5, "
                                                 "velocity: [0, 0, -1]}\n");
  const Outcome start_run = run("run " + start.string() + " --out " + out.string());
  EXPECT_EQ(start_run.exit_code, 2);
  EXPECT_NE(start_run.err.find(":6: start.position: inside obstacles[0] at t = 0 (1 m from its centre"),
            std::string::npos)
      << start_run.err;
  EXPECT_FALSE(fs::exists(out));
}

}  // namespace
