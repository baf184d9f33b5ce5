#include "nn/crop_pad.h"

#include "kernels/launch.h"

namespace strehl::nn {
namespace {

// small[n, c, y, x] = large[n, c, y + top, x + left]
void crop(const Context& ctx, Dims large, Dims small, int top, int left, const float* in, float* out) {
  for_each(ctx, small.count(), [=] STREHL_HD(int64_t i) {
    int64_t x = i % small.w, y = i / small.w % small.h, nc = i / (int64_t(small.w) * small.h);
    out[i] = in[(nc * large.h + y + top) * large.w + x + left];
  });
}

// large = zeros with small placed at (top, left)
void pad(const Context& ctx, Dims small, Dims large, int top, int left, const float* in, float* out) {
  for_each(ctx, large.count(), [=] STREHL_HD(int64_t i) {
    int64_t x = i % large.w - left, y = i / large.w % large.h - top, nc = i / (int64_t(large.w) * large.h);
    bool inside = x >= 0 && x < small.w && y >= 0 && y < small.h;
    out[i] = inside ? in[(nc * small.h + y) * small.w + x] : 0.f;
  });
}

void check_window(const char* what, Dims large, Window w) {
  STREHL_REQUIRE(w.top >= 0 && w.left >= 0 && w.height > 0 && w.width > 0 && w.top + w.height <= large.h &&
                     w.left + w.width <= large.w,
                 what, ": window ", w.height, " x ", w.width, " at (", w.top, ", ", w.left, ") does not fit in ",
                 large.str());
}

Dims with_plane(Dims d, int h, int w) { return {d.n, d.c, h, w}; }

}  // namespace

ConstTensor Crop2d::forward(const Context& ctx, ConstTensor x) {
  check_window("crop", x.dims, window_);
  Tensor y = output_.resize(ctx, with_plane(x.dims, window_.height, window_.width));
  crop(ctx, x.dims, y.dims, window_.top, window_.left, x.data, y.data);
  return y;
}

ConstTensor Crop2d::backward(const Context& ctx, ConstTensor x, ConstTensor dy) {
  check_window("crop", x.dims, window_);
  STREHL_REQUIRE(dy.dims == with_plane(x.dims, window_.height, window_.width), "crop: output gradient ",
                 dy.dims.str(), " does not match the window of ", x.dims.str());
  Tensor dx = input_grad_.resize(ctx, x.dims);
  pad(ctx, dy.dims, x.dims, window_.top, window_.left, dy.data, dx.data);
  return dx;
}

ConstTensor ZeroPad2d::forward(const Context& ctx, ConstTensor x) {
  Dims large = with_plane(x.dims, placement_.height, placement_.width);
  check_window("pad", large, {placement_.top, placement_.left, x.dims.h, x.dims.w});
  Tensor y = output_.resize(ctx, large);
  pad(ctx, x.dims, large, placement_.top, placement_.left, x.data, y.data);
  return y;
}

ConstTensor ZeroPad2d::backward(const Context& ctx, ConstTensor x, ConstTensor dy) {
  Dims large = with_plane(x.dims, placement_.height, placement_.width);
  STREHL_REQUIRE(dy.dims == large, "pad: output gradient ", dy.dims.str(), " does not match the padded ",
                 large.str());
  Tensor dx = input_grad_.resize(ctx, x.dims);
  crop(ctx, large, x.dims, placement_.top, placement_.left, dy.data, dx.data);
  return dx;
}

}  // namespace strehl::nn
