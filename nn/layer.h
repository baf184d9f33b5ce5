// What every layer shares: backward either produces the input gradient or, for a network's first
// layer, skips it. Parameter gradients accumulate into the slab (zero_grad() once per step), so that
// a layer used twice, or a loss with two terms, needs no special case; a backward pass that only
// wants the input gradient (the SAC actor step through the critics) skips them.
#pragma once

namespace strehl::nn {

enum class InputGrad { compute, skip };
enum class ParamGrad { accumulate, skip };

}  // namespace strehl::nn
