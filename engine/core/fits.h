// FITS images through CFITSIO, for the arrays astronomers open in ds9 or astropy (PSFs, phase
// screens, matrices): 32-bit float data (BITPIX -32) with typed header cards. Host-side only.
#pragma once
#include <cstdint>
#include <string>
#include <type_traits>
#include <utility>
#include <variant>
#include <vector>

namespace strehl {

// One header card. Numbers written from integer types stay integers in the header; keys longer
// than 8 characters go out with the HIERARCH convention; "COMMENT" and "HISTORY" write free text.
struct FitsCard {
  std::string key;
  std::variant<double, int64_t, std::string> value;
  std::string comment;

  FitsCard(std::string key, std::string value, std::string comment = "")
      : key(std::move(key)), value(std::move(value)), comment(std::move(comment)) {}
  FitsCard(std::string key, const char* value, std::string comment = "")
      : FitsCard(std::move(key), std::string(value), std::move(comment)) {}
  template <class Number, std::enable_if_t<std::is_arithmetic_v<Number>, int> = 0>
  FitsCard(std::string key, Number value, std::string comment = "")
      : key(std::move(key)), comment(std::move(comment)) {
    if constexpr (std::is_integral_v<Number>)
      this->value = static_cast<int64_t>(value);
    else
      this->value = static_cast<double>(value);
  }
};

struct FitsImage {
  std::string path;             // where it was read from, for error messages
  std::vector<int64_t> shape;   // C order: shape.back() is NAXIS1
  std::vector<float> data;      // C order
  std::vector<FitsCard> cards;  // header cards except the structural ones, COMMENT and HISTORY

  const FitsCard* find(const std::string& key) const;  // nullptr when absent (key is case-insensitive)
  double number(const std::string& key) const;         // throws when absent or not a number
  std::string text(const std::string& key) const;      // throws when absent or not a string
};

// Writes a 2-D or 3-D float image (C order, so NAXIS1 = shape.back()), replacing any existing file.
// Throws strehl::Error with the file name and CFITSIO's status text.
void write_fits(const std::string& path, const float* data, const std::vector<int64_t>& shape,
                const std::vector<FitsCard>& cards = {});

// Reads the first image HDU with data (the primary, or the first image extension when the primary
// is empty), converted to float whatever its BITPIX; BSCALE/BZERO are applied by CFITSIO.
FitsImage read_fits(const std::string& path);

}  // namespace strehl
