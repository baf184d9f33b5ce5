#include "engine/core/tuned_gemm.h"

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <map>
#include <tuple>

#include "engine/core/env_switch.h"
#ifdef STREHL_WITH_CUDA
#include <cublasLt.h>

#include "engine/core/cuda_check.h"
#endif

namespace strehl {

namespace {
int switch_state = -1;  // -1: not read yet
std::vector<std::string>& log_lines() {
  static std::vector<std::string> lines;
  return lines;
}
}  // namespace

bool tuned_gemm_enabled() {
  if (switch_state < 0) switch_state = env_switch(kTunedGemm) ? 1 : 0;
  return switch_state == 1;
}

void set_tuned_gemm_enabled(bool on) { switch_state = on ? 1 : 0; }

std::vector<std::string> tuned_gemm_log() { return log_lines(); }

#ifdef STREHL_WITH_CUDA
namespace {

constexpr std::size_t kWorkspaceBytes = std::size_t(32) << 20;  // cuBLASLt's advice for Hopper
constexpr int kCandidates = 16;   // the heuristic's best guesses timed
constexpr int kTrials = 3, kRunsPerTrial = 8;  // per candidate, after one untimed run (median_us)
constexpr float kRequiredGain = 0.97f;          // a candidate must take under 97% of cuBLAS's time

const char* math_name(GemmMath m) { return m == GemmMath::fp32 ? "fp32" : m == GemmMath::tf32 ? "tf32" : "bf16"; }

// The largest power of two up to 256 that divides the address: what the heuristic may assume.
uint32_t alignment_of(const void* p) {
  const auto v = reinterpret_cast<uintptr_t>(p);
  uint32_t a = 256;
  while (a > 1 && v % a) a /= 2;
  return a;
}

struct Key {
  int math, trans_a, trans_b, m, n, k, lda, ldb, ldc;
  bool beta_zero;
  uint32_t align_a, align_b, align_c;
  int batch;
  int64_t stride_a, stride_b, stride_c;
  auto tied() const {
    return std::tie(math, trans_a, trans_b, m, n, k, lda, ldb, ldc, beta_zero, align_a, align_b, align_c, batch,
                    stride_a, stride_b, stride_c);
  }
  bool operator<(const Key& o) const { return tied() < o.tied(); }
};

// What a shape runs by: the caller's cuBLAS call, or cuBLASLt with these descriptors and this algorithm.
struct Plan {
  bool use_caller = true;
  cublasLtMatmulDesc_t operation = nullptr;
  cublasLtMatrixLayout_t a = nullptr, b = nullptr, c = nullptr;
  cublasLtMatmulAlgo_t algo{};
};

void destroy_plan(Plan& p) {
  if (p.a) cublasLtMatrixLayoutDestroy(p.a);
  if (p.b) cublasLtMatrixLayoutDestroy(p.b);
  if (p.c) cublasLtMatrixLayoutDestroy(p.c);
  if (p.operation) cublasLtMatmulDescDestroy(p.operation);
  p = Plan{};
}

}  // namespace

// A context's own handle and workspace: contexts run side by side on their streams, so each needs its own.
struct TunedGemmCache {
  cublasLtHandle_t handle = nullptr;
  void* workspace = nullptr;
};

void destroy_tuned_gemm_cache(TunedGemmCache* cache) {
  if (!cache) return;
  if (cache->workspace) cudaFree(cache->workspace);
  if (cache->handle) cublasLtDestroy(cache->handle);
  delete cache;
}

void prepare_tuned_gemm_cache(const Context& ctx) {
  TunedGemmCache*& cache = ctx.tuned_gemm_cache();
  if (cache || !ctx.on_gpu()) return;
  cache = new TunedGemmCache;
  STREHL_CUBLAS_CHECK(cublasLtCreate(&cache->handle));
  STREHL_CUDA_CHECK(cudaMalloc(&cache->workspace, kWorkspaceBytes));
}

namespace {
// The kept algorithms, one per shape for the whole process: every context runs a shape by the same one, so
// runs that differ only in how the work is spread over contexts (the agents' streams, the forked linear
// reconstruction) keep giving the same bits. Never freed: host descriptors, alive until the process ends.
std::map<Key, Plan>& kept_plans() {
  static auto* plans = new std::map<Key, Plan>;
  return *plans;
}
}  // namespace

namespace {

// The descriptors of the key's product; false if cuBLASLt refuses one (the caller's call runs instead).
bool describe(const Key& key, Plan& p) {
  const cudaDataType_t operands = key.math == int(GemmMath::bf16) ? CUDA_R_16BF : CUDA_R_32F;
  const cublasComputeType_t compute =
      key.math == int(GemmMath::tf32) ? CUBLAS_COMPUTE_32F_FAST_TF32 : CUBLAS_COMPUTE_32F;
  const cublasOperation_t ta = key.trans_a ? CUBLAS_OP_T : CUBLAS_OP_N, tb = key.trans_b ? CUBLAS_OP_T : CUBLAS_OP_N;
  const int a_rows = key.trans_a ? key.k : key.m, a_cols = key.trans_a ? key.m : key.k;
  const int b_rows = key.trans_b ? key.n : key.k, b_cols = key.trans_b ? key.k : key.n;
  auto batched = [&](cublasLtMatrixLayout_t layout, int64_t stride) {
    return key.batch == 1 ||
           (cublasLtMatrixLayoutSetAttribute(layout, CUBLASLT_MATRIX_LAYOUT_BATCH_COUNT, &key.batch, sizeof(int32_t)) ==
                CUBLAS_STATUS_SUCCESS &&
            cublasLtMatrixLayoutSetAttribute(layout, CUBLASLT_MATRIX_LAYOUT_STRIDED_BATCH_OFFSET, &stride,
                                             sizeof(int64_t)) == CUBLAS_STATUS_SUCCESS);
  };
  return cublasLtMatmulDescCreate(&p.operation, compute, CUDA_R_32F) == CUBLAS_STATUS_SUCCESS &&
         cublasLtMatmulDescSetAttribute(p.operation, CUBLASLT_MATMUL_DESC_TRANSA, &ta, sizeof(ta)) == CUBLAS_STATUS_SUCCESS &&
         cublasLtMatmulDescSetAttribute(p.operation, CUBLASLT_MATMUL_DESC_TRANSB, &tb, sizeof(tb)) == CUBLAS_STATUS_SUCCESS &&
         cublasLtMatrixLayoutCreate(&p.a, operands, a_rows, a_cols, key.lda) == CUBLAS_STATUS_SUCCESS &&
         cublasLtMatrixLayoutCreate(&p.b, operands, b_rows, b_cols, key.ldb) == CUBLAS_STATUS_SUCCESS &&
         cublasLtMatrixLayoutCreate(&p.c, CUDA_R_32F, key.m, key.n, key.ldc) == CUBLAS_STATUS_SUCCESS &&
         batched(p.a, key.stride_a) && batched(p.b, key.stride_b) && batched(p.c, key.stride_c);
}

// Up to kCandidates algorithms the heuristic offers for the plan's product at the key's alignments.
std::vector<cublasLtMatmulHeuristicResult_t> candidates(const TunedGemmCache& cache, const Key& key, const Plan& p) {
  cublasLtMatmulPreference_t preference = nullptr;
  if (cublasLtMatmulPreferenceCreate(&preference) != CUBLAS_STATUS_SUCCESS) return {};
  const uint64_t workspace = kWorkspaceBytes;
  cublasLtMatmulPreferenceSetAttribute(preference, CUBLASLT_MATMUL_PREF_MAX_WORKSPACE_BYTES, &workspace, sizeof(workspace));
  cublasLtMatmulPreferenceSetAttribute(preference, CUBLASLT_MATMUL_PREF_MIN_ALIGNMENT_A_BYTES, &key.align_a, sizeof(uint32_t));
  cublasLtMatmulPreferenceSetAttribute(preference, CUBLASLT_MATMUL_PREF_MIN_ALIGNMENT_B_BYTES, &key.align_b, sizeof(uint32_t));
  cublasLtMatmulPreferenceSetAttribute(preference, CUBLASLT_MATMUL_PREF_MIN_ALIGNMENT_C_BYTES, &key.align_c, sizeof(uint32_t));
  cublasLtMatmulPreferenceSetAttribute(preference, CUBLASLT_MATMUL_PREF_MIN_ALIGNMENT_D_BYTES, &key.align_c, sizeof(uint32_t));
  std::vector<cublasLtMatmulHeuristicResult_t> found(kCandidates);
  int count = 0;
  if (cublasLtMatmulAlgoGetHeuristic(cache.handle, p.operation, p.a, p.b, p.c, p.c, preference, kCandidates,
                                     found.data(), &count) != CUBLAS_STATUS_SUCCESS)
    count = 0;
  cublasLtMatmulPreferenceDestroy(preference);
  found.resize(std::max(count, 0));
  found.erase(std::remove_if(found.begin(), found.end(),
                             [](const cublasLtMatmulHeuristicResult_t& r) { return r.state != CUBLAS_STATUS_SUCCESS; }),
              found.end());
  return found;
}

// A run's time in microseconds: the median over kTrials of kRunsPerTrial back-to-back runs between two
// events, after one untimed run (so that the host's enqueueing, which a graph replay does not pay, hides
// behind the GPU's work); negative if a run was refused.
float median_us(cudaStream_t stream, const std::function<bool()>& run) {
  if (!run()) return -1.f;
  cudaEvent_t start, stop;
  STREHL_CUDA_CHECK(cudaEventCreate(&start));
  STREHL_CUDA_CHECK(cudaEventCreate(&stop));
  std::vector<float> us;
  bool refused = false;
  for (int t = 0; t < kTrials && !refused; ++t) {
    STREHL_CUDA_CHECK(cudaEventRecord(start, stream));
    for (int i = 0; i < kRunsPerTrial && !refused; ++i) refused = !run();
    STREHL_CUDA_CHECK(cudaEventRecord(stop, stream));
    STREHL_CUDA_CHECK(cudaEventSynchronize(stop));
    float ms = 0.f;
    STREHL_CUDA_CHECK(cudaEventElapsedTime(&ms, start, stop));
    us.push_back(1e3f * ms / kRunsPerTrial);
  }
  cudaEventDestroy(start);
  cudaEventDestroy(stop);
  if (refused) return -1.f;
  std::sort(us.begin(), us.end());
  return us[us.size() / 2];
}

std::string describe_algorithm(const cublasLtMatmulAlgo_t& algo) {
  int32_t id = -1, splits = 1;
  uint32_t tile = 0;
  cublasLtMatmulAlgoConfigGetAttribute(&algo, CUBLASLT_ALGO_CONFIG_ID, &id, sizeof(id), nullptr);
  cublasLtMatmulAlgoConfigGetAttribute(&algo, CUBLASLT_ALGO_CONFIG_TILE_ID, &tile, sizeof(tile), nullptr);
  cublasLtMatmulAlgoConfigGetAttribute(&algo, CUBLASLT_ALGO_CONFIG_SPLITK_NUM, &splits, sizeof(splits), nullptr);
  char text[96];
  std::snprintf(text, sizeof(text), "cuBLASLt algorithm %d, tile %u, split-K %d", id, tile, splits);
  return text;
}

// Times the caller's call and every candidate on the real operands into a scratch C (zeroed when beta
// reads it), and keeps the fastest in `p`.
void tune(const Context& ctx, TunedGemmCache& cache, const Key& key, Plan& p, float alpha, const void* a,
          const void* b, float beta, const std::function<void(float*)>& cublas_product) {
  const auto stream = static_cast<cudaStream_t>(ctx.stream());
  const std::size_t c_bytes =
      sizeof(float) * (std::size_t(key.stride_c) * (key.batch - 1) + std::size_t(key.ldc) * (key.n - 1) + key.m);
  float* scratch = nullptr;
  STREHL_CUDA_CHECK(cudaMalloc(&scratch, c_bytes));
  STREHL_CUDA_CHECK(cudaMemsetAsync(scratch, 0, c_bytes, stream));
  const float caller_us = median_us(stream, [&] {
    cublas_product(scratch);
    return true;
  });
  float best_us = -1.f;  // the fastest candidate's
  if (describe(key, p)) {
    for (const cublasLtMatmulHeuristicResult_t& r : candidates(cache, key, p)) {
      const float us = median_us(stream, [&] {
        return cublasLtMatmul(cache.handle, p.operation, &alpha, a, p.a, b, p.b, &beta, scratch, p.c, scratch, p.c,
                              &r.algo, cache.workspace, kWorkspaceBytes, stream) == CUBLAS_STATUS_SUCCESS;
      });
      if (us >= 0.f && (best_us < 0.f || us < best_us)) {
        best_us = us;
        p.algo = r.algo;
      }
    }
  }
  // A candidate replaces the caller's call only when clearly faster: within timing noise the product keeps
  // cuBLAS's bits.
  p.use_caller = !(best_us >= 0.f && best_us < kRequiredGain * caller_us);
  char best[160] = "no cuBLASLt candidate";
  if (best_us >= 0.f) std::snprintf(best, sizeof(best), "best %s %.1f us", describe_algorithm(p.algo).c_str(), best_us);
  STREHL_CUDA_CHECK(cudaStreamSynchronize(stream));
  STREHL_CUDA_CHECK(cudaFree(scratch));
  if (p.use_caller) destroy_plan(p);  // nothing of cuBLASLt's to keep
  char line[256];
  char batch[64] = "";
  if (key.batch > 1) std::snprintf(batch, sizeof(batch), " x %d batched", key.batch);
  std::snprintf(line, sizeof(line), "tuned gemm %s %c%c m %d n %d k %d%s (ld %d %d %d%s): cuBLAS %.1f us, %s: kept %s",
                math_name(GemmMath(key.math)), key.trans_a ? 'T' : 'N', key.trans_b ? 'T' : 'N', key.m, key.n, key.k,
                batch, key.lda, key.ldb, key.ldc, key.beta_zero ? "" : ", beta", caller_us, best,
                p.use_caller ? "cuBLAS" : "cuBLASLt");
  log_lines().push_back(line);
}

}  // namespace

bool tuned_gemm(const Context& ctx, GemmMath math, Transpose trans_a, Transpose trans_b, int m, int n, int k,
                float alpha, const void* a, int lda, const void* b, int ldb, float beta, float* c, int ldc,
                const GemmBatch& batch, const std::function<void(float*)>& cublas_product) {
  if (!ctx.on_gpu() || !tuned_gemm_enabled() || m <= 0 || n <= 0 || k <= 0 || batch.count <= 0) return false;
  const auto stream = static_cast<cudaStream_t>(ctx.stream());
  const Key key{int(math), trans_a == Transpose::yes, trans_b == Transpose::yes, m, n, k, lda, ldb, ldc,
                beta == 0.f, alignment_of(a), alignment_of(b), alignment_of(c), batch.count,
                batch.count > 1 ? batch.stride_a : 0, batch.count > 1 ? batch.stride_b : 0,
                batch.count > 1 ? batch.stride_c : 0};
  TunedGemmCache*& cache = ctx.tuned_gemm_cache();
  const auto it = kept_plans().find(key);
  const Plan* plan = it == kept_plans().end() ? nullptr : &it->second;
  if (plan && plan->use_caller) return false;
  if (!cache || !plan) {
    // Allocating a workspace or timing is not allowed inside a capture: the caller's call runs there (and
    // the shape is tuned at its next call outside one).
    cudaStreamCaptureStatus capture = cudaStreamCaptureStatusNone;
    STREHL_CUDA_CHECK(cudaStreamIsCapturing(stream, &capture));
    if (capture != cudaStreamCaptureStatusNone) return false;
    if (!cache) prepare_tuned_gemm_cache(ctx);
    if (!plan) {
      Plan& kept = kept_plans()[key];
      tune(ctx, *cache, key, kept, alpha, a, b, beta, cublas_product);
      plan = &kept;
      if (plan->use_caller) return false;
    }
  }
  STREHL_CUBLAS_CHECK(cublasLtMatmul(cache->handle, plan->operation, &alpha, a, plan->a, b, plan->b, &beta, c, plan->c,
                                     c, plan->c, &plan->algo, cache->workspace, kWorkspaceBytes, stream));
  return true;
}

#else  // without CUDA there is nothing to tune

void prepare_tuned_gemm_cache(const Context&) {}
void destroy_tuned_gemm_cache(TunedGemmCache*) {}

bool tuned_gemm(const Context&, GemmMath, Transpose, Transpose, int, int, int, float, const void*, int, const void*,
                int, float, float*, int, const GemmBatch&, const std::function<void(float*)>&) {
  return false;
}

#endif

}  // namespace strehl
