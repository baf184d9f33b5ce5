#include "nn/implicit_convolution.h"

#include <cmath>
#include <vector>

#include "engine/core/error.h"
#include "kernels/launch.h"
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
constexpr int kSharedBytes = 48 * 1024;   // the staged chunk, without the opt-in
constexpr int kCpuSmCount = 132;          // plans on the CPU: an H100's

// Tap slot s -> tap ky * 4 + kx: the four centre taps first (the only ones a 2 x 2 input's
// convolution and a 1 x 1 input's transposed convolution reach), then the other twelve in order.
STREHL_HD constexpr int slot_tap(int s) {
  if (s < 4) return (1 + s / 2) * 4 + 1 + s % 2;
  const int r = s - 4;  // ring taps 0 1 2 3 4 7 8 11 12 13 14 15
  return r < 4 ? r : r < 8 ? 4 + (r - 4) / 2 * 4 + (r - 4) % 2 * 3 : r + 4;
}

// A row's weights, per 32 input channels: 4 groups of 4 slots, each group lane-major, so that a
// warp reading one group of 32 consecutive channels reads 128 consecutive values.
STREHL_HD inline int64_t packed_index(int row, int channel, int slot, int padded_in) {
  return (int64_t(row) * (padded_in / 32) + channel / 32) * 512 + (slot / 4) * 128 + (channel % 32) * 4 + slot % 4;
}

// The compile-time shape of a supported layer, computed Band output rows at a time (a band of the
// image when the whole would have more than 64 pixels, else Band = out_size: the exact case). A band
// stages the input rows it reads (the window, zero outside the image); in the exact case that is
// the image itself and the taps that only meet the padding are skipped at compile time.
template <bool Transposed, int Hi, int Band>
struct Shape {
  static constexpr int out_size = Transposed ? 2 * Hi : Hi / 2;
  static constexpr bool exact = Band == out_size;
  static constexpr int window = exact ? Hi : Transposed ? Band / 2 + 2 : 2 * Band + 2;  // staged input rows
  static constexpr int in_pixels = window * Hi, out_pixels = Band * out_size;          // per band
  static constexpr int rows = out_pixels <= 4 ? 8 : out_pixels <= 16 ? 4 : 1;  // rows a warp: <= 128 sums a lane
  static constexpr int sums = rows * out_pixels;
  static constexpr bool centre_only = (!Transposed && Hi == 2) || (Transposed && Hi == 1);
  static constexpr int slots = centre_only ? 4 : 16;
  static constexpr int stride = in_pixels | 1;  // staged channels: an odd stride, no bank conflicts
  // The image row of the window's first row for band b (exact: 0).
  STREHL_HD static int window_base(int b) { return exact ? 0 : Transposed ? b * Band / 2 - 1 : 2 * b * Band - 1; }
};

// Output rows a band of this layer: all of them up to 64 output pixels; else 64 pixels' worth (even,
// for a transposed layer, so that a band starts on an even row; smaller for the 64-wide input).
STREHL_HD constexpr int band_rows_of(bool transposed, int size) {
  const int out = transposed ? 2 * size : size / 2;
  if (out * out <= 64) return out;
  if (transposed) return 64 / out >= 2 ? 64 / out : 2;
  return size == 64 ? 1 : 64 / out;
}

// The products of one input channel (x: its staged window, window x Hi values) with R rows'
// weights (w[r][slot]), added into each row's output pixels of the band; every index is a
// compile-time constant once unrolled.
template <bool Transposed, int Hi, int Band, int R>
STREHL_HD inline void accumulate_channel(const float* x, const float (&w)[R][16],
                                         float (&acc)[R * Shape<Transposed, Hi, Band>::out_pixels]) {
  using S = Shape<Transposed, Hi, Band>;
  constexpr int Wo = S::out_size, P = S::out_pixels;
STREHL_UNROLL
  for (int ly = 0; ly < S::window; ++ly)
STREHL_UNROLL
    for (int ix = 0; ix < Hi; ++ix) {
      const float xv = x[ly * Hi + ix];
STREHL_UNROLL
      for (int s = 0; s < S::slots; ++s) {
        const int tap = slot_tap(s), ky = tap / 4, kx = tap % 4;
        int oy, ox;
        if (Transposed) {  // output 2 i - 1 + k; the window starts at row b0 / 2 - 1 (banded)
          oy = 2 * ly + (S::exact ? -1 : -3) + ky, ox = 2 * ix - 1 + kx;
        } else {  // input 2 o - 1 + k; the window starts at row 2 b0 - 1 (banded)
          const int ny = ly + (S::exact ? 1 : 0) - ky, nx = ix + 1 - kx;
          if ((ny & 1) || (nx & 1)) continue;
          oy = ny / 2, ox = nx / 2;
        }
        if (oy < 0 || oy >= Band || ox < 0 || ox >= Wo) continue;
STREHL_UNROLL
        for (int r = 0; r < R; ++r) acc[r * P + oy * Wo + ox] = fmaf(w[r][s], xv, acc[r * P + oy * Wo + ox]);
      }
    }
}

