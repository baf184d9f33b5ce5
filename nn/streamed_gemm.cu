#include "nn/streamed_gemm.h"

#include <type_traits>

#include "engine/core/env_switch.h"
#include "engine/core/gemm.h"
#include "kernels/launch.h"
#include "kernels/warp_reduce.h"

namespace strehl::nn {
#if defined(__CUDACC__)
namespace {

constexpr int kThreads = 256, kWarps = kThreads / 32, kRowsPerWarp = 4, kRowsPerBlock = kWarps * kRowsPerWarp;
constexpr int kWarpSpan = 128;                      // k values one warp covers per step (32 lanes x 4)
constexpr int kSharedBytes = 48 * 1024;             // x chunk in shared memory, without the opt-in
constexpr int kBlocksPerSm = 4;                     // blocks the split aims at, per SM

bool shape_supported(int m, int n, int k) { return m >= 1 && n >= 1 && n <= 16 && k >= 4 && k % 4 == 0; }

// K split into `splits` chunks of `chunk` values (a multiple of the warp span; the last one shorter),
// enough blocks to fill the card, each chunk of x within the shared memory.
struct Split {
  int chunk = 0, splits = 1;
};

// blocks_per_sm: kBlocksPerSm, or with one_wave the kernel's resident blocks an SM (at most kBlocksPerSm), and then
// no more blocks than the card holds at once (where the rows allow). Fewer blocks an SM never split K more ways.
Split plan_split(int sm_count, int m, int n, int k, int blocks_per_sm = kBlocksPerSm, bool one_wave = false) {
  const int row_blocks = (m + kRowsPerBlock - 1) / kRowsPerBlock;
  const int spans = (k + kWarpSpan - 1) / kWarpSpan;
  const int max_spans = (kSharedBytes / (4 * n) - 4) / kWarpSpan;  // chunk + 4 padding floats per column
  const int slots = blocks_per_sm * sm_count;
  int want = one_wave ? slots / row_blocks : (slots + row_blocks - 1) / row_blocks;
  want = want < 1 ? 1 : want > spans ? spans : want;
  int per_chunk = (spans + want - 1) / want;
  if (per_chunk > max_spans) per_chunk = max_spans;
  Split s;
  s.chunk = per_chunk * kWarpSpan;
  s.splits = (k + s.chunk - 1) / s.chunk;
  return s;
}

int sm_count() {
  static const int count = [] {
    int device = 0, value = 0;
    STREHL_CUDA_CHECK(cudaGetDevice(&device));
    STREHL_CUDA_CHECK(cudaDeviceGetAttribute(&value, cudaDevAttrMultiProcessorCount, device));
    return value;
  }();
  return count;
}

// Four consecutive weights as loaded (raw4: nothing waits for them yet) and as floats (widen4, where they are used).
__device__ inline float4 raw4(const float* p) { return __ldg(reinterpret_cast<const float4*>(p)); }
__device__ inline uint2 raw4(const bfloat16_bits* p) { return __ldg(reinterpret_cast<const uint2*>(p)); }
__device__ inline void widen4(float4 q, float v[4]) { v[0] = q.x, v[1] = q.y, v[2] = q.z, v[3] = q.w; }
__device__ inline void widen4(uint2 q, float v[4]) { widen4(widen_bfloat16x4(q), v); }
__device__ inline float load1(const float* p) { return __ldg(p); }
__device__ inline float load1(const bfloat16_bits* p) { return from_bfloat16(__ldg(p)); }

// x as the kernel reads it: stored (x[row * n + col]) or gathered (gathered_operand.h).
template <class T>
struct StoredOperand {
  const T* x;
  int n;
  __device__ float operator()(int row, int col) const { return load1(x + int64_t(row) * n + col); }
};
// A gathered operand's values rounded to bfloat16, as a stored bf16 operand holds them: the bf16 products' x.
template <class Operand>
struct RoundedToBfloat16 {
  Operand x;
  __device__ float operator()(int row, int col) const { return from_bfloat16(to_bfloat16(x(row, col))); }
};
// An im2col operand staged a thread a channel's taps of a column where its chunk's rows are whole channels
// (STREHL_STREAMED_TAP_STAGING; stage_ahead below): the same values.
struct TapStagedIm2col {
  Im2colOperand x;
  __device__ float operator()(int row, int col) const { return x(row, col); }
};

// x's chunk into shared memory, transposed: xs[p * ld + r] = x(k0 + r, p) for r < len, p < n. Each thread's values
// one after the other: each waits for its load (and, for an im2col operand, its transform) before the next.
template <class Operand>
__device__ inline void stage_each(const Operand& x, int k0, int len, int n, int ld, float* xs) {
  for (int i = threadIdx.x; i < len * n; i += kThreads) xs[(i % n) * ld + i / n] = x(k0 + i / n, i % n);
}

// Value i of a row-major block `width` wide: row i / width, column i % width (shifts where width is W).
template <int W>
__device__ inline void block_place(int i, int width, int& row, int& col) {
  if (width == W) row = i / W, col = i % W;
  else row = i / width, col = i % width;
}

// The same values with several loads in flight a thread (STREHL_STREAMED_STAGE_AHEAD). Any other operand: stage_each.
template <int N, class Operand>
__device__ inline void stage_ahead(const Operand& x, int k0, int len, int n, int ld, float* xs) {
  stage_each(x, k0, len, n, ld, xs);
}
// Stored: each row's n values are consecutive, loaded four at a time, four loads a thread before any store (where they
// align to four; else stage_each).
template <int N, class T>
__device__ inline void stage_ahead(const StoredOperand<T>& x, int k0, int len, int n, int ld, float* xs) {
  const T* src = x.x + int64_t(k0) * n;
  if constexpr (N < 4) {
    return stage_each(x, k0, len, n, ld, xs);
  } else {
    if (reinterpret_cast<uintptr_t>(src) % (4 * sizeof(T)) != 0 || n % 4 != 0) return stage_each(x, k0, len, n, ld, xs);
    using Raw = decltype(raw4(src));
    constexpr int U = 4;
    const int per_row = n / 4, total = len * per_row;
    for (int q0 = threadIdx.x; q0 < total; q0 += U * kThreads) {
      Raw raw[U];
#pragma unroll
      for (int u = 0; u < U; ++u) {
        int row, quad;
        block_place<N / 4>(q0 + u * kThreads, per_row, row, quad);
        raw[u] = q0 + u * kThreads < total ? raw4(src + int64_t(row) * n + 4 * quad) : Raw{};
      }
#pragma unroll
      for (int u = 0; u < U; ++u) {
        if (q0 + u * kThreads >= total) break;
        int row, quad;
        block_place<N / 4>(q0 + u * kThreads, per_row, row, quad);
        float v[4];
        widen4(raw[u], v);
#pragma unroll
        for (int j = 0; j < 4; ++j) xs[(4 * quad + j) * ld + row] = v[j];
      }
    }
  }
}
// Im2col: eight image values fetched a thread before their transforms (`finish`) and stores.
template <int N, class Finish>
__device__ inline void stage_im2col_ahead(const Im2colOperand& x, Finish finish, int k0, int len, int n, int ld,
                                          float* xs) {
  constexpr int U = 8;
  const int total = len * n;
  for (int i0 = threadIdx.x; i0 < total; i0 += U * kThreads) {
    Im2colOperand::Fetched v[U];
#pragma unroll
    for (int u = 0; u < U; ++u) {
      int row, col;
      block_place<N>(i0 + u * kThreads, n, row, col);
      v[u] = i0 + u * kThreads < total ? x.fetch(k0 + row, col) : Im2colOperand::Fetched{0.f, -1};
    }
#pragma unroll
    for (int u = 0; u < U; ++u) {
      if (i0 + u * kThreads >= total) break;
      int row, col;
      block_place<N>(i0 + u * kThreads, n, row, col);
      xs[col * ld + row] = finish(v[u]);
    }
  }
}
template <int N>
__device__ inline void stage_ahead(const Im2colOperand& x, int k0, int len, int n, int ld, float* xs) {
  stage_im2col_ahead<N>(x, [&](Im2colOperand::Fetched v) { return x.finish(v); }, k0, len, n, ld, xs);
}
// Im2col of whole channels: a thread a (channel, column), its KH KW image values loaded at once and the channel's
// transform constants read once (Im2colOperand::channel_taps), where each value otherwise pays its own chain of
// divisions, its BatchNorm's four constants and square root. The same values in the same places.
template <int N, int KH, int KW>
__device__ inline void stage_channel_taps(const Im2colOperand& x, int k0, int len, int n, int ld, float* xs) {
  constexpr int T = KH * KW;
  const int c0 = k0 / T, items = len / T * n;
  for (int i = threadIdx.x; i < items; i += kThreads) {
    int channel, col;
    block_place<N>(i, n, channel, col);
    float v[T];
    x.channel_taps<KH, KW>(c0 + channel, col, v);
    float* out = xs + col * ld + channel * T;
#pragma unroll
    for (int t = 0; t < T; ++t) out[t] = v[t];
  }
}
// By channel_taps where the chunk's rows are whole channels of a 4 x 4 or 2 x 2 kernel (the U-Net's deep levels and
// the innermost one's live taps), else as the plain operand.
template <int N>
__device__ inline void stage_ahead(const TapStagedIm2col& x, int k0, int len, int n, int ld, float* xs) {
  const ConvGeometry& g = x.x.geo;
  if (g.kh == 4 && g.kw == 4 && k0 % 16 == 0 && len % 16 == 0) return stage_channel_taps<N, 4, 4>(x.x, k0, len, n, ld, xs);
  if (g.kh == 2 && g.kw == 2 && k0 % 4 == 0 && len % 4 == 0) return stage_channel_taps<N, 2, 2>(x.x, k0, len, n, ld, xs);
  stage_ahead<N>(x.x, k0, len, n, ld, xs);
}
template <int N>
__device__ inline void stage_ahead(const RoundedToBfloat16<Im2colOperand>& x, int k0, int len, int n, int ld,
                                   float* xs) {
  stage_im2col_ahead<N>(x.x, [&](Im2colOperand::Fetched v) { return from_bfloat16(to_bfloat16(x.x.finish(v))); }, k0,
                        len, n, ld, xs);
}

// Block (bx, by): rows 32 bx .. 32 bx + 31 (four per warp) over K chunk by. x's chunk is staged
// transposed (column p's values contiguous, padded) so that a lane reads its four k values of one
// column as one conflict-free 16-byte load. Unsplit (gridDim.y 1), the block writes its sums to y.
// Split, it writes its partial sums to partials + by * m * n; given counts, the last of the row block's
// chunks to arrive (counts[bx]) sums them in chunk order into y and sets the count back to zero.
// A warp loads its first step of weights before x is staged and each next step's before the current step's products,
// so that their latency overlaps the staging and the products (forty-seventh session: 1.2 us off the fp32 path on an
// H100, the same sums). (Gathering eight values of x a thread before storing any made the fp32 path 12 us slower.)
template <class T, int N, class Operand>
__global__ void __launch_bounds__(kThreads) streamed_gemm_kernel(int m, int n, int k, int chunk,
                                                                  const T* __restrict__ w, const Operand x,
                                                                  float* __restrict__ partials, float* __restrict__ y,
                                                                  unsigned* __restrict__ counts, bool prefetch,
                                                                  bool stage_ahead_of_stores) {
  extern __shared__ float4 shared_x4[];
  const int k0 = blockIdx.y * chunk, len = min(chunk, k - k0), ld = chunk + 4;
  dependent_kernel_release();
  // (prefetch: a programmatic launch, resident while the kernel before it may still run; each of the block's rows asks
  // L2 for its chunk of weights. Not a read: the weights are loaded after the wait.)
  if (prefetch && threadIdx.x < kRowsPerBlock && blockIdx.x * kRowsPerBlock + threadIdx.x < m) {
    const T* row = w + int64_t(blockIdx.x * kRowsPerBlock + threadIdx.x) * k + k0;
    const unsigned bytes = unsigned(len * sizeof(T));
    if (reinterpret_cast<uintptr_t>(row) % 16 == 0 && bytes % 16 == 0) prefetch_to_l2(row, bytes);
  }
  dependent_kernel_wait();
  float* xs = reinterpret_cast<float*>(shared_x4);
  const int lane = threadIdx.x % 32, warp = threadIdx.x / 32;
  const int row0 = blockIdx.x * kRowsPerBlock + warp * kRowsPerWarp;
  using Raw = decltype(raw4(w));
  auto load_step = [&](int kl, Raw (&raw)[kRowsPerWarp]) {  // the warp's four rows at k0 + kl (zeros past m or len)
#pragma unroll
    for (int r = 0; r < kRowsPerWarp; ++r) raw[r] = row0 + r < m && kl < len ? raw4(w + int64_t(row0 + r) * k + k0 + kl) : Raw{};
  };
  Raw ahead[kRowsPerWarp];
  load_step(lane * 4, ahead);
  if (stage_ahead_of_stores) stage_ahead<N>(x, k0, len, n, ld, xs);
  else stage_each(x, k0, len, n, ld, xs);
  __syncthreads();

  float acc[kRowsPerWarp * N];
#pragma unroll
  for (int i = 0; i < kRowsPerWarp * N; ++i) acc[i] = 0.f;
  for (int kl = lane * 4; kl < len; kl += kWarpSpan) {
    Raw raw[kRowsPerWarp];
#pragma unroll
    for (int r = 0; r < kRowsPerWarp; ++r) raw[r] = ahead[r];
    load_step(kl + kWarpSpan, ahead);
    float wv[kRowsPerWarp][4];
#pragma unroll
    for (int r = 0; r < kRowsPerWarp; ++r) widen4(raw[r], wv[r]);
#pragma unroll
    for (int p = 0; p < N; ++p) {
      if (p >= n) break;
      const float4 xv = *reinterpret_cast<const float4*>(xs + p * ld + kl);
#pragma unroll
      for (int r = 0; r < kRowsPerWarp; ++r) {
        float& a = acc[r * N + p];
        a = fmaf(wv[r][0], xv.x, a);
        a = fmaf(wv[r][1], xv.y, a);
        a = fmaf(wv[r][2], xv.z, a);
        a = fmaf(wv[r][3], xv.w, a);
      }
    }
  }
  constexpr int V = kRowsPerWarp * N;
  using Sums = ScatteredSums<V>;
  constexpr int held = Sums::held;
  warp_reduce_scatter<V, 16>(acc, lane);
  const int splits = gridDim.y;
  if (Sums::holds(lane)) {
    const int first = Sums::first(lane);  // the lane's values: first .. first + held - 1
    float* block_out = splits == 1 ? y : partials + int64_t(blockIdx.y) * m * n;
#pragma unroll
    for (int j = 0; j < held; ++j) {
      const int r = (first + j) / N, p = (first + j) % N;
      if (row0 + r < m && p < n) block_out[int64_t(row0 + r) * n + p] = acc[j];
    }
  }
  if (splits == 1 || counts == nullptr) return;  // (no counts: a second kernel sums the chunks)
  if (!arrived_last(counts + blockIdx.x, splits)) return;
  const int64_t size = int64_t(m) * n, begin = int64_t(blockIdx.x) * kRowsPerBlock * n;
  const int values = int(min(int64_t(kRowsPerBlock) * n, size - begin));
  for (int i = threadIdx.x; i < values; i += kThreads) {
    float sum = 0.f;
    for (int c = 0; c < splits; ++c) sum += __ldcg(partials + c * size + begin + i);  // L2: written by other blocks
    y[begin + i] = sum;
  }
  if (threadIdx.x == 0) counts[blockIdx.x] = 0u;  // for the next product (a graph's next replay)
}

// The blocks of this kernel one SM holds at once (registers bound them: 121 a thread for fp32's 16 columns), at most
// kBlocksPerSm; with the largest chunk's shared memory, which never binds first.
template <class T, int N, class Operand>
int resident_blocks_per_sm() {
  static const int blocks = [] {
    int b = 0;
    STREHL_CUDA_CHECK(cudaOccupancyMaxActiveBlocksPerMultiprocessor(&b, streamed_gemm_kernel<T, N, Operand>, kThreads,
                                                                    kSharedBytes));
    return b < 1 ? 1 : b > kBlocksPerSm ? kBlocksPerSm : b;
  }();
  return blocks;
}

// unsummed: leave a split product's chunk sums in the workspace and say where (no counts, no second kernel).
template <class T, int N, class Operand>
void launch_columns(const Context& ctx, int m, int n, int k, const T* w, const Operand& x, float* y, void* workspace,
                    StreamedGemmCounts* arrivals, SplitSums* unsummed) {
  static const bool one_wave = env_switch(kStreamedOneWave), prefetch = env_switch(kStreamedPrefetch),
                    staged_ahead = env_switch(kStreamedStageAhead);
  const Split s = one_wave ? plan_split(sm_count(), m, n, k, resident_blocks_per_sm<T, N, Operand>(), true)
                           : plan_split(sm_count(), m, n, k);
  const int row_blocks = (m + kRowsPerBlock - 1) / kRowsPerBlock;
  float* partials = s.splits > 1 ? static_cast<float*>(workspace) : nullptr;
  STREHL_REQUIRE(s.splits == 1 || partials != nullptr, "streamed_gemm: no workspace for a product split ", s.splits,
                 " ways");
  static const bool one_kernel = env_switch(kStreamedOneKernel);
  unsigned* counts = s.splits > 1 && one_kernel && arrivals && !unsummed ? arrivals->reserve(ctx, row_blocks) : nullptr;
  const dim3 grid(row_blocks, s.splits);
  const size_t shared = sizeof(float) * size_t(s.chunk + 4) * n;
  launch_maybe_dependent(prefetch || dependent_launch_enabled(), streamed_gemm_kernel<T, N, Operand>, grid,
                         dim3(kThreads), shared, static_cast<cudaStream_t>(ctx.stream()), m, n, k, s.chunk, w, x,
                         partials, y, counts, prefetch, staged_ahead);
  if (unsummed) {
    *unsummed = s.splits > 1 ? SplitSums{partials, s.splits, int64_t(m) * n} : SplitSums{y, 1, int64_t(m) * n};
    return;
  }
  if (s.splits > 1 && !counts) {  // the chunks' partial sums in chunk order, as the kernel's last block would
    const SplitSums sums{partials, s.splits, int64_t(m) * n};
    for_each(ctx, sums.size, [=] STREHL_HD(int64_t i) { y[i] = sums(i); });
  }
}

template <class T, class Operand>
bool launch(const Context& ctx, int m, int n, int k, const T* w, const Operand& x, float* y, void* workspace,
            StreamedGemmCounts* arrivals, SplitSums* unsummed = nullptr) {
  const bool aligned = reinterpret_cast<uintptr_t>(w) % (4 * sizeof(T)) == 0;
  if (!ctx.on_gpu() || !shape_supported(m, n, k) || !aligned) return false;
  if (n == 1) launch_columns<T, 1>(ctx, m, n, k, w, x, y, workspace, arrivals, unsummed);
  else if (n == 2) launch_columns<T, 2>(ctx, m, n, k, w, x, y, workspace, arrivals, unsummed);
  else if (n <= 4) launch_columns<T, 4>(ctx, m, n, k, w, x, y, workspace, arrivals, unsummed);
  else if (n <= 8) launch_columns<T, 8>(ctx, m, n, k, w, x, y, workspace, arrivals, unsummed);
  else launch_columns<T, 16>(ctx, m, n, k, w, x, y, workspace, arrivals, unsummed);
  return true;
}

}  // namespace

std::size_t streamed_gemm_workspace_bytes(const Context& ctx, int m, int n, int k) {
  if (!ctx.on_gpu() || !shape_supported(m, n, k)) return 0;
  const Split s = plan_split(sm_count(), m, n, k);
  return s.splits > 1 ? sizeof(float) * size_t(s.splits) * m * n : 0;
}
bool streamed_gemm(const Context& ctx, int m, int n, int k, const float* w, const float* x, float* y, void* workspace,
                   StreamedGemmCounts& counts) {
  return launch(ctx, m, n, k, w, StoredOperand<float>{x, n}, y, workspace, &counts);
}
bool streamed_gemm(const Context& ctx, int m, int n, int k, const bfloat16_bits* w, const bfloat16_bits* x, float* y,
                   void* workspace, StreamedGemmCounts& counts) {
  return launch(ctx, m, n, k, w, StoredOperand<bfloat16_bits>{x, n}, y, workspace, &counts);
}
bool streamed_gemm_unsummed(const Context& ctx, int m, int n, int k, const float* w, const float* x, float* y,
                            void* workspace, SplitSums& sums) {
  return launch(ctx, m, n, k, w, StoredOperand<float>{x, n}, y, workspace, nullptr, &sums);
}
bool streamed_gemm_unsummed(const Context& ctx, int m, int n, int k, const bfloat16_bits* w, const bfloat16_bits* x,
                            float* y, void* workspace, SplitSums& sums) {
  return launch(ctx, m, n, k, w, StoredOperand<bfloat16_bits>{x, n}, y, workspace, nullptr, &sums);
}
template <class W, class Operand>
bool streamed_gemm_gathered(const Context& ctx, int m, const W* w, const Operand& x, float* y, void* workspace,
                            StreamedGemmCounts& counts) {
  if (x.columns() > 16 || x.rows() > (int64_t(1) << 30)) return false;
  const int n = int(x.columns()), k = int(x.rows());
  if constexpr (sizeof(W) == sizeof(float) && std::is_same_v<Operand, Im2colOperand>) {
    static const bool taps = env_switch(kStreamedTapStaging);
    if (taps) return launch(ctx, m, n, k, w, TapStagedIm2col{x}, y, workspace, &counts);
  }
  if constexpr (sizeof(W) == sizeof(float)) return launch(ctx, m, n, k, w, x, y, workspace, &counts);
  else return launch(ctx, m, n, k, w, RoundedToBfloat16<Operand>{x}, y, workspace, &counts);
}
#else
std::size_t streamed_gemm_workspace_bytes(const Context&, int, int, int) { return 0; }
bool streamed_gemm(const Context&, int, int, int, const float*, const float*, float*, void*, StreamedGemmCounts&) {
  return false;
}
bool streamed_gemm(const Context&, int, int, int, const bfloat16_bits*, const bfloat16_bits*, float*, void*,
                   StreamedGemmCounts&) {
  return false;
}
bool streamed_gemm_unsummed(const Context&, int, int, int, const float*, const float*, float*, void*, SplitSums&) {
  return false;
}
bool streamed_gemm_unsummed(const Context&, int, int, int, const bfloat16_bits*, const bfloat16_bits*, float*, void*,
                            SplitSums&) {
  return false;
}
template <class W, class Operand>
bool streamed_gemm_gathered(const Context&, int, const W*, const Operand&, float*, void*, StreamedGemmCounts&) {
  return false;
}
#endif
template bool streamed_gemm_gathered(const Context&, int, const float*, const Im2colOperand&, float*, void*,
                                     StreamedGemmCounts&);
template bool streamed_gemm_gathered(const Context&, int, const bfloat16_bits*, const Im2colOperand&, float*, void*,
                                     StreamedGemmCounts&);
template bool streamed_gemm_gathered(const Context&, int, const float*, const ConcatOperand&, float*, void*,
                                     StreamedGemmCounts&);
template bool streamed_gemm_gathered(const Context&, int, const bfloat16_bits*, const ConcatOperand&, float*, void*,
                                     StreamedGemmCounts&);

// Row-major y = w x is column-major y^T = x^T w^T: the GEMM's first operand is x.
void weight_product(const Context& ctx, StreamedGemmCounts* streamed, int m, int n, int k, const float* w,
                    const float* x, float* y, void* workspace, bool tf32) {
  if (!(streamed && streamed_gemm(ctx, m, n, k, w, x, y, workspace, *streamed)))
    gemm_in_math(ctx, tf32, Transpose::no, Transpose::no, n, m, k, 1.f, x, n, w, k, 0.f, y, n);
}

void weight_product(const Context& ctx, StreamedGemmCounts* streamed, int m, int n, int k, const bfloat16_bits* w,
                    const bfloat16_bits* x, float* y, void* workspace) {
  if (!(streamed && streamed_gemm(ctx, m, n, k, w, x, y, workspace, *streamed)))
    gemm_bf16(ctx, Transpose::no, Transpose::no, n, m, k, 1.f, x, n, w, k, 0.f, y, n);
}

void transpose_matrix(const Context& ctx, int64_t rows, int64_t cols, const float* in, float* out) {
  for_each(ctx, rows * cols, [=] STREHL_HD(int64_t i) {
    const int64_t c = i / rows, r = i % rows;  // out row c, column r: consecutive i read a column of in
    out[i] = in[r * cols + c];
  });
}

}  // namespace strehl::nn
