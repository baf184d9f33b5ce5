// report.md and summary.csv of `strehl reproduce` from the CSVs its steps wrote. One function per
// experiment: read the step folders, tabulate, check the paper's claim where the numbers can, draw the
// figure. A verdict is "holds", "partly holds", "does not hold" or "not run" (no numbers).
#include "apps/reproduce_report.h"

#include <algorithm>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <map>
#include <set>
#include <sstream>

#include <yaml-cpp/yaml.h>

#include "apps/plot_script.h"
#include "engine/core/csv_writer.h"
#include "engine/core/error.h"

namespace strehl::cli {

namespace {

namespace fs = std::filesystem;

// ---- small CSV reader (the steps' files: no quoting, a header line) ----

struct CsvTable {
  std::vector<std::string> columns;
  std::vector<std::vector<std::string>> rows;

  int column(const std::string& name) const {
    auto it = std::find(columns.begin(), columns.end(), name);
    return it == columns.end() ? -1 : int(it - columns.begin());
  }
  std::string text(size_t row, const std::string& name) const {
    const int c = column(name);
    return c < 0 || size_t(c) >= rows[row].size() ? std::string() : rows[row][c];
  }
  double number(size_t row, const std::string& name) const {
    const std::string t = text(row, name);
    if (t.empty()) return NAN;
    try {
      return std::stod(t);
    } catch (const std::exception&) {
      return NAN;
    }
  }
  bool empty() const { return rows.empty(); }
};

std::vector<std::string> split_line(const std::string& line) {
  std::vector<std::string> out;
  std::string item;
  std::stringstream s(line);
  while (std::getline(s, item, ',')) out.push_back(item);
  if (!line.empty() && line.back() == ',') out.push_back("");
  return out;
}

CsvTable read_csv(const std::string& path) {
  CsvTable t;
  std::ifstream f(path);
  std::string line;
  if (!f || !std::getline(f, line)) return t;
  t.columns = split_line(line);
  while (std::getline(f, line))
    if (!line.empty()) t.rows.push_back(split_line(line));
  return t;
}

// ---- formatting ----

std::string fixed(double v, int digits = 3) {
  if (!std::isfinite(v)) return "-";
  char buf[48];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}
std::string general(double v) {
  if (!std::isfinite(v)) return "-";
  char buf[48];
  std::snprintf(buf, sizeof buf, "%.4g", v);
  return buf;
}
std::string mean_std(double m, double s, int digits = 3) {
  if (!std::isfinite(m)) return "(missing)";
  return fixed(m, digits) + (std::isfinite(s) ? " +- " + fixed(s, digits) : "");
}
std::string csv_text(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string q = "\"";
  for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
  return q + "\"";
}
std::string shell_word(const std::string& w) {
  if (!w.empty() && w.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-+=.,/:") ==
                        std::string::npos)
    return w;
  std::string q = "'";
  for (char c : w) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}
std::string r0_text(double r0) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%.2f", r0);
  return buf;
}
std::string size_text(double n) {
  char buf[32];
  if (n >= 1000 && std::fmod(n, 1000) == 0)
    std::snprintf(buf, sizeof buf, "%.0fk", n / 1000);
  else
    std::snprintf(buf, sizeof buf, "%.0f", n);
  return buf;
}

struct MeanStd {
  double mean = NAN, std = NAN;
  int count = 0;
};
MeanStd mean_std_of(const std::vector<double>& v) {
  MeanStd m;
  m.count = int(v.size());
  if (v.empty()) return m;
  m.mean = 0;
  for (double x : v) m.mean += x / v.size();
  m.std = 0;
  for (double x : v) m.std += (x - m.mean) * (x - m.mean) / (v.size() > 1 ? v.size() - 1 : 1);
  m.std = std::sqrt(m.std);
  return m;
}

// ---- a train-rl metrics.csv: LE Strehl per window and role, per agent ----

struct RlRun {
  std::vector<long long> frames;                                         // window ends, ascending
  std::map<std::string, std::map<long long, std::map<int, double>>> sr;  // role -> frame -> agent -> sr_le
  long long change_frame = 0;                                            // last window before a change; 0: none
  long long explore_end = 0;  // the last window of sampled actions of the rl role (0: none or all sampled)
  bool empty() const { return frames.empty(); }

  // Per agent, the mean over `windows` of this role; then mean +- std over agents.
  MeanStd over(const std::string& role, const std::vector<long long>& windows) const {
    auto r = sr.find(role);
    if (r == sr.end()) return {};
    std::map<int, std::vector<double>> per_agent;
    for (long long f : windows) {
      auto w = r->second.find(f);
      if (w == r->second.end()) continue;
      for (const auto& [agent, v] : w->second) per_agent[agent].push_back(v);
    }
    std::vector<double> means;
    for (const auto& [agent, v] : per_agent) means.push_back(mean_std_of(v).mean);
    return mean_std_of(means);
  }
  double mean_at(const std::string& role, long long frame) const { return over(role, {frame}).mean; }
  // The last tenth of the windows (at least one): the "final" Strehl.
  std::vector<long long> final_windows(const std::vector<long long>& from) const {
    const size_t k = std::max<size_t>(1, from.size() / 10);
    return std::vector<long long>(from.end() - std::min(k, from.size()), from.end());
  }
  std::vector<long long> after_change() const {
    std::vector<long long> out;
    for (long long f : frames)
      if (f > change_frame) out.push_back(f);
    return out;
  }
  // The first window in which the RL mean beats the baseline mean (0: never).
  long long first_win(const std::string& role, const std::string& against, const std::vector<long long>& windows) const {
    for (long long f : windows)
      if (mean_at(role, f) > mean_at(against, f)) return f;
    return 0;
  }
};

RlRun read_rl_run(const std::string& path) {
  RlRun run;
  const CsvTable t = read_csv(path);
  std::set<long long> frames;
  long long last_before = 0, last_exploring = 0, last_mean = 0;
  bool has_after = false;
  for (size_t i = 0; i < t.rows.size(); ++i) {
    const long long f = (long long)t.number(i, "frame");
    const std::string role = t.text(i, "role");
    const double v = t.number(i, "sr_le");
    if (!std::isfinite(v)) continue;
    frames.insert(f);
    run.sr[role][f][int(t.number(i, "agent"))] = v;
    const std::string phase = t.text(i, "phase");
    if (phase == "before") last_before = std::max(last_before, f);
    if (phase == "after") has_after = true;
    if (role == "rl") (t.text(i, "exploring") == "1" ? last_exploring : last_mean) = f;
  }
  run.frames.assign(frames.begin(), frames.end());
  run.change_frame = has_after ? last_before : 0;
  run.explore_end = last_mean > 0 ? last_exploring : 0;
  return run;
}

// ---- the report ----

struct Check {
  std::string id, text, verdict;  // verdict: holds | does not hold | not run
};

std::string combine(const std::vector<Check>& checks) {
  int holds = 0, partly = 0, fails = 0, unchecked = 0;
  for (const Check& c : checks) {
    if (c.verdict == "holds") ++holds;
    else if (c.verdict == "partly holds") ++partly;
    else if (c.verdict == "does not hold") ++fails;
    else ++unchecked;
  }
  if (holds + partly + fails == 0) return "not run";
  const std::string v = partly + fails == 0 ? "holds" : holds + partly == 0 ? "does not hold" : "partly holds";
  return unchecked ? v + " (" + std::to_string(unchecked) + " of " + std::to_string(checks.size()) + " checks not run)" : v;
}

class Report {
 public:
  explicit Report(const ReportInput& in)
      : in_(in),
        summary_(in.dir + "/summary.csv", {"experiment", "kind", "case", "metric", "value", "std", "note"}) {
    fs::create_directories(in.dir + "/tables");
    fs::create_directories(in.dir + "/figures");
  }

