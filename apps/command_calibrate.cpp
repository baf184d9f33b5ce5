// strehl calibrate CONFIG --out DIR: the interaction matrix, the valid actuators, the Btt basis and
// the modal command matrix of a system, written as .npy (and FITS for the matrices), with the counts
// and the conditioning printed. (Caching by config hash and use in the loop come with issue 3.)
#include <chrono>
#include <iostream>

#include "apps/cli_common.h"
#include "engine/calibration/calibration.h"
#include "engine/core/fits.h"
#include "engine/core/npy.h"

namespace strehl::cli {

namespace {

struct CalibrateOptions {
  CommonOptions common;
  int batch = 0;
};

// Row-major float copy of an Eigen matrix, for .npy / FITS (rows x cols).
std::vector<float> row_major(const Eigen::MatrixXd& m) {
  std::vector<float> out(size_t(m.rows()) * m.cols());
  for (Eigen::Index r = 0; r < m.rows(); ++r)
    for (Eigen::Index c = 0; c < m.cols(); ++c) out[size_t(r) * m.cols() + c] = float(m(r, c));
  return out;
}

void save_matrix(const std::string& dir, const std::string& name, const Eigen::MatrixXd& m) {
  auto data = row_major(m);
  write_npy(dir + "/" + name + ".npy", data.data(), {m.rows(), m.cols()});
  write_fits(dir + "/" + name + ".fits", data.data(), {m.rows(), m.cols()});
}

void run_calibrate(const CalibrateOptions& o) {
  Session s = open_session(o.common);
  const SystemConfig& c = s.config;
  const Context& ctx = *s.context;
  prepare_output_dir(o.common.out);
  auto start = std::chrono::steady_clock::now();
  Pupil pupil(ctx, c.telescope, c.pupil.pixels);
  DeformableMirror hddm(ctx, c.dm, pupil);
  TipTiltStage tip_tilt(ctx, c.dm.tt_arcsec_per_volt, pupil);
  const int batch = o.batch > 0 ? o.batch : (ctx.on_gpu() ? 256 : 16);
  Calibration cal = calibrate_system(ctx, s.config, pupil, hddm, tip_tilt, batch);
  double total_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const int candidates = cal.candidate_actuators;
  const double imat_s = cal.imat_seconds;
  const std::vector<int>& keep = cal.valid_actuators;
  const InteractionMatrix& imat = cal.imat;
  const ModalBasis& basis = cal.basis;
  const CommandMatrix& cmat = cal.command;
  const double threshold = c.control.actuator_threshold;
  const int filtered = c.control.filtered_modes;

  save_matrix(o.common.out, "imat", imat.matrix);
  save_matrix(o.common.out, "btt", basis.btt);
  save_matrix(o.common.out, "cmat", cmat.cmat);
  std::vector<int32_t> kept(keep.begin(), keep.end());
  write_npy(o.common.out + "/valid_actuators.npy", kept.data(), {int64_t(kept.size())});
  std::vector<int32_t> grid;
  for (const Actuator& a : hddm.actuators()) {
    grid.push_back(a.grid_x);
    grid.push_back(a.grid_y);
  }
  write_npy(o.common.out + "/actuator_grid_xy.npy", grid.data(), {int64_t(keep.size()), 2});
  JsonObject meta;
  meta.set("candidate_actuators", candidates)
      .set("valid_actuators", hddm.actuator_count())
      .set("threshold", threshold)
      .set("measurements", int(imat.matrix.rows()))
      .set("modes", int(basis.btt.cols()))
      .set("filtered_modes", filtered)
      .set("kept_modes", cmat.kept_modes)
      .set("condition_number", cmat.condition_number)
      .set("imat_seconds", imat_s)
      .set("hddm_push_v", imat.hddm_push_v)
      .set("tt_push_v", imat.tt_push_v)
      .set("imat_unit", "masked-pixel signal per volt")
      .set("cmat_unit", "volts per unit signal");
  write_run_files(o.common.out, s, meta);
  std::cout << "valid actuators " << hddm.actuator_count() << " of " << candidates << " candidates (threshold "
            << threshold << "), valid pixels " << imat.matrix.rows() / 4 << " per pupil (" << imat.matrix.rows()
            << " signals), modes " << basis.btt.cols() << ", kept " << cmat.kept_modes << " (" << filtered
            << " filtered), condition number of D Btt_f " << cmat.condition_number << "\n"
            << "interaction matrix " << imat_s << " s (" << candidates + 2 << " push-pulls, " << batch
            << " per WFS launch), all " << total_s << " s; wrote imat, btt, cmat (.npy, .fits) to " << o.common.out << "\n";
}

}  // namespace

void register_calibrate(CLI::App& app) {
  auto o = std::make_shared<CalibrateOptions>();
  auto* cmd = app.add_subcommand("calibrate", "interaction matrix, valid actuators, Btt basis and command matrix");
  add_common_options(cmd, o->common, true, "output directory");
  cmd->get_option("--out")->required();
  cmd->add_option("--batch", o->batch, "push-pull measurements per WFS launch (even; default 256 GPU, 16 CPU)")
      ->check(CLI::PositiveNumber);
  cmd->callback([o] { run_calibrate(*o); });
}

}  // namespace strehl::cli
