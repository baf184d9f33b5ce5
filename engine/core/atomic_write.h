// A file written whole or not at all: `write` fills PATH.tmp, which then replaces PATH, so a run cut
// mid-write (a crash, a device call's time limit) leaves the previous file, never a truncated one.
#pragma once
#include <filesystem>
#include <string>

namespace strehl {

template <class Write>
void write_atomically(const std::string& path, Write&& write) {
  const std::string tmp = path + ".tmp";
  write(tmp);
  std::filesystem::rename(tmp, path);
}

}  // namespace strehl