  std::ostringstream md;
  std::vector<std::string> verdicts = std::vector<std::string>(9, "not run");

  const PlanValues& values() const { return *in_.values; }
  const std::string& dir() const { return in_.dir; }
  std::string step_dir(const std::string& step) const { return in_.dir + "/" + step; }
  bool done(const std::string& step) const { return fs::exists(step_dir(step) + "/.done"); }
  const Step* step(const std::string& name) const {
    for (const Step& s : *in_.plan)
      if (s.name == name) return &s;
    return nullptr;
  }
  std::vector<const Step*> steps_of(int experiment) const {
    std::vector<const Step*> out;
    for (const Step& s : *in_.plan)
      if (s.experiment == experiment) out.push_back(&s);
    return out;
  }
  // The rows `csv` of a finished step's file (empty when the step is not done).
  CsvTable table_of(const std::string& step, const std::string& file) const {
    return done(step) ? read_csv(step_dir(step) + "/" + file) : CsvTable{};
  }

  void value(int experiment, const std::string& case_name, const std::string& metric, double v, double s = NAN,
             const std::string& note = "") {
    if (!std::isfinite(v)) return;
    summary_.row({csv_value(experiment), "value", csv_text(case_name), metric, csv_value(v),
                  std::isfinite(s) ? csv_value(s) : "", csv_text(note)});
  }

  // The commands of an experiment's steps with the state of each; the U-Nets they use are named (their
  // commands are in the U-Nets section), and listed as missing when they did not finish.
  void commands(int experiment) {
    const std::vector<const Step*> own = steps_of(experiment);
    std::vector<const Step*> uses;
    for (const Step* s : own)
      for (const std::string& n : s->needs)
        if (const Step* d = step(n); d && d->experiment != experiment && std::find(uses.begin(), uses.end(), d) == uses.end())
          uses.push_back(d);
    if (own.empty()) {
      md << "No step of this experiment is in the plan (its parameters select no case).\n\n";
      return;
    }
    md << "Commands (each `--out` is a folder of DIR, its log `logs/<folder>.log`)";
    if (!uses.empty()) {
      md << "; they use";
      for (const Step* d : uses) md << " `" << d->name << "`" << (d == uses.back() ? "" : ",");
      md << " (section U-Nets)";
    }
    md << ":\n\n```\n";
    for (const Step* s : own) {
      md << "strehl";
      for (const std::string& a : s->args) md << " " << shell_word(a);
      md << "\n";
    }
    md << "```\n\n";
    std::vector<std::string> missing;
    std::vector<const Step*> all = uses;
    all.insert(all.end(), own.begin(), own.end());
    for (const Step* s : all) {
      if (done(s->name)) continue;
      const StepOutcome& o = outcome(*s);
      std::string why;
      switch (o.state) {
        case StepOutcome::State::failed:
          why = "failed (exit " + std::to_string(o.exit_code) + ", see `logs/" + s->name + ".log`)";
          break;
        case StepOutcome::State::blocked: why = "not run: it needs `" + o.detail + "`, which did not finish"; break;
        default: why = "not run yet (not selected by --only, or the run was interrupted)"; break;
      }
      missing.push_back("`" + s->name + "`: " + why);
    }
    if (!missing.empty()) {
      md << "Missing:\n\n";
      for (const std::string& m : missing) md << "- " << m << "\n";
      md << "\n";
    }
  }

  void claim(const std::string& text) { md << "**Paper:** " << text << "\n\n"; }

  void verdict(int experiment, const std::vector<Check>& checks, const std::string& note = "") {
    const std::string v = combine(checks);
    verdicts[experiment] = v;
    md << "**Verdict: " << v << ".**";
    if (!note.empty()) md << " " << note;
    md << "\n\n";
    for (const Check& c : checks) {
      md << "- " << c.text << ": **" << c.verdict << "**\n";
      summary_.row({csv_value(experiment), "verdict", csv_text(c.id), "claim", csv_text(c.verdict), "", csv_text(c.text)});
    }
    summary_.row({csv_value(experiment), "verdict", "overall", "claim", csv_text(v), "", ""});
    if (!checks.empty()) md << "\n";
  }

  // Draws figures/<png> with a profiling/plots script; says in the report when it could not.
  void figure(const std::string& png, const std::string& caption, const std::string& script,
              const std::vector<std::string>& args, bool have_data) {
    const std::string path = in_.dir + "/figures/" + png;
    if (!have_data) {
      md << "Figure: (not drawn: no numbers yet)\n\n";
      return;
    }
    std::vector<std::string> all{path};
    all.insert(all.end(), args.begin(), args.end());
    std::error_code ec;
    fs::remove(path, ec);
    if (!in_.plots) {
      md << "Figure: (not drawn: --no-plots)\n\n";
      return;
    }
    if (draw_plot(script, all) && fs::exists(path))
      md << "![" << caption << "](figures/" << png << ")\n\n*" << caption << "* (`figures/" << png << "`, `profiling/plots/"
         << script << "`)\n\n";
    else
      md << "Figure: **missing** (`profiling/plots/" << script
         << "` could not run: python3 with matplotlib is needed, see the reproduce output); the numbers are in the "
            "tables above and in summary.csv.\n\n";
  }

  // A CSV for profiling/plots/grouped.py: panel, x, series, mean, std.
  struct Grouped {
    std::string path;
    std::vector<std::vector<std::string>> rows;
    void add(const std::string& panel, const std::string& x, const std::string& series, double mean, double std) {
      if (std::isfinite(mean))
        rows.push_back({csv_text(panel), csv_text(x), csv_text(series), csv_value(mean), std::isfinite(std) ? csv_value(std) : ""});
    }
    bool write() const {
      CsvWriter w(path, {"panel", "x", "series", "mean", "std"});
      for (const auto& r : rows) w.row(r);
      return !rows.empty();
    }
  };
  Grouped grouped(const std::string& name) const { return {in_.dir + "/tables/" + name, {}}; }

