#include "nn/conv_transpose2d.h"

#include "engine/core/env_switch.h"
#include "engine/core/gemm.h"
#include "nn/channel_bias.h"
#include "nn/im2col.h"
#include "nn/streamed_gemm.h"

namespace strehl::nn {

ConvTranspose2d::ConvTranspose2d(ParameterSlab& slab, const std::string& name, const Conv2dConfig& config)
    : slab_(slab), config_(config) {
  const Conv2dConfig& c = config;
  STREHL_REQUIRE(c.in_channels > 0 && c.out_channels > 0 && c.kernel > 0 && c.stride > 0 && c.padding >= 0,
                 "transposed conv '", name, "': channels, kernel and stride must be > 0 and padding >= 0 (got in ",
                 c.in_channels, ", out ", c.out_channels, ", kernel ", c.kernel, ", stride ", c.stride, ", padding ",
                 c.padding, ")");
  weight_ = slab.add_parameter(name + ".weight", {c.in_channels, c.out_channels, c.kernel, c.kernel}, c.weight_init);
  if (c.bias) bias_ = slab.add_parameter(name + ".bias", {c.out_channels}, c.bias_init);
  STREHL_REQUIRE(!(c.bf16 || c.streamed) || c.gemm, "transposed conv '", name,
                 "': bf16 and streamed forwards need the GEMM formulation (gemm)");
}

Dims ConvTranspose2d::output_dims(Dims x) const {
  const int k = config_.kernel, s = config_.stride, p = config_.padding;
  return {x.n, config_.out_channels, (x.h - 1) * s - 2 * p + k, (x.w - 1) * s - 2 * p + k};
}

void ConvTranspose2d::check_input(Dims x) const {
  STREHL_REQUIRE(x.c == config_.in_channels, "transposed conv '", slab_.tensor(weight_).name, "' expects ",
                 config_.in_channels, " input channels, got an input of shape ", x.str());
  Dims y = output_dims(x);
  STREHL_REQUIRE(x.n > 0 && y.h > 0 && y.w > 0, "transposed conv '", slab_.tensor(weight_).name, "': input ",
                 x.str(), " gives an empty output ", y.str());
}

ConvolutionShape ConvTranspose2d::adjoint_shape(Dims x) const {
  return {output_dims(x), config_.in_channels, config_.kernel, config_.kernel, config_.stride, config_.padding,
          config_.tf32, false, config_.measured};
}

ConvGeometry ConvTranspose2d::adjoint_geometry(Dims x) const {
  Dims y = output_dims(x);
  return {y.n, y.c, y.h, y.w, config_.kernel, config_.kernel, config_.stride, config_.padding};
}

void ConvTranspose2d::prepare_inference(const Context& ctx) {
  const int64_t count = slab_.tensor(weight_).shape.count();
  const float* source = slab_.value(weight_);
  if (config_.streamed) {  // (in) x (out k k) -> (out k k) x (in): the streamed product's rows
    if (weight_rows_.empty()) weight_rows_ = Buffer<float>(ctx, {count});
    transpose_matrix(ctx, config_.in_channels, count / config_.in_channels, source, weight_rows_.data());
    source = weight_rows_.data();
  }
  if (config_.bf16) copy_to_bfloat16(ctx, count, source, weight_bf16_);
  prepared_ = true;
}

// columns (rows x cols) = w^T (rows x in) * x (in x cols), x CNHW as floats or (bf16 layers) as
// bfloat16. Streamed layers hold w^T itself (rows x in, prepare_inference()) for the streamed
// product. `work`: at least gemm_work_bytes() past the columns' floats.
void ConvTranspose2d::gemm_columns(const Context& ctx, Dims x, const float* x_cnhw, const bfloat16_bits* x_bf16,
                                   float* columns, void* work, SplitSums* unsummed) {
  const ConvGeometry g = adjoint_geometry(x);
  const int64_t rows = g.rows(), cols = g.columns();
  const int in = config_.in_channels;
  const bool streamed = config_.streamed;
  STREHL_REQUIRE(prepared_ || !(config_.bf16 || streamed), "transposed conv '", slab_.tensor(weight_).name,
                 "': bf16 or streamed forward before prepare_inference()");
  if (unsummed) *unsummed = SplitSums{columns, 1, rows * cols};
  if (streamed && unsummed) {  // the split product's chunk sums left for the reader, where the kernel takes the shape
    const bool ran = config_.bf16
                         ? streamed_gemm_unsummed(ctx, int(rows), int(cols), in, weight_bf16_.data(), x_bf16, columns, work, *unsummed)
                         : streamed_gemm_unsummed(ctx, int(rows), int(cols), in, weight_rows_.data(), x_cnhw, columns, work, *unsummed);
    if (ran) return;
  }
  if (streamed) {
    if (config_.bf16)
      weight_product(ctx, &streamed_counts_, int(rows), int(cols), in, weight_bf16_.data(), x_bf16, columns, work);
    else
      weight_product(ctx, &streamed_counts_, int(rows), int(cols), in, weight_rows_.data(), x_cnhw, columns, work,
                     config_.tf32);
  } else if (config_.bf16) {
    gemm_bf16(ctx, Transpose::no, Transpose::yes, int(cols), int(rows), in, 1.f, x_bf16, int(cols), weight_bf16_.data(),
              int(rows), 0.f, columns, int(cols));
  } else {
    gemm_in_math(ctx, config_.tf32, Transpose::no, Transpose::yes, int(cols), int(rows), in, 1.f, x_cnhw, int(cols),
                 slab_.value(weight_), int(rows), 0.f, columns, int(cols));
  }
}

size_t ConvTranspose2d::gemm_work_bytes(const Context& ctx, Dims x) const {
  const ConvGeometry g = adjoint_geometry(x);
  return config_.streamed ? streamed_gemm_workspace_bytes(ctx, int(g.rows()), int(g.columns()), config_.in_channels) : 0;
}

ConstTensor ConvTranspose2d::forward(const Context& ctx, ConstTensor x) {
  check_input(x.dims);
  Tensor y = output_.resize(ctx, output_dims(x.dims));
  if (ctx.on_gpu() && !config_.gemm) {
    cudnn_.prepare(ctx, adjoint_shape(x.dims));
    cudnn_.backward_data(ctx, slab_.value(weight_), x.data, y.data, 0.f);
  } else {
    const ConvGeometry g = adjoint_geometry(x.dims);
    const int64_t rows = g.rows(), cols = g.columns();  // rows = out k k, cols = n h w of x
    const int in = config_.in_channels;
    // Scratch: the columns, x as CNHW, with bf16 x rounded to bfloat16, the GEMM's workspace.
    const int64_t floats = (rows + in) * cols, halves = config_.bf16 ? in * cols : 0;
    const size_t head_bytes = aligned_bytes(sizeof(float) * floats + sizeof(bfloat16_bits) * halves);
    char* work = static_cast<char*>(ctx.scratch(head_bytes + gemm_work_bytes(ctx, x.dims)));
    float* columns = reinterpret_cast<float*>(work);
    const float* x_cnhw = x.data;  // at batch 1 NCHW is CNHW
    if (x.dims.n > 1) {
      nchw_to_cnhw(ctx, x.dims.n, in, x.dims.plane(), x.data, columns + rows * cols);
      x_cnhw = columns + rows * cols;
    }
    bfloat16_bits* x_bf16 = nullptr;
    if (config_.bf16) {
      x_bf16 = reinterpret_cast<bfloat16_bits*>(columns + floats);
      convert_to_bfloat16(ctx, in * cols, x_cnhw, x_bf16);
    }
    gemm_columns(ctx, x.dims, x_cnhw, x_bf16, columns, work + head_bytes);
    col2im(ctx, g, columns, y.data);
  }
  if (bias_ >= 0) add_channel_bias(ctx, y, slab_.value(bias_));
  return y;
}

ConstTensor ConvTranspose2d::forward_inference(const Context& ctx, Dims x, const ConcatOperand& operand,
                                               ChannelTransform output) {
  check_inference(x, operand, output);
  const ConvGeometry g = adjoint_geometry(x);
  const size_t column_bytes = aligned_bytes(sizeof(float) * g.rows() * g.columns());
  char* work = static_cast<char*>(ctx.scratch(column_bytes + gemm_work_bytes(ctx, x)));
  float* columns = reinterpret_cast<float*>(work);
  const Col2imImage image = product_inference(ctx, x, operand, output, columns, work + column_bytes);
  Tensor y = output_.resize(ctx, output_dims(x));
  col2im(ctx, g, columns, y.data, image.f);
  return y;
}

Col2imImage ConvTranspose2d::forward_inference_columns(const Context& ctx, Dims x, const ConcatOperand& operand,
                                                       ChannelTransform output) {
  check_inference(x, operand, output);
  const ConvGeometry g = adjoint_geometry(x);
  STREHL_REQUIRE(g.columns() < (int64_t(1) << 31) && output_dims(x).count() < (int64_t(1) << 31), "transposed conv '",
                 slab_.tensor(weight_).name, "': input ", x.str(), " is too large to be read as columns (2^31 values)");
  if (columns_.size() < g.rows() * g.columns()) columns_ = Buffer<float>(ctx, {g.rows() * g.columns()});
  // The split sums stay in the workspace until the next level's concat has read them: this layer's own.
  const int64_t work_floats = int64_t(gemm_work_bytes(ctx, x) / sizeof(float));
  if (work_floats > 0 && columns_work_.size() < work_floats) columns_work_ = Buffer<float>(ctx, {work_floats});
  static const bool leave_split = env_switch(kConcatSplitSums);
  SplitSums sums;
  return product_inference(ctx, x, operand, output, columns_.data(), columns_work_.data(), leave_split ? &sums : nullptr);
}

void ConvTranspose2d::check_inference(Dims x, const ConcatOperand& operand, const ChannelTransform& output) const {
  const std::string& name = slab_.tensor(weight_).name;
  STREHL_REQUIRE(config_.gemm, "transposed conv '", name, "': the fused inference forward is for GEMM layers (gemm)");
  STREHL_REQUIRE(!output.bias, "transposed conv '", name, "': the layer adds its own bias");
  STREHL_REQUIRE(prepared_ || !(config_.bf16 || config_.streamed), "transposed conv '", name,
                 "': bf16 or streamed forward before prepare_inference()");
  check_input(x);
  STREHL_REQUIRE(operand.rows() == x.c && operand.columns() == int64_t(x.n) * x.plane(), "transposed conv '", name,
                 "': the operand's ", operand.rows(), " x ", operand.columns(),
                 " values do not match the input ", x.str());
}

// The product of the fused inference forward into columns, and the image they make with `output` and the bias.
Col2imImage ConvTranspose2d::product_inference(const Context& ctx, Dims x, const ConcatOperand& operand,
                                               ChannelTransform output, float* columns, void* partials,
                                               SplitSums* unsummed) {
  const ConvGeometry g = adjoint_geometry(x);
  const int rows = int(g.rows());
  // The streamed kernel gathers the operand itself where it takes the shape, else the concat writes it first.
  static const bool gather_switch = env_switch(kStreamedGatherConcat);
  const bool gather = config_.streamed && gather_switch;
  bool gathered = false;
  if (gather && config_.bf16)
    gathered = streamed_gemm_gathered(ctx, rows, weight_bf16_.data(), operand, columns, partials, streamed_counts_);
  else if (gather)
    gathered = streamed_gemm_gathered(ctx, rows, weight_rows_.data(), operand, columns, partials, streamed_counts_);
  if (!gathered && config_.bf16) {
    if (operand_bf16_.size() < x.count()) operand_bf16_ = Buffer<bfloat16_bits>(ctx, {x.count()});
    concat_transformed_cnhw(ctx, operand, operand_bf16_.data());
    gemm_columns(ctx, x, nullptr, operand_bf16_.data(), columns, partials, unsummed);
  } else if (!gathered) {
    Tensor stored = operand_.resize(ctx, x);
    concat_transformed_cnhw(ctx, operand, stored.data);
    gemm_columns(ctx, x, stored.data, nullptr, columns, partials, unsummed);
  }
  if (bias_ >= 0) output.bias = slab_.value(bias_);
  return Col2imImage(g, unsummed && !gathered ? *unsummed : SplitSums{columns, 1, g.rows() * g.columns()}, output);
}

ConstTensor ConvTranspose2d::backward(const Context& ctx, ConstTensor x, ConstTensor dy, InputGrad input_grad) {
  check_input(x.dims);
  STREHL_REQUIRE(dy.dims == output_dims(x.dims), "transposed conv '", slab_.tensor(weight_).name,
                 "': output gradient ", dy.dims.str(), " does not match the output ", output_dims(x.dims).str());
  const float* w = slab_.value(weight_);
  float* dw = slab_.grad(weight_);
  if (bias_ >= 0) accumulate_channel_sums(ctx, dy, slab_.grad(bias_));
  Tensor dx{};
  if (input_grad == InputGrad::compute) dx = input_grad_.resize(ctx, x.dims);
  if (ctx.on_gpu() && !config_.gemm) {
    cudnn_.prepare(ctx, adjoint_shape(x.dims));
    // The adjoint convolution reads dy (its input) and x (its output gradient).
    cudnn_.backward_filter(ctx, dy.data, x.data, dw, 1.f);
    if (dx.data) cudnn_.forward(ctx, dy.data, w, dx.data, 0.f);
    return dx;
  }
  const ConvGeometry g = adjoint_geometry(x.dims);
  const int64_t rows = g.rows(), cols = g.columns();
  const int in = config_.in_channels;
  float* columns = static_cast<float*>(ctx.scratch(sizeof(float) * (rows + 2 * in) * cols));
  float* x_cnhw = columns + rows * cols;
  float* dx_cnhw = x_cnhw + in * cols;
  im2col(ctx, g, dy.data, columns);
  nchw_to_cnhw(ctx, x.dims.n, in, x.dims.plane(), x.data, x_cnhw);
  // dw (in x rows) += x (in x cols) * columns^T
  gemm_in_math(ctx, config_.tf32, Transpose::yes, Transpose::no, int(rows), in, int(cols), 1.f, columns, int(cols),
               x_cnhw, int(cols), 1.f, dw, int(rows));
  if (!dx.data) return dx;
  // dx (in x cols) = w (in x rows) * columns
  gemm_in_math(ctx, config_.tf32, Transpose::no, Transpose::no, int(cols), in, int(rows), 1.f, columns, int(cols), w,
               int(rows), 0.f, dx_cnhw, int(cols));
  cnhw_to_nchw(ctx, x.dims.n, in, x.dims.plane(), dx_cnhw, dx.data);
  return dx;
}

}  // namespace strehl::nn
