// I/O: .npy round trips and float16 rounding, FITS images and header cards, the meta.json writer,
// and the progress line (fed a fake clock).
#include <fitsio.h>
#include <stdlib.h>
#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <sstream>

#include "engine/core/error.h"
#include "engine/core/fits.h"
#include "engine/core/json_writer.h"
#include "engine/core/npy.h"
#include "engine/core/progress.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

namespace fs = std::filesystem;

// A fresh directory per test, removed afterwards.
class IoTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string pattern = (fs::temp_directory_path() / "strehl_io_XXXXXX").string();
    ASSERT_NE(::mkdtemp(&pattern[0]), nullptr);
    dir_ = pattern;
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string file(const std::string& name) const { return (dir_ / name).string(); }

  fs::path dir_;
};

std::string read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void write_bytes(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary) << bytes;
}

// A hand-made .npy: magic, version, little-endian header length, the header text, then `data`.
std::string npy_bytes(const std::string& header, const std::string& data, int major = 1) {
  std::string s = std::string("\x93NUMPY", 6) + char(major) + char(0);
  const size_t n = header.size();
  s += char(n & 0xff);
  s += char((n >> 8) & 0xff);
  if (major >= 2) s += std::string("\0\0", 2);
  return s + header + data;
}

template <class T>
std::string raw(const std::vector<T>& values) {
  return std::string(reinterpret_cast<const char*>(values.data()), values.size() * sizeof(T));
}

// Runs `body`, expects a strehl::Error whose message holds every one of `parts`.
void expect_error(const std::function<void()>& body, const std::vector<std::string>& parts) {
  try {
    body();
    ADD_FAILURE() << "no strehl::Error thrown; expected one mentioning " << parts.front();
  } catch (const Error& e) {
    for (const std::string& p : parts) EXPECT_NE(std::string(e.what()).find(p), std::string::npos)
        << "message \"" << e.what() << "\" lacks \"" << p << "\"";
  }
}

float bits_to_float(uint32_t x) {
  float f;
  std::memcpy(&f, &x, 4);
  return f;
}

// --- npy ---

using IoNpy = IoTest;

TEST_F(IoNpy, FloatRoundTripEveryRank) {
  const std::vector<std::vector<int64_t>> shapes = {{}, {0}, {7}, {3, 4}, {2, 3, 5}, {1, 1, 2, 2}};
  for (const auto& shape : shapes) {
    int64_t n = 1;
    for (auto d : shape) n *= d;
    std::vector<float> values(static_cast<size_t>(n));
    for (size_t i = 0; i < values.size(); ++i) values[i] = 0.25f * float(i) - 3.f;
    const std::string path = file("a.npy");
    write_npy(path, values.data(), shape);
    EXPECT_EQ(read_bytes(path).size() % 64, size_t(n * 4) % 64) << "header not padded to 64 bytes";
    const NpyArray back = read_npy(path);
    EXPECT_EQ(back.shape, shape);
    EXPECT_EQ(back.dtype, "<f4");
    EXPECT_EQ(back.data, values);
  }
}

TEST_F(IoNpy, RoundTripEveryWrittenDtype) {
  const std::vector<int64_t> shape = {2, 3};
  const std::vector<double> d = {0.1, -1e300, 3.5, 1e-310, 0, 7};
  const std::vector<int32_t> i = {-2147483647, -1, 0, 1, 123456, 16777216};
  const std::vector<uint8_t> u = {0, 1, 127, 128, 254, 255};
  const std::vector<float> h = {1.f, -2.5f, 65504.f, 0.000061035156f, 0.f, -0.125f};  // exact in half
  write_npy(file("d.npy"), d.data(), shape);
  write_npy(file("i.npy"), i.data(), shape);
  write_npy(file("u.npy"), u.data(), shape);
  write_npy_float16(file("h.npy"), h.data(), shape);

  const NpyArray rd = read_npy(file("d.npy")), ri = read_npy(file("i.npy")), ru = read_npy(file("u.npy")),
                 rh = read_npy(file("h.npy"));
  EXPECT_EQ(rd.dtype, "<f8");
  EXPECT_EQ(ri.dtype, "<i4");
  EXPECT_EQ(ru.dtype, "|u1");
  EXPECT_EQ(rh.dtype, "<f2");
  for (const NpyArray* a : {&rd, &ri, &ru, &rh}) EXPECT_EQ(a->shape, shape);
  for (size_t k = 0; k < 6; ++k) {
    EXPECT_EQ(rd.data[k], float(d[k]));
    EXPECT_EQ(ri.data[k], float(i[k]));
    EXPECT_EQ(ru.data[k], float(u[k]));
    EXPECT_EQ(rh.data[k], h[k]);
  }
  // The f8 file holds the doubles themselves, not their float conversions.
  const std::string bytes = read_bytes(file("d.npy"));
  double first;
  std::memcpy(&first, bytes.data() + bytes.size() - 6 * 8, 8);
  EXPECT_EQ(first, 0.1);
  EXPECT_EQ(read_bytes(file("h.npy")).size(), 128u + 6 * 2);
}

