#include "apps/calibration_options.h"

#include <cstdlib>
#include <iostream>

namespace strehl::cli {

void add_calibration_options(CLI::App* command, CalibrationOptions& options) {
  command->add_option("--calibration", options.entry,
                      "use this calibration folder (from strehl calibrate); refused if built for another config");
  command->add_option("--cache", options.cache_root, "calibration cache folder (default: $STREHL_CACHE or "
                                                     "~/.cache/strehl/calibration)");
  command->add_flag("--no-cache", options.no_cache, "calibrate afresh and save nothing");
}

std::string default_cache_root() {
  if (const char* root = std::getenv("STREHL_CACHE"); root && *root) return root;
  if (const char* home = std::getenv("HOME"); home && *home) return std::string(home) + "/.cache/strehl/calibration";
  return ".strehl-cache";
}

CachedCalibration calibrate_env(const Context& ctx, const SystemConfig& config, AoEnv& env,
                                const CalibrationOptions& options) {
  CachedCalibration c;
  const int batch = ctx.on_gpu() ? 256 : 16;
  if (!options.entry.empty()) {
    c.calibration = load_calibration(options.entry, config, env.hddm());
    c.dir = options.entry;
    c.reused = true;
  } else {
    const std::string root = options.no_cache ? "" : (options.cache_root.empty() ? default_cache_root() : options.cache_root);
    c = calibrate_cached(ctx, config, env.pupil(), env.hddm(), env.tip_tilt(), batch, root);
  }
  const Calibration& cal = c.calibration;
  std::cerr << "strehl: calibration " << (c.reused ? "reused from " + c.dir : "measured")
            << (c.reused ? "" : " in " + std::to_string(cal.imat_seconds) + " s") << ": "
            << cal.valid_actuators.size() << " of " << cal.candidate_actuators << " actuators, "
            << cal.command.kept_modes << " modes kept, condition number " << cal.command.condition_number
            << (!c.reused && !c.dir.empty() ? "; saved to " + c.dir : "") << "\n";
  return c;
}

}  // namespace strehl::cli