  const StepOutcome& outcome(const Step& s) const {
    return (*in_.outcomes)[size_t(&s - in_.plan->data())];
  }

 private:
  const ReportInput& in_;
  CsvWriter summary_;
};

// ---- the U-Nets the experiments use ----

void unet_table(Report& r) {
  bool header = false;
  for (const Step* s : r.steps_of(0)) {
    const CsvTable m = r.table_of(s->name, "metrics.csv");
    if (m.empty()) continue;
    if (!header)
      r.md << "| U-Net | epochs | best eval loss | at epoch | last eval loss | samples/s |\n|---|---|---|---|---|---|\n";
    header = true;
    size_t best = 0;
    for (size_t i = 0; i < m.rows.size(); ++i)
      if (m.number(i, "eval_loss") < m.number(best, "eval_loss")) best = i;
    const size_t last = m.rows.size() - 1;
    r.md << "| `" << s->name << "` | " << m.rows.size() << " | " << general(m.number(best, "eval_loss")) << " | "
         << m.text(best, "epoch") << " | " << general(m.number(last, "eval_loss")) << " | "
         << general(m.number(last, "samples_per_s")) << " |\n";
    r.value(0, s->name, "epochs", double(m.rows.size()));
    r.value(0, s->name, "best_eval_loss", m.number(best, "eval_loss"));
  }
  r.md << (header ? "\n" : "");
}

// ---- experiment 1 ----

void experiment_1(Report& r) {
  r.md << "## Experiment 1: open-loop reconstruction accuracy, U-Net vs linear\n\n";
  r.commands(1);
  std::vector<Check> checks;
  std::vector<std::string> dirs;
  for (const Step* s : r.steps_of(1)) {
    const CsvTable t = r.table_of(s->name, "summary.csv");
    if (t.empty()) continue;
    dirs.push_back(r.step_dir(s->name));
    const std::string m = t.text(0, "magnitude");
    const int magnitude = int(std::lround(t.number(0, "magnitude")));
    const std::string n = t.text(0, "iterations");
    r.md << "M = " << m << " (mean residual RMS in um over the shapes, `" << s->name << "/summary.csv`):\n\n"
         << "| HDDM sigma (um) | TT sigma (mas) | input RMS | linear n=1 | U-Net n=1 | linear n=" << n << " | U-Net n=" << n
         << " |\n|---|---|---|---|---|---|---|\n";
    std::map<int, std::map<std::string, size_t>> levels;
    for (size_t i = 0; i < t.rows.size(); ++i) levels[int(t.number(i, "level"))][t.text(i, "reconstructor")] = i;
    int n1_better = 0, n1_count = 0, nn_better = 0, nn_count = 0;
    for (const auto& [level, by] : levels) {
      if (!by.count("linear") || !by.count("unet")) continue;
      const size_t l = by.at("linear"), u = by.at("unet");
      const double input = t.number(l, "input_rms_um");
      const double l1 = t.number(l, "residual_n1_um"), u1 = t.number(u, "residual_n1_um");
      const double ln = t.number(l, "residual_n_um"), un = t.number(u, "residual_n_um");
      r.md << "| " << general(t.number(l, "hddm_sigma_um")) << " | " << general(t.number(l, "tt_sigma_mas")) << " | "
           << fixed(input, 4) << " | " << fixed(l1, 4) << " | " << fixed(u1, 4) << " | " << fixed(ln, 4) << " | "
           << fixed(un, 4) << " |\n";
      const std::string c = "M" + m + " level " + std::to_string(level);
      r.value(1, c, "input_rms_um", input);
      r.value(1, c, "linear_residual_n1_um", l1);
      r.value(1, c, "unet_residual_n1_um", u1);
      r.value(1, c, "linear_residual_n" + n + "_um", ln);
      r.value(1, c, "unet_residual_n" + n + "_um", un);
      if (magnitude != 0 || input >= 0.04) {
        ++n1_count;
        n1_better += u1 < l1;
      }
      if (magnitude != 0 || input > 0.3) {
        ++nn_count;
        nn_better += un < ln;
      }
    }
    r.md << "\n";
    checks.push_back({"m" + m + "_n1",
                      "M = " + m + ", n = 1: the U-Net beats linear at most levels" +
                          (magnitude == 0 ? " of input RMS >= 0.04 um" : "") + " (ours: " + std::to_string(n1_better) +
                          " of " + std::to_string(n1_count) + ")",
                      n1_count == 0 ? "not run" : 2 * n1_better > n1_count ? "holds" : "does not hold"});
    checks.push_back({"m" + m + "_n" + n,
                      "M = " + m + ", n = " + n + ": the U-Net beats linear at every level" +
                          (magnitude == 0 ? " of input RMS > 0.3 um" : "") + " (ours: " + std::to_string(nn_better) +
                          " of " + std::to_string(nn_count) + ")",
                      nn_count == 0 ? "not run" : nn_better == nn_count ? "holds" : "does not hold"});
  }
  if (dirs.empty()) r.md << "Our numbers: (missing)\n\n";
  r.claim("\"For n=1, the non-linear reconstruction outperforms the linear one for most tested input RMS and magnitudes "
          "except for M=0 and an input RMS below 0.04 um. For n=10 and magnitude 0, the non-linear reconstruction "
          "outperforms the linear one for input RMS above 0.3 um ... For n=10 and magnitude 9, the non-linear one "
          "outperforms the linear one in all cases.\" (variance levels 0.02-2.56 um HDDM and 1-128 mas TT, 30 shapes each)");
  r.verdict(1, checks);
  r.figure("exp1_reconstruction.png", "Residual RMS after 1 and n fixed-phase iterations, linear vs U-Net (paper Figure "
           "main_unet_fixed a, b)", "reconstruction.py", dirs, !dirs.empty());
}

// ---- experiment 2 ----

struct ScanRow {
  double mean = NAN, std = NAN, gain = NAN, gain_nl = NAN;
};
// best.csv of a scan-gain step by r0 (rounded to the cm).
std::map<int, ScanRow> read_best(const Report& r, const std::string& step) {
  std::map<int, ScanRow> out;
  const CsvTable t = r.table_of(step, "best.csv");
  for (size_t i = 0; i < t.rows.size(); ++i) {
    const bool eval = t.number(i, "eval_seeds") > 0;
    out[int(std::lround(100 * t.number(i, "r0_m")))] = {t.number(i, eval ? "eval_sr_le_mean" : "scan_sr_le_mean"),
                                                        t.number(i, eval ? "eval_sr_le_std" : "scan_sr_le_std"),
                                                        t.number(i, "best_gain_hddm"), t.number(i, "best_gain_nl")};
  }
  return out;
}

void experiment_2(Report& r) {
  r.md << "## Experiment 2: closed loop, linear vs U-Net vs linear + U-Net at optimised gains\n\n";
  r.commands(2);
  Report::Grouped plot = r.grouped("exp2_closed_loop.csv");
  std::vector<std::string> combined_wins, alone_wins_08, alone_loses_m0, alone_wins_other;
  int combined_n = 0, alone_08_n = 0, m0_n = 0, other_n = 0;
  bool any = false;
  std::set<long long> magnitudes;
  for (const Step* s : r.steps_of(2)) magnitudes.insert(std::stoll(s->name.substr(6, s->name.find('-', 6) - 6)));
  for (long long m : magnitudes) {
    const std::string M = std::to_string(m), prefix = "exp2-m" + M;
    const auto lin = read_best(r, prefix + "-linear"), alone = read_best(r, prefix + "-unet"),
               comb = read_best(r, prefix + "-unet_linear");
    std::set<int> r0s;
    for (const auto* t : {&lin, &alone, &comb})
      for (const auto& [r0, row] : *t) r0s.insert(r0);
    if (r0s.empty()) continue;
    if (!any)
      r.md << "LE Strehl at 1.6 um, mean +- std over the fresh evaluation seeds, best gains in brackets (`best.csv` of each "
              "scan):\n\n| M | r0 (m) | linear (g) | U-Net alone (g_nl) | linear + U-Net (g_nl / g_lin) | best |\n"
              "|---|---|---|---|---|---|\n";
    any = true;
    for (int r0 : r0s) {
      auto cell = [&](const std::map<int, ScanRow>& t, const std::string& gains_of) -> std::pair<std::string, double> {
        auto it = t.find(r0);
        if (it == t.end()) return {"(missing)", NAN};
        const ScanRow& x = it->second;
        const std::string g = gains_of == "lin"  ? fixed(x.gain, 2)
                              : gains_of == "nl" ? fixed(x.gain_nl, 2)
                                                 : fixed(x.gain_nl, 2) + " / " + fixed(x.gain, 2);
        return {mean_std(x.mean, x.std) + " (" + g + ")", x.mean};
      };
      const auto [lt, lv] = cell(lin, "lin");
      const auto [at, av] = cell(alone, "nl");
      const auto [ct, cv] = cell(comb, "both");
      std::string best = "-";
      double top = -1;
      for (const auto& [name, v] : {std::pair<const char*, double>{"linear", lv}, {"U-Net", av}, {"linear + U-Net", cv}})
        if (std::isfinite(v) && v > top) top = v, best = name;
      r.md << "| " << M << " | " << r0_text(r0 / 100.0) << " | " << lt << " | " << at << " | " << ct << " | " << best << " |\n";
      const std::string c = "M" + M + " r0 " + r0_text(r0 / 100.0), panel = "M = " + M, x = r0_text(r0 / 100.0);
      for (const auto& [series, t] : {std::pair<const char*, const std::map<int, ScanRow>*>{"linear", &lin},
                                      {"U-Net", &alone}, {"linear + U-Net", &comb}}) {
        auto it = t->find(r0);
        if (it == t->end()) continue;
        r.value(2, c, std::string("sr_le_") + series, it->second.mean, it->second.std,
                "gain " + general(it->second.gain) + ", g_nl " + general(it->second.gain_nl));
        plot.add(panel, x, series, it->second.mean, it->second.std);
      }
      const std::string label = "M=" + M + " r0=" + r0_text(r0 / 100.0);
      if (std::isfinite(lv) && std::isfinite(cv)) {
        ++combined_n;
        if (cv > lv) combined_wins.push_back(label);
      }
      if (std::isfinite(lv) && std::isfinite(av)) {
        if (r0 == 8) {
          ++alone_08_n;
          if (av > lv) alone_wins_08.push_back(label);
        } else if (m == 0) {
          ++m0_n;
          if (av < lv) alone_loses_m0.push_back(label);
        } else {
          ++other_n;
          if (av > lv) alone_wins_other.push_back(label);
        }
      }
    }
  }
  if (any) r.md << "\n";
  else r.md << "Our numbers: (missing)\n\n";
  auto check = [](const std::string& id, const std::string& text, size_t yes, int count) {
    return Check{id, text + " (ours: " + std::to_string(yes) + " of " + std::to_string(count) + " cases)",
                 count == 0 ? "not run" : int(yes) == count ? "holds" : "does not hold"};
  };
  r.claim("\"the combination of both linear and non-linear reconstructions appears to be the one that outperforms the "
          "linear approach in all cases\"; \"at r0=0.08 m, the linear approach struggles to close the loop, while the "
          "U-Net alone succeeds\"; on \"(r0 = (0.12, 0.16) m and M = 0), the U-Net alone is not able to match the linear "
          "reconstructor\"; \"for all other scenarios, the U-Net surpasses the linear approach\" (1000 frames, 5 seeds)");
  r.verdict(2, {check("combined_beats_linear", "linear + U-Net beats linear in every case", combined_wins.size(), combined_n),
                check("unet_beats_linear_r008", "at r0 = 0.08 the U-Net alone beats linear", alone_wins_08.size(), alone_08_n),
                check("unet_below_linear_m0", "at M = 0, r0 = 0.12 / 0.16 the U-Net alone stays below linear",
                      alone_loses_m0.size(), m0_n),
                check("unet_beats_linear_m9", "at M = 9, r0 = 0.12 / 0.16 the U-Net alone beats linear",
                      alone_wins_other.size(), other_n)});
  const bool have = plot.write();
  r.figure("exp2_closed_loop.png", "LE Strehl per controller and r0 (paper Figure closed_loop_unet)", "grouped.py",
           {plot.path, "bars", "LE Strehl at 1.6 um", "r0 (m)"}, have);
}

// ---- experiment 3 ----

void experiment_3(Report& r) {
  r.md << "## Experiment 3: dataset size\n\n";
  r.commands(3);
  Report::Grouped plot = r.grouped("exp3_dataset_size.csv");
  struct Row {
    long long m, n;
    std::string unet;
    std::map<int, ScanRow> sr;
  };
  std::vector<Row> rows;
  std::set<int> r0s;
  for (const Step* s : r.steps_of(3)) {
    if (s->name.size() < 5 || s->name.substr(s->name.size() - 5) != "-loop") continue;
    long long m = 0, n = 0;
    std::sscanf(s->name.c_str(), "exp3-m%lld-n%lld", &m, &n);
    Row row{m, n, s->needs.empty() ? "" : s->needs[0], read_best(r, s->name)};
    for (const auto& [r0, x] : row.sr) r0s.insert(r0);
    rows.push_back(row);
  }
  const bool any = !r0s.empty();
  if (any) {
    r.md << "Linear + U-Net at fixed gains (g_nl / g_lin of the r0 = 0.12 case), LE Strehl mean +- std over the fresh "
            "seeds; every U-Net on the same training budget (unet.minutes = "
         << r.values().text("unet.minutes") << ", 0: until early stopping):\n\n| M | samples (train) | U-Net | epochs | best eval loss |";
    for (int r0 : r0s) r.md << " r0 = " << r0_text(r0 / 100.0) << " |";
    r.md << "\n|---|---|---|---|---|";
    for (size_t i = 0; i < r0s.size(); ++i) r.md << "---|";
    r.md << "\n";
  }
  std::map<long long, std::vector<const Row*>> by_m;
  for (const Row& row : rows) {
    by_m[row.m].push_back(&row);
    if (row.sr.empty()) continue;
    const CsvTable metrics = r.table_of(row.unet, "metrics.csv");
    const double best = metrics.empty() ? NAN : metrics.number(metrics.rows.size() - 1, "best_eval");
    r.md << "| " << row.m << " | " << size_text(row.n) << " (" << size_text(std::floor(0.8 * row.n)) << ") | `" << row.unet
         << "` | " << (metrics.empty() ? "-" : std::to_string(metrics.rows.size())) << " | " << general(best) << " |";
    for (int r0 : r0s) {
      auto it = row.sr.find(r0);
      r.md << " " << (it == row.sr.end() ? "(missing)" : mean_std(it->second.mean, it->second.std)) << " |";
      if (it == row.sr.end()) continue;
      const std::string c = "M" + std::to_string(row.m) + " n " + std::to_string(row.n) + " r0 " + r0_text(r0 / 100.0);
      r.value(3, c, "sr_le_unet_linear", it->second.mean, it->second.std);
      plot.add("M = " + std::to_string(row.m), std::to_string(row.n), "r0 = " + r0_text(r0 / 100.0), it->second.mean,
               it->second.std);
    }
    r.value(3, "M" + std::to_string(row.m) + " n " + std::to_string(row.n), "best_eval_loss", best);
    r.md << "\n";
  }
  if (any) r.md << "\n";
  else r.md << "Our numbers: (missing)\n\n";
  std::vector<Check> checks;
  for (auto& [m, list] : by_m) {
    std::sort(list.begin(), list.end(), [](const Row* a, const Row* b) { return a->n < b->n; });
    auto sr = [&](long long n, int r0) -> double {
      for (const Row* row : list)
        if (row->n == n && row->sr.count(r0)) return row->sr.at(r0).mean;
      return NAN;
    };
    const std::string M = std::to_string(m);
    if (list.size() >= 2) {
      const long long lo = list.front()->n, hi = list.back()->n;
      int better = 0, count = 0;
      for (int r0 : r0s)
        if (std::isfinite(sr(lo, r0)) && std::isfinite(sr(hi, r0))) ++count, better += sr(hi, r0) >= sr(lo, r0);
      checks.push_back({"m" + M + "_more_data_helps",
                        "M = " + M + ": " + size_text(hi) + " samples do at least as well as " + size_text(lo) +
                            " at every r0 (ours: " + std::to_string(better) + " of " + std::to_string(count) + ")",
                        count == 0 ? "not run" : better == count ? "holds" : "does not hold"});
      if (m == 9 && r0s.count(8) && r0s.size() >= 2) {
        const int top = *r0s.rbegin();
        const double gain_strong = sr(hi, 8) - sr(lo, 8), gain_weak = sr(hi, top) - sr(lo, top);
        checks.push_back({"m9_strong_turbulence_needs_data",
                          "M = 9: more data helps more at r0 = 0.08 than at r0 = " + r0_text(top / 100.0) + " (gain " +
                              fixed(gain_strong) + " vs " + fixed(gain_weak) + ")",
                          !std::isfinite(gain_strong + gain_weak) ? "not run"
                          : gain_strong > gain_weak               ? "holds"
                                                                  : "does not hold"});
      }
    }
    if (m == 0) {
      int small = 0, count = 0;
      const long long hi = list.empty() ? 0 : list.back()->n;
      for (int r0 : r0s)
        if (hi > 50000 && std::isfinite(sr(50000, r0)) && std::isfinite(sr(hi, r0)))
          ++count, small += sr(hi, r0) - sr(50000, r0) < 0.02;
      checks.push_back({"m0_saturates_after_50k",
                        "M = 0: beyond 50k samples the gain is small (< 0.02 Strehl) at every r0 (ours: " +
                            std::to_string(small) + " of " + std::to_string(count) + ")",
                        count == 0 ? "not run" : small == count ? "holds" : "does not hold"});
    }
    int flat = 0, count = 0;
    for (int r0 : r0s)
      if (std::isfinite(sr(200000, r0)) && std::isfinite(sr(400000, r0)))
        ++count, flat += sr(400000, r0) - sr(200000, r0) < 0.01;
    checks.push_back({"m" + M + "_sweet_spot_200k",
                      "M = " + M + ": 200k is the sweet spot, 400k adds < 0.01 Strehl at every r0" +
                          (count == 0 ? std::string(" (needs the 200k and 400k sizes)")
                                      : " (ours: " + std::to_string(flat) + " of " + std::to_string(count) + ")"),
                      count == 0 ? "not run" : flat == count ? "holds" : "does not hold"});
  }
  r.claim("\"For M=0 and all r0 values, after 50 K samples, the performance increments start to be small. For M=9, a "
          "larger dataset seems to be required under stronger turbulence. For both magnitudes and all r0, 200 K samples "
          "appear to be the sweet spot\" (10k, 50k, 100k, 200k, 400k samples; 1000 frames, 5 seeds)");
  r.verdict(3, checks, "(Our loop runs at fixed gains per magnitude, not re-optimised per size.)");
  const bool have = plot.write();
  r.figure("exp3_dataset_size.png", "LE Strehl of linear + U-Net against the dataset size (paper Figure dataset_difference)",
           "grouped.py", {plot.path, "logx", "LE Strehl at 1.6 um", "dataset samples"}, have);
}

// ---- experiments 4 and 6: RL vs its baseline per case ----

struct RlTableRow {
  std::string step, case_name;
  RlRun run;
};

// Paper margins of experiment 4, in Strehl points.
std::string paper_margin(const std::string& case_name) {
  static const std::map<std::string, std::string> margins = {
      {"m9_r8", "about +10"},
      {"m9_r12", "between +2 and +10 (not stated)"},
      {"m9_r16", "over +2"},
      {"m0_r8", "around +4"},
      {"m0_r12", "between +1 and +4 (not stated)"},
      {"m0_r16", "around +1"}};
  auto it = margins.find(case_name);
  return it == margins.end() ? "-" : it->second;
}

void rl_comparison(Report& r, int experiment, const std::string& figure, const std::string& caption) {
  std::vector<RlTableRow> rows;
  for (const Step* s : r.steps_of(experiment))
    if (r.done(s->name)) rows.push_back({s->name, s->name.substr(5), read_rl_run(r.step_dir(s->name) + "/metrics.csv")});
  std::vector<Check> checks;
  std::vector<std::string> plot_args{caption};
  if (!rows.empty()) {
    r.md << "LE Strehl at 1.6 um over the last tenth of the windows (at least one), mean +- std over the seeds "
            "(`metrics.csv`, roles rl and baseline):\n\n| case | frames | seeds | RL | baseline | RL - baseline (points) |"
         << (experiment == 4 ? " paper |" : " baseline with the full TT gain (exp. 4) |")
         << " first window RL > baseline |\n|---|---|---|---|---|---|---|---|\n";
  }
  for (const RlTableRow& row : rows) {
    const RlRun& run = row.run;
    if (run.empty()) continue;
    const std::vector<long long> last = run.final_windows(run.frames);
    const MeanStd rl = run.over("rl", last), base = run.over("baseline", last);
    const long long first = run.first_win("rl", "baseline", run.frames);
    const double margin = 100 * (rl.mean - base.mean);
    std::string extra = paper_margin(row.case_name);
    if (experiment == 6) {
      const RlRun full = r.done("exp4-" + row.case_name) ? read_rl_run(r.step_dir("exp4-" + row.case_name) + "/metrics.csv")
                                                         : RlRun{};
      extra = full.empty() ? "(exp. 4 not run)" : mean_std(full.over("baseline", full.final_windows(full.frames)).mean, NAN);
    }
    r.md << "| " << row.case_name << " | " << run.frames.back() << " | " << rl.count << " | " << mean_std(rl.mean, rl.std)
         << " | " << mean_std(base.mean, base.std) << " | " << fixed(margin, 1) << " | " << extra << " | "
         << (first > 0 ? std::to_string(first) : "never") << " |\n";
    r.value(experiment, row.case_name, "sr_le_rl_final", rl.mean, rl.std);
    r.value(experiment, row.case_name, "sr_le_baseline_final", base.mean, base.std);
    r.value(experiment, row.case_name, "rl_minus_baseline_points", margin);
    if (first > 0) r.value(experiment, row.case_name, "first_window_rl_beats_baseline", double(first));
    const bool wins = rl.mean > base.mean;
    if (experiment == 4)
      checks.push_back({row.case_name,
                        row.case_name + ": RL beats the baseline at the end (" + fixed(margin, 1) + " points; paper " +
                            paper_margin(row.case_name) + ") and first within 10k frames (ours: " +
                            (first > 0 ? std::to_string(first) : std::string("never")) + ")",
                        !wins ? "does not hold" : first > 0 && first <= 10000 ? "holds" : "partly holds"});
    else
      checks.push_back({row.case_name,
                        row.case_name + ": with the TT gain / 10 RL beats the baseline at the end (" + fixed(margin, 1) +
                            " points)",
                        wins ? "holds" : "does not hold"});
    plot_args.push_back(row.case_name + "=" + r.step_dir(row.step) + "/metrics.csv");
  }
  if (!rows.empty()) r.md << "\n";
  else r.md << "Our numbers: (missing)\n\n";
  std::string per_seed;  // train-rl's diagnostics.png of each case: every agent and baseline on its own line
  for (const RlTableRow& row : rows)
    if (fs::exists(r.step_dir(row.step) + "/diagnostics.png"))
      per_seed += (per_seed.empty() ? "" : ", ") + std::string("[") + row.case_name + "](" + row.step + "/diagnostics.png)";
  if (!per_seed.empty()) r.md << "Seed by seed (reward parts, the policy's residuals, critic loss): " << per_seed << ".\n\n";
  const long long frames = r.values().integer(experiment == 4 ? "exp4.frames" : "exp6.frames");
  const std::string note =
      frames < 60000 ? "(" + std::to_string(frames) + " frames, sampled actions for the first half: not the paper's 60k.)" : "";
  if (experiment == 4)
    r.claim("\"the RL model outperforms the baseline integrator in all cases after learning for less than 10 K frames ... "
            "After 60 K frames, we observe the RL outperforms the integrator by as much as 10 points in the lowest r0 and "
            "over 2 points in the highest r0. For a bright star, M=0, ... around 4 points for the lowest r0 and 1 point for "
            "the highest r0\" (60k frames, sampled actions to 30k, 3 seeds)");
  else
    r.claim("\"the gain for the TT stage was reduced by a factor of 10. Indeed, the RL agent is able to mitigate the TT "
            "error that appears due to the decreased TT gain. In all experiments, the baseline does not provide "
            "acceptable performance, and the RL model learns how to solve the reduced TT gain issue.\"");
  r.verdict(experiment, checks, note);
  r.figure(figure, caption, "rl_curves.py", plot_args, plot_args.size() > 1);
}

// ---- experiment 5 ----

void experiment_5(Report& r) {
  r.md << "## Experiment 5: predictive check, per-mode distance to a zero-delay integrator\n\n";
  r.commands(5);
  const CsvTable summary = r.table_of("exp5-check", "summary.csv"), modes = r.table_of("exp5-check", "modes.csv");
  std::map<std::string, std::pair<double, double>> tt;  // run -> (tip, tilt)
  for (size_t i = 0; i < modes.rows.size(); ++i) {
    const std::string kind = modes.text(i, "kind");
    if (kind == "hddm") continue;
    for (const char* run : {"integrator_delay1", "integrator_delay2", "rl_delay2"})
      (kind == "tip" ? tt[run].first : tt[run].second) = modes.number(i, std::string("l1_") + run);
  }
  std::map<std::string, double> mean;
  if (!summary.empty()) {
    r.md << "Mean per-mode L1 distance of the Btt modal commands to the delay-0 integrator's, over "
         << r.values().text("exp5.frames") << " frames on identical turbulence and noise (`exp5-check/summary.csv`, "
         << "`modes.csv`):\n\n| run | LE Strehl | mean per-mode L1 | tip L1 | tilt L1 |\n|---|---|---|---|---|\n";
    for (size_t i = 0; i < summary.rows.size(); ++i) {
      const std::string run = summary.text(i, "run");
      mean[run] = summary.number(i, "mean_l1_to_delay0");
      const bool has_tt = tt.count(run) > 0;
      r.md << "| " << run << " | " << fixed(summary.number(i, "sr_le")) << " | " << general(mean[run]) << " | "
           << (has_tt ? general(tt[run].first) : "-") << " | " << (has_tt ? general(tt[run].second) : "-") << " |\n";
      r.value(5, run, "sr_le", summary.number(i, "sr_le"));
      r.value(5, run, "mean_l1_to_delay0", mean[run]);
      if (has_tt) {
        r.value(5, run, "tip_l1_to_delay0", tt[run].first);
        r.value(5, run, "tilt_l1_to_delay0", tt[run].second);
      }
    }
    r.md << "\n";
  } else {
    r.md << "Our numbers: (missing)\n\n";
  }
  r.claim("\"on average, the RL controller is closer to the baseline without delay, hinting that the RL controller is "
          "performing predictive control ... the RL controller has better metrics also with the TT modes\" (M = 0, "
          "r0 = 0.16, 2k frames, agent trained 60k frames)");
  const bool have = mean.count("rl_delay2") && mean.count("integrator_delay2");
  const bool tt_have = have && tt.count("rl_delay2") && tt.count("integrator_delay2");
  r.verdict(5,
            {{"mean_closer", "RL's mean per-mode distance is below the delay-2 integrator's (" +
                                 (have ? general(mean["rl_delay2"]) + " vs " + general(mean["integrator_delay2"]) : "-") + ")",
              !have ? "not run" : mean["rl_delay2"] < mean["integrator_delay2"] ? "holds" : "does not hold"},
             {"tt_closer", "RL is closer on both TT modes",
              !tt_have                                                              ? "not run"
              : tt["rl_delay2"].first < tt["integrator_delay2"].first &&
                      tt["rl_delay2"].second < tt["integrator_delay2"].second ? "holds"
                                                                              : "does not hold"}},
            "(Our agent is trained on the linear integrator: `predictive-check --agents` runs policies on the linear z; "
            "the paper's on linear + U-Net. Agent training: " + r.values().text("exp5.train_frames") + " frames.)");
  r.figure("exp5_predictive_check.png", "Per-mode distance to the zero-delay integrator and modes 4, 100, tip over the "
           "last 50 frames (paper Figure modal_decomp)", "predictive_check.py", {r.step_dir("exp5-check")}, !summary.empty());
}

// ---- experiment 7 ----

void experiment_7(Report& r) {
  r.md << "## Experiment 7: changing conditions\n\n";
  r.commands(7);
  std::vector<Check> checks;
  std::vector<std::string> plot_args{"Changing conditions at half the run (agent vs from scratch)"};
  bool header = false;
  for (const Step* s : r.steps_of(7)) {
    if (!r.done(s->name)) continue;
    const RlRun run = read_rl_run(r.step_dir(s->name) + "/metrics.csv");
    if (run.empty()) continue;
    const std::string label = s->name.substr(5, 1);
    std::string description;
    for (const ChangeCase& c : change_cases())
      if (c.label == label) description = c.description;
    if (!header)
      r.md << "LE Strehl at 1.6 um after the change, mean over the windows after it (per seed, then mean +- std "
              "over seeds), and in the last window (`metrics.csv`, roles rl, scratch, baseline):\n\n"
              "| change | at frame | agent after | from scratch after | baseline after | agent last | scratch last |\n"
              "|---|---|---|---|---|---|---|\n";
    header = true;
    const std::vector<long long> after = run.after_change(), last = {run.frames.back()};
    const MeanStd agent = run.over("rl", after), scratch = run.over("scratch", after), base = run.over("baseline", after);
    r.md << "| (" << label << ") " << description << " | " << run.change_frame << " | " << mean_std(agent.mean, agent.std)
         << " | " << mean_std(scratch.mean, scratch.std) << " | " << mean_std(base.mean, base.std) << " | "
         << fixed(run.over("rl", last).mean) << " | " << fixed(run.over("scratch", last).mean) << " |\n";
    const std::string c = "(" + label + ") " + description;
    r.value(7, c, "sr_le_agent_after", agent.mean, agent.std);
    r.value(7, c, "sr_le_scratch_after", scratch.mean, scratch.std);
    r.value(7, c, "sr_le_baseline_after", base.mean, base.std);
    checks.push_back({label, "(" + label + ") " + description + ": the trained agent does better than the one from scratch "
                      "after the change (" + fixed(agent.mean) + " vs " + fixed(scratch.mean) + ")",
                      !std::isfinite(agent.mean + scratch.mean) ? "not run"
                      : agent.mean > scratch.mean               ? "holds"
                                                                : "does not hold"});
    plot_args.push_back("(" + label + ") " + description + "=" + r.step_dir(s->name) + "/metrics.csv");
  }
  if (header) r.md << "\n";
  else r.md << "Our numbers: (missing)\n\n";
  r.claim("\"For all experiments, the RL controller appears to adapt faster than if one would train it from scratch\" "
          "(M = 9, r0 = 0.12; change after 30k frames: (a) wind direction +90 deg, (b) speeds to 30/30/40 m/s, (c) r0 to "
          "0.16, (d) r0 to 0.08; always exploring; replay buffer reset at the change)");
  const long long frames = r.values().integer("exp7.frames");
  r.verdict(7, checks, frames < 60000 ? "(" + std::to_string(frames) + " frames, the change at " +
                                            std::to_string(frames / 2) + ": not the paper's 60k / 30k.)"
                                      : "");
  r.figure("exp7_changing_conditions.png", "LE Strehl per window around the change (paper Figure changing_conditions_RL)",
           "rl_curves.py", plot_args, plot_args.size() > 1);
}

// ---- experiment 8 ----

void experiment_8(Report& r) {
  r.md << "## Experiment 8: timing\n\n";
  r.commands(8);
  const CsvTable nn = r.table_of("exp8-nn", "bench_nn.csv"), sac = r.table_of("exp8-sac", "bench_sac.csv");
  const CsvTable path = r.table_of("exp8-path", "bench_critical_path.csv");  // the whole path, image to command
  Report::Grouped plot = r.grouped("exp8_timing.csv");
  double path_us = NAN, path_std = NAN, update_ms = NAN, update_std = NAN;
  std::string device;
  if (!nn.empty() || !sac.empty() || !path.empty()) {
    r.md << "| figure | device | median | mean | std | p99 | unit | runs |\n|---|---|---|---|---|---|---|---|\n";
    for (const CsvTable* t : {&path, &nn, &sac})
      for (size_t i = 0; i < t->rows.size(); ++i) {
        const std::string figure = t->text(i, "figure"), unit = t->text(i, "unit");
        const double median = t->number(i, "median"), s = t->number(i, "std");
        device = t->text(i, "device");
        r.md << "| " << figure << " | " << device << " | " << general(median) << " | " << general(t->number(i, "mean"))
             << " | " << general(s) << " | " << general(t->number(i, "p99")) << " | " << unit << " | "
             << t->text(i, "count") << " |\n";
        r.value(8, figure, "median_" + unit, median, s, device);
        // The paper's figure is U-Net + policy; ours includes the linear reconstruction and integrator when run.
        const bool whole = figure.rfind("critical_path", 0) == 0;
        if ((whole || (path.empty() && figure.rfind("unet_policy_batch1", 0) == 0)) &&
            (!std::isfinite(path_us) || median < path_us))
          path_us = median, path_std = s;
        if (figure.rfind("sac_update", 0) == 0) update_ms = median, update_std = s;
        const std::string panel = unit == "us" ? "critical path, batch 1 (us)" : "training (ms)";
        if (figure.rfind("sac_training_frame", 0) != 0) plot.add(panel, figure, "strehl (" + device + ")", median, s);
      }
    r.md << "\n";
    if (!path.empty() && !path.text(0, "build").empty()) {
      r.md << "Build: " << path.text(0, "build") << ".";
      const std::string clocks = path.text(0, "clocks");
      if (!clocks.empty() && clocks != "-") r.md << " GPU clocks right after the critical-path timing (NVML): " << clocks << ".";
      r.md << "\n\n";
    }
    plot.add("critical path, batch 1 (us)", "unet_policy_batch1_graph", "paper bound (RTX 4080, TensorRT)", 1000, NAN);
    plot.add("training (ms)", sac.empty() ? "sac_update" : sac.text(0, "figure"), "paper (RTX 4080, PyTorch)", 72, 1);
  } else {
    r.md << "Our numbers: (missing)\n\n";
  }
  r.claim("\"the sum of the two operations, U-Net and RL policy, remains below 1 ms\" (TensorRT on an RTX 4080, 9000 "
          "inferences after 1000 warm-up); \"We observe time per update of 72 +- 1 ms\" (batch 256, PyTorch)");
  const std::string batch = sac.empty() ? "" : sac.text(0, "figure");
  r.verdict(8,
            {{"critical_path_below_1ms",
              std::string(path.empty() ? "U-Net + policy" : "camera image -> command (U-Net, linear, policy, integrator)") +
                  " at batch 1 under 1 ms (ours: " + general(path_us) + " +- " + general(path_std) + " us, best "
              "of eager and CUDA graph, " + (device.empty() ? std::string("-") : device) + ")",
              !std::isfinite(path_us) ? "not run" : path_us < 1000 ? "holds" : "does not hold"},
             {"sac_update_72ms",
              "SAC update no slower than the paper's 72 +- 1 ms (ours, " + batch + ": " + general(update_ms) + " +- " +
                  general(update_std) + " ms)",
              !std::isfinite(update_ms) ? "not run" : update_ms <= 73 ? "holds" : "does not hold"}},
            "(Other cards than the paper's: the device column says which.)");
  const bool have = plot.write();
  r.figure("exp8_timing.png", "Critical-path and SAC-update times against the paper's (paper Figure trt_times)",
           "grouped.py", {plot.path, "bars", "median time", ""}, have);
}

std::string device_of_run(const ReportInput& in) {
  for (const Step& s : *in.plan) {
    const std::string meta = in.dir + "/" + s.name + "/meta.json";
    if (!fs::exists(meta)) continue;
    const YAML::Node node = YAML::LoadFile(meta);  // JSON is YAML: the same reader as read_trained_unet's
    if (node["device"]) return node["device"].as<std::string>();
  }
  return "(unknown: no finished step wrote meta.json)";
}

}  // namespace

