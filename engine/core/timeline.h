// A timeline of GPU work: spans on tracks (one per CUDA stream, plus the host's NVTX ranges), their
// summary (busy time per track, GPU busy time, time with several streams busy, the kernels by total
// time) and two ways out: a Chrome trace (JSON, opened by ui.perfetto.dev or chrome://tracing) and
// CSV tables. It stands in for an Nsight Systems timeline where nsys cannot make reports (the lent
// device machines); the spans come from CUPTI (engine/core/cupti_tracer.h).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace strehl {

enum class SpanKind { kernel, memcpy, memset, range };  // range: a host NVTX range

struct TimelineSpan {
  std::string name;
  std::string track;  // "stream 13", or "host" for ranges
  SpanKind kind = SpanKind::kernel;
  int64_t start_ns = 0, end_ns = 0;
  double us() const { return (end_ns - start_ns) * 1e-3; }
};

struct TimelineTrack {
  std::string track;
  int64_t spans = 0;
  double busy_us = 0;  // the union of the track's spans
};

struct TimelineKernel {
  std::string name;
  int64_t count = 0;
  double total_us = 0, max_us = 0;
};

struct TimelineSummary {
  double wall_us = 0;             // first start to last end of the device spans
  double gpu_busy_us = 0;         // the union of every device span (any stream busy)
  double overlapped_us = 0;       // time with two or more streams busy at once
  std::vector<TimelineTrack> tracks;    // device tracks, then host; by name within each
  std::vector<TimelineKernel> kernels;  // device work by name, largest total first
};

TimelineSummary summarize_timeline(const std::vector<TimelineSpan>& spans);

// Chrome trace event format: one complete event ("ph": "X") a span, times in us from the first span,
// one thread a track. Throws strehl::Error naming the file if it cannot be written.
void write_chrome_trace(const std::string& path, const std::vector<TimelineSpan>& spans);
// dir/timeline_tracks.csv and dir/timeline_kernels.csv (the summary's tables) and
// dir/timeline.json (the trace).
void write_timeline(const std::string& dir, const std::vector<TimelineSpan>& spans, const TimelineSummary& summary);
// A few lines for a terminal: wall, GPU busy, overlap, the tracks and the top `kernels` kernels.
std::string describe_timeline(const TimelineSummary& summary, int kernels = 8);

}  // namespace strehl
