#include "rl/unet_reconstructor.h"

#include <yaml-cpp/yaml.h>

#include <filesystem>

#include "engine/config/config_io.h"
#include "engine/core/error.h"
#include "engine/core/gemm.h"
#include "nn/checkpoint.h"

namespace strehl {

void set_loop_inference(nn::UNetConfig& net, const ControlConfig& loop) {
  const std::string conv = loop.unet_conv_in_effect();
  net.gemm = conv == "gemm" || conv == "streamed" || conv == "implicit";
  if (loop.unet_math == "bf16" && !net.gemm)
    fail("control.unet_math: bf16 runs on the GEMM formulations only (control.unet_conv: auto, gemm, streamed or ",
         "implicit), not '", loop.unet_conv, "'");
  net.tf32 = loop.unet_math == "tf32";
  net.bf16 = loop.unet_math == "bf16";
  net.measured = conv == "measured";
  net.streamed = conv == "streamed";
  net.implicit = conv == "implicit";
  net.fused = loop.unet_fused;
}

nn::UNetConfig unet_training_config(const UNetConfigSection& unet, int in_channels) {
  nn::UNetConfig net;
  net.in_channels = in_channels;
  net.base_width = unet.base_width;
  net.levels = unet.levels;
  net.tf32 = unet.math == "tf32";
  net.gemm = unet.conv == "gemm";
  return net;
}

TrainedUNet read_trained_unet(const std::string& dir, const ControlConfig& loop) {
  TrainedUNet t;
  set_loop_inference(t.net, loop);
  t.checkpoint = dir + "/unet_best.safetensors";
  for (const char* file : {"/config.yaml", "/meta.json", "/unet_best.safetensors"})
    if (!std::filesystem::exists(dir + file))
      fail("U-Net folder '", dir, "': ", file + 1, " is missing (make it with strehl train-unet; set control.unet)");
  const SystemConfig trained = load_config(dir + "/config.yaml");
  t.net.base_width = trained.unet.base_width;
  t.net.levels = trained.unet.levels;
  YAML::Node meta = YAML::LoadFile(dir + "/meta.json");
  for (const char* key : {"input_scale", "input_max", "label_scale"})
    if (!meta[key]) fail(dir, "/meta.json: key '", key, "' is missing");
  t.input_scale = meta["input_scale"].as<double>();
  t.input_max = meta["input_max"].as<double>();
  t.label_scale = meta["label_scale"].as<double>();
  return t;
}

Eigen::MatrixXd negative_split_matrix(const Calibration& calibration) {
  const int n = int(calibration.valid_actuators.size());
  const Eigen::MatrixXd filter = modal_filter_matrix(calibration.command, calibration.basis);
  Eigen::MatrixXd split(n + 2, n);
  split << filter.topLeftCorner(n, n), calibration.tt_projectors.pzt2tt;
  return -split;
}

UNetReconstructor::UNetReconstructor(const Context& ctx, const Calibration& calibration, const PyramidWfs& wfs,
                                     const TrainedUNet& trained, int envs)
    : ctx_(ctx),
      envs_(envs),
      actuators_(int(calibration.valid_actuators.size())),
      crops_(pupil_crop_geometry(wfs, 4, 1 << trained.net.levels)),
      grid_(ctx, calibration.vdm, 1 << trained.net.levels),
      input_factor_(float(trained.input_scale / trained.input_max)),
      label_scale_(float(trained.label_scale)) {
  net_ = std::make_unique<nn::UNet>(slab_, trained.net);
  slab_.allocate(ctx);
  if (trained.checkpoint.empty())
    slab_.initialise(1);  // a benchmark's untrained network: the same work as a trained one
  else
    nn::load_checkpoint(slab_, trained.checkpoint);
  net_->set_training(false);
  net_->prepare_inference(ctx, envs == 1 ? crops_.out_px : 0);  // the implicit levels run at batch 1
  const int n = actuators_, total = n + 2, px = crops_.out_px;
  const Eigen::MatrixXd split = negative_split_matrix(calibration);
  split_ = Buffer<float>::from_host(ctx, {total, n}, row_major_floats(split));
  input_ = Buffer<float>(ctx, {envs, 4, px, px});
  v_ = Buffer<float>(ctx, {envs, n});
  correction_ = Buffer<float>(ctx, {envs, total});
}

const float* UNetReconstructor::correction(const float* camera) { return correction(camera, {}); }

const float* UNetReconstructor::correction(const float* camera, const std::function<void()>& midway) {
  const int px = crops_.out_px, n = actuators_, total = n + 2;
  const bool after_deep_levels = midway && net_->config().bf16;
  if (midway && !after_deep_levels) midway();
  extract_pupil_crops(ctx_, crops_, camera, envs_, input_factor_, input_.data());
  nn::ConstTensor out = net_->forward(ctx_, {input_.data(), {envs_, 4, px, px}},
                                      after_deep_levels ? midway : std::function<void()>{});
  grid_.gather(out.data, envs_, v_.data());
  // c_nl = split (label_scale v), one GEMM for all envs: (n + 2) x n times n x envs.
  gemm_row_major(ctx_, total, envs_, n, label_scale_, split_.data(), v_.data(), n, 0.0f, correction_.data(), total);
  return correction_.data();
}

}  // namespace strehl
