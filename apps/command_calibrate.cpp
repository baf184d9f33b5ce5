// strehl calibrate CONFIG [--out DIR]: measures the interaction matrix and builds the valid actuators,
// the Btt basis, the modal command matrix, the virtual-DM map and the TT projectors, prints the counts
// and the conditioning, and writes the products (.npy, FITS for the matrices) to DIR or, by default,
// to the config's entry of the calibration cache, where `run` and `scan-gain` find them.
#include <chrono>
#include <iostream>

#include "apps/calibration_options.h"
#include "apps/cli_common.h"
#include "engine/calibration/calibration_cache.h"

namespace strehl::cli {

namespace {

struct CalibrateOptions {
  CommonOptions common;
  std::string cache_root;
  int batch = 0;
};

void run_calibrate(const CalibrateOptions& o) {
  Session s = open_session(o.common);
  const SystemConfig& c = s.config;
  const Context& ctx = *s.context;
  const std::string root = o.cache_root.empty() ? default_cache_root() : o.cache_root;
  const std::string dir = o.common.out.empty() ? root + "/" + calibration_hash(c) : o.common.out;
  prepare_output_dir(dir);
  auto start = std::chrono::steady_clock::now();
  Pupil pupil(ctx, c.telescope, c.pupil.pixels);
  DeformableMirror hddm(ctx, c.dm, pupil);
  TipTiltStage tip_tilt(ctx, c.dm.tt_arcsec_per_volt, pupil);
  const int batch = o.batch > 0 ? o.batch : (ctx.on_gpu() ? 256 : 16);
  Calibration cal = calibrate_system(ctx, c, pupil, hddm, tip_tilt, batch);
  const double total_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  save_calibration(dir, cal, c);
  JsonObject meta;
  meta.set("calibration_hash", calibration_hash(c)).set("seconds", total_s);
  write_run_files(dir, s, meta);
  std::cout << "valid actuators " << cal.valid_actuators.size() << " of " << cal.candidate_actuators
            << " candidates (threshold " << c.control.actuator_threshold << "), valid pixels " << cal.imat.matrix.rows() / 4
            << " per pupil (" << cal.imat.matrix.rows() << " signals), modes " << cal.basis.btt.cols() << ", kept "
            << cal.command.kept_modes << " (" << c.control.filtered_modes << " filtered), condition number of D Btt_f "
            << cal.command.condition_number << ", virtual DM " << cal.vdm.size << "x" << cal.vdm.size << "\n"
            << "interaction matrix " << cal.imat_seconds << " s (" << cal.candidate_actuators + 2 << " push-pulls, "
            << batch << " per WFS launch), all " << total_s << " s; wrote the calibration to " << dir << "\n";
}

}  // namespace

void register_calibrate(CLI::App& app) {
  auto o = std::make_shared<CalibrateOptions>();
  auto* cmd = app.add_subcommand("calibrate", "interaction matrix, valid actuators, Btt basis and command matrix");
  add_common_options(cmd, o->common, true, "output folder (default: this config's entry of the calibration cache)");
  cmd->add_option("--cache", o->cache_root, "calibration cache folder (default: $STREHL_CACHE or ~/.cache/strehl/calibration)");
  cmd->add_option("--batch", o->batch, "push-pull measurements per WFS launch (even; default 256 GPU, 16 CPU)")
      ->check(kPositive);
  cmd->callback([o] { run_calibrate(*o); });
}

}  // namespace strehl::cli
