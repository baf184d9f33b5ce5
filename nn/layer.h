// What every layer shares: backward either produces the input gradient or, for a network's first
// layer, skips it. Parameter gradients always accumulate into the slab (zero_grad() once per step),
// so that a layer used twice, or a loss with two terms, needs no special case.
#pragma once

namespace strehl::nn {

enum class InputGrad { compute, skip };

}  // namespace strehl::nn
