// Timing of device work: CUDA events on the context's stream on the GPU, a steady clock on the CPU
// (where work is synchronous). For benchmarks, never for tests.
#pragma once
#include "engine/core/context.h"

namespace strehl {

class DeviceTimer {
 public:
  explicit DeviceTimer(const Context& ctx);
  ~DeviceTimer();
  DeviceTimer(const DeviceTimer&) = delete;
  DeviceTimer& operator=(const DeviceTimer&) = delete;
  void start();
  // Milliseconds since start(); waits for the device work enqueued in between.
  double stop_ms();

 private:
  const Context& ctx_;
  void* start_event_ = nullptr;
  void* stop_event_ = nullptr;
  double start_s_ = 0;
};

}  // namespace strehl
