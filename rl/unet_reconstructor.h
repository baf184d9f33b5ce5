// The U-Net as a reconstructor in the loop (SPEC.md section 4, "Use"): the WFS camera cropped and
// normalised as in training, the network in eval mode, its 64 x 64 output de-normalised and read
// at the valid actuators (v, volts on the HDDM grid), and c_nl = -split(v): the HDDM part
// modal-filtered, the TT part pzt2tt(v). The integrator adds g_nl c_nl.
#pragma once
#include <memory>
#include <string>

#include "engine/calibration/calibration.h"
#include "engine/calibration/grid_map.h"
#include "engine/config/system_config.h"
#include "engine/control/correction_source.h"
#include "engine/optics/pupil_crops.h"
#include "nn/unet.h"

namespace strehl {

// What a train-unet folder holds besides the weights: the network shape and the normalisation.
struct TrainedUNet {
  std::string checkpoint;     // unet_best.safetensors; empty: initialised weights (seed 1), for benchmarks only
  nn::UNetConfig net;
  double input_scale = 0, input_max = 0, label_scale = 0;
};
// Reads DIR/config.yaml (unet section) and DIR/meta.json; throws naming what is missing. The network's
// GPU convolutions run as `loop` says (control.unet_math, control.unet_conv; the training's own math
// does not carry over).
TrainedUNet read_trained_unet(const std::string& dir, const ControlConfig& loop = {});
// control.unet_math and control.unet_conv onto a network's configuration.
void set_loop_inference(nn::UNetConfig& net, const ControlConfig& loop);
// The network train-unet (and bench nn's training step) builds: the unet section's shape, math and
// conv, on `in_channels` input channels.
nn::UNetConfig unet_training_config(const UNetConfigSection& unet, int in_channels = 4);

// -split as a matrix ((n + 2) x n): -[F_hh ; pzt2tt], F_hh the HDDM block of the modal filter (the
// filter is block-diagonal, so [v; 0] keeps no TT part through it) and pzt2tt the TT equivalent of v.
Eigen::MatrixXd negative_split_matrix(const Calibration& calibration);

class UNetReconstructor : public CorrectionSource {
 public:
  UNetReconstructor(const Context& ctx, const Calibration& calibration, const PyramidWfs& wfs, const TrainedUNet& trained,
                    int envs);
  const float* correction(const float* camera) override;
  // midway after the U-Net's up.3 where the network is bf16, first (at the fork) in fp32 and tf32: measured so on an
  // H100 (forty-eighth session; engine/core/env_switch.h, STREHL_LINEAR_MIDWAY).
  const float* correction(const float* camera, const std::function<void()>& midway) override;

 private:
  const Context& ctx_;
  int envs_, actuators_;
  PupilCropGeometry crops_;
  GridMap grid_;
  float input_factor_, label_scale_;
  nn::ParameterSlab slab_;
  std::unique_ptr<nn::UNet> net_;
  Buffer<float> input_, v_, split_, correction_;  // split: (n + 2) x n row-major, -[F_hh; pzt2tt]
};

}  // namespace strehl
