// strehl bench sac: one full SAC update (critic, actor, alpha, target) at the config's batch (256) on
// the paper's networks and 40 x 40 grid, timed with CUDA events after a warm-up (median, mean, std,
// p99; `--set sac.math=tf32` for TF32 convolutions), then one training frame of the real loop (env
// step + reconstruction + act + store + update, rl/sac_training.h) on the config's system.
// A benchmark, never a test.
#include <chrono>
#include <iostream>

#include "apps/bench_support.h"
#include "apps/bench_timeline.h"
#include "apps/calibration_options.h"
#include "apps/cli_common.h"
#include "apps/version.h"
#include "engine/core/csv_writer.h"
#include "engine/core/env_switch.h"
#include "engine/core/gpu_clocks.h"
#include "engine/core/timer.h"
#include "rl/sac_training.h"

namespace strehl::cli {

namespace {

struct BenchSacOptions {
  CommonOptions common;
  CalibrationOptions calibration;
  int runs = 0, warmup = 0, frames = 0, agents = 1;
  std::string timeline;  // --timeline DIR
};

void bench_sac(const BenchSacOptions& o) {
  BenchTimeline timeline(o.timeline);
  Session s = open_session(o.common);
  const Context& ctx = *s.context;
  const bool gpu = ctx.on_gpu();
  const SacConfigSection& sc = s.config.sac;
  const int runs = o.runs > 0 ? o.runs : (gpu ? 1000 : 3), warmup = o.warmup > 0 ? o.warmup : (gpu ? 50 : 1);
  const int B = sc.batch, G = 40, C = kSacStateChannels;
  // The update alone, on the paper's grid with a disc of valid actuators and random transitions.
  std::vector<float> mask(size_t(G) * G, 0.f);
  for (int y = 0; y < G; ++y)
    for (int x = 0; x < G; ++x) mask[y * G + x] = std::hypot(x - 19.5, y - 19.5) <= 20.0 ? 1.f : 0.f;
  const auto d_mask = Buffer<float>::from_host(ctx, {G, G}, mask);
  SacAgent agent(ctx, sac_agent_config(sc, 1), G, d_mask.data());
  const size_t state = size_t(B) * C * G * G, map = size_t(B) * G * G;
  const auto states = Buffer<float>::from_host(ctx, {B, C, G, G}, uniform(state, 1, -1, 1));
  const auto next = Buffer<float>::from_host(ctx, {B, C, G, G}, uniform(state, 2, -1, 1));
  const auto actions = Buffer<float>::from_host(ctx, {B, G, G}, uniform(map, 3, -1, 1));
  const auto rewards = Buffer<float>::from_host(ctx, {B, G, G}, uniform(map, 4, -0.1f, 0));
  const SacBatch batch{states.data(), actions.data(), rewards.data(), next.data(), B};
  DeviceTimer timer(ctx);
  for (int i = 0; i < warmup; ++i) agent.update(batch);
  std::vector<double> update_ms, enqueue_ms;
  for (int i = 0; i < runs; ++i) {
    timer.start();
    const auto host_start = std::chrono::steady_clock::now();
    agent.update(batch);
    enqueue_ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - host_start).count());
    update_ms.push_back(timer.stop_ms());
  }
  const Summary update = summarise(update_ms);
  std::printf("bench sac: networks of width %d (policy 3 conv layers, twin critics 2 each), %s convolutions, %s\n",
              sc.hidden, sc.math.c_str(), describe_device(ctx.device()).c_str());
  std::printf("  build: %s\n", strehl_version().c_str());
  if (ctx.on_gpu())
    std::printf("  clocks: %s\n  switches: %s\n", describe_gpu_clocks(ctx.device()).c_str(), describe_env_switches().c_str());
  std::printf("  SAC update, batch %d: median %.3f ms, mean %.3f, std %.3f, p99 %.3f ms (%d runs after %d)\n", B,
              update.median, update.mean, update.std, update.p99, runs, warmup);
  // The host's time to enqueue it (launches and library calls, no waiting): near the update's own
  // time, the host is what limits it, and a CUDA graph of the update is the cure.
  if (gpu) std::printf("  host enqueue of one update: median %.3f ms\n", summarise(enqueue_ms).median);

