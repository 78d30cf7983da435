// Scenario files (SPEC 2): read, guard against hostile text, parse with yaml-cpp, then walk
// the schema and collect every problem before throwing.
//
// Three stages, each stopping the next when it fails (limits: scenario_limits in the header):
//   1. text: size <= 1 MiB, UTF-8 without NUL or control bytes;
//   2. structure (yaml-cpp's event parser, no tree built): syntax, nesting depth <= 64,
//      at most 100000 values, no aliases, one document;
//   3. schema: a YAML::Node tree walked by Value/Map readers that know their key path; then
//      the combinations (linear_mpc needs double_integrator, ...) and the sizes of the run.
// Stage 2 keeps yaml-cpp's recursion shallow: yaml-cpp 0.7 does bound its own recursion
// (DepthGuard<2000>, reported only as "bad file"), but our handler stops it at depth 65 with
// a clear message, and rejecting aliases makes "billion laughs" files fail at the first '*'.

#include "sidestep/io/scenario_loader.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <yaml-cpp/eventhandler.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <initializer_list>
#include <limits>
#include <optional>
#include <span>
#include <sstream>
#include <string_view>
#include <type_traits>
#include <utility>

#include "sidestep/model/thrust_attitude.hpp"  // the attitude time constants (scenario_warnings)

namespace sidestep {

namespace {

// The limits are documented where users can see them: scenario_loader.hpp.
using namespace scenario_limits;

constexpr double kInf = std::numeric_limits<double>::infinity();

// ---------------------------------------------------------------------------------------
// Issue collection

std::size_t utf8_sequence_length(std::string_view text, std::size_t i);

/// `text` as printable UTF-8: control bytes and bytes that are not UTF-8 become "\xNN".
/// Messages quote the file's keys and values, which YAML escapes ("\e", "\ud800") can fill
/// with anything; what reaches a terminal or a Python str must not be.
std::string printable(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  for (std::size_t i = 0; i < text.size();) {
    const auto c = static_cast<unsigned char>(text[i]);
    const std::size_t length = utf8_sequence_length(text, i);
    if (length == 0 || (c < 0x20 && c != '\t') || c == 0x7F) {
      char hex[5];
      std::snprintf(hex, sizeof hex, "\\x%02X", c);
      out += hex;
      ++i;
      continue;
    }
    out.append(text.substr(i, length));
    i += length;
  }
  return out;
}

class IssueLog {
 public:
  explicit IssueLog(std::string file) : file_(std::move(file)) {}

  void add(int line, std::string key_path, std::string message) {
    if (issues_.size() >= kMaxIssues) {
      ++dropped_;
      return;
    }
    issues_.push_back({printable(file_), line, printable(key_path), printable(message)});
  }

  bool empty() const { return issues_.empty(); }

  void throw_if_any() {
    if (issues_.empty()) return;
    if (dropped_ > 0) {
      issues_.push_back({file_, 0, "",
                         std::to_string(dropped_) + " more problem(s) not shown; fix the ones above first"});
    }
    throw ScenarioError(std::move(issues_));
  }

 private:
  std::string file_;
  std::vector<ScenarioIssue> issues_;
  std::size_t dropped_ = 0;
};

// ---------------------------------------------------------------------------------------
// Small text helpers for messages

std::string quoted(std::string_view text) {
  constexpr std::size_t kMaxShown = 40;
  std::size_t shown = std::min(text.size(), kMaxShown);
  // Not in the middle of a UTF-8 character (IssueLog::add would show its bytes as \xNN).
  while (shown < text.size() && shown > 0 && (static_cast<unsigned char>(text[shown]) & 0xC0) == 0x80) --shown;
  std::string out = "'";
  for (std::size_t i = 0; i < shown; ++i) {
    const char c = text[i];
    out += (c == '\n' || c == '\r' || c == '\t') ? ' ' : c;
  }
  if (text.size() > shown) out += "...";
  return out + "'";
}

/// Shortest round-trip text; integral values below 1e15 in plain digits (1000000, not 1e+06).
std::string format_number(double value) {
  if (value == std::floor(value) && std::abs(value) < 1e15) return std::to_string(static_cast<long long>(value));
  char buffer[32];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);
  return std::string(buffer, result.ptr);
}

template <class Int>
std::string format_integer(Int value) {
  return std::to_string(value);
}

std::string join(std::span<const std::string_view> words) {
  std::string out;
  for (const auto& word : words) {
    if (!out.empty()) out += ", ";
    out += word;
  }
  return out;
}

// Levenshtein distance, for "did you mean" on unknown keys (keys are short).
std::size_t edit_distance(std::string_view a, std::string_view b) {
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    std::size_t diagonal = row[0];
    row[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t above = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diagonal = above;
    }
  }
  return row[b.size()];
}

/// Number text without a leading '+', which YAML allows and std::from_chars does not.
std::string_view without_plus(std::string_view text) {
  if (text.size() >= 2 && text[0] == '+' && text[1] != '-' && text[1] != '+') text.remove_prefix(1);
  return text;
}

/// What a node holds, for "expected X, got Y" messages.
std::string describe(const YAML::Node& node) {
  switch (node.Type()) {
    case YAML::NodeType::Null:
    case YAML::NodeType::Undefined: return "nothing (an empty value)";
    case YAML::NodeType::Sequence: return "a list of " + std::to_string(node.size());
    case YAML::NodeType::Map: return "a mapping";
    case YAML::NodeType::Scalar: return quoted(node.Scalar());
  }
  return "something else";
}

// ---------------------------------------------------------------------------------------
// Stage 1: the raw text

int line_at(const std::string& text, std::size_t offset) {
  return 1 + static_cast<int>(std::count(text.begin(), text.begin() + static_cast<long>(offset), '\n'));
}

/// Length of the valid UTF-8 sequence starting at text[i], 0 if invalid (overlong forms,
/// surrogates and code points above U+10FFFF are invalid).
std::size_t utf8_sequence_length(std::string_view text, std::size_t i) {
  const auto byte = [&](std::size_t k) { return static_cast<unsigned char>(text[k]); };
  const unsigned char lead = byte(i);
  if (lead < 0x80) return 1;
  std::size_t length = 0;
  unsigned low = 0x80, high = 0xBF;  // allowed range of the second byte
  if (lead >= 0xC2 && lead <= 0xDF) {
    length = 2;
  } else if (lead >= 0xE0 && lead <= 0xEF) {
    length = 3;
    if (lead == 0xE0) low = 0xA0;
    if (lead == 0xED) high = 0x9F;
  } else if (lead >= 0xF0 && lead <= 0xF4) {
    length = 4;
    if (lead == 0xF0) low = 0x90;
    if (lead == 0xF4) high = 0x8F;
  } else {
    return 0;
  }
  if (i + length > text.size()) return 0;
  if (byte(i + 1) < low || byte(i + 1) > high) return 0;
  for (std::size_t k = 2; k < length; ++k) {
    if (byte(i + k) < 0x80 || byte(i + k) > 0xBF) return 0;
  }
  return length;
}