TEST_F(IoNpy, HeaderMatchesNumpyLayout) {
  const std::vector<float> v(6, 1.f);
  write_npy(file("a.npy"), v.data(), {2, 3});
  write_npy(file("z.npy"), v.data(), {});
  write_npy(file("o.npy"), v.data(), {6});
  for (const auto& [name, tuple] : std::vector<std::pair<std::string, std::string>>{
           {"a.npy", "(2, 3)"}, {"z.npy", "()"}, {"o.npy", "(6,)"}}) {
    const std::string bytes = read_bytes(file(name));
    ASSERT_GE(bytes.size(), 128u);
    EXPECT_EQ(bytes.substr(0, 8), std::string("\x93NUMPY\x01\x00", 8));
    const size_t header_size = uint8_t(bytes[8]) | (uint8_t(bytes[9]) << 8);
    EXPECT_EQ((10 + header_size) % 64, 0u);
    const std::string dict = "{'descr': '<f4', 'fortran_order': False, 'shape': " + tuple + ", }";
    const std::string header = bytes.substr(10, header_size);
    EXPECT_EQ(header.substr(0, dict.size()), dict);
    EXPECT_EQ(header.find_first_not_of(' ', dict.size()), header_size - 1);
    EXPECT_EQ(header.back(), '\n');
  }
}

TEST(IoFloat16, KnownValues) {
  EXPECT_EQ(float_to_half(1.f), 0x3c00);
  EXPECT_EQ(float_to_half(-2.f), 0xc000);
  EXPECT_EQ(float_to_half(0.1f), 0x2e66);
  EXPECT_EQ(float_to_half(65504.f), 0x7bff);   // largest finite half
  EXPECT_EQ(float_to_half(65519.f), 0x7bff);   // below the halfway point to 65536
  EXPECT_EQ(float_to_half(65520.f), 0x7c00);   // halfway: ties to even, the even neighbour is inf
  EXPECT_EQ(float_to_half(1e6f), 0x7c00);
  EXPECT_EQ(float_to_half(-std::numeric_limits<float>::infinity()), 0xfc00);
  EXPECT_EQ(float_to_half(6e-8f), 0x0001);     // smallest subnormal 2^-24 = 5.96e-8
  EXPECT_EQ(float_to_half(std::ldexp(1.f, -25)), 0x0000);            // halfway to 2^-24: even is 0
  EXPECT_EQ(float_to_half(std::ldexp(1.5f, -25)), 0x0001);
  EXPECT_EQ(float_to_half(std::ldexp(3.f, -25)), 0x0002);            // 1.5 * 2^-24: tie to even 2
  EXPECT_EQ(float_to_half(std::ldexp(1023.5f, -24)), 0x0400);        // subnormal rounds up to 2^-14
  EXPECT_EQ(float_to_half(std::ldexp(1.f, -14)), 0x0400);            // smallest normal
  EXPECT_EQ(float_to_half(1e-10f), 0x0000);
  EXPECT_EQ(float_to_half(-0.f), 0x8000);
  EXPECT_EQ(float_to_half(-1e-10f), 0x8000);
  // Ties between 1 + k 2^-10 neighbours go to the even mantissa; just past halfway goes up.
  EXPECT_EQ(float_to_half(1.f + std::ldexp(1.f, -11)), 0x3c00);
  EXPECT_EQ(float_to_half(1.f + 3 * std::ldexp(1.f, -11)), 0x3c02);
  EXPECT_EQ(float_to_half(1.f + std::ldexp(1.f, -11) + std::ldexp(1.f, -20)), 0x3c01);
  EXPECT_EQ(float_to_half(2047.f), 0x67ff);  // exact: the spacing is 1 below 2048
  EXPECT_EQ(float_to_half(2049.f), 0x6800);  // spacing 2 above: a tie, the even neighbour is 2048
  EXPECT_EQ(float_to_half(2051.f), 0x6802);  // a tie between 2050 (odd) and 2052
  const float nan = std::numeric_limits<float>::quiet_NaN();
  EXPECT_TRUE(std::isnan(half_to_float(float_to_half(nan))));
  EXPECT_EQ(float_to_half(-nan) & 0x8000, 0x8000);

  EXPECT_EQ(half_to_float(0x0001), std::ldexp(1.f, -24));
  EXPECT_EQ(half_to_float(0x7bff), 65504.f);
  EXPECT_EQ(half_to_float(0x8000), 0.f);
  EXPECT_TRUE(std::signbit(half_to_float(0x8000)));
  EXPECT_EQ(half_to_float(0xfc00), -std::numeric_limits<float>::infinity());
  // Every non-NaN half survives half -> float -> half.
  for (uint32_t h = 0; h < 0x10000; ++h) {
    if ((h & 0x7c00) == 0x7c00 && (h & 0x3ff)) continue;
    ASSERT_EQ(float_to_half(half_to_float(uint16_t(h))), h) << std::hex << h;
  }
}

