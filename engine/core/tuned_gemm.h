// Measured cuBLASLt algorithms for the GPU's dense products (STREHL_TUNED_GEMM=1, engine/core/env_switch.h;
// off until timed on a GPU). cuBLAS runs a product by its heuristic's first guess, which at batch 1 is often
// poor for the U-Net's and the policy's skinny products: the deepest fp32 U-Net level's SIMT SGEMM took 48 us
// of the 361 us critical path on an H100 (profiling/results/critical_path_h100.md, last section).
//
// Here the first time the process meets a shape (math, transposes, sizes, leading dimensions, batch and
// strides, whether beta is 0, the operands' alignment) outside a CUDA-graph capture, the cuBLASLt heuristic's
// candidates and the caller's own cuBLAS call are each timed on the real operands into a scratch output, and
// the fastest is kept for that shape, for every context (a cuBLASLt one only when it takes under 97% of
// cuBLAS's time, so that timing noise leaves cuBLAS's bits): cudnnFind, for GEMMs. A kept algorithm gives the
// same bits at every call, in every context (cuBLASLt's split-K reductions are ordered), but another process
// may keep another one, so tuned runs are repeatable within a process only. The CPU never tunes: Eigen
// computes its products.
#pragma once
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "engine/core/context.h"
#include "engine/core/gemm.h"

namespace strehl {

// The operands' type and the product's arithmetic; C is fp32 and the sums fp32 in all three.
enum class GemmMath { fp32, tf32, bf16 };

// STREHL_TUNED_GEMM (read once), unless a test has set it.
bool tuned_gemm_enabled();
void set_tuned_gemm_enabled(bool on);

// `count` products C_b = alpha op(A_b) op(B_b) + beta C_b, column-major, matrix b at base + b * stride (a
// stride of 0 shares one matrix, as cuBLAS's strided-batched calls allow; count 1: one product).
struct GemmBatch {
  int count = 1;
  int64_t stride_a = 0, stride_b = 0, stride_c = 0;
};

// The product(s) on ctx's stream by the kept algorithm of this shape. `cublas_product(out)` is the caller's
// own cuBLAS call of the same product into `out` (with out = c it is what runs without the switch): tuning
// times it beside cuBLASLt's candidates. Returns false, having done nothing, where the caller then runs
// cublas_product(c): the switch is off, ctx is the CPU, the caller's call was the fastest, or the shape is
// new while ctx's stream is being captured into a graph.
bool tuned_gemm(const Context& ctx, GemmMath math, Transpose trans_a, Transpose trans_b, int m, int n, int k,
                float alpha, const void* a, int lda, const void* b, int ldb, float beta, float* c, int ldc,
                const GemmBatch& batch, const std::function<void(float*)>& cublas_product);

// One line per shape tuned in this process so far: the shape, the caller's call's time and the kept one's.
std::vector<std::string> tuned_gemm_log();

// A context's own cuBLASLt handle and workspace (Context owns it: created with a GPU context when the switch
// is on, so that none is allocated inside a graph capture).
struct TunedGemmCache;
void prepare_tuned_gemm_cache(const Context& ctx);
void destroy_tuned_gemm_cache(TunedGemmCache* cache);

}  // namespace strehl
