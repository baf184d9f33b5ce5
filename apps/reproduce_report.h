// The report of `strehl reproduce`: DIR/report.md (per experiment the commands, our numbers as a
// markdown table, the paper's claim, a verdict computed from the numbers, the figure), DIR/summary.csv
// (every number and verdict of the report, machine-readable), DIR/tables/*.csv (what each figure plots)
// and DIR/figures/*.png (profiling/plots/*.py through draw_plot; a missing matplotlib costs the PNG only).
// Written from the steps' CSVs after the run, also when steps failed: what is missing is marked.
#pragma once
#include <string>
#include <vector>

#include "apps/reproduce_plan.h"

namespace strehl::cli {

struct StepOutcome {
  enum class State { not_run, done_now, done_before, failed, blocked };
  State state = State::not_run;
  int exit_code = 0;
  double seconds = 0;
  std::string detail;  // failed: the last log lines; blocked: the step it waited for
};

struct ReportInput {
  std::string dir;
  const PlanValues* values = nullptr;
  const std::vector<Step>* plan = nullptr;
  const std::vector<StepOutcome>* outcomes = nullptr;  // one per plan step
  double seconds = 0;                                  // this invocation's wall time
  bool plots = true;
};

// Returns the verdict per experiment (index 1..8; "not run" where there are no numbers).
std::vector<std::string> write_report(const ReportInput& in);

}  // namespace strehl::cli
