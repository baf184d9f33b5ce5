#include "engine/core/gemm.h"

#include <Eigen/Dense>
#include <complex>

#include "engine/core/buffer.h"
#include "engine/core/tuned_gemm.h"
#include "kernels/row_major_gemv.h"
#include "kernels/bfloat16.h"

#ifdef STREHL_WITH_CUDA
#include "engine/core/cuda_check.h"
#endif

namespace strehl {

#ifdef STREHL_WITH_CUDA
namespace {
cublasOperation_t op(Transpose t) { return t == Transpose::yes ? CUBLAS_OP_T : CUBLAS_OP_N; }

// `product(c)`, the cuBLAS call, unless STREHL_TUNED_GEMM runs the same product by a measured cuBLASLt
// algorithm (engine/core/tuned_gemm.h). The switch is tested first: without it no std::function is made.
template <class Product>
void tuned_or(const Context& ctx, GemmMath math, Transpose trans_a, Transpose trans_b, int m, int n, int k, float alpha,
              const void* a, int lda, const void* b, int ldb, float beta, float* c, int ldc, const GemmBatch& batch,
              const Product& product) {
  if (!tuned_gemm_enabled() ||
      !tuned_gemm(ctx, math, trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc, batch, product))
    product(c);
}

// cublasGemmEx with fp32 C: the TF32 and bf16 products differ only in operand type and compute type.
void gemm_ex(const Context& ctx, GemmMath math, Transpose trans_a, Transpose trans_b, int m, int n, int k, float alpha,
             const void* a, int lda, const void* b, int ldb, float beta, float* c, int ldc) {
  const cudaDataType_t operands = math == GemmMath::bf16 ? CUDA_R_16BF : CUDA_R_32F;
  const cublasComputeType_t compute = math == GemmMath::tf32 ? CUBLAS_COMPUTE_32F_FAST_TF32 : CUBLAS_COMPUTE_32F;
  auto product = [&](float* out) {
    STREHL_CUBLAS_CHECK(cublasGemmEx(static_cast<cublasHandle_t>(ctx.cublas_handle()), op(trans_a), op(trans_b), m, n,
                                     k, &alpha, a, operands, lda, b, operands, ldb, &beta, out, CUDA_R_32F, ldc, compute,
                                     CUBLAS_GEMM_DEFAULT));
  };
  tuned_or(ctx, math, trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc, GemmBatch{}, product);
}
}  // namespace
#endif

void gemm(const Context& ctx, Transpose trans_a, Transpose trans_b, int m, int n, int k, float alpha, const float* a,
          int lda, const float* b, int ldb, float beta, float* c, int ldc) {
  if (m == 0 || n == 0) return;
  if (ctx.on_gpu()) {
#ifdef STREHL_WITH_CUDA
    auto product = [&](float* out) {
      STREHL_CUBLAS_CHECK(cublasSgemm(static_cast<cublasHandle_t>(ctx.cublas_handle()), op(trans_a), op(trans_b), m, n,
                                      k, &alpha, a, lda, b, ldb, &beta, out, ldc));
    };
    tuned_or(ctx, GemmMath::fp32, trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc, GemmBatch{}, product);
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
  // noalias products straight into C: no temporary matrix per call (the frame loop calls this).
  if (beta == 0.0f)
    C.setZero();
  else if (beta != 1.0f)
    C *= beta;
  if (trans_a == Transpose::yes && trans_b == Transpose::yes) C.noalias() += alpha * (A.transpose() * B.transpose());
  else if (trans_a == Transpose::yes) C.noalias() += alpha * (A.transpose() * B);
  else if (trans_b == Transpose::yes) C.noalias() += alpha * (A * B.transpose());
  else C.noalias() += alpha * (A * B);
}

void gemm_tf32(const Context& ctx, Transpose trans_a, Transpose trans_b, int m, int n, int k, float alpha,
               const float* a, int lda, const float* b, int ldb, float beta, float* c, int ldc) {
  if (m == 0 || n == 0) return;
  if (!ctx.on_gpu()) {
    gemm(ctx, trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
    return;
  }
#ifdef STREHL_WITH_CUDA
  gemm_ex(ctx, GemmMath::tf32, trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
#endif
}

void gemm_bf16(const Context& ctx, Transpose trans_a, Transpose trans_b, int m, int n, int k, float alpha,
               const uint16_t* a, int lda, const uint16_t* b, int ldb, float beta, float* c, int ldc) {
  if (m == 0 || n == 0) return;
  if (ctx.on_gpu()) {
#ifdef STREHL_WITH_CUDA
    gemm_ex(ctx, GemmMath::bf16, trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
#endif
    return;
  }
  // The operands widened to fp32 (exact) into per-thread buffers that only grow, so that a CPU bf16
  // loop allocates nothing per frame once its shapes are seen.
  static thread_local std::vector<float> wa, wb;
  auto widen = [](const uint16_t* x, int64_t count, std::vector<float>& out) {
    if (out.size() < size_t(count)) out.resize(size_t(count));
    for (int64_t i = 0; i < count; ++i) out[size_t(i)] = from_bfloat16(x[i]);
  };
  // The extent BLAS reads: ld x (cols - 1) + rows.
  const int a_rows = trans_a == Transpose::yes ? k : m, a_cols = trans_a == Transpose::yes ? m : k;
  const int b_rows = trans_b == Transpose::yes ? n : k, b_cols = trans_b == Transpose::yes ? k : n;
  widen(a, int64_t(lda) * (a_cols - 1) + a_rows, wa);
  widen(b, int64_t(ldb) * (b_cols - 1) + b_rows, wb);
  gemm(ctx, trans_a, trans_b, m, n, k, alpha, wa.data(), lda, wb.data(), ldb, beta, c, ldc);
}

void gemm_batched(const Context& ctx, Transpose trans_a, Transpose trans_b, int m, int n, int k, float alpha,
                  const float* a, int lda, int64_t stride_a, const float* b, int ldb, int64_t stride_b, float beta,
                  float* c, int ldc, int64_t stride_c, int batch) {
  if (m == 0 || n == 0 || batch == 0) return;
  if (ctx.on_gpu()) {
#ifdef STREHL_WITH_CUDA
    auto product = [&](float* out) {
      STREHL_CUBLAS_CHECK(cublasSgemmStridedBatched(static_cast<cublasHandle_t>(ctx.cublas_handle()), op(trans_a),
                                                    op(trans_b), m, n, k, &alpha, a, lda, stride_a, b, ldb, stride_b,
                                                    &beta, out, ldc, stride_c, batch));
    };
    tuned_or(ctx, GemmMath::fp32, trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc,
             {batch, stride_a, stride_b, stride_c}, product);
#endif
    return;
  }
  for (int i = 0; i < batch; ++i)
    gemm(ctx, trans_a, trans_b, m, n, k, alpha, a + i * stride_a, lda, b + i * stride_b, ldb, beta, c + i * stride_c,
         ldc);
}

void gemm_complex_batched(const Context& ctx, Transpose trans_a, Transpose trans_b, int m, int n, int k,
                          const cfloat* a, int lda, int64_t stride_a, const cfloat* b, int ldb, int64_t stride_b,
                          cfloat* c, int ldc, int64_t stride_c, int batch) {
  if (m == 0 || n == 0 || batch == 0) return;
  if (ctx.on_gpu()) {
#ifdef STREHL_WITH_CUDA
    const cuComplex one{1.f, 0.f}, zero{0.f, 0.f};
    STREHL_CUBLAS_CHECK(cublasCgemmStridedBatched(
        static_cast<cublasHandle_t>(ctx.cublas_handle()), op(trans_a), op(trans_b), m, n, k, &one,
        reinterpret_cast<const cuComplex*>(a), lda, stride_a, reinterpret_cast<const cuComplex*>(b), ldb, stride_b,
        &zero, reinterpret_cast<cuComplex*>(c), ldc, stride_c, batch));
#endif
    return;
  }
  using Complex = std::complex<float>;
  using Matrix = Eigen::Matrix<Complex, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor>;
  using ConstMap = Eigen::Map<const Matrix, 0, Eigen::OuterStride<>>;
  using Map = Eigen::Map<Matrix, 0, Eigen::OuterStride<>>;
  int a_rows = trans_a == Transpose::yes ? k : m, a_cols = trans_a == Transpose::yes ? m : k;
  int b_rows = trans_b == Transpose::yes ? n : k, b_cols = trans_b == Transpose::yes ? k : n;
  for (int i = 0; i < batch; ++i) {
    ConstMap A(reinterpret_cast<const Complex*>(a + i * stride_a), a_rows, a_cols, Eigen::OuterStride<>(lda));
    ConstMap B(reinterpret_cast<const Complex*>(b + i * stride_b), b_rows, b_cols, Eigen::OuterStride<>(ldb));
    Map C(reinterpret_cast<Complex*>(c + i * stride_c), m, n, Eigen::OuterStride<>(ldc));
    if (trans_a == Transpose::yes && trans_b == Transpose::yes) C.noalias() = A.transpose() * B.transpose();
    else if (trans_a == Transpose::yes) C.noalias() = A.transpose() * B;
    else if (trans_b == Transpose::yes) C.noalias() = A * B.transpose();
    else C.noalias() = A * B;
  }
}

std::vector<float> row_major_floats(const Eigen::MatrixXd& m) { return column_major_floats(m.transpose()); }

void gemm_row_major(const Context& ctx, int m, int n, int k, float alpha, const float* a, const float* b, int ldb,
                    float beta, float* c, int ldc) {
  if (beta == 0.0f && row_major_gemv(ctx, m, n, k, alpha, a, b, ldb, c, ldc)) return;  // a few columns on the GPU
  gemm(ctx, Transpose::yes, Transpose::no, m, n, k, alpha, a, k, b, ldb, beta, c, ldc);
}

std::vector<float> column_major_floats(const Eigen::MatrixXd& m) {
  std::vector<float> out(size_t(m.rows()) * m.cols());
  for (Eigen::Index c = 0; c < m.cols(); ++c)
    for (Eigen::Index r = 0; r < m.rows(); ++r) out[size_t(c) * m.rows() + r] = float(m(r, c));
  return out;
}

}  // namespace strehl
