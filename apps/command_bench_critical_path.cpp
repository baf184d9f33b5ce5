// strehl bench critical-path (experiment 8): the real loop's latency from camera image to command on
// the paper system, one environment: U-Net (4 x 64 x 64 crops of the WFS camera) and linear
// reconstruction, z, the SAC state, the policy's mean action, the action map, integration and the
// delay line (SacTraining::control()), with the paper's protocol: 9000 timed runs after 1000 warm-up,
// each after the frame's env step has finished (so launch latency counts), median, mean, std, p99;
// eager, and replayed as one CUDA graph. The networks are untrained (initialised weights): the work
// is the same as a trained one's. Math: control.unet_math and sac.math (fp32 or tf32). Also the build
// and the card. A benchmark, never a test.
#include <cstdio>
#include <optional>

#include "apps/bench_support.h"
#include "apps/bench_timeline.h"
#include "apps/calibration_options.h"
#include "apps/cli_common.h"
#include "apps/version.h"
#include "engine/core/csv_writer.h"
#include "engine/core/cuda_graph.h"
#include "engine/core/env_switch.h"
#include "engine/core/gpu_clocks.h"
#include "engine/core/nvtx_range.h"
#include "engine/core/timer.h"
#include "rl/sac_training.h"

namespace strehl::cli {

namespace {

struct BenchCriticalPathOptions {
  CommonOptions common;
  CalibrationOptions calibration;
  int runs = 0, warmup = 0;
  std::string timeline;  // --timeline DIR
};

void bench_critical_path(const BenchCriticalPathOptions& o) {
  BenchTimeline timeline(o.timeline);
  Session s = open_session(o.common);
  const Context& ctx = *s.context;
  const bool gpu = ctx.on_gpu();
  const int runs = o.runs > 0 ? o.runs : (gpu ? 9000 : 20), warmup = o.warmup > 0 ? o.warmup : (gpu ? 1000 : 2);
  SystemConfig& config = s.config;
  // unet+linear (the paper's path), or the U-Net alone where control.controller says unet: the path without the
  // linear product, which shows what that product costs the path
  if (config.control.controller != "unet") config.control.controller = "unet+linear";
  AoEnv env(ctx, config, {{config.loop.seed, config.atmosphere.r0_m, config.wfs.magnitude}});
  CachedCalibration cal = calibrate_env(ctx, config, env, o.calibration);
  TrainedUNet unet;  // untrained: no checkpoint
  unet.net.base_width = config.unet.base_width;
  unet.net.levels = config.unet.levels;
  set_loop_inference(unet.net, config.control);
  unet.input_scale = unet.input_max = unet.label_scale = 1.0;
  SacTrainingSpec spec;
  spec.agents = 1;
  spec.evaluate = true;  // the mean action, no replay, no updates
  spec.schedule = config.sac;
  SacTraining loop(env, cal.calibration, &unet, spec);
  DeviceTimer timer(ctx);
  auto time_control = [&](bool graph, int untimed, int timed) {
    CudaGraph g(ctx);
    g.set_enabled(graph && gpu);
    std::vector<double> us;
    for (int i = 0; i < untimed + timed; ++i) {
      loop.step_environment();
      ctx.synchronize();  // the camera image is ready: the latency starts here
      timer.start();
      {
        // profiling/ncu.sh critical-path: the timed runs only (the first warm-up runs time cuDNN's algorithms)
        std::optional<NvtxRange> r;
        if (i >= untimed) r.emplace("critical path");
        g.run({}, [&] { loop.control(); });
      }
      const double t = timer.stop_ms();
      if (i >= untimed) us.push_back(1e3 * t);
      loop.learn();
    }
    return summarise(us);
  };
  const Summary eager = time_control(false, warmup, runs);
  const Summary graph = gpu ? time_control(true, warmup, runs) : eager;
  std::printf("bench critical-path: camera image -> command (U-Net width %d, %d levels, %s, %s convolutions; %s; "
              "SAC policy width %d, %s), 1 env, %s\n", config.unet.base_width, config.unet.levels,
              config.control.unet_math.c_str(), config.control.unet_conv_in_effect().c_str(),
              config.control.controller == "unet" ? "no linear term (controller unet)" : "linear",
              config.sac.hidden, config.sac.math.c_str(), describe_device(ctx.device()).c_str());
  const std::string build = strehl_version();
  std::printf("  build: %s\n", build.c_str());
  const std::string clocks = gpu ? describe_gpu_clocks(ctx.device()) : "-";  // right after the timed runs
  if (gpu) std::printf("  clocks: %s\n  switches: %s\n", clocks.c_str(), describe_env_switches().c_str());
  for (const auto& [label, t] : {std::pair<const char*, const Summary&>{"eager", eager}, {"CUDA graph", graph}})
    if (gpu || label[0] == 'e')
      std::printf("  %s: median %.1f us, mean %.1f, std %.1f, p99 %.1f us (%d runs after %d)\n", label, t.median, t.mean,
                  t.std, t.p99, runs, warmup);
  print_tuned_gemms();
  if (!o.common.out.empty()) {
    prepare_output_dir(o.common.out);
    CsvWriter csv(o.common.out + "/bench_critical_path.csv",
                  {"figure", "device", "median", "mean", "std", "p99", "unit", "count", "build", "clocks"});
    for (const auto& [label, t] : {std::pair<const char*, const Summary&>{"eager", eager}, {"graph", graph}})
      if (gpu || label[0] == 'e')  // the CPU has no graphs
        csv.row({std::string("critical_path_") + label, device_name(ctx.device()), csv_value(t.median), csv_value(t.mean),
                 csv_value(t.std), csv_value(t.p99), "us", csv_value(runs), build, clocks});
  }
  // After the figures are out (a failing tracer loses none of them): 30 more frames, the path as a graph
  // of its own (run directly in the first, captured in the second, 10 untimed in all, then 20 in
  // "critical path" ranges); the env steps between the paths show too.
  timeline.record(ctx, "30 frames, the path as a CUDA graph", [&] { time_control(gpu, 10, 20); });
}

}  // namespace

void register_bench_critical_path(CLI::App* bench) {
  auto o = std::make_shared<BenchCriticalPathOptions>();
  auto* cmd = bench->add_subcommand("critical-path", "camera image -> command latency of U-Net + linear + policy + integrator");
  add_common_options(cmd, o->common, false, "directory for bench_critical_path.csv");
  add_calibration_options(cmd, o->calibration);
  cmd->add_option("--runs", o->runs, "timed frames (default 9000 on GPU)")->check(kPositive);
  cmd->add_option("--warmup", o->warmup, "untimed frames first (default 1000 on GPU)")->check(kPositive);
  add_timeline_option(cmd, o->timeline);
  cmd->callback([o] { bench_critical_path(*o); });
}

}  // namespace strehl::cli
