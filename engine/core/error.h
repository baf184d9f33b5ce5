// One exception type for every failure the user can act on, and the macro family that checks
// CUDA / cuFFT / cuBLAS return codes with the file, line and the call's text.
#pragma once
#include <sstream>
#include <stdexcept>
#include <string>

namespace strehl {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
};

[[noreturn]] void throw_call_error(const char* library, int code, const char* detail, const char* call,
                                   const char* file, int line);

// Builds a message from stream pieces: fail("r0_m = ", r0, " must be > 0").
template <class... Parts>
[[noreturn]] void fail(const Parts&... parts) {
  std::ostringstream s;
  (s << ... << parts);
  throw Error(s.str());
}

}  // namespace strehl

#define STREHL_REQUIRE(cond, ...)          \
  do {                                     \
    if (!(cond)) ::strehl::fail(__VA_ARGS__); \
  } while (0)
