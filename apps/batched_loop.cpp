#include "apps/batched_loop.h"

#include <chrono>
#include <iostream>
#include <memory>

#include "engine/control/closed_loop.h"
#include "engine/core/csv_writer.h"
#include "engine/core/fits.h"
#include "engine/core/npy.h"
#include "engine/core/progress.h"
#include "rl/unet_reconstructor.h"

namespace strehl::cli {

namespace {

void write_products(const std::string& dir, const SystemConfig& config, AoEnv& env) {
  const int N = env.science().psf_size(), P = config.pupil.pixels, envs = env.envs();
  auto psf = env.science().centred_psf(0, true);
  write_npy(dir + "/psf_le.npy", psf.data(), {N, N});
  write_fits(dir + "/psf_le.fits", psf.data(), {N, N},
             {{"WAVELEN", config.science.wavelength_um, "science wavelength [um]"},
              {"PIXSCALE", env.science().pixel_arcsec(), "pixel scale [arcsec]"},
              {"NFRAMES", double(env.science().long_exposure_frames()), "frames summed"}});
  std::vector<float> residual(size_t(envs) * P * P);
  env.context().copy_to_host(residual.data(), env.residual_opd(), residual.size() * sizeof(float));
  write_npy(dir + "/residual_opd.npy", residual.data(), {envs, P, P});
}

}  // namespace

LoopOutcome run_batched_loop(Session& session, const LoopSpec& spec, JsonObject meta) {
  const SystemConfig& config = session.config;
  const Context& ctx = *session.context;
  STREHL_REQUIRE(!spec.envs.empty(), "the loop needs at least one environment");
  const bool uses_unet = spec.controller == "unet" || spec.controller == "unet+linear";
  STREHL_REQUIRE(spec.controller == "none" || spec.controller == "linear" || uses_unet, "controller '", spec.controller,
                 "' is not one of: none, linear, unet, unet+linear");
  const int envs = int(spec.envs.size());
  AoEnv env(ctx, config, conditions_of(spec.envs));
  std::unique_ptr<Integrator> integrator;
  std::unique_ptr<UNetReconstructor> unet;
  if (spec.controller != "none") {
    CachedCalibration cal = calibrate_env(ctx, config, env, spec.calibration);
    integrator = std::make_unique<Integrator>(ctx, config.control, cal.calibration.command, cal.calibration.basis,
                                              env.hddm().actuator_count(), envs);
    integrator->set_gains(gains_of(spec.envs, &EnvSetting::gain_hddm), gains_of(spec.envs, &EnvSetting::gain_tt));
    integrator->set_nonlinear_gains(gains_of(spec.envs, &EnvSetting::gain_nl));
    integrator->set_linear_enabled(spec.controller != "unet");
    if (uses_unet) {
      STREHL_REQUIRE(!config.control.unet.empty(), "controller '", spec.controller,
                     "' needs control.unet: the folder of a strehl train-unet run (--set control.unet=DIR)");
      unet = std::make_unique<UNetReconstructor>(ctx, cal.calibration, env.wfs(), read_trained_unet(config.control.unet, config.control),
                                                 envs);
      meta.set("unet", config.control.unet);
    }
    meta.set("calibration", cal.dir.empty() ? std::string("(not cached)") : cal.dir)
        .set("valid_actuators", env.hddm().actuator_count())
        .set("condition_number", cal.calibration.command.condition_number);
  }
  ClosedLoop loop(env, integrator.get(), unet.get());
  meta.set("controller", spec.controller)
      .set("frames", spec.frames)
      .set("settle_frames", spec.settle)
      .set("envs", envs)
      .set("window_frames", spec.window)
      .set("delay_frames", config.control.delay_frames)
      .set("pixel_size_m", env.pupil().pixel_size_m())
      .set("r0_m", config.atmosphere.r0_m)
      .set("L0_m", config.atmosphere.L0_m)
      .set("wavelength_um", config.science.wavelength_um)
      .set("photons_per_frame", env.wfs().photons())
      .set("psf_pixel_arcsec", env.science().pixel_arcsec())
      .set("psf_size_px", env.science().psf_size());
  write_run_files(spec.dir, session, meta);
  std::cerr << "strehl: " << envs << " environment(s), controller " << spec.controller << ", writing to " << spec.dir
            << "\n";

  CsvWriter metrics(spec.dir + "/metrics.csv", {"env", "seed", "frame", "r0_m", "magnitude", "gain_hddm", "gain_tt",
                                                "gain_nl", "sr_le", "sr_se_mean"});
  LoopOutcome outcome;
  const int total = spec.settle + spec.frames;
  Progress progress("run", total);
  progress.set_unit(envs > 1 ? "frames (x" + std::to_string(envs) + " envs)" : "frames");
  const auto start = std::chrono::steady_clock::now();
  std::string extra;
  for (int f = 1; f <= total; ++f) {
    loop.step();
    if (f == spec.settle) env.science().reset_long_exposure();
    const int logged = f - spec.settle;
    if (logged > 0 && (logged % spec.window == 0 || logged == spec.frames)) {
      outcome.sr_le = env.science().long_exposure_strehl_host();
      outcome.sr_se_mean = env.science().mean_short_exposure_strehl_host();
      outcome.last_window_frames = env.science().long_exposure_frames();
      double mean = 0;
      for (int e = 0; e < envs; ++e) {
        const EnvSetting& s = spec.envs[e];
        metrics.row({csv_value(e), csv_value(s.condition.seed), csv_value(logged), csv_value(s.condition.r0_m),
                     csv_value(s.condition.magnitude), csv_value(s.gain_hddm), csv_value(s.gain_tt), csv_value(s.gain_nl),
                     csv_value(double(outcome.sr_le[e])), csv_value(double(outcome.sr_se_mean[e]))});
        mean += outcome.sr_le[e] / envs;
      }
      extra = "SR_LE " + csv_value(mean) + (envs > 1 ? " (mean of " + std::to_string(envs) + ")" : "");
      std::cerr << "\nframe " << logged << ": SR_LE " << mean << (envs > 1 ? " (mean of envs)" : "") << ", SR_SE "
                << outcome.sr_se_mean[0] << " (env 0, window mean) over " << outcome.last_window_frames << " frames\n";
      if (logged != spec.frames) env.science().reset_long_exposure();
    }
    progress.update(f, extra);
  }
  ctx.synchronize();
  outcome.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  progress.finish();
  if (spec.write_products) {
    write_products(spec.dir, config, env);
    std::cerr << "strehl: wrote metrics.csv, psf_le.npy/.fits, residual_opd.npy to " << spec.dir << "\n";
  }
  return outcome;
}

}  // namespace strehl::cli
