// What may differ between the B environments of one batched run: the random seed (turbulence and
// noise), the Fried parameter and the guide-star magnitude. Everything else (geometry, wind, the
// sampling) is shared, because the batch shares its arrays and its extrusion schedule.
#pragma once
#include <cstdint>
#include <vector>

#include "engine/config/system_config.h"

namespace strehl {

struct EnvCondition {
  uint32_t seed = 0;
  double r0_m = 0.12;     // total r0 at 500 nm
  double magnitude = 9.0; // WFS guide star
};

// The house default: env e has seed loop.seed + e and the config's r0 and magnitude.
inline std::vector<EnvCondition> default_conditions(const SystemConfig& config, int envs) {
  std::vector<EnvCondition> out(envs > 0 ? envs : 0);
  for (int e = 0; e < envs; ++e) out[e] = {config.loop.seed + uint32_t(e), config.atmosphere.r0_m, config.wfs.magnitude};
  return out;
}

}  // namespace strehl
