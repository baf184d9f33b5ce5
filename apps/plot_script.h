// PNG plots are drawn by small matplotlib scripts in profiling/plots/ that read a command's CSVs (the
// engine stays C++). A missing python3 or matplotlib costs the plot only: the CSVs are already written.
#pragma once
#include <string>
#include <vector>

namespace strehl::cli {

// Runs `python3 <source>/profiling/plots/<script> <args...>` with the first python3 that has matplotlib
// (source: $STREHL_SOURCE_DIR, else the source tree this binary was built from). Returns whether it succeeded; says why not on stderr.
bool draw_plot(const std::string& script, const std::vector<std::string>& args);

}  // namespace strehl::cli
