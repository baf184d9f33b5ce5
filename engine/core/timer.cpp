#include "engine/core/timer.h"

#include <chrono>

#ifdef STREHL_WITH_CUDA
#include "engine/core/cuda_check.h"
#endif

namespace strehl {

namespace {
double now_s() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }
}  // namespace

DeviceTimer::DeviceTimer(const Context& ctx) : ctx_(ctx) {
#ifdef STREHL_WITH_CUDA
  if (ctx.on_gpu()) {
    cudaEvent_t a, b;
    STREHL_CUDA_CHECK(cudaEventCreate(&a));
    STREHL_CUDA_CHECK(cudaEventCreate(&b));
    start_event_ = a;
    stop_event_ = b;
  }
#endif
}

DeviceTimer::~DeviceTimer() {
#ifdef STREHL_WITH_CUDA
  if (start_event_) cudaEventDestroy(static_cast<cudaEvent_t>(start_event_));
  if (stop_event_) cudaEventDestroy(static_cast<cudaEvent_t>(stop_event_));
#endif
}

void DeviceTimer::start() {
#ifdef STREHL_WITH_CUDA
  if (ctx_.on_gpu()) {
    STREHL_CUDA_CHECK(cudaEventRecord(static_cast<cudaEvent_t>(start_event_), static_cast<cudaStream_t>(ctx_.stream())));
    return;
  }
#endif
  start_s_ = now_s();
}

double DeviceTimer::stop_ms() {
#ifdef STREHL_WITH_CUDA
  if (ctx_.on_gpu()) {
    auto stop = static_cast<cudaEvent_t>(stop_event_);
    STREHL_CUDA_CHECK(cudaEventRecord(stop, static_cast<cudaStream_t>(ctx_.stream())));
    STREHL_CUDA_CHECK(cudaEventSynchronize(stop));
    float ms = 0;
    STREHL_CUDA_CHECK(cudaEventElapsedTime(&ms, static_cast<cudaEvent_t>(start_event_), stop));
    return ms;
  }
#endif
  return (now_s() - start_s_) * 1e3;
}

}  // namespace strehl
