#pragma once
// The scenario loader and validator under fuzzing (issue 9, item 4): one input, any bytes.
//
// fuzz_one() parses the bytes as a scenario file and checks what the loader promises:
//   - it returns a Scenario or throws ScenarioError, nothing else (any other exception, a
//     crash, a hang or a sanitizer report is a finding);
//   - every issue names the file, has a message, and is printable UTF-8 (messages reach
//     terminals and Python str);
//   - a Scenario it returns holds every invariant scenario.hpp documents (ranges, finite
//     values, the limits of scenario_limits), and what reads a Scenario accepts it: its
//     warnings, its scenario.json, its controller; a small one is flown a few steps.
// A broken promise aborts (libFuzzer then saves the input as crash-<sha1>).

#include <cstddef>
#include <cstdint>
#include <string_view>

namespace sidestep::fuzz {

enum class Outcome { Accepted, Rejected };

Outcome fuzz_one(std::string_view bytes);

}  // namespace sidestep::fuzz
