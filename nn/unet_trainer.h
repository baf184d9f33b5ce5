// Offline training of the U-Net reconstructor (SPEC.md section 4): Adam (2e-4, betas 0.5 / 0.999 as
// pix2pix), batch 32, the
// L1-relative loss on the valid actuators, the learning rate x0.2 after `patience` epochs without an
// eval improvement (PyTorch ReduceLROnPlateau, mode min, threshold 1e-4 rel), early stop after
// `early_stop` such epochs, and the best-eval checkpoint kept (not the last). All on the context's
// device, the dataset resident there; the host reads one loss per epoch.
#pragma once
#include <functional>
#include <string>

#include "nn/unet.h"
#include "nn/unet_dataset.h"

namespace strehl::nn {

struct UNetTrainingConfig {
  int batch = 32;
  double learning_rate = 2e-4;
  double adam_beta1 = 0.5;
  double plateau_factor = 0.2;
  int patience = 5;
  int early_stop = 20;
  int max_epochs = 1000;
  double max_seconds = 0;  // > 0: stop after the first epoch that ends past this wall time
  uint32_t seed = 1;  // weights and the batch order
};

struct EpochRecord {
  int epoch = 0;
  double learning_rate = 0, train_loss = 0, eval_loss = 0, best_eval = 0, seconds = 0, samples_per_s = 0;
  bool improved = false;
};

struct UNetTrainingResult {
  int epochs = 0, best_epoch = 0;
  double best_eval = 0;
  bool stopped_early = false;
  bool stopped_on_time = false;  // max_seconds reached before early stopping
};

// Trains `net` (its slab allocated and initialised) on `data`; after each epoch calls on_epoch, and
// saves the slab to best_path whenever the eval loss improves (best_path empty: never).
UNetTrainingResult train_unet(const Context& ctx, UNet& net, ParameterSlab& slab, const UNetDataset& data,
                              const UNetTrainingConfig& config, const std::string& best_path,
                              const std::function<void(const EpochRecord&)>& on_epoch);

// The mean L1-relative loss of `net` (eval mode) over samples [first, first + count).
double evaluate_unet(const Context& ctx, UNet& net, const UNetDataset& data, int64_t first, int64_t count, int batch);

}  // namespace strehl::nn
