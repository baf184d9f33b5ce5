// strehl screens / wfs / psf: one object of the simulator on its own, for inspection and for
// checking it against other tools. Each writes arrays (.npy, FITS where astronomers expect it),
// the resolved config.yaml and a meta.json with the physical scales.
#include <iostream>

#include "apps/cli_common.h"
#include "engine/atmosphere/atmosphere.h"
#include "engine/core/fits.h"
#include "engine/core/npy.h"
#include "engine/core/progress.h"
#include "engine/optics/pupil.h"
#include "engine/optics/pyramid_wfs.h"
#include "engine/optics/science_camera.h"

namespace strehl::cli {

namespace {

struct ProbeOptions {
  CommonOptions common;
  int frames = 100;
  std::string phase;
};

void run_screens(const ProbeOptions& o) {
  Session s = open_session(o.common);
  const SystemConfig& c = s.config;
  const Context& ctx = *s.context;
  prepare_output_dir(o.common.out);
  Pupil pupil(ctx, c.telescope, c.pupil.pixels);
  Atmosphere atmosphere(ctx, c.atmosphere, 1, c.pupil.pixels, pupil.pixel_size_m(), c.loop.frame_s, c.loop.seed);
  const int P = c.pupil.pixels;
  const int64_t plane = int64_t(P) * P;
  Buffer<float> opd(ctx, {1, P, P});
  std::vector<float> all(size_t(o.frames) * plane);
  Progress progress("screens", o.frames);
  for (int f = 0; f < o.frames; ++f) {
    atmosphere.advance();
    opd.fill_zero();
    atmosphere.add_opd(opd.data());
    ctx.copy_to_host(all.data() + f * plane, opd.data(), plane * sizeof(float));
    progress.update(f + 1);
  }
  progress.finish();
  write_npy(o.common.out + "/opd.npy", all.data(), {o.frames, P, P});
  write_fits(o.common.out + "/opd.fits", all.data(), {o.frames, P, P},
             {{"BUNIT", "um", "optical path difference"}, {"PIXSIZE", pupil.pixel_size_m(), "pixel size [m]"},
              {"R0", c.atmosphere.r0_m, "total r0 at 500 nm [m]"}, {"L0", c.atmosphere.L0_m, "outer scale [m]"}});
  write_npy(o.common.out + "/pupil.npy", pupil.host_mask().data(), {P, P});
  JsonObject meta;
  meta.set("opd_unit", "um")
      .set("frames", o.frames)
      .set("frame_s", c.loop.frame_s)
      .set("pixel_size_m", pupil.pixel_size_m())
      .set("r0_m", c.atmosphere.r0_m)
      .set("r0_wavelength_um", 0.5)
      .set("L0_m", c.atmosphere.L0_m)
      .set("screen_px", atmosphere.screen_px());
  std::vector<double> layer_r0;
  for (int l = 0; l < atmosphere.layers(); ++l) layer_r0.push_back(atmosphere.layer_r0_m(l));
  meta.set("layer_r0_m", layer_r0);
  write_run_files(o.common.out, s, meta);
  std::cout << "wrote " << o.frames << " frames of " << P << " x " << P << " OPD (um) to " << o.common.out << "/opd.npy\n";
}

void run_wfs(const ProbeOptions& o) {
  Session s = open_session(o.common);
  const SystemConfig& c = s.config;
  const Context& ctx = *s.context;
  const int P = c.pupil.pixels;
  auto phase = read_phase_file(o.phase, P);
  prepare_output_dir(o.common.out);
  Pupil pupil(ctx, c.telescope, P);
  PyramidWfs wfs(ctx, c.wfs, c.telescope, pupil, 1, c.loop.frame_s, c.loop.seed);
  auto opd = Buffer<float>::from_host(ctx, {1, P, P}, phase);
  wfs.sense(opd.data(), 0, true);
  const int C = wfs.camera_px(), n = wfs.measurement_count();
  std::vector<float> image(size_t(C) * C), noisy(size_t(C) * C), meas(n);
  ctx.copy_to_host(image.data(), wfs.image(), image.size() * sizeof(float));
  ctx.copy_to_host(noisy.data(), wfs.noisy_image(), noisy.size() * sizeof(float));
  ctx.copy_to_host(meas.data(), wfs.measurement(), meas.size() * sizeof(float));
  write_npy(o.common.out + "/image.npy", image.data(), {C, C});
  write_npy(o.common.out + "/image_noisy.npy", noisy.data(), {C, C});
  write_npy(o.common.out + "/measurement.npy", meas.data(), {n});
  std::vector<int32_t> valid(wfs.valid_camera_pixels().begin(), wfs.valid_camera_pixels().end());
  write_npy(o.common.out + "/valid_pixels.npy", valid.data(), {n});
  JsonObject meta;
  meta.set("photons_per_frame", wfs.photons())
      .set("image_unit", "photo-electrons")
      .set("camera_px", C)
      .set("valid_per_pupil", wfs.valid_per_pupil())
      .set("measurement_count", n)
      .set("wavelength_um", c.wfs.wavelength_um)
      .set("focal_px_arcsec", wfs.focal_px_arcsec())
      .set("field_stop_radius_px", wfs.field_stop_radius_px())
      .set("pixel_size_m", pupil.pixel_size_m());
  write_run_files(o.common.out, s, meta);
  std::cout << "wrote image.npy, image_noisy.npy, measurement.npy (" << n << " signals, " << wfs.photons()
            << " photons/frame) to " << o.common.out << "\n";
}

void run_psf(const ProbeOptions& o) {
  Session s = open_session(o.common);
  const SystemConfig& c = s.config;
  const Context& ctx = *s.context;
  const int P = c.pupil.pixels;
  auto phase = read_phase_file(o.phase, P);
  prepare_output_dir(o.common.out);
  Pupil pupil(ctx, c.telescope, P);
  ScienceConfig whole = c.science;
  whole.window_px = 0;  // this command shows the whole PSF, whatever the loop uses
  ScienceCamera camera(ctx, whole, pupil, 1);
  auto opd = Buffer<float>::from_host(ctx, {1, P, P}, phase);
  camera.expose(opd.data());
  const int N = camera.fft_size();
  auto psf = camera.centred_psf(0, false);
  double strehl = camera.short_exposure_strehl_host()[0];
  write_npy(o.common.out + "/psf.npy", psf.data(), {N, N});
  write_fits(o.common.out + "/psf.fits", psf.data(), {N, N},
             {{"WAVELEN", c.science.wavelength_um, "wavelength [um]"},
              {"PIXSCALE", camera.pixel_arcsec(), "pixel scale [arcsec]"},
              {"STREHL", strehl, "peak / diffraction-limited peak"}});
  JsonObject meta;
  meta.set("wavelength_um", c.science.wavelength_um)
      .set("strehl", strehl)
      .set("psf_normalisation", "diffraction-limited peak = 1")
      .set("pixel_arcsec", camera.pixel_arcsec())
      .set("fft_size", N)
      .set("pixel_size_m", pupil.pixel_size_m());
  write_run_files(o.common.out, s, meta);
  std::cout << "Strehl " << strehl << " at " << c.science.wavelength_um << " um; wrote psf.npy and psf.fits to "
            << o.common.out << "\n";
}

}  // namespace

void register_screens(CLI::App& app) {
  auto o = std::make_shared<ProbeOptions>();
  auto* cmd = app.add_subcommand("screens", "write the turbulent OPD per frame (um) as opd.npy and the pupil");
  add_common_options(cmd, o->common, true, "output directory");
  cmd->get_option("--out")->required();
  cmd->add_option("--frames", o->frames, "frames to write")->check(CLI::Range(1, 100000));
  cmd->callback([o] { run_screens(*o); });
}

void register_wfs(CLI::App& app) {
  auto o = std::make_shared<ProbeOptions>();
  auto* cmd = app.add_subcommand("wfs", "run the pyramid WFS on a residual OPD (um, P x P .npy)");
  add_common_options(cmd, o->common, true, "output directory");
  cmd->get_option("--out")->required();
  cmd->add_option("--phase", o->phase, "residual OPD in um, a P x P .npy")->required();
  cmd->callback([o] { run_wfs(*o); });
}

void register_psf(CLI::App& app) {
  auto o = std::make_shared<ProbeOptions>();
  auto* cmd = app.add_subcommand("psf", "science PSF and Strehl of a residual OPD (um, P x P .npy)");
  add_common_options(cmd, o->common, true, "output directory");
  cmd->get_option("--out")->required();
  cmd->add_option("--phase", o->phase, "residual OPD in um, a P x P .npy")->required();
  cmd->callback([o] { run_psf(*o); });
}

}  // namespace strehl::cli
