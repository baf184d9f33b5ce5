// .npy writer and reader: the 1.0 header (magic, version, uint16 length, a Python dict literal padded
// with spaces to a multiple of 64 bytes as numpy does) followed by the raw little-endian data.
#include "engine/core/npy.h"

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>

#include "engine/core/error.h"

namespace strehl {
namespace {

static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__,
              "npy I/O writes the host's bytes as '<' (little-endian) data");

constexpr char kMagic[] = "\x93NUMPY";
constexpr size_t kMagicSize = 6;

int64_t element_count(const std::string& path, const std::vector<int64_t>& shape) {
  int64_t n = 1;
  for (int64_t d : shape) {
    STREHL_REQUIRE(d >= 0, "write_npy: ", path, ": negative dimension ", d, " in the shape");
    n *= d;
  }
  return n;
}

std::string shape_tuple(const std::vector<int64_t>& shape) {
  // Python tuple syntax: () for 0-d, (n,) for 1-d, (a, b) otherwise.
  std::string s = "(";
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  if (shape.size() == 1) s += ",";
  return s + ")";
}

// The 1.0 preamble and header of an array of `descr` and `shape`, padded as numpy pads.
std::string npy_header(const std::string& path, const char* descr, const std::vector<int64_t>& shape) {
  std::string header = std::string("{'descr': '") + descr + "', 'fortran_order': False, 'shape': " +
                       shape_tuple(shape) + ", }";
  // numpy pads so that magic + version + length + header is a multiple of 64 (aligned data).
  const size_t unpadded = kMagicSize + 2 + 2 + header.size() + 1;
  header.append((64 - unpadded % 64) % 64, ' ');
  header += '\n';
  STREHL_REQUIRE(header.size() <= 65535, "write_npy: ", path, ": header of ", header.size(),
                 " bytes does not fit format 1.0");
  const char prelude[4] = {1, 0, static_cast<char>(header.size() & 0xff), static_cast<char>(header.size() >> 8)};
  return std::string(kMagic, kMagicSize) + std::string(prelude, 4) + header;
}

void write_raw(const std::string& path, const char* descr, const void* data, size_t item_size,
               const std::vector<int64_t>& shape) {
  const int64_t count = element_count(path, shape);
  const std::string header = npy_header(path, descr, shape);
  File f(std::fopen(path.c_str(), "wb"));
  if (!f) fail("write_npy: ", path, ": cannot open for writing (", std::strerror(errno), ")");
  const size_t data_bytes = static_cast<size_t>(count) * item_size;
  bool ok = std::fwrite(header.data(), 1, header.size(), f.get()) == header.size() &&
            (data_bytes == 0 || std::fwrite(data, 1, data_bytes, f.get()) == data_bytes);
  ok = (std::fclose(f.release()) == 0) && ok;
  if (!ok) fail("write_npy: ", path, ": write failed (", std::strerror(errno), ")");
}

// --- header parsing: the dict literal numpy writes, tolerant of spacing, key order and quotes ---

class HeaderParser {
 public:
  HeaderParser(const std::string& path, const std::string& text) : path_(path), text_(text) {}

  void parse(std::string& descr, bool& fortran_order, std::vector<int64_t>& shape) {
    bool have_descr = false, have_order = false, have_shape = false;
    expect('{');
    while (true) {
      skip_space();
      if (peek() == '}') break;
      const std::string key = quoted("a dict key");
      expect(':');
      skip_space();
      if (key == "descr") {
        if (peek() != '\'' && peek() != '"')
          bad("unsupported dtype (structured arrays are not supported): ", rest());
        descr = quoted("the descr string");
        have_descr = true;
      } else if (key == "fortran_order") {
        fortran_order = boolean();
        have_order = true;
      } else if (key == "shape") {
        shape = tuple();
        have_shape = true;
      } else {
        bad("unexpected key '", key, "' in the header");
      }
      skip_space();
      if (peek() == ',') ++pos_;
    }
    if (!have_descr || !have_order || !have_shape)
      bad("header lacks ", !have_descr ? "'descr'" : !have_order ? "'fortran_order'" : "'shape'");
  }

