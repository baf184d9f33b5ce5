// A small ordered JSON object writer for the run directory's meta.json files: keys come out in the
// order they were first set, pretty-printed with two-space indents. Writing only, no parsing.
#pragma once
#include <cstdint>
#include <string>
#include <type_traits>
#include <vector>

namespace strehl {

// JSON text for one number: the fewest digits that read back to the same value (at most 17, as
// %.17g); NaN and +-inf have no JSON spelling and become null.
std::string json_number(double value);
// A quoted JSON string with ", \ and control characters escaped (UTF-8 passes through).
std::string json_quote(const std::string& text);

class JsonObject {
 public:
  // Setting a key again replaces its value in place (the key keeps its position).
  JsonObject& set(const std::string& key, const std::string& value);
  JsonObject& set(const std::string& key, const char* value);  // else a literal would become a bool
  JsonObject& set(const std::string& key, const JsonObject& object);
  JsonObject& set_null(const std::string& key);
  template <class Number, std::enable_if_t<std::is_arithmetic_v<Number>, int> = 0>
  JsonObject& set(const std::string& key, Number value) {
    return put(key, render(value));
  }
  template <class Number, std::enable_if_t<std::is_arithmetic_v<Number>, int> = 0>
  JsonObject& set(const std::string& key, const std::vector<Number>& values) {
    std::string s = "[";
    for (size_t i = 0; i < values.size(); ++i) s += (i ? ", " : "") + render(values[i]);
    return put(key, s + "]");
  }

  bool empty() const { return entries_.empty(); }
  std::string str() const;                    // no trailing newline
  void save(const std::string& path) const;   // str() and a newline; throws strehl::Error on failure

 private:
  struct Entry {
    std::string key;
    std::string scalar;              // rendered JSON, when not an object
    std::vector<JsonObject> object;  // one element when the value is an object
  };
  template <class Number>
  static std::string render(Number value) {
    if constexpr (std::is_same_v<Number, bool>) return value ? "true" : "false";
    else if constexpr (std::is_floating_point_v<Number>) {
      if constexpr (std::is_same_v<Number, float>) return float_number(value);  // 0.1f is 0.1
      else return json_number(static_cast<double>(value));
    } else if constexpr (std::is_signed_v<Number>) return std::to_string(static_cast<long long>(value));
    else return std::to_string(static_cast<unsigned long long>(value));
  }
  static std::string float_number(float value);
  Entry& slot(const std::string& key);
  JsonObject& put(const std::string& key, std::string rendered);
  void write(std::string& out, int indent) const;

  std::vector<Entry> entries_;
};

}  // namespace strehl
