// Benchmark switches: STREHL_<NAME>=1 or =0 in the environment turns one of our GPU formulations on
// or off in the same binary (the other one runs instead), so that a benchmark times both on the same
// card in one call. A formulation not yet timed on a GPU stays off by default. Callers read theirs
// once per process.
#pragma once
#include <cstdlib>
#include <string>

namespace strehl {

inline bool env_switch(const char* variable, bool by_default) {
  const char* v = std::getenv(variable);
  if (v && std::string(v) == "0") return false;
  if (v && std::string(v) == "1") return true;
  return by_default;
}

}  // namespace strehl