TEST(IoFloat16, MatchesNearestOnRandomFloats) {
  // Against an independent oracle: pick whichever neighbouring half is nearer, even on a tie.
  uint32_t state = 12345;
  for (int k = 0; k < 200000; ++k) {
    state = state * 1664525u + 1013904223u;
    const float f = bits_to_float((state & 0x8fffffff) | 0x30000000);  // |f| in about [2^-31, 2^33]
    const uint16_t h = float_to_half(f);
    if (std::fabs(f) >= 65520.f) {
      ASSERT_EQ(h & 0x7fff, 0x7c00);
      continue;
    }
    const double exact = f, got = half_to_float(h);
    const uint16_t below = h & 0x7fff ? uint16_t(h - 1) : uint16_t(h ^ 0x8000);
    for (uint16_t other : {below, uint16_t(h + 1)}) {
      if ((other & 0x7c00) == 0x7c00) continue;
      const double d_got = std::fabs(exact - got), d_other = std::fabs(exact - half_to_float(other));
      ASSERT_TRUE(d_got < d_other || (d_got == d_other && (h & 1) == 0)) << f << " -> " << std::hex << h;
    }
  }
}

TEST_F(IoNpy, ReadsHandBuiltHeaders) {
  // Other key order, no trailing comma, unpadded, int64 data: converted to float.
  write_bytes(file("i8.npy"), npy_bytes("{'shape': (3,), 'fortran_order': False, 'descr': '<i8'}\n",
                                        raw(std::vector<int64_t>{-3, int64_t(1) << 40, 7})));
  const NpyArray a = read_npy(file("i8.npy"));
  EXPECT_EQ(a.dtype, "<i8");
  EXPECT_EQ(a.shape, std::vector<int64_t>{3});
  EXPECT_EQ(a.data, (std::vector<float>{-3.f, 1099511627776.f, 7.f}));

  // Version 2.0 (4-byte header length), double quotes, a 0-d float16 array.
  write_bytes(file("v2.npy"),
              npy_bytes("{\"descr\": \"<f2\", \"fortran_order\": False, \"shape\": ()}     \n",
                        raw(std::vector<uint16_t>{0x3e00}), 2));
  const NpyArray b = read_npy(file("v2.npy"));
  EXPECT_TRUE(b.shape.empty());
  EXPECT_EQ(b.data, std::vector<float>{1.5f});

  // A zero-size array and uint8 data with a 2-D shape.
  write_bytes(file("e.npy"), npy_bytes("{'descr': '<f8', 'fortran_order': False, 'shape': (0, 4), }\n", ""));
  EXPECT_EQ(read_npy(file("e.npy")).shape, (std::vector<int64_t>{0, 4}));
  EXPECT_TRUE(read_npy(file("e.npy")).data.empty());
  write_bytes(file("u1.npy"), npy_bytes("{'descr': '|u1', 'fortran_order': False, 'shape': (1, 2), }\n",
                                        std::string("\x05\xff", 2)));
  EXPECT_EQ(read_npy(file("u1.npy")).data, (std::vector<float>{5.f, 255.f}));
}

