#include "engine/core/cupti_tracer.h"

#include "engine/core/error.h"

#if defined(STREHL_WITH_CUDA) && __has_include(<cupti_activity.h>)
#include <cupti_activity.h>
#include <cxxabi.h>
#include <cuda_runtime.h>
#include <dlfcn.h>

#include <algorithm>
#include <cstdlib>
#include <map>
#include <mutex>
#include <string>

#include "engine/core/cuda_check.h"

namespace strehl {
namespace {

// The CUPTI entry points the tracer uses, resolved from the dlopen'd library.
struct CuptiApi {
  void* library = nullptr;
  std::string path;
  CUptiResult (*enable)(CUpti_ActivityKind) = nullptr;
  CUptiResult (*disable)(CUpti_ActivityKind) = nullptr;
  CUptiResult (*register_callbacks)(CUpti_BuffersCallbackRequestFunc, CUpti_BuffersCallbackCompleteFunc) = nullptr;
  CUptiResult (*flush_all)(uint32_t) = nullptr;
  CUptiResult (*next_record)(uint8_t*, size_t, CUpti_Activity**) = nullptr;
  CUptiResult (*result_string)(CUptiResult, const char**) = nullptr;
};

CuptiApi& api() {
  static CuptiApi a;
  return a;
}

void check(CUptiResult r, const char* what) {
  if (r == CUPTI_SUCCESS) return;
  const char* text = "unknown error";
  if (api().result_string) api().result_string(r, &text);
  fail("CUPTI: ", what, " failed: ", text, " (", int(r), "; library ", api().path, ")");
}

void load_cupti() {
  CuptiApi& a = api();
  if (a.library) return;
  std::vector<std::string> tried;
  std::vector<std::string> candidates;
  if (const char* env = std::getenv("STREHL_CUPTI")) candidates.push_back(env);
  for (const char* c : {"libcupti.so.13", "libcupti.so", "/usr/local/cuda/lib64/libcupti.so.13", "/usr/local/cuda/lib/libcupti.so.13",
                        "/usr/local/cuda/extras/CUPTI/lib64/libcupti.so.13",
                        "/usr/local/cuda/targets/x86_64-linux/lib/libcupti.so.13"})
    candidates.push_back(c);
  for (const std::string& c : candidates) {
    a.library = dlopen(c.c_str(), RTLD_NOW | RTLD_GLOBAL);
    if (a.library) break;
    tried.push_back(c);
  }
  if (!a.library) {
    std::string list;
    for (const std::string& t : tried) list += (list.empty() ? "" : ", ") + t;
    fail("--timeline needs CUPTI (libcupti, part of the CUDA toolkit): not found as ", list,
                "; set STREHL_CUPTI to the library's path");
  }
  auto sym = [&](const char* name) {
    void* p = dlsym(a.library, name);
    STREHL_REQUIRE(p, "CUPTI: ", name, " is missing from the loaded libcupti");
    return p;
  };
  a.enable = reinterpret_cast<decltype(a.enable)>(sym("cuptiActivityEnable"));
  a.disable = reinterpret_cast<decltype(a.disable)>(sym("cuptiActivityDisable"));
  a.register_callbacks = reinterpret_cast<decltype(a.register_callbacks)>(sym("cuptiActivityRegisterCallbacks"));
  a.flush_all = reinterpret_cast<decltype(a.flush_all)>(sym("cuptiActivityFlushAll"));
  a.next_record = reinterpret_cast<decltype(a.next_record)>(sym("cuptiActivityGetNextRecord"));
  a.result_string = reinterpret_cast<decltype(a.result_string)>(sym("cuptiGetResultString"));
  Dl_info info{};
  a.path = dladdr(reinterpret_cast<void*>(a.enable), &info) && info.dli_fname ? info.dli_fname : candidates.front();
}

std::string demangled(const char* name) {
  if (!name) return "?";
  int status = 0;
  char* d = abi::__cxa_demangle(name, nullptr, nullptr, &status);
  std::string out = status == 0 && d ? d : name;
  std::free(d);
  return out;
}

// What the buffers' records become (CUPTI calls the completion callback on its own thread too).
struct Collected {
  std::mutex mutex;
  std::vector<TimelineSpan> spans;
  std::map<uint32_t, std::pair<std::string, uint64_t>> open_ranges;  // marker id -> name, start
};

Collected& collected() {
  static Collected c;
  return c;
}

constexpr size_t kBufferBytes = 8 << 20;

void CUPTIAPI buffer_requested(uint8_t** buffer, size_t* size, size_t* max_records) {
  *buffer = static_cast<uint8_t*>(std::aligned_alloc(8, kBufferBytes));
  *size = kBufferBytes;
  *max_records = 0;
}

std::string stream_track(uint32_t stream) { return "stream " + std::to_string(stream); }

void CUPTIAPI buffer_completed(CUcontext, uint32_t, uint8_t* buffer, size_t, size_t valid) {
  Collected& c = collected();
  std::lock_guard<std::mutex> lock(c.mutex);
  CUpti_Activity* record = nullptr;
  while (api().next_record(buffer, valid, &record) == CUPTI_SUCCESS) {
    switch (record->kind) {
      case CUPTI_ACTIVITY_KIND_CONCURRENT_KERNEL:
      case CUPTI_ACTIVITY_KIND_KERNEL: {
        const auto* k = reinterpret_cast<const CUpti_ActivityKernel10*>(record);
        c.spans.push_back({demangled(k->name), stream_track(k->streamId), SpanKind::kernel, int64_t(k->start), int64_t(k->end),
                           k->graphId, k->graphId ? k->correlationId : 0u});
        break;
      }
      case CUPTI_ACTIVITY_KIND_MEMCPY: {
        const auto* m = reinterpret_cast<const CUpti_ActivityMemcpy6*>(record);
        c.spans.push_back({"memcpy " + std::to_string(m->bytes) + " B", stream_track(m->streamId), SpanKind::memcpy,
                           int64_t(m->start), int64_t(m->end), m->graphId, m->graphId ? m->correlationId : 0u});
        break;
      }
      case CUPTI_ACTIVITY_KIND_MEMSET: {
        const auto* m = reinterpret_cast<const CUpti_ActivityMemset4*>(record);
        c.spans.push_back({"memset " + std::to_string(m->bytes) + " B", stream_track(m->streamId), SpanKind::memset,
                           int64_t(m->start), int64_t(m->end), m->graphId, m->graphId ? m->correlationId : 0u});
        break;
      }
      case CUPTI_ACTIVITY_KIND_MARKER: {
        const auto* m = reinterpret_cast<const CUpti_ActivityMarker2*>(record);
        if (m->flags & CUPTI_ACTIVITY_FLAG_MARKER_START) {
          c.open_ranges[m->id] = {m->name ? m->name : "range", m->timestamp};
        } else if (m->flags & CUPTI_ACTIVITY_FLAG_MARKER_END) {
          auto it = c.open_ranges.find(m->id);
          if (it == c.open_ranges.end()) break;  // opened before start()
          c.spans.push_back({it->second.first, "host", SpanKind::range, int64_t(it->second.second), int64_t(m->timestamp)});
          c.open_ranges.erase(it);
        }
        break;
      }
      default:
        break;
    }
  }
  std::free(buffer);
}

constexpr CUpti_ActivityKind kKinds[] = {CUPTI_ACTIVITY_KIND_CONCURRENT_KERNEL, CUPTI_ACTIVITY_KIND_MEMCPY,
                                         CUPTI_ACTIVITY_KIND_MEMSET, CUPTI_ACTIVITY_KIND_MARKER};

}  // namespace

CuptiTracer::CuptiTracer() {
  load_cupti();
  // NVTX loads its injection library at its first call: CUPTI then receives the ranges.
  setenv("NVTX_INJECTION64_PATH", api().path.c_str(), 0);
  static bool registered = false;
  if (!registered) check(api().register_callbacks(buffer_requested, buffer_completed), "registering the buffer callbacks");
  registered = true;
}

CuptiTracer::~CuptiTracer() {
  if (!running_) return;
  for (CUpti_ActivityKind k : kKinds) api().disable(k);
  api().flush_all(CUPTI_ACTIVITY_FLAG_FLUSH_FORCED);
}

void CuptiTracer::start() {
  STREHL_REQUIRE(!running_, "CuptiTracer::start() while it runs");
  STREHL_CUDA_CHECK(cudaDeviceSynchronize());
  {
    Collected& c = collected();
    std::lock_guard<std::mutex> lock(c.mutex);
    c.spans.clear();
    c.open_ranges.clear();
  }
  for (CUpti_ActivityKind k : kKinds) check(api().enable(k), "enabling an activity kind");
  running_ = true;
}

std::vector<TimelineSpan> CuptiTracer::stop() {
  STREHL_REQUIRE(running_, "CuptiTracer::stop() without start()");
  STREHL_CUDA_CHECK(cudaDeviceSynchronize());
  for (CUpti_ActivityKind k : kKinds) check(api().disable(k), "disabling an activity kind");
  check(api().flush_all(CUPTI_ACTIVITY_FLAG_FLUSH_FORCED), "flushing the activity buffers");
  running_ = false;
  Collected& c = collected();
  std::lock_guard<std::mutex> lock(c.mutex);
  std::vector<TimelineSpan> spans = std::move(c.spans);
  c.spans.clear();
  std::stable_sort(spans.begin(), spans.end(), [](const TimelineSpan& a, const TimelineSpan& b) { return a.start_ns < b.start_ns; });
  return spans;
}

const std::string& CuptiTracer::library() const { return api().path; }

}  // namespace strehl

#else  // no CUDA, or no CUPTI headers

namespace strehl {

CuptiTracer::CuptiTracer() {
  fail("--timeline records the GPU's work through CUPTI, and this build has no CUDA (or no CUPTI headers): "
       "run it with a CUDA build on a GPU");
}
CuptiTracer::~CuptiTracer() = default;
void CuptiTracer::start() {}
std::vector<TimelineSpan> CuptiTracer::stop() { return {}; }
const std::string& CuptiTracer::library() const {
  static const std::string none;
  return none;
}

}  // namespace strehl

#endif
