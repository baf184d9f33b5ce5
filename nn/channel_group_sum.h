// The tiled kernels' order of a sum over input channels (tiled_conv3x3.h, tiled_down_conv.h), which their CPU twins
// follow: `groups` groups of ceil(C / groups) consecutive channels (a warp's share each on the GPU), each group's sum
// from 0 over its channels by add(c, sum), then the groups' sums in order. CUDA translation units (and their CPU builds).
#pragma once

#include "kernels/launch.h"

namespace strehl::nn {

STREHL_HD inline int channels_per_group(int channels, int groups) { return (channels + groups - 1) / groups; }

// ((s_0 + s_1) + ... + s_{groups-1}), s_g = add(c_last, ... add(c_first, 0.f)) over group g's channels.
template <class AddChannel>
STREHL_HD float sum_over_channel_groups(int channels, int groups, const AddChannel& add) {
  const int per_group = channels_per_group(channels, groups);
  float total = 0.f;
  for (int group = 0; group < groups; ++group) {
    float sum = 0.f;
    for (int c = group * per_group; c < channels && c < (group + 1) * per_group; ++c) sum = add(c, sum);
    total = group == 0 ? sum : total + sum;
  }
  return total;
}

}  // namespace strehl::nn