/// Reports the first byte-level problem; a binary file gets one message, not thousands.
bool check_text(const std::string& text, IssueLog& log) {
  if (text.size() > kMaxFileBytes) {
    log.add(0, "", "the file is " + std::to_string(text.size()) + " bytes; scenario files are limited to 1 MiB (" +
                       std::to_string(kMaxFileBytes) + " bytes)");
    return false;
  }
  for (std::size_t i = 0; i < text.size();) {
    const auto c = static_cast<unsigned char>(text[i]);
    if (c == 0) {
      log.add(line_at(text, i), "", "NUL byte at offset " + std::to_string(i) +
                                        "; a scenario file must be UTF-8 text (is it binary or UTF-16?)");
      return false;
    }
    if ((c < 0x20 && c != '\t' && c != '\n' && c != '\r') || c == 0x7F) {
      log.add(line_at(text, i), "", "control byte 0x" + [&] {
        char hex[3];
        std::snprintf(hex, sizeof hex, "%02X", c);
        return std::string(hex);
      }() + " at offset " + std::to_string(i) + "; a scenario file must be printable UTF-8 text");
      return false;
    }
    const std::size_t length = utf8_sequence_length(text, i);
    if (length == 0) {
      log.add(line_at(text, i), "", "invalid UTF-8 at offset " + std::to_string(i) +
                                        "; a scenario file must be UTF-8 text");
      return false;
    }
    i += length;
  }
  return true;
}

// ---------------------------------------------------------------------------------------
// Stage 2: structure, from yaml-cpp's events (no tree is built)

struct StructureRejected {
  int line;
  std::string message;
};

class StructureGuard final : public YAML::EventHandler {
 public:
  void OnDocumentStart(const YAML::Mark& mark) override { document_start_ = mark; }
  void OnDocumentEnd() override {}
  void OnNull(const YAML::Mark& mark, YAML::anchor_t) override { count(mark); }
  void OnAlias(const YAML::Mark& mark, YAML::anchor_t) override {
    throw StructureRejected{line_of(mark),
                            "YAML aliases ('*name') are not allowed in scenario files; write the values out"};
  }
  void OnScalar(const YAML::Mark& mark, const std::string&, YAML::anchor_t, const std::string&) override {
    count(mark);
  }
  void OnSequenceStart(const YAML::Mark& mark, const std::string&, YAML::anchor_t,
                       YAML::EmitterStyle::value) override {
    open(mark);
  }
  void OnSequenceEnd() override { --depth_; }
  void OnMapStart(const YAML::Mark& mark, const std::string&, YAML::anchor_t, YAML::EmitterStyle::value) override {
    open(mark);
  }
  void OnMapEnd() override { --depth_; }

  static int line_of(const YAML::Mark& mark) { return mark.is_null() ? 0 : mark.line + 1; }

  /// Where the last document began (its first token: '---' or the first value).
  const YAML::Mark& document_start() const { return document_start_; }

 private:
  void count(const YAML::Mark& mark) {
    if (++nodes_ > kMaxValues) {
      throw StructureRejected{line_of(mark), "more than " + std::to_string(kMaxValues) +
                                                 " YAML values; this is not a plausible scenario file"};
    }
  }
  void open(const YAML::Mark& mark) {
    count(mark);
    if (++depth_ > kMaxNesting) {
      throw StructureRejected{line_of(mark), "lists/mappings nested more than " + std::to_string(kMaxNesting) +
                                                 " levels deep; a scenario needs at most 4"};
    }
  }

  int depth_ = 0;
  long nodes_ = 0;
  YAML::Mark document_start_ = YAML::Mark::null_mark();
};

bool check_structure(const std::string& text, IssueLog& log) {
  std::istringstream stream(text);
  StructureGuard guard;
  try {
    YAML::Parser parser(stream);
    parser.HandleNextDocument(guard);
    if (parser.HandleNextDocument(guard)) {
      // Either a real second document, or text yaml-cpp could not fit into the first one and
      // did not reject (it leaves a stray ',' or ')' unread and starts a "document" there).
      const YAML::Mark& mark = guard.document_start();
      const std::size_t offset =
          mark.is_null() ? text.size() : std::min(text.size(), static_cast<std::size_t>(std::max(0, mark.pos)));
      const std::string_view rest = std::string_view(text).substr(offset);
      if (rest.starts_with("---")) {
        log.add(StructureGuard::line_of(mark), "",
                "a second YAML document ('---'); a scenario file holds exactly one");
      } else {
        log.add(StructureGuard::line_of(mark), "",
                "not valid YAML: unexpected " + quoted(rest.substr(0, rest.find('\n'))) +
                    " after the end of the document's top-level value");
      }
      return false;
    }
  } catch (const StructureRejected& rejected) {
    log.add(rejected.line, "", rejected.message);
    return false;
  } catch (const YAML::Exception& error) {
    log.add(StructureGuard::line_of(error.mark), "", "not valid YAML: " + error.msg);
    return false;
  }
  return true;
}

// ---------------------------------------------------------------------------------------
// Stage 3: schema readers

/// Allowed interval for a number; open bounds for "> 0".
struct Range {
  double low = -kInf;
  double high = kInf;
  bool low_open = false;

  bool contains(double x) const { return (low_open ? x > low : x >= low) && x <= high; }
  std::string describe() const {
    if (high == kInf) return std::string(low_open ? "> " : ">= ") + format_number(low);
    return std::string(low_open ? "in (" : "in [") + format_number(low) + ", " + format_number(high) + "]";
  }
};

constexpr Range kAnyFinite{};
constexpr Range kPositive{0.0, kInf, true};
constexpr Range kNonNegative{0.0, kInf, false};
constexpr Range kCoordinate{-kMaxCoordinate, kMaxCoordinate};
constexpr Range kLength{0.0, kMaxCoordinate, true};             // > 0
constexpr Range kNonNegativeLength{0.0, kMaxCoordinate, false};
constexpr Range kVelocity{-kMaxSpeed, kMaxSpeed};
constexpr Range kSpeedScale{0.0, kMaxSpeed, true};               // > 0
constexpr Range kAcceleration{-kMaxAcceleration, kMaxAcceleration};
constexpr Range kAccelerationScale{0.0, kMaxAcceleration, false};  // >= 0
constexpr Range kAngle{-3.141592653589793, 3.141592653589793};   // rad, a half turn either way
constexpr Range kAngleScale{0.0, 3.141592653589793, true};       // rad, > 0

