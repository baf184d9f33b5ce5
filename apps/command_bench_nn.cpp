// strehl bench nn: the U-Net's training step at batch 32 (forward, L1-relative loss, backward, Adam)
// and its inference latency at batch 1 in eval mode with the paper's protocol (timed runs after a
// warm-up; median, mean, std, p99), each run timed with CUDA events; then the critical path's networks,
// U-Net (4 x 64 x 64) + SAC policy (10 x 40 x 40, deterministic action) at batch 1, eager and
// replayed as one CUDA graph. The training step runs in unet.math and unet.conv; the batch-1 runs as the loop's
// U-Net does (control.unet_math, control.unet_conv), on a copy of the same initial weights.
// A benchmark, never a test.
#include <algorithm>
#include <cmath>
#include <iostream>

#include "apps/bench_support.h"
#include "apps/cli_common.h"
#include "apps/version.h"
#include "engine/core/csv_writer.h"
#include "engine/core/cuda_graph.h"
#include "engine/core/env_switch.h"
#include "engine/core/gpu_clocks.h"
#include "engine/core/timer.h"
#include "nn/loss.h"
#include "nn/sac_policy.h"
#include "nn/unet.h"
#include "rl/unet_reconstructor.h"

namespace strehl::cli {

namespace {

struct BenchNnOptions {
  CommonOptions common;
  int runs = 0, warmup = 0, train_steps = 0;
};


void bench_nn(const BenchNnOptions& o) {
  Session s = open_session(o.common);
  const Context& ctx = *s.context;
  const bool gpu = ctx.on_gpu();
  const int runs = o.runs > 0 ? o.runs : (gpu ? 9000 : 20), warmup = o.warmup > 0 ? o.warmup : (gpu ? 1000 : 2);
  const int steps = o.train_steps > 0 ? o.train_steps : (gpu ? 200 : 3), B = s.config.unet.batch;
  const nn::UNetConfig config = unet_training_config(s.config.unet);
  const int px = 1 << config.levels;
  nn::ParameterSlab slab;
  nn::UNet net(slab, config);
  slab.allocate(ctx);
  slab.initialise(1);
  auto x = Buffer<float>::from_host(ctx, {B, 4, px, px}, uniform(size_t(B) * 4 * px * px, 1));
  auto y = Buffer<float>::from_host(ctx, {B, 1, px, px}, uniform(size_t(B) * px * px, 2));
  auto mask = Buffer<float>::from_host(ctx, {px, px}, std::vector<float>(size_t(px) * px, 1.f));
  Buffer<float> grad(ctx, {B, 1, px, px}), loss(ctx, {1});
  nn::AdamConfig adam;
  adam.learning_rate = s.config.unet.learning_rate;
  adam.beta1 = s.config.unet.adam_beta1;
  DeviceTimer timer(ctx);
  auto train_step = [&](int64_t step) {
    nn::ConstTensor out = net.forward(ctx, {x.data(), {B, 4, px, px}});
    nn::l1_relative_loss(ctx, out, {y.data(), out.dims}, mask.data(), loss.data(), grad.data());
    slab.zero_grad();
    net.backward(ctx, {grad.data(), out.dims});
    slab.adam_step(adam, step);
  };
  net.set_training(true);
  for (int i = 0; i < std::max(3, steps / 10); ++i) train_step(i + 1);
  std::vector<double> train_ms;
  for (int i = 0; i < steps; ++i) {
    timer.start();
    train_step(i + 100);
    train_ms.push_back(timer.stop_ms());
  }
  const Summary train = summarise(train_ms);

  nn::UNetConfig loop_config = config;
  set_loop_inference(loop_config, s.config.control);
  nn::ParameterSlab loop_slab;
  nn::UNet loop_net(loop_slab, loop_config);
  loop_slab.allocate(ctx);
  loop_slab.initialise(1);
  loop_net.set_training(false);
  loop_net.prepare_inference(ctx, px);
  auto one = Buffer<float>::from_host(ctx, {1, 4, px, px}, uniform(size_t(4) * px * px, 3));
  for (int i = 0; i < warmup; ++i) loop_net.forward(ctx, {one.data(), {1, 4, px, px}});
  std::vector<double> infer_us;
  for (int i = 0; i < runs; ++i) {
    timer.start();
    loop_net.forward(ctx, {one.data(), {1, 4, px, px}});
    infer_us.push_back(1e3 * timer.stop_ms());
  }
  const Summary infer = summarise(infer_us);

  // The critical path's networks at batch 1: U-Net then the policy's mean action, eager and as a graph.
  nn::GaussianPolicyConfig policy_config;
  policy_config.tf32 = loop_config.tf32;
  nn::ParameterSlab policy_slab;
  nn::GaussianPolicy policy(policy_slab, policy_config);
  policy_slab.allocate(ctx);
  policy_slab.initialise(2);
  const int G = policy_config.grid_px;
  const auto policy_mask = Buffer<float>::from_host(ctx, {G, G}, std::vector<float>(size_t(G) * G, 1.f));
  policy.set_mask(policy_mask.data());
  auto state = Buffer<float>::from_host(ctx, {1, 10, G, G}, uniform(size_t(10) * G * G, 4));
  auto critical_path = [&] {
    loop_net.forward(ctx, {one.data(), {1, 4, px, px}});
    policy.deterministic_action(ctx, {state.data(), {1, 10, G, G}});
  };
  auto time_path = [&](bool graph) {
    CudaGraph g(ctx);
    g.set_enabled(graph);
    for (int i = 0; i < warmup; ++i) g.run({}, critical_path);
    std::vector<double> us;
    for (int i = 0; i < runs; ++i) {
      timer.start();
      g.run({}, critical_path);
      us.push_back(1e3 * timer.stop_ms());
    }
    return summarise(us);
  };
  const Summary path_eager = time_path(false), path_graph = gpu ? time_path(true) : path_eager;
  std::printf("bench nn: U-Net width %d, %d levels (%lld parameters), training: %s %s convolutions, %s\n",
              config.base_width, config.levels, static_cast<long long>(slab.parameter_count()),
              s.config.unet.math.c_str(), s.config.unet.conv.c_str(), describe_device(ctx.device()).c_str());
  std::printf("  build: %s\n", strehl_version().c_str());
  if (gpu)
    std::printf("  clocks: %s\n  switches: %s\n", describe_gpu_clocks(ctx.device()).c_str(), describe_env_switches().c_str());
  std::printf("  training step, batch %d: median %.3f ms (%.0f samples/s), mean %.3f, std %.3f, p99 %.3f ms, %d steps\n", B,
              train.median, B * 1e3 / train.median, train.mean, train.std, train.p99, steps);
  std::printf("  batch 1 as in the loop: %s convolutions, %s\n", s.config.control.unet_math.c_str(),
              s.config.control.unet_conv_in_effect().c_str());
  std::printf("  inference, batch 1, eval, no graph: median %.1f us, mean %.1f, std %.1f, p99 %.1f us (%d runs after %d)\n",
              infer.median, infer.mean, infer.std, infer.p99, runs, warmup);
  for (const auto& [label, t] : {std::pair<const char*, const Summary&>{"eager", path_eager}, {"CUDA graph", path_graph}})
    if (gpu || label[0] == 'e')
        std::printf("  U-Net + policy, batch 1, %s: median %.1f us, mean %.1f, std %.1f, p99 %.1f us (%d runs after %d)\n",
                  label, t.median, t.mean, t.std, t.p99, runs, warmup);
  print_tuned_gemms();
  if (!o.common.out.empty()) {
    prepare_output_dir(o.common.out);
    CsvWriter csv(o.common.out + "/bench_nn.csv", {"figure", "device", "median", "mean", "std", "p99", "unit", "count"});
    const std::string training = "_" + s.config.unet.math + (s.config.unet.conv == "cudnn" ? "" : "_" + s.config.unet.conv);
    csv.row({"unet_train_step_batch" + std::to_string(B) + training, device_name(ctx.device()), csv_value(train.median),
             csv_value(train.mean), csv_value(train.std), csv_value(train.p99), "ms", csv_value(steps)});
    const std::string loop = "_" + s.config.control.unet_math + "_" + s.config.control.unet_conv_in_effect();
    csv.row({"unet_inference_batch1" + loop, device_name(ctx.device()), csv_value(infer.median), csv_value(infer.mean),
             csv_value(infer.std), csv_value(infer.p99), "us", csv_value(runs)});
    csv.row({"unet_policy_batch1_eager" + loop, device_name(ctx.device()), csv_value(path_eager.median), csv_value(path_eager.mean),
             csv_value(path_eager.std), csv_value(path_eager.p99), "us", csv_value(runs)});
    csv.row({"unet_policy_batch1_graph" + loop, device_name(ctx.device()), csv_value(path_graph.median), csv_value(path_graph.mean),
             csv_value(path_graph.std), csv_value(path_graph.p99), "us", csv_value(runs)});
  }
}

}  // namespace

void register_bench_nn(CLI::App* bench) {
  auto o = std::make_shared<BenchNnOptions>();
  auto* cmd = bench->add_subcommand("nn", "U-Net training step (batch 32), batch-1 U-Net and U-Net + policy latency");
  add_common_options(cmd, o->common, false, "directory for bench_nn.csv");
  cmd->add_option("--runs", o->runs, "timed inference runs (default 9000 on GPU)")->check(kPositive);
  cmd->add_option("--warmup", o->warmup, "untimed inference runs first (default 1000 on GPU)")->check(kPositive);
  cmd->add_option("--train-steps", o->train_steps, "timed training steps (default 200 on GPU)")->check(kPositive);
  cmd->callback([o] { bench_nn(*o); });
}

}  // namespace strehl::cli
