// A progress line for long runs: count, percentage, rate, ETA and a caller's extra text (say the
// long-exposure Strehl), at most two lines a second, redrawn in place on a terminal.
#pragma once
#include <cstdint>
#include <functional>
#include <iostream>
#include <string>
#include <utility>

namespace strehl {

class Progress {
 public:
  using Clock = std::function<double()>;  // seconds on any monotonic scale

  // `now` defaults to std::chrono::steady_clock; tests inject a fake one. total <= 0: unknown total
  // (no percentage, no ETA).
  Progress(std::string label, int64_t total, std::ostream& out = std::cerr, Clock now = {});
  ~Progress();  // ends an open terminal line; prints no summary (finish() does)
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  void set_unit(std::string unit) { unit_ = std::move(unit); }  // "frames" unless set
  // Carriage-return redraws on a terminal, whole lines otherwise (logs stay readable). Guessed from
  // isatty for std::cerr / std::clog / std::cout, false for any other stream; this overrides it.
  void set_terminal(bool terminal) { terminal_ = terminal; }

  // Records `done` units; prints when 0.5 s have passed since the last line.
  void update(int64_t done, const std::string& extra = "");
  // Prints the summary line (total time, mean rate, last extra). Later calls do nothing.
  void finish();

 private:
  void emit(const std::string& text);

  std::string label_;
  int64_t total_;
  std::ostream& out_;
  Clock now_;
  std::string unit_ = "frames";
  bool terminal_ = false;
  bool finished_ = false;
  double start_ = 0;
  double last_print_time_ = 0;
  int64_t last_print_done_ = 0;
  double rate_ = 0;  // units per second, smoothed over printed windows; 0 until known
  int64_t done_ = 0;
  std::string extra_;
  size_t open_line_length_ = 0;  // length of the line a carriage return will overwrite
};

}  // namespace strehl
