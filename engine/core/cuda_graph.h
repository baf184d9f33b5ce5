// Replays a fixed sequence of device work as one CUDA graph: the first call runs the body directly
// (so scratch buffers and plans reach their final size), the second captures it, later calls launch
// the captured graph, one launch instead of dozens. The body must enqueue device work only: no host
// state changes, no synchronisation. A different key (the input pointers and sizes the body was
// captured with) starts over (a direct run, then a capture), and so does a move of the context's
// scratch block (work after the capture needed a larger one).
// On the CPU the body simply runs every time.
#pragma once
#include <array>
#include <cstdint>
#include <functional>
#include <type_traits>

#include "engine/core/context.h"

namespace strehl {

// Up to kMaxValues pointers and integers, compared as a whole: `graph.run({in, out, size}, body)`.
// Fixed storage: no host allocation per frame.
class GraphKey {
 public:
  static constexpr int kMaxValues = 6;
  template <class... V, class = std::enable_if_t<(!std::is_same_v<std::decay_t<V>, GraphKey> && ...)>>
  GraphKey(V... values) : values_{as_value(values)...}, count_(sizeof...(V)) {  // NOLINT: built from a braced list
    static_assert(sizeof...(V) <= kMaxValues, "GraphKey: too many values");
  }
  bool operator==(const GraphKey& o) const { return count_ == o.count_ && values_ == o.values_; }
  bool operator!=(const GraphKey& o) const { return !(*this == o); }

 private:
  static uint64_t as_value(const void* p) { return reinterpret_cast<uintptr_t>(p); }
  static uint64_t as_value(int64_t v) { return uint64_t(v); }
  std::array<uint64_t, kMaxValues> values_{};
  int count_ = 0;
};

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

  void run(const GraphKey& key, const std::function<void()>& body);
  void set_enabled(bool enabled) { enabled_ = enabled; }
  bool captured() const { return exec_ != nullptr; }

 private:
  // Forgets the captured graph (a key change, a moved scratch block): the next call runs the body
  // directly, the one after captures again.
  void reset();
  const Context& ctx_;
  bool enabled_ = true;
  int calls_ = 0;
  GraphKey key_;
  uint64_t scratch_generation_ = 0;  // the context's at capture (its scratch block moved since: recapture)
  void* graph_ = nullptr;  // cudaGraph_t
  void* exec_ = nullptr;   // cudaGraphExec_t
};

}  // namespace strehl
