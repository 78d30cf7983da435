#pragma once
// Scenario files (SPEC 2): parse and validate, reporting every problem at once.

#include <stdexcept>
#include <string>
#include <vector>

#include "sidestep/io/scenario.hpp"

namespace sidestep {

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

}  // namespace sidestep