TEST_F(IoNpy, ErrorsNameTheFileAndTheProblem) {
  const std::string missing = file("missing.npy");
  expect_error([&] { read_npy(missing); }, {missing, "cannot open", "No such file"});

  const std::string text = file("text.npy");
  write_bytes(text, "x,y\n1,2\n");
  expect_error([&] { read_npy(text); }, {text, "not an .npy file"});

  const std::string fortran = file("fortran.npy");
  write_bytes(fortran, npy_bytes("{'descr': '<f4', 'fortran_order': True, 'shape': (2, 2), }\n",
                                 raw(std::vector<float>(4))));
  expect_error([&] { read_npy(fortran); }, {fortran, "Fortran-order"});

  const std::string big_endian = file("big_endian.npy");
  write_bytes(big_endian, npy_bytes("{'descr': '>f4', 'fortran_order': False, 'shape': (1,), }\n", "abcd"));
  expect_error([&] { read_npy(big_endian); }, {big_endian, "unsupported dtype '>f4'"});

  const std::string complex = file("complex.npy");
  write_bytes(complex, npy_bytes("{'descr': '<c8', 'fortran_order': False, 'shape': (1,), }\n", "abcdefgh"));
  expect_error([&] { read_npy(complex); }, {complex, "unsupported dtype '<c8'"});

  const std::string structured = file("structured.npy");
  write_bytes(structured,
              npy_bytes("{'descr': [('x', '<f4')], 'fortran_order': False, 'shape': (1,), }\n", "abcd"));
  expect_error([&] { read_npy(structured); }, {structured, "structured"});

  const std::string truncated = file("truncated.npy");
  std::vector<float> v(12, 2.f);
  write_npy(truncated, v.data(), {3, 4});
  std::string bytes = read_bytes(truncated);
  write_bytes(truncated, bytes.substr(0, bytes.size() - 8));
  expect_error([&] { read_npy(truncated); }, {truncated, "truncated data", "needs 48 bytes", "holds 40"});

  const std::string short_header = file("short_header.npy");
  write_bytes(short_header, bytes.substr(0, 40));
  expect_error([&] { read_npy(short_header); }, {short_header, "truncated header"});

  const std::string version = file("version.npy");
  write_bytes(version, npy_bytes("{}", "", 9));
  expect_error([&] { read_npy(version); }, {version, "format version 9.0"});

  const std::string unwritable = file("no_such_dir/a.npy");
  expect_error([&] { write_npy(unwritable, v.data(), {12}); }, {unwritable, "cannot open for writing"});
}

