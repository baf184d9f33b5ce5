// strehl bench loop: the closed loop (frame + integrator update) against the open-loop frame of
// the same environments, for several batch sizes, plus the time of a fresh calibration (the
// push-pull interaction matrix alone and everything). Timed with CUDA events after a warm-up.
#include <chrono>
#include <iostream>

#include "apps/calibration_options.h"
#include "apps/cli_common.h"
#include "engine/control/closed_loop.h"
#include "engine/core/csv_writer.h"
#include "engine/core/timer.h"

namespace strehl::cli {

namespace {

struct BenchLoopOptions {
  CommonOptions common;
  std::string envs = "1,8,64";
  int frames = 0;
  int warmup = 0;
};

void bench_loop(const BenchLoopOptions& o) {
  Session s = open_session(o.common);
  const Context& ctx = *s.context;
  const int frames = o.frames > 0 ? o.frames : (ctx.on_gpu() ? 200 : 5);
  const int warmup = o.warmup > 0 ? o.warmup : (ctx.on_gpu() ? 20 : 1);
  std::unique_ptr<CsvWriter> csv;
  if (!o.common.out.empty()) {
    prepare_output_dir(o.common.out);
    csv = std::make_unique<CsvWriter>(o.common.out + "/bench_loop.csv",
                                      std::vector<std::string>{"system", "device", "envs", "frames", "open_ms_per_frame",
                                                               "closed_ms_per_frame", "overhead", "closed_env_frames_per_s"});
  }
  // A fresh calibration, timed (the device is warm after the first, so time the second).
  double imat_s = 0, calibration_s = 0;
  Calibration calibration;
  for (int pass = 0; pass < 2; ++pass) {
    Pupil pupil(ctx, s.config.telescope, s.config.pupil.pixels);
    DeformableMirror hddm(ctx, s.config.dm, pupil);
    TipTiltStage tip_tilt(ctx, s.config.dm.tt_arcsec_per_volt, pupil);
    const auto start = std::chrono::steady_clock::now();
    calibration = calibrate_system(ctx, s.config, pupil, hddm, tip_tilt, ctx.on_gpu() ? 256 : 16);
    calibration_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    imat_s = calibration.imat_seconds;
    if (!ctx.on_gpu()) break;  // minutes on a CPU: once is enough
  }
  std::cout << "bench loop: " << s.config.name << ", " << describe_device(ctx.device()) << "\n"
            << "  calibration: interaction matrix " << imat_s << " s (" << calibration.candidate_actuators + 2
            << " push-pulls), all (threshold, Btt, cmat, projectors) " << calibration_s << " s\n"
            << "  " << frames << " timed frames after " << warmup << " warm-up, CUDA graph for the frame\n"
            << "  envs   open ms/frame   closed ms/frame   overhead   closed env-frames/s\n";
  for (int envs : parse_batch_sizes(o.envs)) {
    AoEnv env(ctx, s.config, envs);
    env.hddm().select(calibration.valid_actuators);
    Integrator integrator(ctx, s.config.control, calibration.command, calibration.basis, env.hddm().actuator_count(),
                          envs);
    ClosedLoop loop(env, &integrator);
    for (int f = 0; f < warmup; ++f) loop.step();  // the loop runs: commands are realistic
    DeviceTimer timer(ctx);
    timer.start();
    for (int f = 0; f < frames; ++f) env.step(integrator.hddm_commands(), integrator.tt_commands());
    const double open_ms = timer.stop_ms() / frames;
    timer.start();
    for (int f = 0; f < frames; ++f) loop.step();
    const double closed_ms = timer.stop_ms() / frames;
    const double overhead = closed_ms / open_ms - 1;
    std::printf("  %4d   %13.3f   %15.3f   %7.1f%%   %19.1f\n", envs, open_ms, closed_ms, 100 * overhead,
                1e3 * envs / closed_ms);
    if (csv)
      csv->row({s.config.name, device_name(ctx.device()), csv_value(envs), csv_value(frames), csv_value(open_ms),
                csv_value(closed_ms), csv_value(overhead), csv_value(1e3 * envs / closed_ms)});
  }
}

}  // namespace

void register_bench_loop(CLI::App* bench) {
  auto o = std::make_shared<BenchLoopOptions>();
  auto* cmd = bench->add_subcommand("loop", "closed loop vs open-loop frame for several batch sizes; calibration time");
  add_common_options(cmd, o->common, false, "directory for bench_loop.csv");
  cmd->add_option("--envs", o->envs, "comma-separated batch sizes");
  cmd->add_option("--frames", o->frames, "timed frames per batch size (default 200 on GPU, 5 on CPU)")
      ->check(kPositive);
  cmd->add_option("--warmup", o->warmup, "untimed closed-loop frames first")->check(kPositive);
  cmd->callback([o] { bench_loop(*o); });
}

}  // namespace strehl::cli
