// `--timeline DIR` of the bench subcommands: a CUPTI timeline (engine/core/cupti_tracer.h) of a few
// extra runs after the timed ones, so the tracing costs the timed figures nothing. DIR gets
// timeline.json (Chrome trace: ui.perfetto.dev or chrome://tracing), timeline_tracks.csv,
// timeline_kernels.csv and timeline_graphs.csv; the summary is printed.
#pragma once
#include <functional>
#include <memory>
#include <string>

#include "engine/core/context.h"
#include "engine/core/cupti_tracer.h"

namespace CLI {
class App;
}

namespace strehl::cli {

void add_timeline_option(CLI::App* cmd, std::string& dir);

class BenchTimeline {
 public:
  // With a directory, loads CUPTI now: before the benchmark's first NVTX range, so that the host
  // ranges are recorded too (and refuses where there is no GPU). Without one, record() does nothing.
  explicit BenchTimeline(const std::string& dir);
  // Records `work` on ctx's device (the tracer synchronises it before and after) and writes the files.
  void record(const Context& ctx, const std::string& what, const std::function<void()>& work);

 private:
  std::string dir_;
  std::unique_ptr<CuptiTracer> tracer_;
};

}  // namespace strehl::cli
