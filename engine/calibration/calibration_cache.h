// Calibration products on disk, so a run reuses the matrices of an earlier one. A cache entry is a
// folder <root>/<hash>, the hash being that of the config fields that change the calibration
// (telescope, pupil, WFS optics, DM, actuator threshold, filtered modes; not the turbulence, the
// noise, the flux, the gains or the loop). The entry holds key.yaml (those fields), calibration.json
// (counts and conditioning) and the arrays as .npy (float64 where reuse must be exact) plus FITS for
// the matrices. An entry whose key differs from the config is refused, never silently reused.
#pragma once
#include <string>

#include "engine/calibration/calibration.h"

namespace strehl {

// The calibration-relevant fields of a config, as YAML (defaults for every other field).
std::string calibration_key(const SystemConfig& config);
// 16 hex digits (FNV-1a 64) of calibration_key.
std::string calibration_hash(const SystemConfig& config);

void save_calibration(const std::string& dir, const Calibration& calibration, const SystemConfig& config);
// Reads the entry in dir and selects its valid actuators on hddm (which must hold the geometric
// candidates of this config). Throws, naming the first differing key line, when dir holds the
// calibration of another config, and names the missing file when the entry is incomplete.
Calibration load_calibration(const std::string& dir, const SystemConfig& config, DeformableMirror& hddm);

struct CachedCalibration {
  Calibration calibration;
  std::string dir;
  bool reused = false;
};

// The entry for this config under root when it exists (reused), else a fresh calibration saved
// there. root empty: always calibrate, save nothing.
CachedCalibration calibrate_cached(const Context& ctx, const SystemConfig& config, const Pupil& pupil,
                                   DeformableMirror& hddm, const TipTiltStage& tip_tilt, int batch,
                                   const std::string& root);

}  // namespace strehl
