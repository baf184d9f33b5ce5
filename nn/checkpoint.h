// Model checkpoints: every tensor of a parameter slab (trained values and running statistics, not
// gradients or Adam moments) as one safetensors file under its PyTorch state_dict key, so that
// `model.load_state_dict(safetensors.torch.load_file(path))` works on the PyTorch twin.
#pragma once
#include <string>

#include "nn/parameter_slab.h"

namespace strehl::nn {

void save_checkpoint(ParameterSlab& slab, const std::string& path);
// Refuses, naming the tensor, a checkpoint with a missing or unknown tensor or a shape that differs
// from the model's. BatchNorm's num_batches_tracked (PyTorch bookkeeping) is ignored.
void load_checkpoint(ParameterSlab& slab, const std::string& path);

}  // namespace strehl::nn
