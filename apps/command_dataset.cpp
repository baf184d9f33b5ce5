// strehl dataset CONFIG --size N --out DIR: the U-Net's random-command dataset (SPEC.md section 4),
// generated on the device in batches and written as .npy shards with info.json.
#include <iostream>

#include "apps/calibration_options.h"
#include "apps/cli_common.h"
#include "engine/core/progress.h"
#include "engine/dataset/command_dataset.h"

namespace strehl::cli {

namespace {

struct DatasetOptions {
  CommonOptions common;
  CalibrationOptions calibration;
  DatasetSpec spec;
};

void run_dataset(const DatasetOptions& o) {
  Session s = open_session(o.common);
  const Context& ctx = *s.context;
  prepare_output_dir(o.common.out);
  AoEnv env(ctx, s.config, 1);  // for the calibration's mirror geometry
  CachedCalibration cal = calibrate_env(ctx, s.config, env, o.calibration);
  JsonObject meta;
  meta.set("calibration", cal.dir.empty() ? std::string("(not cached)") : cal.dir);
  write_run_files(o.common.out, s, meta);
  Progress progress("dataset", o.spec.size);
  progress.set_unit("samples");
  DatasetSummary d = generate_command_dataset(ctx, s.config, cal.calibration, o.spec, o.common.out,
                                              [&](int64_t done) { progress.update(done); });
  progress.finish();
  std::cout << "dataset: " << d.train << " train + " << d.eval << " eval samples in " << d.shards << " shards ("
            << (o.spec.float16 ? "float16" : "float32") << ") in " << d.seconds << " s; input max " << d.input_max
            << ", labels in [" << d.label_min << ", " << d.label_max << "] V; wrote " << o.common.out << "\n";
}

}  // namespace

void register_dataset(CLI::App& app) {
  auto o = std::make_shared<DatasetOptions>();
  auto* cmd = app.add_subcommand("dataset", "the U-Net's random-command dataset: WFS crops and virtual-DM labels");
  add_common_options(cmd, o->common, true, "output directory");
  cmd->get_option("--out")->required();
  add_calibration_options(cmd, o->calibration);
  cmd->add_option("--size", o->spec.size, "samples (default 200000)")->check(CLI::Range(int64_t(2), int64_t(1) << 40));
  cmd->add_option("--batch", o->spec.batch, "samples per WFS launch")->check(kPositive);
  cmd->add_option("--shard", o->spec.shard_size, "samples per .npy file")->check(kPositive);
  cmd->add_flag("--float16", o->spec.float16, "store inputs and labels as float16 (half the disk)");
  cmd->add_option("--train-fraction", o->spec.train_fraction, "share of the samples that train")
      ->check(CLI::Range(0.0, 1.0));
  cmd->add_option("--seed", o->spec.seed, "random seed of the commands and the noise");
  cmd->callback([o] { run_dataset(*o); });
}

}  // namespace strehl::cli