template <class E>
struct Choice {
  std::string_view word;
  E value;
};

enum class Need { Optional, Required };

class Map;

/// One YAML node at a known key path and line; parses it as the schema asks, logging why not.
class Value {
 public:
  /// `line` is where messages about the value point; `key_line` is the line of the key that
  /// holds it (where a mapping's missing keys are reported). Both are 1-based.
  Value(IssueLog& log, YAML::Node node, std::string path, int line, int key_line)
      : log_(&log), node_(std::move(node)), path_(std::move(path)), line_(line), key_line_(key_line) {}

  const std::string& path() const { return path_; }
  int line() const { return line_; }

  void error(std::string message) const { log_->add(line_, path_, std::move(message)); }

  std::optional<double> number(Range range = kAnyFinite) const {
    const auto text = number_text("a number");
    if (!text) return std::nullopt;
    const auto value = parse_double(*text);
    if (!value) return std::nullopt;
    if (!range.contains(*value)) {
      error("must be " + range.describe() + ", got " + *text);
      return std::nullopt;
    }
    return value;
  }

  /// An integer in [low, high]. Digit strings go through std::from_chars (no overflow);
  /// "1e9" or "500.0" are read as doubles and must be integral. Out of range is reported as such.
  template <class Int>
  std::optional<Int> integer(Int low, Int high) const {
    const auto text = number_text("an integer");
    if (!text) return std::nullopt;
    const std::string range_text = "must be an integer in [" + format_integer(low) + ", " + format_integer(high) +
                                   "], got " + *text;
    std::string_view digits = without_plus(*text);
    const bool all_digits = !digits.empty() &&
                            std::all_of(digits.begin() + (digits.front() == '-' ? 1 : 0), digits.end(),
                                        [](char c) { return c >= '0' && c <= '9'; }) &&
                            digits != "-";
    if (all_digits) {
      if constexpr (std::is_unsigned_v<Int>) {
        if (digits.front() == '-') {
          const bool zero = digits.find_first_not_of("-0") == std::string_view::npos;
          if (!zero) {
            error(range_text);
            return std::nullopt;
          }
          digits = "0";
        }
      }
      Int value{};
      const auto result = std::from_chars(digits.data(), digits.data() + digits.size(), value);
      if (result.ec != std::errc{} || value < low || value > high) {
        error(range_text);
        return std::nullopt;
      }
      return value;
    }
    const auto value = parse_double(*text);
    if (!value) return std::nullopt;
    if (*value != std::floor(*value)) {
      error("must be an integer, got " + *text);
      return std::nullopt;
    }
    // 2^digits is exact in a double and bounds every value of Int from above.
    const double type_limit = std::ldexp(1.0, std::numeric_limits<Int>::digits);
    if (*value < static_cast<double>(low) || *value > static_cast<double>(high) || *value >= type_limit) {
      error(range_text);
      return std::nullopt;
    }
    return static_cast<Int>(*value);
  }

  template <int N>
  std::optional<Eigen::Matrix<double, N, 1>> vector(Range range = kAnyFinite) const {
    const std::string expected = "a list of " + std::to_string(N) + " numbers";
    if (!node_.IsSequence()) {
      error("expected " + expected + ", got " + describe(node_));
      return std::nullopt;
    }
    if (node_.size() != static_cast<std::size_t>(N)) {
      error("expected " + expected + ", got " + std::to_string(node_.size()) + " values");
      return std::nullopt;
    }
    Eigen::Matrix<double, N, 1> out;
    bool ok = true;
    for (int i = 0; i < N; ++i) {
      const auto component = element(static_cast<std::size_t>(i)).number(range);
      if (component) {
        out[i] = *component;
      } else {
        ok = false;
      }
    }
    if (!ok) return std::nullopt;
    return out;
  }

  std::optional<std::string> text() const {
    if (!node_.IsScalar()) {
      error("expected text, got " + describe(node_));
      return std::nullopt;
    }
    return node_.Scalar();
  }

  template <class E>
  std::optional<E> choice(std::span<const Choice<E>> choices) const {
    std::vector<std::string_view> words;
    for (const auto& choice : choices) words.push_back(choice.word);
    if (node_.IsScalar()) {
      for (const auto& choice : choices) {
        if (node_.Scalar() == choice.word) return choice.value;
      }
    }
    error("expected one of " + join(words) + "; got " + describe(node_));
    return std::nullopt;
  }

  std::optional<std::vector<Value>> list() const {
    if (!node_.IsSequence()) {
      error("expected a list, got " + describe(node_));
      return std::nullopt;
    }
    std::vector<Value> items;
    for (std::size_t i = 0; i < node_.size(); ++i) items.push_back(element(i));
    return items;
  }

  /// A mapping whose keys must be among `allowed` (checked on construction).
  std::optional<Map> map(std::initializer_list<std::string_view> allowed) const;

 private:
  Value element(std::size_t index) const {
    const YAML::Node child = node_[index];
    const YAML::Mark mark = child.Mark();
    const int line = (child.IsNull() || mark.is_null()) ? line_ : mark.line + 1;
    return Value(*log_, child, path_ + "[" + std::to_string(index) + "]", line, line);
  }

  /// The text of a plain (unquoted) scalar; a quoted "0.05" is a string, not a number.
  std::optional<std::string> number_text(const std::string& expected) const {
    const std::string& tag = node_.Tag();
    if (!node_.IsScalar()) {
      error("expected " + expected + ", got " + describe(node_));
      return std::nullopt;
    }
    if (tag == "!") {
      error("expected " + expected + ", got the quoted text " + describe(node_));
      return std::nullopt;
    }
    if (tag != "?" && tag != "tag:yaml.org,2002:int" && tag != "tag:yaml.org,2002:float") {
      error("expected " + expected + ", got " + describe(node_) + " tagged " + tag);
      return std::nullopt;
    }
    return node_.Scalar();
  }

