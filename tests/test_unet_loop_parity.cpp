// The linear + U-Net loop on the GPU (small system, a narrow randomly initialised U-Net): the update
// replayed as a CUDA graph equals direct launches, and the GPU loop follows the CPU oracle. Skips
// without a GPU.
#include <filesystem>

#include "engine/control/closed_loop.h"
#include "engine/env_grid.h"
#include "nn/checkpoint.h"
#include "rl/unet_reconstructor.h"
#include "tests/test_inputs.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

TrainedUNet narrow_random_unet() {
  TrainedUNet t;
  t.net.base_width = 4;
  t.checkpoint = ::testing::TempDir() + "/strehl_loop_parity_unet.safetensors";
  auto ctx = testing::cpu_context();
  nn::ParameterSlab slab;
  nn::UNet net(slab, t.net);
  slab.allocate(*ctx);
  slab.initialise(5);
  nn::save_checkpoint(slab, t.checkpoint);
  t.input_scale = 1.0;
  t.input_max = 4.0;
  t.label_scale = 2.0;  // volts per unit of output: a small, stable non-linear term
  return t;
}

std::vector<float> unet_loop(const Context& ctx, const SystemConfig& c, const Calibration& cal, const TrainedUNet& t,
                             int frames, bool graphs, int envs = 2) {
  auto grid = expand_grid(c, envs, {});
  AoEnv env(ctx, c, conditions_of(grid));
  env.hddm().select(cal.valid_actuators);
  Integrator integrator(ctx, c.control, cal.command, cal.basis, env.hddm().actuator_count(), env.envs());
  UNetReconstructor unet(ctx, cal, env.wfs(), t, env.envs());
  ClosedLoop loop(env, &integrator, &unet);
  loop.set_use_graphs(graphs);
  for (int f = 0; f < frames; ++f) loop.step();
  std::vector<float> out = env.science().long_exposure_strehl_host();
  const auto commands = testing::download(ctx, integrator.hddm_commands(), size_t(env.envs()) * cal.valid_actuators.size());
  out.insert(out.end(), commands.begin(), commands.end());
  return out;
}

// The small system with control.unet_conv set to `conv`, and the narrow U-Net twice: as UNetConfig's
// defaults run it (cuDNN's convolutions) and as `conv` runs it.
struct FormulationCase {
  SystemConfig config;
  Calibration cal;
  TrainedUNet cudnn, other;
  // 30 frames of the loop with `other` (`cudnn` when asked), as unet_loop() returns them
  std::vector<float> run(const Context& ctx, bool graphs, int envs, bool with_cudnn = false) const {
    return unet_loop(ctx, config, cal, with_cudnn ? cudnn : other, 30, graphs, envs);
  }
};
FormulationCase formulation_case(const Context& cpu, const std::string& conv) {
  FormulationCase f{testing::small_config(), {}, narrow_random_unet(), {}};
  f.cal = testing::calibrate(cpu, f.config);
  f.other = f.cudnn;
  f.config.control.unet_conv = conv;
  set_loop_inference(f.other.net, f.config.control);
  return f;
}

TEST(UNetLoopParity, GraphReplayEqualsDirectLaunchesAndFollowsCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  SystemConfig c = testing::small_config();
  Calibration cal = testing::calibrate(*cpu, c);
  const TrainedUNet t = narrow_random_unet();
  for (int delay : {0, 2}) {
    c.control.delay_frames = delay;
    const auto graph = unet_loop(*gpu, c, cal, t, 30, true), direct = unet_loop(*gpu, c, cal, t, 30, false);
    EXPECT_EQ(graph, direct) << "delay " << delay;
    const auto oracle = unet_loop(*cpu, c, cal, t, 30, false);
    for (int e = 0; e < 2; ++e) EXPECT_NEAR(graph[e], oracle[e], 0.02 * oracle[e]) << "delay " << delay << ", env " << e;
  }
}

// One env (batch 1) with control.unet_conv: implicit, every U-Net level one kernel of ours: graph
// replays (the kernels' arrival counters reset in each) equal direct launches, which follow cuDNN's
// convolutions and the CPU.
TEST(UNetLoopParity, ImplicitUNetGraphReplayEqualsDirectLaunches) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  const FormulationCase f = formulation_case(*cpu, "implicit");
  ASSERT_TRUE(f.other.net.implicit);
  const auto graph = f.run(*gpu, true, 1), direct = f.run(*gpu, false, 1);
  EXPECT_EQ(graph, direct);
  const auto reference = f.run(*gpu, false, 1, true), oracle = f.run(*cpu, false, 1);
  EXPECT_NEAR(graph[0], reference[0], 1e-4 * reference[0]);
  EXPECT_NEAR(graph[0], oracle[0], 0.02 * oracle[0]);
}

// control.unet_conv: streamed (the deep levels' products by our weight-streaming kernel; faster than gemm
// in fp32 at batch 1 on an H100: profiling/results/critical_path_h100.md), one env and two: graph replays
// equal direct launches, which follow cuDNN's convolutions and the CPU.
TEST(UNetLoopParity, StreamedUNetGraphReplayEqualsDirectLaunches) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  const FormulationCase f = formulation_case(*cpu, "streamed");
  ASSERT_TRUE(f.other.net.streamed);
  for (int envs : {1, 2}) {
    const auto graph = f.run(*gpu, true, envs);
    EXPECT_EQ(graph, f.run(*gpu, false, envs)) << envs << " envs";
    const auto reference = f.run(*gpu, false, envs, true), oracle = f.run(*cpu, false, envs);
    for (int e = 0; e < envs; ++e) {
      EXPECT_NEAR(graph[e], reference[e], 1e-4 * reference[e]) << envs << " envs, env " << e;
      EXPECT_NEAR(graph[e], oracle[e], 0.02 * oracle[e]) << envs << " envs, env " << e;
    }
  }
}

}  // namespace
}  // namespace strehl
