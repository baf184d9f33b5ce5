// strehl run [CONFIG]: the loop of B environments, logging the Strehl per window. Controller "none"
// (open loop) or "linear" (calibrated at start or reused from the cache, integrator with the delay
// line). --vary lays out environments that differ in r0, magnitude or gain (see engine/env_grid.h).
#include <iostream>

#include "apps/batched_loop.h"

namespace strehl::cli {

namespace {

struct RunOptions {
  CommonOptions common;
  CalibrationOptions calibration;
  int frames = 0;
  int envs = 0;
  int window = 0;
  int settle = 0;
  std::string controller;
  std::vector<std::string> vary;
};

void run_loop(const RunOptions& options) {
  Session session = open_session(options.common);
  SystemConfig& config = session.config;
  const Context& ctx = *session.context;
  int frames = options.frames;
  if (frames == 0) {
    frames = ctx.on_gpu() ? config.loop.frames : config.loop.frames_cpu;
    if (!ctx.on_gpu())
      std::cerr << "strehl: on the CPU: running loop.frames_cpu = " << frames << " frames (not loop.frames = "
                << config.loop.frames << "); use --frames N for more\n";
  }
  if (options.envs > 0) config.loop.envs = options.envs;
  if (options.window > 0) config.loop.window_frames = options.window;
  if (!options.controller.empty()) config.control.controller = options.controller;
  config.loop.frames = frames;

  std::vector<Variation> variations;
  for (const std::string& v : options.vary) variations.push_back(parse_variation(v));
  LoopSpec spec;
  spec.controller = config.control.controller;
  spec.frames = frames;
  spec.window = std::min(config.loop.window_frames, frames);
  spec.settle = options.settle;
  spec.envs = expand_grid(config, config.loop.envs, variations);
  spec.calibration = options.calibration;
  spec.dir = options.common.out.empty() ? default_run_dir(config.name) : options.common.out;
  prepare_output_dir(spec.dir);
  JsonObject meta;
  std::string varied;
  for (const std::string& v : options.vary) varied += (varied.empty() ? "" : " ") + v;
  meta.set("vary", varied);
  run_batched_loop(session, spec, meta);
}

}  // namespace

void register_run(CLI::App& app) {
  auto options = std::make_shared<RunOptions>();
  auto* cmd = app.add_subcommand("run", "run the AO loop of B environments and log the Strehl per window");
  add_common_options(cmd, options->common, false, "run directory (default runs/<name>-<time>)");
  add_calibration_options(cmd, options->calibration);
  cmd->add_option("--frames", options->frames, "frames to run (default loop.frames; loop.frames_cpu on a CPU)")
      ->check(kPositive);
  cmd->add_option("--envs", options->envs, "seeds per case (seeds loop.seed .. loop.seed + N - 1; default loop.envs)")
      ->check(kPositive);
  cmd->add_option("--controller", options->controller,
                  "none (open loop), linear, unet or unet+linear (default: control.controller; unet needs control.unet)")
      ->check(CLI::IsMember({"none", "linear", "unet", "unet+linear"}));
  cmd->add_option("--window", options->window, "frames per Strehl window (default loop.window_frames)")
      ->check(kPositive);
  cmd->add_option("--settle", options->settle, "frames run before the first window, not logged")
      ->check(kNonNegative);
  cmd->add_option("--vary", options->vary,
                  "vary a setting across environments: r0|magnitude|gain|gain_hddm|gain_tt|gain_nl=v1,v2,... or =first:last:count "
                  "(repeatable; every combination gets --envs seeds)");
  cmd->callback([options] { run_loop(*options); });
}

}  // namespace strehl::cli