  /// A finite double from YAML number text; .nan/.inf and overflow are reported as non-finite.
  std::optional<double> parse_double(const std::string& text) const {
    std::string lowered(text);
    std::transform(lowered.begin(), lowered.end(), lowered.begin(),
                   [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    if (lowered == ".nan" || lowered == ".inf" || lowered == "+.inf" || lowered == "-.inf") {
      error("must be a finite number, got " + text);
      return std::nullopt;
    }
    const std::string_view digits = without_plus(text);
    double value = 0.0;
    const auto result = std::from_chars(digits.data(), digits.data() + digits.size(), value);
    if (result.ec == std::errc::result_out_of_range) {
      // from_chars does not say which way; strtod does (its locale only matters for ',').
      const double rough = std::strtod(std::string(digits).c_str(), nullptr);
      error(std::abs(rough) > 1.0 ? "must be a finite number, got " + text + " (overflows a double)"
                                  : "is too close to zero for a double: " + text);
      return std::nullopt;
    }
    if (result.ec != std::errc{} || result.ptr != digits.data() + digits.size() || digits.empty()) {
      error("expected a number, got " + quoted(text));
      return std::nullopt;
    }
    if (!std::isfinite(value)) {  // "inf", "nan" spelled without YAML's dot
      error("must be a finite number, got " + text);
      return std::nullopt;
    }
    return value;
  }

  IssueLog* log_;
  YAML::Node node_;
  std::string path_;
  int line_;      // the value's line; the key's line when the value is empty
  int key_line_;  // the line of the key holding the value
};

/// A YAML mapping with a fixed set of allowed keys. Construction reports unknown, duplicate and
/// non-text keys; lookups mark nothing and can be made in any order.
class Map {
 public:
  Map(IssueLog& log, const YAML::Node& node, std::string path, int line,
      std::initializer_list<std::string_view> allowed)
      : log_(&log), path_(std::move(path)), line_(line) {
    for (const auto& pair : node) {
      const YAML::Node& key = pair.first;
      const int key_line = key.Mark().is_null() ? line_ : key.Mark().line + 1;
      if (!key.IsScalar()) {
        log_->add(key_line, path_, "a key must be a plain name, got " + describe(key));
        continue;
      }
      const std::string& name = key.Scalar();
      if (std::find(allowed.begin(), allowed.end(), name) == allowed.end()) {
        // A hostile key can be long: yaml-cpp limits simple keys to 1024 characters, but not
        // explicit ones ('? key'). Show its start, cut at a UTF-8 character boundary.
        constexpr std::size_t kMaxKeyShown = 64;
        std::size_t cut = std::min(name.size(), kMaxKeyShown);
        while (cut < name.size() && cut > 0 && (static_cast<unsigned char>(name[cut]) & 0xC0) == 0x80) --cut;
        const std::string shown = cut == name.size() ? name : name.substr(0, cut) + "...";
        log_->add(key_line, child_path(shown), unknown_key_message(name, allowed));
        continue;
      }
      if (const Entry* first = find(name)) {
        log_->add(key_line, child_path(name),
                  "duplicate key (first given on line " + std::to_string(first->key_line) + ")");
        continue;
      }
      entries_.push_back({name, pair.second, key_line});
    }
  }

  const std::string& path() const { return path_; }
  int line() const { return line_; }
  bool has(std::string_view key) const { return find(key) != nullptr; }

  /// The value at `key`; nullopt when absent (logged as missing when required).
  std::optional<Value> get(std::string_view key, Need need = Need::Optional) const {
    const Entry* entry = find(key);
    if (entry == nullptr) {
      if (need == Need::Required) log_->add(line_, child_path(key), "required key is missing");
      return std::nullopt;
    }
    const YAML::Mark mark = entry->value.Mark();
    const int line = (entry->value.IsNull() || mark.is_null()) ? entry->key_line : mark.line + 1;
    return Value(*log_, entry->value, child_path(key), line, entry->key_line);
  }

  /// Line of `key` itself (its parent's line when absent).
  int line_of(std::string_view key) const {
    const Entry* entry = find(key);
    return entry ? entry->key_line : line_;
  }

  void error(std::string_view key, std::string message) const {
    log_->add(line_of(key), child_path(key), std::move(message));
  }

  // Read `key` into `out` when present and valid; otherwise leave `out` (its default) alone.
  // Each returns whether `out` was set.
  bool number(std::string_view key, double& out, Range range = kAnyFinite, Need need = Need::Optional) const {
    return assign(out, key, need, [&](const Value& v) { return v.number(range); });
  }
  template <class Int>
  bool integer(std::string_view key, Int& out, Int low, Int high, Need need = Need::Optional) const {
    return assign(out, key, need, [&](const Value& v) { return v.integer<Int>(low, high); });
  }
  template <int N>
  bool vector(std::string_view key, Eigen::Matrix<double, N, 1>& out, Range range, Need need = Need::Optional) const {
    return assign(out, key, need, [&](const Value& v) { return v.template vector<N>(range); });
  }
  bool text(std::string_view key, std::string& out, Need need = Need::Optional) const {
    return assign(out, key, need, [](const Value& v) { return v.text(); });
  }
  template <class E, std::size_t N>
  bool choice(std::string_view key, E& out, const Choice<E> (&choices)[N], Need need = Need::Optional) const {
    return assign(out, key, need, [&](const Value& v) { return v.choice(std::span<const Choice<E>>(choices)); });
  }
  std::optional<Map> map(std::string_view key, std::initializer_list<std::string_view> allowed,
                         Need need = Need::Optional) const {
    const auto value = get(key, need);
    if (!value) return std::nullopt;
    return value->map(allowed);
  }
  std::optional<std::vector<Value>> list(std::string_view key) const {
    const auto value = get(key);
    if (!value) return std::nullopt;
    return value->list();
  }

 private:
  struct Entry {
    std::string key;
    YAML::Node value;
    int key_line;
  };

  template <class T, class Parse>
  bool assign(T& out, std::string_view key, Need need, Parse parse) const {
    const auto value = get(key, need);
    if (!value) return false;
    auto parsed = parse(*value);
    if (!parsed) return false;
    out = std::move(*parsed);
    return true;
  }

  const Entry* find(std::string_view key) const {
    for (const auto& entry : entries_) {
      if (entry.key == key) return &entry;
    }
    return nullptr;
  }

  std::string child_path(std::string_view key) const {
    return path_.empty() ? std::string(key) : path_ + "." + std::string(key);
  }

  static std::string unknown_key_message(const std::string& name, std::initializer_list<std::string_view> allowed) {
    std::string message = "unknown key (allowed here: " + join(std::span(allowed.begin(), allowed.size())) + ")";
    for (const auto& candidate : allowed) {
      if (edit_distance(name, candidate) <= 2) return message + "; did you mean '" + std::string(candidate) + "'?";
    }
    return message;
  }

  IssueLog* log_;
  std::string path_;
  int line_;  // line of the key that holds this mapping (0 for the top level)
  std::vector<Entry> entries_;
};

std::optional<Map> Value::map(std::initializer_list<std::string_view> allowed) const {
  if (!node_.IsMap()) {
    std::vector<std::string_view> words(allowed);
    error("expected a mapping with keys " + join(words) + "; got " + describe(node_));
    return std::nullopt;
  }
  return Map(*log_, node_, path_, key_line_, allowed);
}

// ---------------------------------------------------------------------------------------
// The schema (SPEC 2)

constexpr Choice<ModelKind> kModels[] = {{"thrust_attitude", ModelKind::ThrustAttitude},
                                         {"double_integrator", ModelKind::DoubleIntegrator}};
constexpr Choice<ControllerKind> kControllers[] = {{"nmpc", ControllerKind::Nmpc},
                                                   {"linear_mpc", ControllerKind::LinearMpc}};
constexpr Choice<EstimatorKind> kEstimators[] = {{"ekf", EstimatorKind::Ekf}, {"none", EstimatorKind::None}};
constexpr Choice<GuidanceKind> kGuidance[] = {{"route", GuidanceKind::Route}, {"none", GuidanceKind::None}};
constexpr Choice<SolverMethod> kSolverMethods[] = {{"newton", SolverMethod::Newton},
                                                   {"panoc", SolverMethod::Panoc}};
constexpr Choice<Integrator> kThrustAttitudeIntegrators[] = {{"euler", Integrator::Euler},
                                                             {"rk4", Integrator::Rk4}};
constexpr Choice<Integrator> kDoubleIntegratorIntegrators[] = {{"euler", Integrator::Euler},
                                                               {"exact", Integrator::Exact}};
constexpr Choice<Integrator> kAnyIntegrator[] = {
    {"euler", Integrator::Euler}, {"rk4", Integrator::Rk4}, {"exact", Integrator::Exact}};

bool is_valid_name(std::string_view name) {
  return !name.empty() && std::all_of(name.begin(), name.end(), [](char c) {
    return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-';
  });
}

void read_name(const Map& top, Scenario& s) {
  const auto value = top.get("name", Need::Required);
  if (!value) return;
  const auto name = value->text();
  if (!name) return;
  if (!is_valid_name(*name)) {
    value->error("must match [A-Za-z0-9_-]+ (it names the output folder), got " + quoted(*name));
    return;
  }
  if (name->size() > kMaxNameLength) {
    value->error("is " + std::to_string(name->size()) + " characters long; at most " +
                 std::to_string(kMaxNameLength) + " (it names the output folder)");
    return;
  }
  s.name = *name;
}

/// Returns whether dt and duration are valid (so that s.steps() is K).
bool read_timing(const Map& top, Scenario& s) {
  const bool dt_ok = top.number("dt", s.dt, Range{0.0, kMaxDt, true}, Need::Required);
  const bool duration_ok = top.number("duration", s.duration, kPositive, Need::Required);
  if (!dt_ok || !duration_ok) return false;
  // K = duration / dt rounded to the nearest integer (SPEC 5), computed here in double so
  // that 1e300 / 1e-300 is compared, not cast.
  const double steps = std::floor(s.duration / s.dt + 0.5);
  if (steps > static_cast<double>(kMaxSteps)) {
    top.error("duration", "duration / dt = " + format_number(s.duration / s.dt) + " steps; at most " +
                              std::to_string(kMaxSteps) + " are allowed");
    return false;
  }
  if (steps < 1.0) {
    top.error("duration", "shorter than one controller step (dt = " + format_number(s.dt) + " s)");
    return false;
  }
  return true;
}

/// Returns start.position when it was read (for the obstacle check).
std::optional<Value> read_start(const Map& top, std::optional<ModelKind> model, Scenario& s) {
  const auto start = top.map("start", {"position", "velocity", "attitude"}, Need::Required);
  if (!start) return std::nullopt;
  const bool position_ok = start->vector("position", s.start_position, kCoordinate, Need::Required);
  start->vector("velocity", s.start_velocity, kVelocity);
  if (model == ModelKind::DoubleIntegrator && start->has("attitude")) {
    start->error("attitude", "double_integrator has no attitude; remove start.attitude");
  } else {
    start->vector("attitude", s.start_attitude, kAngle);
  }
  return position_ok ? start->get("position") : std::nullopt;
}

/// Returns target.position when it was read (for the obstacle check).
std::optional<Value> read_target(const Map& top, Scenario& s) {
  const auto target = top.map("target", {"position", "tolerance"}, Need::Required);
  if (!target) return std::nullopt;
  const bool position_ok = target->vector("position", s.target_position, kCoordinate, Need::Required);
  target->number("tolerance", s.target_tolerance, kLength);
  return position_ok ? target->get("position") : std::nullopt;
}

/// Returns, for each sphere kept in s.obstacles, its index in the file (invalid ones are left
/// out). `count` is the number of entries in the file, or nullopt when that is too many.
std::vector<std::size_t> read_obstacles(const Map& top, Scenario& s, std::optional<std::size_t>& count) {
  std::vector<std::size_t> file_index;
  count = 0;
  const auto items = top.list("obstacles");
  if (!items) return file_index;
  count = items->size();
  if (items->size() > static_cast<std::size_t>(kMaxObstacles)) {
    top.error("obstacles", std::to_string(items->size()) + " spheres; at most " + std::to_string(kMaxObstacles) +
                               " are allowed");
    count = std::nullopt;
    return file_index;
  }
  for (std::size_t i = 0; i < items->size(); ++i) {
    const auto fields = (*items)[i].map({"center", "radius", "velocity"});
    if (!fields) continue;
    Sphere sphere;
    bool ok = fields->vector("center", sphere.center, kCoordinate, Need::Required);
    ok &= fields->number("radius", sphere.radius, kLength, Need::Required);
    fields->vector("velocity", sphere.velocity, kVelocity);
    if (ok) {
      s.obstacles.push_back(sphere);
      file_index.push_back(i);
    }
  }
  return file_index;
}

void read_input_bounds(const Map& controller, std::optional<ModelKind> model, ControllerConfig& config) {
  const auto bounds = controller.map("input_bounds", {"min", "max"});
  if (!bounds) {
    if (model == ModelKind::DoubleIntegrator && !controller.has("input_bounds")) {
      controller.error("input_bounds", "required for double_integrator (the defaults are thrust/attitude bounds)");
    }
    return;
  }
  Eigen::Vector3d low, high;
  const bool low_ok = bounds->vector("min", low, kAcceleration, Need::Required);
  const bool high_ok = bounds->vector("max", high, kAcceleration, Need::Required);
  if (!low_ok || !high_ok) return;
  bool ordered = true;
  for (int i = 0; i < 3; ++i) {
    if (low[i] > high[i]) {
      bounds->error("min", "min[" + std::to_string(i) + "] = " + format_number(low[i]) + " is above max[" +
                               std::to_string(i) + "] = " + format_number(high[i]));
      ordered = false;
    }
  }
  if (!ordered) return;
  config.input_min = low;
  config.input_max = high;
}

/// What read_controller leaves for the size checks: the horizon and type when they are valid.
struct ControllerRead {
  std::optional<int> horizon;
  std::optional<ControllerKind> type;
};

ControllerRead read_controller(const Map& top, std::optional<ModelKind> model, Scenario& s) {
  const auto controller =
      top.map("controller", {"type", "horizon", "integrator", "weights", "input_bounds", "solver"}, Need::Required);
  if (!controller) return {};
  ControllerRead read;
  ControllerConfig& config = s.controller;
  if (controller->choice("type", config.type, kControllers, Need::Required)) {
    read.type = config.type;
    if (config.type == ControllerKind::LinearMpc && model == ModelKind::ThrustAttitude) {
      controller->error("type", "linear_mpc needs model double_integrator (thrust_attitude is nonlinear; use nmpc)");
    }
  }
  if (controller->integer("horizon", config.horizon, 1, kMaxHorizon) || !controller->has("horizon")) {
    read.horizon = config.horizon;
  }

  if (model == ModelKind::ThrustAttitude) {
    controller->choice("integrator", config.integrator, kThrustAttitudeIntegrators);
  } else if (model == ModelKind::DoubleIntegrator) {
    controller->choice("integrator", config.integrator, kDoubleIntegratorIntegrators);
  } else {
    controller->choice("integrator", config.integrator, kAnyIntegrator);
  }

  if (const auto weights = controller->map(
          "weights", {"position", "velocity", "input", "terminal_position", "terminal_velocity"})) {
    weights->number("position", config.weights.position, kNonNegative);
    weights->number("velocity", config.weights.velocity, kNonNegative);
    weights->number("input", config.weights.input, kNonNegative);
    weights->number("terminal_position", config.weights.terminal_position, kNonNegative);
    weights->number("terminal_velocity", config.weights.terminal_velocity, kNonNegative);
  }

  read_input_bounds(*controller, model, config);

  if (const auto solver =
          controller->map("solver", {"tolerance", "max_iterations", "time_limit", "method"})) {
    solver->choice("method", config.solver.method, kSolverMethods);
    solver->number("tolerance", config.solver.tolerance, kPositive);
    solver->integer("max_iterations", config.solver.max_iterations, 1, kMaxSolverIterations);
    solver->number("time_limit", config.solver.time_limit, kPositive);
  }
  return read;
}

/// [start, end) with start < end, both finite (s).
std::optional<std::pair<double, double>> read_interval(const Value& start_value, const Value& end_value) {
  const auto start = start_value.number();
  const auto end = end_value.number();
  if (!start || !end) return std::nullopt;
  if (!(*start < *end)) {
    end_value.error("interval end " + format_number(*end) + " must be after its start " + format_number(*start));
    return std::nullopt;
  }
  return std::pair{*start, *end};
}

void read_gnss(const Map& estimator, GnssConfig& gnss) {
  const auto fields = estimator.map("gnss", {"rate", "sigma", "outages", "glitches"});
  if (!fields) return;
  fields->number("rate", gnss.rate, Range{0.0, kMaxGnssRate, true});
  fields->number("sigma", gnss.sigma, kLength);
  const auto too_many = [&](std::string_view key, std::size_t count) {
    if (count <= static_cast<std::size_t>(kMaxGnssIntervals)) return false;
    fields->error(key, std::to_string(count) + " intervals; at most " + std::to_string(kMaxGnssIntervals) +
                           " are allowed");
    return true;
  };
  if (const auto outages = fields->list("outages"); outages && !too_many("outages", outages->size())) {
    for (const Value& outage : *outages) {
      const auto interval = outage.list();
      if (!interval) continue;
      if (interval->size() != 2) {
        outage.error("expected [start, end] (s), got a list of " + std::to_string(interval->size()));
        continue;
      }
      if (const auto times = read_interval((*interval)[0], (*interval)[1])) gnss.outages.push_back(*times);
    }
  }
  if (const auto glitches = fields->list("glitches"); glitches && !too_many("glitches", glitches->size())) {
    for (const Value& item : *glitches) {
      const auto glitch_fields = item.map({"start", "end", "offset"});
      if (!glitch_fields) continue;
      const auto start = glitch_fields->get("start", Need::Required);
      const auto end = glitch_fields->get("end", Need::Required);
      GnssGlitch glitch;
      const bool offset_ok = glitch_fields->vector("offset", glitch.offset, kCoordinate, Need::Required);
      if (!start || !end) continue;
      const auto times = read_interval(*start, *end);
      if (!times || !offset_ok) continue;
      glitch.start = times->first;
      glitch.end = times->second;
      gnss.glitches.push_back(glitch);
    }
  }
}

void read_estimator(const Map& top, Scenario& s) {
  const auto estimator = top.map("estimator", {"type", "process_noise", "initial_std", "gnss"});
  if (!estimator) return;
  EstimatorConfig& config = s.estimator;
  // Required in the block: without it the filter would be off (the default) and the block's
  // other settings unused, without a word.
  estimator->choice("type", config.type, kEstimators, Need::Required);
  estimator->number("process_noise", config.process_noise, kAccelerationScale);
  if (const auto initial_std = estimator->map("initial_std", {"position", "velocity", "attitude"})) {
    initial_std->number("position", config.initial_std_position, kLength);
    initial_std->number("velocity", config.initial_std_velocity, kSpeedScale);
    initial_std->number("attitude", config.initial_std_attitude, kAngleScale);
  }
  read_gnss(*estimator, config.gnss);
}

void read_disturbance(const Map& top, Scenario& s) {
  const auto disturbance = top.map("disturbance", {"process_noise", "wind"});
  if (!disturbance) return;
  disturbance->number("process_noise", s.disturbance.process_noise, kAccelerationScale);
  disturbance->vector("wind", s.disturbance.wind, kAcceleration);
}

void read_sensing(const Map& top, Scenario& s) {
  const auto sensing = top.map("sensing", {"range", "sigma"});
  if (!sensing) return;
  SensingConfig config;
  sensing->number("range", config.range, kLength);
  sensing->number("sigma", config.sigma, kNonNegativeLength);
  s.sensing = config;
}

void read_guidance(const Map& top, Scenario& s) {
  const auto guidance =
      top.map("guidance", {"type", "speed", "deceleration", "max_search_work", "no_path_retry"});
  if (!guidance) return;
  guidance->choice("type", s.guidance.type, kGuidance);
  guidance->number("speed", s.guidance.speed, Range{0.0, kMaxGuidanceSpeed, true});
  guidance->number("deceleration", s.guidance.deceleration, Range{0.0, kMaxGuidanceDeceleration});
  guidance->integer("max_search_work", s.guidance.max_search_work, kMinRouteSearchWork, kMaxRouteSearchWork);
  guidance->integer("no_path_retry", s.guidance.no_path_retry, 0, kMaxNoPathRetryPlans);
}

void read_simulation(const Map& top, Scenario& s) {
  const auto simulation = top.map("simulation", {"substeps", "seed"});
  if (!simulation) return;
  simulation->integer("substeps", s.simulation.substeps, 1, kMaxSubsteps);
  simulation->integer<std::uint64_t>("seed", s.simulation.seed, 0, std::numeric_limits<std::uint64_t>::max());
}

/// Start and target must lie outside every sphere at t = 0 (||p - c0|| >= r).
void check_clear_of_obstacles(const Value& position, const Eigen::Vector3d& p, const Scenario& s,
                              const std::vector<std::size_t>& file_index) {
  for (std::size_t j = 0; j < s.obstacles.size(); ++j) {
    const Sphere& sphere = s.obstacles[j];
    const double distance = (p - sphere.center).norm();
    if (distance < sphere.radius) {
      position.error("inside obstacles[" + std::to_string(file_index[j]) + "] at t = 0 (" + format_number(distance) +
                     " m from its centre, radius " + format_number(sphere.radius) + " m)");
    }
  }
}

/// Sizes that are each in range but together too much for one run (scenario_limits).
void check_run_size(const Map& top, const Scenario& s, bool timing_ok, std::optional<std::size_t> obstacle_count,
                    const ControllerRead& controller) {
  if (!obstacle_count || !controller.horizon) return;
  const double spheres = static_cast<double>(*obstacle_count);
  const double horizon = *controller.horizon;
  const double constraints = horizon * spheres;
  if (controller.type == ControllerKind::Nmpc && constraints > static_cast<double>(kMaxObstacleConstraints)) {
    top.error("obstacles", "horizon x spheres = " + format_number(horizon) + " x " + format_number(spheres) + " = " +
                               format_number(constraints) + " obstacle constraints per solve; at most " +
                               std::to_string(kMaxObstacleConstraints) + " are allowed");
  }
  if (!timing_ok) return;
  const double steps = std::floor(s.duration / s.dt + 0.5);
  const double logged = steps * (spheres + horizon + 1.0);
  if (logged > kMaxLoggedPositions) {
    top.error("duration", "steps x (spheres + horizon + 1) = " + format_number(steps) + " x " +
                              format_number(spheres + horizon + 1.0) + " = " + format_number(logged) +
                              " positions to log; at most " + format_number(kMaxLoggedPositions) +
                              " (shorten the run or the horizon, or use fewer spheres)");
  }
}

Scenario read_scenario(const YAML::Node& root, IssueLog& log) {
  Scenario s;
  if (!root.IsMap()) {
    log.add(root.IsNull() ? 0 : root.Mark().line + 1, "",
            root.IsNull() ? "the file is empty; a scenario is a mapping (name, model, dt, ...)"
                          : "the top level must be a mapping (name, model, dt, ...), got " + describe(root));
    return s;
  }
  const Map top(log, root, "", 0,
                {"name", "description", "model", "dt", "duration", "start", "target", "obstacles", "safety_margin",
                 "controller", "estimator", "disturbance", "sensing", "guidance", "simulation"});
  read_name(top, s);
  top.text("description", s.description);
  std::optional<ModelKind> model;
  if (ModelKind kind{}; top.choice("model", kind, kModels, Need::Required)) {
    model = kind;
    s.model = kind;
  }
  const bool timing_ok = read_timing(top, s);
  const auto start_position = read_start(top, model, s);
  const auto target_position = read_target(top, s);
  std::optional<std::size_t> obstacle_count;
  const auto obstacle_index = read_obstacles(top, s, obstacle_count);
  if (start_position) check_clear_of_obstacles(*start_position, s.start_position, s, obstacle_index);
  if (target_position) check_clear_of_obstacles(*target_position, s.target_position, s, obstacle_index);
  top.number("safety_margin", s.safety_margin, kNonNegativeLength);
  const ControllerRead controller = read_controller(top, model, s);
  read_estimator(top, s);
  read_disturbance(top, s);
  read_sensing(top, s);
  read_guidance(top, s);
  read_simulation(top, s);
  check_run_size(top, s, timing_ok, obstacle_count, controller);
  return s;
}

}  // namespace

// ---------------------------------------------------------------------------------------
// Public API

std::string ScenarioIssue::to_string() const {
  std::string out = file;
  if (line > 0) out += ":" + std::to_string(line);
  out += ": ";
  if (!key_path.empty()) out += key_path + ": ";
  return out + message;
}

namespace {
std::string join_issues(const std::vector<ScenarioIssue>& issues) {
  std::string out;
  for (const auto& issue : issues) {
    if (!out.empty()) out += '\n';
    out += issue.to_string();
  }
  return out;
}
}  // namespace

ScenarioError::ScenarioError(std::vector<ScenarioIssue> issues)
    : std::runtime_error(join_issues(issues)), issues_(std::move(issues)) {}

Scenario parse_scenario(const std::string& yaml_text, const std::string& file) {
  IssueLog log(file);
  if (!check_text(yaml_text, log) || !check_structure(yaml_text, log)) log.throw_if_any();
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& error) {  // stage 2 parsed the same text; kept as a safety net
    log.add(error.mark.is_null() ? 0 : error.mark.line + 1, "", "not valid YAML: " + error.msg);
    log.throw_if_any();
  }
  Scenario scenario = read_scenario(root, log);
  log.throw_if_any();
  return scenario;
}

