// Replays a fixed sequence of device work as one CUDA graph: the first call runs the body directly
// (so scratch buffers and plans reach their final size), the second captures it, later calls launch
// the captured graph, one launch instead of dozens. The body must enqueue device work only: no host
// state changes, no synchronisation. A different key (e.g. other input pointers) starts over (a
// direct run, then a capture), and so does a move of the context's scratch block (work after the
// capture needed a larger one).
// On the CPU the body simply runs every time.
#pragma once
#include <functional>

#include "engine/core/context.h"

namespace strehl {

class CudaGraph {
 public:
  explicit CudaGraph(const Context& ctx) : ctx_(ctx) {
#ifndef NDEBUG
    enabled_ = false;  // debug builds synchronise after every launch, which a capture forbids
#endif
  }
  ~CudaGraph();
  CudaGraph(const CudaGraph&) = delete;
  CudaGraph& operator=(const CudaGraph&) = delete;

  void run(const void* key_a, const void* key_b, const std::function<void()>& body);
  void set_enabled(bool enabled) { enabled_ = enabled; }
  // Forgets the captured graph (inputs the keys do not cover changed): the next call runs the body
  // directly, the one after captures again. A key change or a moved scratch block does the same.
  void reset();
  bool captured() const { return exec_ != nullptr; }

 private:
  const Context& ctx_;
  bool enabled_ = true;
  int calls_ = 0;
  const void* key_a_ = nullptr;
  const void* key_b_ = nullptr;
  uint64_t scratch_generation_ = 0;  // the context's at capture (its scratch block moved since: recapture)
  void* graph_ = nullptr;  // cudaGraph_t
  void* exec_ = nullptr;   // cudaGraphExec_t
};

}  // namespace strehl
