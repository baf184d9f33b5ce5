#include "nn/tiled_down_conv.h"

#include "kernels/launch.h"
#include "nn/channel_group_sum.h"

#if defined(__CUDACC__)
#include <cuda_pipeline.h>
#endif

namespace strehl::nn {

namespace {
using G = TiledDownConvGeometry;
constexpr int kTile = G::kTile, kTilePixels = kTile * kTile;
constexpr int kPatchRows = 2 * kTile + 2;  // the tile's input rows: 2 x 4 + 4 - 2
// A staged row holds the input columns from a multiple of 4, ix0 = 2 x 4 x tile_x - 4, to ix0 + 15 (four 16-byte copies);
// the sums read ix0 + 3 .. ix0 + 12. Rows 20 floats apart, so that a warp's 16 pixels (rows 2 oy, columns 2 ox) meet no
// bank twice.
constexpr int kPatchQuads = 4, kPatchStride = 20, kPatchColumn0 = 3;
constexpr int kPatchPlane = kPatchRows * kPatchStride;
constexpr int kThreads = 32 * G::kChannelGroups;

// The CPU twin, output i = (k, y, x): each group's sum, then the groups in order, as the GPU.
struct DownOutput {
  G g;
  const float* x;
  const float* w;
  ChannelTransform input;
  float* y;
  STREHL_HD void operator()(int64_t i) const {
    const int ow = g.out_w(), oh = g.out_h();
    const int px = int(i % ow), py = int(i / ow % oh), k = int(i / (int64_t(ow) * oh));
    const int C = g.channels;
    y[i] = sum_over_channel_groups(C, G::kChannelGroups, [&](int c, float sum) {
      for (int ky = 0; ky < 4; ++ky)
        for (int kx = 0; kx < 4; ++kx) {
          const int iy = 2 * py - 1 + ky, ix = 2 * px - 1 + kx;
          const float v = iy >= 0 && iy < g.h && ix >= 0 && ix < g.w ? input(c, x[(int64_t(c) * g.h + iy) * g.w + ix]) : 0.f;
          sum = fmaf(w[((int64_t(k) * C + c) * 4 + ky) * 4 + kx], v, sum);
        }
      return sum;
    });
  }
};

// The patch of every channel, then the weights [c][ky][kx][k]; the partial sums [group][k][pixel] reuse the start.
size_t shared_floats(int channels) {
  const size_t staged = size_t(channels) * kPatchPlane + size_t(channels) * 16 * G::kOutputGroup;
  const size_t partials = size_t(G::kChannelGroups) * G::kOutputGroup * kTilePixels;
  return staged > partials ? staged : partials;
}

#if defined(__CUDACC__)
// Block (tile, group of 8 output channels). The tile's patch (raw, zero outside the image: a quad is inside or outside
// whole, the width being a multiple of 4) and the group's laid-out weights arrive by 16-byte asynchronous copies, all in
// flight at once; each thread then transforms the quads it copied that lie inside the image (the transforms' channel
// constants taken once a block), and the block syncs. Warp `group` sums input channels [group * per_group, ...); lane
// (half, pixel): output channels half * 4 .. + 3 of one pixel.
__global__ void __launch_bounds__(kThreads)
    tiled_down_conv_kernel(G g, int tiles_x, const float* __restrict__ x, const float* __restrict__ laid,
                           const ChannelTransform input, bool transformed, float* __restrict__ y) {
  extern __shared__ float4 shared4[];
  using Transform = ChannelTransform::OfChannel;  // (raw storage: shared memory takes no constructor)
  __shared__ alignas(Transform) unsigned char transform_bytes[sizeof(Transform) * G::kMaxChannels];
  Transform* transforms = reinterpret_cast<Transform*>(transform_bytes);
  dependent_kernel_prologue();
  const int C = g.channels, t = threadIdx.x, quads = C * kPatchRows * kPatchQuads;
  float* patch = reinterpret_cast<float*>(shared4);
  float* weights = patch + C * kPatchPlane;  // C x 800 bytes: 16-byte aligned
  const int tile_y = int(blockIdx.x) / tiles_x, tile_x = int(blockIdx.x) % tiles_x, k0 = int(blockIdx.y) * G::kOutputGroup;
  const int iy0 = 2 * kTile * tile_y - 1, ix0 = 2 * kTile * tile_x - 4;  // the patch's first row and column
  auto quad_at = [&](int i, int& c, int& iy, int& ix) {  // quad i: channel, row and first column in the image
    c = i / (kPatchRows * kPatchQuads), iy = iy0 + i / kPatchQuads % kPatchRows, ix = ix0 + 4 * (i % kPatchQuads);
    return iy >= 0 && iy < g.h && ix >= 0 && ix < g.w;
  };
  for (int i = t; i < quads; i += kThreads) {
    int c, iy, ix;
    const bool inside = quad_at(i, c, iy, ix);
    __pipeline_memcpy_async(patch + (i / kPatchQuads) * kPatchStride + 4 * (i % kPatchQuads),
                            inside ? x + (int64_t(c) * g.h + iy) * g.w + ix : x, 16, inside ? 0 : 16);
  }
  const float4* wk = reinterpret_cast<const float4*>(laid + int64_t(k0) * C * 16);  // the group's, contiguous
  float4* w4 = reinterpret_cast<float4*>(weights);
  for (int i = t; i < C * 16 * G::kOutputGroup / 4; i += kThreads) __pipeline_memcpy_async(w4 + i, wk + i, 16);
  __pipeline_commit();
  if (transformed)
    for (int c = t; c < C; c += kThreads) transforms[c] = input.channel(c);
  __pipeline_wait_prior(0);
  __syncthreads();
  if (transformed) {
    for (int i = t; i < quads; i += kThreads) {  // the quads this thread copied
      int c, iy, ix;
      if (!quad_at(i, c, iy, ix)) continue;
      float4* q = reinterpret_cast<float4*>(patch + (i / kPatchQuads) * kPatchStride + 4 * (i % kPatchQuads));
      const Transform tf = transforms[c];
      float4 v = *q;
      v.x = tf(v.x), v.y = tf(v.y), v.z = tf(v.z), v.w = tf(v.w);
      *q = v;
    }
    __syncthreads();
  }
  const int group = t / 32, lane = t % 32, half = lane / kTilePixels, pixel = lane % kTilePixels;
  const int oy = pixel / kTile, ox = pixel % kTile;
  const int per_group = channels_per_group(C, G::kChannelGroups);
  const int c_begin = group * per_group < C ? group * per_group : C;
  const int c_end = c_begin + per_group < C ? c_begin + per_group : C;
  float sum[4] = {0.f, 0.f, 0.f, 0.f};
  for (int c = c_begin; c < c_end; ++c) {
#pragma unroll
    for (int ky = 0; ky < 4; ++ky) {
      const float* p = patch + c * kPatchPlane + (2 * oy + ky) * kPatchStride + kPatchColumn0 + 2 * ox;
#pragma unroll
      for (int kx = 0; kx < 4; ++kx) {
        const float v = p[kx];
        const float4 wv = *reinterpret_cast<const float4*>(weights + ((c * 4 + ky) * 4 + kx) * G::kOutputGroup + half * 4);
        sum[0] = fmaf(wv.x, v, sum[0]);
        sum[1] = fmaf(wv.y, v, sum[1]);
        sum[2] = fmaf(wv.z, v, sum[2]);
        sum[3] = fmaf(wv.w, v, sum[3]);
      }
    }
  }
  __syncthreads();  // every warp is done with the staging: the partial sums go there
  float* partials = patch;
#pragma unroll
  for (int j = 0; j < 4; ++j) partials[(group * G::kOutputGroup + half * 4 + j) * kTilePixels + pixel] = sum[j];
  __syncthreads();
  const int oh = g.out_h(), ow = g.out_w();
  for (int i = t; i < G::kOutputGroup * kTilePixels; i += kThreads) {
    const int k = i / kTilePixels, p = i % kTilePixels, py = tile_y * kTile + p / kTile, px = tile_x * kTile + p % kTile;
    float total = partials[i];
#pragma unroll
    for (int gr = 1; gr < G::kChannelGroups; ++gr) total += partials[gr * G::kOutputGroup * kTilePixels + i];
    if (py < oh && px < ow) y[(int64_t(k0 + k) * oh + py) * ow + px] = total;
  }
}

// The largest shape's shared memory (kMaxChannels inputs: 164 KB), allowed once (beyond 48 KB it takes the opt-in).
void allow_largest_shape() {
  static const bool allowed = [] {
    STREHL_CUDA_CHECK(cudaFuncSetAttribute(tiled_down_conv_kernel, cudaFuncAttributeMaxDynamicSharedMemorySize,
                                           int(sizeof(float) * shared_floats(G::kMaxChannels))));
    return true;
  }();
  (void)allowed;
}
#endif
}  // namespace

bool TiledDownConvGeometry::fits() const {
  return channels >= 1 && channels <= kMaxChannels && h >= 2 && w >= 4 && h % 2 == 0 && w % 4 == 0 &&
         out_channels >= kOutputGroup && out_channels % kOutputGroup == 0;
}

void lay_out_down_weights(const Context& ctx, int out_channels, int in_channels, const float* w, float* laid) {
  const int C16 = in_channels * 16, group = G::kOutputGroup;
  for_each(ctx, int64_t(out_channels) * C16, [=] STREHL_HD(int64_t i) {  // i: the laid index
    const int64_t g = i / (int64_t(C16) * group), r = i % (int64_t(C16) * group);
    laid[i] = w[(g * group + r % group) * C16 + r / group];
  });
}

void tiled_down_conv_forward(const Context& ctx, const TiledDownConvGeometry& g, const float* x, const float* w,
                             const float* laid, const ChannelTransform& input, float* y) {
  STREHL_REQUIRE(g.fits(), "tiled down convolution: input ", g.channels, " x ", g.h, " x ", g.w, " -> ", g.out_channels,
                 " channels; it takes 1 to ", G::kMaxChannels, " input channels, a width a multiple of 4, an even height",
                 " and a multiple of ", G::kOutputGroup, " outputs");
  if (ctx.on_gpu()) {
#if defined(__CUDACC__)
    STREHL_REQUIRE(reinterpret_cast<uintptr_t>(x) % 16 == 0 && reinterpret_cast<uintptr_t>(laid) % 16 == 0,
                   "tiled down convolution: its input and laid-out weights must be 16-byte aligned");
    const int tiles_x = (g.out_w() + kTile - 1) / kTile, tiles = tiles_x * ((g.out_h() + kTile - 1) / kTile);
    allow_largest_shape();
    launch_dependent(tiled_down_conv_kernel, dim3(unsigned(tiles), unsigned(g.out_channels / G::kOutputGroup)),
                     dim3(kThreads), sizeof(float) * shared_floats(g.channels), static_cast<cudaStream_t>(ctx.stream()),
                     g, tiles_x, x, laid, input, !input.is_identity(), y);
#else
    fail("internal: a GPU launch from a translation unit compiled without CUDA");
#endif
    return;
  }
  for_each(ctx, int64_t(g.out_channels) * g.out_h() * g.out_w(), DownOutput{g, x, w, input, y});
}

}  // namespace strehl::nn
