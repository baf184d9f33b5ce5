#include "engine/core/timeline.h"

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <map>
#include <utility>

#include "engine/core/csv_writer.h"
#include "engine/core/error.h"
#include "engine/core/json_writer.h"

namespace strehl {
namespace {

using Interval = std::pair<int64_t, int64_t>;

// The union of intervals as disjoint sorted intervals.
std::vector<Interval> merged(std::vector<Interval> v) {
  std::sort(v.begin(), v.end());
  std::vector<Interval> out;
  for (const Interval& i : v) {
    if (!out.empty() && i.first <= out.back().second)
      out.back().second = std::max(out.back().second, i.second);
    else
      out.push_back(i);
  }
  return out;
}

int64_t length(const std::vector<Interval>& v) {
  int64_t n = 0;
  for (const Interval& i : v) n += i.second - i.first;
  return n;
}

const char* kind_name(SpanKind k) {
  switch (k) {
    case SpanKind::kernel: return "kernel";
    case SpanKind::memcpy: return "memcpy";
    case SpanKind::memset: return "memset";
    case SpanKind::range: return "range";
  }
  return "?";
}

}  // namespace

TimelineSummary summarize_timeline(const std::vector<TimelineSpan>& spans) {
  TimelineSummary s;
  std::map<std::string, std::vector<Interval>> device, host;
  std::map<std::string, TimelineKernel> kernels;
  for (const TimelineSpan& sp : spans) {
    STREHL_REQUIRE(sp.end_ns >= sp.start_ns, "timeline: span '", sp.name, "' ends before it starts");
    (sp.kind == SpanKind::range ? host : device)[sp.track].push_back({sp.start_ns, sp.end_ns});
    if (sp.kind == SpanKind::range) continue;
    TimelineKernel& k = kernels[sp.name];
    k.name = sp.name;
    ++k.count;
    k.total_us += sp.us();
    k.max_us = std::max(k.max_us, sp.us());
  }
  // A sweep over the device tracks' unions: busy where one or more is busy, overlapped where two or more.
  std::vector<std::pair<int64_t, int>> edges;
  int64_t first = INT64_MAX, last = INT64_MIN;
  for (auto& [track, intervals] : device) {
    const std::vector<Interval> u = merged(intervals);
    s.tracks.push_back({track, int64_t(intervals.size()), length(u) * 1e-3});
    for (const Interval& i : u) {
      edges.push_back({i.first, +1});
      edges.push_back({i.second, -1});
      first = std::min(first, i.first);
      last = std::max(last, i.second);
    }
  }
  std::sort(edges.begin(), edges.end());  // at equal times the ends (-1) come first
  int busy = 0;
  int64_t busy_ns = 0, overlap_ns = 0;
  for (size_t e = 0; e < edges.size(); ++e) {
    busy += edges[e].second;
    if (e + 1 < edges.size()) {
      const int64_t dt = edges[e + 1].first - edges[e].first;
      if (busy >= 1) busy_ns += dt;
      if (busy >= 2) overlap_ns += dt;
    }
  }
  s.wall_us = edges.empty() ? 0 : (last - first) * 1e-3;
  s.gpu_busy_us = busy_ns * 1e-3;
  s.overlapped_us = overlap_ns * 1e-3;
  for (auto& [track, intervals] : host) s.tracks.push_back({track, int64_t(intervals.size()), length(merged(intervals)) * 1e-3});
  // Graph replays: the nodes of one launch, then the means over each graph's launches.
  std::map<std::pair<uint32_t, uint32_t>, std::vector<const TimelineSpan*>> replays;  // (graph, launch) -> nodes
  for (const TimelineSpan& sp : spans)
    if (sp.kind != SpanKind::range && sp.graph != 0) replays[{sp.graph, sp.launch}].push_back(&sp);
  std::map<uint32_t, TimelineGraph> graphs;
  for (const auto& [key, nodes] : replays) {
    TimelineGraph& g = graphs[key.first];
    if (g.launches == 0) g.graph = key.first, g.track = nodes.front()->track;
    std::vector<Interval> v;
    for (const TimelineSpan* n : nodes) v.push_back({n->start_ns, n->end_ns});
    const std::vector<Interval> u = merged(v);
    ++g.launches;
    g.nodes += double(nodes.size());
    g.span_us += (u.back().second - u.front().first) * 1e-3;
    g.busy_us += length(u) * 1e-3;
  }
  for (auto& [id, g] : graphs) {
    g.nodes /= double(g.launches);
    g.span_us /= double(g.launches);
    g.busy_us /= double(g.launches);
    s.graphs.push_back(g);
  }
  for (auto& [name, k] : kernels) s.kernels.push_back(k);
  std::stable_sort(s.kernels.begin(), s.kernels.end(),
                   [](const TimelineKernel& a, const TimelineKernel& b) { return a.total_us > b.total_us; });
  return s;
}

void write_chrome_trace(const std::string& path, const std::vector<TimelineSpan>& spans) {
  int64_t t0 = INT64_MAX;
  for (const TimelineSpan& sp : spans) t0 = std::min(t0, sp.start_ns);
  std::map<std::string, int> tids;  // host first (tid 0), then the streams in order of appearance
  tids["host"] = 0;
  for (const TimelineSpan& sp : spans)
    if (!tids.count(sp.track)) tids.emplace(sp.track, int(tids.size()));
  std::ofstream out(path);
  STREHL_REQUIRE(out.good(), "timeline: cannot write '", path, "'");
  out << "{\"displayTimeUnit\": \"ns\", \"traceEvents\": [\n";
  bool comma = false;
  for (const auto& [track, tid] : tids) {
    out << (comma ? ",\n" : "") << "{\"ph\": \"M\", \"name\": \"thread_name\", \"pid\": 1, \"tid\": " << tid
        << ", \"args\": {\"name\": " << json_quote(track) << "}}";
    comma = true;
  }
  for (const TimelineSpan& sp : spans)
    out << ",\n{\"ph\": \"X\", \"pid\": 1, \"tid\": " << tids[sp.track] << ", \"name\": " << json_quote(sp.name)
        << ", \"cat\": \"" << kind_name(sp.kind) << "\", \"ts\": " << json_number((sp.start_ns - t0) * 1e-3)
        << ", \"dur\": " << json_number(sp.us())
        << (sp.graph ? ", \"args\": {\"graph\": " + std::to_string(sp.graph) + ", \"launch\": " + std::to_string(sp.launch) + "}"
                     : std::string())
        << "}";  // (a graph node's replay, to attribute its kernels and shown by Perfetto)
  out << "\n]}\n";
  STREHL_REQUIRE(out.good(), "timeline: writing '", path, "' failed");
}

void write_timeline(const std::string& dir, const std::vector<TimelineSpan>& spans, const TimelineSummary& summary) {
  write_chrome_trace(dir + "/timeline.json", spans);
  CsvWriter tracks(dir + "/timeline_tracks.csv", {"track", "spans", "busy_us", "wall_us"});
  for (const TimelineTrack& t : summary.tracks)
    tracks.row({t.track, csv_value(static_cast<long long>(t.spans)), csv_value(t.busy_us), csv_value(summary.wall_us)});
  tracks.row({"gpu (any stream)", "", csv_value(summary.gpu_busy_us), csv_value(summary.wall_us)});
  tracks.row({"gpu (two or more streams)", "", csv_value(summary.overlapped_us), csv_value(summary.wall_us)});
  CsvWriter graphs(dir + "/timeline_graphs.csv", {"graph", "track", "launches", "nodes", "span_us", "busy_us", "idle_us"});
  for (const TimelineGraph& g : summary.graphs)
    graphs.row({csv_value(g.graph), g.track, csv_value(static_cast<long long>(g.launches)), csv_value(g.nodes), csv_value(g.span_us),
                csv_value(g.busy_us), csv_value(g.span_us - g.busy_us)});
  CsvWriter kernels(dir + "/timeline_kernels.csv", {"name", "count", "total_us", "mean_us", "max_us", "share_of_busy"});
  for (const TimelineKernel& k : summary.kernels)
    kernels.row({k.name, csv_value(static_cast<long long>(k.count)), csv_value(k.total_us), csv_value(k.total_us / k.count),
                 csv_value(k.max_us), csv_value(summary.gpu_busy_us > 0 ? k.total_us / summary.gpu_busy_us : 0.0)});
}

std::string describe_timeline(const TimelineSummary& s, int kernels) {
  char line[512];
  std::snprintf(line, sizeof line, "  timeline: %.1f us wall, GPU busy %.1f us (%.1f%%), two or more streams busy %.1f us\n",
                s.wall_us, s.gpu_busy_us, s.wall_us > 0 ? 100 * s.gpu_busy_us / s.wall_us : 0.0, s.overlapped_us);
  std::string out = line;
  for (const TimelineTrack& t : s.tracks) {
    std::snprintf(line, sizeof line, "    %-12s %6lld spans, busy %.1f us\n", t.track.c_str(), static_cast<long long>(t.spans),
                  t.busy_us);
    out += line;
  }
  for (const TimelineGraph& g : s.graphs) {
    std::snprintf(line, sizeof line,
                  "    graph %u on %s: %lld replays of %.4g nodes, %.1f us first start to last end, %.1f us of it busy, "
                  "%.1f us waiting between nodes\n",
                  g.graph, g.track.c_str(), static_cast<long long>(g.launches), g.nodes, g.span_us, g.busy_us, g.span_us - g.busy_us);
    out += line;
  }
  for (int i = 0; i < kernels && i < int(s.kernels.size()); ++i) {
    const TimelineKernel& k = s.kernels[i];
    std::snprintf(line, sizeof line, "    %8.1f us %5lld x  %.120s\n", k.total_us, static_cast<long long>(k.count), k.name.c_str());
    out += line;
  }
  return out;
}

}  // namespace strehl
