#include "nn/channel_bias.h"

#include "kernels/launch.h"
#include "nn/cudnn_support.h"

namespace strehl::nn {

void add_channel_bias(const Context& ctx, Tensor y, const float* bias) {
  float* out = y.data;
  const int channels = y.dims.c;
  const int64_t plane = y.dims.plane();
  for_each(ctx, y.dims.count(), [=] STREHL_HD(int64_t i) { out[i] += bias[i / plane % channels]; });
}

void accumulate_channel_sums(const Context& ctx, ConstTensor dy, float* db) {
  const Dims d = dy.dims;
  if (ctx.on_gpu()) {
#ifdef STREHL_WITH_CUDNN
    TensorDescriptor dy_desc(d), db_desc(Dims{1, d.c, 1, 1});
    const float one = 1.f;
    STREHL_CUDNN_CHECK(
        cudnnConvolutionBackwardBias(cudnn(ctx), &one, dy_desc.get(), dy.data, &one, db_desc.get(), db));
#else
    ctx.cudnn_handle();  // throws: built without cuDNN
#endif
    return;
  }
  const int64_t plane = d.plane();
#pragma omp parallel for schedule(static) if (d.c > 1)
  for (int c = 0; c < d.c; ++c) {
    double sum = 0;
    for (int n = 0; n < d.n; ++n) {
      const float* p = dy.data + (int64_t(n) * d.c + c) * plane;
      for (int64_t i = 0; i < plane; ++i) sum += p[i];
    }
    db[c] += float(sum);
  }
}

}  // namespace strehl::nn
