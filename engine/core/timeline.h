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
  // Device work replayed from a CUDA graph: the graph's id, and the launch (CUPTI's correlation id of
  // the cudaGraphLaunch, shared by every node of one replay). 0 for work launched one by one.
  uint32_t graph = 0, launch = 0;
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

// One CUDA graph's replays: per replay, its first node's start to its last node's end, and the part of
// that with a node running; the rest is the GPU waiting between dependent nodes (launch latency).
struct TimelineGraph {
  uint32_t graph = 0;
  std::string track;     // the stream of its first replay
  int64_t launches = 0;
  double nodes = 0;      // device spans per replay (mean)
  double span_us = 0;    // first start to last end (mean)
  double busy_us = 0;    // the union of its nodes (mean)
};

struct TimelineSummary {
  double wall_us = 0;             // first start to last end of the device spans
  double gpu_busy_us = 0;         // the union of every device span (any stream busy)
  double overlapped_us = 0;       // time with two or more streams busy at once
  std::vector<TimelineTrack> tracks;    // device tracks, then host; by name within each
  std::vector<TimelineKernel> kernels;  // device work by name, largest total first
  std::vector<TimelineGraph> graphs;    // by graph id
};

TimelineSummary summarize_timeline(const std::vector<TimelineSpan>& spans);

// Chrome trace event format: one complete event ("ph": "X") a span, times in us from the first span,
// one thread a track. Throws strehl::Error naming the file if it cannot be written.
void write_chrome_trace(const std::string& path, const std::vector<TimelineSpan>& spans);
// dir/timeline_tracks.csv, dir/timeline_kernels.csv and dir/timeline_graphs.csv (the summary's
// tables) and dir/timeline.json (the trace).
void write_timeline(const std::string& dir, const std::vector<TimelineSpan>& spans, const TimelineSummary& summary);
// A few lines for a terminal: wall, GPU busy, overlap, the tracks, the graphs and the top `kernels` kernels.
std::string describe_timeline(const TimelineSummary& summary, int kernels = 8);

}  // namespace strehl