  // Where the update's time goes: each of its four steps timed on its own (same order, so the state
  // each step sees is the one it sees inside update()).
  const char* phase_names[4] = {"critic step", "actor step", "alpha step", "target step"};
  const char* phase_figures[4] = {"sac_critic_step", "sac_actor_step", "sac_alpha_step", "sac_target_step"};
  std::vector<double> phase_ms[4];
  for (int i = 0; i < std::min(runs, 200); ++i) {
    timer.start();
    agent.critic_step(batch);
    phase_ms[0].push_back(timer.stop_ms());
    timer.start();
    agent.actor_step(batch);
    phase_ms[1].push_back(timer.stop_ms());
    timer.start();
    agent.alpha_step();
    phase_ms[2].push_back(timer.stop_ms());
    timer.start();
    agent.target_step();
    phase_ms[3].push_back(timer.stop_ms());
  }
  std::printf("  its steps (median ms):");
  for (int k = 0; k < 4; ++k) std::printf(" %s %.3f%s", phase_names[k], summarise(phase_ms[k]).median, k < 3 ? "," : "\n");
  if (gpu) {  // which cuDNN algorithms the update's convolutions run (the target critics' are the critics')
    std::vector<const nn::Conv2d*> convs = agent.policy().convolutions();
    for (const nn::Conv2d* c : agent.critic().convolutions()) convs.push_back(c);
    for (const nn::Conv2d* c : convs) std::printf("  plan %s\n", c->describe_plan().c_str());
  }

  // One training frame of the real loop with `agents` agents (the replay ring kept small: its size
  // does not change a frame's work).
  SystemConfig config_small_ring = s.config;
  config_small_ring.sac.replay = std::min(sc.replay, 4 * B);
  std::vector<EnvCondition> conditions;
  for (int a = 0; a < o.agents; ++a)
    conditions.push_back({s.config.loop.seed + uint32_t(a), s.config.atmosphere.r0_m, s.config.wfs.magnitude});
  AoEnv env(ctx, s.config, conditions);
  CachedCalibration cal = calibrate_env(ctx, s.config, env, o.calibration);
  STREHL_REQUIRE(s.config.control.controller == "linear", "bench sac times the frame on the linear integrator's z (got "
                 "control.controller '", s.config.control.controller, "'); --set control.controller=linear");
  SacTrainingSpec spec;
  spec.agents = o.agents;
  spec.schedule = config_small_ring.sac;
  SacTraining training(env, cal.calibration, nullptr, spec);
  for (int f = 0; f < B + 3 + warmup; ++f) training.step();  // updates have started
  training.finish_updates();
  ctx.synchronize();
  const int frames = o.frames > 0 ? o.frames : (gpu ? 200 : 2);
  const auto start = std::chrono::steady_clock::now();
  for (int f = 0; f < frames; ++f) training.step();
  training.finish_updates();  // (sac.overlap_updates: the last frame's updates may still run)
  ctx.synchronize();
  const double frame_ms = 1e3 * std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() / frames;
  std::printf("  training frame (%d agent(s): env step + reconstruction + act + store + update): %.3f ms per frame, "
              "%d frames; 60k frames would take %.1f min\n", o.agents, frame_ms, frames, frame_ms * 60000 / 1e3 / 60);
  print_tuned_gemms();
  if (!o.common.out.empty()) {
    prepare_output_dir(o.common.out);
    CsvWriter csv(o.common.out + "/bench_sac.csv", {"figure", "device", "median", "mean", "std", "p99", "unit", "count"});
    csv.row({"sac_update_batch" + std::to_string(B) + "_" + sc.math, device_name(ctx.device()), csv_value(update.median),
             csv_value(update.mean), csv_value(update.std), csv_value(update.p99), "ms", csv_value(runs)});
    for (int k = 0; k < 4; ++k) {
      const Summary p = summarise(phase_ms[k]);
      csv.row({std::string(phase_figures[k]) + "_" + sc.math,
               device_name(ctx.device()), csv_value(p.median), csv_value(p.mean), csv_value(p.std), csv_value(p.p99), "ms",
               csv_value(int(phase_ms[k].size()))});
    }
    csv.row({"sac_training_frame_agents" + std::to_string(o.agents), device_name(ctx.device()), csv_value(frame_ms),
             csv_value(frame_ms), "", "", "ms", csv_value(frames)});
  }
  // After the figures are out: a failing tracer loses none of them.
  timeline.record(ctx, "5 training frames of " + std::to_string(o.agents) + " agent(s)", [&] {
    for (int f = 0; f < 5; ++f) training.step();
    training.finish_updates();
  });
}

}  // namespace

void register_bench_sac(CLI::App* bench) {
  auto o = std::make_shared<BenchSacOptions>();
  auto* cmd = bench->add_subcommand("sac", "one SAC update at batch 256 and one training frame");
  add_common_options(cmd, o->common, false, "directory for bench_sac.csv");
  add_calibration_options(cmd, o->calibration);
  cmd->add_option("--runs", o->runs, "timed updates (default 1000 on GPU)")->check(kPositive);
  cmd->add_option("--warmup", o->warmup, "untimed updates first (default 50 on GPU)")->check(kPositive);
  cmd->add_option("--frames", o->frames, "timed training frames (default 200 on GPU)")->check(kPositive);
  cmd->add_option("--agents", o->agents, "agents in the training frame (default 1)")->check(CLI::Range(1, 64));
  add_timeline_option(cmd, o->timeline);
  cmd->callback([o] { bench_sac(*o); });
}

}  // namespace strehl::cli
