// A CSV file written row by row and flushed after each row, so an interrupted run keeps every
// finished row.
#pragma once
#include <fstream>
#include <string>
#include <vector>

namespace strehl {

class CsvWriter {
 public:
  CsvWriter(const std::string& path, const std::vector<std::string>& columns);
  // One value per column, already formatted (see csv_value).
  void row(const std::vector<std::string>& values);
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  std::size_t columns_;
  std::ofstream out_;
};

std::string csv_value(double value);  // %.8g
std::string csv_value(long long value);
inline std::string csv_value(int value) { return csv_value(static_cast<long long>(value)); }
inline std::string csv_value(unsigned value) { return csv_value(static_cast<long long>(value)); }
inline std::string csv_value(const std::string& value) { return value; }

}  // namespace strehl
