// The plan of `strehl reproduce`: the paper's experiments 1-8 (SPEC.md section 6) as an ordered list of
// steps, each one strehl subcommand with its output folder, built from one table of parameters with a
// column per size: full (the paper's counts), quick (under 30 minutes on one H100) and smoke (the small
// system on the CPU, for CI).
#pragma once
#include <map>
#include <string>
#include <utility>
#include <vector>

namespace strehl::cli {

// One parameter of the plan: its value in each size and what it means (the table in reproduce_plan.cpp).
struct PlanParameter {
  const char* key;
  const char* full;
  const char* quick;
  const char* smoke;
  const char* meaning;
};
const std::vector<PlanParameter>& plan_parameters();

// The values of one size, by key, after any --param KEY=VALUE overrides (an unknown key is an error
// that lists the keys).
struct PlanValues {
  std::string size;  // full | quick | smoke
  std::map<std::string, std::string> values;

  const std::string& text(const std::string& key) const;
  long long integer(const std::string& key) const;
  double number(const std::string& key) const;
  std::vector<std::string> list(const std::string& key) const;  // comma-separated; "" or "-" = none
  std::vector<long long> integers(const std::string& key) const;
  std::vector<double> numbers(const std::string& key) const;
  bool small_system() const { return text("system") == "small"; }
  std::string describe() const;  // "key = value" lines in table order: what DIR/parameters.txt holds
};
PlanValues plan_values(const std::string& size, const std::vector<std::string>& overrides);

// A paper case, "m9_r12": guide-star magnitude and r0 in cm (8, 12, 16).
struct PaperCase {
  int magnitude = 9;
  int r0_cm = 12;
  std::string name() const { return "m" + std::to_string(magnitude) + "_r" + std::to_string(r0_cm); }
  double r0_m() const { return r0_cm / 100.0; }
};
PaperCase parse_case(const std::string& text);
// The best (g_nl, g_lin) of linear + U-Net per case on our H100 scans (profiling/results/
// unet_experiments_h100.md, the gains of profiling/rl_experiments.sh): the integrator the RL runs join.
struct CaseGains {
  double nl = 0.5, lin = 0.4;
};
CaseGains best_gains(const PaperCase& c);

struct Step {
  Step() = default;
  Step(std::string name_, int experiment_, std::string what_)
      : name(std::move(name_)), experiment(experiment_), what(std::move(what_)) {}
  std::string name;               // folder under DIR (its --out) and logs/<name>.log
  int experiment = 0;             // 1..8; 0: a U-Net that experiments need
  std::string what;               // for the progress line, e.g. "train-rl M=9 r0=0.12 (3 seeds + baseline)"
  std::vector<std::string> args;  // the strehl subcommand and its arguments
  std::vector<std::string> needs; // names of the steps whose outputs it reads
  std::string clear_after;        // a dataset folder whose .npy shards are deleted once this step succeeded
  double estimate_s = 0;          // guessed seconds on one H100 (the ETA before any step has run; --dry-run)
};

struct PlanSetting {
  std::string dir;      // --out of reproduce
  std::string configs;  // the configs/ folder
  std::string device;   // "" or auto | cpu | cuda, passed to every step
};
std::vector<Step> build_plan(const PlanValues& values, const PlanSetting& setting);

// One experiment-7 change of conditions: (a) wind direction, (b) wind speed, (c) r0 0.16, (d) r0 0.08.
struct ChangeCase {
  std::string label, kind, description;
  std::vector<std::string> sets;
};
const std::vector<ChangeCase>& change_cases();

// 42s, 3m07s, 2h05m: how the plan, the progress line and the report write a duration.
std::string duration_text(double seconds);

}  // namespace strehl::cli