struct Args {
  int in_channels, out_channels, padded_in, chunk_channels, chunks;
  ImplicitInput input;
  ChannelTransform out;
  bool round_input;
  float* y;
  float* partials;
  unsigned* arrivals;
};

// Input channel c at row iy, column ix (size x size) as the convolution reads it: transformed, zero
// past the real channels and outside the image.
STREHL_HD inline float staged_value(const Args& a, int c, int iy, int ix, int size) {
  if (iy < 0 || iy >= size) return 0.f;
  const ImplicitInput& in = a.input;
  const int64_t p = int64_t(iy) * size + ix, plane = int64_t(size) * size;
  float v = 0.f;
  if (c < in.a_channels) v = in.ta(c, in.a[c * plane + p]);
  else if (c < a.in_channels) v = in.tb(c - in.a_channels, in.b[(c - in.a_channels) * plane + p]);
  return a.round_input ? from_bfloat16(to_bfloat16(v)) : v;
}

STREHL_HD inline float weight_value(const float* w, int64_t i) { return w[i]; }
STREHL_HD inline float weight_value(const bfloat16_bits* w, int64_t i) { return from_bfloat16(w[i]); }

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

// Block (row group bx, chunk by, band bz); see the header.
template <class T, bool Transposed, int Hi, int Band>
__global__ void __launch_bounds__(kThreads) implicit_convolution_kernel(Args a, const T* __restrict__ w) {
  using S = Shape<Transposed, Hi, Band>;
  constexpr int R = S::rows, P = S::out_pixels, V = S::sums, image_pixels = S::out_size * S::out_size;
  extern __shared__ float staged[];
  __shared__ bool finishing;
  dependent_kernel_prologue();
  const int c0 = blockIdx.y * a.chunk_channels, channels = min(a.chunk_channels, a.padded_in - c0);
  const int base = S::window_base(blockIdx.z), first_pixel = blockIdx.z * P;  // the band's window row, output pixel
  for (int i = threadIdx.x; i < channels * S::in_pixels; i += kThreads) {
    const int cl = i / S::in_pixels, p = i % S::in_pixels;
    staged[cl * S::stride + p] = staged_value(a, c0 + cl, base + p / Hi, p % Hi, Hi);
  }
  __syncthreads();

  const int lane = threadIdx.x % 32, warp = threadIdx.x / 32;
  const int row0 = blockIdx.x * kWarps * R + warp * R;
  float acc[V];
#pragma unroll
  for (int i = 0; i < V; ++i) acc[i] = 0.f;
  for (int cl = lane; cl < channels; cl += 32) {  // channels is a multiple of 32: no lane leaves early
    float wv[R][16];
#pragma unroll
    for (int r = 0; r < R; ++r)
#pragma unroll
      for (int g = 0; g < S::slots / 4; ++g) {
        if (row0 + r < a.out_channels) load_group(w + packed_index(row0 + r, c0 + cl, 4 * g, a.padded_in), &wv[r][4 * g]);
        else wv[r][4 * g] = wv[r][4 * g + 1] = wv[r][4 * g + 2] = wv[r][4 * g + 3] = 0.f;
      }
    accumulate_channel<Transposed, Hi, Band, R>(staged + cl * S::stride, wv, acc);
  }
  using Sums = ScatteredSums<V>;
  warp_reduce_scatter<V, 16>(acc, lane);
  if (Sums::holds(lane)) {
    const int first = Sums::first(lane);
#pragma unroll
    for (int j = 0; j < Sums::held; ++j) {
      const int row = row0 + (first + j) / P, p = first_pixel + (first + j) % P;
      if (row >= a.out_channels) continue;
      if (a.chunks == 1) a.y[int64_t(row) * image_pixels + p] = a.out(row, acc[j]);
      else a.partials[(int64_t(blockIdx.y) * a.out_channels + row) * image_pixels + p] = acc[j];
    }
  }
  if (a.chunks == 1) return;
  // The last block of this row group and band to arrive adds the chunks' sums in chunk order.
  unsigned* arrivals = a.arrivals + blockIdx.z * gridDim.x + blockIdx.x;
  __threadfence();
  __syncthreads();
  if (threadIdx.x == 0) finishing = atomicAdd(arrivals, 1u) == unsigned(a.chunks - 1);
  __syncthreads();
  if (!finishing) return;
  __threadfence();
  const int first_row = blockIdx.x * kWarps * R;
  for (int i = threadIdx.x; i < kWarps * R * P; i += kThreads) {
    const int row = first_row + i / P, p = first_pixel + i % P;
    if (row >= a.out_channels) continue;
    float sum = 0.f;
    for (int c = 0; c < a.chunks; ++c) sum += __ldcg(a.partials + (int64_t(c) * a.out_channels + row) * image_pixels + p);
    a.y[int64_t(row) * image_pixels + p] = a.out(row, sum);
  }
  if (threadIdx.x == 0) *arrivals = 0u;  // for the next launch (stream-ordered after this grid)
}

