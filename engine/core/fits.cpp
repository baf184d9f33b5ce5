// write_fits / read_fits over CFITSIO. Every CFITSIO status is turned into a strehl::Error carrying
// the file name, the action, CFITSIO's status text and its error-message stack.
#include "engine/core/fits.h"

#include <fitsio.h>

#include <unistd.h>

#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "engine/core/error.h"

namespace strehl {
namespace {

void check(int status, const std::string& path, const char* action) {
  if (status == 0) return;
  char text[FLEN_STATUS];
  fits_get_errstatus(status, text);
  std::string stack;
  char line[FLEN_ERRMSG];
  while (fits_read_errmsg(line)) stack += std::string(stack.empty() ? "" : "; ") + line;
  fail("FITS ", path, ": ", action, " failed: ", text, " (CFITSIO status ", status, ")",
       stack.empty() ? "" : " [", stack, stack.empty() ? "" : "]");
}

// Closes on scope exit; during unwinding a close error must not hide the first one.
struct FitsFile {
  fitsfile* handle = nullptr;
  ~FitsFile() {
    int status = 0;
    if (handle) fits_close_file(handle, &status);
  }
};

std::string upper(std::string s) {
  for (char& c : s) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return s;
}

bool is_structural(const std::string& key) {
  static const char* const keys[] = {"SIMPLE", "BITPIX", "NAXIS", "EXTEND", "XTENSION", "PCOUNT",
                                     "GCOUNT", "END", "CONTINUE", "LONGSTRN", "BSCALE", "BZERO"};
  for (const char* k : keys)
    if (key == k) return true;
  return key.rfind("NAXIS", 0) == 0;  // NAXIS1, NAXIS2, ...
}

// Fewest significant digits (15..17) that read back to the same double: 0.1 stays "0.1".
int round_trip_digits(double v) {
  for (int digits = 15; digits < 17; ++digits) {
    char buf[40];
    std::snprintf(buf, sizeof(buf), "%.*g", digits, v);
    if (std::strtod(buf, nullptr) == v) return digits;
  }
  return 17;
}

void write_card(fitsfile* f, const std::string& path, const FitsCard& card) {
  const std::string key = upper(card.key);
  if (key.empty() || is_structural(key))
    fail("FITS ", path, ": header key '", card.key, "' is reserved for the file structure");
  int status = 0;
  const char* comment = card.comment.empty() ? nullptr : card.comment.c_str();
  if (const auto* s = std::get_if<std::string>(&card.value)) {
    if (key == "COMMENT") fits_write_comment(f, s->c_str(), &status);
    else if (key == "HISTORY") fits_write_history(f, s->c_str(), &status);
    else fits_update_key_longstr(f, key.c_str(), s->c_str(), comment, &status);  // CONTINUE past 68 chars
  } else if (const auto* i = std::get_if<int64_t>(&card.value)) {
    fits_update_key_lng(f, key.c_str(), static_cast<LONGLONG>(*i), comment, &status);
  } else {
    const double v = std::get<double>(card.value);
    if (!std::isfinite(v)) fail("FITS ", path, ": header key '", card.key, "' has non-finite value ", v);
    fits_update_key_dbl(f, key.c_str(), v, -round_trip_digits(v), comment, &status);
  }
  check(status, path, ("writing header key " + key).c_str());
}

// A card's value as text: strip the quotes and undo the '' escape of FITS strings.
FitsCard read_card(fitsfile* f, const std::string& path, const char* key, const char* value,
                   const char* comment) {
  int status = 0;
  char type = 'C';
  fits_get_keytype(const_cast<char*>(value), &type, &status);
  if (status) {  // no or unparsable value: keep it as raw text
    type = 'X';
    fits_clear_errmsg();
  }
  switch (type) {
    case 'C': {
      char* long_value = nullptr;
      status = 0;
      fits_read_key_longstr(f, key, &long_value, nullptr, &status);
      check(status, path, (std::string("reading header key ") + key).c_str());
      std::string s = long_value;
      fits_free_memory(long_value, &status);
      while (!s.empty() && s.back() == ' ') s.pop_back();  // trailing blanks are not significant
      return FitsCard(key, s, comment);
    }
    case 'L':
      return FitsCard(key, int64_t(value[0] == 'T'), comment);
    case 'I': {
      errno = 0;
      const long long v = std::strtoll(value, nullptr, 10);
      if (errno != ERANGE) return FitsCard(key, int64_t(v), comment);
      return FitsCard(key, std::strtod(value, nullptr), comment);
    }
    case 'F': {
      std::string v = value;
      for (char& c : v)
        if (c == 'D' || c == 'd') c = 'E';  // Fortran double exponent
      return FitsCard(key, std::strtod(v.c_str(), nullptr), comment);
    }
    default:
      return FitsCard(key, std::string(value), comment);
  }
}

}  // namespace

const FitsCard* FitsImage::find(const std::string& key) const {
  const std::string k = upper(key);
  for (const FitsCard& c : cards)
    if (c.key == k) return &c;
  return nullptr;
}

double FitsImage::number(const std::string& key) const {
  const FitsCard* c = find(key);
  if (!c) fail("FITS ", path, ": no header key '", key, "'");
  if (const auto* d = std::get_if<double>(&c->value)) return *d;
  if (const auto* i = std::get_if<int64_t>(&c->value)) return static_cast<double>(*i);
  fail("FITS ", path, ": header key '", key, "' is the string '", std::get<std::string>(c->value),
       "', not a number");
}

std::string FitsImage::text(const std::string& key) const {
  const FitsCard* c = find(key);
  if (!c) fail("FITS ", path, ": no header key '", key, "'");
  if (const auto* s = std::get_if<std::string>(&c->value)) return *s;
  fail("FITS ", path, ": header key '", key, "' is a number, not a string");
}

void write_fits(const std::string& path, const float* data, const std::vector<int64_t>& shape,
                const std::vector<FitsCard>& cards) {
  if (shape.size() != 2 && shape.size() != 3)
    fail("FITS ", path, ": write_fits takes a 2-D or 3-D shape, got rank ", shape.size());
  std::vector<LONGLONG> naxes(shape.rbegin(), shape.rend());  // NAXIS1 is the fastest (last) axis
  LONGLONG count = 1;
  for (int64_t d : shape) {
    if (d <= 0) fail("FITS ", path, ": dimension ", d, " must be > 0");
    count *= d;
  }
  // Overwrite by removing first, then create with the name taken literally: the "!name" clobber
  // form of fits_create_file would also parse brackets and parentheses in the path as CFITSIO syntax.
  if (::unlink(path.c_str()) != 0 && errno != ENOENT)
    fail("FITS ", path, ": cannot replace the existing file (", std::strerror(errno), ")");
  fits_clear_errmsg();
  FitsFile f;
  int status = 0;
  fits_create_diskfile(&f.handle, path.c_str(), &status);
  check(status, path, "creating the file");
  try {
    fits_create_imgll(f.handle, FLOAT_IMG, static_cast<int>(naxes.size()), naxes.data(), &status);
    check(status, path, "creating the image");
    for (const FitsCard& card : cards) write_card(f.handle, path, card);
    // CFITSIO converts into its own buffer; the input is not written to.
    fits_write_img(f.handle, TFLOAT, 1, count, const_cast<float*>(data), &status);
    check(status, path, "writing the data");
    fits_close_file(f.handle, &status);
    f.handle = nullptr;
    check(status, path, "closing the file");
  } catch (...) {
    int ignored = 0;
    if (f.handle) fits_delete_file(f.handle, &ignored);  // no half-written file left behind
    f.handle = nullptr;
    throw;
  }
}

FitsImage read_fits(const std::string& path) {
  fits_clear_errmsg();
  FitsImage out;
  out.path = path;
  FitsFile f;
  int status = 0;
  fits_open_diskfile(&f.handle, path.c_str(), READONLY, &status);  // name taken literally
  check(status, path, "opening the file");

  int naxis = 0, hdu_type = IMAGE_HDU;
  fits_get_img_dim(f.handle, &naxis, &status);
  check(status, path, "reading NAXIS");
  while (naxis == 0 || hdu_type != IMAGE_HDU) {  // empty primary: look for an image extension
    fits_movrel_hdu(f.handle, 1, &hdu_type, &status);
    if (status == END_OF_FILE) fail("FITS ", path, ": no image HDU with data in the file");
    check(status, path, "moving to the next HDU");
    if (hdu_type == IMAGE_HDU) fits_get_img_dim(f.handle, &naxis, &status);
  }
  std::vector<LONGLONG> naxes(static_cast<size_t>(naxis));
  fits_get_img_sizell(f.handle, naxis, naxes.data(), &status);
  check(status, path, "reading the image size");
  out.shape.assign(naxes.rbegin(), naxes.rend());
  LONGLONG count = 1;
  for (LONGLONG d : naxes) count *= d;
  out.data.resize(static_cast<size_t>(count));
  int any_null = 0;
  // nulval = nullptr: no null substitution, so NaN pixels come through as NaN.
  if (count > 0) fits_read_img(f.handle, TFLOAT, 1, count, nullptr, out.data.data(), &any_null, &status);
  check(status, path, "reading the data");

  int keys = 0;
  fits_get_hdrspace(f.handle, &keys, nullptr, &status);
  check(status, path, "reading the header");
  for (int i = 1; i <= keys; ++i) {
    char key[FLEN_KEYWORD], value[FLEN_VALUE], comment[FLEN_COMMENT];
    fits_read_keyn(f.handle, i, key, value, comment, &status);
    check(status, path, "reading the header");
    const std::string k = key;
    if (k.empty() || k == "COMMENT" || k == "HISTORY" || is_structural(k)) continue;
    out.cards.push_back(read_card(f.handle, path, key, value, comment));
  }
  return out;
}

}  // namespace strehl
