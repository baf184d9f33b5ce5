#include "engine/config/config_io.h"

#include <yaml-cpp/yaml.h>

#include <cctype>
#include <cmath>
#include <filesystem>
#include <functional>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>
#include <string>
#include <type_traits>
#include <vector>

#include "engine/core/error.h"

namespace strehl {
namespace {

// What a field accepts. One small value type so that every config struct states its rule inline.
struct Check {
  enum class Kind { any, positive, at_least, range, one_of } kind = Kind::any;
  double low = 0, high = 0;
  std::vector<std::string> choices;

  template <class T>
  void apply(const std::string& key, const T& value, const std::string& where) const {
    if constexpr (std::is_same_v<T, std::string>) {
      if (kind != Kind::one_of) return;
      for (auto& c : choices)
        if (c == value) return;
      std::string allowed;
      for (auto& c : choices) allowed += (allowed.empty() ? "" : ", ") + c;
      fail(where, ": ", key, " = '", value, "' is not allowed; choose one of: ", allowed);
    } else if constexpr (std::is_same_v<T, std::vector<double>>) {
      for (std::size_t i = 0; i < value.size(); ++i) apply(key + "." + std::to_string(i), value[i], where);
    } else if constexpr (std::is_arithmetic_v<T> && !std::is_same_v<T, bool>) {
      double v = static_cast<double>(value);
      if (!std::isfinite(v)) fail(where, ": ", key, " = ", value, " must be a finite number");
      if (kind == Kind::positive && !(v > 0)) fail(where, ": ", key, " = ", value, " must be > 0");
      if (kind == Kind::at_least && !(v >= low)) fail(where, ": ", key, " = ", value, " must be >= ", low);
      if (kind == Kind::range && !(v >= low && v <= high))
        fail(where, ": ", key, " = ", value, " must be in [", low, ", ", high, "]");
    }
  }
};

template <class T>
const char* type_name() {  // with its article: "is not an integer"
  if constexpr (std::is_same_v<T, std::vector<double>>) return "a list of numbers ([30, 30, 40] or 30,30,40)";
  else if constexpr (std::is_same_v<T, bool>) return "a boolean (true/false)";
  else if constexpr (std::is_unsigned_v<T>) return "a whole number of 0 or more";
  else if constexpr (std::is_integral_v<T>) return "an integer";
  else if constexpr (std::is_floating_point_v<T>) return "a number";
  else return "a string";
}

// Shared rule factories: the visit() functions call v.positive(), v.range(a, b), ...
struct CheckFactory {
  Check any() const { return {}; }
  Check positive() const { return make(Check::Kind::positive); }
  Check at_least(double low) const { return make(Check::Kind::at_least, low); }
  Check range(double low, double high) const { return make(Check::Kind::range, low, high); }
  Check one_of(std::vector<std::string> c) const {
    Check check = make(Check::Kind::one_of);
    check.choices = std::move(c);
    return check;
  }
  static Check make(Check::Kind kind, double low = 0, double high = 0) {
    Check check;
    check.kind = kind;
    check.low = low;
    check.high = high;
    return check;
  }
};

class YamlReader : public CheckFactory {
 public:
  YamlReader(YAML::Node node, std::string prefix, std::string where)
      : node_(std::move(node)), prefix_(std::move(prefix)), where_(std::move(where)) {
    if (node_ && !node_.IsMap() && !node_.IsNull())
      fail(where_, ": '", prefix_.empty() ? "<top level>" : prefix_.substr(0, prefix_.size() - 1),
           "' must be a mapping of key: value");
  }

  template <class T>
  void field(const char* key, T& value, const char* /*doc*/, const Check& check) {
    seen_.insert(key);
    if (!node_ || !node_.IsMap()) return;
    YAML::Node n = node_[key];
    if (!n) return;
    std::string full = prefix_ + key;
    if constexpr (std::is_same_v<T, std::vector<double>>) {
      value = number_list(n, full);
      check.apply(full, value, where_);
      return;
    }
    if (!n.IsScalar()) fail(where_, ": ", full, " must be one value, ", type_name<T>());
    try {
      if constexpr (std::is_integral_v<T> && !std::is_same_v<T, bool>) {
        // yaml-cpp accepts "1.5" for an int by truncation on some versions: be strict.
        long double d = n.as<long double>();
        if (d != std::floor(d) || d < std::numeric_limits<T>::min() || d > std::numeric_limits<T>::max())
          throw YAML::Exception(YAML::Mark(), "not an integer");
        value = static_cast<T>(d);
      } else {
        value = n.as<T>();
      }
    } catch (const YAML::Exception&) {
      fail(where_, ": ", full, " = '", n.Scalar(), "' is not ", type_name<T>());
    }
    check.apply(full, value, where_);
  }

