#include "nn/loss.h"

#include <cmath>

#include "kernels/launch.h"
#include "kernels/reduce.h"

namespace strehl::nn {
namespace {

void check_pair(const char* what, ConstTensor prediction, ConstTensor target) {
  STREHL_REQUIRE(prediction.dims == target.dims, what, ": prediction ", prediction.dims.str(), " and target ",
                 target.dims.str(), " differ");
  STREHL_REQUIRE(prediction.dims.count() > 0, what, ": empty batch ", prediction.dims.str());
}

}  // namespace

void mse_loss(const Context& ctx, ConstTensor prediction, ConstTensor target, float* loss, float* grad) {
  check_pair("MSE loss", prediction, target);
  const int64_t n = prediction.dims.count();
  const float* p = prediction.data;
  const float* y = target.data;
  float* squares = static_cast<float*>(ctx.scratch(sizeof(float) * n));
  const float inv_n = 1.f / float(n);
  for_each(ctx, n, [=] STREHL_HD(int64_t i) {
    float d = p[i] - y[i];
    squares[i] = d * d * inv_n;
    if (grad) grad[i] = 2.f * d * inv_n;
  });
  segmented_sum(ctx, squares, 1, n, loss);
}

void l1_relative_loss(const Context& ctx, ConstTensor prediction, ConstTensor target, const float* mask, float* loss,
                      float* grad) {
  check_pair("L1-relative loss", prediction, target);
  const Dims d = prediction.dims;
  const int64_t n = d.count(), per_sample = n / d.n, plane = d.plane();
  const int batch = d.n;
  const float* p = prediction.data;
  const float* y = target.data;
  // Scratch: |p - y| and |y| on valid pixels, then per-sample sums, the valid count, the terms.
  float* abs_error = static_cast<float*>(ctx.scratch(sizeof(float) * (2 * n + 3 * batch + 1)));
  float* abs_target = abs_error + n;
  float* error_sum = abs_target + n;
  float* target_sum = error_sum + batch;
  float* terms = target_sum + batch;
  float* valid = terms + batch;
  for_each(ctx, n, [=] STREHL_HD(int64_t i) {
    float m = mask[i % plane] != 0.f ? 1.f : 0.f;
    abs_error[i] = m * fabsf(p[i] - y[i]);
    abs_target[i] = m * fabsf(y[i]);
  });
  segmented_sum(ctx, abs_error, batch, per_sample, error_sum);
  segmented_sum(ctx, abs_target, batch, per_sample, target_sum);
  // Valid values per sample: valid pixels (mask != 0) times channels. An empty mask gives a zero loss.
  const int channels = d.c;
  for_each(ctx, plane, [=] STREHL_HD(int64_t i) { abs_error[i] = mask[i] != 0.f ? float(channels) : 0.f; });
  segmented_sum(ctx, abs_error, 1, plane, valid);
  const float floor = kL1RelativeFloor, inv_batch = 1.f / float(batch);
  // denominator_b = mean |y| + floor, kept in target_sum; term_b = l_b / batch.
  for_each(ctx, batch, [=] STREHL_HD(int64_t b) {
    float denominator = (valid[0] > 0.f ? target_sum[b] / valid[0] : 0.f) + floor;
    target_sum[b] = denominator;
    terms[b] = error_sum[b] / denominator * inv_batch;
  });
  segmented_sum(ctx, terms, 1, batch, loss);
  if (!grad) return;
  for_each(ctx, n, [=] STREHL_HD(int64_t i) {
    float diff = p[i] - y[i];
    float sign = diff > 0.f ? 1.f : (diff < 0.f ? -1.f : 0.f);
    grad[i] = mask[i % plane] != 0.f ? sign / target_sum[i / per_sample] * inv_batch : 0.f;
  });
}

}  // namespace strehl::nn
