// Replays the fuzz target's entry (scenario_fuzz.hpp) over corpus folders without libFuzzer:
//   sidestep_fuzz_replay DIR...
// Every file goes through fuzz_one(), which aborts on a broken promise (a crash, an exception
// other than ScenarioError, an invalid scenario accepted). The file's name states what the
// loader must do with it: "accept-*" must load, "reject-*" must be refused; a shipped
// scenario (a folder named "scenarios") must load; other names (inputs a fuzz run saved)
// need only not break a promise. Exit 0 when every file did what its name says.

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "scenario_fuzz.hpp"

namespace fs = std::filesystem;

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s CORPUS_DIR...\n", argv[0]);
    return 2;
  }
  int files = 0, accepted = 0, rejected = 0, wrong = 0;
  for (int i = 1; i < argc; ++i) {
    const fs::path dir(argv[i]);
    if (!fs::is_directory(dir)) {
      std::fprintf(stderr, "replay: %s is not a folder\n", argv[i]);
      return 2;
    }
    const bool shipped = dir.filename() == "scenarios";
    std::vector<fs::path> paths;
    for (const auto& entry : fs::directory_iterator(dir)) {
      if (entry.is_regular_file() && !entry.path().filename().string().starts_with(".")) paths.push_back(entry.path());
    }
    std::sort(paths.begin(), paths.end());
    for (const fs::path& path : paths) {
      std::ifstream file(path, std::ios::binary);
      std::stringstream bytes;
      bytes << file.rdbuf();
      const std::string name = path.filename().string();
      std::fprintf(stderr, "replay: %s\n", path.c_str());
      const sidestep::fuzz::Outcome outcome = sidestep::fuzz::fuzz_one(bytes.str());
      ++files;
      const bool was_accepted = outcome == sidestep::fuzz::Outcome::Accepted;
      (was_accepted ? accepted : rejected) += 1;
      const bool must_accept = shipped || name.starts_with("accept-");
      const bool must_reject = !shipped && name.starts_with("reject-");
      if ((must_accept && !was_accepted) || (must_reject && was_accepted)) {
        std::fprintf(stderr, "replay: FAIL %s was %s\n", path.c_str(), was_accepted ? "accepted" : "rejected");
        ++wrong;
      }
    }
  }
  std::printf("replayed %d files: %d accepted, %d rejected, %d not as named\n", files, accepted, rejected, wrong);
  if (files == 0) {
    std::fprintf(stderr, "replay: no files\n");
    return 1;
  }
  return wrong == 0 ? 0 : 1;
}
