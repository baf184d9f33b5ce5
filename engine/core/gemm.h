// Dense matrix products C = alpha op(A) op(B) + beta C in column-major storage (BLAS convention):
// cuBLAS on the GPU (strict fp32; with STREHL_TUNED_GEMM=1 by measured cuBLASLt algorithms,
// engine/core/tuned_gemm.h), Eigen on the CPU.
#pragma once
#include <Eigen/Dense>
#include <cstdint>
#include <vector>

#include "engine/core/context.h"

namespace strehl {

enum class Transpose { no, yes };

void gemm(const Context& ctx, Transpose trans_a, Transpose trans_b, int m, int n, int k, float alpha, const float* a,
          int lda, const float* b, int ldb, float beta, float* c, int ldc);

// The same product on TF32 tensor cores (10-bit mantissa products, fp32 sums): cuBLAS GemmEx with
// CUBLAS_COMPUTE_32F_FAST_TF32 on the GPU; on the CPU exactly gemm().
void gemm_tf32(const Context& ctx, Transpose trans_a, Transpose trans_b, int m, int n, int k, float alpha,
               const float* a, int lda, const float* b, int ldb, float beta, float* c, int ldc);

// gemm_tf32 when tf32, else gemm: the products of a layer whose math is a switch (Conv2dConfig::tf32).
inline void gemm_in_math(const Context& ctx, bool tf32, Transpose trans_a, Transpose trans_b, int m, int n, int k,
                         float alpha, const float* a, int lda, const float* b, int ldb, float beta, float* c, int ldc) {
  (tf32 ? gemm_tf32 : gemm)(ctx, trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
}

// The same with A and B in bfloat16 (kernels/bfloat16.h) and C in fp32, products accumulated in fp32:
// cuBLAS GemmEx on the GPU; on the CPU A and B widened to float and then Eigen (a product of two
// bfloat16 values is exact in fp32, so both compute the same sums, in different orders).
void gemm_bf16(const Context& ctx, Transpose trans_a, Transpose trans_b, int m, int n, int k, float alpha,
               const uint16_t* a, int lda, const uint16_t* b, int ldb, float beta, float* c, int ldc);

// Batched real products C_b = alpha op(A_b) op(B_b) + beta C_b, column-major, matrix b at base +
// b * stride (a stride of 0 shares one matrix). cuBLAS SgemmStridedBatched (strict fp32; tuned with
// STREHL_TUNED_GEMM) on the GPU, Eigen per matrix on the CPU.
void gemm_batched(const Context& ctx, Transpose trans_a, Transpose trans_b, int m, int n, int k, float alpha,
                  const float* a, int lda, int64_t stride_a, const float* b, int ldb, int64_t stride_b, float beta,
                  float* c, int ldc, int64_t stride_c, int batch);

// A double matrix as the float column-major array the products above take (lda = rows).
std::vector<float> column_major_floats(const Eigen::MatrixXd& m);
// The same matrix row-major (its transpose column-major), for gemm_row_major.
std::vector<float> row_major_floats(const Eigen::MatrixXd& m);

// C (m x n) = alpha A B + beta C with A (m x k) stored row-major (row_major_floats): the loop's
// constant matrices (modal filter, U-Net split, SAC action map) against a few columns. cuBLAS runs
// this transposed product with the dot products of A's rows spread over the card, where its plain
// GEMV of a 1202 x 1202 column-major matrix used 40 blocks (17 us on an H100, ncu of the batch-1 loop).
// On the GPU a few columns (beta 0) go to kernels/row_major_gemv.h (STREHL_ROW_MAJOR_GEMV): a warp a row that asks
// L2 for its rows before it waits for the kernel ahead. (Without that prefetch the same kernel was no faster than
// cuBLAS in the path, forty-seventh session.)
void gemm_row_major(const Context& ctx, int m, int n, int k, float alpha, const float* a, const float* b, int ldb,
                    float beta, float* c, int ldc);

struct cfloat;
// Batched complex products C_b = op(A_b) op(B_b) (op: transpose, never conjugate), column-major,
// matrix b at base + b * stride. cuBLAS CgemmStridedBatched on the GPU, Eigen per matrix on the CPU.
void gemm_complex_batched(const Context& ctx, Transpose trans_a, Transpose trans_b, int m, int n, int k,
                          const cfloat* a, int lda, int64_t stride_a, const cfloat* b, int ldb, int64_t stride_b,
                          cfloat* c, int ldc, int64_t stride_c, int batch);

}  // namespace strehl