 private:
  template <class... Parts>
  [[noreturn]] void bad(const Parts&... parts) const {
    fail("read_npy: ", path_, ": ", parts...);
  }
  char peek() const { return pos_ < text_.size() ? text_[pos_] : '\0'; }
  std::string rest() const { return text_.substr(pos_, 40); }
  void skip_space() {
    while (pos_ < text_.size() && (text_[pos_] == ' ' || text_[pos_] == '\n' || text_[pos_] == '\t')) ++pos_;
  }
  void expect(char c) {
    skip_space();
    if (peek() != c) bad("malformed header: expected '", c, "' at \"", rest(), "\"");
    ++pos_;
  }
  std::string quoted(const char* what) {
    skip_space();
    const char q = peek();
    if (q != '\'' && q != '"') bad("malformed header: expected ", what, " at \"", rest(), "\"");
    const size_t end = text_.find(q, pos_ + 1);
    if (end == std::string::npos) bad("malformed header: unterminated string");
    std::string s = text_.substr(pos_ + 1, end - pos_ - 1);
    pos_ = end + 1;
    return s;
  }
  bool boolean() {
    for (bool value : {true, false}) {
      const char* word = value ? "True" : "False";
      if (text_.compare(pos_, std::strlen(word), word) == 0) {
        pos_ += std::strlen(word);
        return value;
      }
    }
    bad("malformed header: fortran_order is neither True nor False at \"", rest(), "\"");
  }
  std::vector<int64_t> tuple() {
    std::vector<int64_t> dims;
    expect('(');
    while (true) {
      skip_space();
      if (peek() == ')') break;
      size_t used = 0;
      long long d = 0;
      try {
        d = std::stoll(text_.substr(pos_, 24), &used);
      } catch (const std::exception&) {
        bad("malformed header: bad shape entry at \"", rest(), "\"");
      }
      if (d < 0) bad("negative dimension ", d, " in the shape");
      dims.push_back(d);
      pos_ += used;
      skip_space();
      if (peek() == ',') ++pos_;
    }
    ++pos_;
    return dims;
  }

  const std::string& path_;
  const std::string& text_;
  size_t pos_ = 0;
};

// Bytes per element of each dtype we read, or 0 for one we do not.
size_t item_size_of(const std::string& descr) {
  if (descr == "<f4" || descr == "<i4") return 4;
  if (descr == "<f8" || descr == "<i8") return 8;
  if (descr == "<f2") return 2;
  if (descr == "|u1" || descr == "<u1") return 1;
  return 0;
}

template <class T>
void convert(const unsigned char* bytes, std::vector<float>& out) {
  for (size_t i = 0; i < out.size(); ++i) {
    T v;
    std::memcpy(&v, bytes + i * sizeof(T), sizeof(T));
    out[i] = static_cast<float>(v);
  }
}

}  // namespace

uint16_t float_to_half(float value) {
  uint32_t x;
  std::memcpy(&x, &value, 4);
  const uint16_t sign = static_cast<uint16_t>((x >> 16) & 0x8000);
  const uint32_t magnitude = x & 0x7fffffff;
  if (magnitude >= 0x7f800000) {  // inf or NaN (NaN keeps a quiet, non-zero payload)
    return sign | 0x7c00 | (magnitude > 0x7f800000 ? 0x200 | ((magnitude >> 13) & 0x3ff) : 0);
  }
  if (magnitude >= 0x477ff000) return sign | 0x7c00;  // >= 65520 rounds past 65504 to inf
  if (magnitude >= 0x38800000) {                      // normal half: rebias exponent 127 -> 15
    const uint32_t odd = (magnitude >> 13) & 1;       // ties to even: add 0xfff or 0x1000
    return sign | static_cast<uint16_t>((magnitude - 0x38000000 + 0xfff + odd) >> 13);
  }
  if (magnitude <= 0x33000000) return sign;  // <= 2^-25 (half the smallest subnormal) rounds to 0
  // Subnormal half: m * 2^-24 with the float's 24-bit significand shifted by 126 - exponent (14..24).
  const uint32_t significand = (magnitude & 0x7fffff) | 0x800000;
  const int shift = 126 - static_cast<int>(magnitude >> 23);
  uint32_t m = significand >> shift;
  const uint32_t remainder = significand & ((1u << shift) - 1);
  const uint32_t halfway = 1u << (shift - 1);
  if (remainder > halfway || (remainder == halfway && (m & 1))) ++m;  // may carry into the normals
  return sign | static_cast<uint16_t>(m);
}

