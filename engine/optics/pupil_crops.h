// The WFS camera as the U-Net sees it (SPEC.md section 4): the four pupil images cropped with a
// margin (56 + 2 x 4 = 64 px for the paper system) as four channels, negatives clipped to 0, times a
// scale, centred in an out_px x out_px frame (zero padding when the crop is smaller).
#pragma once
#include <array>

#include "engine/optics/pyramid_wfs.h"

namespace strehl {

struct PupilCropGeometry {
  int camera_px = 0, crop_px = 0, out_px = 0, pad_px = 0;  // pad: offset of the crop in the output
  std::array<int, 4> x0{}, y0{};                            // camera pixel of each crop's top-left
};

// Throws when the crops leave the camera or do not fit out_px.
PupilCropGeometry pupil_crop_geometry(const PyramidWfs& wfs, int margin_px, int out_px);

// out (envs x 4 x out_px x out_px) = max(camera, 0) * scale in the crops, 0 in the padding.
void extract_pupil_crops(const Context& ctx, const PupilCropGeometry& g, const float* camera, int envs, float scale,
                         float* out);

}  // namespace strehl
