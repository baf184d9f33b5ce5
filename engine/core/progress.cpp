// Progress: rate limiting, the rate estimate (an average over printed windows, smoothed so one slow
// window, say a CUDA graph capture, does not swing the ETA) and terminal versus log output.
#include "engine/core/progress.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>

namespace strehl {
namespace {

constexpr double kMinInterval = 0.5;  // seconds between lines: at most two a second
constexpr double kSmoothing = 0.5;    // weight of the newest window in the rate estimate

double steady_seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

bool guess_terminal(const std::ostream& out) {
  if (&out == &std::cerr || &out == &std::clog) return ::isatty(2) == 1;
  if (&out == &std::cout) return ::isatty(1) == 1;
  return false;
}

// "5s", "8.1s" (with tenths), "3m07s", "2h05m".
std::string duration_text(double seconds, bool tenths) {
  char buf[32];
  if (seconds < 60) {
    std::snprintf(buf, sizeof(buf), tenths ? "%.1fs" : "%.0fs", seconds);
  } else if (seconds < 3600) {
    const long s = std::lround(seconds);
    std::snprintf(buf, sizeof(buf), "%ldm%02lds", s / 60, s % 60);
  } else {
    const long m = std::lround(seconds / 60);
    std::snprintf(buf, sizeof(buf), "%ldh%02ldm", m / 60, m % 60);
  }
  return buf;
}

std::string rate_text(double rate) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), rate >= 100 ? "%.0f" : rate >= 10 ? "%.1f" : "%.2f", rate);
  return buf;
}

}  // namespace

Progress::Progress(std::string label, int64_t total, std::ostream& out, Clock now)
    : label_(std::move(label)), total_(total), out_(out), now_(now ? std::move(now) : Clock(steady_seconds)),
      terminal_(guess_terminal(out)) {
  start_ = now_();
  last_print_time_ = start_;
}

Progress::~Progress() {
  if (terminal_ && open_line_length_ > 0 && !finished_) out_ << '\n' << std::flush;
}

void Progress::update(int64_t done, const std::string& extra) {
  if (finished_) return;
  done_ = done;
  extra_ = extra;
  const double t = now_();
  const double window = t - last_print_time_;
  if (window < kMinInterval) return;

  const double window_rate = double(done - last_print_done_) / window;
  rate_ = rate_ > 0 ? kSmoothing * window_rate + (1 - kSmoothing) * rate_ : window_rate;
  last_print_time_ = t;
  last_print_done_ = done;

  std::string line = label_ + "  " + std::to_string(done);
  if (total_ > 0) line += "/" + std::to_string(total_);
  line += " " + unit_;
  if (total_ > 0) line += "  " + std::to_string(done * 100 / total_) + "%";
  line += "  " + rate_text(rate_) + " " + unit_ + "/s";
  if (total_ > 0 && rate_ > 0) {
    const double remaining = double(std::max<int64_t>(total_ - done, 0));
    line += "  ETA " + duration_text(remaining / rate_, false);
  }
  if (!extra.empty()) line += "  " + extra;
  emit(line);
}

void Progress::finish() {
  if (finished_) return;
  finished_ = true;
  const double elapsed = now_() - start_;
  std::string line = label_ + "  " + std::to_string(done_);
  if (total_ > 0) line += "/" + std::to_string(total_);
  line += " " + unit_ + "  done in " + duration_text(elapsed, true);
  if (elapsed > 0) line += "  " + rate_text(double(done_) / elapsed) + " " + unit_ + "/s mean";
  if (!extra_.empty()) line += "  " + extra_;
  emit(line);
  if (terminal_) out_ << '\n' << std::flush;
}

void Progress::emit(const std::string& text) {
  if (!terminal_) {
    out_ << text << '\n' << std::flush;
    return;
  }
  // Redraw in place; blanks clear what is left of a longer previous line.
  out_ << '\r' << text;
  if (text.size() < open_line_length_) out_ << std::string(open_line_length_ - text.size(), ' ');
  out_ << std::flush;
  open_line_length_ = text.size();
}

}  // namespace strehl
