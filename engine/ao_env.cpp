#include "engine/ao_env.h"

#include "kernels/counter.h"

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
      residual_(ctx, {envs, config.pupil.pixels, config.pupil.pixels}),
      frame_on_device_(Buffer<uint64_t>::zeros(ctx, {1})),
      graph_(ctx) {}

void AoEnv::step(const float* hddm_v, const float* tt_v) {
  atmosphere_.advance();
  turbulence_.fill_zero();
  atmosphere_.add_opd(turbulence_.data());
  // The atmosphere stays outside the graph: how many lines it extrudes varies from frame to frame.
  graph_.run(hddm_v, tt_v, [&] {
    residual_.copy_from(turbulence_);
    if (hddm_v) hddm_.add_opd(hddm_v, envs_, residual_.data());
    if (tt_v) tip_tilt_.add_opd(tt_v, envs_, residual_.data());
    wfs_.sense_at_device_frame(residual_.data(), frame_on_device_.data(), true);
    science_.expose(residual_.data());
    increment_counter(ctx_, frame_on_device_.data());
  });
  ++frame_;
}

}  // namespace strehl