float half_to_float(uint16_t bits) {
  const uint32_t sign = static_cast<uint32_t>(bits & 0x8000) << 16;
  const uint32_t exponent = (bits >> 10) & 0x1f;
  const uint32_t mantissa = bits & 0x3ff;
  uint32_t x;
  if (exponent == 0) {
    const float v = std::ldexp(static_cast<float>(mantissa), -24);  // zero or subnormal, exact
    std::memcpy(&x, &v, 4);
    x |= sign;
  } else if (exponent == 31) {
    x = sign | 0x7f800000 | (mantissa << 13);
  } else {
    x = sign | ((exponent + 112) << 23) | (mantissa << 13);
  }
  float out;
  std::memcpy(&out, &x, 4);
  return out;
}

void write_npy(const std::string& path, const float* data, const std::vector<int64_t>& shape) {
  write_raw(path, "<f4", data, sizeof(float), shape);
}
void write_npy(const std::string& path, const double* data, const std::vector<int64_t>& shape) {
  write_raw(path, "<f8", data, sizeof(double), shape);
}
void write_npy(const std::string& path, const int32_t* data, const std::vector<int64_t>& shape) {
  write_raw(path, "<i4", data, sizeof(int32_t), shape);
}
void write_npy(const std::string& path, const uint8_t* data, const std::vector<int64_t>& shape) {
  write_raw(path, "|u1", data, sizeof(uint8_t), shape);
}

void write_npy_float16(const std::string& path, const float* data, const std::vector<int64_t>& shape) {
  std::vector<uint16_t> half(static_cast<size_t>(element_count(path, shape)));
  for (size_t i = 0; i < half.size(); ++i) half[i] = float_to_half(data[i]);
  write_raw(path, "<f2", half.data(), sizeof(uint16_t), shape);
}

namespace {

struct NpyHeader {
  std::string descr;
  bool fortran_order = false;
  std::vector<int64_t> shape;
};

// Reads the preamble and header of an open .npy file, leaving it at the first data byte.
NpyHeader read_header(std::FILE* f, const std::string& path) {
  unsigned char prelude[kMagicSize + 2];
  if (std::fread(prelude, 1, sizeof(prelude), f) != sizeof(prelude) || std::memcmp(prelude, kMagic, kMagicSize) != 0)
    fail("read_npy: ", path, ": not an .npy file (no \\x93NUMPY magic)");
  const int major = prelude[kMagicSize];
  // Versions 2.0 and 3.0 differ from 1.0 only in a 4-byte header length (3.0: utf-8 header).
  const size_t length_bytes = major == 1 ? 2 : (major == 2 || major == 3) ? 4 : 0;
  if (length_bytes == 0)
    fail("read_npy: ", path, ": unsupported .npy format version ", major, ".", int(prelude[kMagicSize + 1]));
  unsigned char length_le[4] = {0, 0, 0, 0};
  if (std::fread(length_le, 1, length_bytes, f) != length_bytes) fail("read_npy: ", path, ": truncated header");
  const size_t header_size = length_le[0] | (length_le[1] << 8) | (size_t(length_le[2]) << 16) |
                             (size_t(length_le[3]) << 24);
  if (header_size > (1u << 20)) fail("read_npy: ", path, ": implausible header length ", header_size);
  std::string text(header_size, '\0');
  if (std::fread(&text[0], 1, header_size, f) != header_size)
    fail("read_npy: ", path, ": truncated header (", header_size, " bytes announced)");
  NpyHeader h;
  HeaderParser(path, text).parse(h.descr, h.fortran_order, h.shape);
  if (h.fortran_order) fail("read_npy: ", path, ": Fortran-order arrays are not supported (write with C order)");
  return h;
}

int64_t checked_count(const std::string& path, const std::vector<int64_t>& shape) {
  int64_t count = 1;
  for (int64_t d : shape) {
    if (d > 0 && count > (int64_t(1) << 56) / d) fail("read_npy: ", path, ": shape ", shape_tuple(shape), " is too large");
    count *= d;
  }
  return count;
}

}  // namespace

