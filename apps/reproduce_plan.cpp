// The table of plan parameters and the plan built from it. Every count that sizes a reproduce run is in
// kParameters below, one row per parameter with its full / quick / smoke values; the estimates at the
// top are guessed H100 timings that only drive the ETA and `reproduce --dry-run`.
#include "apps/reproduce_plan.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "engine/core/error.h"

namespace strehl::cli {

namespace {

// The paper's 12 integrator gains (SPEC.md section 2).
constexpr const char* kPaperGains = "0.99,0.95,0.9,0.8,0.7,0.6,0.5,0.4,0.3,0.2,0.1,0";
constexpr const char* kSixCases = "m9_r8,m9_r12,m9_r16,m0_r8,m0_r12,m0_r16";

// clang-format off
const std::vector<PlanParameter> kParameters = {
  // key                       full (the paper)          quick (< 30 min, 1 H100)  smoke (CPU, CI)
  {"system",                   "paper",                  "paper",                  "small",
   "paper: configs/paper/m{M}_r{R}.yaml per case; small: configs/small.yaml with --set r0 and magnitude"},
  {"device",                   "",                       "",                       "cpu",
   "--device of every step (empty: auto; reproduce --device overrides)"},
  {"sets",                     "",                       "",
   "sac.batch=8,sac.replay=64,sac.hidden=4,loop.window_frames=10,unet.base_width=4,unet.batch=8",
   "--set overrides given to every step"},
  {"unet.magnitudes",          "0,9",                    "9",                      "9",
   "guide-star magnitudes with a U-Net (its dataset on m{M}_r12); experiment 1 runs on each"},
  {"unet.samples",             "200000",                 "50000",                  "48",
   "random-command samples per U-Net dataset (80% train)"},
  {"unet.minutes",             "0",                      "3",                      "0",
   "train-unet --max-minutes (0: until early stopping); also the budget of every exp-3 U-Net"},
  {"unet.epochs",              "0",                      "0",                      "2",
   "train-unet --epochs (0: unet.max_epochs)"},
  {"unet.math",                "tf32",                   "tf32",                   "fp32",
   "U-Net training convolutions (GPU)"},
  {"dataset.batch",            "0",                      "0",                      "16",
   "dataset --batch (0: the command's default)"},
  {"dataset.shard",            "0",                      "0",                      "16",
   "dataset --shard (0: the command's default)"},
  {"exp1.shapes",              "30",                     "30",                     "2",
   "experiment 1: random shapes per variance level"},
  {"exp1.iterations",          "10",                     "10",                     "2",
   "experiment 1: fixed-phase iterations (n)"},
  {"exp2.magnitudes",          "0,9",                    "9",                      "9",
   "experiment 2: magnitudes of the closed-loop gain scans"},
  {"exp2.r0",                  "0.08,0.12,0.16",         "0.08,0.12,0.16",         "0.08,0.16",
   "experiments 2 and 3: r0 cases in m"},
  {"exp2.linear_gains",        kPaperGains,              kPaperGains,              "0.5,0.3",
   "experiment 2: gains scanned for the linear integrator"},
  {"exp2.unet_nl_gains",       "0.3,0.5,0.7,0.9,0.99",   "0.3,0.5,0.7,0.9,0.99",   "0.5",
   "experiment 2: g_nl scanned for the U-Net alone"},
  {"exp2.combined_nl_gains",   "0.3,0.5,0.7",            "0.3,0.5,0.7",            "0.5",
   "experiment 2: g_nl scanned for linear + U-Net"},
  {"exp2.combined_gains",      "0.2,0.4,0.6,0.8,0.99",   "0.2,0.4,0.6,0.8,0.99",   "0.4",
   "experiment 2: g_lin scanned for linear + U-Net"},
  {"exp2.seeds",               "3",                      "3",                      "1",
   "experiments 2 and 3: scan seeds per case and gain"},
  {"exp2.frames",              "1000",                   "1000",                   "20",
   "experiments 2 and 3: frames per closed-loop run (the long exposure)"},
  {"exp2.eval_seeds",          "5",                      "5",                      "1",
   "experiments 2 and 3: fresh seeds the best gains are evaluated on"},
  {"exp3.magnitudes",          "0,9",                    "9",                      "9",
   "experiment 3: magnitudes of the dataset-size study"},
  {"exp3.sizes",               "10000,50000,100000,200000,400000", "10000,50000",  "40,48",
   "experiment 3: dataset sizes (a size equal to unet.samples reuses that U-Net)"},
  {"exp4.cases",               kSixCases,                "m9_r12",                 "m9_r12",
   "experiment 4: (M, r0) cases of RL vs the linear + U-Net integrator"},
  {"exp4.frames",              "60000",                  "4000",                   "40",
   "experiment 4: training frames (sampled actions for the first half)"},
  {"exp4.seeds",               "3",                      "3",                      "1",
   "experiment 4: agents (seeds), each beside its integrator"},
  {"exp5.case",                "m0_r16",                 "m0_r16",                 "m9_r12",
   "experiment 5: case of the predictive check (linear + U-Net when the plan trains its U-Net, else linear)"},
  {"exp5.train_frames",        "60000",                  "2000",                   "20",
   "experiment 5: training frames of the agent checked"},
  {"exp5.frames",              "2000",                   "2000",                   "100",
   "experiment 5: frames per controller in the check"},
  {"exp6.cases",               kSixCases,                "m9_r12",                 "m9_r12",
   "experiment 6: cases with the TT gain divided by 10"},
  {"exp6.frames",              "60000",                  "3000",                   "40",
   "experiment 6: training frames (sampled actions for the first half)"},
  {"exp6.seeds",               "3",                      "2",                      "1",
   "experiment 6: agents (seeds)"},
  {"exp7.changes",             "a,b,c,d",                "a,b,c,d",                "a,b,c,d",
   "experiment 7 (M = 9, r0 = 0.12): a wind +90 deg, b speeds 30/30/40 m/s, c r0 0.16, d r0 0.08"},
  {"exp7.frames",              "60000",                  "2000",                   "40",
   "experiment 7: training frames; the change comes at half"},
  {"exp7.seeds",               "3",                      "1",                      "1",
   "experiment 7: agents (seeds); as many from-scratch agents join at the change"},
  {"sac.math",                 "tf32",                   "tf32",                   "fp32",
   "SAC networks' convolutions in experiments 4-8 (GPU; PyTorch allows TF32 in cuDNN by default)"},
  {"exp8.nn_runs",             "9000",                   "2000",                   "3",
   "experiment 8: timed U-Net / U-Net + policy inferences"},
  {"exp8.nn_warmup",           "1000",                   "200",                    "1",
   "experiment 8: warm-up inferences"},
  {"exp8.nn_train_steps",      "200",                    "50",                     "1",
   "experiment 8: timed U-Net training steps"},
  {"exp8.sac_runs",            "1000",                   "200",                    "2",
   "experiment 8: timed SAC updates"},
  {"exp8.sac_warmup",          "50",                     "20",                     "1",
   "experiment 8: warm-up SAC updates"},
  {"exp8.sac_frames",          "200",                    "50",                     "2",
   "experiment 8: timed training frames"},
};
// clang-format on

// Guessed costs on one H100, for the ETA and --dry-run only. Measured ones cite their source.
constexpr double kStartS = 6;                   // guess: process start, CUDA + cuDNN init, cached calibration
constexpr double kDatasetSamplesPerS = 3850;    // 200k samples in 52 s (results/unet_experiments_h100.md)
constexpr double kUNetSamplesPerS = 7100;       // TF32 training, same file
constexpr double kUNetEvalSamplesPerS = 20000;  // guess: the eval pass of an epoch
constexpr int kEarlyStopEpochs = 60;            // guess: epochs until early stopping without a budget
constexpr double kLinearEnvFrameS = 90e-6;      // 87 us per env-frame at B = 64 (results/bench_sim_h100.md)
constexpr double kUNetEnvFrameS = 165e-6;       // 135 envs x 1000 frames in 21.8 s (unet_experiments_h100.md)
constexpr double kRlFrameS = 2e-3;              // guess: env + U-Net + policy of a few envs, per frame (the
                                                // frame is 0.5 ms more than its update: results/sac_h200.md)
constexpr double kSacUpdateTf32S = 13.6e-3;     // one SAC update at batch 256, TF32 NHWC, H100 (results/sac_speed.md);
constexpr double kSacUpdateFp32S = 26.1e-3;     // strict fp32: the agents' updates run one after the other
constexpr double kTrialIterationS = 3e-3;       // guess: one reconstruction trial-iteration (batched)
constexpr double kInferenceS = 0.4e-3;          // U-Net batch-1 inference, GEMM formulation (results/critical_path_h100.md)

std::string number_text(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

std::string seeds_text(long long n) { return std::to_string(n) + (n == 1 ? " seed" : " seeds"); }

std::vector<std::string> split(const std::string& text, char separator) {
  std::vector<std::string> out;
  if (text.empty() || text == "-") return out;
  std::stringstream s(text);
  for (std::string item; std::getline(s, item, separator);)
    if (!item.empty()) out.push_back(item);
  return out;
}

bool contains(const std::vector<long long>& v, long long x) { return std::find(v.begin(), v.end(), x) != v.end(); }

// The args every step of the plan starts with: the subcommand, the system of a case, --device, --set.
class PlanBuilder {
 public:
  PlanBuilder(const PlanValues& v, const PlanSetting& s) : v_(v), s_(s) {}

  std::vector<std::string> command(const std::string& subcommand, const PaperCase& c) const {
    std::vector<std::string> a;
    for (const std::string& word : split(subcommand, ' ')) a.push_back(word);
    if (v_.small_system()) {
      a.insert(a.end(), {s_.configs + "/small.yaml", "--set", "atmosphere.r0_m=" + number_text(c.r0_m()), "--set",
                         "wfs.magnitude=" + std::to_string(c.magnitude)});
    } else {
      a.push_back(s_.configs + "/paper/" + c.name() + ".yaml");
    }
    const std::string device = s_.device.empty() ? v_.text("device") : s_.device;
    if (!device.empty()) a.insert(a.end(), {"--device", device});
    for (const std::string& set : v_.list("sets")) a.insert(a.end(), {"--set", set});
    return a;
  }
  std::string out(const std::string& name) const { return s_.dir + "/" + name; }

  void add(std::vector<Step>& plan, Step step) const {
    step.args.insert(step.args.end(), {"--out", out(step.name)});
    plan.push_back(std::move(step));
  }

 private:
  const PlanValues& v_;
  const PlanSetting& s_;
};

void append(std::vector<std::string>& a, std::initializer_list<std::string> more) { a.insert(a.end(), more); }
void append(std::vector<std::string>& a, const std::vector<std::string>& more) { a.insert(a.end(), more.begin(), more.end()); }
void append_set(std::vector<std::string>& a, const std::string& key, const std::string& value) {
  a.insert(a.end(), {"--set", key + "=" + value});
}
void append_if(std::vector<std::string>& a, const std::string& flag, long long value) {
  if (value > 0) a.insert(a.end(), {flag, std::to_string(value)});
}

double unet_seconds(long long samples, double minutes, long long epochs) {
  const double epoch = 0.8 * samples / kUNetSamplesPerS + 0.2 * samples / kUNetEvalSamplesPerS;
  const double until_stop = epoch * double(epochs > 0 ? epochs : kEarlyStopEpochs);
  return kStartS + (minutes > 0 ? std::min(60 * minutes + epoch, until_stop) : until_stop);
}

// `updates`: agent-frames with an update (the agents update one after the other).
double rl_seconds(long long frames, long long updates, const std::string& math) {
  return kStartS + frames * kRlFrameS + updates * (math == "fp32" ? kSacUpdateFp32S : kSacUpdateTf32S);
}

}  // namespace

const std::vector<PlanParameter>& plan_parameters() { return kParameters; }

const std::string& PlanValues::text(const std::string& key) const {
  auto it = values.find(key);
  if (it == values.end()) fail("reproduce: no plan parameter '", key, "'");
  return it->second;
}

long long PlanValues::integer(const std::string& key) const {
  try {
    size_t used = 0;
    const long long n = std::stoll(text(key), &used);
    if (used == text(key).size()) return n;
  } catch (const std::exception&) {
  }
  fail("reproduce: plan parameter ", key, " = '", text(key), "' is not an integer");
}

double PlanValues::number(const std::string& key) const {
  try {
    size_t used = 0;
    const double x = std::stod(text(key), &used);
    if (used == text(key).size()) return x;
  } catch (const std::exception&) {
  }
  fail("reproduce: plan parameter ", key, " = '", text(key), "' is not a number");
}

std::vector<std::string> PlanValues::list(const std::string& key) const { return split(text(key), ','); }

std::vector<long long> PlanValues::integers(const std::string& key) const {
  std::vector<long long> out;
  for (const std::string& item : list(key)) {
    try {
      size_t used = 0;
      out.push_back(std::stoll(item, &used));
      if (used == item.size()) continue;
    } catch (const std::exception&) {
    }
    fail("reproduce: plan parameter ", key, " = '", text(key), "': '", item, "' is not an integer");
  }
  return out;
}

std::vector<double> PlanValues::numbers(const std::string& key) const {
  std::vector<double> out;
  for (const std::string& item : list(key)) {
    try {
      size_t used = 0;
      out.push_back(std::stod(item, &used));
      if (used == item.size()) continue;
    } catch (const std::exception&) {
    }
    fail("reproduce: plan parameter ", key, " = '", text(key), "': '", item, "' is not a number");
  }
  return out;
}

std::string PlanValues::describe() const {
  std::string s = "size = " + size + "\n";
  for (const PlanParameter& p : kParameters) s += std::string(p.key) + " = " + text(p.key) + "\n";
  return s;
}

PlanValues plan_values(const std::string& size, const std::vector<std::string>& overrides) {
  PlanValues v;
  v.size = size;
  for (const PlanParameter& p : kParameters)
    v.values[p.key] = size == "full" ? p.full : size == "quick" ? p.quick : p.smoke;
  for (const std::string& o : overrides) {
    const size_t eq = o.find('=');
    const std::string key = o.substr(0, eq);
    if (eq == std::string::npos || !v.values.count(key)) {
      std::string keys;
      for (const PlanParameter& p : kParameters) keys += std::string(keys.empty() ? "" : ", ") + p.key;
      fail("--param '", o, "': expected KEY=VALUE with KEY one of: ", keys);
    }
    v.values[key] = o.substr(eq + 1);
  }
  return v;
}

PaperCase parse_case(const std::string& text) {
  PaperCase c;
  char tail = 0;
  if (std::sscanf(text.c_str(), "m%d_r%d%c", &c.magnitude, &c.r0_cm, &tail) != 2 ||
      (c.magnitude != 0 && c.magnitude != 9) || (c.r0_cm != 8 && c.r0_cm != 12 && c.r0_cm != 16))
    fail("reproduce: case '", text, "': expected m{0|9}_r{8|12|16}, e.g. m9_r12 (a configs/paper file)");
  return c;
}

CaseGains best_gains(const PaperCase& c) {
  if (c.magnitude == 9) return c.r0_cm == 16 ? CaseGains{0.3, 0.4} : CaseGains{0.5, 0.4};
  return c.r0_cm == 8 ? CaseGains{0.3, 0.99} : CaseGains{0.3, 0.8};
}

const std::vector<ChangeCase>& change_cases() {
  static const std::vector<ChangeCase> cases = {
      {"a", "wind_direction", "every layer's wind direction + 90 deg", {"sac.change.wind_direction_offset_deg=90"}},
      {"b", "wind_speed", "wind speeds (15, 15, 35) -> (30, 30, 40) m/s", {"sac.change.wind_speeds_mps=30,30,40"}},
      {"c", "r0", "r0 0.12 -> 0.16 m", {"sac.change.r0_m=0.16"}},
      {"d", "r0", "r0 0.12 -> 0.08 m", {"sac.change.r0_m=0.08"}},
  };
  return cases;
}

std::vector<Step> build_plan(const PlanValues& v, const PlanSetting& s) {
  const PlanBuilder b(v, s);
  std::vector<Step> plan;
  const std::vector<long long> unet_magnitudes = v.integers("unet.magnitudes");
  const long long samples = v.integer("unet.samples");
  const double minutes = v.number("unet.minutes");
  const long long epochs = v.integer("unet.epochs");
  const std::string r0_list = v.text("exp2.r0");
  const std::vector<double> r0s = v.numbers("exp2.r0");
  const std::string sac_math = v.text("sac.math");
  auto need_unet = [&](long long m, const std::string& who) {
    STREHL_REQUIRE(contains(unet_magnitudes, m), "reproduce: ", who, " needs the U-Net of M = ", m,
                   ", but unet.magnitudes is '", v.text("unet.magnitudes"), "'");
    return "unet-m" + std::to_string(m);
  };
  // A dataset and a U-Net trained on it; returns the U-Net step's name.
  auto add_unet = [&](const std::string& prefix, int m, long long n, int experiment) {
    Step data{prefix + "-data", experiment, "dataset M=" + std::to_string(m) + ", " + std::to_string(n) + " samples"};
    data.args = b.command("dataset", {m, 12});
    append(data.args, {"--size", std::to_string(n), "--float16"});
    append_if(data.args, "--batch", v.integer("dataset.batch"));
    append_if(data.args, "--shard", v.integer("dataset.shard"));
    data.estimate_s = kStartS + n / kDatasetSamplesPerS;
    b.add(plan, data);
    Step unet{prefix, experiment, "train-unet M=" + std::to_string(m) + " on " + std::to_string(n) + " samples"};
    unet.args = b.command("train-unet", {m, 12});
    append(unet.args, {"--data", b.out(data.name)});
    if (v.text("unet.math") != "fp32") append_set(unet.args, "unet.math", v.text("unet.math"));
    if (minutes > 0) append(unet.args, {"--max-minutes", number_text(minutes)});
    append_if(unet.args, "--epochs", epochs);
    unet.needs = {data.name};
    unet.clear_after = b.out(data.name);
    unet.estimate_s = unet_seconds(n, minutes, epochs);
    b.add(plan, unet);
    return unet.name;
  };
  auto case_text = [](const PaperCase& c) {
    return "M=" + std::to_string(c.magnitude) + " r0=" + number_text(c.r0_m());
  };
  // train-rl on top of the linear + U-Net integrator of the case, at its best gains.
  auto rl_command = [&](const PaperCase& c, const std::string& who, long long seeds, long long frames) {
    std::vector<std::string> a = b.command("train-rl", c);
    const CaseGains g = best_gains(c);
    append_set(a, "control.controller", "unet+linear");
    append_set(a, "control.unet", b.out(need_unet(c.magnitude, who)));
    append_set(a, "control.gain_nl", number_text(g.nl));
    append_set(a, "control.gain_hddm", number_text(g.lin));
    append_set(a, "control.gain_tt", number_text(g.lin));
    if (sac_math != "fp32") append_set(a, "sac.math", sac_math);
    append(a, {"--seeds", std::to_string(seeds), "--baseline", "--frames", std::to_string(frames)});
    return a;
  };

  for (long long m : unet_magnitudes) add_unet("unet-m" + std::to_string(m), int(m), samples, 0);

  // Experiment 1: open-loop accuracy per magnitude with a U-Net.
  for (long long m : unet_magnitudes) {
    Step st{"exp1-m" + std::to_string(m), 1, "eval-reconstruction M=" + std::to_string(m)};
    st.args = b.command("eval-reconstruction", {int(m), 12});
    append(st.args, {"--unet", b.out("unet-m" + std::to_string(m)), "--shapes", v.text("exp1.shapes"), "--iterations",
                     v.text("exp1.iterations"), "--no-plot"});
    st.needs = {"unet-m" + std::to_string(m)};
    st.estimate_s = kStartS + 8 * 2 * v.integer("exp1.shapes") * v.integer("exp1.iterations") * kTrialIterationS;
    b.add(plan, st);
  }

  // Experiment 2: closed-loop gain scans per controller, best gains on fresh seeds.
  const long long seeds = v.integer("exp2.seeds"), frames = v.integer("exp2.frames"), eval = v.integer("exp2.eval_seeds");
  for (long long m : v.integers("exp2.magnitudes")) {
    const std::string M = std::to_string(m);
    struct Scan {
      const char* suffix;
      const char* controller;
      std::string nl, lin;
    };
    for (const Scan& scan : {Scan{"linear", "linear", "", v.text("exp2.linear_gains")},
                             Scan{"unet", "unet", v.text("exp2.unet_nl_gains"), ""},
                             Scan{"unet_linear", "unet+linear", v.text("exp2.combined_nl_gains"),
                                  v.text("exp2.combined_gains")}}) {
      Step st{"exp2-m" + M + "-" + scan.suffix, 2, "scan-gain M=" + M + " " + scan.controller};
      st.args = b.command("scan-gain", {int(m), 12});
      append(st.args, {"--controller", scan.controller});
      if (std::string(scan.controller) != "linear") {
        const std::string unet = need_unet(m, "experiment 2 (" + std::string(scan.controller) + ")");
        append_set(st.args, "control.unet", b.out(unet));
        st.needs = {unet};
        append(st.args, {"--nl-gains", scan.nl});
      }
      if (!scan.lin.empty()) append(st.args, {"--gains", scan.lin});
      append(st.args, {"--vary", "r0=" + r0_list, "--seeds", std::to_string(seeds), "--frames", std::to_string(frames),
                       "--eval-seeds", std::to_string(eval)});
      const double gains = double(std::max<size_t>(1, split(scan.nl, ',').size()) *
                                  std::max<size_t>(1, split(scan.lin, ',').size()));
      const double env_frame = std::string(scan.controller) == "linear" ? kLinearEnvFrameS : kUNetEnvFrameS;
      st.estimate_s = kStartS + r0s.size() * (gains * seeds + eval) * frames * env_frame;
      b.add(plan, st);
    }
  }

  // Experiment 3: dataset sizes; per size a U-Net on the same budget, then linear + U-Net at fixed gains.
  for (long long m : v.integers("exp3.magnitudes")) {
    const std::string M = std::to_string(m);
    const CaseGains g = best_gains({int(m), 12});
    for (long long n : v.integers("exp3.sizes")) {
      const std::string prefix = "exp3-m" + M + "-n" + std::to_string(n);
      const std::string unet =
          n == samples && contains(unet_magnitudes, m) ? "unet-m" + M : add_unet(prefix + "-unet", int(m), n, 3);
      Step st{prefix + "-loop", 3, "scan-gain M=" + M + " with the U-Net of " + std::to_string(n) + " samples"};
      st.args = b.command("scan-gain", {int(m), 12});
      append(st.args, {"--controller", "unet+linear"});
      append_set(st.args, "control.unet", b.out(unet));
      append(st.args, {"--nl-gains", number_text(g.nl), "--gains", number_text(g.lin), "--vary", "r0=" + r0_list,
                       "--seeds", "1", "--frames", std::to_string(frames), "--eval-seeds", std::to_string(eval)});
      st.needs = {unet};
      st.estimate_s = kStartS + r0s.size() * (1 + eval) * frames * kUNetEnvFrameS;
      b.add(plan, st);
    }
  }

  // Experiment 4: RL vs the linear + U-Net integrator per case.
  const long long rl_frames = v.integer("exp4.frames"), rl_seeds = v.integer("exp4.seeds");
  for (const std::string& name : v.list("exp4.cases")) {
    const PaperCase c = parse_case(name);
    Step st{"exp4-" + c.name(), 4, "train-rl " + case_text(c) + ", " + seeds_text(rl_seeds) + " + baseline"};
    st.args = rl_command(c, "experiment 4", rl_seeds, rl_frames);
    append_set(st.args, "sac.explore_frames", std::to_string(rl_frames / 2));
    st.needs = {"unet-m" + std::to_string(c.magnitude)};
    st.estimate_s = rl_seconds(rl_frames, rl_frames * rl_seeds, sac_math);
    b.add(plan, st);
  }

  // Experiment 5: an agent on the linear + U-Net integrator of the case (the paper's) when the plan
  // trains that magnitude's U-Net, else on the linear integrator (quick: M = 9's U-Net only), then
  // the per-mode check on the same z.
  {
    const PaperCase c = parse_case(v.text("exp5.case"));
    const long long train = v.integer("exp5.train_frames");
    const bool with_unet = contains(unet_magnitudes, c.magnitude);
    Step agent{"exp5-agent", 5,
               "train-rl " + case_text(c) + " on the " + (with_unet ? "linear + U-Net" : "linear") + " integrator, 1 seed"};
    agent.args = b.command("train-rl", c);
    std::vector<std::string> z;  // the reconstruction both steps use
    if (with_unet) {
      const CaseGains g = best_gains(c);
      append_set(z, "control.controller", "unet+linear");
      append_set(z, "control.unet", b.out("unet-m" + std::to_string(c.magnitude)));
      append_set(z, "control.gain_nl", number_text(g.nl));
      append_set(z, "control.gain_hddm", number_text(g.lin));
      append_set(z, "control.gain_tt", number_text(g.lin));
      agent.needs = {"unet-m" + std::to_string(c.magnitude)};
    }
    append(agent.args, z);
    if (sac_math != "fp32") append_set(agent.args, "sac.math", sac_math);
    append(agent.args, {"--seeds", "1", "--frames", std::to_string(train)});
    append_set(agent.args, "sac.explore_frames", std::to_string(train / 2));
    agent.estimate_s = rl_seconds(train, train, sac_math);
    b.add(plan, agent);
    Step check{"exp5-check", 5, "predictive-check " + case_text(c)};
    check.args = b.command("predictive-check", c);
    append(check.args, z);
    append(check.args, {"--frames", v.text("exp5.frames"), "--agents", b.out(agent.name)});
    check.needs = agent.needs;
    check.needs.push_back(agent.name);
    check.estimate_s = kStartS + 4 * v.integer("exp5.frames") * 1e-3;
    b.add(plan, check);
  }

  // Experiment 6: experiment 4 with the integrator's TT gain divided by 10.
  const long long tt_frames = v.integer("exp6.frames"), tt_seeds = v.integer("exp6.seeds");
  for (const std::string& name : v.list("exp6.cases")) {
    const PaperCase c = parse_case(name);
    Step st{"exp6-" + c.name(), 6, "train-rl " + case_text(c) + ", " + seeds_text(tt_seeds) + " + baseline, TT gain / 10"};
    st.args = rl_command(c, "experiment 6", tt_seeds, tt_frames);
    append_set(st.args, "control.tt_gain_factor", "0.1");
    append_set(st.args, "sac.explore_frames", std::to_string(tt_frames / 2));
    st.needs = {"unet-m" + std::to_string(c.magnitude)};
    st.estimate_s = rl_seconds(tt_frames, tt_frames * tt_seeds, sac_math);
    b.add(plan, st);
  }

  // Experiment 7: a change of conditions at half the run, against agents from scratch.
  const long long change_frames = v.integer("exp7.frames"), change_seeds = v.integer("exp7.seeds");
  for (const std::string& label : v.list("exp7.changes")) {
    auto it = std::find_if(change_cases().begin(), change_cases().end(),
                           [&](const ChangeCase& c) { return c.label == label; });
    STREHL_REQUIRE(it != change_cases().end(), "reproduce: exp7.changes '", v.text("exp7.changes"), "': '", label,
                   "' is not one of a (wind direction), b (wind speed), c (r0 0.16), d (r0 0.08)");
    const PaperCase c{9, 12};
    std::string suffix = it->kind;
    if (it->kind == "r0") suffix += "_" + it->sets[0].substr(it->sets[0].find("0."));
    Step st{"exp7-" + label + "-" + suffix, 7, "train-rl " + case_text(c) + ", " + seeds_text(change_seeds) + ", change (" + label + "): " +
                                                   it->description};
    st.args = rl_command(c, "experiment 7", change_seeds, change_frames);
    append_set(st.args, "sac.change.frame", std::to_string(change_frames / 2));
    append_set(st.args, "sac.change.kind", it->kind);
    for (const std::string& set : it->sets) append_set(st.args, set.substr(0, set.find('=')), set.substr(set.find('=') + 1));
    st.needs = {"unet-m9"};
    st.estimate_s = rl_seconds(change_frames, change_frames * change_seeds * 3 / 2, sac_math);
    b.add(plan, st);
  }

  // Experiment 8: timing of the critical path's networks and of the SAC update.
  {
    const PaperCase c{9, 12};
    Step nn{"exp8-nn", 8, "bench nn (U-Net, U-Net + policy latency)"};
    nn.args = b.command("bench nn", c);
    if (v.text("unet.math") != "fp32") append_set(nn.args, "unet.math", v.text("unet.math"));
    append_if(nn.args, "--runs", v.integer("exp8.nn_runs"));
    append_if(nn.args, "--warmup", v.integer("exp8.nn_warmup"));
    append_if(nn.args, "--train-steps", v.integer("exp8.nn_train_steps"));
    nn.estimate_s = kStartS + 3 * (v.integer("exp8.nn_runs") + v.integer("exp8.nn_warmup")) * kInferenceS +
                    v.integer("exp8.nn_train_steps") * 7e-3;
    b.add(plan, nn);
    Step path{"exp8-path", 8, "bench critical-path (camera image -> command: U-Net, linear, policy, integrator)"};
    path.args = b.command("bench critical-path", c);
    if (sac_math != "fp32") append_set(path.args, "sac.math", sac_math);  // the loop's U-Net stays fp32
    append_if(path.args, "--runs", v.integer("exp8.nn_runs"));
    append_if(path.args, "--warmup", v.integer("exp8.nn_warmup"));
    path.estimate_s = kStartS + 2 * (v.integer("exp8.nn_runs") + v.integer("exp8.nn_warmup")) * (kInferenceS + 1e-3);
    b.add(plan, path);
    Step sac{"exp8-sac", 8, "bench sac (SAC update at batch 256)"};
    sac.args = b.command("bench sac", c);
    if (sac_math != "fp32") append_set(sac.args, "sac.math", sac_math);
    append_if(sac.args, "--runs", v.integer("exp8.sac_runs"));
    append_if(sac.args, "--warmup", v.integer("exp8.sac_warmup"));
    append_if(sac.args, "--frames", v.integer("exp8.sac_frames"));
    sac.estimate_s = kStartS + (v.integer("exp8.sac_runs") + v.integer("exp8.sac_warmup") + v.integer("exp8.sac_frames")) *
                                   (sac_math == "fp32" ? kSacUpdateFp32S : kSacUpdateTf32S);
    b.add(plan, sac);
  }
  return plan;
}

std::string duration_text(double seconds) {
  char buf[32];
  const long s = std::lround(std::max(0.0, seconds));
  if (s < 60)
    std::snprintf(buf, sizeof buf, "%lds", s);
  else if (s < 3600)
    std::snprintf(buf, sizeof buf, "%ldm%02lds", s / 60, s % 60);
  else
    std::snprintf(buf, sizeof buf, "%ldh%02ldm", s / 3600, (s / 60) % 60);
  return buf;
}

}  // namespace strehl::cli
