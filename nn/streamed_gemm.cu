#include "nn/streamed_gemm.h"

#include "kernels/launch.h"

namespace strehl::nn {

#if defined(__CUDACC__)
namespace {

constexpr int kThreads = 256, kWarps = kThreads / 32, kRowsPerBlock = 4;

__device__ inline void load4(const float* p, float v[4]) {
  const float4 q = __ldg(reinterpret_cast<const float4*>(p));
  v[0] = q.x, v[1] = q.y, v[2] = q.z, v[3] = q.w;
}
__device__ inline void load4(const bfloat16_bits* p, float v[4]) {
  const uint2 q = __ldg(reinterpret_cast<const uint2*>(p));
  v[0] = from_bfloat16(bfloat16_bits(q.x & 0xffffu)), v[1] = from_bfloat16(bfloat16_bits(q.x >> 16));
  v[2] = from_bfloat16(bfloat16_bits(q.y & 0xffffu)), v[3] = from_bfloat16(bfloat16_bits(q.y >> 16));
}
__device__ inline float load1(const float* p) { return __ldg(p); }
__device__ inline float load1(const bfloat16_bits* p) { return from_bfloat16(__ldg(p)); }

// Block b: rows 4b .. 4b + 3 of w. Thread t takes k-quads t, t + 256, ...; its N x 4 products per
// quad reuse four x rows (L2-resident: k x n is at most 512 KB). Warp shuffles, then the eight warps'
// partials summed in warp order.
template <class T, int N>
__global__ void streamed_gemm_kernel(int m, int n, int k, const T* __restrict__ w, const T* __restrict__ x,
                                     float* __restrict__ y) {
  const int row0 = blockIdx.x * kRowsPerBlock;
  float acc[kRowsPerBlock][N];
#pragma unroll
  for (int r = 0; r < kRowsPerBlock; ++r)
#pragma unroll
    for (int p = 0; p < N; ++p) acc[r][p] = 0.f;
  for (int kk = threadIdx.x * 4; kk < k; kk += kThreads * 4) {
    float xv[4][N];
#pragma unroll
    for (int j = 0; j < 4; ++j)
#pragma unroll
      for (int p = 0; p < N; ++p) xv[j][p] = p < n ? load1(x + int64_t(kk + j) * n + p) : 0.f;
#pragma unroll
    for (int r = 0; r < kRowsPerBlock; ++r) {
      if (row0 + r >= m) break;
      float wv[4];
      load4(w + int64_t(row0 + r) * k + kk, wv);
#pragma unroll
      for (int j = 0; j < 4; ++j)
#pragma unroll
        for (int p = 0; p < N; ++p) acc[r][p] = fmaf(wv[j], xv[j][p], acc[r][p]);
    }
  }
  __shared__ float partial[kWarps][kRowsPerBlock * N];
  const int lane = threadIdx.x % 32, warp = threadIdx.x / 32;
#pragma unroll
  for (int r = 0; r < kRowsPerBlock; ++r)
#pragma unroll
    for (int p = 0; p < N; ++p) {
      float v = acc[r][p];
      for (int offset = 16; offset > 0; offset /= 2) v += __shfl_down_sync(0xffffffffu, v, offset);
      if (lane == 0) partial[warp][r * N + p] = v;
    }
  __syncthreads();
  for (int i = threadIdx.x; i < kRowsPerBlock * N; i += kThreads) {
    const int r = i / N, p = i % N;
    if (row0 + r >= m || p >= n) continue;
    float sum = 0.f;
    for (int v = 0; v < kWarps; ++v) sum += partial[v][i];
    y[int64_t(row0 + r) * n + p] = sum;
  }
}

template <class T>
bool launch(const Context& ctx, int m, int n, int k, const T* w, const T* x, float* y) {
  const bool aligned = reinterpret_cast<uintptr_t>(w) % (4 * sizeof(T)) == 0 && k % 4 == 0;
  if (!ctx.on_gpu() || n < 1 || n > 16 || !aligned || m < 1) return false;
  const dim3 grid((m + kRowsPerBlock - 1) / kRowsPerBlock);
  auto stream = static_cast<cudaStream_t>(ctx.stream());
  if (n == 1) streamed_gemm_kernel<T, 1><<<grid, kThreads, 0, stream>>>(m, n, k, w, x, y);
  else if (n == 2) streamed_gemm_kernel<T, 2><<<grid, kThreads, 0, stream>>>(m, n, k, w, x, y);
  else if (n <= 4) streamed_gemm_kernel<T, 4><<<grid, kThreads, 0, stream>>>(m, n, k, w, x, y);
  else if (n <= 8) streamed_gemm_kernel<T, 8><<<grid, kThreads, 0, stream>>>(m, n, k, w, x, y);
  else streamed_gemm_kernel<T, 16><<<grid, kThreads, 0, stream>>>(m, n, k, w, x, y);
  STREHL_LAUNCH_CHECK();
  return true;
}

}  // namespace

bool streamed_gemm(const Context& ctx, int m, int n, int k, const float* w, const float* x, float* y) {
  return launch(ctx, m, n, k, w, x, y);
}
bool streamed_gemm(const Context& ctx, int m, int n, int k, const bfloat16_bits* w, const bfloat16_bits* x, float* y) {
  return launch(ctx, m, n, k, w, x, y);
}
#else
bool streamed_gemm(const Context&, int, int, int, const float*, const float*, float*) { return false; }
bool streamed_gemm(const Context&, int, int, int, const bfloat16_bits*, const bfloat16_bits*, float*) { return false; }
#endif

void transpose_matrix(const Context& ctx, int64_t rows, int64_t cols, const float* in, float* out) {
  for_each(ctx, rows * cols, [=] STREHL_HD(int64_t i) {
    const int64_t c = i / rows, r = i % rows;  // out row c, column r: consecutive i read a column of in
    out[i] = in[r * cols + c];
  });
}

}  // namespace strehl::nn
