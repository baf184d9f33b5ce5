#include "nn/unet_trainer.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>
#include <random>

#include "nn/checkpoint.h"
#include "nn/loss.h"
#include "nn/plateau_schedule.h"
#include "kernels/launch.h"

namespace strehl::nn {

namespace {
// sum += *loss on the device: the epoch's losses add up without a host read per step.
void accumulate(const Context& ctx, const float* loss, double weight, float* sum) {
  const float w = float(weight);
  for_each(ctx, 1, [=] STREHL_HD(int64_t) { *sum += w * *loss; });
}

double read_scalar(const Context& ctx, const float* value) {
  float host = 0;
  ctx.copy_to_host(&host, value, sizeof(float));
  return host;
}
}  // namespace

double evaluate_unet(const Context& ctx, UNet& net, const UNetDataset& data, int64_t first, int64_t count, int batch) {
  net.set_training(false);
  const int64_t in_row = int64_t(data.channels) * data.px * data.px, label_row = int64_t(data.px) * data.px;
  Buffer<float> loss = Buffer<float>::zeros(ctx, {1}), sum = Buffer<float>::zeros(ctx, {1});
  for (int64_t b = first; b < first + count; b += batch) {
    const int n = int(std::min<int64_t>(batch, first + count - b));
    ConstTensor x{data.inputs.data() + b * in_row, {n, data.channels, data.px, data.px}};
    ConstTensor y{data.labels.data() + b * label_row, {n, 1, data.px, data.px}};
    ConstTensor out = net.forward(ctx, x);
    l1_relative_loss(ctx, out, y, data.mask.data(), loss.data(), nullptr);
    accumulate(ctx, loss.data(), double(n) / count, sum.data());
  }
  net.set_training(true);
  return read_scalar(ctx, sum.data());
}

UNetTrainingResult train_unet(const Context& ctx, UNet& net, ParameterSlab& slab, const UNetDataset& data,
                              const UNetTrainingConfig& config, const std::string& best_path,
                              const std::function<void(const EpochRecord&)>& on_epoch) {
  STREHL_REQUIRE(config.batch >= 1 && config.batch <= data.train, "batch ", config.batch, " must be in [1, ",
                 data.train, "] (the training samples)");
  const int B = config.batch;
  const int64_t in_row = int64_t(data.channels) * data.px * data.px, label_row = int64_t(data.px) * data.px;
  const int64_t steps_per_epoch = data.train / B;  // the last partial batch is dropped, as drop_last
  Buffer<float> x(ctx, {B, data.channels, data.px, data.px}), y(ctx, {B, 1, data.px, data.px});
  Buffer<float> grad(ctx, {B, 1, data.px, data.px}), loss = Buffer<float>::zeros(ctx, {1});
  Buffer<float> epoch_sum(ctx, {1});
  Buffer<int> order(ctx, {data.train});
  std::vector<int> host_order(data.train);
  std::iota(host_order.begin(), host_order.end(), 0);
  std::mt19937 rng(config.seed);

  AdamConfig adam;
  adam.beta1 = config.adam_beta1;
  PlateauSchedule schedule(config.learning_rate, config.plateau_factor, config.patience, config.early_stop);
  UNetTrainingResult result;
  int64_t step = 0;
  const auto training_start = std::chrono::steady_clock::now();
  net.set_training(true);
  for (int epoch = 1; epoch <= config.max_epochs; ++epoch) {
    const auto start = std::chrono::steady_clock::now();
    adam.learning_rate = schedule.learning_rate();  // the rate this epoch trains with
    std::shuffle(host_order.begin(), host_order.end(), rng);
    order.upload(host_order);
    epoch_sum.fill_zero();
    for (int64_t s = 0; s < steps_per_epoch; ++s) {
      gather_rows(ctx, data.inputs.data(), in_row, order.data(), s * B, B, x.data());
      gather_rows(ctx, data.labels.data(), label_row, order.data(), s * B, B, y.data());
      ConstTensor out = net.forward(ctx, {x.data(), {B, data.channels, data.px, data.px}});
      l1_relative_loss(ctx, out, {y.data(), out.dims}, data.mask.data(), loss.data(), grad.data());
      slab.zero_grad();
      net.backward(ctx, {grad.data(), out.dims});
      slab.adam_step(adam, ++step);
      accumulate(ctx, loss.data(), 1.0 / steps_per_epoch, epoch_sum.data());
    }
    EpochRecord r;
    r.epoch = epoch;
    r.learning_rate = adam.learning_rate;
    r.train_loss = read_scalar(ctx, epoch_sum.data());
    r.eval_loss = evaluate_unet(ctx, net, data, data.train, data.eval, B);
    STREHL_REQUIRE(std::isfinite(r.train_loss) && std::isfinite(r.eval_loss), "U-Net training diverged at epoch ",
                   epoch, " (train loss ", r.train_loss, ", eval loss ", r.eval_loss, "); the best checkpoint is kept");
    r.improved = schedule.record(r.eval_loss);
    if (r.improved) {
      result.best_eval = r.eval_loss;
      result.best_epoch = epoch;
      if (!best_path.empty()) save_checkpoint(slab, best_path);
    }
    r.best_eval = result.best_eval;
    r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    r.samples_per_s = steps_per_epoch * B / std::max(r.seconds, 1e-9);
    result.epochs = epoch;
    if (on_epoch) on_epoch(r);
    if (schedule.should_stop()) {
      result.stopped_early = true;
      break;
    }
    const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - training_start).count();
    if (config.max_seconds > 0 && elapsed >= config.max_seconds && epoch < config.max_epochs) {
      result.stopped_on_time = true;
      break;
    }
  }
  return result;
}

}  // namespace strehl::nn