std::vector<std::string> write_report(const ReportInput& in) {
  Report r(in);
  std::ostringstream body;
  std::swap(r.md, body);  // sections first, the header (with the verdicts) after
  r.md << "## U-Nets\n\n";
  r.commands(0);
  unet_table(r);
  experiment_1(r);
  experiment_2(r);
  experiment_3(r);
  r.md << "## Experiment 4: RL vs the linear + U-Net integrator\n\n";
  r.commands(4);
  rl_comparison(r, 4, "exp4_rl_curves.png", "RL vs the linear + U-Net integrator, LE Strehl per window (paper Figure closed_loop_rl)");
  experiment_5(r);
  r.md << "## Experiment 6: TT gain divided by 10\n\n";
  r.commands(6);
  rl_comparison(r, 6, "exp6_rl_tt_curves.png", "RL vs the integrator with the TT gain / 10 (paper Figure closed_loop_rl_tt)");
  experiment_7(r);
  experiment_8(r);
  const std::string sections = r.md.str();

  int done = 0, failed = 0, blocked = 0, missing = 0;
  for (size_t i = 0; i < in.plan->size(); ++i) {
    const StepOutcome& o = (*in.outcomes)[i];
    if (fs::exists(in.dir + "/" + (*in.plan)[i].name + "/.done")) ++done;
    else if (o.state == StepOutcome::State::failed) ++failed;
    else if (o.state == StepOutcome::State::blocked) ++blocked;
    else ++missing;
  }
  std::time_t t = std::time(nullptr);
  char stamp[32];
  std::strftime(stamp, sizeof stamp, "%Y-%m-%d %H:%M", std::localtime(&t));
  std::ofstream out(in.dir + "/report.md");
  out << "# strehl reproduce: the paper's experiments 1-8\n\n"
      << "Size **" << in.values->size << "** (every parameter in `parameters.txt`; `strehl reproduce --dry-run` prints the "
      << "table and the commands). Device: " << device_of_run(in) << ". Written " << stamp << " after "
      << duration_text(in.seconds) << " of this invocation. Steps: " << done << " of " << in.plan->size() << " done";
  if (failed) out << ", " << failed << " failed";
  if (blocked) out << ", " << blocked << " blocked by a failed step";
  if (missing) out << ", " << missing << " not run";
  out << ". Numbers: `summary.csv` (every value and verdict below), `tables/` (what each figure plots), logs: `logs/`.\n\n"
      << "| experiment | what | verdict |\n|---|---|---|\n";
  const char* titles[9] = {"", "open-loop reconstruction accuracy", "closed loop, linear / U-Net / linear + U-Net",
                           "dataset size", "RL vs the linear + U-Net integrator", "predictive check",
                           "TT gain divided by 10", "changing conditions", "timing"};
  for (int e = 1; e <= 8; ++e) out << "| " << e << " | " << titles[e] << " | " << r.verdicts[e] << " |\n";
  out << "\n" << sections;
  return r.verdicts;
}

}  // namespace strehl::cli