// The streamed writer gives the bytes write_npy gives; the streamed reader reads them back in other
// pieces; a short or long stream and a non-float32 file are errors that name the file.
TEST_F(IoNpy, StreamedFloatsRoundTripAndCheckTheirCount) {
  std::vector<float> v(30);
  for (size_t i = 0; i < v.size(); ++i) v[i] = 0.5f * float(i) - 4.f;
  write_npy(file("whole.npy"), v.data(), {5, 6});
  NpyFloatWriter out(file("streamed.npy"), {5, 6});
  out.append(v.data(), 7);
  out.append(v.data() + 7, 0);
  out.append(v.data() + 7, 23);
  out.close();
  EXPECT_EQ(read_bytes(file("streamed.npy")), read_bytes(file("whole.npy")));
  NpyFloatReader in(file("streamed.npy"));
  EXPECT_EQ(in.shape(), (std::vector<int64_t>{5, 6}));
  std::vector<float> back(30);
  in.read(back.data(), 11);
  in.read(back.data() + 11, 19);
  EXPECT_EQ(back, v);
  expect_error([&] { in.read(back.data(), 1); }, {file("streamed.npy"), "reading 31 values of an array of 30"});

  const std::string short_path = file("short.npy");
  expect_error(
      [&] {
        NpyFloatWriter w(short_path, {5, 6});
        w.append(v.data(), 29);
        w.close();
      },
      {short_path, "29 of the array's 30 values"});
  expect_error(
      [&] {
        NpyFloatWriter w(short_path, {2});
        w.append(v.data(), 3);
      },
      {short_path, "3 values appended to an array of 2"});
  const std::vector<int32_t> ints = {1, 2};
  write_npy(file("ints.npy"), ints.data(), {2});
  expect_error([&] { NpyFloatReader r(file("ints.npy")); }, {file("ints.npy"), "dtype '<i4', expected <f4"});
  const std::string cut = file("cut.npy");
  write_bytes(cut, read_bytes(file("whole.npy")).substr(0, 128 + 4 * 20));
  NpyFloatReader partial(cut);
  expect_error([&] { partial.read(back.data(), 30); }, {cut, "truncated data", "ends after 80"});
}

// --- FITS ---

using IoFits = IoTest;

TEST_F(IoFits, RoundTripWithHeaderCards) {
  const std::vector<int64_t> shape = {2, 3, 4};
  std::vector<float> cube(24);
  for (size_t i = 0; i < cube.size(); ++i) cube[i] = std::sin(float(i)) * 1e-3f;
  cube[5] = std::numeric_limits<float>::quiet_NaN();
  const std::string long_text(100, 'x');
  const std::string path = file("psf [le].fits");  // brackets: the name must be taken literally
  write_fits(path, cube.data(), shape,
             {{"PIXSCALE", 0.0125, "arcsec per pixel"},
              {"WAVELEN", 1.6e-6, "m"},
              {"SR_LE", 0.41234567890123456},
              {"SEED", 7, "environment seed"},
              {"OBJECT", "psf 'long exposure'"},
              {"CMDLINE", long_text},
              {"frames", int64_t(1) << 40},
              {"COMMENT", "written by the io test"}});
  const FitsImage back = read_fits(path);
  EXPECT_EQ(back.shape, shape);
  ASSERT_EQ(back.data.size(), cube.size());
  for (size_t i = 0; i < cube.size(); ++i) {
    if (i == 5) EXPECT_TRUE(std::isnan(back.data[i]));
    else EXPECT_EQ(back.data[i], cube[i]) << i;
  }
  EXPECT_EQ(back.number("PIXSCALE"), 0.0125);
  EXPECT_EQ(back.number("WAVELEN"), 1.6e-6);
  EXPECT_EQ(back.number("SR_LE"), 0.41234567890123456);  // full double precision
  EXPECT_EQ(back.number("seed"), 7);
  EXPECT_TRUE(std::holds_alternative<int64_t>(back.find("SEED")->value));
  EXPECT_EQ(back.number("FRAMES"), double(int64_t(1) << 40));
  EXPECT_EQ(back.find("PIXSCALE")->comment, "arcsec per pixel");
  EXPECT_EQ(back.text("OBJECT"), "psf 'long exposure'");
  EXPECT_EQ(back.text("CMDLINE"), long_text);
  EXPECT_EQ(back.find("NAXIS1"), nullptr);
  EXPECT_EQ(back.find("COMMENT"), nullptr);

  // Writing again replaces the file.
  const std::vector<float> small = {1, 2, 3, 4, 5, 6};
  write_fits(path, small.data(), {3, 2}, {{"SEED", 8}});
  const FitsImage again = read_fits(path);
  EXPECT_EQ(again.shape, (std::vector<int64_t>{3, 2}));
  EXPECT_EQ(again.data, small);
  EXPECT_EQ(again.number("SEED"), 8);
  EXPECT_EQ(again.find("PIXSCALE"), nullptr);
}

