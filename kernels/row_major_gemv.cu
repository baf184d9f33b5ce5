#include "kernels/row_major_gemv.h"

#include <algorithm>
#include <cstdint>
#include <type_traits>

#include "engine/core/env_switch.h"
#include "kernels/launch.h"
#include "kernels/row_major_gemv_rows.h"

namespace strehl {

#if !defined(__CUDACC__)
template <class... Unused>
bool launched_without_cuda(const Unused&...) {
  fail("internal: a GPU launch from a translation unit compiled without CUDA");
  return false;
}
#endif

#if defined(__CUDACC__)
namespace {

using namespace row_major_gemv_detail;

// The warp-a-row kernel's plain epilogue: y = alpha x the sum.
struct StoreScaled {
  float alpha;
  float* y;
  int ldy;
  __device__ void operator()(int row, int e, float sum) const { y[int64_t(e) * ldy + row] = alpha * sum; }
};

// Long rows (the command matrix, 1258 x 10.3k in the paper system, where a warp a row keeps too few loads in flight):
// a block of kLongRows rows, its threads over k (thread t the rows' vectors t, t + kThreads, ...), the U steps' loads of
// every row and of x issued before any is used; the threads' sums then meet by butterflies and across the warps in warp
// order (deterministic). W: float or bfloat16 weights (the bf16 command matrix), widened to float; x and sums float.
constexpr int kLongRows = 4;
template <class W, int V> struct Raw;
template <> struct Raw<float, 4> { using type = float4; };
template <> struct Raw<float, 1> { using type = float; };
template <> struct Raw<bfloat16_bits, 4> { using type = uint2; };
template <> struct Raw<bfloat16_bits, 1> { using type = bfloat16_bits; };
__device__ inline float4 widen(float4 w) { return w; }
__device__ inline float widen(float w) { return w; }
__device__ inline float widen(bfloat16_bits w) { return from_bfloat16(w); }
__device__ inline float4 widen(uint2 w) { return widen_bfloat16x4(w); }

// The sums of rows row0 .. row0 + kLongRows - 1 into y, by every thread of the block (warp_sums: the block's shared
// scratch).
template <int N, int U, class W, int V>
__device__ __forceinline__ void long_row_group(int row0, int m, int k, float alpha, const W* __restrict__ a,
                                               const float* __restrict__ x, int ldx, float* __restrict__ y, int ldy,
                                               float (&warp_sums)[kThreads / 32][kLongRows * N]) {
  using RawW = typename Raw<W, V>::type;
  using Vec = typename Vector<V>::type;
  const int vectors = k / V, lane = threadIdx.x % 32, warp = threadIdx.x / 32;
  const RawW* rows[kLongRows];  // rows past m read row m - 1 (their sums are not written)
#pragma unroll
  for (int r = 0; r < kLongRows; ++r)
    rows[r] = reinterpret_cast<const RawW*>(a + int64_t(row0 + r < m ? row0 + r : m - 1) * k);
  float sum[kLongRows][N];
#pragma unroll
  for (int r = 0; r < kLongRows; ++r)
#pragma unroll
    for (int e = 0; e < N; ++e) sum[r][e] = 0.f;
  auto add = [&](const RawW (&w)[kLongRows], const Vec (&xv)[N]) {
#pragma unroll
    for (int r = 0; r < kLongRows; ++r)
#pragma unroll
      for (int e = 0; e < N; ++e) sum[r][e] += dot(widen(w[r]), xv[e]);
  };
  // whole rounds of U steps: every load unconditional, all issued before the first product
  const int whole = vectors / (U * kThreads) * (U * kThreads);
  for (int base = threadIdx.x; base < whole; base += U * kThreads) {
    RawW w[U][kLongRows];
    Vec xv[U][N];
#pragma unroll
    for (int u = 0; u < U; ++u) {
#pragma unroll
      for (int r = 0; r < kLongRows; ++r) w[u][r] = __ldg(rows[r] + base + u * kThreads);
#pragma unroll
      for (int e = 0; e < N; ++e) xv[u][e] = __ldg(reinterpret_cast<const Vec*>(x + int64_t(e) * ldx) + base + u * kThreads);
    }
#pragma unroll
    for (int u = 0; u < U; ++u) add(w[u], xv[u]);
  }
  for (int i = whole + threadIdx.x; i < vectors; i += kThreads) {  // the rest, a step at a time
    RawW w[kLongRows];
    Vec xv[N];
#pragma unroll
    for (int r = 0; r < kLongRows; ++r) w[r] = __ldg(rows[r] + i);
#pragma unroll
    for (int e = 0; e < N; ++e) xv[e] = __ldg(reinterpret_cast<const Vec*>(x + int64_t(e) * ldx) + i);
    add(w, xv);
  }
#pragma unroll
  for (int r = 0; r < kLongRows; ++r)
#pragma unroll
    for (int e = 0; e < N; ++e) {
#pragma unroll
      for (int offset = 16; offset > 0; offset /= 2) sum[r][e] += __shfl_xor_sync(0xffffffffu, sum[r][e], offset);
      if (lane == 0) warp_sums[warp][r * N + e] = sum[r][e];
    }
  __syncthreads();
  if (threadIdx.x < kLongRows * N) {
    const int r = threadIdx.x / N, e = threadIdx.x % N;
    float total = warp_sums[0][threadIdx.x];
#pragma unroll
    for (int w = 1; w < kThreads / 32; ++w) total += warp_sums[w][threadIdx.x];
    if (row0 + r < m) y[int64_t(e) * ldy + row0 + r] = alpha * total;
  }
}

// Narrow: a grid of fewer blocks than row groups (a narrow product, STREHL_LINEAR_BLOCKS), each block taking its groups
// in turn, its next group's rows asked of L2 first so that the matrix's stream goes on through this group's sums. Each
// group's sums are the same either way.
template <int N, int U, class W, int V, bool Narrow>
__global__ void __launch_bounds__(kThreads)
    long_row_gemv_kernel(int m, int k, float alpha, const W* __restrict__ a, const float* __restrict__ x, int ldx,
                         float* __restrict__ y, int ldy) {
  __shared__ float warp_sums[kThreads / 32][kLongRows * N];
  dependent_kernel_prologue();
  if constexpr (!Narrow) {
    long_row_group<N, U, W, V>(blockIdx.x * kLongRows, m, k, alpha, a, x, ldx, y, ldy, warp_sums);
  } else {
    for (int row0 = blockIdx.x * kLongRows; row0 < m; row0 += gridDim.x * kLongRows) {
      const int next = row0 + gridDim.x * kLongRows + int(threadIdx.x);
      if (threadIdx.x < kLongRows && next < m) prefetch_inside_to_l2(a + int64_t(next) * k, sizeof(W) * size_t(k));
      long_row_group<N, U, W, V>(row0, m, k, alpha, a, x, ldx, y, ldy, warp_sums);
      __syncthreads();  // warp_sums read before the next group's writes
    }
  }
}

// U: steps in flight a thread, within about 40 registers of loads. (Twice as many took the fp32 product from 22.3 to
// 18.1 us under ncu on an H200, 49 to 61% of the DRAM's peak, but the paths no faster: fiftieth session.) A narrow grid
// (max_blocks > 0, fewer blocks than row groups) takes twice as many: its few blocks must keep the matrix's stream in
// flight alone. The sums do not depend on U or the grid.
template <int N, class W, int V>
void launch_long_rows(const Context& ctx, int m, int k, float alpha, const W* a, const float* x, int ldx, float* y,
                      int ldy, int max_blocks) {
  constexpr int U = (N == 1 ? 2 : 1) * (sizeof(W) == 2 ? 2 : 1);
  const int groups = (m + kLongRows - 1) / kLongRows;
  const cudaStream_t stream = static_cast<cudaStream_t>(ctx.stream());
  if (max_blocks > 0 && max_blocks < groups)
    launch_maybe_dependent(true, long_row_gemv_kernel<N, 2 * U, W, V, true>, dim3(max_blocks), dim3(kThreads), 0, stream,
                           m, k, alpha, a, x, ldx, y, ldy);
  else
    launch_maybe_dependent(true, long_row_gemv_kernel<N, U, W, V, false>, dim3(groups), dim3(kThreads), 0, stream, m, k,
                           alpha, a, x, ldx, y, ldy);
}
template <class W>
void launch_long_row_columns(const Context& ctx, int m, int n, int k, bool vectors, float alpha, const W* a,
                             const float* x, int ldx, float* y, int ldy, int max_blocks) {
  auto go = [&](auto columns) {
    constexpr int N = decltype(columns)::value;
    if (vectors) launch_long_rows<N, W, 4>(ctx, m, k, alpha, a, x, ldx, y, ldy, max_blocks);
    else launch_long_rows<N, W, 1>(ctx, m, k, alpha, a, x, ldx, y, ldy, max_blocks);
  };
  if (n == 1) go(std::integral_constant<int, 1>{});
  else if (n == 2) go(std::integral_constant<int, 2>{});
  else if (n == 3) go(std::integral_constant<int, 3>{});
  else go(std::integral_constant<int, 4>{});
}

}  // namespace
#endif

bool row_major_gemv(const Context& ctx, int m, int n, int k, float alpha, const float* a, const float* x, int ldx,
                    float* y, int ldy, int max_blocks) {
  static const bool on = env_switch(kRowMajorGemv);
  if (!on || !ctx.on_gpu() || m < 1 || k < 1 || n < 1 || n > kRowMajorGemvMaxColumns) return false;
#if defined(__CUDACC__)
  static const bool long_rows = env_switch(kLongRowGemv);
  if ((long_rows || max_blocks > 0) && k >= kLongRowGemvLength) {
    launch_long_row_columns(ctx, m, n, k, row_major_gemv_width(n, k, a, x, ldx) == 4, alpha, a, x, ldx, y, ldy,
                            max_blocks);
    return true;
  }
  return row_major_gemv_rows(ctx, m, n, k, a, x, ldx, StoreScaled{alpha, y, ldy});
#else
  return launched_without_cuda(alpha, a, x, ldx, y, ldy, max_blocks);
#endif
}

bool row_major_gemv(const Context& ctx, int m, int n, int k, float alpha, const bfloat16_bits* a, const float* x,
                    int ldx, float* y, int ldy, int max_blocks) {
  if (!ctx.on_gpu() || m < 1 || k < 1 || n < 1) return false;
#if defined(__CUDACC__)
  const bool vectors = k % 4 == 0 && reinterpret_cast<uintptr_t>(a) % 8 == 0 &&
                       reinterpret_cast<uintptr_t>(x) % 16 == 0 && (n == 1 || ldx % 4 == 0);
  for (int e = 0; e < n; e += kRowMajorGemvMaxColumns)  // each column's sums alone: the same bits whatever n
    launch_long_row_columns(ctx, m, std::min(n - e, kRowMajorGemvMaxColumns), k, vectors, alpha, a,
                            x + int64_t(e) * ldx, ldx, y + int64_t(e) * ldy, ldy, max_blocks);
  return true;
#else
  return launched_without_cuda(alpha, a, x, ldx, y, ldy, max_blocks);
#endif
}

}  // namespace strehl
