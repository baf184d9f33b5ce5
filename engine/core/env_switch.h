// Benchmark switches: STREHL_<NAME>=0 in the environment turns one of our GPU formulations off in the
// same binary (the previous one runs instead), so that a benchmark times both on the same card in one
// call. Callers read theirs once per process.
#pragma once
#include <cstdlib>
#include <string>

namespace strehl {

inline bool env_switch_on(const char* variable) {
  const char* v = std::getenv(variable);
  return !(v && std::string(v) == "0");
}

}  // namespace strehl
