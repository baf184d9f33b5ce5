#include "engine/ao_env.h"

namespace strehl {

AoEnv::AoEnv(const Context& ctx, const SystemConfig& config, int envs)
    : ctx_(ctx),
      config_(config),
      envs_(envs),
      pupil_(ctx, config.telescope, config.pupil.pixels),
      atmosphere_(ctx, config.atmosphere, envs, config.pupil.pixels, pupil_.pixel_size_m(), config.loop.frame_s,
                  config.loop.seed),
      hddm_(ctx, config.dm, pupil_),
      tip_tilt_(ctx, config.dm.tt_arcsec_per_volt, pupil_),
      wfs_(ctx, config.wfs, config.telescope, pupil_, envs, config.loop.frame_s, config.loop.seed),
      science_(ctx, config.science, pupil_, envs),
      turbulence_(ctx, {envs, config.pupil.pixels, config.pupil.pixels}),
      residual_(ctx, {envs, config.pupil.pixels, config.pupil.pixels}) {}

void AoEnv::step(const float* hddm_v, const float* tt_v) {
  atmosphere_.advance();
  turbulence_.fill_zero();
  atmosphere_.add_opd(turbulence_.data());
  residual_.copy_from(turbulence_);
  if (hddm_v) hddm_.add_opd(hddm_v, envs_, residual_.data());
  if (tt_v) tip_tilt_.add_opd(tt_v, envs_, residual_.data());
  wfs_.sense(residual_.data(), frame_, true);
  science_.expose(residual_.data());
  ++frame_;
}

}  // namespace strehl
