// What this binary is: the commit it was built from and its build flags, for `strehl --version` and the
// meta.json of every output folder (a result names the code that made it).
#pragma once
#include <string>

namespace strehl::cli {

// "strehl 37ac9f9e1d2c-dirty (Release, GNU 12.2.0, nvcc 13.0.88, CUDA archs 90-real 90-virtual)"
std::string strehl_version();

}  // namespace strehl::cli
