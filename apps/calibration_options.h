// How a command that closes the loop gets its calibration: an explicit cache entry (--calibration),
// the cache folder keyed by the config hash (--cache, default $STREHL_CACHE or
// ~/.cache/strehl/calibration), or a fresh one every time (--no-cache).
#pragma once
#include <CLI/CLI.hpp>

#include <string>

#include "engine/ao_env.h"
#include "engine/calibration/calibration_cache.h"

namespace strehl::cli {

struct CalibrationOptions {
  std::string entry;
  std::string cache_root;
  bool no_cache = false;
};

void add_calibration_options(CLI::App* command, CalibrationOptions& options);
// The default cache root: $STREHL_CACHE, else $HOME/.cache/strehl/calibration, else .strehl-cache.
std::string default_cache_root();
// Calibrates env's system (or reuses the cache) and prints one line with the counts and conditioning.
CachedCalibration calibrate_env(const Context& ctx, const SystemConfig& config, AoEnv& env,
                                const CalibrationOptions& options);

}  // namespace strehl::cli
