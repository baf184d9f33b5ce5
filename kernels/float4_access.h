// Four consecutive floats moved as one 16-byte load or store, for the memory-bound passes over wide
// activations (bias + ReLU, ReLU backward, gradient sums at batch 256). One float per thread leaves
// too few bytes in flight per SM to reach HBM speed (ncu: 1.7-2.1 TB/s of an H100's 3.35); four
// per thread do. Callers check `quad_aligned` and fall back to one element per thread.
#pragma once
#include <cstdint>

#include "kernels/launch.h"

namespace strehl {

struct Float4 {
  float v[4];
};

STREHL_HD inline Float4 load4(const float* p) {
#if defined(__CUDA_ARCH__)
  const float4 t = *reinterpret_cast<const float4*>(p);
  return {{t.x, t.y, t.z, t.w}};
#else
  return {{p[0], p[1], p[2], p[3]}};
#endif
}

STREHL_HD inline void store4(float* p, const Float4& x) {
#if defined(__CUDA_ARCH__)
  *reinterpret_cast<float4*>(p) = make_float4(x.v[0], x.v[1], x.v[2], x.v[3]);
#else
  for (int k = 0; k < 4; ++k) p[k] = x.v[k];
#endif
}

// count a multiple of 4 and every pointer on a 16-byte boundary (nullptr counts as aligned).
template <class... P>
bool quad_aligned(int64_t count, const P*... pointers) {
  return count % 4 == 0 && ((reinterpret_cast<uintptr_t>(pointers) % 16 == 0) && ...);
}

}  // namespace strehl
