// A named NVTX range for Nsight timelines, RAII: open for the lifetime of the object. Compiled to
// nothing without CUDA (NVTX3 is header-only: no library to link). Ranges mark host-side phases of
// a frame or an update; work replayed inside a CUDA graph shows under the range that launched it.
#pragma once

#if defined(STREHL_WITH_CUDA) && __has_include(<nvtx3/nvToolsExt.h>)
#include <nvtx3/nvToolsExt.h>
#define STREHL_HAVE_NVTX 1
#endif

namespace strehl {

class NvtxRange {
 public:
  explicit NvtxRange(const char* name) {
#ifdef STREHL_HAVE_NVTX
    nvtxRangePushA(name);
#else
    (void)name;
#endif
  }
  ~NvtxRange() {
#ifdef STREHL_HAVE_NVTX
    nvtxRangePop();
#endif
  }
  NvtxRange(const NvtxRange&) = delete;
  NvtxRange& operator=(const NvtxRange&) = delete;
};

}  // namespace strehl