template <bool Transposed, int Hi, int Band, class T>
void launch_shape(const Context& ctx, const ImplicitPlan& plan, const Args& a, const T* w) {
  using S = Shape<Transposed, Hi, Band>;
  const size_t shared = sizeof(float) * size_t(plan.chunk_channels) * S::stride;
  launch_dependent(implicit_convolution_kernel<T, Transposed, Hi, Band>, dim3(plan.row_groups, plan.chunks, plan.bands),
                   dim3(kThreads), shared, static_cast<cudaStream_t>(ctx.stream()), a, w);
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
template <bool Transposed, int Hi, int Band, class T>
void forward_shape_cpu(const ImplicitPlan& plan, const Args& a, const T* w) {
  using S = Shape<Transposed, Hi, Band>;
  constexpr int P = S::out_pixels, image_pixels = S::out_size * S::out_size;
  std::vector<float> staged(size_t(a.padded_in) * S::in_pixels);
  for (int band = 0; band < plan.bands; ++band) {
    const int base = S::window_base(band);
    for (int c = 0; c < a.padded_in; ++c)
      for (int p = 0; p < S::in_pixels; ++p)
        staged[size_t(c) * S::in_pixels + p] = staged_value(a, c, base + p / Hi, p % Hi, Hi);
#pragma omp parallel for schedule(static)
    for (int row = 0; row < a.out_channels; ++row) {
      float total[P] = {}, chunk[P], lane_acc[P];
      for (int c0 = 0; c0 < a.padded_in; c0 += plan.chunk_channels) {
        const int end = std::min(c0 + plan.chunk_channels, a.padded_in);
        for (float& v : chunk) v = 0.f;
        for (int lane = 0; lane < 32; ++lane) {
          for (float& v : lane_acc) v = 0.f;
          for (int c = c0 + lane; c < end; c += 32) {
            float wv[1][16] = {};
            for (int s = 0; s < S::slots; ++s) wv[0][s] = weight_value(w, packed_index(row, c, s, a.padded_in));
            accumulate_channel<Transposed, Hi, Band, 1>(staged.data() + size_t(c) * S::in_pixels, wv, lane_acc);
          }
          for (int p = 0; p < P; ++p) chunk[p] += lane_acc[p];
        }
        for (int p = 0; p < P; ++p) total[p] += chunk[p];
      }
      for (int p = 0; p < P; ++p) a.y[int64_t(row) * image_pixels + band * P + p] = a.out(row, total[p]);
    }
  }
}

// f.template operator()<Transposed, Hi, Band>() for the layer's built shape.
template <class F>
void dispatch_shape(const ImplicitLayer& layer, F&& f) {
  if (layer.transposed) {
    switch (layer.size) {
      case 1: return f.template operator()<true, 1, band_rows_of(true, 1)>();
      case 2: return f.template operator()<true, 2, band_rows_of(true, 2)>();
      case 4: return f.template operator()<true, 4, band_rows_of(true, 4)>();
      case 8: return f.template operator()<true, 8, band_rows_of(true, 8)>();
      case 16: return f.template operator()<true, 16, band_rows_of(true, 16)>();
      case 32: return f.template operator()<true, 32, band_rows_of(true, 32)>();
    }
  } else {
    switch (layer.size) {
      case 2: return f.template operator()<false, 2, band_rows_of(false, 2)>();
      case 4: return f.template operator()<false, 4, band_rows_of(false, 4)>();
      case 8: return f.template operator()<false, 8, band_rows_of(false, 8)>();
      case 16: return f.template operator()<false, 16, band_rows_of(false, 16)>();
      case 32: return f.template operator()<false, 32, band_rows_of(false, 32)>();
      case 64: return f.template operator()<false, 64, band_rows_of(false, 64)>();
    }
  }
  fail("internal: implicit convolution of an unsupported size ", layer.size);
}

#if defined(__CUDACC__)
template <class T>
struct GpuLaunch {
  const Context& ctx;
  const ImplicitPlan& plan;
  const Args& a;
  const T* w;
  template <bool Transposed, int Hi, int Band>
  void operator()() const { launch_shape<Transposed, Hi, Band>(ctx, plan, a, w); }
};
#endif

template <class T>
struct CpuForward {
  const ImplicitPlan& plan;
  const Args& a;
  const T* w;
  template <bool Transposed, int Hi, int Band>
  void operator()() const { forward_shape_cpu<Transposed, Hi, Band>(plan, a, w); }
};

int out_pixels_of(const ImplicitLayer& layer) { return layer.out_size() * layer.out_size(); }

}  // namespace

