// strehl bench sim: open-loop frames per second of the system (atmosphere, mirror OPD from a
// command vector, pyramid WFS with masked-pixel measurement, science PSF and Strehl) for several
// batch sizes, timed with CUDA events after a warm-up. A benchmark, never a test.
#include <functional>
#include <iostream>
#include <random>
#include <sstream>

#include "apps/cli_common.h"
#include "engine/ao_env.h"
#include "engine/core/csv_writer.h"
#include "engine/core/timer.h"

namespace strehl::cli {

namespace {

struct BenchOptions {
  CommonOptions common;
  std::string envs = "1,8,64";
  int frames = 0;
  int warmup = 0;
  bool no_graph = false;
  bool stages = false;
};

// Per-stage device time of a frame (each stage timed on its own over many frames, no graph).
void print_stage_times(const Context& ctx, AoEnv& env, const float* hddm, const float* tt, int frames) {
  DeviceTimer timer(ctx);
  auto time_stage = [&](const char* name, const std::function<void()>& stage) {
    stage();
    timer.start();
    for (int f = 0; f < frames; ++f) stage();
    double us = timer.stop_ms() * 1e3 / frames;
    std::printf("         %-34s %9.1f us/frame  %8.1f us/env\n", name, us, us / env.envs());
  };
  const int P = env.config().pupil.pixels;
  Buffer<float> opd(ctx, {env.envs(), P, P});
  opd.fill_zero();
  time_stage("atmosphere (advance + pupil read)", [&] {
    env.atmosphere().advance();
    env.atmosphere().add_opd(opd.data());
  });
  time_stage("mirrors (HDDM + TT OPD)", [&] {
    env.hddm().add_opd(hddm, env.envs(), opd.data());
    env.tip_tilt().add_opd(tt, env.envs(), opd.data());
  });
  time_stage("pyramid WFS (image, noise, signals)", [&] { env.wfs().sense(opd.data(), uint64_t(7), true); });
  time_stage("science camera (PSF, SE/LE Strehl)", [&] { env.science().expose(opd.data()); });
}

}  // namespace

std::vector<int> parse_batch_sizes(const std::string& text) {
  std::vector<int> out;
  std::stringstream s(text);
  for (std::string item; std::getline(s, item, ',');) {
    try {
      out.push_back(std::stoi(item));
    } catch (...) {
      fail("--envs '", text, "': '", item, "' is not an integer");
    }
    if (out.back() <= 0) fail("--envs '", text, "': batch sizes must be positive");
  }
  return out;
}

namespace {

void bench_sim(const BenchOptions& o) {
  Session s = open_session(o.common);
  const Context& ctx = *s.context;
  const int frames = o.frames > 0 ? o.frames : (ctx.on_gpu() ? 200 : 5);
  const int warmup = o.warmup > 0 ? o.warmup : (ctx.on_gpu() ? 20 : 1);
  std::unique_ptr<CsvWriter> csv;
  if (!o.common.out.empty()) {
    prepare_output_dir(o.common.out);
    csv = std::make_unique<CsvWriter>(o.common.out + "/bench_sim.csv",
                                      std::vector<std::string>{"system", "device", "envs", "frames", "ms_per_frame",
                                                               "frames_per_s", "env_frames_per_s"});
  }
  std::cout << "bench sim: " << s.config.name << " (wfs.propagation " << s.config.wfs.propagation
            << ", science.window_px " << s.config.science.window_px << ", "
            << (o.no_graph ? "no CUDA graph" : "CUDA graph") << "), " << describe_device(ctx.device()) << ", " << frames
            << " timed frames after " << warmup << " warm-up\n";
  std::cout << "  envs   ms/frame   frames/s   env-frames/s\n";
  for (int envs : parse_batch_sizes(o.envs)) {
    AoEnv env(ctx, s.config, envs);
    env.set_use_graphs(!o.no_graph);
    // Non-zero commands so that the mirror path does real work.
    std::mt19937 rng(1);
    std::normal_distribution<float> volts(0.f, 5.f);
    std::vector<float> hddm(size_t(envs) * env.hddm().actuator_count()), tt(size_t(envs) * 2);
    for (auto& v : hddm) v = volts(rng);
    for (auto& v : tt) v = volts(rng);
    auto d_hddm = Buffer<float>::from_host(ctx, {envs, env.hddm().actuator_count()}, hddm);
    auto d_tt = Buffer<float>::from_host(ctx, {envs, 2}, tt);
    for (int f = 0; f < warmup; ++f) env.step(d_hddm.data(), d_tt.data());
    DeviceTimer timer(ctx);
    timer.start();
    for (int f = 0; f < frames; ++f) env.step(d_hddm.data(), d_tt.data());
    double ms = timer.stop_ms() / frames;
    double fps = 1e3 / ms;
    std::printf("  %4d   %8.3f   %8.1f   %12.1f\n", envs, ms, fps, fps * envs);
    if (o.stages) print_stage_times(ctx, env, d_hddm.data(), d_tt.data(), frames);
    if (csv)
      csv->row({s.config.name, device_name(ctx.device()), csv_value(envs), csv_value(frames), csv_value(ms),
                csv_value(fps), csv_value(fps * envs)});
  }
}

}  // namespace

void register_bench(CLI::App& app) {
  auto* bench = app.add_subcommand("bench", "benchmarks (frames/s, timed with CUDA events on the GPU)");
  bench->require_subcommand(1);
  auto o = std::make_shared<BenchOptions>();
  auto* sim = bench->add_subcommand("sim", "open-loop frame of the system for several batch sizes");
  add_common_options(sim, o->common, false, "directory for bench_sim.csv");
  sim->add_option("--envs", o->envs, "comma-separated batch sizes");
  sim->add_option("--frames", o->frames, "timed frames per batch size (default 200 on GPU, 5 on CPU)")
      ->check(kPositive);
  sim->add_option("--warmup", o->warmup, "untimed frames first")->check(kPositive);
  sim->add_flag("--no-graph", o->no_graph, "launch kernel by kernel instead of replaying a CUDA graph");
  sim->add_flag("--stages", o->stages, "also time each stage of the frame on its own");
  sim->callback([o] { bench_sim(*o); });
  register_bench_loop(bench);
  register_bench_nn(bench);
  register_bench_sac(bench);
  register_bench_conv(bench);
  register_bench_critical_path(bench);
}

}  // namespace strehl::cli
