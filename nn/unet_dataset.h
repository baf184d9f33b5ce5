// A `strehl dataset` folder loaded for training (SPEC.md section 4): every shard read into device
// memory, the inputs divided by the training maximum, the labels by (max - min) / 0.9 of the training
// labels and masked, as the network sees them. Samples [0, train) train, [train, samples) evaluate.
#pragma once
#include <string>

#include "engine/core/buffer.h"

namespace strehl::nn {

struct UNetDataset {
  Buffer<float> inputs;  // samples x 4 x px x px
  Buffer<float> labels;  // samples x 1 x px x px
  Buffer<float> mask;    // px x px: 1 on valid actuators
  int64_t train = 0, eval = 0;
  int channels = 4, px = 64;
  double input_max = 1, label_scale = 1;  // network input = stored / input_max; target = label / label_scale
  double input_scale = 1;                 // stored input = photons x input_scale (from strehl dataset)
  int64_t samples() const { return train + eval; }
};

// Reads DIR/info.json and the shards; throws naming the file and the problem (missing, wrong shape,
// counts that disagree with info.json).
UNetDataset load_unet_dataset(const Context& ctx, const std::string& dir);

// dst[k] = src[indices[first + k]] for k < count, rows of row_size floats (a training batch).
void gather_rows(const Context& ctx, const float* src, int64_t row_size, const int* indices, int64_t first, int count,
                 float* dst);

}  // namespace strehl::nn
