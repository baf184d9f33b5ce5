// One frame of the AO loop: the environment and the linear integrator (or no controller) in the
// order the integrator's delay needs. Delay >= 1: one AoEnv::step on the commands now on the mirrors,
// then the update. Delay 0 (reference): sense through C_{t-1}, update to C_t, and expose the science
// camera through C_t, so the correction of frame k's measurement already acts on frame k. With a
// CorrectionSource (the U-Net) its correction of the same exposure joins the update. On the GPU the
// update (U-Net inference, reconstruction GEMMs, integration, modal filter, delay line) replays as
// one CUDA graph, beside the environment's own frame graph.
#pragma once
#include "engine/ao_env.h"
#include "engine/control/correction_source.h"
#include "engine/control/integrator.h"
#include "engine/core/cuda_graph.h"
#include "engine/core/nvtx_range.h"

namespace strehl {

class ClosedLoop {
 public:
  ClosedLoop(AoEnv& env, Integrator* integrator, CorrectionSource* nonlinear = nullptr)
      : env_(env), integrator_(integrator), nonlinear_(nonlinear), update_graph_(env.context()) {}

  void set_use_graphs(bool enabled) {
    env_.set_use_graphs(enabled);
    update_graph_.set_enabled(enabled);
  }

  void step() {
    NvtxRange range("loop frame");
    if (!integrator_) {
      env_.step(nullptr, nullptr);
      return;
    }
    if (integrator_->delay_frames() == 0) {
      env_.sense(integrator_->hddm_commands(), integrator_->tt_commands());
      update();
      env_.expose_science(integrator_->hddm_commands(), integrator_->tt_commands());
      return;
    }
    env_.step(integrator_->hddm_commands(), integrator_->tt_commands());
    update();
  }

 private:
  void update() {
    NvtxRange range("controller update");
    update_graph_.run({env_.wfs().measurement(), env_.wfs().noisy_image()}, [&] {
      if (nonlinear_)  // the U-Net beside the linear product (integrator.h)
        integrator_->reconstruct(env_.wfs().measurement(), *nonlinear_, env_.wfs().noisy_image());
      else
        integrator_->reconstruct(env_.wfs().measurement());
      integrator_->integrate();
    });
  }
  AoEnv& env_;
  Integrator* integrator_;
  CorrectionSource* nonlinear_;
  CudaGraph update_graph_;
};

}  // namespace strehl
