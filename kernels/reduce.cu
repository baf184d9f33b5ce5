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
// Piece i of a segment cut into `chunks` pieces of `chunk` values (the last one shorter): its first
// value (end 0) or one past its last (end 1).
struct ChunkOffset {
  int64_t length, chunk;
  int chunks, end;
  __host__ __device__ int64_t operator()(int i) const {
    const int64_t within = int64_t(i % chunks + end) * chunk;
    return int64_t(i / chunks) * length + (within < length ? within : length);
  }
};
// Long enough that a chunk keeps a CUB block busy, short enough that a plane spreads over the SMs.
constexpr int64_t kChunkLength = 8192;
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
    // CUB reduces a segment in one block: the science camera's 1-6 PSF planes of 1M pixels took 80 us
    // a frame on an H100 (session 35's timeline). So a long segment is cut into chunks, their maxima
    // reduced in a second pass; a maximum is exact in any order, so the result is the same.
    auto stream = static_cast<cudaStream_t>(ctx.stream());
    const int chunks = int(std::clamp<int64_t>(length / kChunkLength, 1, std::max(1, 512 / segments)));
    const int64_t chunk = (length + chunks - 1) / chunks;
    const int pieces = segments * chunks;
    auto begins = thrust::make_transform_iterator(thrust::counting_iterator<int>(0), ChunkOffset{length, chunk, chunks, 0});
    auto ends = thrust::make_transform_iterator(thrust::counting_iterator<int>(0), ChunkOffset{length, chunk, chunks, 1});
    auto reduce = [&](void* t, std::size_t& b, const float* i, float* o, int n, auto first, auto last) {
      STREHL_CUDA_CHECK(cub::DeviceSegmentedReduce::Reduce(t, b, i, o, n, first, last, MaxOp{}, -3.4e38f, stream));
    };
    if (chunks == 1) return gpu_segmented(ctx, in, segments, length, out, reduce);  // short segments: one pass
    std::size_t first_bytes = 0, second_bytes = 0;
    reduce(nullptr, first_bytes, in, out, pieces, begins, ends);
    auto by_chunks = thrust::make_transform_iterator(thrust::counting_iterator<int64_t>(0), SegmentOffset{chunks});
    reduce(nullptr, second_bytes, in, out, segments, by_chunks, by_chunks + 1);
    const std::size_t partial_bytes = aligned_bytes(sizeof(float) * pieces);
    char* scratch = static_cast<char*>(ctx.scratch(partial_bytes + std::max(first_bytes, second_bytes)));
    float* partial = reinterpret_cast<float*>(scratch);
    reduce(scratch + partial_bytes, first_bytes, in, partial, pieces, begins, ends);
    reduce(scratch + partial_bytes, second_bytes, partial, out, segments, by_chunks, by_chunks + 1);
    STREHL_LAUNCH_CHECK();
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
