// JsonObject rendering: numbers in their shortest round-trip form (via printf, so the process keeps
// the default "C" numeric locale), strings escaped per RFC 8259, two-space indents per level.
#include "engine/core/json_writer.h"

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "engine/core/error.h"

namespace strehl {
namespace {

template <class Real>
std::string shortest(Real value, int min_digits, int max_digits) {
  if (!std::isfinite(value)) return "null";
  char buf[40];
  for (int digits = min_digits; digits <= max_digits; ++digits) {
    std::snprintf(buf, sizeof(buf), "%.*g", digits, static_cast<double>(value));
    if (static_cast<Real>(std::strtod(buf, nullptr)) == value) break;
  }
  return buf;
}

}  // namespace

std::string json_number(double value) { return shortest(value, 15, 17); }
std::string JsonObject::float_number(float value) { return shortest(value, 6, 9); }

std::string json_quote(const std::string& text) {
  std::string s = "\"";
  for (char c : text) {
    switch (c) {
      case '"': s += "\\\""; break;
      case '\\': s += "\\\\"; break;
      case '\b': s += "\\b"; break;
      case '\f': s += "\\f"; break;
      case '\n': s += "\\n"; break;
      case '\r': s += "\\r"; break;
      case '\t': s += "\\t"; break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          char esc[8];
          std::snprintf(esc, sizeof(esc), "\\u%04x", static_cast<unsigned>(c));
          s += esc;
        } else {
          s += c;
        }
    }
  }
  return s + "\"";
}

JsonObject::Entry& JsonObject::slot(const std::string& key) {
  for (Entry& e : entries_)
    if (e.key == key) return e;
  entries_.push_back(Entry{key, "", {}});
  return entries_.back();
}

JsonObject& JsonObject::put(const std::string& key, std::string rendered) {
  Entry& e = slot(key);
  e.scalar = std::move(rendered);
  e.object.clear();
  return *this;
}

JsonObject& JsonObject::set(const std::string& key, const std::string& value) {
  return put(key, json_quote(value));
}
JsonObject& JsonObject::set(const std::string& key, const char* value) { return put(key, json_quote(value)); }
JsonObject& JsonObject::set_null(const std::string& key) { return put(key, "null"); }

JsonObject& JsonObject::set(const std::string& key, const JsonObject& object) {
  JsonObject copy = object;  // copy first: `object` may be this very object
  Entry& e = slot(key);
  e.scalar.clear();
  e.object.assign(1, std::move(copy));
  return *this;
}

void JsonObject::write(std::string& out, int indent) const {
  if (entries_.empty()) {
    out += "{}";
    return;
  }
  const std::string pad(static_cast<size_t>(indent + 2), ' ');
  out += "{\n";
  for (size_t i = 0; i < entries_.size(); ++i) {
    const Entry& e = entries_[i];
    out += pad + json_quote(e.key) + ": ";
    if (e.object.empty()) out += e.scalar;
    else e.object.front().write(out, indent + 2);
    out += i + 1 < entries_.size() ? ",\n" : "\n";
  }
  out += std::string(static_cast<size_t>(indent), ' ') + "}";
}

std::string JsonObject::str() const {
  std::string out;
  write(out, 0);
  return out;
}

void JsonObject::save(const std::string& path) const {
  const std::string text = str() + "\n";
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) fail("JSON ", path, ": cannot open for writing (", std::strerror(errno), ")");
  const bool written = std::fwrite(text.data(), 1, text.size(), f) == text.size();
  if (std::fclose(f) != 0 || !written) fail("JSON ", path, ": write failed (", std::strerror(errno), ")");
}

}  // namespace strehl
