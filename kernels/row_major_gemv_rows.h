// The warp-a-row kernel of kernels/row_major_gemv.h with what a warp does with its row's sum left to the caller: the
// product's epilogue (the integrator's clip into the delay line takes the SAC action's filtered product's sums as
// they come: Integrator::integrate_product). CUDA translation units only.
#pragma once
#include <cstdint>

#include "engine/core/context.h"
#include "engine/core/env_switch.h"
#include "kernels/launch.h"
#include "kernels/row_major_gemv.h"

namespace strehl {

#if defined(__CUDACC__)
namespace row_major_gemv_detail {

constexpr int kThreads = 256, kRowsPerBlock = kThreads / 32;

template <int V> struct Vector;
template <> struct Vector<1> { using type = float; };
template <> struct Vector<2> { using type = float2; };
template <> struct Vector<4> { using type = float4; };

__device__ inline float dot(float w, float v) { return w * v; }
__device__ inline float dot(float2 w, float2 v) { return fmaf(w.y, v.y, w.x * v.x); }
__device__ inline float dot(float4 w, float4 v) { return fmaf(w.w, v.w, fmaf(w.z, v.z, fmaf(w.y, v.y, w.x * v.x))); }

// Block: kRowsPerBlock rows, a warp each. Lane l sums the row's vectors l, l + 32, ...: Loads of them loaded before
// any is used (128 bytes a lane in flight), then the warp's butterfly; lane 0 calls finish(row, column, sum).
template <int N, int V, class Finish>
__global__ void __launch_bounds__(kThreads)
    row_major_gemv_kernel(int m, int k, const float* __restrict__ a, const float* __restrict__ x, int ldx, Finish finish) {
  using Vec = typename Vector<V>::type;
  constexpr int Loads = 32 / V;
  const int lane = threadIdx.x % 32, row = blockIdx.x * kRowsPerBlock + threadIdx.x / 32;
  const float* ar = a + int64_t(row < m ? row : 0) * k;
  if (row < m && lane == 0) prefetch_inside_to_l2(ar, sizeof(float) * size_t(k));  // before the wait: a hint
  dependent_kernel_prologue();
  if (row >= m) return;
  const int vectors = k / V;
  const Vec* av = reinterpret_cast<const Vec*>(ar);
  float sum[N];
#pragma unroll
  for (int e = 0; e < N; ++e) sum[e] = 0.f;
  for (int base = 0; base < vectors; base += 32 * Loads) {
    Vec w[Loads];
#pragma unroll
    for (int u = 0; u < Loads; ++u) {
      const int i = base + u * 32 + lane;
      w[u] = i < vectors ? __ldg(av + i) : Vec{};
    }
#pragma unroll
    for (int u = 0; u < Loads; ++u) {
      const int i = base + u * 32 + lane;
      if (i < vectors)
#pragma unroll
        for (int e = 0; e < N; ++e) sum[e] += dot(w[u], __ldg(reinterpret_cast<const Vec*>(x + int64_t(e) * ldx) + i));
    }
  }
#pragma unroll
  for (int e = 0; e < N; ++e) {
#pragma unroll
    for (int offset = 16; offset > 0; offset /= 2) sum[e] += __shfl_xor_sync(0xffffffffu, sum[e], offset);
    if (lane == 0) finish(row, e, sum[e]);
  }
}

template <int N, class Finish>
void launch_columns(const Context& ctx, int m, int k, int width, const float* a, const float* x, int ldx,
                    const Finish& finish) {
  const dim3 grid((m + kRowsPerBlock - 1) / kRowsPerBlock);
  const auto stream = static_cast<cudaStream_t>(ctx.stream());
  if (width == 4) launch_maybe_dependent(true, row_major_gemv_kernel<N, 4, Finish>, grid, dim3(kThreads), 0, stream, m, k, a, x, ldx, finish);
  else if (width == 2) launch_maybe_dependent(true, row_major_gemv_kernel<N, 2, Finish>, grid, dim3(kThreads), 0, stream, m, k, a, x, ldx, finish);
  else launch_maybe_dependent(true, row_major_gemv_kernel<N, 1, Finish>, grid, dim3(kThreads), 0, stream, m, k, a, x, ldx, finish);
}

}  // namespace row_major_gemv_detail

// The widest vector (4, 2 or 1 floats) that every row of a (m x k) and every column of x (ldx apart) start aligned to.
inline int row_major_gemv_width(int n, int k, const float* a, const float* x, int ldx) {
  const auto fits = [&](int v) {
    const auto aligned = [v](const float* p) { return reinterpret_cast<uintptr_t>(p) % (4 * v) == 0; };
    return k % v == 0 && aligned(a) && aligned(x) && (n == 1 || ldx % v == 0);
  };
  return fits(4) ? 4 : fits(2) ? 2 : 1;
}

// finish(row, column, sum of A's row times x's column) for every row and column by the warp-a-row kernel, where it
// takes the product (the GPU, 1 to kRowMajorGemvMaxColumns columns, STREHL_ROW_MAJOR_GEMV on); false, nothing done,
// elsewhere.
template <class Finish>
bool row_major_gemv_rows(const Context& ctx, int m, int n, int k, const float* a, const float* x, int ldx,
                         const Finish& finish) {
  static const bool on = env_switch(kRowMajorGemv);
  if (!on || !ctx.on_gpu() || m < 1 || k < 1 || n < 1 || n > kRowMajorGemvMaxColumns) return false;
  using namespace row_major_gemv_detail;
  const int width = row_major_gemv_width(n, k, a, x, ldx);
  if (n == 1) launch_columns<1>(ctx, m, k, width, a, x, ldx, finish);
  else if (n == 2) launch_columns<2>(ctx, m, k, width, a, x, ldx, finish);
  else if (n == 3) launch_columns<3>(ctx, m, k, width, a, x, ldx, finish);
  else launch_columns<4>(ctx, m, k, width, a, x, ldx, finish);
  return true;
}
#endif

}  // namespace strehl