std::vector<ScenarioIssue> scenario_warnings(const Scenario& scenario) {
  std::vector<ScenarioIssue> warnings;
  const std::string file = scenario.source_file.empty() ? "<string>" : scenario.source_file;
  if (scenario.model == ModelKind::ThrustAttitude) {
    // The roll and pitch loops are first order, x' = (u - x) / tau: an explicit step of dt is
    // stable for dt <= 2 tau (Euler) or 2.785 tau (RK4, the real root of its stability
    // polynomial). Beyond it the controller's predictions and the filter's grow without
    // bound (the truth, integrated in substeps, does not).
    const ThrustAttitudeParams model{};
    const double tau = std::min(model.tau_roll, model.tau_pitch);
    const bool rk4 = scenario.controller.integrator == Integrator::Rk4;
    const double limit = (rk4 ? 2.785293 : 2.0) * tau;
    if (scenario.dt > limit) {
      warnings.push_back({file, 0, "dt",
                          "above " + format_number(limit) + " s, where the " + (rk4 ? "rk4" : "euler") +
                              " prediction of roll and pitch (time constant " + format_number(tau) +
                              " s) is unstable: the controller's plans and the filter diverge"});
    }
  }
  {
    // With Euler an input reaches the position only some stages later: p_{k+1} = p_k + dt v_k,
    // and (thrust_attitude) roll and pitch act through the attitude state first. A horizon
    // shorter than that, with no velocity weight, gives a cost no roll/pitch (or, for the
    // double integrator, no) input can change: the controller cannot steer.
    const bool attitude = scenario.model == ModelKind::ThrustAttitude;
    const CostWeights& w = scenario.controller.weights;
    const bool velocity_weighted = w.velocity > 0.0 || w.terminal_velocity > 0.0;
    const int needed = attitude ? (velocity_weighted ? 2 : 3) : (velocity_weighted ? 1 : 2);
    if (scenario.controller.integrator == Integrator::Euler && scenario.controller.horizon < needed) {
      warnings.push_back(
          {file, 0, "controller.horizon",
           std::to_string(scenario.controller.horizon) + " with euler: no " + (attitude ? "roll or pitch " : "") +
               "input reaches a weighted state within the horizon (p_{k+1} = p_k + dt v_k" +
               (attitude ? ", and the angles act through the attitude state" : "") +
               "), so the controller cannot steer; N >= " + std::to_string(needed) + " with these weights"});
    }
  }
  if (scenario.model == ModelKind::ThrustAttitude) {
    const double g = ThrustAttitudeParams{}.gravity;
    const Eigen::Vector3d& lo = scenario.controller.input_min;
    const Eigen::Vector3d& hi = scenario.controller.input_max;
    if (hi(0) < g || lo(0) > g) {
      warnings.push_back({file, 0, hi(0) < g ? "controller.input_bounds.max" : "controller.input_bounds.min",
                          "the thrust range [" + format_number(lo(0)) + ", " + format_number(hi(0)) +
                              "] m/s^2 excludes hover (g = " + format_number(g) + " m/s^2): the drone cannot hold "
                              "its altitude"});
    }
  }
  // A point outside every sphere (the loader's error otherwise) but inside a shell at t = 0.
  const auto in_shell = [&](const Eigen::Vector3d& point, const char* key_path, const char* consequence) {
    for (std::size_t j = 0; j < scenario.obstacles.size(); ++j) {
      const Sphere& sphere = scenario.obstacles[j];
      const double distance = (point - sphere.center).norm();
      const double shell = sphere.radius + scenario.safety_margin;
      if (distance >= sphere.radius && distance < shell) {
        warnings.push_back({file, 0, key_path,
                            "inside the safety shell of obstacles[" + std::to_string(j) + "] at t = 0 (" +
                                format_number(distance) + " m from its centre; radius + safety_margin = " +
                                format_number(shell) + " m): " + consequence});
      }
    }
  };
  in_shell(scenario.start_position, "start.position", "the first plans cannot keep out of the shell");
  if (scenario.controller.type == ControllerKind::LinearMpc && !scenario.obstacles.empty()) {
    warnings.push_back({file, 0, "controller.type",
                        "linear_mpc plans as if there were no obstacles (SPEC: it is the controller for the "
                        "obstacle-free case); the " + std::to_string(scenario.obstacles.size()) +
                            " sphere(s) are only logged and scored: use nmpc to keep out of them"});
  }
  in_shell(scenario.target_position, "target.position",
           "the controller keeps out of the shell, so it may stop short of the target");
  return warnings;
}

