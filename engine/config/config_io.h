// Reading and writing SystemConfig as YAML. A file may name a `base:` file (relative to itself) whose
// values it overrides; `--set a.b=value` overrides come last. Every key is checked: an unknown key,
// a value of the wrong type or out of range is an Error naming the file, the key, the value and what
// is allowed.
#pragma once
#include <string>
#include <vector>

#include "engine/config/system_config.h"

namespace strehl {

// path empty: the built-in paper system (M = 9, r0 = 0.12 m). overrides: "key.path=value" strings.
SystemConfig load_config(const std::string& path, const std::vector<std::string>& overrides = {});
// The resolved config as YAML text (every field, including defaults).
std::string config_to_yaml(const SystemConfig& config);
void save_config(const SystemConfig& config, const std::string& path);

}  // namespace strehl
