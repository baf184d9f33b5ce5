#include "engine/ao_env.h"

#include "kernels/counter.h"

namespace strehl {

namespace {
std::vector<uint32_t> seeds_of(const std::vector<EnvCondition>& conditions) {
  std::vector<uint32_t> seeds;
  for (const EnvCondition& c : conditions) seeds.push_back(c.seed);
  return seeds;
}
}  // namespace

AoEnv::AoEnv(const Context& ctx, const SystemConfig& config, int envs)
    : AoEnv(ctx, config, default_conditions(config, envs)) {}

AoEnv::AoEnv(const Context& ctx, const SystemConfig& config, const std::vector<EnvCondition>& conditions)
    : ctx_(ctx),
      config_(config),
      envs_(int(conditions.size())),
      conditions_(conditions),
      pupil_(ctx, config.telescope, config.pupil.pixels),
      atmosphere_(ctx, config.atmosphere, envs_, config.pupil.pixels, pupil_.pixel_size_m(), config.loop.frame_s,
                  seeds_of(conditions)),
      hddm_(ctx, config.dm, pupil_),
      tip_tilt_(ctx, config.dm.tt_arcsec_per_volt, pupil_),
      wfs_(ctx, config.wfs, config.telescope, pupil_, envs_, config.loop.frame_s, seeds_of(conditions)),
      science_(ctx, config.science, pupil_, envs_),
      turbulence_(ctx, {envs_, config.pupil.pixels, config.pupil.pixels}),
      residual_(ctx, {envs_, config.pupil.pixels, config.pupil.pixels}),
      frame_on_device_(Buffer<uint64_t>::zeros(ctx, {1})),
      graph_(ctx),
      sense_graph_(ctx),
      science_graph_(ctx) {
  std::vector<double> r0, photons;
  for (const EnvCondition& c : conditions) {
    r0.push_back(c.r0_m);
    WfsConfig wfs = config.wfs;
    wfs.magnitude = c.magnitude;
    photons.push_back(photons_per_frame(wfs, config.telescope, config.loop.frame_s));
  }
  atmosphere_.set_env_r0(r0);
  wfs_.set_photons(photons);
}

void AoEnv::move_atmosphere() {
  atmosphere_.advance();
  turbulence_.fill_zero();
  atmosphere_.add_opd(turbulence_.data());
}

void AoEnv::build_residual(const float* hddm_v, const float* tt_v) {
  residual_.copy_from(turbulence_);
  if (hddm_v) hddm_.add_opd(hddm_v, envs_, residual_.data());
  if (tt_v) tip_tilt_.add_opd(tt_v, envs_, residual_.data());
}

void AoEnv::step(const float* hddm_v, const float* tt_v) {
  move_atmosphere();
  // The atmosphere stays outside the graph: how many lines it extrudes varies from frame to frame.
  graph_.run({hddm_v, tt_v}, [&] {
    build_residual(hddm_v, tt_v);
    wfs_.sense_at_device_frame(residual_.data(), frame_on_device_.data(), true);
    science_.expose(residual_.data());
    increment_counter(ctx_, frame_on_device_.data());
  });
  ++frame_;
}

void AoEnv::skip_frames(int64_t frames) {
  STREHL_REQUIRE(frames >= 0, "AoEnv::skip_frames: ", frames, " frames");
  for (int64_t f = 0; f < frames; ++f) atmosphere_.advance();
  add_to_counter(ctx_, frame_on_device_.data(), uint64_t(frames));
  frame_ += uint64_t(frames);
}

void AoEnv::sense(const float* hddm_v, const float* tt_v) {
  move_atmosphere();
  sense_graph_.run({hddm_v, tt_v}, [&] {
    build_residual(hddm_v, tt_v);
    wfs_.sense_at_device_frame(residual_.data(), frame_on_device_.data(), true);
    increment_counter(ctx_, frame_on_device_.data());
  });
}

void AoEnv::expose_science(const float* hddm_v, const float* tt_v) {
  science_graph_.run({hddm_v, tt_v}, [&] {
    build_residual(hddm_v, tt_v);
    science_.expose(residual_.data());
  });
  ++frame_;
}

}  // namespace strehl
