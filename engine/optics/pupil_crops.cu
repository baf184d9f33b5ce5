#include "engine/optics/pupil_crops.h"

#include "engine/core/error.h"
#include "kernels/launch.h"

namespace strehl {

PupilCropGeometry pupil_crop_geometry(const PyramidWfs& wfs, int margin_px, int out_px) {
  PupilCropGeometry g;
  g.camera_px = wfs.camera_px();
  const int S = wfs.subapertures();
  g.crop_px = S + 2 * margin_px;
  g.out_px = out_px;
  STREHL_REQUIRE(margin_px >= 0 && g.crop_px <= out_px, "pupil crops of ", g.crop_px, " px (", S, " + 2 x ", margin_px,
                 " margin) do not fit the ", out_px, " px network input");
  g.pad_px = (out_px - g.crop_px) / 2;
  for (int q = 0; q < 4; ++q) {
    auto [ox, oy] = wfs.pupil_image_origin(q);
    g.x0[q] = ox - margin_px;
    g.y0[q] = oy - margin_px;
    STREHL_REQUIRE(g.x0[q] >= 0 && g.y0[q] >= 0 && g.x0[q] + g.crop_px <= g.camera_px && g.y0[q] + g.crop_px <= g.camera_px,
                   "pupil image ", q, " with a ", margin_px, " px margin leaves the ", g.camera_px, " px camera");
  }
  return g;
}

void extract_pupil_crops(const Context& ctx, const PupilCropGeometry& g, const float* camera, int envs, float scale,
                         float* out) {
  const int O = g.out_px, K = g.crop_px, pad = g.pad_px, C = g.camera_px;
  const int64_t plane = int64_t(O) * O, per_env = 4 * plane, camera_plane = int64_t(C) * C;
  const std::array<int, 4> x0 = g.x0, y0 = g.y0;
  const int ax = x0[0], bx = x0[1], cx = x0[2], dx = x0[3], ay = y0[0], by = y0[1], cy = y0[2], dy = y0[3];
  for_each(ctx, per_env * envs, [=] STREHL_HD(int64_t i) {
    const int64_t e = i / per_env, rest = i - e * per_env;
    const int q = int(rest / plane), p = int(rest % plane), y = p / O - pad, x = p % O - pad;
    float v = 0.f;
    if (x >= 0 && x < K && y >= 0 && y < K) {
      const int ox = q == 0 ? ax : q == 1 ? bx : q == 2 ? cx : dx;
      const int oy = q == 0 ? ay : q == 1 ? by : q == 2 ? cy : dy;
      const float c = camera[e * camera_plane + int64_t(oy + y) * C + (ox + x)];
      v = c > 0.f ? c * scale : 0.f;
    }
    out[i] = v;
  });
}

}  // namespace strehl
