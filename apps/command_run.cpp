// strehl run [CONFIG]: the loop of B environments, logging the Strehl per window. Controller "none"
// (open loop) or "linear" (calibrated at start, integrator with the delay line).
#include <filesystem>
#include <iostream>

#include "apps/cli_common.h"
#include "engine/ao_env.h"
#include "engine/calibration/calibration.h"
#include "engine/control/integrator.h"
#include "engine/core/csv_writer.h"
#include "engine/core/fits.h"
#include "engine/core/npy.h"
#include "engine/core/progress.h"

namespace strehl::cli {

namespace {

struct RunOptions {
  CommonOptions common;
  int frames = 0;
  int envs = 0;
  int window = 0;
  std::string controller;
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
  config.loop.frames = frames;
  const int envs = config.loop.envs, window = std::min(config.loop.window_frames, frames);
  std::string dir = options.common.out.empty() ? default_run_dir(config.name) : options.common.out;
  prepare_output_dir(dir);

  if (!options.controller.empty()) config.control.controller = options.controller;
  AoEnv env(ctx, config, envs);
  std::unique_ptr<Integrator> integrator;
  if (config.control.controller == "linear") {
    Calibration cal = calibrate_system(ctx, config, env.pupil(), env.hddm(), env.tip_tilt(), ctx.on_gpu() ? 256 : 16);
    std::cerr << "strehl: calibrated: " << cal.valid_actuators.size() << " of " << cal.candidate_actuators
              << " actuators, " << cal.command.kept_modes << " modes kept, condition number " << cal.command.condition_number
              << " (" << cal.imat_seconds << " s)\n";
    integrator = std::make_unique<Integrator>(ctx, config.control, cal.command, cal.basis, env.hddm().actuator_count(), envs);
  }
  JsonObject meta;
  meta.set("controller", config.control.controller)
      .set("frames", frames)
      .set("envs", envs)
      .set("window_frames", window)
      .set("pixel_size_m", env.pupil().pixel_size_m())
      .set("r0_m", config.atmosphere.r0_m)
      .set("L0_m", config.atmosphere.L0_m)
      .set("wavelength_um", config.science.wavelength_um)
      .set("photons_per_frame", env.wfs().photons())
      .set("psf_pixel_arcsec", env.science().pixel_arcsec())
      .set("psf_size_px", env.science().psf_size());
  write_run_files(dir, session, meta);
  std::cerr << "strehl: writing to " << dir << "\n";

  CsvWriter metrics(dir + "/metrics.csv", {"env", "seed", "frame", "r0_m", "magnitude", "sr_le", "sr_se_mean"});
  Progress progress("run", frames);
  for (int f = 1; f <= frames; ++f) {
    if (integrator) {
      env.step(integrator->hddm_commands(), integrator->tt_commands());
      integrator->update(env.wfs().measurement());
    } else {
      env.step(nullptr, nullptr);
    }
    bool window_end = f % window == 0 || f == frames;
    if (window_end) {
      auto le = env.science().long_exposure_strehl_host();
      auto se = env.science().mean_short_exposure_strehl_host();
      double le_mean = 0;
      for (int e = 0; e < envs; ++e) {
        metrics.row({csv_value(e), csv_value(config.loop.seed + e), csv_value(f), csv_value(config.atmosphere.r0_m),
                     csv_value(config.wfs.magnitude), csv_value(double(le[e])), csv_value(double(se[e]))});
        le_mean += le[e] / envs;
      }
      std::cerr << "\nframe " << f << ": SR_LE " << le_mean << " (mean of " << envs << " envs over "
                << env.science().long_exposure_frames() << " frames), SR_SE " << se[0] << " (env 0)\n";
      if (f != frames) env.science().reset_long_exposure();
    }
    progress.update(f);
  }
  progress.finish();

  // Final products: the last window's long-exposure PSF and the last residual OPD of every env.
  const int N = env.science().psf_size(), P = config.pupil.pixels;
  auto psf = env.science().centred_psf(0, true);
  write_npy(dir + "/psf_le.npy", psf.data(), {N, N});
  write_fits(dir + "/psf_le.fits", psf.data(), {N, N},
             {{"WAVELEN", config.science.wavelength_um, "science wavelength [um]"},
              {"PIXSCALE", env.science().pixel_arcsec(), "pixel scale [arcsec]"},
              {"NFRAMES", double(env.science().long_exposure_frames()), "frames summed"}});
  std::vector<float> residual(size_t(envs) * P * P);
  ctx.copy_to_host(residual.data(), env.residual_opd(), residual.size() * sizeof(float));
  write_npy(dir + "/residual_opd.npy", residual.data(), {envs, P, P});
  std::cerr << "strehl: wrote metrics.csv, psf_le.npy/.fits, residual_opd.npy to " << dir << "\n";
}

}  // namespace

void register_run(CLI::App& app) {
  auto options = std::make_shared<RunOptions>();
  auto* cmd = app.add_subcommand("run", "run the AO loop of B environments and log the Strehl per window");
  add_common_options(cmd, options->common, false, "run directory (default runs/<name>-<time>)");
  cmd->add_option("--frames", options->frames, "frames to run (default loop.frames; loop.frames_cpu on a CPU)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--envs", options->envs, "parallel environments (seeds seed .. seed + B - 1)")->check(CLI::PositiveNumber);
  cmd->add_option("--controller", options->controller, "none (open loop) or linear (default: control.controller)")
      ->check(CLI::IsMember({"none", "linear"}));
  cmd->add_option("--window", options->window, "frames per Strehl window (default loop.window_frames)")
      ->check(CLI::PositiveNumber);
  cmd->callback([options] { run_loop(*options); });
}

}  // namespace strehl::cli
