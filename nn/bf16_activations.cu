#include "nn/bf16_activations.h"

#include <algorithm>
#include <vector>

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

void nchw_to_nhwc_bfloat16(const Context& ctx, Dims d, const float* in, bfloat16_bits* out) {
  const int64_t plane = d.plane();
  const int c = d.c;
  for_each(ctx, d.count(), [=] STREHL_HD(int64_t i) {  // written in order, read with stride `plane`
    const int ch = int(i % c);
    const int64_t pixel = i / c, n = pixel / plane, p = pixel % plane;
    out[i] = to_bfloat16(in[(n * c + ch) * plane + p]);
  });
}

void bfloat16_to_float(const Context& ctx, int64_t n, const bfloat16_bits* in, float* out) {
  if (octet_aligned(n, in, out)) {
    for_each(ctx, n / 8, [=] STREHL_HD(int64_t j) {
      const Bf16x8 v = reinterpret_cast<const Bf16x8*>(in)[j];
      float* o = out + j * 8;
      for (int k = 0; k < 8; ++k) o[k] = from_bfloat16(v.v[k]);
    });
    return;
  }
  for_each(ctx, n, [=] STREHL_HD(int64_t i) { out[i] = from_bfloat16(in[i]); });
}

void kcrs_to_krsc_bfloat16(const Context& ctx, int k, int c, int r, int s, const float* in, bfloat16_bits* out) {
  const int rs = r * s;
  for_each(ctx, int64_t(k) * c * rs, [=] STREHL_HD(int64_t i) {  // i over KRSC
    const int ch = int(i % c), tap = int(i / c % rs), o = int(i / (int64_t(c) * rs));
    out[i] = to_bfloat16(in[(int64_t(o) * c + ch) * rs + tap]);
  });
}

void add_krsc_bfloat16_to_kcrs(const Context& ctx, int k, int c, int r, int s, const bfloat16_bits* in, float* out) {
  const int rs = r * s;
  for_each(ctx, int64_t(k) * c * rs, [=] STREHL_HD(int64_t i) {  // i over KCRS
    const int tap = int(i % rs), ch = int(i / rs % c), o = int(i / (int64_t(c) * rs));
    out[i] += from_bfloat16(in[(int64_t(o) * rs + tap) * c + ch]);
  });
}

void add_channel_bias_relu_bfloat16(const Context& ctx, Bf16Tensor y, const float* bias) {
  bfloat16_bits* out = y.data;
  const int channels = y.dims.c;
  const bool has_bias = bias != nullptr;
  const int64_t count = y.dims.count();
  auto biased = [=] STREHL_HD(bfloat16_bits v, int c) {
    const float t = from_bfloat16(v) + (has_bias ? bias[c] : 0.f);
    return to_bfloat16(t > 0.f ? t : 0.f);
  };
  if (channels % 8 == 0 && octet_aligned(count, out)) {  // 8 channels of a pixel per thread
    for_each(ctx, count / 8, [=] STREHL_HD(int64_t j) {
      Bf16x8* p = reinterpret_cast<Bf16x8*>(out) + j;
      Bf16x8 v = *p;
      const int c = int(j * 8 % channels);
      for (int k = 0; k < 8; ++k) v.v[k] = biased(v.v[k], c + k);
      *p = v;
    });
    return;
  }
  for_each(ctx, count, [=] STREHL_HD(int64_t i) { out[i] = biased(out[i], int(i % channels)); });
}

#if defined(__CUDACC__)
namespace {
constexpr int kSumThreads = 256;

// Block k masks rows [k rpb, (k + 1) rpb) (a row: one pixel's channels, 8 per thread): thread t takes
// octet t % octets of rows t / octets, t / octets + lanes, ...; then the lanes' sums are added per
// channel in lane order into partials[c chunks + k] (with db).
__global__ void relu_bfloat16_partials_kernel(const bfloat16_bits* dy, const bfloat16_bits* y, bfloat16_bits* dz,
                                              int64_t rows, int channels, int rpb, float* partials) {
  const int octets = channels / 8, lanes = kSumThreads / octets, k = blockIdx.x, chunks = gridDim.x;
  const int q = threadIdx.x % octets, lane = threadIdx.x / octets;
  float acc[8] = {0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f};
  if (lane < lanes) {
    const int64_t first = int64_t(k) * rpb, last = min(rows, first + rpb);
    for (int64_t r = first + lane; r < last; r += lanes) {
      const int64_t o = (r * channels) / 8 + q;
      const Bf16x8 g = reinterpret_cast<const Bf16x8*>(dy)[o], out = reinterpret_cast<const Bf16x8*>(y)[o];
      Bf16x8 v;
      for (int j = 0; j < 8; ++j) {
        v.v[j] = from_bfloat16(out.v[j]) > 0.f ? g.v[j] : bfloat16_bits(0);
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

void relu_gradient_bfloat16(const Context& ctx, ConstBf16Tensor y, ConstBf16Tensor dy, Bf16Tensor dz, float* db) {
  STREHL_REQUIRE(y.dims == dy.dims && y.dims == dz.dims, "bf16 ReLU backward: shapes ", y.dims.str(), ", ",
                 dy.dims.str(), " and ", dz.dims.str(), " differ");
  const Dims d = dy.dims;
  const int64_t count = d.count();
  if (count == 0) return;
  if (ctx.on_gpu()) {
#if defined(__CUDACC__)
    STREHL_REQUIRE(d.c % 8 == 0 && d.c <= kSumThreads * 8 && octet_aligned(count, y.data, dy.data, dz.data),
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
    relu_bfloat16_partials_kernel<<<int(chunks), kSumThreads, shared, static_cast<cudaStream_t>(ctx.stream())>>>(
        dy.data, y.data, dz.data, rows, d.c, rpb, partials);
    STREHL_LAUNCH_CHECK();
    if (db) accumulate_partial_sums(ctx, partials, d.c, int(chunks), db);
#else
    fail("internal: a GPU launch from a translation unit compiled without CUDA");
#endif
    return;
  }
  const bfloat16_bits *yp = y.data, *gp = dy.data;
  bfloat16_bits* zp = dz.data;
  for_each(ctx, count, [=] STREHL_HD(int64_t i) { zp[i] = from_bfloat16(yp[i]) > 0.f ? gp[i] : bfloat16_bits(0); });
  if (!db) return;
  const int64_t rows = count / d.c;
  std::vector<double> sums(d.c, 0.0);
  for (int64_t r = 0; r < rows; ++r)
    for (int c = 0; c < d.c; ++c) sums[c] += from_bfloat16(zp[r * d.c + c]);
  for (int c = 0; c < d.c; ++c) db[c] += float(sums[c]);
}

}  // namespace strehl::nn
