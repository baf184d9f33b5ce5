// strehl eval-reconstruction CONFIG [--unet DIR] --out DIR: experiment 1 of SPEC.md section 6, the
// open-loop reconstruction accuracy of the linear reconstructor and (with a trained U-Net) of the
// U-Net on the same random mirror shapes and noise: residual RMS after one step and after n
// fixed-phase unit-gain iterations, per level. Writes trials.csv (every trial and iteration),
// summary.csv (per reconstructor and level) and reconstruction.png.
#include <cmath>
#include <iostream>

#include "apps/calibration_options.h"
#include "apps/cli_common.h"
#include "apps/plot_script.h"
#include "engine/core/csv_writer.h"
#include "engine/env_grid.h"
#include "engine/evaluation/reconstruction_accuracy.h"
#include "rl/unet_reconstructor.h"

namespace strehl::cli {

namespace {

struct EvalReconstructionOptions {
  CommonOptions common;
  CalibrationOptions calibration;
  ReconstructionAccuracySpec spec;
  std::string unet;  // default control.unet
  bool plot = true;
};

struct Moments {
  double mean = 0, std = 0;
};

template <class F>
Moments moments(const std::vector<ReconstructionTrial>& trials, int level, F value) {
  Moments m;
  int count = 0;
  for (const ReconstructionTrial& t : trials)
    if (t.level == level) {
      m.mean += value(t);
      ++count;
    }
  m.mean /= std::max(count, 1);
  for (const ReconstructionTrial& t : trials)
    if (t.level == level) m.std += (value(t) - m.mean) * (value(t) - m.mean);
  m.std = std::sqrt(m.std / std::max(count - 1, 1));
  return m;
}

void run_eval_reconstruction(const EvalReconstructionOptions& o) {
  Session s = open_session(o.common);
  const Context& ctx = *s.context;
  const ReconstructionAccuracySpec& spec = o.spec;
  const std::string unet_dir = o.unet.empty() ? s.config.control.unet : o.unet;
  prepare_output_dir(o.common.out);
  AoEnv env(ctx, s.config, 1);  // for the calibration's mirror geometry
  CachedCalibration cal = calibrate_env(ctx, s.config, env, o.calibration);
  const TrainedUNet trained = unet_dir.empty() ? TrainedUNet{} : read_trained_unet(unet_dir);

  JsonObject meta;
  meta.set("calibration", cal.dir.empty() ? std::string("(not cached)") : cal.dir)
      .set("unet", unet_dir.empty() ? std::string("(none: linear only)") : unet_dir)
      .set("hddm_sigma_um", spec.hddm_sigma_um)
      .set("tt_sigma_mas", spec.tt_sigma_mas)
      .set("shapes", spec.shapes)
      .set("iterations", spec.iterations)
      .set("seed", spec.seed)
      .set("method", "shape ~ N(0, sigma^2) per actuator; C_k = F(C_{k-1} + c_k), unit gain, no delay, noise on; "
                     "residual = pupil RMS of OPD(shape + C_k), piston removed");
  write_run_files(o.common.out, s, meta);

  CsvWriter trials_csv(o.common.out + "/trials.csv", {"reconstructor", "level", "hddm_sigma_um", "tt_sigma_mas", "shape",
                                                      "input_rms_um", "iteration", "residual_rms_um"});
  const int last = spec.iterations;
  CsvWriter summary(o.common.out + "/summary.csv",
                    {"reconstructor", "magnitude", "level", "hddm_sigma_um", "tt_sigma_mas", "shapes", "input_rms_um",
                     "residual_n1_um", "residual_n1_std_um", "iterations", "residual_n_um", "residual_n_std_um"});
  std::vector<std::string> names{"linear"};
  if (!unet_dir.empty()) names.push_back("unet");
  for (const std::string& name : names) {
    CorrectionFactory factory;
    if (name == "unet")
      factory = [&](const PyramidWfs& wfs, int envs) -> std::unique_ptr<CorrectionSource> {
        return std::make_unique<UNetReconstructor>(ctx, cal.calibration, wfs, trained, envs);
      };
    const std::vector<ReconstructionTrial> trials =
        measure_reconstruction_accuracy(ctx, s.config, cal.calibration, spec, factory);
    for (const ReconstructionTrial& t : trials)
      for (int k = 0; k < last; ++k)
        trials_csv.row({name, csv_value(t.level), csv_value(spec.hddm_sigma_um[t.level]),
                        csv_value(spec.tt_sigma_mas[t.level]), csv_value(t.shape), csv_value(t.input_rms_um),
                        csv_value(k + 1), csv_value(t.residual_rms_um[k])});
    std::printf("%-7s level  HDDM um  TT mas   input RMS um   n=1 residual um   n=%d residual um\n", name.c_str(), last);
    for (int level = 0; level < int(spec.hddm_sigma_um.size()); ++level) {
      const Moments input = moments(trials, level, [](const ReconstructionTrial& t) { return t.input_rms_um; });
      const Moments one = moments(trials, level, [](const ReconstructionTrial& t) { return t.residual_rms_um[0]; });
      const Moments n = moments(trials, level, [&](const ReconstructionTrial& t) { return t.residual_rms_um[last - 1]; });
      summary.row({name, csv_value(s.config.wfs.magnitude), csv_value(level), csv_value(spec.hddm_sigma_um[level]),
                   csv_value(spec.tt_sigma_mas[level]), csv_value(spec.shapes), csv_value(input.mean), csv_value(one.mean),
                   csv_value(one.std), csv_value(last), csv_value(n.mean), csv_value(n.std)});
      std::printf("        %5d  %7.3f  %6.1f   %12.4f   %8.4f +- %-6.4f  %8.4f +- %-6.4f\n", level,
                  spec.hddm_sigma_um[level], spec.tt_sigma_mas[level], input.mean, one.mean, one.std, n.mean, n.std);
    }
  }
  const bool plotted = o.plot && draw_plot("reconstruction.py", {o.common.out + "/reconstruction.png", o.common.out});
  std::cout << "eval-reconstruction: wrote trials.csv, summary.csv" << (plotted ? ", reconstruction.png" : "") << " to "
            << o.common.out << "\n";
}

}  // namespace

void register_eval_reconstruction(CLI::App& app) {
  auto o = std::make_shared<EvalReconstructionOptions>();
  auto* cmd = app.add_subcommand("eval-reconstruction",
                                 "open-loop reconstruction accuracy, linear vs U-Net (experiment 1): CSV and PNG");
  add_common_options(cmd, o->common, true, "output directory");
  cmd->get_option("--out")->required();
  add_calibration_options(cmd, o->calibration);
  cmd->add_option("--unet", o->unet, "train-unet folder (default control.unet; none: linear only)");
  auto hddm = std::make_shared<std::string>(), tt = std::make_shared<std::string>();
  cmd->add_option("--hddm-sigma", *hddm, "HDDM RMS per actuator per level, um: v1,v2,... (default 0.02,0.04,...,2.56)");
  cmd->add_option("--tt-sigma", *tt, "TT RMS per axis per level, mas (default 1,2,...,128)");
  cmd->add_option("--shapes", o->spec.shapes, "random shapes per level (default 30)")->check(kPositive);
  cmd->add_option("--iterations", o->spec.iterations, "fixed-phase iterations (default 10)")->check(kPositive);
  cmd->add_option("--batch", o->spec.batch, "trials per WFS launch (default 256)")->check(kPositive);
  cmd->add_option("--seed", o->spec.seed, "shapes and noise");
  cmd->add_flag("!--no-plot", o->plot, "skip reconstruction.png");
  cmd->callback([o, hddm, tt] {
    if (!hddm->empty()) o->spec.hddm_sigma_um = parse_values(*hddm, "--hddm-sigma");
    if (!tt->empty()) o->spec.tt_sigma_mas = parse_values(*tt, "--tt-sigma");
    STREHL_REQUIRE(o->spec.hddm_sigma_um.size() == o->spec.tt_sigma_mas.size(), "--hddm-sigma has ",
                   o->spec.hddm_sigma_um.size(), " levels but --tt-sigma has ", o->spec.tt_sigma_mas.size(),
                   " (they pair by index)");
    run_eval_reconstruction(*o);
  });
}

}  // namespace strehl::cli
