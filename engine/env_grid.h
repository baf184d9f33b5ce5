// The layout of a batched experiment: every combination of the varied settings (r0, magnitude,
// gains) times S seeds, one environment each. The seed index runs fastest and every combination
// gets the same seeds (loop.seed + s), so the cases of a scan see identical turbulence and noise
// (common random numbers); without variations env e has seed loop.seed + e as everywhere else.
#pragma once
#include <string>
#include <vector>

#include "engine/config/system_config.h"
#include "engine/env_conditions.h"

namespace strehl {

struct Variation {
  std::string key;  // r0 | magnitude | gain | gain_hddm | gain_tt | gain_nl
  std::vector<double> values;
};

// "key=v1,v2,..." or "key=first:last:count" (count values, evenly spaced, both ends included).
// Throws naming the text, the key and what is allowed.
Variation parse_variation(const std::string& text);
// "v1,v2" or "a:b:n" alone (the value part of parse_variation).
std::vector<double> parse_values(const std::string& text, const std::string& what);

struct EnvSetting {
  EnvCondition condition;
  double gain_hddm = 0, gain_tt = 0;  // the integrator's gains (control.tt_gain_factor applies on top, in the integration)
  double gain_nl = 0;                 // of the U-Net correction
  int seed_index = 0;
  int case_index = 0;  // which combination of the non-gain variations (r0, magnitude)
};

// The most environments one batch takes (each holds its own screens, fields and camera images): a larger
// count is a typo, refused before anything is built.
constexpr int kMaxBatchEnvs = 16384;
std::vector<EnvSetting> expand_grid(const SystemConfig& config, int seeds, const std::vector<Variation>& variations);

std::vector<EnvCondition> conditions_of(const std::vector<EnvSetting>& settings);
// One gain of every setting, e.g. gains_of(grid, &EnvSetting::gain_hddm), for Integrator::set_gains.
std::vector<double> gains_of(const std::vector<EnvSetting>& settings, double EnvSetting::*gain);

}  // namespace strehl