Scenario load_scenario(const std::string& path) {
  IssueLog log(path);
  const auto fail = [&](const std::string& message) {
    log.add(0, "", message);
    log.throw_if_any();
  };
  // O_NONBLOCK: opening a FIFO that no one writes to must not wait forever. Reads block again
  // below; a FIFO without a writer then reads as empty.
  const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) fail(std::string("cannot open the file: ") + std::strerror(errno));
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } const closer{fd};
  struct stat info {};
  if (::fstat(fd, &info) != 0) fail(std::string("cannot read the file: ") + std::strerror(errno));
  if (S_ISDIR(info.st_mode)) fail(std::string("cannot read the file: ") + std::strerror(EISDIR));
  const std::string too_large =
      "the file is larger than 1 MiB (" + std::to_string(kMaxFileBytes) + " bytes), the limit for scenario files";
  if (S_ISREG(info.st_mode) && static_cast<std::uintmax_t>(info.st_size) > kMaxFileBytes) fail(too_large);
  const int flags = ::fcntl(fd, F_GETFL);
  if (flags < 0 || ::fcntl(fd, F_SETFL, flags & ~O_NONBLOCK) != 0) {
    fail(std::string("cannot read the file: ") + std::strerror(errno));
  }
  // Read at most one buffer past the limit, so a growing file, a pipe or /dev/zero is refused
  // after 1 MiB.
  std::string text;
  char buffer[65536];
  while (text.size() <= kMaxFileBytes) {
    const ::ssize_t got = ::read(fd, buffer, sizeof buffer);
    if (got < 0 && errno == EINTR) continue;
    if (got < 0) fail(std::string("cannot read the file: ") + std::strerror(errno));
    if (got == 0) break;
    text.append(buffer, static_cast<std::size_t>(got));
  }
  if (text.size() > kMaxFileBytes) fail(too_large);
  Scenario scenario = parse_scenario(text, path);
  scenario.source_file = path;
  return scenario;
}

}  // namespace sidestep
