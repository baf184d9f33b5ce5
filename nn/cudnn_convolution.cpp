#include "nn/cudnn_convolution.h"

#include <algorithm>
#include <cstdlib>
#include <string>

#include "engine/core/error.h"
#include "nn/channel_bias.h"
#include "nn/cudnn_support.h"

namespace strehl::nn {

#ifdef STREHL_WITH_CUDNN

namespace {
// STREHL_CUDNN_FIND=1: every convolution chooses its algorithms by timing them (like PyTorch's
// cudnn.benchmark), to compare with the heuristics on a whole network without a rebuild.
bool measured_by_environment() {
  static const bool on = [] {
    const char* v = std::getenv("STREHL_CUDNN_FIND");
    return v && std::string(v) == "1";
  }();
  return on;
}

bool uses_tensor_cores(cudnnMathType_t m) { return m == CUDNN_TENSOR_OP_MATH || m == CUDNN_TENSOR_OP_MATH_ALLOW_CONVERSION; }

// The fastest choice (heuristic or measured) that is deterministic (no atomics: a run, a graph replay
// and a rerun give the same bits) and allowed by the math mode (strict fp32: no tensor cores), else
// the fallback, a deterministic algorithm every shape supports.
template <class Perf, class Algo>
Algo pick(const Perf* results, int count, bool tf32, Algo fallback) {
  for (int i = 0; i < count; ++i)
    if (results[i].status == CUDNN_STATUS_SUCCESS && results[i].determinism == CUDNN_DETERMINISTIC &&
        (tf32 || !uses_tensor_cores(results[i].mathType)))
      return results[i].algo;
  return fallback;
}
}  // namespace

struct CudnnConvolution::Plan {
  ConvolutionShape shape{};
  TensorDescriptor x, y, bias;
  cudnnFilterDescriptor_t w = nullptr;
  cudnnConvolutionDescriptor_t conv = nullptr;
  cudnnActivationDescriptor_t relu = nullptr;
  cudnnConvolutionFwdAlgo_t forward_algo{};
  cudnnConvolutionBwdDataAlgo_t data_algo{};
  cudnnConvolutionBwdFilterAlgo_t filter_algo{};
  size_t forward_bytes = 0, data_bytes = 0, filter_bytes = 0;
  Plan() {
    STREHL_CUDNN_CHECK(cudnnCreateFilterDescriptor(&w));
    STREHL_CUDNN_CHECK(cudnnCreateConvolutionDescriptor(&conv));
    STREHL_CUDNN_CHECK(cudnnCreateActivationDescriptor(&relu));
    STREHL_CUDNN_CHECK(cudnnSetActivationDescriptor(relu, CUDNN_ACTIVATION_RELU, CUDNN_NOT_PROPAGATE_NAN, 0.0));
  }
  ~Plan() {
    cudnnDestroyFilterDescriptor(w);
    cudnnDestroyConvolutionDescriptor(conv);
    cudnnDestroyActivationDescriptor(relu);
  }
};

CudnnConvolution::CudnnConvolution() = default;
CudnnConvolution::~CudnnConvolution() = default;

void CudnnConvolution::prepare(const Context& ctx, const ConvolutionShape& s) {
  if (plan_ && plan_->shape == s) return;
  for (size_t i = 0; i < plans_.size(); ++i)
    if (plans_[i]->shape == s) {
      std::rotate(plans_.begin() + i, plans_.begin() + i + 1, plans_.end());  // most recent last
      plan_ = plans_.back().get();
      return;
    }
  if (plans_.size() == kCachedShapes) plans_.erase(plans_.begin());
  plans_.push_back(std::make_unique<Plan>());
  plan_ = plans_.back().get();
  Plan& p = *plan_;
  cudnnHandle_t h = cudnn(ctx);
  p.shape = s;
  STREHL_REQUIRE(!s.bf16 || s.nhwc, "internal: bf16 convolutions are NHWC only");
  // bf16: tensors and filters in bfloat16, the convolution's compute type fp32 (cuDNN's PSEUDO_BFLOAT16_CONFIG)
  const cudnnDataType_t type = s.bf16 ? CUDNN_DATA_BFLOAT16 : CUDNN_DATA_FLOAT;
  p.x.set(s.input, s.nhwc, type);
  STREHL_CUDNN_CHECK(cudnnSetFilter4dDescriptor(p.w, type, s.nhwc ? CUDNN_TENSOR_NHWC : CUDNN_TENSOR_NCHW,
                                                s.out_channels, s.input.c, s.kernel_h, s.kernel_w));
  STREHL_CUDNN_CHECK(cudnnSetConvolution2dDescriptor(p.conv, s.padding, s.padding, s.stride, s.stride, 1, 1,
                                                     CUDNN_CROSS_CORRELATION, CUDNN_DATA_FLOAT));
  const bool tensor_cores = s.tf32 || s.bf16;
  STREHL_CUDNN_CHECK(cudnnSetConvolutionMathType(p.conv, tensor_cores ? CUDNN_TENSOR_OP_MATH : CUDNN_FMA_MATH));
  int n, c, oh, ow;
  STREHL_CUDNN_CHECK(cudnnGetConvolution2dForwardOutputDim(p.conv, p.x.get(), p.w, &n, &c, &oh, &ow));
  Dims y = s.output();
  STREHL_REQUIRE(n == y.n && c == y.c && oh == y.h && ow == y.w, "internal: cuDNN output shape (", n, " x ", c,
                 " x ", oh, " x ", ow, ") differs from ", y.str());
  p.y.set(y, s.nhwc, type);
  p.bias.set({1, s.out_channels, 1, 1});

  const bool measured = s.measured || measured_by_environment();
  // cudnnFind times each algorithm once: the first timing of a shape includes loading its kernels
  // (the first layers of the SAC networks, the first shapes planned, got cuDNN's FMA engine at twice
  // the TF32 kernel's time). So each Find runs twice and the second, warm, ranking is used.
  const int finds = measured ? 2 : 1;
  int found = 0;
  cudnnConvolutionFwdAlgoPerf_t forward[CUDNN_CONVOLUTION_FWD_ALGO_COUNT];
  if (measured)  // times each algorithm on buffers cuDNN allocates itself (once per shape)
    for (int i = 0; i < finds; ++i)
      STREHL_CUDNN_CHECK(cudnnFindConvolutionForwardAlgorithm(h, p.x.get(), p.w, p.conv, p.y.get(),
                                                              CUDNN_CONVOLUTION_FWD_ALGO_COUNT, &found, forward));
  else
    STREHL_CUDNN_CHECK(cudnnGetConvolutionForwardAlgorithm_v7(h, p.x.get(), p.w, p.conv, p.y.get(),
                                                              CUDNN_CONVOLUTION_FWD_ALGO_COUNT, &found, forward));
  p.forward_algo = pick(forward, found, tensor_cores, CUDNN_CONVOLUTION_FWD_ALGO_IMPLICIT_GEMM);
  STREHL_CUDNN_CHECK(cudnnGetConvolutionForwardWorkspaceSize(h, p.x.get(), p.w, p.conv, p.y.get(), p.forward_algo,
                                                             &p.forward_bytes));

  cudnnConvolutionBwdDataAlgoPerf_t data[CUDNN_CONVOLUTION_BWD_DATA_ALGO_COUNT];
  if (measured)
    for (int i = 0; i < finds; ++i)
      STREHL_CUDNN_CHECK(cudnnFindConvolutionBackwardDataAlgorithm(h, p.w, p.y.get(), p.conv, p.x.get(),
                                                                   CUDNN_CONVOLUTION_BWD_DATA_ALGO_COUNT, &found, data));
  else
    STREHL_CUDNN_CHECK(cudnnGetConvolutionBackwardDataAlgorithm_v7(h, p.w, p.y.get(), p.conv, p.x.get(),
                                                                   CUDNN_CONVOLUTION_BWD_DATA_ALGO_COUNT, &found, data));
  p.data_algo = pick(data, found, tensor_cores, CUDNN_CONVOLUTION_BWD_DATA_ALGO_1);
  STREHL_CUDNN_CHECK(cudnnGetConvolutionBackwardDataWorkspaceSize(h, p.w, p.y.get(), p.conv, p.x.get(), p.data_algo,
                                                                  &p.data_bytes));

  cudnnConvolutionBwdFilterAlgoPerf_t filter[CUDNN_CONVOLUTION_BWD_FILTER_ALGO_COUNT];
  if (measured)
    for (int i = 0; i < finds; ++i)
      STREHL_CUDNN_CHECK(cudnnFindConvolutionBackwardFilterAlgorithm(
          h, p.x.get(), p.y.get(), p.conv, p.w, CUDNN_CONVOLUTION_BWD_FILTER_ALGO_COUNT, &found, filter));
  else
    STREHL_CUDNN_CHECK(cudnnGetConvolutionBackwardFilterAlgorithm_v7(
        h, p.x.get(), p.y.get(), p.conv, p.w, CUDNN_CONVOLUTION_BWD_FILTER_ALGO_COUNT, &found, filter));
  p.filter_algo = pick(filter, found, tensor_cores, CUDNN_CONVOLUTION_BWD_FILTER_ALGO_1);
  STREHL_CUDNN_CHECK(cudnnGetConvolutionBackwardFilterWorkspaceSize(h, p.x.get(), p.y.get(), p.conv, p.w,
                                                                    p.filter_algo, &p.filter_bytes));
}

void CudnnConvolution::forward(const Context& ctx, const void* x, const void* w, void* y, float beta) const {
  const Plan& p = *plan_;
  const float one = 1.f;
  void* work = p.forward_bytes ? ctx.scratch(p.forward_bytes) : nullptr;
  STREHL_CUDNN_CHECK(cudnnConvolutionForward(cudnn(ctx), &one, p.x.get(), x, p.w, w, p.conv, p.forward_algo, work,
                                             p.forward_bytes, &beta, p.y.get(), y));
}

bool CudnnConvolution::forward_bias_relu(const Context& ctx, const float* x, const float* w, const float* bias,
                                         float* y) const {
  const Plan& p = *plan_;
  if (!fused_relu_passes() || p.shape.bf16) return false;
  const float one = 1.f, zero = 0.f;
  void* work = p.forward_bytes ? ctx.scratch(p.forward_bytes) : nullptr;
  // z (the residual input) is y scaled by alpha2 = 0: it does not contribute.
  STREHL_CUDNN_CHECK(cudnnConvolutionBiasActivationForward(cudnn(ctx), &one, p.x.get(), x, p.w, w, p.conv,
                                                           p.forward_algo, work, p.forward_bytes, &zero, p.y.get(), y,
                                                           p.bias.get(), bias, p.relu, p.y.get(), y));
  return true;
}

void CudnnConvolution::backward_data(const Context& ctx, const void* w, const void* dy, void* dx,
                                     float beta) const {
  const Plan& p = *plan_;
  const float one = 1.f;
  void* work = p.data_bytes ? ctx.scratch(p.data_bytes) : nullptr;
  STREHL_CUDNN_CHECK(cudnnConvolutionBackwardData(cudnn(ctx), &one, p.w, w, p.y.get(), dy, p.conv, p.data_algo, work,
                                                  p.data_bytes, &beta, p.x.get(), dx));
}

void CudnnConvolution::backward_filter(const Context& ctx, const void* x, const void* dy, void* dw,
                                       float beta) const {
  const Plan& p = *plan_;
  const float one = 1.f;
  void* work = p.filter_bytes ? ctx.scratch(p.filter_bytes) : nullptr;
  STREHL_CUDNN_CHECK(cudnnConvolutionBackwardFilter(cudnn(ctx), &one, p.x.get(), x, p.y.get(), dy, p.conv,
                                                    p.filter_algo, work, p.filter_bytes, &beta, p.w, dw));
}

std::string CudnnConvolution::describe() const {
  if (!plan_) return "(no plan)";
  const Plan& p = *plan_;
  return "fwd algo " + std::to_string(int(p.forward_algo)) + " (" + std::to_string(p.forward_bytes >> 10) +
         " KiB), bwd-data algo " + std::to_string(int(p.data_algo)) + " (" + std::to_string(p.data_bytes >> 10) +
         " KiB), bwd-filter algo " + std::to_string(int(p.filter_algo)) + " (" + std::to_string(p.filter_bytes >> 10) +
         " KiB)";
}

#else  // built without cuDNN: the layers call these only on a GPU context, which then reports why not.

struct CudnnConvolution::Plan {};
CudnnConvolution::CudnnConvolution() = default;
CudnnConvolution::~CudnnConvolution() = default;
void CudnnConvolution::prepare(const Context& ctx, const ConvolutionShape&) { ctx.cudnn_handle(); }
void CudnnConvolution::forward(const Context& ctx, const void*, const void*, void*, float) const {
  ctx.cudnn_handle();
}
bool CudnnConvolution::forward_bias_relu(const Context& ctx, const float*, const float*, const float*, float*) const {
  ctx.cudnn_handle();
  return false;
}
void CudnnConvolution::backward_data(const Context& ctx, const void*, const void*, void*, float) const {
  ctx.cudnn_handle();
}
void CudnnConvolution::backward_filter(const Context& ctx, const void*, const void*, void*, float) const {
  ctx.cudnn_handle();
}
std::string CudnnConvolution::describe() const { return "(built without cuDNN)"; }

#endif

}  // namespace strehl::nn
