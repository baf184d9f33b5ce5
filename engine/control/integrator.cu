#include "engine/control/integrator.h"

#include <algorithm>
#include <cmath>

#include "engine/core/env_switch.h"
#include "engine/core/gemm.h"
#include "kernels/launch.h"
#include "kernels/row_major_gemv.h"
#include "kernels/row_major_gemv_rows.h"

namespace strehl {

Integrator::Integrator(const Context& ctx, const ControlConfig& config, const CommandMatrix& cmat,
                       const ModalBasis& basis, int hddm_actuators, int envs)
    : ctx_(ctx), config_(config), hddm_actuators_(hddm_actuators), envs_(envs), measurements_(int(cmat.cmat.cols())) {
  const int total = hddm_actuators + 2;
  STREHL_REQUIRE(cmat.cmat.rows() == total, "command matrix has ", cmat.cmat.rows(), " rows for ", total, " commands");
  filter_matrix_ = modal_filter_matrix(cmat, basis);
  const Eigen::MatrixXd& filter = filter_matrix_;
  const bool bf16 = config.linear_math == "bf16";
  STREHL_REQUIRE(bf16 || config.linear_math == "fp32", "control.linear_math = ", config.linear_math,
                 ": allowed are fp32 and bf16");
  const int blocks = env_count(kLinearBlocks);  // (env_switch.h: the narrow product's timings)
  linear_blocks_ = !ctx.on_gpu() ? 0 : blocks != kLinearBlocksUnset ? blocks : bf16 ? 0 : kNarrowFp32LinearBlocks;
  cmat_row_major_ = ctx.on_gpu() && (bf16 || env_switch(kLongRowGemv) || linear_blocks_ > 0);
  std::vector<float> values = cmat_row_major_ ? row_major_floats(cmat.cmat) : column_major_floats(cmat.cmat);
  if (bf16 && !ctx.on_gpu())
    for (float& v : values) v = from_bfloat16(to_bfloat16(v));  // the CPU's bf16 matrix: its rounded values as floats
  cmat_ = Buffer<float>::from_host(ctx, cmat_row_major_ ? Shape{total, measurements_} : Shape{measurements_, total}, values);
  if (bf16 && ctx.on_gpu()) {  // the GPU's: bfloat16, the floats not kept
    copy_to_bfloat16(ctx, cmat_.size(), cmat_.data(), cmat_bf16_);
    ctx.synchronize();  // (converted before its source is freed)
    cmat_ = Buffer<float>();
  }
  filter_ = Buffer<float>::from_host(ctx, {total, total}, row_major_floats(filter));
  correction_ = Buffer<float>::zeros(ctx, {envs, total});
  z_ = Buffer<float>::zeros(ctx, {envs, total});
  filtered_ = Buffer<float>::zeros(ctx, {envs, total});
  summed_ = Buffer<float>::zeros(ctx, {envs, total});
  prefiltered_sums_ = Buffer<float>::zeros(ctx, {envs, total});
  command_ = Buffer<float>::zeros(ctx, {envs, total});
  STREHL_REQUIRE(config.delay_frames >= 0 && config.delay_frames <= 3, "control.delay_frames = ", config.delay_frames,
                 " must be in [0, 3]");
  ring_ = Buffer<float>::zeros(ctx, {std::max(config.delay_frames, 1), envs, total});
  set_gains(std::vector<double>(envs, config.gain_hddm), std::vector<double>(envs, config.gain_tt));
  set_nonlinear_gains(std::vector<double>(envs, config.gain_nl));
  hddm_ = Buffer<float>::zeros(ctx, {envs, hddm_actuators});
  tt_ = Buffer<float>::zeros(ctx, {envs, 2});
}

// out[e] = alpha * matrix (rows x cols) * in[e] for every env. One GEMM on the GPU; on the CPU one
// product per env, so that env e's bits do not depend on how many envs run beside it (Eigen takes
// another path for one column than for several).
void Integrator::batched_gemm(const Context& on, int rows, int cols, float alpha, const float* matrix, bool row_major,
                              const float* in, float* out) const {
  const int columns = on.on_gpu() ? envs_ : 1;
  for (int e = 0; e < envs_; e += columns) {
    const float* x = in + int64_t(e) * cols;
    float* y = out + int64_t(e) * rows;
    if (row_major)
      gemm_row_major(on, rows, columns, cols, alpha, matrix, x, cols, 0.0f, y, rows);
    else
      gemm(on, Transpose::no, Transpose::no, rows, columns, cols, alpha, matrix, rows, x, cols, 0.0f, y, rows);
  }
}

void Integrator::set_gains(const std::vector<double>& gain_hddm, const std::vector<double>& gain_tt) {
  STREHL_REQUIRE(int(gain_hddm.size()) == envs_ && int(gain_tt.size()) == envs_, "integrator: ", gain_hddm.size(), " and ",
                 gain_tt.size(), " gains for ", envs_, " environments");
  std::vector<float> gains(size_t(envs_) * 2);
  for (int e = 0; e < envs_; ++e) {
    STREHL_REQUIRE(std::isfinite(gain_hddm[e]) && std::isfinite(gain_tt[e]), "integrator: gain of environment ", e,
                   " is not finite");
    gains[2 * e] = float(gain_hddm[e]);
    gains[2 * e + 1] = float(gain_tt[e]);
  }
  if (!gains_.data())
    gains_ = Buffer<float>::from_host(ctx_, {envs_, 2}, gains);
  else
    gains_.upload(gains);
}

void Integrator::set_nonlinear_gains(const std::vector<double>& gain_nl) {
  STREHL_REQUIRE(int(gain_nl.size()) == envs_, "integrator: ", gain_nl.size(), " non-linear gains for ", envs_,
                 " environments");
  std::vector<float> gains(gain_nl.begin(), gain_nl.end());
  if (!nonlinear_gains_.data())
    nonlinear_gains_ = Buffer<float>::from_host(ctx_, {envs_}, gains);
  else
    nonlinear_gains_.upload(gains);
}

void Integrator::update(const float* measurement, const float* nonlinear) {
  reconstruct(measurement, nonlinear);
  integrate();
}

void Integrator::reconstruct(const float* measurement, const float* nonlinear) {
  linear_correction(ctx_, measurement);
  combine(nonlinear);
}

const Context& Integrator::side() {
  static const bool forked = env_switch(kForkedReconstruction);
  if (ctx_.on_gpu() && forked && !side_) side_ = std::make_unique<Context>(ctx_.device(), StreamPriority::background);
  return side_ ? *side_ : ctx_;
}

void Integrator::reconstruct(const float* measurement, CorrectionSource& nonlinear, const float* camera) {
  const Context& side = this->side();
  // (a narrow product, STREHL_LINEAR_BLOCKS, begins at the fork: it is meant to stream beside the whole U-Net)
  static const bool midway = env_switch(kLinearMidway);
  const float* c_nl = nullptr;
  if (midway && linear_blocks_ == 0) {
    // the side waits where the source calls back: at once (the exposure is ready) or once the U-Net's deep levels are
    // done (correction_source.h: every source calls it exactly once)
    c_nl = nonlinear.correction(camera, [&] {
      side.wait_for(ctx_);
      linear_correction(side, measurement);
    });
  } else {
    // (The U-Net's branch captured first ran beside the product but made the path 12 us slower on an H100: the
    // product's blocks slowed the U-Net's kernels; STREHL_UNET_FIRST, forty-seventh session, removed in the fifty-first.)
    side.wait_for(ctx_);  // the exposure is ready
    linear_correction(side, measurement);
    c_nl = nonlinear.correction(camera);
  }
  ctx_.wait_for(side);
  combine(c_nl);
}

void Integrator::linear_correction(const Context& on, const float* measurement) {
  // correction = -cmat s for every env: (n+2) x m times m x envs (the signals are env-major rows).
  const int rows = hddm_actuators_ + 2;
  if (!linear_enabled_) {
    on.fill_zero(correction_.data(), correction_.bytes());
    return;
  }
  if (cmat_bf16_.data()) {
    STREHL_REQUIRE(row_major_gemv(on, rows, envs_, measurements_, -1.0f, cmat_bf16_.data(), measurement, measurements_,
                                  correction_.data(), rows, linear_blocks_),
                   "internal: the bf16 command matrix's product did not run");
    return;
  }
  // the narrow product where it takes the shape (at most kRowMajorGemvMaxColumns environments), else the GEMM
  if (linear_blocks_ > 0 && row_major_gemv(on, rows, envs_, measurements_, -1.0f, cmat_.data(), measurement,
                                           measurements_, correction_.data(), rows, linear_blocks_))
    return;
  batched_gemm(on, rows, measurements_, -1.0f, cmat_.data(), cmat_row_major_, measurement, correction_.data());
}

std::vector<CarriedState> Integrator::carried_state() {
  return {{"integrator.command", &command_}, {"integrator.delay_line", &ring_}, {"integrator.hddm", &hddm_},
          {"integrator.tt", &tt_}};
}

void Integrator::combine(const float* nonlinear) {
  const int total = hddm_actuators_ + 2, n = hddm_actuators_;
  const float* gains = gains_.data();
  const float* gains_nl = nonlinear_gains_.data();
  const float* correction = correction_.data();
  float* z = z_.data();
  for_each(ctx_, int64_t(envs_) * total, [=] STREHL_HD(int64_t i) {
    const int64_t e = i / total;
    const int j = int(i % total);
    float v = gains[2 * e + (j < n ? 0 : 1)] * correction[i];
    if (nonlinear) v += gains_nl[e] * nonlinear[i];
    z[i] = v;
  });
}

namespace {
// z's entry i as the integration adds it. The TT gain factor (experiment 6) scales the TT entries of z, linear and U-Net
// parts alike, here in the integration only, as the authors' correction mode does: z() keeps the full TT error, so the
// SAC state and reward still see it.
struct IntegratedCorrection {
  const float* z;
  int total, n;
  float tt_factor;
  STREHL_HD float operator()(int64_t i) const { return int(i % total) < n ? z[i] : tt_factor * z[i]; }
};
}  // namespace

void Integrator::integrate(const float* residual) {
  const int total = hddm_actuators_ + 2;
  const int64_t count = int64_t(envs_) * total;
  float* command = command_.data();
  const IntegratedCorrection z{z_.data(), total, hddm_actuators_, float(config_.tt_gain_factor)};
  for_each(ctx_, count, [=] STREHL_HD(int64_t i) { command[i] += residual ? z(i) + residual[i] : z(i); });
  batched_gemm(ctx_, total, total, 1.0f, filter_.data(), true, command, filtered_.data());
  clip_into_delay_line(filtered_.data(), nullptr);
}

void Integrator::prefilter() {
  const int total = hddm_actuators_ + 2;
  const float* command = command_.data();
  const IntegratedCorrection z{z_.data(), total, hddm_actuators_, float(config_.tt_gain_factor)};
  float* summed = summed_.data();
  const Context& on = side();
  on.wait_for(ctx_);  // z is made
  for_each(on, int64_t(envs_) * total, [=] STREHL_HD(int64_t i) { summed[i] = command[i] + z(i); });
  batched_gemm(on, total, total, 1.0f, filter_.data(), true, summed, prefiltered_sums_.data());
  prefiltered_ = true;
}

void Integrator::take_prefiltered() {
  STREHL_REQUIRE(prefiltered_, "internal: Integrator::integrate_prefiltered() without prefilter() since the last one");
  prefiltered_ = false;
  ctx_.wait_for(side());
}

void Integrator::integrate_prefiltered(const float* filtered_residual) {
  take_prefiltered();
  clip_into_delay_line(prefiltered_sums_.data(), filtered_residual);
}

namespace {

// C_t's entry i (environment i / total, command i % total) from its value v: clipped (the HDDM's), into the state and
// the delay line (slot 0 oldest, slot delay-1 newest; a shift rather than a ring index, so the update has no host
// state and replays as a CUDA graph), and the command applied at the next frame: slot 0, the command of delay - 1
// updates ago (with delay 0 or 1 that is C_t).
struct DelayLineStep {
  int total, n, delay;
  int64_t count;
  float clip;
  float *command, *line, *hddm, *tt;
  STREHL_HD void operator()(int64_t i, float v) const {
    const int64_t e = i / total;
    const int j = int(i % total);
    if (j < n) v = v > clip ? clip : (v < -clip ? -clip : v);
    command[i] = v;
    for (int k = 0; k + 1 < delay; ++k) line[k * count + i] = line[(k + 1) * count + i];
    line[(delay - 1) * count + i] = v;
    const float applied = line[i];
    if (j < n)
      hddm[e * n + j] = applied;
    else
      tt[e * 2 + (j - n)] = applied;
  }
};

DelayLineStep delay_line_step(const ControlConfig& c, int n, int envs, Buffer<float>& command, Buffer<float>& line,
                              Buffer<float>& hddm, Buffer<float>& tt) {
  return {n + 2, n, std::max(c.delay_frames, 1), int64_t(envs) * (n + 2), float(c.clip_v), command.data(), line.data(),
          hddm.data(), tt.data()};
}

#if defined(__CUDACC__)
// The warp-a-row product's epilogue (kernels/row_major_gemv_rows.h): C_t = clip(base + the row's sum).
struct SumIntoDelayLine {
  DelayLineStep step;
  const float* base;
  __device__ void operator()(int row, int e, float sum) const {
    const int64_t i = int64_t(e) * step.total + row;
    step(i, base[i] + sum);  // (as clip_into_delay_line's base + addend)
  }
};
#endif

}  // namespace

void Integrator::integrate_prefiltered_product(const float* matrix, int k, const float* x) {
  take_prefiltered();
  const int total = hddm_actuators_ + 2;
#if defined(__CUDACC__)
  const SumIntoDelayLine finish{delay_line_step(config_, hddm_actuators_, envs_, command_, ring_, hddm_, tt_),
                                prefiltered_sums_.data()};
  if (row_major_gemv_rows(ctx_, total, envs_, k, matrix, x, k, finish)) return;
#endif
  batched_gemm(ctx_, total, k, 1.0f, matrix, true, x, filtered_.data());
  clip_into_delay_line(prefiltered_sums_.data(), filtered_.data());
}

void Integrator::clip_into_delay_line(const float* filtered, const float* addend) {
  const DelayLineStep step = delay_line_step(config_, hddm_actuators_, envs_, command_, ring_, hddm_, tt_);
  for_each(ctx_, step.count, [=] STREHL_HD(int64_t i) { step(i, addend ? filtered[i] + addend[i] : filtered[i]); });
}

}  // namespace strehl
