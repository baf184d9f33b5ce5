#include "engine/core/csv_writer.h"

#include <cstdio>

#include "engine/core/error.h"

namespace strehl {
namespace {

// RFC 4180: a field holding a comma, a quote or a line break is quoted, its quotes doubled (kernel
// names such as "f<float, int>" are such fields).
std::string csv_field(const std::string& value) {
  if (value.find_first_of(",\"\r\n") == std::string::npos) return value;
  std::string quoted = "\"";
  for (char c : value) quoted += c == '"' ? std::string("\"\"") : std::string(1, c);
  return quoted + "\"";
}

}  // namespace

CsvWriter::CsvWriter(const std::string& path, const std::vector<std::string>& columns)
    : path_(path), columns_(columns.size()), out_(path) {
  if (!out_) fail("cannot write '", path, "'");
  row(columns);
}

void CsvWriter::row(const std::vector<std::string>& values) {
  STREHL_REQUIRE(values.size() == columns_, path_, ": a row of ", values.size(), " values for ", columns_, " columns");
  for (std::size_t i = 0; i < values.size(); ++i) out_ << (i ? "," : "") << csv_field(values[i]);
  out_ << "\n";
  out_.flush();
  if (!out_) fail("write to '", path_, "' failed (disk full?)");
}

std::string csv_value(double value) {
  char text[32];
  std::snprintf(text, sizeof text, "%.8g", value);
  return text;
}

std::string csv_value(long long value) { return std::to_string(value); }

}  // namespace strehl
