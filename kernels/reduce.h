// Per-environment reductions over contiguous segments: out[s] = sum / max of in[s*length .. +length).
// GPU: CUB segmented reductions (float accumulation, tree order; one segment: CUB's device-wide sum,
// deterministic as well; a long segment's maximum in chunks, then over the chunks); CPU: double
// accumulation, in order.
// CPU and GPU sums therefore agree to ~1e-6 relative, not bitwise; maxima agree exactly.
#pragma once
#include <cstdint>

#include "engine/core/context.h"

namespace strehl {

void segmented_sum(const Context& ctx, const float* in, int segments, int64_t length, float* out);
void segmented_max(const Context& ctx, const float* in, int segments, int64_t length, float* out);

}  // namespace strehl
