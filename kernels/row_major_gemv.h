// y_e = alpha A x_e for a few columns e (A: m x k row-major; x_e = x + e * ldx, y_e = y + e * ldy): the loop's
// matrix-vector products at one or a few environments (the U-Net's and the SAC action's maps to commands, the modal
// filter: 1258 x 1256 and 1258 x 1258 in the paper system), which cuBLAS's gemv ran in about 6 us each on an H200,
// three times the time to read the matrix. A warp sums a row: its lanes read the row's floats strided by the warp, in
// float4s (float2s, floats) as k and the alignment allow, many loads in flight, and the warp adds the lanes' sums by a
// butterfly (deterministic). The kernel is a programmatic dependent launch whose warps ask L2 for their rows before
// they wait for the kernel ahead. Returns false (and does nothing) on the CPU, for more than kRowMajorGemvMaxColumns columns or
// with STREHL_ROW_MAJOR_GEMV=0; the caller then runs gemm(), whose sums come in another order.
#pragma once

#include "engine/core/context.h"

namespace strehl {

inline constexpr int kRowMajorGemvMaxColumns = 4;

bool row_major_gemv(const Context& ctx, int m, int n, int k, float alpha, const float* a, const float* x, int ldx,
                    float* y, int ldy);

}  // namespace strehl
