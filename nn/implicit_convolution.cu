#include "nn/implicit_convolution.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>
#include <type_traits>
#include <vector>

#include "engine/core/env_switch.h"
#include "engine/core/error.h"
#include "kernels/launch.h"
#include "kernels/fast_divmod.h"
#if defined(__CUDACC__)
#include "kernels/warp_reduce.h"
#endif

// Unrolled in kernels (the sums' indices become constants); plain loops on the host.
#if defined(__CUDACC__)
#define STREHL_UNROLL _Pragma("unroll")
#else
#define STREHL_UNROLL
#endif

namespace strehl::nn {
namespace {

constexpr int kWarps = 8, kThreads = 32 * kWarps;
constexpr int kBlocksPerSm = 4;           // the chunking aims at no more blocks than this, per SM
constexpr int kSharedBytes = 46 * 1024;   // the staged chunk: under 48 KB with the static bytes, no opt-in
constexpr int kCpuSmCount = 132;          // plans on the CPU: an H100's
constexpr int kTensorBlocksPerSm = 2;     // the tensor-core kernels' chunking aim with STREHL_MMA_ONE_BLOCK=0:
                                          // at least this many blocks an SM (1 by default)

// Tap slot s -> tap ky * 4 + kx of a 4x4 kernel: the four centre taps first (the only ones a 2 x 2
// input's convolution and a 1 x 1 input's transposed convolution reach), then the other twelve.
STREHL_HD constexpr int slot_tap(int s) {
  if (s < 4) return (1 + s / 2) * 4 + 1 + s % 2;
  const int r = s - 4;  // ring taps 0 1 2 3 4 7 8 11 12 13 14 15
  return r < 4 ? r : r < 8 ? 4 + (r - 4) / 2 * 4 + (r - 4) % 2 * 3 : r + 4;
}

// A 4x4 layer's row of weights, per 32 input channels: 4 groups of 4 slots, each group lane-major,
// so that a warp reading one group of 32 consecutive channels reads 128 consecutive values.
STREHL_HD inline int64_t packed_index(int row, int channel, int slot, int padded_in) {
  return (int64_t(row) * (padded_in / 32) + channel / 32) * 512 + (slot / 4) * 128 + (channel % 32) * 4 + slot % 4;
}

STREHL_HD constexpr int output_size(ImplicitKind kind, int size) {
  return kind == ImplicitKind::up ? 2 * size : kind == ImplicitKind::down ? size / 2 : size;
}

// The layers whose taps past the four centre ones only ever meet the zero padding: a 2 x 2 input's
// convolution and a 1 x 1 input's transposed convolution.
STREHL_HD constexpr bool centre_only_layer(ImplicitKind kind, int size) {
  return (kind == ImplicitKind::down && size == 2) || (kind == ImplicitKind::up && size == 1);
}

// Output rows a band: all of them up to 64 output pixels; else 64 pixels' worth (even for a transposed
// layer, so that a band starts on an even row; one row of the 64-wide convolution's 32).
STREHL_HD constexpr int band_rows_of(ImplicitKind kind, int size) {
  const int out = output_size(kind, size);
  if (out * out <= 64) return out;
  if (kind == ImplicitKind::up) return 64 / out >= 2 ? 64 / out : 2;
  if (kind == ImplicitKind::down && size == 64) return 1;
  return 64 / out >= 1 ? 64 / out : 1;
}

// Input rows a band stages: the image itself when there is one band, else the rows the band reads.
STREHL_HD constexpr int window_rows(ImplicitKind kind, int size, int band) {
  if (band == output_size(kind, size)) return size;
  return kind == ImplicitKind::up ? band / 2 + 2 : kind == ImplicitKind::down ? 2 * band + 2 : band + 2;
}

STREHL_HD constexpr int warp_rows(int band_pixels) { return band_pixels <= 4 ? 8 : band_pixels <= 16 ? 4 : 1; }

STREHL_HD constexpr int power_of_two_at_least(int n) { return n <= 1 ? 1 : 2 * power_of_two_at_least((n + 1) / 2); }

// The compile-time shape of a supported layer, computed Band output rows at a time. In the exact case
// (one band) the window is the image and the taps that only meet the padding are skipped at compile
// time; a band's window is zero outside the image.
template <ImplicitKind K, int Hi, int Band>
struct Shape {
  static constexpr bool four = K != ImplicitKind::same;  // 4x4 stride 2, else 3x3 stride 1
  static constexpr int kernel = four ? 4 : 3;
  static constexpr int out_size = output_size(K, Hi);
  static constexpr bool exact = Band == out_size;
  static constexpr int window = window_rows(K, Hi, Band);
  static constexpr int in_pixels = window * Hi, out_pixels = Band * out_size;  // per band
  static constexpr int rows = warp_rows(out_pixels);                      // a lane: <= 128 sums
  static constexpr int sums = power_of_two_at_least(rows * out_pixels);       // (the warp sum's count)
  static constexpr bool centre_only = centre_only_layer(K, Hi);
  static constexpr int slots = four ? (centre_only ? 4 : 16) : 9;
  static constexpr int stride = in_pixels | 1;  // staged channels: an odd stride, no bank conflicts
  STREHL_HD static constexpr int tap(int s) { return four ? slot_tap(s) : s; }
  // The image row of the window's first row for band b.
  STREHL_HD static int window_base(int b) {
    if (exact) return 0;
    return K == ImplicitKind::up ? b * Band / 2 - 1 : K == ImplicitKind::down ? 2 * b * Band - 1 : b * Band - 1;
  }
};

// The products of one input channel (x: its staged window, window x Hi values) with R rows'
// weights (w[r][slot]), added into each row's output pixels of the band; every index is a
// compile-time constant once unrolled.
template <ImplicitKind K, int Hi, int Band, int R>
STREHL_HD inline void accumulate_channel(const float* x, const float (&w)[R][16],
                                         float (&acc)[power_of_two_at_least(R * Band * output_size(K, Hi))]) {
  using S = Shape<K, Hi, Band>;
  constexpr int Wo = S::out_size, P = S::out_pixels;
STREHL_UNROLL
  for (int ly = 0; ly < S::window; ++ly)
STREHL_UNROLL
    for (int ix = 0; ix < Hi; ++ix) {
      const float xv = x[ly * Hi + ix];
STREHL_UNROLL
      for (int s = 0; s < S::slots; ++s) {
        const int tap = S::tap(s), ky = tap / S::kernel, kx = tap % S::kernel;
        int oy, ox;
        if (K == ImplicitKind::up) {  // output 2 i - 1 + k; a band's window starts at row b0 / 2 - 1
          oy = 2 * ly + (S::exact ? -1 : -3) + ky, ox = 2 * ix - 1 + kx;
        } else if (K == ImplicitKind::down) {  // input 2 o - 1 + k; a band's window starts at row 2 b0 - 1
          const int ny = ly + (S::exact ? 1 : 0) - ky, nx = ix + 1 - kx;
          if ((ny & 1) || (nx & 1)) continue;
          oy = ny / 2, ox = nx / 2;
        } else {  // input o - 1 + k; a band's window starts at row b0 - 1
          oy = ly + (S::exact ? 1 : 0) - ky, ox = ix + 1 - kx;
        }
        if (oy < 0 || oy >= Band || ox < 0 || ox >= Wo) continue;
STREHL_UNROLL
        for (int r = 0; r < R; ++r) acc[r * P + oy * Wo + ox] = fmaf(w[r][s], xv, acc[r * P + oy * Wo + ox]);
      }
    }
}

struct Args {
  int in_channels, out_channels, padded_in, chunk_channels, chunks;
  bool channels_last;  // NHWC input and output
  ImplicitInput input;
  ChannelTransform out;
  bool round_input;
  float* y;
  float* partials;
  unsigned* arrivals;
  // The output index of channel `row` at pixel p of an image of `pixels`.
  STREHL_HD int64_t out_index(int row, int p, int pixels) const {
    return channels_last ? int64_t(p) * out_channels + row : int64_t(row) * pixels + p;
  }
};

// Input channel c (a real one) at pixel p of its image (plane pixels), before its transform.
STREHL_HD inline float raw_input(const Args& a, int c, int64_t p, int64_t plane) {
  const ImplicitInput& in = a.input;
  if (c < in.a_channels) return in.a[a.channels_last ? p * in.a_channels + c : c * plane + p];
  const int cb = a.in_channels - in.a_channels, c1 = c - in.a_channels;
  return in.b[a.channels_last ? p * cb + c1 : c1 * plane + p];
}

// A raw input value of channel c (a real one) as the convolution reads it: transformed, and rounded
// to bfloat16 where the weights are.
STREHL_HD inline float transformed_input(const Args& a, int c, float raw) {
  const ImplicitInput& in = a.input;
  const float v = c < in.a_channels ? in.ta(c, raw) : in.tb(c - in.a_channels, raw);
  return a.round_input ? from_bfloat16(to_bfloat16(v)) : v;
}

// Input channel c at row iy, column ix (size x size) as the convolution reads it: transformed, zero
// past the real channels and outside the image.
STREHL_HD inline float staged_value(const Args& a, int c, int iy, int ix, int size) {
  if (iy < 0 || iy >= size || c >= a.in_channels) return 0.f;
  return transformed_input(a, c, raw_input(a, c, int64_t(iy) * size + ix, int64_t(size) * size));
}

// mma.sync m16n8k16's fragments (lane = 4 g + t): A's value e (0-7) of a lane sits at row g + 8 (e / 2 % 2),
// column 2t + e % 2 + 8 (e / 4); B's value q (0-3) at row 2t + q % 2 + 8 (q / 2), column g; D's value e
// (0-3) at row g + 8 (e / 2), column 2t + e % 2.
STREHL_HD constexpr int a_row(int lane, int e) { return lane / 4 + (e >> 1 & 1) * 8; }
STREHL_HD constexpr int a_column(int lane, int e) { return 2 * (lane % 4) + (e & 1) + (e >> 2) * 8; }
STREHL_HD constexpr int b_row(int lane, int q) { return 2 * (lane % 4) + (q & 1) + (q >> 1) * 8; }
STREHL_HD constexpr int d_row(int lane, int e) { return lane / 4 + (e >> 1) * 8; }
STREHL_HD constexpr int d_column(int lane, int e) { return 2 * (lane % 4) + (e & 1); }

// The band geometry of a 4x4 layer for the tensor-core kernel, as runtime values (Shape is the
// lanes' compile-time one). The staged channels have a zero slot at in_pixels, which every tap that
// meets the padding, a transposed tap of the wrong parity or a pixel past the band reads.
struct TensorShape {
  bool up;
  int size, out_size, band_rows, band_pixels, window, in_pixels, stride;
  int slots;  // taps a step reads per channel: 16, or the 4 centre ones (then 4 channels a step)
  bool exact;
  STREHL_HD int step_shift() const { return slots == 16 ? 0 : 2; }  // log2 of the channels a step takes
  FastDivmod by_size, by_out_size, by_stride;  // the index arithmetic's divisions (kernels/fast_divmod.h)
  STREHL_HD int window_base(int band) const {
    if (exact) return 0;
    return up ? band * band_rows / 2 - 1 : 2 * band * band_rows - 1;
  }
  // The image pixel (iy, ix) staged value p of band `band` holds; false for the zero slot, the padding
  // past in_pixels and rows off the image (0 there).
  STREHL_HD bool source(int p, int band, int& iy, int& ix) const {
    by_size.divmod(p, iy, ix);
    iy += window_base(band);
    return p < in_pixels && iy >= 0 && iy < size;
  }
  STREHL_HD int tap_offset(int band, int n, int ky, int kx) const {
    if (n >= band_pixels) return in_pixels;
    int oy, ox;
    by_out_size.divmod(n, oy, ox);
    oy += band * band_rows;
    int iy, ix;
    if (up) {  // output 2 i - 1 + k
      const int ny = oy + 1 - ky, nx = ox + 1 - kx;
      if ((ny & 1) || (nx & 1)) return in_pixels;
      iy = ny / 2, ix = nx / 2;
    } else {  // input 2 o - 1 + k
      iy = 2 * oy - 1 + ky, ix = 2 * ox - 1 + kx;
    }
    const int ly = iy - window_base(band);
    if (iy < 0 || iy >= size || ix < 0 || ix >= size || ly < 0 || ly >= window) return in_pixels;
    return ly * size + ix;
  }
  // Where in a step's staged channels B's value q of `lane` for pixel tile j is: row k of a step is
  // channel k / slots, its tap k % slots (the centre taps in slot order when slots is 4).
  STREHL_HD int b_offset(int band, int j, int lane, int q) const {
    const int k = b_row(lane, q), tap = slots == 16 ? k : slot_tap(k % 4), channel = slots == 16 ? 0 : k >> 2;
    return channel * stride + tap_offset(band, 8 * j + lane / 4, tap / 4, tap % 4);
  }
};

// A 3x3 stride-1 layer's band for the 3xTF32 tensor-core kernel (fp32 weights read in place, KCRS).
// The staged window has a zero border (band_rows + 2 rows of size + 2), so that every tap of every
// pixel reads it without a test. Row k of the chunk's products (k = 9 c + tap, c from the chunk's
// first channel) is channel c's tap (tap / 3, tap % 3).
struct SameTensorShape {
  int size, band_rows, band_pixels, pitch, in_pixels, stride;
  FastDivmod by_size, by_pitch, by_stride;  // the index arithmetic's divisions (kernels/fast_divmod.h)
  STREHL_HD int window_base(int band) const { return band * band_rows - 1; }
  // The image pixel (iy, ix) staged value p of band `band` holds: row window_base + p / pitch, column
  // p % pitch - 1; false (0 there) on the border, off the image and past in_pixels.
  STREHL_HD bool source(int p, int band, int& iy, int& ix) const {
    by_pitch.divmod(p, iy, ix);
    iy += window_base(band), ix -= 1;
    return p < in_pixels && ix >= 0 && ix < size && iy >= 0 && iy < size;
  }
  // Where band pixel n's first tap is in a channel's window (0, unread, past the band).
  STREHL_HD int pixel_offset(int n) const {
    if (n >= band_pixels) return 0;
    int row, column;
    by_size.divmod(n, row, column);
    return row * pitch + column;
  }
  STREHL_HD int tap_offset(int k) const { return k / 9 * stride + k % 9 / 3 * pitch + k % 3; }
};

SameTensorShape same_tensor_shape_of(const ImplicitLayer& l, const ImplicitPlan& plan) {
  SameTensorShape s{};
  s.size = l.size;
  s.band_rows = plan.band_rows;
  s.band_pixels = plan.band_rows * l.size;
  s.pitch = l.size + 2;
  s.in_pixels = (plan.band_rows + 2) * s.pitch;
  s.stride = s.in_pixels | 1;
  s.by_size = FastDivmod(s.size), s.by_pitch = FastDivmod(s.pitch), s.by_stride = FastDivmod(s.stride);
  return s;
}

// x rounded to TF32 (10 explicit mantissa bits) as cvt.rna does: to nearest, ties away from zero.
STREHL_HD inline float round_tf32(float x) {
#if defined(__CUDA_ARCH__)
  unsigned r;
  asm("cvt.rna.tf32.f32 %0, %1;" : "=r"(r) : "f"(x));
  return __uint_as_float(r);
#else
  uint32_t u;
  std::memcpy(&u, &x, sizeof u);
  u = (u + 0x1000u) & 0xffffe000u;
  float r;
  std::memcpy(&r, &u, sizeof r);
  return r;
#endif
}
// 3xTF32: x = big + small to about 2^-22 of x, both TF32; a product is then big big + big small + small big.
STREHL_HD inline void split_tf32(float x, float& big, float& small) {
  big = round_tf32(x);
  small = round_tf32(x - big);
}

// n-tiles of 8 pixels a warp holds for a band (the kernels' template argument)
STREHL_HD constexpr int pixel_tiles(int band_pixels) { return (band_pixels + 7) / 8; }
// The pixel tiles a tensor-core kernel is instantiated for (4x4 in bf16; 3x3 in 3xTF32). The launches
// and the CPU twins both ask here, so a plan that needs another count fails on the CPU too.
int built_pixel_tiles(bool same, int band_pixels) {
  const int tiles = pixel_tiles(band_pixels);
  const bool built = same ? tiles == 4 || tiles == 5 || tiles == 8
                          : tiles == 1 || tiles == 2 || tiles == 4 || tiles == 8 || tiles == 16;
  if (!built) fail("internal: no ", same ? "3x3 " : "", "tensor-core kernel for a band of ", band_pixels, " pixels");
  return tiles;
}
STREHL_HD constexpr int tensor_stride(int in_pixels) { return (in_pixels + 1) | 1; }  // odd, with the zero slot

TensorShape tensor_shape_of(const ImplicitLayer& l, const ImplicitPlan& plan) {
  TensorShape s{};
  s.up = l.kind == ImplicitKind::up;
  s.size = l.size;
  s.out_size = l.out_size();
  s.band_rows = plan.band_rows;
  s.band_pixels = plan.band_rows * s.out_size;
  s.window = window_rows(l.kind, l.size, plan.band_rows);
  s.in_pixels = s.window * l.size;
  s.stride = tensor_stride(s.in_pixels);
  s.slots = centre_only_layer(l.kind, l.size) ? 4 : 16;
  s.exact = plan.band_rows == s.out_size;
  s.by_size = FastDivmod(s.size), s.by_out_size = FastDivmod(s.out_size), s.by_stride = FastDivmod(s.stride);
  return s;
}

// Shared bytes of the tensor-core kernel: the staged chunk, then the warp splits' partial tiles.
size_t tensor_shared_bytes(const ImplicitPlan& plan, int stride, int band_pixels) {
  const int tile_warps = kWarps / plan.warp_splits;
  return sizeof(float) * (size_t(plan.chunk_channels) * stride +
                          size_t(plan.warp_splits - 1) * tile_warps * 32 * 4 * pixel_tiles(band_pixels));
}

// Weight `slot` of row `row` and input channel c: packed (4x4 layers) or PyTorch's KCRS (3x3).
template <ImplicitKind K>
STREHL_HD inline int64_t weight_index(const Args& a, int row, int c, int slot) {
  if (K != ImplicitKind::same) return packed_index(row, c, slot, a.padded_in);
  return (int64_t(row) * a.in_channels + c) * 9 + slot;
}

STREHL_HD inline float weight_value(const float* w, int64_t i) { return w[i]; }
STREHL_HD inline float weight_value(const bfloat16_bits* w, int64_t i) { return from_bfloat16(w[i]); }

// Stages channels [c0, c0 + channels) of a band in shared memory, s.stride values a channel (s: a
// TensorShape or SameTensorShape): the values of `thread` of `threads` (consecutive threads take
// consecutive input addresses: a channel's pixels, or a pixel's channels). In batches of kStageBatch,
// all of a batch's loads before its transforms, so that a thread has kStageBatch loads in flight (one
// value at a time, each load was waited for before the next went out). The CPU twins call it for every
// thread.
constexpr int kStageBatch = 8;
template <class S>
STREHL_HD void stage_values(const Args& a, const S& s, int band, int c0, int channels, float* staged, int thread,
                            int threads) {
  const int count = channels * s.stride;
  const int64_t plane = int64_t(s.size) * s.size;
  // Value i is channel cl's staged value p: i = cl * stride + p, or p * channels + cl channels last.
  const FastDivmod by_minor = a.channels_last ? FastDivmod(channels) : s.by_stride;
  auto place = [&](int i, int& cl, int& p) {
    if (a.channels_last)
      by_minor.divmod(i, p, cl);
    else
      by_minor.divmod(i, cl, p);
  };
  for (int i0 = thread; i0 < count; i0 += kStageBatch * threads) {
    float raw[kStageBatch];
    int channel[kStageBatch], at[kStageBatch];  // value b's channel (chunk-relative) and staged index
    unsigned real = 0;  // bit b: value b is an input value (else 0)
#pragma unroll
    for (int b = 0; b < kStageBatch; ++b) {
      const int i = i0 + b * threads;
      int cl, p, iy, ix;
      place(i, cl, p);
      channel[b] = cl, at[b] = cl * s.stride + p;
      raw[b] = 0.f;
      if (i < count && c0 + cl < a.in_channels && s.source(p, band, iy, ix)) {
        raw[b] = raw_input(a, c0 + cl, int64_t(iy) * s.size + ix, plane);
        real |= 1u << b;
      }
    }
#pragma unroll
    for (int b = 0; b < kStageBatch; ++b)
      if (i0 + b * threads < count) staged[at[b]] = real >> b & 1u ? transformed_input(a, c0 + channel[b], raw[b]) : 0.f;
  }
}

#if defined(__CUDACC__)
__device__ inline void load_group(const float* p, float* v) {
  const float4 q = __ldg(reinterpret_cast<const float4*>(p));
  v[0] = q.x, v[1] = q.y, v[2] = q.z, v[3] = q.w;
}
__device__ inline void load_group(const bfloat16_bits* p, float* v) {
  const uint2 q = __ldg(reinterpret_cast<const uint2*>(p));
  v[0] = from_bfloat16(bfloat16_bits(q.x & 0xffffu)), v[1] = from_bfloat16(bfloat16_bits(q.x >> 16));
  v[2] = from_bfloat16(bfloat16_bits(q.y & 0xffffu)), v[3] = from_bfloat16(bfloat16_bits(q.y >> 16));
}

// The last block of a row group and band to arrive (of the chunks' blocks) adds the chunks' partial
// sums in chunk order and writes rows [first_row, + rows) of the band's pixels; every thread calls it.
__device__ void add_chunks_in_order(const Args& a, int first_row, int rows, int first_pixel, int band_pixels,
                                    int image_pixels) {
  unsigned* arrivals = a.arrivals + blockIdx.z * gridDim.x + blockIdx.x;
  if (!arrived_last(arrivals, a.chunks)) return;
  for (int i = threadIdx.x; i < rows * band_pixels; i += kThreads) {
    const int row = first_row + i / band_pixels, p = first_pixel + i % band_pixels;
    if (row >= a.out_channels || p >= image_pixels) continue;
    float sum = 0.f;
    for (int c = 0; c < a.chunks; ++c) sum += __ldcg(a.partials + (int64_t(c) * a.out_channels + row) * image_pixels + p);
    a.y[a.out_index(row, p, image_pixels)] = a.out(row, sum);
  }
  if (threadIdx.x == 0) *arrivals = 0u;  // for the next launch (stream-ordered after this grid)
}

// Block (row group bx, chunk by, band bz); see the header.
template <class T, ImplicitKind K, int Hi, int Band>
__global__ void __launch_bounds__(kThreads) implicit_convolution_kernel(Args a, const T* __restrict__ w) {
  using S = Shape<K, Hi, Band>;
  constexpr int R = S::rows, P = S::out_pixels, V = S::sums, image_pixels = S::out_size * S::out_size;
  extern __shared__ float staged[];
  dependent_kernel_prologue();
  const int c0 = blockIdx.y * a.chunk_channels, channels = min(a.chunk_channels, a.padded_in - c0);
  const int base = S::window_base(blockIdx.z), first_pixel = blockIdx.z * P;  // the band's window row, output pixel
  for (int i = threadIdx.x; i < channels * S::in_pixels; i += kThreads) {
    // consecutive threads read consecutive addresses: pixels of a channel (NCHW) or channels of a pixel (NHWC)
    const int cl = a.channels_last ? i % channels : i / S::in_pixels, p = a.channels_last ? i / channels : i % S::in_pixels;
    staged[cl * S::stride + p] = staged_value(a, c0 + cl, base + p / Hi, p % Hi, Hi);
  }
  __syncthreads();

  const int lane = threadIdx.x % 32, warp = threadIdx.x / 32;
  const int row0 = blockIdx.x * kWarps * R + warp * R;
  float acc[V];
#pragma unroll
  for (int i = 0; i < V; ++i) acc[i] = 0.f;
  for (int cl = lane; cl < channels; cl += 32) {  // channels is a multiple of 32: no lane leaves early
    const int c = c0 + cl;
    float wv[R][16];
#pragma unroll
    for (int r = 0; r < R; ++r) {
      const bool real = row0 + r < a.out_channels && (S::four || c < a.in_channels);
      if constexpr (S::four) {
#pragma unroll
        for (int g = 0; g < S::slots / 4; ++g) {
          if (real) load_group(w + packed_index(row0 + r, c, 4 * g, a.padded_in), &wv[r][4 * g]);
          else wv[r][4 * g] = wv[r][4 * g + 1] = wv[r][4 * g + 2] = wv[r][4 * g + 3] = 0.f;
        }
      } else {
#pragma unroll
        for (int t = 0; t < S::slots; ++t) wv[r][t] = real ? weight_value(w, weight_index<K>(a, row0 + r, c, t)) : 0.f;
      }
    }
    accumulate_channel<K, Hi, Band, R>(staged + cl * S::stride, wv, acc);
  }
  using Sums = ScatteredSums<V>;
  warp_reduce_scatter<V, 16>(acc, lane);
  if (Sums::holds(lane)) {
    const int first = Sums::first(lane);
#pragma unroll
    for (int j = 0; j < Sums::held; ++j) {
      if (first + j >= R * P) continue;  // (the sums past R P are the power of two's padding)
      const int row = row0 + (first + j) / P, p = first_pixel + (first + j) % P;
      if (row >= a.out_channels || p >= image_pixels) continue;
      if (a.chunks == 1) a.y[a.out_index(row, p, image_pixels)] = a.out(row, acc[j]);
      else a.partials[(int64_t(blockIdx.y) * a.out_channels + row) * image_pixels + p] = acc[j];
    }
  }
  if (a.chunks == 1) return;
  add_chunks_in_order(a, blockIdx.x * kWarps * R, kWarps * R, first_pixel, P, image_pixels);
}

template <ImplicitKind K, int Hi, int Band, class T>
void launch_shape(const Context& ctx, const ImplicitPlan& plan, const Args& a, const T* w) {
  using S = Shape<K, Hi, Band>;
  const size_t shared = sizeof(float) * size_t(plan.chunk_channels) * S::stride;
  launch_dependent(implicit_convolution_kernel<T, K, Hi, Band>, dim3(plan.row_groups, plan.chunks, plan.bands),
                   dim3(kThreads), shared, static_cast<cudaStream_t>(ctx.stream()), a, w);
}

// Two fp32 values that are bfloat16 already (the staged input is rounded) as a bf16x2 register, lo in
// the low half: their top halves.
__device__ __forceinline__ unsigned bf16_pair(float lo, float hi) {
  return __byte_perm(__float_as_uint(lo), __float_as_uint(hi), 0x7632);
}

// d += a b on tensor cores: a 16 x 16 bf16 tile (this lane's fragment), b 16 x 8, d 16 x 8 in fp32.
__device__ __forceinline__ void mma_bf16(float (&d)[4], const uint4& a, unsigned b0, unsigned b1) {
  asm volatile(
      "mma.sync.aligned.m16n8k16.row.col.f32.bf16.bf16.f32 {%0, %1, %2, %3}, {%4, %5, %6, %7}, {%8, %9}, "
      "{%0, %1, %2, %3};\n"
      : "+f"(d[0]), "+f"(d[1]), "+f"(d[2]), "+f"(d[3])
      : "r"(a.x), "r"(a.y), "r"(a.z), "r"(a.w), "r"(b0), "r"(b1));
}

// A tensor-core block's chunk of input channels and band of pixels (from its indices).
struct TensorBlock {
  int c0, channels, band, first_pixel;
};

// A warp's tile in its block and its split of the channels, for tile_warps tiles a block (a power of
// two up to kWarps, so that its divisions are shifts).
struct WarpRole {
  int tile_in_block, split, splits, split_shift;  // splits = 1 << split_shift
};
__device__ inline WarpRole warp_role(int warp, int tile_warps) {
  const int tile_shift = __ffs(tile_warps) - 1, split_shift = __ffs(kWarps) - 1 - tile_shift;
  return {warp & (tile_warps - 1), warp >> tile_shift, 1 << split_shift, split_shift};
}

// The tensor-core kernels' common start: the dependent-launch prologue, the block's chunk and band,
// and the chunk staged by every thread (stage_values), then a barrier.
template <class S>
__device__ TensorBlock start_tensor_block(const Args& a, const S& s, float* staged) {
  dependent_kernel_prologue();
  TensorBlock b;
  b.c0 = blockIdx.y * a.chunk_channels, b.channels = min(a.chunk_channels, a.padded_in - b.c0);
  b.band = blockIdx.z, b.first_pixel = b.band * s.band_pixels;
  stage_values(a, s, b.band, b.c0, b.channels, staged, threadIdx.x, kThreads);
  __syncthreads();
  return b;
}

// After the products of a tensor-core block: the warp splits' tiles added in split order (fragment by
// fragment in `parts`: the layout is the same in every warp), then the output (or the chunk's partial
// sums, and the last block's sum of them) written from split 0's fragments. Every thread calls it.
template <int NT>
__device__ void finish_tensor_tiles(const Args& a, float (&acc)[NT][4], float* parts, int tile_warps, int band_pixels,
                                    int first_pixel, int image_pixels) {
  const int lane = threadIdx.x % 32;
  const WarpRole role = warp_role(threadIdx.x / 32, tile_warps);  // (no structured binding: the lambda takes it)
  const int tile_in_block = role.tile_in_block, split = role.split, splits = role.splits;
  const int tile = blockIdx.x * tile_warps + tile_in_block;
  if (splits > 1) {
    auto part = [&](int sp, int j, int e) -> float& {
      return parts[(((sp - 1) * tile_warps + tile_in_block) * NT * 4 + j * 4 + e) * 32 + lane];
    };
    if (split > 0)
#pragma unroll
      for (int j = 0; j < NT; ++j)
#pragma unroll
        for (int e = 0; e < 4; ++e) part(split, j, e) = acc[j][e];
    __syncthreads();
    if (split == 0)
      for (int sp = 1; sp < splits; ++sp)
#pragma unroll
        for (int j = 0; j < NT; ++j)
#pragma unroll
          for (int e = 0; e < 4; ++e) acc[j][e] += part(sp, j, e);
  }
  if (split == 0)
#pragma unroll
    for (int j = 0; j < NT; ++j)
#pragma unroll
      for (int e = 0; e < 4; ++e) {
        const int row = tile * 16 + d_row(lane, e), n = 8 * j + d_column(lane, e), p = first_pixel + n;
        if (row >= a.out_channels || n >= band_pixels || p >= image_pixels) continue;
        if (a.chunks == 1) a.y[a.out_index(row, p, image_pixels)] = a.out(row, acc[j][e]);
        else a.partials[(int64_t(blockIdx.y) * a.out_channels + row) * image_pixels + p] = acc[j][e];
      }
  if (a.chunks == 1) return;
  add_chunks_in_order(a, blockIdx.x * tile_warps * 16, tile_warps * 16, first_pixel, band_pixels, image_pixels);
}

// The tensor-core kernel: block (row group bx, chunk by, band bz) of tile_warps 16-row tiles, each
// summed over the chunk's channels by kWarps / tile_warps warps (the splits, added in order in shared
// memory). A warp holds NT 16 x 8 tiles of the band's pixels. w: the packed fragments, tile-major,
// then step (`steps` a tile over all channels), then lane.
template <int NT>
__global__ void __launch_bounds__(kThreads) implicit_mma_kernel(Args a, TensorShape s, int tile_warps, int steps,
                                                                const uint4* __restrict__ w) {
  extern __shared__ float staged[];
  const auto [c0, channels, band, first_pixel] = start_tensor_block(a, s, staged);

  const int lane = threadIdx.x % 32;
  const auto [tile_in_block, split, splits, split_shift] = warp_role(threadIdx.x / 32, tile_warps);
  const int tile = blockIdx.x * tile_warps + tile_in_block;
  const int step_shift = s.step_shift();
  int offset[NT][4];  // where this lane's B values are in a step's staged channels
#pragma unroll
  for (int j = 0; j < NT; ++j)
#pragma unroll
    for (int q = 0; q < 4; ++q) offset[j][q] = s.b_offset(band, j, lane, q);
  const int split_steps = channels >> step_shift >> split_shift, first_step = split * split_steps;
  const uint4* wp = w + (int64_t(tile) * steps + (c0 >> step_shift) + first_step) * 32 + lane;
  const float* x = staged + (first_step << step_shift) * s.stride;
  float acc[NT][4];
#pragma unroll
  for (int j = 0; j < NT; ++j) acc[j][0] = acc[j][1] = acc[j][2] = acc[j][3] = 0.f;
  // The weights stream through registers a group of U steps ahead: the next group's fragments are
  // requested before this group's products, so that up to 2 U loads a lane are in flight (the deep
  // levels are bound by the weights' bytes; fewer steps ahead where the tiles take the registers).
  constexpr int U = NT >= 16 ? 1 : NT >= 8 ? 2 : NT >= 4 ? 4 : 8;
  uint4 now[U], next[U] = {};
  auto load = [&](uint4(&f)[U], int i0) {
#pragma unroll
    for (int u = 0; u < U; ++u) f[u] = i0 + u < split_steps ? __ldg(wp + int64_t(i0 + u) * 32) : make_uint4(0, 0, 0, 0);
  };
  load(now, 0);
  for (int i0 = 0; i0 < split_steps; i0 += U) {
    if (i0 + U < split_steps) load(next, i0 + U);
#pragma unroll
    for (int u = 0; u < U; ++u) {
      if (i0 + u >= split_steps) break;
      const float* xs = x + ((i0 + u) << step_shift) * s.stride;
#pragma unroll
      for (int j = 0; j < NT; ++j)
        mma_bf16(acc[j], now[u], bf16_pair(xs[offset[j][0]], xs[offset[j][1]]), bf16_pair(xs[offset[j][2]], xs[offset[j][3]]));
    }
#pragma unroll
    for (int u = 0; u < U; ++u) now[u] = next[u];
  }
  finish_tensor_tiles<NT>(a, acc, staged + a.chunk_channels * s.stride, tile_warps, s.band_pixels, first_pixel,
                          s.out_size * s.out_size);
}

template <int NT>
void launch_tensor_tiles(const Context& ctx, const ImplicitPlan& plan, const TensorShape& s, const Args& a,
                         const bfloat16_bits* w, int steps) {
  launch_dependent(implicit_mma_kernel<NT>, dim3(plan.row_groups, plan.chunks, plan.bands), dim3(kThreads),
                   tensor_shared_bytes(plan, s.stride, s.band_pixels), static_cast<cudaStream_t>(ctx.stream()), a, s,
                   kWarps / plan.warp_splits, steps, reinterpret_cast<const uint4*>(w));
}

void launch_tensor_cores(const Context& ctx, const ImplicitPlan& plan, const TensorShape& s, const Args& a,
                         const bfloat16_bits* w) {
  const int steps = plan.padded_in * s.slots / 16;
  switch (built_pixel_tiles(false, s.band_pixels)) {
    case 1: return launch_tensor_tiles<1>(ctx, plan, s, a, w, steps);
    case 2: return launch_tensor_tiles<2>(ctx, plan, s, a, w, steps);
    case 4: return launch_tensor_tiles<4>(ctx, plan, s, a, w, steps);
    case 8: return launch_tensor_tiles<8>(ctx, plan, s, a, w, steps);
    case 16: return launch_tensor_tiles<16>(ctx, plan, s, a, w, steps);
  }
  fail("internal: built_pixel_tiles lists ", pixel_tiles(s.band_pixels), " tiles, but no launch here takes them");
}

// d += a b on tensor cores in TF32: a 16 x 8 tile (this lane's fragment: rows g, g + 8, columns t,
// t + 4), b 8 x 8 (rows t, t + 4, column g), d 16 x 8 in fp32.
__device__ __forceinline__ void mma_tf32(float (&d)[4], const float (&a)[4], float b0, float b1) {
  asm volatile(
      "mma.sync.aligned.m16n8k8.row.col.f32.tf32.tf32.f32 {%0, %1, %2, %3}, {%4, %5, %6, %7}, {%8, %9}, "
      "{%0, %1, %2, %3};\n"
      : "+f"(d[0]), "+f"(d[1]), "+f"(d[2]), "+f"(d[3])
      : "r"(__float_as_uint(a[0])), "r"(__float_as_uint(a[1])), "r"(__float_as_uint(a[2])), "r"(__float_as_uint(a[3])),
        "r"(__float_as_uint(b0)), "r"(__float_as_uint(b1)));
}

// The 3x3 tensor-core kernel (3xTF32, fp32 accuracy): blocks, tiles and splits as the 4x4 one, 8 rows
// k a step (a split takes its share of the chunk's 9 x channels), w the layer's own KCRS weights.
template <int NT>
__global__ void __launch_bounds__(kThreads) implicit_tf32_kernel(Args a, SameTensorShape s, int tile_warps,
                                                                 const float* __restrict__ w) {
  extern __shared__ float staged[];
  const auto [c0, channels, band, first_pixel] = start_tensor_block(a, s, staged);

  const int lane = threadIdx.x % 32, warp = threadIdx.x / 32, g = lane / 4, t = lane % 4;
  const auto [tile_in_block, split, splits, split_shift] = warp_role(warp, tile_warps);
  const int tile = blockIdx.x * tile_warps + tile_in_block;
  int pixel[NT];
#pragma unroll
  for (int j = 0; j < NT; ++j) pixel[j] = s.pixel_offset(8 * j + g);
  const int steps = channels * 9 / 8, first = split * steps >> split_shift, last = (split + 1) * steps >> split_shift;
  const int64_t K = int64_t(a.in_channels) * 9;  // a row's weights
  const int r0 = tile * 16 + g, r1 = r0 + 8;
  const float* w0 = w + (r0 < a.out_channels ? r0 : 0) * K;
  const float* w1 = w + (r1 < a.out_channels ? r1 : 0) * K;
  float acc[NT][4];
#pragma unroll
  for (int j = 0; j < NT; ++j) acc[j][0] = acc[j][1] = acc[j][2] = acc[j][3] = 0.f;
#pragma unroll 2
  for (int step = first; step < last; ++step) {
    const int k0 = 8 * step + t, k1 = k0 + 4;  // this lane's columns of A, rows of B (chunk-relative)
    const int64_t kg0 = int64_t(c0) * 9 + k0, kg1 = kg0 + 4;
    const float v[4] = {r0 < a.out_channels && kg0 < K ? __ldg(w0 + kg0) : 0.f, r1 < a.out_channels && kg0 < K ? __ldg(w1 + kg0) : 0.f,
                        r0 < a.out_channels && kg1 < K ? __ldg(w0 + kg1) : 0.f, r1 < a.out_channels && kg1 < K ? __ldg(w1 + kg1) : 0.f};
    float big[4], small[4];
#pragma unroll
    for (int q = 0; q < 4; ++q) split_tf32(v[q], big[q], small[q]);
    const float* x0 = staged + s.tap_offset(k0);
    const float* x1 = staged + s.tap_offset(k1);
#pragma unroll
    for (int j = 0; j < NT; ++j) {
      float b0, b0s, b1, b1s;
      split_tf32(x0[pixel[j]], b0, b0s);
      split_tf32(x1[pixel[j]], b1, b1s);
      mma_tf32(acc[j], small, b0, b1);  // the small terms first, as they are smaller
      mma_tf32(acc[j], big, b0s, b1s);
      mma_tf32(acc[j], big, b0, b1);
    }
  }
  finish_tensor_tiles<NT>(a, acc, staged + a.chunk_channels * s.stride, tile_warps, s.band_pixels, first_pixel,
                          s.size * s.size);
}

template <int NT>
void launch_tf32_tiles(const Context& ctx, const ImplicitPlan& plan, const SameTensorShape& s, const Args& a, const float* w) {
  launch_dependent(implicit_tf32_kernel<NT>, dim3(plan.row_groups, plan.chunks, plan.bands), dim3(kThreads),
                   tensor_shared_bytes(plan, s.stride, s.band_pixels), static_cast<cudaStream_t>(ctx.stream()), a, s,
                   kWarps / plan.warp_splits, w);
}

void launch_tf32_tensor_cores(const Context& ctx, const ImplicitPlan& plan, const SameTensorShape& s, const Args& a,
                              const float* w) {
  switch (built_pixel_tiles(true, s.band_pixels)) {
    case 4: return launch_tf32_tiles<4>(ctx, plan, s, a, w);
    case 5: return launch_tf32_tiles<5>(ctx, plan, s, a, w);
    case 8: return launch_tf32_tiles<8>(ctx, plan, s, a, w);
  }
  fail("internal: built_pixel_tiles lists ", pixel_tiles(s.band_pixels), " 3x3 tiles, but no launch here takes them");
}

int device_sm_count() {
  int device = 0, value = 0;
  STREHL_CUDA_CHECK(cudaGetDevice(&device));
  STREHL_CUDA_CHECK(cudaDeviceGetAttribute(&value, cudaDevAttrMultiProcessorCount, device));
  return value;
}
#endif

// The CPU's twin of the blocks' work: per band, row and chunk, each lane's channels in order, the
// lanes added in order, then the chunks in order (the GPU adds its lanes by a butterfly instead).
template <ImplicitKind K, int Hi, int Band, class T>
void forward_shape_cpu(const ImplicitPlan& plan, const Args& a, const T* w) {
  using S = Shape<K, Hi, Band>;
  constexpr int P = S::out_pixels, image_pixels = S::out_size * S::out_size;
  std::vector<float> staged(size_t(a.padded_in) * S::in_pixels);
  for (int band = 0; band < plan.bands; ++band) {
    const int base = S::window_base(band);
    for (int c = 0; c < a.padded_in; ++c)
      for (int p = 0; p < S::in_pixels; ++p)
        staged[size_t(c) * S::in_pixels + p] = staged_value(a, c, base + p / Hi, p % Hi, Hi);
#pragma omp parallel for schedule(static)
    for (int row = 0; row < a.out_channels; ++row) {
      float total[P] = {}, chunk[P], lane_acc[power_of_two_at_least(P)];
      for (int c0 = 0; c0 < a.padded_in; c0 += plan.chunk_channels) {
        const int end = std::min(c0 + plan.chunk_channels, a.padded_in);
        for (float& v : chunk) v = 0.f;
        for (int lane = 0; lane < 32; ++lane) {
          for (float& v : lane_acc) v = 0.f;
          for (int c = c0 + lane; c < end; c += 32) {
            float wv[1][16] = {};
            if (S::four || c < a.in_channels)
              for (int t = 0; t < S::slots; ++t) wv[0][t] = weight_value(w, weight_index<K>(a, row, c, t));
            accumulate_channel<K, Hi, Band, 1>(staged.data() + size_t(c) * S::in_pixels, wv, lane_acc);
          }
          for (int p = 0; p < P; ++p) chunk[p] += lane_acc[p];
        }
        for (int p = 0; p < P; ++p) total[p] += chunk[p];
      }
      for (int p = 0; p < P && band * P + p < image_pixels; ++p)
        a.y[a.out_index(row, band * P + p, image_pixels)] = a.out(row, total[p]);
    }
  }
}

// The CPU twins' staging: start_tensor_block's, thread by thread.
template <class S>
void stage_chunk_cpu(const Args& a, const S& s, int band, int c0, int channels, std::vector<float>& staged) {
  for (int thread = 0; thread < kThreads; ++thread) stage_values(a, s, band, c0, channels, staged.data(), thread, kThreads);
}

// The CPU twins' output for a band: each tile's chunk sums ([chunk][tile][row][pixel]) added in chunk order.
void write_tensor_sums(const ImplicitPlan& plan, const std::vector<float>& sums, int tiles, int tile_values, int NT,
                       int first_pixel, int band_pixels, int image_pixels, const Args& a) {
  for (int tile = 0; tile < tiles; ++tile)
    for (int r = 0; r < 16; ++r)
      for (int n = 0; n < band_pixels; ++n) {
        const int row = tile * 16 + r, p = first_pixel + n;
        if (row >= a.out_channels || p >= image_pixels) continue;
        const size_t at = size_t(tile) * tile_values + size_t(r) * 8 * NT + n;
        float sum = sums[at];
        for (int chunk = 1; chunk < plan.chunks; ++chunk) sum += sums[size_t(chunk) * tiles * tile_values + at];
        a.y[a.out_index(row, p, image_pixels)] = a.out(row, sum);
      }
}

// The CPU's twin of the tensor-core kernel: the same staging, fragments (each tile's A and B put
// together from the lanes' values), steps, splits and chunks, in the kernel's order; inside one
// 16 x 8 x 16 product it sums over k in order, where the tensor cores keep an order of their own
// (so the GPU follows it within a tolerance).
void forward_tensor_cpu(const ImplicitPlan& plan, const TensorShape& s, const Args& a, const bfloat16_bits* w) {
  const int tile_warps = kWarps / plan.warp_splits, tiles = plan.row_groups * tile_warps;
  const int steps = plan.padded_in * s.slots / 16, step_channels = 16 / s.slots, NT = built_pixel_tiles(false, s.band_pixels);
  const int image_pixels = s.out_size * s.out_size, tile_values = 16 * 8 * NT;  // [row][pixel]
  std::vector<float> staged(size_t(plan.chunk_channels) * s.stride);
  std::vector<float> sums(size_t(plan.chunks) * tiles * tile_values);  // [chunk][tile][row][pixel]
  for (int band = 0; band < plan.bands; ++band) {
    const int first_pixel = band * s.band_pixels;
    for (int chunk = 0; chunk < plan.chunks; ++chunk) {
      const int c0 = chunk * plan.chunk_channels, channels = std::min(plan.chunk_channels, plan.padded_in - c0);
      stage_chunk_cpu(a, s, band, c0, channels, staged);
      const int split_steps = channels / step_channels / plan.warp_splits;
#pragma omp parallel for schedule(static)
      for (int tile = 0; tile < tiles; ++tile) {
        float* total = sums.data() + (size_t(chunk) * tiles + tile) * tile_values;
        std::vector<float> acc(tile_values);
        float A[16][16], B[16][8];
        for (int split = 0; split < plan.warp_splits; ++split) {
          std::fill(acc.begin(), acc.end(), 0.f);
          for (int i = 0; i < split_steps; ++i) {
            const int step = split * split_steps + i;  // within the chunk
            const bfloat16_bits* fragment = w + (int64_t(tile) * steps + c0 / step_channels + step) * 256;
            for (int lane = 0; lane < 32; ++lane)
              for (int e = 0; e < 8; ++e) A[a_row(lane, e)][a_column(lane, e)] = from_bfloat16(fragment[lane * 8 + e]);
            const float* x = staged.data() + size_t(step) * step_channels * s.stride;
            for (int j = 0; j < NT; ++j) {
              for (int lane = 0; lane < 32; ++lane)
                for (int q = 0; q < 4; ++q) B[b_row(lane, q)][lane / 4] = x[s.b_offset(band, j, lane, q)];
              for (int r = 0; r < 16; ++r)
                for (int n = 0; n < 8; ++n) {
                  float d = acc[size_t(r) * 8 * NT + 8 * j + n];
                  for (int k = 0; k < 16; ++k) d = std::fma(A[r][k], B[k][n], d);
                  acc[size_t(r) * 8 * NT + 8 * j + n] = d;
                }
            }
          }
          for (int v = 0; v < tile_values; ++v) total[v] = split == 0 ? acc[v] : total[v] + acc[v];
        }
      }
    }
    write_tensor_sums(plan, sums, tiles, tile_values, NT, first_pixel, s.band_pixels, image_pixels, a);
  }
}

// The CPU's twin of the 3x3 tensor-core kernel: its staging, 3xTF32 splits, steps of 8 rows k, the
// three products of a step in the kernel's order (each summed over k in order), splits and chunks.
void forward_tf32_cpu(const ImplicitPlan& plan, const SameTensorShape& s, const Args& a, const float* w) {
  const int tile_warps = kWarps / plan.warp_splits, tiles = plan.row_groups * tile_warps, splits = plan.warp_splits;
  const int NT = built_pixel_tiles(true, s.band_pixels), image_pixels = s.size * s.size, tile_values = 16 * 8 * NT;
  const int64_t K = int64_t(a.in_channels) * 9;
  std::vector<float> staged(size_t(plan.chunk_channels) * s.stride);
  std::vector<float> sums(size_t(plan.chunks) * tiles * tile_values);  // [chunk][tile][row][pixel]
  for (int band = 0; band < plan.bands; ++band) {
    const int first_pixel = band * s.band_pixels;
    for (int chunk = 0; chunk < plan.chunks; ++chunk) {
      const int c0 = chunk * plan.chunk_channels, channels = std::min(plan.chunk_channels, plan.padded_in - c0);
      stage_chunk_cpu(a, s, band, c0, channels, staged);
      const int steps = channels * 9 / 8;
#pragma omp parallel for schedule(static)
      for (int tile = 0; tile < tiles; ++tile) {
        float* total = sums.data() + (size_t(chunk) * tiles + tile) * tile_values;
        std::vector<float> acc(tile_values);
        float ab[16][8], as[16][8], bb[8][8], bs[8][8];
        for (int split = 0; split < splits; ++split) {
          std::fill(acc.begin(), acc.end(), 0.f);
          for (int step = split * steps / splits; step < (split + 1) * steps / splits; ++step) {
            for (int r = 0; r < 16; ++r)
              for (int k = 0; k < 8; ++k) {
                const int row = tile * 16 + r;
                const int64_t kg = int64_t(c0) * 9 + 8 * step + k;
                split_tf32(row < a.out_channels && kg < K ? w[row * K + kg] : 0.f, ab[r][k], as[r][k]);
              }
            for (int j = 0; j < NT; ++j) {
              for (int k = 0; k < 8; ++k)
                for (int n = 0; n < 8; ++n)
                  split_tf32(staged[s.tap_offset(8 * step + k) + s.pixel_offset(8 * j + n)], bb[k][n], bs[k][n]);
              for (int r = 0; r < 16; ++r)
                for (int n = 0; n < 8; ++n) {
                  float& d = acc[size_t(r) * 8 * NT + 8 * j + n];
                  for (int k = 0; k < 8; ++k) d = std::fma(as[r][k], bb[k][n], d);
                  for (int k = 0; k < 8; ++k) d = std::fma(ab[r][k], bs[k][n], d);
                  for (int k = 0; k < 8; ++k) d = std::fma(ab[r][k], bb[k][n], d);
                }
            }
          }
          for (int v = 0; v < tile_values; ++v) total[v] = split == 0 ? acc[v] : total[v] + acc[v];
        }
      }
    }
    write_tensor_sums(plan, sums, tiles, tile_values, NT, first_pixel, s.band_pixels, image_pixels, a);
  }
}

// The sizes a kernel is built for, per kind: one list for ImplicitLayer::size_supported and the dispatch.
template <ImplicitKind K, int... Sizes>
struct BuiltSizes {
  static bool contains(int size) { return ((size == Sizes) || ...); }
  // f.template operator()<K, size, its band rows>() when size is one of them; false when not.
  template <class F>
  static bool dispatch(int size, F& f) {
    return ((size == Sizes && (f.template operator()<K, Sizes, band_rows_of(K, Sizes)>(), true)) || ...);
  }
};
using DownSizes = BuiltSizes<ImplicitKind::down, 2, 4, 8, 16, 32, 64>;
using UpSizes = BuiltSizes<ImplicitKind::up, 1, 2, 4, 8, 16, 32>;
using SameSizes = BuiltSizes<ImplicitKind::same, 8, 16, 32, 40, 64>;

template <class F>
void dispatch_shape(const ImplicitLayer& layer, F&& f) {
  const bool done = layer.kind == ImplicitKind::down ? DownSizes::dispatch(layer.size, f)
                    : layer.kind == ImplicitKind::up ? UpSizes::dispatch(layer.size, f)
                                                     : SameSizes::dispatch(layer.size, f);
  if (!done) fail("internal: implicit convolution of an unsupported size ", layer.size);
}

// The 3x3 layers read fp32 KCRS weights only (prepare refuses bf16 for them): no bf16 instances.
#if defined(__CUDACC__)
template <class T>
struct GpuLaunch {
  const Context& ctx;
  const ImplicitPlan& plan;
  const Args& a;
  const T* w;
  template <ImplicitKind K, int Hi, int Band>
  void operator()() const {
    if constexpr (K == ImplicitKind::same && !std::is_same_v<T, float>) fail("internal: a bf16 3x3 implicit convolution");
    else launch_shape<K, Hi, Band>(ctx, plan, a, w);
  }
};
#endif

template <class T>
struct CpuForward {
  const ImplicitPlan& plan;
  const Args& a;
  const T* w;
  template <ImplicitKind K, int Hi, int Band>
  void operator()() const {
    if constexpr (K == ImplicitKind::same && !std::is_same_v<T, float>) fail("internal: a bf16 3x3 implicit convolution");
    else forward_shape_cpu<K, Hi, Band>(plan, a, w);
  }
};

int out_pixels_of(const ImplicitLayer& layer) { return layer.out_size() * layer.out_size(); }

}  // namespace

int ImplicitLayer::out_size() const { return output_size(kind, size); }

bool ImplicitLayer::size_supported() const {
  switch (kind) {
    case ImplicitKind::down: return DownSizes::contains(size);
    case ImplicitKind::up: return UpSizes::contains(size);
    case ImplicitKind::same: return SameSizes::contains(size);
  }
  return false;
}

std::string ImplicitLayer::describe() const {
  const char* what = kind == ImplicitKind::down ? "4x4 stride-2 convolution" : kind == ImplicitKind::up
                                                      ? "4x4 stride-2 transposed convolution" : "3x3 convolution";
  return std::string(what) + " from " + std::to_string(size) + " x " + std::to_string(size) + ", " +
         std::to_string(in_channels) + " -> " + std::to_string(out_channels) + " channels";
}

bool ImplicitPlan::tensor_cores_take(const ImplicitLayer& layer) {
  return layer.out_channels >= 16 && layer.size_supported();
}

// The tensor-core kernels' split: bands of at most 32 pixels (4 pixel tiles a warp; 2 rows for a
// transposed layer's output wider than 16), the fewest 16-row tiles a block whose split sums fit in
// shared memory (one, with 8 warps splitting the channels), and the chunk halved while the card has
// fewer than one block an SM (kTensorBlocksPerSm with STREHL_MMA_ONE_BLOCK=0) and each warp keeps 2
// steps. {} (no tensor cores) when nothing fits.
int ImplicitPlan::tensor_blocks_per_sm() {
  static const int blocks_per_sm = env_switch(kTensorOneBlockAnSm) ? 1 : kTensorBlocksPerSm;
  return blocks_per_sm;
}

namespace {
ImplicitPlan tensor_plan(const ImplicitLayer& layer, int sm_count) {
  const int blocks_per_sm = ImplicitPlan::tensor_blocks_per_sm();
  ImplicitPlan plan;
  plan.tensor_cores = true;
  plan.rows_per_warp = 16;
  const int out = layer.out_size();
  const bool same = layer.kind == ImplicitKind::same;
  plan.band_rows = out * out <= 32                     ? out
                   : layer.kind == ImplicitKind::up ? std::max(2, 32 / out / 2 * 2)
                                                      : std::max(1, 32 / out);
  plan.bands = (out + plan.band_rows - 1) / plan.band_rows;
  const int slots = centre_only_layer(layer.kind, layer.size) ? 4 : 16, tiles = (layer.out_channels + 15) / 16;
  // A step takes 1 channel (16 taps), 4 (their centre taps) or 8/9 of one (3x3), and a 4x4 layer's chunk
  // of steps splits evenly over up to 8 warps: 16 channels suffice, 32 for the centre taps.
  const int channel_multiple = slots == 4 ? 32 : 16;
  plan.padded_in = (layer.in_channels + channel_multiple - 1) / channel_multiple * channel_multiple;
  const int stride = same ? ((plan.band_rows + 2) * (layer.size + 2)) | 1  // SameTensorShape
                          : tensor_stride(window_rows(layer.kind, layer.size, plan.band_rows) * layer.size);
  auto chunk_steps = [&](int c) { return same ? c * 9 / 8 : c * slots / 16; };
  for (int tile_warps = 1; tile_warps <= kWarps; tile_warps *= 2) {
    plan.rows_per_block = 16 * tile_warps;
    plan.row_groups = (tiles + tile_warps - 1) / tile_warps;
    plan.warp_splits = kWarps / tile_warps;
    auto fits = [&](int c) {
      plan.chunk_channels = c;
      return tensor_shared_bytes(plan, stride, plan.band_rows * out) <= size_t(kSharedBytes);
    };
    auto halvable = [&](int c, int least_steps) {  // each warp keeps least_steps steps, the splits share them evenly
      const int steps = chunk_steps(c / 2);
      return c % 16 == 0 && steps >= least_steps * plan.warp_splits && (same || steps % plan.warp_splits == 0);
    };
    int chunk = plan.padded_in;
    while ((!fits(chunk) && halvable(chunk, 1)) ||
           (int64_t(plan.row_groups) * plan.bands * (plan.padded_in / chunk) < int64_t(blocks_per_sm) * sm_count &&
            halvable(chunk, 2)))
      chunk /= 2;
    if (!fits(chunk)) continue;
    plan.chunk_channels = chunk;
    plan.chunks = plan.padded_in / chunk;
    return plan;
  }
  return {};
}
}  // namespace

ImplicitPlan ImplicitPlan::of(const ImplicitLayer& layer, int sm_count, bool tensor_cores) {
  if (tensor_cores && tensor_cores_take(layer)) {
    const ImplicitPlan plan = tensor_plan(layer, sm_count);
    if (plan.tensor_cores) return plan;
  }
  ImplicitPlan plan;
  const int out = layer.out_size();
  plan.band_rows = band_rows_of(layer.kind, layer.size);
  plan.bands = (out + plan.band_rows - 1) / plan.band_rows;
  plan.padded_in = (layer.in_channels + 31) / 32 * 32;
  plan.rows_per_warp = warp_rows(plan.band_rows * out);
  plan.rows_per_block = kWarps * plan.rows_per_warp;
  plan.row_groups = (layer.out_channels + plan.rows_per_block - 1) / plan.rows_per_block;
  const int stride = (window_rows(layer.kind, layer.size, plan.band_rows) * layer.size) | 1;  // Shape::stride
  const int groups = plan.padded_in / 32, others = plan.row_groups * plan.bands;
  int per_chunk = 1;  // groups of 32 channels a block: double while the blocks outnumber kBlocksPerSm an SM
  while (per_chunk < groups && others * ((groups + per_chunk - 1) / per_chunk) > kBlocksPerSm * sm_count &&
         size_t(2 * per_chunk) * 32 * stride * sizeof(float) <= size_t(kSharedBytes))
    per_chunk *= 2;
  plan.chunk_channels = 32 * per_chunk;
  plan.chunks = (groups + per_chunk - 1) / per_chunk;
  return plan;
}

ImplicitConvolution::ImplicitConvolution(const ImplicitLayer& layer) : layer_(layer) {
  STREHL_REQUIRE(layer.in_channels > 0 && layer.out_channels > 0, "implicit convolution: channels must be > 0");
  STREHL_REQUIRE(layer.size_supported(), "implicit convolution: no kernel is built for a ", layer.describe(),
                 " (sizes: 4x4 convolutions from 2 to 64, transposed from 1 to 32, powers of 2; 3x3 from 8, 16, 32, 40 "
                 "or 64)");
}

bool ImplicitConvolution::takes(Dims input) const {
  return input.n == 1 && input.c == layer_.in_channels && input.h == layer_.size && input.w == layer_.size;
}

void ImplicitConvolution::prepare(const Context& ctx, const float* weight, bool bf16, int sm_count,
                                  std::optional<bool> tensor_cores) {
  STREHL_REQUIRE(!(bf16 && layer_.kind == ImplicitKind::same), "implicit convolution: a ", layer_.describe(),
                 " reads its fp32 weights in place; bf16 is for the 4x4 layers");
  int sms = sm_count;
#if defined(__CUDACC__)
  if (sms <= 0 && ctx.on_gpu()) sms = device_sm_count();
#endif
  if (sms <= 0) sms = kCpuSmCount;
  static const bool tensor_cores_by_default = env_switch(kImplicitTensorCores);
  // (the CPU runs the tensor-core kernel's twin only when asked to: tests; by default its lanes' sums)
  // (4x4 layers on tensor cores in bf16; 3x3 ones in fp32 by 3xTF32)
  const bool precision_taken = layer_.kind == ImplicitKind::same ? !bf16 : bf16;
  plan_ = ImplicitPlan::of(layer_, sms, precision_taken && tensor_cores.value_or(ctx.on_gpu() && tensor_cores_by_default));
  bf16_ = bf16;
  const ImplicitLayer l = layer_;
  const int padded_in = plan_.padded_in;
  if (plan_.tensor_cores && l.kind != ImplicitKind::same) {
    // mma fragments: per 16-row tile, per step (one channel's 16 taps, or four channels' centre taps),
    // per lane its 8 values: rows g, g + 8 and columns 2t, 2t + 1, 2t + 8, 2t + 9 in mma.sync's order.
    const int slots = centre_only_layer(l.kind, l.size) ? 4 : 16, steps = padded_in * slots / 16;
    const bool transposed = l.kind == ImplicitKind::up;
    const int64_t count = int64_t(plan_.row_groups) * plan_.rows_per_block * steps * 16;
    if (weight_bf16_.size() != count) weight_bf16_ = Buffer<bfloat16_bits>(ctx, {count});
    bfloat16_bits* out = weight_bf16_.data();
    for_each(ctx, count, [=] STREHL_HD(int64_t i) {
      const int e = int(i % 8), lane = int(i / 8 % 32), step = int(i / 256 % steps), tile = int(i / 256 / steps);
      const int row = tile * 16 + a_row(lane, e), k = a_column(lane, e);
      const int channel = step * (16 / slots) + k / slots, tap = slots == 16 ? k : slot_tap(k % 4);
      float v = 0.f;
      if (row < l.out_channels && channel < l.in_channels)
        v = transposed ? weight[(int64_t(channel) * l.out_channels + row) * 16 + tap]
                       : weight[(int64_t(row) * l.in_channels + channel) * 16 + tap];
      out[i] = to_bfloat16(v);
    });
  } else if (l.kind == ImplicitKind::same) {
    weight_in_place_ = weight;  // KCRS, as the slab keeps it: every update is seen
  } else {
    const bool transposed = l.kind == ImplicitKind::up;
    const int64_t count = int64_t(l.out_channels) * padded_in * 16;
    auto value = [=] STREHL_HD(int64_t i) {  // packed element i from PyTorch's layout
      const int within = int(i % 512), row = int(i / 512 / (padded_in / 32));
      const int channel = int(i / 512 % (padded_in / 32)) * 32 + within % 128 / 4;
      const int tap = slot_tap(within / 128 * 4 + within % 4);
      if (channel >= l.in_channels) return 0.f;
      return transposed ? weight[(int64_t(channel) * l.out_channels + row) * 16 + tap]
                        : weight[(int64_t(row) * l.in_channels + channel) * 16 + tap];
    };
    if (bf16) {
      if (weight_bf16_.size() != count) weight_bf16_ = Buffer<bfloat16_bits>(ctx, {count});
      bfloat16_bits* out = weight_bf16_.data();
      for_each(ctx, count, [=] STREHL_HD(int64_t i) { out[i] = to_bfloat16(value(i)); });
    } else {
      if (weight_.size() != count) weight_ = Buffer<float>(ctx, {count});
      float* out = weight_.data();
      for_each(ctx, count, [=] STREHL_HD(int64_t i) { out[i] = value(i); });
    }
  }
  const int64_t partial_count = plan_.chunks > 1 ? int64_t(plan_.chunks) * l.out_channels * out_pixels_of(l) : 1;
  if (partials_.size() != partial_count) partials_ = Buffer<float>(ctx, {partial_count});
  const int64_t counters = int64_t(plan_.row_groups) * plan_.bands;
  arrivals_.reserve(ctx, counters);
  prepared_ = true;
}

void ImplicitConvolution::forward(const Context& ctx, const ImplicitInput& input, const ChannelTransform& out, float* y) {
  STREHL_REQUIRE(prepared_, "implicit convolution: forward before prepare()");
  STREHL_REQUIRE(input.a && input.a_channels > 0 && input.a_channels <= layer_.in_channels &&
                     (input.a_channels == layer_.in_channels || input.b),
                 "implicit convolution: the input gives ", input.a_channels, " of ", layer_.in_channels,
                 " channels and no second source");
  const Args a{layer_.in_channels, layer_.out_channels, plan_.padded_in, plan_.chunk_channels, plan_.chunks,
               layer_.channels_last, input, out, bf16_, y, partials_.data(), arrivals_.data()};
  const float* fp32 = layer_.kind == ImplicitKind::same ? weight_in_place_ : weight_.data();
  if (!ctx.on_gpu()) {
    if (plan_.tensor_cores && layer_.kind == ImplicitKind::same) forward_tf32_cpu(plan_, same_tensor_shape_of(layer_, plan_), a, fp32);
    else if (plan_.tensor_cores) forward_tensor_cpu(plan_, tensor_shape_of(layer_, plan_), a, weight_bf16_.data());
    else if (bf16_) dispatch_shape(layer_, CpuForward<bfloat16_bits>{plan_, a, weight_bf16_.data()});
    else dispatch_shape(layer_, CpuForward<float>{plan_, a, fp32});
    return;
  }
#if defined(__CUDACC__)
  if (plan_.tensor_cores && layer_.kind == ImplicitKind::same)
    launch_tf32_tensor_cores(ctx, plan_, same_tensor_shape_of(layer_, plan_), a, fp32);
  else if (plan_.tensor_cores) launch_tensor_cores(ctx, plan_, tensor_shape_of(layer_, plan_), a, weight_bf16_.data());
  else if (bf16_) dispatch_shape(layer_, GpuLaunch<bfloat16_bits>{ctx, plan_, a, weight_bf16_.data()});
  else dispatch_shape(layer_, GpuLaunch<float>{ctx, plan_, a, fp32});
#else
  fail("internal: a GPU implicit convolution from a translation unit compiled without CUDA");
#endif
}

}  // namespace strehl::nn