bool ImplicitLayer::size_supported() const {
  for (int built : {1, 2, 4, 8, 16, 32})
    if (size == (transposed ? built : 2 * built)) return true;
  return false;
}

ImplicitPlan ImplicitPlan::of(const ImplicitLayer& layer, int sm_count) {
  ImplicitPlan plan;
  const int out = layer.out_size();
  plan.band_rows = band_rows_of(layer.transposed, layer.size);
  plan.bands = out / plan.band_rows;
  const int pixels = plan.band_rows * out;                      // Shape::out_pixels
  plan.rows_per_warp = pixels <= 4 ? 8 : pixels <= 16 ? 4 : 1;  // Shape::rows
  plan.rows_per_block = kWarps * plan.rows_per_warp;
  plan.row_groups = (layer.out_channels + plan.rows_per_block - 1) / plan.rows_per_block;
  plan.padded_in = (layer.in_channels + 31) / 32 * 32;
  const bool exact = plan.bands == 1;
  const int window = exact ? layer.size : layer.transposed ? plan.band_rows / 2 + 2 : 2 * plan.band_rows + 2;
  const int stride = (window * layer.size) | 1;  // Shape::stride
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
  STREHL_REQUIRE(layer.size_supported(), "implicit convolution: a ", layer.transposed ? "transposed " : "",
                 "convolution from ", layer.size, " x ", layer.size, " pixels is not built (",
                 layer.transposed ? "1, 2 or 4" : "2, 4, 8 or 16", ")");
}

bool ImplicitConvolution::takes(Dims input) const {
  return input.n == 1 && input.c == layer_.in_channels && input.h == layer_.size && input.w == layer_.size;
}

void ImplicitConvolution::prepare(const Context& ctx, const float* weight, bool bf16, int sm_count) {
  int sms = sm_count;
#if defined(__CUDACC__)
  if (sms <= 0 && ctx.on_gpu()) sms = device_sm_count();
#endif
  if (sms <= 0) sms = kCpuSmCount;
  plan_ = ImplicitPlan::of(layer_, sms);
  bf16_ = bf16;
  const ImplicitLayer l = layer_;
  const int padded_in = plan_.padded_in;
  const int64_t count = int64_t(l.out_channels) * padded_in * 16;
  auto value = [=] STREHL_HD(int64_t i) {  // packed element i from PyTorch's layout
    const int within = int(i % 512), row = int(i / 512 / (padded_in / 32));
    const int channel = int(i / 512 % (padded_in / 32)) * 32 + within % 128 / 4;
    const int tap = slot_tap(within / 128 * 4 + within % 4);
    if (channel >= l.in_channels) return 0.f;
    return l.transposed ? weight[(int64_t(channel) * l.out_channels + row) * 16 + tap]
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
  const int64_t partial_count = plan_.chunks > 1 ? int64_t(plan_.chunks) * l.out_channels * out_pixels_of(l) : 1;
  if (partials_.size() != partial_count) partials_ = Buffer<float>(ctx, {partial_count});
  const int64_t counters = int64_t(plan_.row_groups) * plan_.bands;
  if (arrivals_.size() != counters) arrivals_ = Buffer<unsigned>::zeros(ctx, {counters});
  prepared_ = true;
}

void ImplicitConvolution::forward(const Context& ctx, const ImplicitInput& input, const ChannelTransform& out, float* y) {
  STREHL_REQUIRE(prepared_, "implicit convolution: forward before prepare()");
  STREHL_REQUIRE(input.a && input.a_channels > 0 && input.a_channels <= layer_.in_channels &&
                     (input.a_channels == layer_.in_channels || input.b),
                 "implicit convolution: the input gives ", input.a_channels, " of ", layer_.in_channels,
                 " channels and no second source");
  const Args a{layer_.in_channels, layer_.out_channels, plan_.padded_in, plan_.chunk_channels, plan_.chunks,
               input, out, bf16_, y, partials_.data(), arrivals_.data()};
  if (!ctx.on_gpu()) {
    if (bf16_) dispatch_shape(layer_, CpuForward<bfloat16_bits>{plan_, a, weight_bf16_.data()});
    else dispatch_shape(layer_, CpuForward<float>{plan_, a, weight_.data()});
    return;
  }
#if defined(__CUDACC__)
  if (bf16_) dispatch_shape(layer_, GpuLaunch<bfloat16_bits>{ctx, plan_, a, weight_bf16_.data()});
  else dispatch_shape(layer_, GpuLaunch<float>{ctx, plan_, a, weight_.data()});
#else
  fail("internal: a GPU implicit convolution from a translation unit compiled without CUDA");
#endif
}

}  // namespace strehl::nn
