// strehl scan-gain CONFIG: the integrator gain scan of the paper as one batched run (with a U-Net
// controller, over g_nl and the linear gain: the 2-D grid of SPEC.md section 4). Every case
// (combination of --vary r0/magnitude values) x every gain x every seed is one environment, all with
// the same seeds per case; the long-exposure Strehl over the run picks the best gain per case (mean
// over seeds). --eval-seeds N then runs the best gain of every case on N fresh seeds (a second
// batched run), so the reported Strehl is not the maximum of the scan's own noise.
#include <cmath>
#include <iostream>
#include <map>

#include "apps/batched_loop.h"
#include "engine/core/csv_writer.h"

namespace strehl::cli {

namespace {

// The paper's 12 gains (SPEC.md section 2).
constexpr const char* kPaperGains = "0.99,0.95,0.9,0.8,0.7,0.6,0.5,0.4,0.3,0.2,0.1,0";
constexpr uint32_t kEvalSeedOffset = 1000;  // evaluation seeds: loop.seed + 1000 + s

struct ScanOptions {
  CommonOptions common;
  CalibrationOptions calibration;
  std::string gains = kPaperGains;
  std::string nl_gains;  // with a U-Net controller: the g_nl values (a 2-D scan with --gains)
  std::string parameter = "gain";
  std::string controller = "linear";
  int frames = 1000;
  int seeds = 5;
  int eval_seeds = 0;
  int settle = 0;
  std::vector<std::string> vary;
};

struct Stats {
  double mean = 0, std = 0;
};
Stats stats_of(const std::vector<double>& v) {
  Stats s;
  for (double x : v) s.mean += x / v.size();
  for (double x : v) s.std += (x - s.mean) * (x - s.mean) / (v.size() > 1 ? v.size() - 1 : 1);
  s.std = std::sqrt(s.std);
  return s;
}

void run_scan(const ScanOptions& o) {
  Session session = open_session(o.common);
  SystemConfig& config = session.config;
  config.control.controller = o.controller;
  STREHL_REQUIRE(o.nl_gains.empty() || o.controller != "linear", "--nl-gains needs --controller unet or unet+linear");
  prepare_output_dir(o.common.out);
  std::vector<Variation> variations;
  for (const std::string& v : o.vary) {
    variations.push_back(parse_variation(v));
    STREHL_REQUIRE(variations.back().key == "r0" || variations.back().key == "magnitude", "scan-gain --vary ",
                   variations.back().key, ": only r0 and magnitude define cases here (the gain is scanned)");
  }
  // The scanned gains last (g_nl, then the linear gain): env = (case x G + combination) x S + seed.
  int G = 1;
  const std::string nl_gains = o.controller == "unet" && o.nl_gains.empty() ? o.gains : o.nl_gains;
  if (!nl_gains.empty()) {
    variations.push_back(parse_variation("gain_nl=" + nl_gains));
    G *= int(variations.back().values.size());
  }
  if (o.controller != "unet") {
    variations.push_back(parse_variation(o.parameter + "=" + o.gains));
    G *= int(variations.back().values.size());
  }
  const int S = o.seeds;

  LoopSpec spec;
  spec.controller = o.controller;
  spec.frames = o.frames;
  spec.window = o.frames;
  spec.settle = o.settle;
  spec.envs = expand_grid(config, S, variations);
  spec.calibration = o.calibration;
  spec.dir = o.common.out + "/scan";
  spec.write_products = false;
  prepare_output_dir(spec.dir);
  std::cerr << "strehl: gain scan: " << spec.envs.size() / (G * S) << " case(s) x " << G << " gains x " << S
            << " seeds = " << spec.envs.size() << " environments, " << o.frames << " frames\n";
  LoopOutcome scan = run_batched_loop(session, spec, JsonObject().set("scan", o.parameter).set("gains", o.gains));

  CsvWriter table(o.common.out + "/scan.csv",
                  {"case", "r0_m", "magnitude", "gain_hddm", "gain_tt", "gain_nl", "seed", "sr_le", "sr_se_mean"});
  const int cases = int(spec.envs.size()) / (G * S);
  std::vector<int> best(cases, 0);
  std::vector<Stats> best_stats(cases);
  for (int c = 0; c < cases; ++c) {
    double best_mean = -1;
    for (int g = 0; g < G; ++g) {
      std::vector<double> le;
      for (int s = 0; s < S; ++s) {
        const int e = (c * G + g) * S + s;
        const EnvSetting& x = spec.envs[e];
        table.row({csv_value(c), csv_value(x.condition.r0_m), csv_value(x.condition.magnitude), csv_value(x.gain_hddm),
                   csv_value(x.gain_tt), csv_value(x.gain_nl), csv_value(x.condition.seed), csv_value(double(scan.sr_le[e])),
                   csv_value(double(scan.sr_se_mean[e]))});
        le.push_back(scan.sr_le[e]);
      }
      const Stats st = stats_of(le);
      if (st.mean > best_mean) {
        best_mean = st.mean;
        best[c] = g;
        best_stats[c] = st;
      }
    }
  }

  LoopOutcome eval;
  std::vector<EnvSetting> eval_envs;
  if (o.eval_seeds > 0) {
    for (int c = 0; c < cases; ++c)
      for (int s = 0; s < o.eval_seeds; ++s) {
        EnvSetting x = spec.envs[(c * G + best[c]) * S];
        x.seed_index = s;
        x.condition.seed = config.loop.seed + kEvalSeedOffset + uint32_t(s);
        eval_envs.push_back(x);
      }
    LoopSpec eval_spec = spec;
    eval_spec.envs = eval_envs;
    eval_spec.dir = o.common.out + "/eval";
    eval_spec.write_products = true;
    prepare_output_dir(eval_spec.dir);
    std::cerr << "strehl: evaluating the best gain of each case on " << o.eval_seeds << " fresh seeds\n";
    eval = run_batched_loop(session, eval_spec, JsonObject().set("evaluation_of", o.common.out + "/scan.csv"));
  }

  CsvWriter summary(o.common.out + "/best.csv",
                    {"case", "r0_m", "magnitude", "best_gain_hddm", "best_gain_tt", "best_gain_nl", "scan_seeds", "scan_sr_le_mean",
                     "scan_sr_le_std", "eval_seeds", "eval_sr_le_mean", "eval_sr_le_std", "eval_sr_se_mean"});
  std::cout << "case  r0_m   mag  best_gain  best_gain_nl  scan SR_LE (mean +- std)" << (o.eval_seeds ? "  eval SR_LE" : "")
            << "\n";
  for (int c = 0; c < cases; ++c) {
    const EnvSetting& x = spec.envs[(c * G + best[c]) * S];
    Stats ev, ev_se;
    if (o.eval_seeds > 0) {
      std::vector<double> le, se;
      for (int s = 0; s < o.eval_seeds; ++s) {
        le.push_back(eval.sr_le[c * o.eval_seeds + s]);
        se.push_back(eval.sr_se_mean[c * o.eval_seeds + s]);
      }
      ev = stats_of(le);
      ev_se = stats_of(se);
    }
    summary.row({csv_value(c), csv_value(x.condition.r0_m), csv_value(x.condition.magnitude), csv_value(x.gain_hddm),
                 csv_value(x.gain_tt), csv_value(x.gain_nl), csv_value(S), csv_value(best_stats[c].mean), csv_value(best_stats[c].std),
                 csv_value(o.eval_seeds), o.eval_seeds ? csv_value(ev.mean) : "", o.eval_seeds ? csv_value(ev.std) : "",
                 o.eval_seeds ? csv_value(ev_se.mean) : ""});
    std::cout << c << "  " << x.condition.r0_m << "  " << x.condition.magnitude << "  " << x.gain_hddm << "  " << x.gain_nl
              << "  " << best_stats[c].mean << " +- " << best_stats[c].std;
    if (o.eval_seeds) std::cout << "  " << ev.mean << " +- " << ev.std;
    std::cout << "\n";
  }
  std::cerr << "strehl: wrote scan.csv and best.csv to " << o.common.out << " (scan in " << scan.seconds << " s)\n";
}

}  // namespace

void register_scan_gain(CLI::App& app) {
  auto o = std::make_shared<ScanOptions>();
  auto* cmd = app.add_subcommand("scan-gain", "integrator gain scan as one batched run; table and best gain per case");
  add_common_options(cmd, o->common, true, "output directory");
  cmd->get_option("--out")->required();
  add_calibration_options(cmd, o->calibration);
  cmd->add_option("--gains", o->gains, "gains: v1,v2,... or first:last:count (default: the paper's 12)");
  cmd->add_option("--scan", o->parameter, "which gain: gain (HDDM and TT together), gain_hddm or gain_tt")
      ->check(CLI::IsMember({"gain", "gain_hddm", "gain_tt"}));
  cmd->add_option("--controller", o->controller, "linear, unet (scans --nl-gains only) or unet+linear (2-D scan)")
      ->check(CLI::IsMember({"linear", "unet", "unet+linear"}));
  cmd->add_option("--nl-gains", o->nl_gains, "g_nl values of the U-Net correction (v1,v2,... or first:last:count)");
  cmd->add_option("--frames", o->frames, "frames per environment (the long-exposure window)")->check(kPositive);
  cmd->add_option("--seeds", o->seeds, "seeds per case and gain")->check(kPositive);
  cmd->add_option("--eval-seeds", o->eval_seeds, "then run the best gain of each case on this many fresh seeds")
      ->check(kNonNegative);
  cmd->add_option("--settle", o->settle, "frames run before the window, not counted")->check(kNonNegative);
  cmd->add_option("--vary", o->vary, "cases: r0=v1,v2,... and/or magnitude=v1,v2,... (repeatable)");
  cmd->callback([o] { run_scan(*o); });
}

}  // namespace strehl::cli
