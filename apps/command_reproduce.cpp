// strehl reproduce --out DIR [--quick | --smoke] [--only 1,4,8] [--force] [--dry-run]: the paper's
// experiments 1-8 (SPEC.md section 6) in one command. The plan (apps/reproduce_plan.h) is an ordered
// list of steps, each one strehl subcommand run as a child process of this binary with its output in
// DIR/<step>/ and its stdout + stderr in DIR/logs/<step>.log. A finished step leaves DIR/<step>/.done
// and is skipped by the next invocation on the same DIR (--force reruns it), so an interrupted or
// failed run loses no finished result; a failed step is reported and the steps that do not need it go
// on. DIR/report.md and DIR/summary.csv are written at the end, also after failures
// (apps/reproduce_report.h).
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <set>
#include <sstream>

#include "apps/cli_common.h"
#include "apps/reproduce_plan.h"
#include "apps/reproduce_report.h"
#include "engine/core/error.h"

extern char** environ;

namespace strehl::cli {

namespace {

namespace fs = std::filesystem;

struct ReproduceOptions {
  std::string out;
  bool quick = false, smoke = false, force = false, dry_run = false, plots = true;
  std::string only;
  std::string device;
  std::vector<std::string> params;
};

double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

std::string command_line(const Step& s) {
  std::string line = "strehl";
  for (const std::string& a : s.args) line += " " + a;
  return line;
}

// "1,4,8" -> {1, 4, 8}; anything outside 1..8 is refused, naming the allowed values.
std::set<int> parse_only(const std::string& text) {
  std::set<int> out;
  std::stringstream s(text);
  for (std::string item; std::getline(s, item, ',');) {
    int e = 0;
    size_t used = 0;
    try {
      e = std::stoi(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used != item.size() || item.empty() || e < 1 || e > 8)
      fail("--only '", text, "': '", item, "' is not an experiment; allowed: 1, 2, 3, 4, 5, 6, 7, 8, comma-separated "
           "(e.g. --only 1,4,8)");
    out.insert(e);
  }
  if (out.empty()) fail("--only '", text, "': name at least one experiment of 1, 2, 3, 4, 5, 6, 7, 8 (e.g. --only 1,4,8)");
  return out;
}

// The configs/ folder: $STREHL_SOURCE_DIR, the working directory, else the source tree of this build.
std::string find_configs() {
  std::vector<std::string> candidates;
  if (const char* env = std::getenv("STREHL_SOURCE_DIR"); env && *env) candidates.push_back(std::string(env) + "/configs");
  candidates.push_back("configs");
  candidates.push_back(std::string(STREHL_SOURCE_DIR_DEFAULT) + "/configs");
  for (const std::string& c : candidates)
    if (fs::exists(c + "/paper/m9_r12.yaml") && fs::exists(c + "/small.yaml")) return c;
  fail("reproduce: no configs/ folder with paper/m9_r12.yaml and small.yaml in $STREHL_SOURCE_DIR, the working "
       "directory or ", STREHL_SOURCE_DIR_DEFAULT, "; run from the source tree or set STREHL_SOURCE_DIR");
}

// The running step's process and the first SIGINT / SIGTERM / SIGHUP reproduce got: a signal is passed
// on to the step (`timeout` signals reproduce alone), the report is still written, and the rerun
// continues from the finished steps.
volatile sig_atomic_t g_child = 0;
volatile sig_atomic_t g_signal = 0;

void forward_signal(int signal) {
  if (g_signal == 0) g_signal = signal;
  if (g_child > 0) ::kill(pid_t(g_child), signal);
}

struct SignalForwarding {
  struct sigaction previous[3];
  static constexpr int kSignals[3] = {SIGINT, SIGTERM, SIGHUP};
  SignalForwarding() {
    struct sigaction action {};
    action.sa_handler = forward_signal;
    sigemptyset(&action.sa_mask);
    for (int i = 0; i < 3; ++i) sigaction(kSignals[i], &action, &previous[i]);
  }
  ~SignalForwarding() {
    for (int i = 0; i < 3; ++i) sigaction(kSignals[i], &previous[i], nullptr);
  }
};

// Runs this binary with `args`, stdin from /dev/null, stdout and stderr into `log`; the exit code
// (128 + signal when killed).
int run_child(const std::vector<std::string>& args, const std::string& log) {
  const std::string exe = fs::read_symlink("/proc/self/exe").string();
  std::vector<char*> argv{const_cast<char*>(exe.c_str())};
  for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_addopen(&actions, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&actions, 1, 2);
  pid_t pid = 0;
  const int rc = posix_spawn(&pid, exe.c_str(), &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  if (rc != 0) fail("reproduce: cannot start ", exe, ": ", std::strerror(rc));
  g_child = pid;
  if (g_signal != 0) ::kill(pid, g_signal);  // a signal that came while it started
  int status = 0;
  while (waitpid(pid, &status, 0) < 0)
    if (errno != EINTR) fail("reproduce: waiting for ", exe, ": ", std::strerror(errno));
  g_child = 0;
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  return 255;
}

// The last `count` non-empty lines of a log, each cut to 240 characters.
std::string log_tail(const std::string& path, size_t count) {
  std::ifstream f(path);
  std::vector<std::string> lines;
  for (std::string line; std::getline(f, line);) {
    while (!line.empty() && (line.back() == '\r' || line.back() == ' ')) line.pop_back();
    const size_t cr = line.rfind('\r');  // a redrawn progress line: its last state
    if (cr != std::string::npos) line = line.substr(cr + 1);
    if (!line.empty()) lines.push_back(line.size() > 240 ? line.substr(0, 240) + " ..." : line);
  }
  std::string out;
  for (size_t i = lines.size() > count ? lines.size() - count : 0; i < lines.size(); ++i) out += "    " + lines[i] + "\n";
  return out.empty() ? "    (the log is empty)\n" : out;
}

void print_dry_run(const PlanValues& values, const std::vector<Step>& plan, const std::vector<bool>& selected) {
  std::cout << "reproduce: size " << values.size << "; parameters (apps/reproduce_plan.cpp, --param KEY=VALUE overrides):\n";
  for (const PlanParameter& p : plan_parameters())
    std::printf("  %-24s %-34s %s\n", p.key, ("'" + values.text(p.key) + "'").c_str(), p.meaning);
  double total = 0;
  int n = 0;
  std::cout << "steps (estimate: guessed seconds on one H100):\n";
  for (size_t i = 0; i < plan.size(); ++i) {
    if (!selected[i]) continue;
    total += plan[i].estimate_s;
    std::printf("  %2d. [exp %d] %-28s ~%-7s %s\n", ++n, plan[i].experiment, plan[i].name.c_str(),
                duration_text(plan[i].estimate_s).c_str(), command_line(plan[i]).c_str());
  }
  std::cout << "reproduce: " << n << " steps, about " << duration_text(total) << " on one H100 (a guess)\n";
}

void run_reproduce(const ReproduceOptions& o) {
  const double start = now_s();
  if (o.quick && o.smoke)
    fail("reproduce: --quick and --smoke exclude each other; the sizes are: full (no flag, the paper's counts), --quick "
         "(under 30 min on one H100), --smoke (the small system on the CPU)");
  const std::string size = o.smoke ? "smoke" : o.quick ? "quick" : "full";
  const std::set<int> only = o.only.empty() ? std::set<int>{1, 2, 3, 4, 5, 6, 7, 8} : parse_only(o.only);
  const PlanValues values = plan_values(size, o.params);
  PlanSetting setting{o.out, find_configs(), o.device};
  while (setting.dir.size() > 1 && setting.dir.back() == '/') setting.dir.pop_back();
  const std::vector<Step> plan = build_plan(values, setting);

  // The selected experiments' steps and every step they need.
  std::vector<bool> selected(plan.size(), false);
  std::set<std::string> wanted;
  for (size_t i = plan.size(); i-- > 0;)
    if (only.count(plan[i].experiment) || wanted.count(plan[i].name)) {
      selected[i] = true;
      wanted.insert(plan[i].needs.begin(), plan[i].needs.end());
    }
  if (o.dry_run) {
    print_dry_run(values, plan, selected);
    return;
  }

  prepare_output_dir(setting.dir);
  const std::string parameters = values.describe(), parameters_path = setting.dir + "/parameters.txt";
  if (fs::exists(parameters_path) && !o.force) {
    std::ifstream f(parameters_path);
    std::stringstream old;
    old << f.rdbuf();
    if (old.str() != parameters) {
      std::stringstream a(old.str()), b(parameters);
      std::string la, lb;
      while (std::getline(a, la) && std::getline(b, lb) && la == lb) {
      }
      fail("reproduce: ", setting.dir, " holds steps made with other parameters ('", la, "' there, '", lb,
           "' now): use another --out, or --force to redo every step");
    }
  }
  std::ofstream(parameters_path) << parameters;
  fs::create_directories(setting.dir + "/logs");

  const SignalForwarding forwarding;
  std::vector<StepOutcome> outcomes(plan.size());
  auto is_done = [&](size_t i) { return fs::exists(setting.dir + "/" + plan[i].name + "/.done"); };
  int total = 0;
  for (size_t i = 0; i < plan.size(); ++i) total += selected[i];
  std::cerr << "reproduce: size " << size << ", " << total << " steps, writing to " << setting.dir << "\n";
  double measured = 0, estimated = 0;  // over the steps this invocation ran: the ETA's scale
  int index = 0, failures = 0;
  std::vector<std::string> failed_names;
  for (size_t i = 0; i < plan.size() && g_signal == 0; ++i) {
    if (!selected[i]) continue;
    const Step& step = plan[i];
    ++index;
    const std::string prefix = "reproduce: step " + std::to_string(index) + "/" + std::to_string(total) + " " + step.name;
    if (!o.force && is_done(i)) {
      outcomes[i].state = StepOutcome::State::done_before;
      std::cerr << prefix << ": skipped (done earlier: " << step.name << "/.done)\n";
      continue;
    }
    std::string blocker;
    for (const std::string& need : step.needs)
      for (size_t j = 0; j < i; ++j)
        if (plan[j].name == need && (outcomes[j].state == StepOutcome::State::failed ||
                                     outcomes[j].state == StepOutcome::State::blocked || !is_done(j)))
          blocker = need;
    if (!blocker.empty()) {
      outcomes[i] = {StepOutcome::State::blocked, 0, 0, blocker};
      std::cerr << prefix << ": not run, it needs " << blocker << ", which did not finish\n";
      continue;
    }
    double remaining = 0;
    for (size_t j = i; j < plan.size(); ++j)
      if (selected[j] && (o.force || !is_done(j))) remaining += plan[j].estimate_s;
    const double scale = estimated > 0 ? measured / estimated : 1.0;
    std::cerr << prefix << " [exp " << step.experiment << "] " << step.what << " (elapsed "
              << duration_text(now_s() - start) << ", ETA " << duration_text(remaining * scale)
              << (estimated > 0 ? "" : " by the H100 guesses") << ")\n";
    const std::string dir = setting.dir + "/" + step.name, log = setting.dir + "/logs/" + step.name + ".log";
    fs::remove_all(dir);  // a partial result of an interrupted or failed run
    fs::create_directories(dir);
    const double t0 = now_s();
    const int code = run_child(step.args, log);
    const double seconds = now_s() - t0;
    if (g_signal != 0 && code != 0) {
      outcomes[i] = {StepOutcome::State::failed, code, seconds, "interrupted"};
      std::cerr << prefix << ": interrupted by signal " << int(g_signal) << " after " << duration_text(seconds) << "\n";
      break;
    }
    if (code == 0) {
      std::ofstream(dir + "/.done") << "command: " << command_line(step) << "\nseconds: " << seconds << "\n";
      outcomes[i] = {StepOutcome::State::done_now, 0, seconds, ""};
      measured += seconds;
      estimated += step.estimate_s;
      std::cerr << prefix << ": done in " << duration_text(seconds) << "\n";
      if (!step.clear_after.empty()) {
        int removed = 0;
        for (const auto& entry : fs::directory_iterator(step.clear_after))
          if (entry.path().extension() == ".npy") removed += fs::remove(entry.path());
        if (removed)
          std::cerr << "reproduce: removed the " << removed << " .npy shards of " << step.clear_after
                    << " (its U-Net is trained)\n";
      }
    } else {
      ++failures;
      failed_names.push_back(step.name);
      outcomes[i] = {StepOutcome::State::failed, code, seconds, log_tail(log, 6)};
      std::cerr << prefix << ": FAILED (exit " << code << ") after " << duration_text(seconds) << "; the last lines of "
                << log << ":\n"
                << outcomes[i].detail << "reproduce: going on with the steps that do not need it\n";
    }
  }

  ReportInput report{setting.dir, &values, &plan, &outcomes, now_s() - start, o.plots};
  const std::vector<std::string> verdicts = write_report(report);
  std::cerr << "reproduce: wrote " << setting.dir << "/report.md and summary.csv in " << duration_text(now_s() - start)
            << "; verdicts:";
  for (int e = 1; e <= 8; ++e) std::cerr << (e > 1 ? "," : "") << " " << e << " " << verdicts[e];
  std::cerr << "\n";
  if (g_signal != 0)
    fail("reproduce: interrupted by signal ", int(g_signal), "; the report marks what is missing; rerun the same command "
         "to go on from the finished steps");
  if (failures > 0) {
    std::string names;
    for (const std::string& n : failed_names) names += (names.empty() ? "" : ", ") + n;
    fail("reproduce: ", failures, " step(s) failed (", names, "); see ", setting.dir,
         "/logs/; the report marks what is missing; rerun the same command to retry only what did not finish");
  }
}

}  // namespace

void register_reproduce(CLI::App& app) {
  auto o = std::make_shared<ReproduceOptions>();
  auto* cmd = app.add_subcommand("reproduce", "the paper's experiments 1-8 in one command: every step's outputs, "
                                              "report.md with each table, figure, claim and verdict");
  cmd->add_option("--out", o->out, "output directory (a rerun on it skips the finished steps)")->required();
  cmd->add_flag("--quick", o->quick, "the quick size: under 30 minutes on one H100 (fewer cases, frames and samples)");
  cmd->add_flag("--smoke", o->smoke, "the smoke size: configs/small.yaml and tiny counts on the CPU (CI)");
  cmd->add_option("--only", o->only, "experiments to run, e.g. 1,4,8 (with the steps they need); default all of 1-8");
  cmd->add_flag("--force", o->force, "rerun finished steps too");
  cmd->add_flag("--dry-run", o->dry_run, "print the parameters and the steps with their commands, run nothing");
  cmd->add_flag("!--no-plots", o->plots, "write the report without drawing the figures");
  cmd->add_option("--device", o->device, "device of every step: auto, cpu or cuda (default: the size's)")
      ->check(CLI::IsMember({"auto", "cpu", "cuda"}));
  cmd->add_option("--param", o->params, "override a plan parameter, KEY=VALUE (repeatable; --dry-run lists the keys)");
  cmd->callback([o] { run_reproduce(*o); });
}

}  // namespace strehl::cli
