// GPU work as it ran, from CUPTI's activity records: every kernel, copy and memset with its stream and
// start / end on the device, and strehl's NVTX ranges on the host track (CUPTI as the NVTX injection
// library), in one clock. libcupti is loaded with dlopen when a tracer is made, so binaries run
// without it; STREHL_CUPTI names the library file when it is not found on the usual paths.
// One tracer at a time per process (CUPTI's callbacks are global). A CPU build has no CUPTI: the
// constructor throws strehl::Error saying so.
#pragma once
#include <string>
#include <vector>

#include "engine/core/timeline.h"

namespace strehl {

class CuptiTracer {
 public:
  // Loads libcupti and makes it the NVTX injection library. Make the tracer before the process's
  // first NVTX range if the host ranges are wanted (NVTX reads its injection path once).
  CuptiTracer();
  ~CuptiTracer();
  CuptiTracer(const CuptiTracer&) = delete;
  CuptiTracer& operator=(const CuptiTracer&) = delete;
  // Records from here (call with the device idle, after warm-up) ...
  void start();
  // ... to here: synchronises the device, flushes CUPTI's buffers, and returns the spans, in order
  // of start time.
  std::vector<TimelineSpan> stop();
  const std::string& library() const;  // the libcupti file loaded

 private:
  bool running_ = false;
};

}  // namespace strehl
