// `strehl reproduce` end to end on the CPU: the smoke size (configs/small.yaml, tiny counts) runs all
// eight experiments, writes a report with a section per experiment and every step's outputs, and a
// second invocation on the same folder skips every step; a failed step is reported and blocks only the
// steps that need it; bad arguments are refused naming what is allowed.
#include <chrono>
#include <filesystem>
#include <fstream>

#include "tests/test_support.h"

namespace strehl {
namespace {

namespace fs = std::filesystem;

// Passive OpenMP waits: on a busy 2-core machine spinning threads make the CPU steps several times slower.
std::string environment(const std::string& name) {
  return "OMP_WAIT_POLICY=passive STREHL_CACHE=" + ::testing::TempDir() + "/strehl_reproduce_cache_" + name;
}

size_t count(const std::string& text, const std::string& what) {
  size_t n = 0;
  for (size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + what.size())) ++n;
  return n;
}

TEST(Reproduce, SmokeRunsEveryExperimentThenSkipsEveryStep) {
  const std::string out = ::testing::TempDir() + "/strehl_reproduce_smoke";
  fs::remove_all(out);
  const auto first = testing::run_strehl("reproduce --smoke --out " + out, environment("smoke"));
  ASSERT_EQ(first.code, 0) << first.output;
  const std::string report = testing::read_text(out + "/report.md");
  for (int e = 1; e <= 8; ++e) EXPECT_NE(report.find("## Experiment " + std::to_string(e) + ":"), std::string::npos) << e;
  EXPECT_EQ(count(report, "**Verdict: "), 8u) << report;
  EXPECT_EQ(count(report, "**Paper:** "), 8u);
  EXPECT_EQ(report.find("Missing:"), std::string::npos) << report;
  EXPECT_NE(report.find("Steps: 21 of 21 done."), std::string::npos) << report.substr(0, 600);

  // Every step's folder has its command's outputs, its .done and its log.
  const std::vector<std::pair<std::string, std::string>> outputs = {
      {"unet-m9", "unet_best.safetensors"},
      {"exp1-m9", "summary.csv"},
      {"exp2-m9-linear", "best.csv"},
      {"exp2-m9-unet", "best.csv"},
      {"exp2-m9-unet_linear", "best.csv"},
      {"exp3-m9-n40-unet", "unet_best.safetensors"},
      {"exp3-m9-n40-loop", "best.csv"},
      {"exp3-m9-n48-loop", "best.csv"},
      {"exp4-m9_r12", "metrics.csv"},
      {"exp5-agent", "agents/agent_0.safetensors"},
      {"exp5-check", "modes.csv"},
      {"exp6-m9_r12", "metrics.csv"},
      {"exp7-a-wind_direction", "metrics.csv"},
      {"exp7-b-wind_speed", "metrics.csv"},
      {"exp7-c-r0_0.16", "metrics.csv"},
      {"exp7-d-r0_0.08", "metrics.csv"},
      {"exp8-nn", "bench_nn.csv"},
      {"exp8-sac", "bench_sac.csv"}};
  for (const auto& [step, file] : outputs) {
    EXPECT_TRUE(fs::exists(out + "/" + step + "/" + file)) << step << "/" << file;
    EXPECT_TRUE(fs::exists(out + "/" + step + "/.done")) << step;
    EXPECT_TRUE(fs::exists(out + "/logs/" + step + ".log")) << step;
  }
  EXPECT_NE(testing::read_text(out + "/exp7-c-r0_0.16/metrics.csv").find(",scratch,"), std::string::npos);
  EXPECT_NE(testing::read_text(out + "/exp6-m9_r12/config.yaml").find("tt_gain_factor: 0.1"), std::string::npos);
  for (const auto& entry : fs::directory_iterator(out + "/unet-m9-data"))
    EXPECT_NE(entry.path().extension(), ".npy") << "the dataset shards stay after the U-Net trained: " << entry.path();

  // summary.csv: an overall verdict row per experiment; the report's tables as numbers.
  const std::string summary = testing::read_text(out + "/summary.csv");
  EXPECT_EQ(summary.substr(0, summary.find('\n')), "experiment,kind,case,metric,value,std,note");
  for (int e = 1; e <= 8; ++e)
    EXPECT_NE(summary.find("\n" + std::to_string(e) + ",verdict,overall,claim,"), std::string::npos) << e;
  EXPECT_NE(summary.find("\n4,value,m9_r12,sr_le_rl_final,"), std::string::npos);
  EXPECT_NE(summary.find("\n5,value,rl_delay2,mean_l1_to_delay0,"), std::string::npos);
  if (testing::have_matplotlib())
    for (const char* png : {"exp1_reconstruction", "exp2_closed_loop", "exp3_dataset_size", "exp4_rl_curves",
                            "exp5_predictive_check", "exp6_rl_tt_curves", "exp7_changing_conditions", "exp8_timing"})
      EXPECT_TRUE(fs::exists(out + "/figures/" + png + ".png")) << png << "\n" << first.output;

  // The same command again: every step is skipped, the report is rewritten.
  const auto start = std::chrono::steady_clock::now();
  const auto second = testing::run_strehl("reproduce --smoke --no-plots --out " + out, environment("smoke"));
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  ASSERT_EQ(second.code, 0) << second.output;
  EXPECT_EQ(count(second.output, ": skipped (done earlier"), 21u) << second.output;
  EXPECT_EQ(count(second.output, " done in "), 0u) << second.output;
  EXPECT_LT(seconds, 20.0);
  EXPECT_NE(testing::read_text(out + "/report.md").find("Steps: 21 of 21 done."), std::string::npos);
}

TEST(Reproduce, AFailedStepIsReportedAndBlocksOnlyWhatNeedsIt) {
  const std::string out = ::testing::TempDir() + "/strehl_reproduce_failure";
  fs::remove_all(out);
  // --frames -1 is refused by train-rl: exp5-agent fails, exp5-check (which needs it) does not run.
  const auto failed = testing::run_strehl("reproduce --smoke --only 5,8 --no-plots --param exp5.train_frames=-1 --out " + out,
                                          environment("failure"));
  EXPECT_NE(failed.code, 0);
  EXPECT_NE(failed.output.find("exp5-agent: FAILED (exit"), std::string::npos) << failed.output;
  EXPECT_NE(failed.output.find("exp5-check: not run, it needs exp5-agent"), std::string::npos) << failed.output;
  EXPECT_NE(failed.output.find("1 step(s) failed (exp5-agent)"), std::string::npos) << failed.output;
  EXPECT_TRUE(fs::exists(out + "/exp8-sac/.done")) << "a step that does not need the failed one runs";
  const std::string report = testing::read_text(out + "/report.md");
  EXPECT_NE(report.find("`exp5-agent`: failed (exit"), std::string::npos) << report;
  EXPECT_NE(report.find("`exp5-check`: not run: it needs `exp5-agent`"), std::string::npos) << report;
  EXPECT_NE(report.find("| 5 | predictive check | not run |"), std::string::npos) << report;
  EXPECT_NE(report.find("| 1 | open-loop reconstruction accuracy | not run |"), std::string::npos);

  // Other parameters on the same folder are refused; --force redoes every selected step.
  const auto other = testing::run_strehl("reproduce --smoke --only 5 --out " + out, environment("failure"));
  EXPECT_NE(other.code, 0);
  EXPECT_NE(other.output.find("holds steps made with other parameters"), std::string::npos) << other.output;
  const auto forced = testing::run_strehl("reproduce --smoke --only 5 --no-plots --force --out " + out, environment("failure"));
  ASSERT_EQ(forced.code, 0) << forced.output;
  EXPECT_EQ(testing::read_text(out + "/report.md").find("| 5 | predictive check | not run |"), std::string::npos);
}

TEST(Reproduce, RefusesBadArgumentsNamingTheAllowedValues) {
  const std::string out = ::testing::TempDir() + "/strehl_reproduce_refused";
  fs::remove_all(out);
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"--smoke --only 9", "allowed: 1, 2, 3, 4, 5, 6, 7, 8"},
      {"--smoke --only 1,x", "allowed: 1, 2, 3, 4, 5, 6, 7, 8"},
      {"--quick --smoke", "--quick (under 30 min on one H100), --smoke"},
      {"--smoke --param exp4.frame=3", "KEY one of: system, device, sets"},
      {"--smoke --param exp4.cases=m5_r12", "expected m{0|9}_r{8|12|16}"},
      {"--smoke --param exp7.changes=e", "'e' is not one of a (wind direction)"},
      {"--smoke --device gpu", "auto"},
      {"--smoke --bogus", "--bogus"}};
  for (const auto& [flags, message] : cases) {
    const auto r = testing::run_strehl("reproduce " + flags + " --out " + out, environment("refused"));
    EXPECT_NE(r.code, 0) << flags;
    EXPECT_NE(r.output.find(message), std::string::npos) << flags << "\n" << r.output;
  }
  EXPECT_FALSE(fs::exists(out)) << "a refused invocation writes nothing";
  // --dry-run prints the quick plan (parameters, commands, the guessed H100 time) and runs nothing.
  const auto dry = testing::run_strehl("reproduce --quick --dry-run --out " + out, environment("refused"));
  ASSERT_EQ(dry.code, 0) << dry.output;
  EXPECT_NE(dry.output.find("exp4.frames              '4000'"), std::string::npos) << dry.output;
  EXPECT_NE(dry.output.find("strehl train-rl"), std::string::npos);
  EXPECT_NE(dry.output.find("on one H100 (a guess)"), std::string::npos);
  EXPECT_FALSE(fs::exists(out));
}

}  // namespace
}  // namespace strehl
