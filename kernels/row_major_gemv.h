// y_e = alpha A x_e for a few columns e (A: m x k row-major; x_e = x + e * ldx, y_e = y + e * ldy): the loop's
// matrix-vector products at one or a few environments (the U-Net's and the SAC action's maps to commands, the modal
// filter: 1258 x 1256 and 1258 x 1258 in the paper system), which cuBLAS's gemv ran in about 6 us each on an H200,
// three times the time to read the matrix. A warp sums a row: its lanes read the row's floats strided by the warp, in
// float4s (float2s, floats) as k and the alignment allow, many loads in flight, and the warp adds the lanes' sums by a
// butterfly (deterministic). The kernel is a programmatic dependent launch whose warps ask L2 for their rows before
// they wait for the kernel ahead. Returns false (and does nothing) on the CPU, for more than kRowMajorGemvMaxColumns columns or
// with STREHL_ROW_MAJOR_GEMV=0; the caller then runs gemm(), whose sums come in another order.
// Rows of kLongRowGemvLength values or more (the command matrix, 1258 x 10.3k) go to a kernel whose block sums four
// rows with all its threads, each thread's loads of every row and of x in flight together (STREHL_LONG_ROW_GEMV).
#pragma once

#include "engine/core/context.h"
#include "kernels/bfloat16.h"

namespace strehl {

inline constexpr int kRowMajorGemvMaxColumns = 4;
inline constexpr int kLongRowGemvLength = 4096;

// max_blocks > 0: rows of kLongRowGemvLength values or more by the long-row kernel whatever STREHL_LONG_ROW_GEMV says, on
// at most max_blocks blocks that take the row groups in turn (a narrow product, which streams the matrix beside other
// work on a few SMs: STREHL_LINEAR_BLOCKS). A row's sum is the same whatever the blocks.
bool row_major_gemv(const Context& ctx, int m, int n, int k, float alpha, const float* a, const float* x, int ldx,
                    float* y, int ldy, int max_blocks = 0);
// A in bfloat16 (widened to float; x, y and the sums float) by the long-row kernel, any k and any number of columns (in
// groups of kRowMajorGemvMaxColumns, each column summed alone, so its bits do not depend on n): the bf16 command matrix
// (control.linear_math: bf16). False on the CPU, where the caller multiplies by A's values as floats.
bool row_major_gemv(const Context& ctx, int m, int n, int k, float alpha, const bfloat16_bits* a, const float* x,
                    int ldx, float* y, int ldy, int max_blocks = 0);

}  // namespace strehl
