// Dense matrix products C = alpha op(A) op(B) + beta C in column-major storage (BLAS convention):
// cuBLAS on the GPU (strict fp32), Eigen on the CPU.
#pragma once
#include "engine/core/context.h"

namespace strehl {

enum class Transpose { no, yes };

void gemm(const Context& ctx, Transpose trans_a, Transpose trans_b, int m, int n, int k, float alpha, const float* a,
          int lda, const float* b, int ldb, float beta, float* c, int ldc);

}  // namespace strehl
