// The timeline of bench --timeline: its summary against hand-worked spans, the Chrome trace it writes,
// the refusal without CUDA, and (GPU) CUPTI's kernel records.
#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include "engine/core/buffer.h"
#include "engine/core/cuda_graph.h"
#include "engine/core/cupti_tracer.h"
#include "engine/core/error.h"
#include "engine/core/timeline.h"
#include "kernels/launch.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

namespace fs = std::filesystem;

// Two streams and a host range, in us (x 1000 ns): A [0,10] [5,20] [30,40], B [15,35], host [0,50].
std::vector<TimelineSpan> hand_spans() {
  const int64_t us = 1000;
  return {{"k1", "stream 7", SpanKind::kernel, 0, 10 * us},      {"k2", "stream 7", SpanKind::kernel, 5 * us, 20 * us},
          {"k3", "stream 7", SpanKind::memcpy, 30 * us, 40 * us}, {"k1", "stream 9", SpanKind::kernel, 15 * us, 35 * us},
          {"frame \"1\"", "host", SpanKind::range, 0, 50 * us}};
}

TEST(Timeline, SummaryCountsBusyAndOverlapByHand) {
  const TimelineSummary s = summarize_timeline(hand_spans());
  EXPECT_DOUBLE_EQ(s.wall_us, 40);       // device spans only: 0 to 40
  EXPECT_DOUBLE_EQ(s.gpu_busy_us, 40);   // [0,20] u [15,35] u [30,40]
  EXPECT_DOUBLE_EQ(s.overlapped_us, 10); // [15,20] and [30,35]; A's own overlap [5,10] is one stream
  ASSERT_EQ(s.tracks.size(), 3u);
  EXPECT_EQ(s.tracks[0].track, "stream 7");
  EXPECT_EQ(s.tracks[0].spans, 3);
  EXPECT_DOUBLE_EQ(s.tracks[0].busy_us, 30);
  EXPECT_EQ(s.tracks[1].track, "stream 9");
  EXPECT_DOUBLE_EQ(s.tracks[1].busy_us, 20);
  EXPECT_EQ(s.tracks[2].track, "host");
  EXPECT_DOUBLE_EQ(s.tracks[2].busy_us, 50);
  ASSERT_EQ(s.kernels.size(), 3u);  // by total: k1 30, k2 15, k3 10
  EXPECT_EQ(s.kernels[0].name, "k1");
  EXPECT_EQ(s.kernels[0].count, 2);
  EXPECT_DOUBLE_EQ(s.kernels[0].total_us, 30);
  EXPECT_DOUBLE_EQ(s.kernels[0].max_us, 20);
  EXPECT_EQ(s.kernels[1].name, "k2");
  EXPECT_EQ(s.kernels[2].name, "k3");
  // Touching spans on two streams do not overlap.
  const TimelineSummary t = summarize_timeline({{"a", "stream 1", SpanKind::kernel, 0, 5}, {"b", "stream 2", SpanKind::kernel, 5, 9}});
  EXPECT_DOUBLE_EQ(t.overlapped_us, 0);
  EXPECT_DOUBLE_EQ(t.gpu_busy_us, 9e-3);
  EXPECT_THROW(summarize_timeline({{"bad", "stream 1", SpanKind::kernel, 9, 5}}), Error);
}

TEST(Timeline, GraphReplaysSplitIntoNodesBusyAndWaiting) {
  // Graph 5 replayed twice (launches 100 and 101), and one kernel launched alone.
  const std::vector<TimelineSpan> spans = {{"a", "stream 3", SpanKind::kernel, 0, 10000, 5, 100},
                                           {"b", "stream 3", SpanKind::kernel, 12000, 20000, 5, 100},
                                           {"c", "stream 3", SpanKind::memset, 14000, 16000, 5, 100},
                                           {"a", "stream 3", SpanKind::kernel, 30000, 40000, 5, 101},
                                           {"b", "stream 3", SpanKind::kernel, 46000, 50000, 5, 101},
                                           {"alone", "stream 3", SpanKind::kernel, 60000, 61000}};
  const TimelineSummary s = summarize_timeline(spans);
  ASSERT_EQ(s.graphs.size(), 1u);
  const TimelineGraph& g = s.graphs[0];
  EXPECT_EQ(g.graph, 5u);
  EXPECT_EQ(g.track, "stream 3");
  EXPECT_EQ(g.launches, 2);
  EXPECT_DOUBLE_EQ(g.nodes, 2.5);     // 3 and 2
  EXPECT_DOUBLE_EQ(g.span_us, 20);    // 20 and 20
  EXPECT_DOUBLE_EQ(g.busy_us, 16);    // 18 (c inside b) and 14
  EXPECT_NE(describe_timeline(s).find("2 replays of 2.5 nodes, 20.0 us first start to last end, 16.0 us of it busy, "
                                      "4.0 us waiting"), std::string::npos) << describe_timeline(s);
}