  template <class S>
  void section(const char* key, S& sub) {
    seen_.insert(key);
    YAML::Node n = node_ && node_.IsMap() ? node_[key] : YAML::Node();
    YamlReader reader(n, prefix_ + key + ".", where_);
    sub.visit(reader);
    reader.finish();
  }

  template <class S>
  void list(const char* key, std::vector<S>& items, const char* /*doc*/) {
    seen_.insert(key);
    if (!node_ || !node_.IsMap() || !node_[key]) return;
    YAML::Node n = node_[key];
    std::string full = prefix_ + key;
    if (!n.IsSequence() || n.size() == 0) fail(where_, ": ", full, " must be a non-empty list");
    items.clear();
    for (std::size_t i = 0; i < n.size(); ++i) {
      S item;
      YamlReader reader(n[i], full + "." + std::to_string(i) + ".", where_);
      item.visit(reader);
      reader.finish();
      items.push_back(item);
    }
  }

  // A YAML list of numbers, or one scalar of comma-separated numbers (handy with --set key=30,30,40).
  std::vector<double> number_list(const YAML::Node& n, const std::string& full) const {
    std::vector<std::string> items;
    if (n.IsSequence()) {
      for (std::size_t i = 0; i < n.size(); ++i) {
        if (!n[i].IsScalar()) fail(where_, ": ", full, " must be ", type_name<std::vector<double>>());
        items.push_back(n[i].Scalar());
      }
    } else if (n.IsScalar()) {
      std::stringstream s(n.Scalar());
      for (std::string item; std::getline(s, item, ',');) items.push_back(item);
      if (!n.Scalar().empty() && n.Scalar().back() == ',') items.push_back("");
    } else {
      fail(where_, ": ", full, " must be ", type_name<std::vector<double>>());
    }
    std::vector<double> out;
    for (const std::string& item : items) {
      std::size_t used = 0;
      double v = 0;
      try {
        v = std::stod(item, &used);
      } catch (const std::exception&) {
        used = 0;
      }
      while (used < item.size() && std::isspace(static_cast<unsigned char>(item[used]))) ++used;
      if (used == 0 || used != item.size())
        fail(where_, ": ", full, " = '", n.IsScalar() ? n.Scalar() : item, "' is not ", type_name<std::vector<double>>());
      out.push_back(v);
    }
    return out;
  }

  void finish() const {
    if (!node_ || !node_.IsMap()) return;
    for (auto it = node_.begin(); it != node_.end(); ++it) {
      std::string key = it->first.as<std::string>();
      if (seen_.count(key)) continue;
      std::string allowed;
      for (auto& s : seen_) allowed += (allowed.empty() ? "" : ", ") + s;
      fail(where_, ": unknown key '", prefix_, key, "'; allowed here: ", allowed);
    }
  }

 private:
  YAML::Node node_;
  std::string prefix_, where_;
  std::set<std::string> seen_;
};

class YamlWriter : public CheckFactory {
 public:
  explicit YamlWriter(YAML::Emitter& out) : out_(out) {}
  static std::string number_text(double value) {
    std::ostringstream s;
    s.precision(12);
    s << value;
    std::string text = s.str();
    if (text.find_first_of(".en") == std::string::npos) text += ".0";  // keep it a float for readers
    return text;
  }
  template <class T>
  void field(const char* key, const T& value, const char* /*doc*/, const Check&) {
    out_ << YAML::Key << key << YAML::Value;
    if constexpr (std::is_same_v<T, std::vector<double>>) {
      out_ << YAML::Flow << YAML::BeginSeq;
      for (double item : value) out_ << number_text(item);
      out_ << YAML::EndSeq;
    } else if constexpr (std::is_floating_point_v<T>) {
      out_ << number_text(value);
    } else {
      out_ << value;
    }
  }
  template <class S>
  void section(const char* key, S& sub) {
    out_ << YAML::Key << key << YAML::Value << YAML::BeginMap;
    sub.visit(*this);
    out_ << YAML::EndMap;
  }
  template <class S>
  void list(const char* key, std::vector<S>& items, const char*) {
    out_ << YAML::Key << key << YAML::Value << YAML::BeginSeq;
    for (auto& item : items) {
      out_ << YAML::Flow << YAML::BeginMap;
      item.visit(*this);
      out_ << YAML::EndMap;
    }
    out_ << YAML::EndSeq;
  }

