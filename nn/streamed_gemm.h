// A weight-streaming matrix product for batch-1 layers: y[o * n + p] = sum_k w[o * k + kk] x[kk * n + p]
// (w: m x k row-major, x: k x n, y: m x n, both with n fastest) for n <= 16 columns. This is the GEMM
// of a deep U-Net layer at batch 1 (m output rows of 8192 weights each against 1-16 pixels), where
// cuBLAS's split-K kernels read the weights at a tenth of HBM speed (results/critical_path_h100.md).
// K is split over enough blocks to fill the card; each warp reads four rows of w once, coalesced,
// against x staged in shared memory; the partial sums are reduced in chunk order (deterministic): by a
// second kernel, or with STREHL_STREAMED_ONE_KERNEL=1 by the last block of each row block to finish.
// The split fills one wave of the blocks an SM holds (STREHL_STREAMED_ONE_WAVE); the kernel is a dependent launch whose
// blocks ask L2 for their weights before they wait for the kernel ahead (STREHL_STREAMED_PREFETCH), and stage x with
// several loads in flight a thread (STREHL_STREAMED_STAGE_AHEAD).
// GPU only: returns false (and does nothing) on the CPU, for n > 16, or for unaligned rows, where
// the caller runs gemm() / gemm_bf16() instead, which compute the same sums.
#pragma once
#include <cstddef>
#include <cstdint>

#include "engine/core/context.h"
#include "kernels/arrival_counts.h"
#include "kernels/bfloat16.h"
#include "nn/gathered_operand.h"

namespace strehl::nn {

inline constexpr int kStreamedMaxColumns = 16;  // the most columns the streamed product takes

// The caller's arrival counts (kernels/arrival_counts.h), one per block of rows: with
// STREHL_STREAMED_ONE_KERNEL=1 the last block of a row block to finish sums the chunks' partials into y,
// so the split needs no second kernel.
using StreamedGemmCounts = ArrivalCounts;

// Bytes of device workspace the product of this shape needs (the split partial sums; 0 on the CPU or
// when K is not split). Pass at least that much, 16-byte aligned, as `workspace`.
std::size_t streamed_gemm_workspace_bytes(const Context& ctx, int m, int n, int k);

bool streamed_gemm(const Context& ctx, int m, int n, int k, const float* w, const float* x, float* y, void* workspace,
                   StreamedGemmCounts& counts);
// w and x in bfloat16, sums in fp32 (the bf16 U-Net).
bool streamed_gemm(const Context& ctx, int m, int n, int k, const bfloat16_bits* w, const bfloat16_bits* x, float* y,
                   void* workspace, StreamedGemmCounts& counts);
// streamed_gemm() that leaves a split product's chunk sums in `workspace` for its reader to add as it reads them
// (gathered_operand.h's SplitSums: Col2imImage), without the kernel that adds them into y. `sums` says where the
// values are: y itself where the product is not split. The workspace must then live until the reader has run.
bool streamed_gemm_unsummed(const Context& ctx, int m, int n, int k, const float* w, const float* x, float* y,
                            void* workspace, SplitSums& sums);
bool streamed_gemm_unsummed(const Context& ctx, int m, int n, int k, const bfloat16_bits* w, const bfloat16_bits* x,
                            float* y, void* workspace, SplitSums& sums);
// The same product with x gathered as the kernel reads it (gathered_operand.h: Im2colOperand,
// ConcatOperand; n = x.columns(), k = x.rows()), w in float or bfloat16: no kernel writes x first. The same
// sums as over the stored operand, bit for bit (bf16 products round each value of x to bfloat16 as the stored
// operand does). False, as above, where the kernel does not take the shape: the caller stores x and goes on.
template <class W, class Operand>
bool streamed_gemm_gathered(const Context& ctx, int m, const W* w, const Operand& x, float* y, void* workspace,
                            StreamedGemmCounts& counts);

// y (m x n) = w (m x k) x (k x n), the layouts above: by the streaming kernel when `streamed` (the
// caller's counts) is given and the kernel takes the shape, else by gemm() / gemm_bf16() (the CPU, wide
// products; gemm_tf32() with tf32). The convolutions' forward.
void weight_product(const Context& ctx, StreamedGemmCounts* streamed, int m, int n, int k, const float* w,
                    const float* x, float* y, void* workspace, bool tf32 = false);
void weight_product(const Context& ctx, StreamedGemmCounts* streamed, int m, int n, int k, const bfloat16_bits* w,
                    const bfloat16_bits* x, float* y, void* workspace);

// out (cols x rows, row-major) = in (rows x cols, row-major) transposed: a transposed convolution's
// weight (in x out k k) laid out as the streamed product's rows (out k k x in).
void transpose_matrix(const Context& ctx, int64_t rows, int64_t cols, const float* in, float* out);

}  // namespace strehl::nn
