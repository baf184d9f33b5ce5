#include "nn/bf16_activations.h"

#include <algorithm>
#include <vector>

#include "kernels/float4_access.h"
#include "kernels/launch.h"
#include "nn/channel_bias.h"

namespace strehl::nn {

namespace {
// Eight bfloat16 values moved as one 16-byte load or store (a pixel's channels 8j .. 8j + 7).
struct alignas(16) Bf16x8 {
  bfloat16_bits v[8];
};

bool octet_aligned(int64_t count, const void* a, const void* b = nullptr, const void* c = nullptr) {
  auto ok = [](const void* p) { return reinterpret_cast<uintptr_t>(p) % 16 == 0; };
  return count % 8 == 0 && ok(a) && ok(b) && ok(c);
}
}  // namespace

void nchw_to_nhwc_bfloat16(const Context& ctx, Dims d, const float* in, int stored_c, bfloat16_bits* out) {
  STREHL_REQUIRE(stored_c >= d.c, "nchw_to_nhwc_bfloat16: ", stored_c, " stored channels for ", d.str());
  const int64_t plane = d.plane();
  const int c = d.c;
  // One pixel a thread: each channel's plane read coalesced across the warp, the pixel written as
  // 16-byte octets where the stored channels allow (reading in output order, one channel plane per
  // thread in turn, took 28-31 us for a 10-channel batch of 256 on an H200: ncu).
  if (stored_c % 8 == 0 && octet_aligned(0, out)) {
    const int octets = stored_c / 8;
    for_each(ctx, d.n * plane, [=] STREHL_HD(int64_t pixel) {
      const float* src = in + pixel / plane * c * plane + pixel % plane;
      Bf16x8* dst = reinterpret_cast<Bf16x8*>(out) + pixel * octets;
      for (int o = 0; o < octets; ++o) {
        Bf16x8 v;
        for (int k = 0; k < 8; ++k) {
          const int ch = o * 8 + k;
          v.v[k] = ch < c ? to_bfloat16(src[ch * plane]) : bfloat16_bits(0);
        }
        dst[o] = v;
      }
    });
    return;
  }
  for_each(ctx, d.n * plane * stored_c, [=] STREHL_HD(int64_t i) {  // written in order
    const int ch = int(i % stored_c);
    const int64_t pixel = i / stored_c;
    out[i] = ch < c ? to_bfloat16(in[(pixel / plane * c + ch) * plane + pixel % plane]) : bfloat16_bits(0);
  });
}

void nhwc_bfloat16_to_nchw(const Context& ctx, Dims d, int stored_c, const bfloat16_bits* in, float* out) {
  STREHL_REQUIRE(stored_c >= d.c, "nhwc_bfloat16_to_nchw: ", stored_c, " stored channels for ", d.str());
  const int64_t plane = d.plane();
  const int c = d.c;
  for_each(ctx, d.count(), [=] STREHL_HD(int64_t i) {  // written in order (NCHW)
    const int64_t p = i % plane, n = i / plane / c;
    const int ch = int(i / plane % c);
    out[i] = from_bfloat16(in[(n * plane + p) * stored_c + ch]);
  });
}

void bfloat16_to_float(const Context& ctx, int64_t n, const bfloat16_bits* in, float* out) {
  if (octet_aligned(n, in, out)) {
    // two 16-byte stores: eight scalar ones a thread, 32 bytes apart across the warp, took 185 us for
    // the 26 M values of a trunk gradient on an H200 (ncu), 4.7x the bias + ReLU pass below
    for_each(ctx, n / 8, [=] STREHL_HD(int64_t j) {
      const Bf16x8 v = reinterpret_cast<const Bf16x8*>(in)[j];
      Float4 lo, hi;
      for (int k = 0; k < 4; ++k) lo.v[k] = from_bfloat16(v.v[k]), hi.v[k] = from_bfloat16(v.v[k + 4]);
      store4(out + j * 8, lo);
      store4(out + j * 8 + 4, hi);
    });
    return;
  }
  for_each(ctx, n, [=] STREHL_HD(int64_t i) { out[i] = from_bfloat16(in[i]); });
}

void kcrs_to_krsc_bfloat16(const Context& ctx, int k, int c, int r, int s, int krsc_c, const float* in,
                           bfloat16_bits* out) {
  STREHL_REQUIRE(krsc_c >= c, "kcrs_to_krsc_bfloat16: ", krsc_c, " KRSC channels for a ", c, "-channel weight");
  const int rs = r * s;
  for_each(ctx, int64_t(k) * krsc_c * rs, [=] STREHL_HD(int64_t i) {  // i over KRSC
    const int ch = int(i % krsc_c), tap = int(i / krsc_c % rs), o = int(i / (int64_t(krsc_c) * rs));
    out[i] = ch < c ? to_bfloat16(in[(int64_t(o) * c + ch) * rs + tap]) : bfloat16_bits(0);
  });
}

void add_krsc_bfloat16_to_kcrs(const Context& ctx, int k, int c, int r, int s, int krsc_c, const bfloat16_bits* in,
                               float* out) {
  STREHL_REQUIRE(krsc_c >= c, "add_krsc_bfloat16_to_kcrs: ", krsc_c, " KRSC channels for a ", c, "-channel weight");
  const int rs = r * s;
  for_each(ctx, int64_t(k) * c * rs, [=] STREHL_HD(int64_t i) {  // i over KCRS
    const int tap = int(i % rs), ch = int(i / rs % c), o = int(i / (int64_t(c) * rs));
    out[i] += from_bfloat16(in[(int64_t(o) * rs + tap) * krsc_c + ch]);
  });
}

void copy_channels_bfloat16(const Context& ctx, int64_t pixels, int in_c, const bfloat16_bits* in, int out_c,
                            bfloat16_bits* out) {
  for_each(ctx, pixels * out_c, [=] STREHL_HD(int64_t i) {  // written in order
    const int64_t pixel = i / out_c;
    const int ch = int(i % out_c);
    out[i] = ch < in_c ? in[pixel * in_c + ch] : bfloat16_bits(0);
  });
}

namespace {
// max(v + bias[c], 0), rounded to bf16: the trunk stage's epilogue
STREHL_HD inline bfloat16_bits biased_relu(bfloat16_bits v, const float* bias, int c) {
  const float t = from_bfloat16(v) + (bias ? bias[c] : 0.f);
  return to_bfloat16(t > 0.f ? t : 0.f);
}
}  // namespace

void add_channel_bias_relu_bfloat16(const Context& ctx, Bf16Tensor y, const float* bias) {
  bfloat16_bits* out = y.data;
  const int channels = y.dims.c;
  const int64_t count = y.dims.count();
  if (channels % 8 == 0 && octet_aligned(count, out)) {  // 8 channels of a pixel per thread
    for_each(ctx, count / 8, [=] STREHL_HD(int64_t j) {
      Bf16x8* p = reinterpret_cast<Bf16x8*>(out) + j;
      Bf16x8 v = *p;
      const int c = int(j * 8 % channels);
      for (int k = 0; k < 8; ++k) v.v[k] = biased_relu(v.v[k], bias, c + k);
      *p = v;
    });
    return;
  }
  for_each(ctx, count, [=] STREHL_HD(int64_t i) { out[i] = biased_relu(out[i], bias, int(i % channels)); });
}

void add_channel_bias_relu_bfloat16_to_float(const Context& ctx, ConstBf16Tensor conv, const float* bias, Tensor y) {
  STREHL_REQUIRE(conv.dims == y.dims, "bf16 bias + ReLU: shapes ", conv.dims.str(), " and ", y.dims.str(), " differ");
  const bfloat16_bits* in = conv.data;
  float* out = y.data;
  const int channels = y.dims.c;
  const int64_t count = y.dims.count();
  if (channels % 8 == 0 && octet_aligned(count, in, out)) {
    for_each(ctx, count / 8, [=] STREHL_HD(int64_t j) {
      const Bf16x8 v = reinterpret_cast<const Bf16x8*>(in)[j];
      const int c = int(j * 8 % channels);
      Float4 lo, hi;
      for (int k = 0; k < 4; ++k) {
        lo.v[k] = from_bfloat16(biased_relu(v.v[k], bias, c + k));
        hi.v[k] = from_bfloat16(biased_relu(v.v[k + 4], bias, c + k + 4));
      }
      store4(out + j * 8, lo);
      store4(out + j * 8 + 4, hi);
    });
    return;
  }
  for_each(ctx, count, [=] STREHL_HD(int64_t i) { out[i] = from_bfloat16(biased_relu(in[i], bias, int(i % channels))); });
}

namespace {
// Eight values of a pixel's channels 8o .. 8o + 7, widened to float, from bf16 or fp32 storage.
struct Octet {
  float v[8];
};
STREHL_HD inline Octet load8(const bfloat16_bits* p, int64_t o) {
  const Bf16x8 b = reinterpret_cast<const Bf16x8*>(p)[o];
  Octet r;
  for (int k = 0; k < 8; ++k) r.v[k] = from_bfloat16(b.v[k]);
  return r;
}
STREHL_HD inline Octet load8(const float* p, int64_t o) {
  const Float4 a = load4(p + o * 8), b = load4(p + o * 8 + 4);
  Octet r;
  for (int k = 0; k < 4; ++k) {
    r.v[k] = a.v[k];
    r.v[k + 4] = b.v[k];
  }
  return r;
}
STREHL_HD inline float float_of(float v) { return v; }
STREHL_HD inline float float_of(bfloat16_bits b) { return from_bfloat16(b); }
// dz = bf16(dy) where y > 0, else 0 (dy already bf16 passes unchanged: the rounding of a bf16 value is itself)
STREHL_HD inline bfloat16_bits masked(float y, float dy) { return y > 0.f ? to_bfloat16(dy) : bfloat16_bits(0); }
}  // namespace

#if defined(__CUDACC__)
namespace {
constexpr int kSumThreads = 256;

// Block k masks rows [k rpb, (k + 1) rpb) (a row: one pixel's channels, 8 per thread): thread t takes
// octet t % octets of rows t / octets, t / octets + lanes, ...; then the lanes' sums are added per
// channel in lane order into partials[c chunks + k] (with db).
template <class T>
__global__ void relu_bfloat16_partials_kernel(const T* dy, const T* y, bfloat16_bits* dz, int64_t rows, int channels,
                                              int rpb, float* partials) {
  dependent_kernel_prologue();
  const int octets = channels / 8, lanes = kSumThreads / octets, k = blockIdx.x, chunks = gridDim.x;
  const int q = threadIdx.x % octets, lane = threadIdx.x / octets;
  float acc[8] = {0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f};
  if (lane < lanes) {
    const int64_t first = int64_t(k) * rpb, last = min(rows, first + rpb);
    for (int64_t r = first + lane; r < last; r += lanes) {
      const int64_t o = (r * channels) / 8 + q;
      const Octet g = load8(dy, o), out = load8(y, o);
      Bf16x8 v;
      for (int j = 0; j < 8; ++j) {
        v.v[j] = masked(out.v[j], g.v[j]);
        acc[j] += from_bfloat16(v.v[j]);
      }
      reinterpret_cast<Bf16x8*>(dz)[o] = v;
    }
  }
  if (!partials) return;
  extern __shared__ float sums[];  // lanes x channels
  if (lane < lanes)
    for (int j = 0; j < 8; ++j) sums[lane * channels + 8 * q + j] = acc[j];
  __syncthreads();
  for (int c = threadIdx.x; c < channels; c += kSumThreads) {
    float total = 0.f;
    for (int l = 0; l < lanes; ++l) total += sums[l * channels + c];
    partials[int64_t(c) * chunks + k] = total;
  }
}
}  // namespace
#endif

namespace {
template <class T>
void relu_gradient_to_bfloat16(const Context& ctx, const T* y, const T* dy, Dims d, bfloat16_bits* dz, float* db) {
  const int64_t count = d.count();
  if (count == 0) return;
  if (ctx.on_gpu()) {
#if defined(__CUDACC__)
    STREHL_REQUIRE(d.c % 8 == 0 && d.c <= kSumThreads * 8 && octet_aligned(count, y, dy, dz) &&
                       reinterpret_cast<uintptr_t>(y) % 16 == 0 && reinterpret_cast<uintptr_t>(dy) % 16 == 0,
                   "bf16 ReLU backward: ", d.c, " channels; the GPU pass takes a multiple of 8, at most ",
                   kSumThreads * 8, ", on 16-byte aligned tensors");
    // Blocks of about 32768 values (a whole number of lanes' rows), whole rows: a fixed order.
    const int lanes = kSumThreads / (d.c / 8);
    const int64_t rows = count / d.c;
    const int rpb = std::max(lanes, (32768 / d.c) / lanes * lanes);
    const int64_t chunks = (rows + rpb - 1) / rpb;
    STREHL_REQUIRE(chunks < (int64_t(1) << 31), "bf16 ReLU backward: ", rows, " rows are too many");
    float* partials = db ? static_cast<float*>(ctx.scratch(sizeof(float) * std::size_t(chunks) * d.c)) : nullptr;
    const size_t shared = sizeof(float) * size_t(lanes) * d.c;
    launch_dependent(relu_bfloat16_partials_kernel<T>, dim3(unsigned(chunks)), dim3(kSumThreads), shared,
                     static_cast<cudaStream_t>(ctx.stream()), dy, y, dz, rows, d.c, rpb, partials);
    if (db) accumulate_partial_sums(ctx, partials, d.c, int(chunks), db);
#else
    fail("internal: a GPU launch from a translation unit compiled without CUDA");
#endif
    return;
  }
  for_each(ctx, count, [=] STREHL_HD(int64_t i) {
    dz[i] = masked(float_of(y[i]), float_of(dy[i]));
  });
  if (!db) return;
  const int64_t rows = count / d.c;
  std::vector<double> sums(d.c, 0.0);
  for (int64_t r = 0; r < rows; ++r)
    for (int c = 0; c < d.c; ++c) sums[c] += from_bfloat16(dz[r * d.c + c]);
  for (int c = 0; c < d.c; ++c) db[c] += float(sums[c]);
}
}  // namespace

void relu_gradient_bfloat16(const Context& ctx, ConstBf16Tensor y, ConstBf16Tensor dy, Bf16Tensor dz, float* db) {
  STREHL_REQUIRE(y.dims == dy.dims && y.dims == dz.dims, "bf16 ReLU backward: shapes ", y.dims.str(), ", ",
                 dy.dims.str(), " and ", dz.dims.str(), " differ");
  relu_gradient_to_bfloat16(ctx, y.data, dy.data, dy.dims, dz.data, db);
}

void relu_gradient_float_to_bfloat16(const Context& ctx, ConstTensor y, ConstTensor dy, Bf16Tensor dz, float* db) {
  STREHL_REQUIRE(y.dims == dy.dims && y.dims == dz.dims, "bf16 ReLU backward: shapes ", y.dims.str(), ", ",
                 dy.dims.str(), " and ", dz.dims.str(), " differ");
  relu_gradient_to_bfloat16(ctx, y.data, dy.data, dy.dims, dz.data, db);
}

}  // namespace strehl::nn
