#include "engine/core/cuda_graph.h"

#ifdef STREHL_WITH_CUDA
#include "engine/core/cuda_check.h"
#endif

namespace strehl {

CudaGraph::~CudaGraph() { reset(); }

void CudaGraph::reset() {
#ifdef STREHL_WITH_CUDA
  if (exec_) cudaGraphExecDestroy(static_cast<cudaGraphExec_t>(exec_));
  if (graph_) cudaGraphDestroy(static_cast<cudaGraph_t>(graph_));
#endif
  exec_ = graph_ = nullptr;
}

void CudaGraph::run(const void* key_a, const void* key_b, const std::function<void()>& body) {
  if (!ctx_.on_gpu() || !enabled_) {
    body();
    return;
  }
#ifdef STREHL_WITH_CUDA
  if (exec_ && (key_a != key_a_ || key_b != key_b_)) reset();
  if (!exec_) {
    if (calls_++ == 0) {  // warm-up: let scratch buffers grow outside any capture
      body();
      return;
    }
    auto stream = static_cast<cudaStream_t>(ctx_.stream());
    cudaGraph_t graph;
    STREHL_CUDA_CHECK(cudaStreamBeginCapture(stream, cudaStreamCaptureModeThreadLocal));
    body();
    STREHL_CUDA_CHECK(cudaStreamEndCapture(stream, &graph));
    cudaGraphExec_t exec;
    STREHL_CUDA_CHECK(cudaGraphInstantiate(&exec, graph, 0));
    graph_ = graph;
    exec_ = exec;
    key_a_ = key_a;
    key_b_ = key_b;
  }
  STREHL_CUDA_CHECK(cudaGraphLaunch(static_cast<cudaGraphExec_t>(exec_), static_cast<cudaStream_t>(ctx_.stream())));
#endif
}

}  // namespace strehl
