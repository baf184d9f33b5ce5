#include "apps/plot_script.h"

#include <cstdlib>
#include <filesystem>
#include <iostream>

namespace strehl::cli {

namespace {

std::string quoted(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

}  // namespace

bool draw_plot(const std::string& script, const std::vector<std::string>& args) {
  const char* env = std::getenv("STREHL_SOURCE_DIR");
  const std::string source = env && *env ? env : STREHL_SOURCE_DIR_DEFAULT;
  const std::string path = source + "/profiling/plots/" + script;
  if (!std::filesystem::exists(path)) {
    std::cerr << "strehl: no plot: " << path << " not found (set STREHL_SOURCE_DIR to the source tree)\n";
    return false;
  }
  // The first interpreter that has matplotlib: python3 on the PATH (maybe a virtualenv or pyenv), else
  // the system's, where Debian's python3-matplotlib lives.
  std::string python;
  for (const char* candidate : {"python3", "/usr/bin/python3"})
    if (std::system((std::string(candidate) + " -c 'import matplotlib' >/dev/null 2>&1").c_str()) == 0) {
      python = candidate;
      break;
    }
  if (python.empty()) {
    std::cerr << "strehl: no plot: no python3 with matplotlib (apt-get install python3-matplotlib); the CSVs are written\n";
    return false;
  }
  std::string command = python + " " + quoted(path);
  for (const std::string& a : args) command += " " + quoted(a);
  if (std::system(command.c_str()) != 0) {
    std::cerr << "strehl: no plot: '" << command << "' failed; the CSVs are written\n";
    return false;
  }
  return true;
}

}  // namespace strehl::cli
