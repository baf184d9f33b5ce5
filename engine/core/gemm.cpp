#include "engine/core/gemm.h"

#include <Eigen/Dense>

#ifdef STREHL_WITH_CUDA
#include "engine/core/cuda_check.h"
#endif

namespace strehl {

void gemm(const Context& ctx, Transpose trans_a, Transpose trans_b, int m, int n, int k, float alpha, const float* a,
          int lda, const float* b, int ldb, float beta, float* c, int ldc) {
  if (m == 0 || n == 0) return;
  if (ctx.on_gpu()) {
#ifdef STREHL_WITH_CUDA
    auto op = [](Transpose t) { return t == Transpose::yes ? CUBLAS_OP_T : CUBLAS_OP_N; };
    STREHL_CUBLAS_CHECK(cublasSgemm(static_cast<cublasHandle_t>(ctx.cublas_handle()), op(trans_a), op(trans_b), m, n, k,
                                    &alpha, a, lda, b, ldb, &beta, c, ldc));
#endif
    return;
  }
  using Matrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor>;
  using ConstMap = Eigen::Map<const Matrix, 0, Eigen::OuterStride<>>;
  using Map = Eigen::Map<Matrix, 0, Eigen::OuterStride<>>;
  int a_rows = trans_a == Transpose::yes ? k : m, a_cols = trans_a == Transpose::yes ? m : k;
  int b_rows = trans_b == Transpose::yes ? n : k, b_cols = trans_b == Transpose::yes ? k : n;
  ConstMap A(a, a_rows, a_cols, Eigen::OuterStride<>(lda));
  ConstMap B(b, b_rows, b_cols, Eigen::OuterStride<>(ldb));
  Map C(c, m, n, Eigen::OuterStride<>(ldc));
  Matrix product = trans_a == Transpose::yes ? (trans_b == Transpose::yes ? Matrix(A.transpose() * B.transpose())
                                                                           : Matrix(A.transpose() * B))
                                             : (trans_b == Transpose::yes ? Matrix(A * B.transpose()) : Matrix(A * B));
  if (beta == 0.0f)
    C = alpha * product;
  else
    C = alpha * product + beta * C;
}

}  // namespace strehl
