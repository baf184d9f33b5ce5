// Warp-level sums for kernels that leave each lane with many partial sums (the weight-streaming
// products: nn/streamed_gemm.cu, nn/implicit_convolution.cu). Include only from *.cu files.
#pragma once
#if defined(__CUDACC__)

namespace strehl {

// Sums each of a lane's V values over the warp by halving exchanges (a reduce-scatter: 62 shuffles
// for V = 64 instead of 320), over lane bits 16, 8, ... With V >= 32 lane l ends with the sums of
// values l V / 32 .. (l + 1) V / 32 - 1 in v[0 ..); with fewer the last steps are plain butterflies,
// and the lanes that agree in their top log2(V) bits hold the same sum. Call as
// warp_reduce_scatter<V, 16>(v, lane) with V a power of two.
template <int Count, int Offset, int V>
__device__ inline void warp_reduce_scatter(float (&v)[V], int lane) {
  if constexpr (Offset > 0) {
    if constexpr (Count > 1) {
      constexpr int half = Count / 2;
      const bool upper = lane & Offset;
#pragma unroll
      for (int i = 0; i < half; ++i) {
        const float send = upper ? v[i] : v[i + half], keep = upper ? v[i + half] : v[i];
        v[i] = keep + __shfl_xor_sync(0xffffffffu, send, Offset);
      }
      warp_reduce_scatter<half, Offset / 2>(v, lane);
    } else {
      v[0] += __shfl_xor_sync(0xffffffffu, v[0], Offset);
      warp_reduce_scatter<1, Offset / 2>(v, lane);
    }
  }
}

// Where warp_reduce_scatter<V, 16> leaves the sums: lane `lane` holds `held` of them from index
// `first` on, or none when it is a replica (V < 32: lanes that agree in their top bits).
template <int V>
struct ScatteredSums {
  static constexpr int held = V >= 32 ? V / 32 : 1, replicas = V >= 32 ? 1 : 32 / V;
  __device__ static bool holds(int lane) { return lane % replicas == 0; }
  __device__ static int first(int lane) { return (lane / replicas) * held; }
};

}  // namespace strehl
#endif
