#include "apps/bench_timeline.h"

#include <CLI/CLI.hpp>
#include <cstdio>
#include <filesystem>

#include "engine/core/device.h"
#include "engine/core/error.h"

namespace strehl::cli {

void add_timeline_option(CLI::App* cmd, std::string& dir) {
  cmd->add_option("--timeline", dir,
                  "directory for a CUPTI timeline of a few more runs after the timed ones (GPU): timeline.json "
                  "(Chrome trace, for ui.perfetto.dev), timeline_tracks.csv, timeline_kernels.csv, timeline_graphs.csv");
}

BenchTimeline::BenchTimeline(const std::string& dir) : dir_(dir) {
  if (dir_.empty()) return;
  STREHL_REQUIRE(cuda_device_present(), "--timeline ", dir_, ": it records GPU work through CUPTI, and there is no CUDA GPU here");
  // The directory now, so that a bad one is refused before the benchmark runs.
  std::error_code ec;
  if (std::filesystem::exists(dir_) && !std::filesystem::is_directory(dir_))
    fail("--timeline ", dir_, ": exists and is not a directory");
  std::filesystem::create_directories(dir_, ec);
  if (ec) fail("--timeline ", dir_, ": cannot create the directory (", ec.message(), ")");
  tracer_ = std::make_unique<CuptiTracer>();
}

void BenchTimeline::record(const Context& ctx, const std::string& what, const std::function<void()>& work) {
  if (!tracer_) return;
  STREHL_REQUIRE(ctx.on_gpu(), "--timeline ", dir_, ": the benchmark ran on the CPU (--device cpu?), which CUPTI does not see");
  tracer_->start();
  work();
  const std::vector<TimelineSpan> spans = tracer_->stop();
  const TimelineSummary summary = summarize_timeline(spans);
  write_timeline(dir_, spans, summary);
  std::printf("  timeline of %s (%zu spans; CUPTI %s), written to %s/timeline.json\n%s", what.c_str(), spans.size(),
              tracer_->library().c_str(), dir_.c_str(), describe_timeline(summary).c_str());
}

}  // namespace strehl::cli