TEST(Timeline, WritesAChromeTraceAndTables) {
  const fs::path dir = fs::temp_directory_path() / ("strehl_timeline_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::vector<TimelineSpan> spans = hand_spans();
  write_timeline(dir.string(), spans, summarize_timeline(spans));
  const std::string trace = testing::read_text((dir / "timeline.json").string());
  EXPECT_NE(trace.find("\"thread_name\""), std::string::npos);
  EXPECT_NE(trace.find("\"stream 9\""), std::string::npos);
  EXPECT_NE(trace.find("\"frame \\\"1\\\"\""), std::string::npos);  // the quote escaped
  EXPECT_NE(trace.find("\"ts\": 15, \"dur\": 20"), std::string::npos);  // k1 on stream 9, in us from the first span
  // Three thread names and five spans, read back by a JSON parser where there is one.
  const std::string check = "python3 -c \"import json,sys; d=json.load(open(sys.argv[1]))['traceEvents']; "
                            "sys.exit(0 if len(d) == 8 and sum(e['ph'] == 'X' for e in d) == 5 else 1)\" " +
                            (dir / "timeline.json").string() + " 2>/dev/null";
  if (std::system("python3 -c 'import json' 2>/dev/null") == 0) EXPECT_EQ(std::system(check.c_str()), 0) << trace;
  const std::string tracks = testing::read_text((dir / "timeline_tracks.csv").string());
  EXPECT_NE(tracks.find("stream 7,3,30,40"), std::string::npos) << tracks;
  EXPECT_NE(tracks.find("gpu (two or more streams),,10,40"), std::string::npos) << tracks;
  EXPECT_EQ(testing::read_text((dir / "timeline_graphs.csv").string()), "graph,track,launches,nodes,span_us,busy_us,idle_us\n");
  const std::string kernels = testing::read_text((dir / "timeline_kernels.csv").string());
  EXPECT_NE(kernels.find("k1,2,30,15,20,0.75"), std::string::npos) << kernels;
  EXPECT_NE(describe_timeline(summarize_timeline(spans)).find("GPU busy 40.0 us (100.0%)"), std::string::npos);
  fs::remove_all(dir);
}

// Template kernel names hold commas (the H100 recordings of session 35 broke a plain-split reader):
// such a name is one quoted CSV field, and timeline_breakdown.py reads the tables back.
TEST(Timeline, KernelNamesWithCommasStayOneCsvField) {
  const fs::path dir = fs::temp_directory_path() / ("strehl_timeline_commas_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::vector<TimelineSpan> spans = {{"void f<float, int>(\"x\")", "stream 2", SpanKind::kernel, 0, 4000},
                                           {"g", "stream 2", SpanKind::kernel, 4000, 5000, 4, 11}};
  write_timeline(dir.string(), spans, summarize_timeline(spans));
  EXPECT_NE(testing::read_text((dir / "timeline.json").string()).find("\"args\": {\"graph\": 4, \"launch\": 11}"), std::string::npos);
  const std::string kernels = testing::read_text((dir / "timeline_kernels.csv").string());
  EXPECT_NE(kernels.find("\"void f<float, int>(\"\"x\"\")\",1,4,4,4,0.8\n"), std::string::npos) << kernels;
  if (std::system("python3 -c 'import csv' 2>/dev/null") == 0) {
    const std::string script = std::string(STREHL_SOURCE_DIR) + "/profiling/timeline_breakdown.py";
    const auto r = testing::run_command("python3 " + script + " " + dir.string() + " --frames 2");
    EXPECT_EQ(r.code, 0) << r.output;
    EXPECT_NE(r.output.find("| **all** | **2.5** | 1.0 | |"), std::string::npos) << r.output;  // 5 us, 2 kernels, 2 frames
    // The graph node's 1 us, attributed to its graph through the trace's ids
    EXPECT_NE(r.output.find("Graph 4, device time by kernel class per replay (1 replays)"), std::string::npos) << r.output;
    EXPECT_NE(r.output.find("| other small kernels | 1.0 |"), std::string::npos) << r.output;
  }
  fs::remove_all(dir);
}

#ifndef STREHL_WITH_CUDA
TEST(Timeline, CpuBuildRefusesTheTracerWithAClearError) {
  EXPECT_THROW(CuptiTracer(), Error);
  const auto r = testing::run_strehl("bench sac " + std::string(STREHL_SOURCE_DIR) + "/configs/small.yaml --timeline " +
                                     (fs::temp_directory_path() / "strehl_timeline_cli").string());
  EXPECT_NE(r.code, 0);
  EXPECT_LT(r.code, 128) << r.output;
  EXPECT_NE(r.output.find("CUPTI"), std::string::npos) << r.output;
  EXPECT_EQ(r.output.find("bench sac: networks"), std::string::npos) << "refused before the benchmark ran:\n" << r.output;
}
#endif

// (a device lambda cannot sit in a TEST body: nvcc wants its enclosing function public)
void add_one(const Context& ctx, float* p, int64_t n) {
  for_each(ctx, n, [=] STREHL_HD(int64_t i) { p[i] += 1.f; });
}

TEST(TimelineGpu, TracerRecordsEveryKernelOnItsStream) {
  STREHL_GPU_OR_SKIP(gpu);
  CuptiTracer tracer;
  auto buffer = Buffer<float>::zeros(*gpu, {1 << 20});
  float* p = buffer.data();
  tracer.start();
  for (int k = 0; k < 3; ++k) add_one(*gpu, p, int64_t(1) << 20);
  const std::vector<TimelineSpan> spans = tracer.stop();
  int kernels = 0;
  std::string track;
  for (const TimelineSpan& s : spans) {
    if (s.kind != SpanKind::kernel) continue;
    ++kernels;
    EXPECT_GT(s.end_ns, s.start_ns) << s.name;
    if (track.empty()) track = s.track;
    EXPECT_EQ(s.track, track) << "one stream: " << s.name;
  }
  EXPECT_EQ(kernels, 3);
  EXPECT_EQ(track.rfind("stream ", 0), 0u) << track;
  const TimelineSummary summary = summarize_timeline(spans);
  EXPECT_GT(summary.gpu_busy_us, 0);
  EXPECT_LE(summary.gpu_busy_us, summary.wall_us + 1e-9);
  std::printf("%s", describe_timeline(summary, 3).c_str());
  // A second recording starts empty.
  tracer.start();
  EXPECT_TRUE(tracer.stop().empty());
  EXPECT_EQ(buffer.download()[0], 3.f);
  // The same three kernels as a CUDA graph (a direct run, then the capture), replayed twice while recorded:
  // one graph, two launches of three nodes each.
  CudaGraph graph(*gpu);
  const auto body = [&] {
    for (int k = 0; k < 3; ++k) add_one(*gpu, p, int64_t(1) << 20);
  };
  graph.run({}, body);
  graph.run({}, body);
  if (!graph.captured()) GTEST_SKIP() << "graphs disabled in this build";
  tracer.start();
  graph.run({}, body);
  graph.run({}, body);
  const TimelineSummary replays = summarize_timeline(tracer.stop());
  ASSERT_EQ(replays.graphs.size(), 1u);
  EXPECT_EQ(replays.graphs[0].launches, 2);
  EXPECT_DOUBLE_EQ(replays.graphs[0].nodes, 3);
  EXPECT_GT(replays.graphs[0].busy_us, 0);
  EXPECT_LE(replays.graphs[0].busy_us, replays.graphs[0].span_us);
  std::printf("%s", describe_timeline(replays, 1).c_str());
}

}  // namespace
}  // namespace strehl