TEST_F(IoFits, LastAxisIsNaxis1) {
  const std::vector<float> image(6, 0.5f);
  const std::string path = file("image.fits");
  write_fits(path, image.data(), {2, 3});
  fitsfile* f = nullptr;
  int status = 0;
  long naxis1 = 0, naxis2 = 0, bitpix = 0;
  fits_open_diskfile(&f, path.c_str(), READONLY, &status);
  fits_read_key(f, TLONG, "NAXIS1", &naxis1, nullptr, &status);
  fits_read_key(f, TLONG, "NAXIS2", &naxis2, nullptr, &status);
  fits_read_key(f, TLONG, "BITPIX", &bitpix, nullptr, &status);
  fits_close_file(f, &status);
  ASSERT_EQ(status, 0);
  EXPECT_EQ(naxis1, 3);
  EXPECT_EQ(naxis2, 2);
  EXPECT_EQ(bitpix, -32);
}

TEST_F(IoFits, ErrorsNameTheFileAndCfitsioStatus) {
  const std::string missing = file("missing.fits");
  expect_error([&] { read_fits(missing); }, {missing, "could not open the named file", "status 104"});

  const std::string junk = file("junk.fits");
  write_bytes(junk, std::string(3000, 'j'));
  expect_error([&] { read_fits(junk); }, {junk, "CFITSIO status"});

  const std::vector<float> v(8, 1.f);
  const std::string path = file("bad.fits");
  expect_error([&] { write_fits(path, v.data(), {8}); }, {path, "2-D or 3-D"});
  expect_error([&] { write_fits(path, v.data(), {2, 4}, {{"NAXIS1", 3}}); }, {path, "NAXIS1", "reserved"});
  expect_error([&] { write_fits(path, v.data(), {2, 4}, {{"GAIN", std::nan("")}}); },
               {path, "GAIN", "non-finite"});
  EXPECT_FALSE(fs::exists(path)) << "a failed write leaves no file behind";
  const std::string unwritable = file("no_such_dir/a.fits");
  expect_error([&] { write_fits(unwritable, v.data(), {2, 4}); }, {unwritable, "creating the file"});

  write_fits(path, v.data(), {2, 4}, {{"OBJECT", "psf"}});
  const FitsImage image = read_fits(path);
  expect_error([&] { image.number("EXPTIME"); }, {path, "EXPTIME"});
  expect_error([&] { image.number("OBJECT"); }, {path, "not a number"});
  expect_error([&] { image.text("NOPE"); }, {path, "NOPE"});
}

// --- JSON ---

TEST(IoJson, ExactOutput) {
  JsonObject optics;
  optics.set("wavelength_um", 1.6).set("pupil_pixels", 240);
  JsonObject meta;
  meta.set("name", "paper \"M=40\"\n\\ run")
      .set("seed", 7)
      .set("frames", int64_t(1) << 40)
      .set("sr_le", 0.41234567890123456)
      .set("gain", 0.1)
      .set("gain_f32", 0.1f)
      .set("tiny", 1e-300)
      .set("nan", std::nan(""))
      .set("inf", -std::numeric_limits<double>::infinity())
      .set("cuda", true)
      .set("tab", std::string("a\tb\x01"))
      .set("r0_m", std::vector<double>{0.1, 0.16})
      .set("modes", std::vector<int>{1, 2, 3})
      .set("empty", std::vector<double>{})
      .set("optics", optics)
      .set("extra", JsonObject())
      .set_null("parent")
      .set("seed", 8);  // replaced in place
  EXPECT_EQ(meta.str(),
            "{\n"
            "  \"name\": \"paper \\\"M=40\\\"\\n\\\\ run\",\n"
            "  \"seed\": 8,\n"
            "  \"frames\": 1099511627776,\n"
            "  \"sr_le\": 0.4123456789012346,\n"
            "  \"gain\": 0.1,\n"
            "  \"gain_f32\": 0.1,\n"
            "  \"tiny\": 1e-300,\n"
            "  \"nan\": null,\n"
            "  \"inf\": null,\n"
            "  \"cuda\": true,\n"
            "  \"tab\": \"a\\tb\\u0001\",\n"
            "  \"r0_m\": [0.1, 0.16],\n"
            "  \"modes\": [1, 2, 3],\n"
            "  \"empty\": [],\n"
            "  \"optics\": {\n"
            "    \"wavelength_um\": 1.6,\n"
            "    \"pupil_pixels\": 240\n"
            "  },\n"
            "  \"extra\": {},\n"
            "  \"parent\": null\n"
            "}");
  EXPECT_EQ(JsonObject().str(), "{}");
  EXPECT_EQ(json_number(0.30000000000000004), "0.30000000000000004");
  EXPECT_EQ(json_number(-2.5), "-2.5");
}

