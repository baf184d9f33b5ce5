// Channels-last (NHWC) support for the layers that opt into it (Conv2dConfig::channels_last):
// layout copies of activations, and the weight permutation between PyTorch's KCRS (the slab's, the
// checkpoints') and the KRSC that cuDNN's NHWC tensor-core kernels take.
#pragma once
#include "nn/tensor.h"

namespace strehl::nn {

// d: the logical (n, c, h, w) shape of both.
void nchw_to_nhwc(const Context& ctx, Dims d, const float* in, float* out);
void nhwc_to_nchw(const Context& ctx, Dims d, const float* in, float* out);
// w: k x c x r x s (KCRS) -> k x r x s x c (KRSC)
void kcrs_to_krsc(const Context& ctx, int k, int c, int r, int s, const float* in, float* out);
// out (KCRS) += in (KRSC) permuted
void add_krsc_to_kcrs(const Context& ctx, int k, int c, int r, int s, const float* in, float* out);
// t = 1 everywhere (the ones vector of a channels-last bias gradient)
void fill_ones(const Context& ctx, Tensor t);

}  // namespace strehl::nn
