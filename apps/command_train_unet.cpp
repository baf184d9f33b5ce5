// strehl train-unet CONFIG --data DIR --out DIR: offline training of the U-Net reconstructor on a
// `strehl dataset` folder (settings in the config's unet section), keeping the best-eval checkpoint.
#include <iostream>

#include "apps/cli_common.h"
#include "engine/core/csv_writer.h"
#include "engine/core/progress.h"
#include "nn/checkpoint.h"
#include "nn/unet_trainer.h"
#include "rl/unet_reconstructor.h"

namespace strehl::cli {

namespace {

struct TrainUNetOptions {
  CommonOptions common;
  std::string data;
  int max_epochs = 0;
  uint32_t seed = 1;
  double max_minutes = 0;  // 0: no time budget
};

void run_train_unet(const TrainUNetOptions& o) {
  Session s = open_session(o.common);
  const Context& ctx = *s.context;
  const UNetConfigSection& u = s.config.unet;
  prepare_output_dir(o.common.out);
  nn::UNetDataset data = nn::load_unet_dataset(ctx, o.data);
  STREHL_REQUIRE(data.px == (1 << u.levels), "dataset ", o.data, ": ", data.px, " px inputs, but a U-Net of ", u.levels,
                 " levels needs ", 1 << u.levels, " px (unet.levels)");
  std::cerr << "strehl: dataset " << o.data << ": " << data.train << " train + " << data.eval << " eval samples ("
            << (data.samples() * (data.channels + 1) * data.px * data.px * 4 >> 20) << " MiB on the device)\n";

  const nn::UNetConfig net_config = unet_training_config(u, data.channels);
  nn::ParameterSlab slab;
  nn::UNet net(slab, net_config);
  slab.allocate(ctx);
  slab.initialise(o.seed);
  nn::UNetTrainingConfig t;
  t.batch = u.batch;
  t.learning_rate = u.learning_rate;
  t.adam_beta1 = u.adam_beta1;
  t.plateau_factor = u.plateau_factor;
  t.patience = u.patience;
  t.early_stop = u.early_stop;
  t.max_epochs = o.max_epochs > 0 ? o.max_epochs : u.max_epochs;
  t.seed = o.seed;
  t.max_seconds = 60.0 * o.max_minutes;

  JsonObject meta;
  meta.set("dataset", o.data)
      .set("parameters", slab.parameter_count())
      .set("input_scale", data.input_scale)
      .set("input_max", data.input_max)
      .set("label_scale", data.label_scale)
      .set("input_normalisation", "network input = camera photons x input_scale / input_max")
      .set("output_denormalisation", "volts on the HDDM grid = network output x label_scale")
      .set("best_checkpoint", "unet_best.safetensors");
  write_run_files(o.common.out, s, meta);
  CsvWriter metrics(o.common.out + "/metrics.csv", {"epoch", "learning_rate", "train_loss", "eval_loss", "best_eval",
                                                    "seconds", "samples_per_s"});
  Progress progress("train-unet", t.max_epochs);
  progress.set_unit("epochs");
  const std::string best = o.common.out + "/unet_best.safetensors";
  nn::UNetTrainingResult r = nn::train_unet(ctx, net, slab, data, t, best, [&](const nn::EpochRecord& e) {
    metrics.row({csv_value(e.epoch), csv_value(e.learning_rate), csv_value(e.train_loss), csv_value(e.eval_loss),
                 csv_value(e.best_eval), csv_value(e.seconds), csv_value(e.samples_per_s)});
    progress.update(e.epoch, "eval " + csv_value(e.eval_loss) + (e.improved ? " (best)" : "") + ", " +
                                 csv_value(e.samples_per_s) + " samples/s");
  });
  progress.finish();
  nn::save_checkpoint(slab, o.common.out + "/unet_last.safetensors");
  const char* why = r.stopped_early ? " (early stop)" : r.stopped_on_time ? " (time budget)" : "";
  std::cout << "train-unet: " << r.epochs << " epochs" << why << ", best eval loss " << r.best_eval << " at epoch "
            << r.best_epoch << "; wrote unet_best.safetensors, unet_last.safetensors, metrics.csv to " << o.common.out
            << "\n";
}

}  // namespace

void register_train_unet(CLI::App& app) {
  auto o = std::make_shared<TrainUNetOptions>();
  auto* cmd = app.add_subcommand("train-unet", "train the U-Net reconstructor on a strehl dataset folder");
  add_common_options(cmd, o->common, true, "output directory");
  cmd->get_option("--out")->required();
  cmd->add_option("--data", o->data, "dataset folder (from strehl dataset)")->required();
  cmd->add_option("--epochs", o->max_epochs, "most epochs (default unet.max_epochs)")->check(kPositive);
  cmd->add_option("--seed", o->seed, "weights and batch order");
  cmd->add_option("--max-minutes", o->max_minutes, "stop after the first epoch that ends past this wall time")
      ->check(kPositive);
  cmd->callback([o] { run_train_unet(*o); });
}

}  // namespace strehl::cli
