#include "kernels/reduce.h"

#include <algorithm>
#include <vector>

#include "kernels/launch.h"
#if defined(__CUDACC__)
#include <cub/device/device_reduce.cuh>
#include <cub/device/device_segmented_reduce.cuh>
#include <thrust/iterator/counting_iterator.h>
#include <thrust/iterator/transform_iterator.h>
#endif

namespace strehl {

#if defined(__CUDACC__)
namespace {
struct SegmentOffset {
  int64_t length;
  __host__ __device__ int64_t operator()(int64_t s) const { return s * length; }
};
struct MaxOp {
  __device__ float operator()(float a, float b) const { return a > b ? a : b; }
};

template <class Reduce>
void gpu_segmented(const Context& ctx, const float* in, int segments, int64_t length, float* out, Reduce reduce) {
  auto offsets = thrust::make_transform_iterator(thrust::counting_iterator<int64_t>(0), SegmentOffset{length});
  std::size_t temp_bytes = 0;
  reduce(nullptr, temp_bytes, in, out, segments, offsets, offsets + 1);
  void* temp = ctx.scratch(temp_bytes);
  reduce(temp, temp_bytes, in, out, segments, offsets, offsets + 1);
  STREHL_LAUNCH_CHECK();
}
}  // namespace
#endif

void segmented_sum(const Context& ctx, const float* in, int segments, int64_t length, float* out) {
  if (ctx.on_gpu()) {
#if defined(__CUDACC__)
    auto stream = static_cast<cudaStream_t>(ctx.stream());
    if (segments == 1) {  // one block per segment would leave the card idle: the device-wide sum
      std::size_t temp_bytes = 0;
      STREHL_CUDA_CHECK(cub::DeviceReduce::Sum(nullptr, temp_bytes, in, out, length, stream));
      STREHL_CUDA_CHECK(cub::DeviceReduce::Sum(ctx.scratch(temp_bytes), temp_bytes, in, out, length, stream));
      return;
    }
    gpu_segmented(ctx, in, segments, length, out, [stream](void* t, std::size_t& b, auto i, auto o, int n, auto s, auto e) {
      STREHL_CUDA_CHECK(cub::DeviceSegmentedReduce::Sum(t, b, i, o, n, s, e, stream));
    });
#endif
    return;
  }
#pragma omp parallel for schedule(static) if (segments > 1)
  for (int s = 0; s < segments; ++s) {
    double acc = 0;
    const float* p = in + s * length;
    for (int64_t i = 0; i < length; ++i) acc += p[i];
    out[s] = static_cast<float>(acc);
  }
}

void segmented_max(const Context& ctx, const float* in, int segments, int64_t length, float* out) {
  if (ctx.on_gpu()) {
#if defined(__CUDACC__)
    auto stream = static_cast<cudaStream_t>(ctx.stream());
    gpu_segmented(ctx, in, segments, length, out, [stream](void* t, std::size_t& b, auto i, auto o, int n, auto s, auto e) {
      STREHL_CUDA_CHECK(cub::DeviceSegmentedReduce::Reduce(t, b, i, o, n, s, e, MaxOp{}, -3.4e38f, stream));
    });
#endif
    return;
  }
#pragma omp parallel for schedule(static) if (segments > 1)
  for (int s = 0; s < segments; ++s) {
    const float* p = in + s * length;
    out[s] = *std::max_element(p, p + length);
  }
}

}  // namespace strehl