NpyArray read_npy(const std::string& path) {
  File f(std::fopen(path.c_str(), "rb"));
  if (!f) fail("read_npy: ", path, ": cannot open (", std::strerror(errno), ")");
  const NpyHeader h = read_header(f.get(), path);
  NpyArray out;
  out.dtype = h.descr;
  out.shape = h.shape;
  const size_t item_size = item_size_of(out.dtype);
  if (item_size == 0)
    fail("read_npy: ", path, ": unsupported dtype '", out.dtype, "' (expected <f4, <f8, <f2, <i4, <i8 or |u1)");
  const int64_t count = checked_count(path, out.shape);
  out.data.resize(static_cast<size_t>(count));
  const size_t data_bytes = static_cast<size_t>(count) * item_size;
  std::vector<unsigned char> bytes;
  unsigned char* target = reinterpret_cast<unsigned char*>(out.data.data());
  if (out.dtype != "<f4") {
    bytes.resize(data_bytes);
    target = bytes.data();
  }
  const size_t got = data_bytes ? std::fread(target, 1, data_bytes, f.get()) : 0;
  if (got != data_bytes)
    fail("read_npy: ", path, ": truncated data: shape ", shape_tuple(out.shape), " of ", out.dtype, " needs ",
         data_bytes, " bytes, the file holds ", got);

  if (out.dtype == "<f8") {
    convert<double>(bytes.data(), out.data);
    out.data_f64.resize(out.data.size());
    if (data_bytes) std::memcpy(out.data_f64.data(), bytes.data(), data_bytes);
  }
  else if (out.dtype == "<i4") convert<int32_t>(bytes.data(), out.data);
  else if (out.dtype == "<i8") convert<int64_t>(bytes.data(), out.data);
  else if (item_size == 1) convert<uint8_t>(bytes.data(), out.data);
  else if (out.dtype == "<f2")
    for (size_t i = 0; i < out.data.size(); ++i) {
      uint16_t h;
      std::memcpy(&h, bytes.data() + 2 * i, 2);
      out.data[i] = half_to_float(h);
    }
  return out;
}

NpyFloatWriter::NpyFloatWriter(const std::string& path, const std::vector<int64_t>& shape)
    : path_(path), expected_(element_count(path, shape)) {
  const std::string header = npy_header(path, "<f4", shape);
  file_.reset(std::fopen(path.c_str(), "wb"));
  if (!file_) fail("write_npy: ", path, ": cannot open for writing (", std::strerror(errno), ")");
  if (std::fwrite(header.data(), 1, header.size(), file_.get()) != header.size())
    fail("write_npy: ", path, ": write failed (", std::strerror(errno), ")");
}

void NpyFloatWriter::append(const float* data, int64_t count) {
  STREHL_REQUIRE(file_, "write_npy: ", path_, ": append after close");
  STREHL_REQUIRE(count >= 0 && written_ + count <= expected_, "write_npy: ", path_, ": ", written_ + count,
                 " values appended to an array of ", expected_);
  if (count && std::fwrite(data, sizeof(float), size_t(count), file_.get()) != size_t(count))
    fail("write_npy: ", path_, ": write failed (", std::strerror(errno), ")");
  written_ += count;
}

void NpyFloatWriter::close() {
  STREHL_REQUIRE(file_, "write_npy: ", path_, ": closed twice");
  STREHL_REQUIRE(written_ == expected_, "write_npy: ", path_, ": ", written_, " of the array's ", expected_,
                 " values were written");
  const bool ok = std::fclose(file_.release()) == 0;
  if (!ok) fail("write_npy: ", path_, ": write failed (", std::strerror(errno), ")");
}

NpyFloatReader::NpyFloatReader(const std::string& path) : path_(path) {
  file_.reset(std::fopen(path.c_str(), "rb"));
  if (!file_) fail("read_npy: ", path, ": cannot open (", std::strerror(errno), ")");
  const NpyHeader h = read_header(file_.get(), path);
  if (h.descr != "<f4") fail("read_npy: ", path, ": dtype '", h.descr, "', expected <f4 (float32)");
  shape_ = h.shape;
  count_ = checked_count(path, shape_);
}

void NpyFloatReader::read(float* data, int64_t count) {
  STREHL_REQUIRE(count >= 0 && read_ + count <= count_, "read_npy: ", path_, ": reading ", read_ + count,
                 " values of an array of ", count_);
  const size_t got = count ? std::fread(data, sizeof(float), size_t(count), file_.get()) : 0;
  if (got != size_t(count))
    fail("read_npy: ", path_, ": truncated data: shape ", shape_tuple(shape_), " needs ", count_ * 4,
         " bytes, the file ends after ", (read_ + int64_t(got)) * 4);
  read_ += count;
}

}  // namespace strehl