 private:
  YAML::Emitter& out_;
};

// Deep merge: maps merge key by key, anything else (scalars, lists) replaces.
void merge_yaml(YAML::Node into, const YAML::Node& from) {
  for (auto it = from.begin(); it != from.end(); ++it) {
    std::string key = it->first.as<std::string>();
    if (it->second.IsMap() && into[key] && into[key].IsMap())
      merge_yaml(into[key], it->second);
    else
      into[key] = YAML::Clone(it->second);
  }
}

YAML::Node load_yaml_file(const std::filesystem::path& path, int depth = 0) {
  if (depth > 8) fail(path.string(), ": 'base:' chain deeper than 8 files (a cycle?)");
  if (!std::filesystem::exists(path)) fail("config file '", path.string(), "' does not exist");
  YAML::Node node;
  try {
    node = YAML::LoadFile(path.string());
  } catch (const YAML::Exception& e) {
    fail("config file '", path.string(), "' is not valid YAML: ", e.what());
  }
  if (node.IsNull()) node = YAML::Node(YAML::NodeType::Map);
  if (!node.IsMap()) fail("config file '", path.string(), "' must hold a mapping of key: value at the top level");
  if (node["base"]) {
    auto base_path = path.parent_path() / node["base"].as<std::string>();
    YAML::Node base = load_yaml_file(base_path, depth + 1);
    node.remove("base");
    merge_yaml(base, node);
    return base;
  }
  return node;
}

void apply_override(YAML::Node& root, const std::string& assignment) {
  auto eq = assignment.find('=');
  if (eq == std::string::npos || eq == 0)
    fail("--set '", assignment, "': expected key.path=value, e.g. --set atmosphere.r0_m=0.16");
  std::string path = assignment.substr(0, eq), value = assignment.substr(eq + 1);
  std::vector<std::string> parts;
  std::stringstream s(path);
  for (std::string part; std::getline(s, part, '.');) parts.push_back(part);
  // Walk with explicit node copies: yaml-cpp nodes are handles, so assigning through them edits root.
  std::vector<YAML::Node> chain{root};
  auto is_index = [](const std::string& t) { return !t.empty() && t.find_first_not_of("0123456789") == std::string::npos; };
  for (std::size_t i = 0; i + 1 < parts.size(); ++i) {
    YAML::Node current = chain.back();
    YAML::Node next;
    if (current.IsSequence()) {
      if (!is_index(parts[i])) fail("--set ", path, ": '", parts[i], "' must be a list index");
      std::size_t index = std::stoul(parts[i]);
      if (index >= current.size()) fail("--set ", path, ": index ", index, " is past the end of the list");
      next = current[index];
    } else {
      if (!current[parts[i]]) current[parts[i]] = YAML::Node(YAML::NodeType::Map);
      next = current[parts[i]];
    }
    chain.push_back(next);
  }
  YAML::Node parent = chain.back();
  YAML::Node parsed = YAML::Load(value);
  if (parent.IsSequence()) {
    if (!is_index(parts.back())) fail("--set ", path, ": '", parts.back(), "' must be a list index");
    std::size_t index = std::stoul(parts.back());
    if (index >= parent.size()) fail("--set ", path, ": index ", index, " is past the end of the list");
    parent[index] = parsed;
  } else {
    parent[parts.back()] = parsed;
  }
}

// Lists (layers) get their defaults from the struct when a file does not name them; a --set into a
// list needs the list present in the node tree, so materialise the resolved defaults first.
YAML::Node defaults_node() {
  SystemConfig defaults;
  return YAML::Load(config_to_yaml(defaults));
}

}  // namespace

SystemConfig load_config(const std::string& path, const std::vector<std::string>& overrides) {
  YAML::Node root = path.empty() ? YAML::Node(YAML::NodeType::Map) : load_yaml_file(path);
  std::string where = path.empty() ? "built-in paper config" : path;
  if (!overrides.empty()) {
    // Overrides apply on top of the defaults so that e.g. atmosphere.layers.1.wind_speed_mps works.
    YAML::Node full = defaults_node();
    // Validate the file first, so its errors name the file rather than the merged tree.
    {
      SystemConfig probe;
      YamlReader reader(root, "", where);
      probe.visit(reader);
      reader.finish();
    }
    merge_yaml(full, root);
    for (auto& o : overrides) apply_override(full, o);
    root = full;
    where += " with --set overrides";
  }
  SystemConfig config;
  YamlReader reader(root, "", where);
  config.visit(reader);
  reader.finish();
  double total = 0;
  for (auto& l : config.atmosphere.layers) total += l.fraction;
  if (!(total > 0)) fail(where, ": atmosphere.layers fractions must sum to a positive number");
  const std::string change = config.sac.change.problem(int(config.atmosphere.layers.size()));
  if (!change.empty()) fail(where, ": ", change);
  return config;
}

std::string config_to_yaml(const SystemConfig& config) {
  YAML::Emitter out;
  out << YAML::BeginMap;
  YamlWriter writer(out);
  const_cast<SystemConfig&>(config).visit(writer);
  out << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

void save_config(const SystemConfig& config, const std::string& path) {
  std::ofstream f(path);
  if (!f) fail("cannot write '", path, "'");
  f << config_to_yaml(config);
}

}  // namespace strehl
