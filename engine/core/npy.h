// NumPy .npy files (format 1.0, C order, little-endian): the run directory's array format, so that
// every array the engine writes opens with np.load. Host-side only: callers download first.
#pragma once
#include <cstdint>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

namespace strehl {

// An array read back from disk. Every supported dtype is converted to float; `dtype` keeps the
// descriptor found in the file ("<f4", "<f8", "<f2", "<i4", "<i8", "|u1").
struct NpyArray {
  std::vector<int64_t> shape;  // empty for a 0-d array (one element)
  std::vector<float> data;     // C order
  std::vector<double> data_f64;  // the exact values of a '<f8' file (empty for other dtypes)
  std::string dtype;
};

// Writes shape.product() values from `data` (C order). An empty shape writes a 0-d array.
void write_npy(const std::string& path, const float* data, const std::vector<int64_t>& shape);
void write_npy(const std::string& path, const double* data, const std::vector<int64_t>& shape);
void write_npy(const std::string& path, const int32_t* data, const std::vector<int64_t>& shape);
void write_npy(const std::string& path, const uint8_t* data, const std::vector<int64_t>& shape);

// Writes float data as '<f2' (half the bytes for large image stacks); values are rounded to the
// nearest float16, ties to even, overflow to +-inf.
void write_npy_float16(const std::string& path, const float* data, const std::vector<int64_t>& shape);

// Reads '<f4', '<f8', '<f2', '<i4', '<i8' and '|u1' arrays in C order. Throws strehl::Error naming
// the file and the problem: missing file, not an .npy, Fortran order, unsupported dtype, truncated data.
NpyArray read_npy(const std::string& path);

// A FILE* closed when it goes out of scope.
struct FileCloser {
  void operator()(std::FILE* f) const { std::fclose(f); }
};
using File = std::unique_ptr<std::FILE, FileCloser>;

// A float32 array too large to hold in host memory at once (a replay ring of gigabytes), written or
// read in pieces. The writer puts the header first; close() checks that exactly the announced count
// arrived (a short file is an error, not a silent truncation). The reader takes '<f4' in C order only.
class NpyFloatWriter {
 public:
  NpyFloatWriter(const std::string& path, const std::vector<int64_t>& shape);
  void append(const float* data, int64_t count);
  void close();

 private:
  std::string path_;
  File file_;  // an unclosed writer (an error on the way) leaves a short file
  int64_t expected_ = 0, written_ = 0;
};

class NpyFloatReader {
 public:
  explicit NpyFloatReader(const std::string& path);
  const std::vector<int64_t>& shape() const { return shape_; }
  void read(float* data, int64_t count);  // the next `count` values

 private:
  std::string path_;
  File file_;
  std::vector<int64_t> shape_;
  int64_t count_ = 0, read_ = 0;
};

// IEEE binary16 conversions (round to nearest even; NaN stays NaN, keeping the sign).
uint16_t float_to_half(float value);
float half_to_float(uint16_t bits);

}  // namespace strehl
