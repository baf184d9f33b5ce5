// The batched AO environment: B copies of the system (atmosphere, pupil, HDDM, TT stage, pyramid WFS,
// science camera) stepped together on one device. It steps on the commands it is given and exposes
// device views of what the sensors saw; controllers above it decide the commands (DESIGN.md).
#pragma once
#include <memory>

#include "engine/atmosphere/atmosphere.h"
#include "engine/core/cuda_graph.h"
#include "engine/config/system_config.h"
#include "engine/env_conditions.h"
#include "engine/optics/deformable_mirror.h"
#include "engine/optics/pupil.h"
#include "engine/optics/pyramid_wfs.h"
#include "engine/optics/science_camera.h"
#include "engine/optics/tip_tilt_stage.h"

namespace strehl {

class AoEnv {
 public:
  // Environments with seeds loop.seed + e and the config's r0 and magnitude.
  AoEnv(const Context& ctx, const SystemConfig& config, int envs);
  // One environment per condition (seed, r0, magnitude).
  AoEnv(const Context& ctx, const SystemConfig& config, const std::vector<EnvCondition>& conditions);

  // One frame, in COMPASS order: move the atmosphere; residual = turbulence + mirror shapes of the
  // commands now on the mirrors; WFS exposure and measurement; science exposure and Strehl.
  // hddm_v (envs x hddm_actuators) and tt_v (envs x 2) are device arrays in volts, or nullptr for none.
  void step(const float* hddm_v, const float* tt_v);
  // The same frame in two halves, for a controller that acts before the science exposure (the
  // zero-delay reference): sense() moves the atmosphere and takes the WFS exposure through the
  // commands given; expose_science() rebuilds the residual with (possibly new) commands and exposes
  // the science camera. sense + expose_science with the same commands equals step.
  void sense(const float* hddm_v, const float* tt_v);
  void expose_science(const float* hddm_v, const float* tt_v);

  // The environment `frames` frames on without sensing or exposing: the atmosphere moves and the WFS
  // noise key advances as step() would move them, so the next step() sees the turbulence and noise
  // of frame frame() + frames + 1 of an uninterrupted run (a resumed training run continues them).
  void skip_frames(int64_t frames);

  // On the GPU everything after the atmosphere is replayed as one CUDA graph (default on).
  void set_use_graphs(bool enabled) {
    graph_.set_enabled(enabled);
    sense_graph_.set_enabled(enabled);
    science_graph_.set_enabled(enabled);
  }

  int envs() const { return envs_; }
  const std::vector<EnvCondition>& conditions() const { return conditions_; }
  uint64_t frame() const { return frame_; }
  const SystemConfig& config() const { return config_; }
  const Context& context() const { return ctx_; }
  const Pupil& pupil() const { return pupil_; }
  Atmosphere& atmosphere() { return atmosphere_; }
  DeformableMirror& hddm() { return hddm_; }
  const TipTiltStage& tip_tilt() const { return tip_tilt_; }
  PyramidWfs& wfs() { return wfs_; }
  ScienceCamera& science() { return science_; }
  const float* turbulence_opd() const { return turbulence_.data(); }  // envs x P x P, um
  const float* residual_opd() const { return residual_.data(); }      // envs x P x P, um

 private:
  void move_atmosphere();
  void build_residual(const float* hddm_v, const float* tt_v);  // residual = turbulence + mirrors
  const Context& ctx_;
  SystemConfig config_;
  int envs_;
  std::vector<EnvCondition> conditions_;
  uint64_t frame_ = 0;
  Pupil pupil_;
  Atmosphere atmosphere_;
  DeformableMirror hddm_;
  TipTiltStage tip_tilt_;
  PyramidWfs wfs_;
  ScienceCamera science_;
  Buffer<float> turbulence_, residual_;
  Buffer<uint64_t> frame_on_device_;  // noise key of the WFS, advanced inside the graph
  CudaGraph graph_, sense_graph_, science_graph_;
};

}  // namespace strehl