using IoJsonFile = IoTest;

TEST_F(IoJsonFile, SaveWritesTheFile) {
  JsonObject meta;
  meta.set("a", 1);
  meta.set("self", meta);  // an object nested into itself is copied first
  const std::string path = file("meta.json");
  meta.save(path);
  EXPECT_EQ(read_bytes(path), meta.str() + "\n");
  EXPECT_EQ(meta.str(), "{\n  \"a\": 1,\n  \"self\": {\n    \"a\": 1\n  }\n}");
  const std::string unwritable = file("no_such_dir/meta.json");
  expect_error([&] { meta.save(unwritable); }, {unwritable, "cannot open for writing"});
}

// --- Progress ---

TEST(IoProgress, RateEtaAndSummaryInLogMode) {
  double t = 100.0;
  std::ostringstream out;
  Progress progress("run", 10000, out, [&] { return t; });
  // 1000 frames/s, an update every 1/8 s for 3 s (binary fractions keep the clock exact).
  for (int i = 1; i <= 24; ++i) {
    t = 100.0 + 0.125 * i;
    progress.update(125 * i, "SR_LE 0.412");
  }
  const std::string log = out.str();
  EXPECT_EQ(log.find('\r'), std::string::npos);
  EXPECT_EQ(std::count(log.begin(), log.end(), '\n'), 6) << log;  // 3 s at two lines a second
  EXPECT_NE(log.find("run  500/10000 frames  5%  1000 frames/s  ETA 10s"), std::string::npos) << log;
  EXPECT_NE(log.find("run  3000/10000 frames  30%  1000 frames/s  ETA 7s  SR_LE 0.412\n"), std::string::npos)
      << log;

  t = 110.0;
  progress.update(10000, "SR_LE 0.5");  // 7000 frames in 7 s
  progress.finish();
  progress.finish();  // once only
  const std::string last = out.str().substr(log.size());
  EXPECT_EQ(last,
            "run  10000/10000 frames  100%  1000 frames/s  ETA 0s  SR_LE 0.5\n"
            "run  10000/10000 frames  done in 10.0s  1000 frames/s mean  SR_LE 0.5\n");
}

TEST(IoProgress, EtaFollowsASlowdownAndTerminalRedraws) {
  double t = 0;
  std::ostringstream out;
  Progress progress("train", 100000, out, [&] { return t; });
  progress.set_unit("steps");
  progress.set_terminal(true);
  t = 1;
  progress.update(2000);  // 2000 steps/s
  t = 2;
  progress.update(3000);  // 1000 steps/s in this window: smoothed to 1500
  const std::string s = out.str();
  EXPECT_EQ(s.find('\n'), std::string::npos);
  EXPECT_NE(s.find("\rtrain  2000/100000 steps  2%  2000 steps/s  ETA 49s"), std::string::npos) << s;
  EXPECT_NE(s.find("\rtrain  3000/100000 steps  3%  1500 steps/s  ETA 1m05s"), std::string::npos) << s;
  t = 4;
  progress.finish();
  EXPECT_EQ(out.str().substr(s.size()), "\rtrain  3000/100000 steps  done in 4.0s  750 steps/s mean\n");
}

TEST(IoProgress, UnknownTotalAndShortLines) {
  double t = 0;
  std::ostringstream out;
  Progress progress("bench", 0, out, [&] { return t; });
  t = 0.25;
  progress.update(10);
  EXPECT_TRUE(out.str().empty()) << "nothing before half a second";
  t = 2;
  progress.update(15);
  EXPECT_EQ(out.str(), "bench  15 frames  7.50 frames/s\n");
}

}  // namespace
}  // namespace strehl
