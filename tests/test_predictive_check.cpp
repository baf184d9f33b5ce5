// Experiment 5 through the command line on the small system: the delay-0 integrator reaches a higher
// long-exposure Strehl than the delay-2 one, the delay-2 commands are further from the delay-0
// commands than the delay-1 ones (which equal them: both expose the WFS through C_{t-1}), and a
// trained agent joins as a fourth run with every output written.
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "tests/test_support.h"

namespace strehl {
namespace {

using testing::run_strehl;

std::map<std::string, std::pair<double, double>> read_summary(const std::string& path) {
  std::ifstream f(path);
  std::string line;
  std::getline(f, line);
  EXPECT_EQ(line, "run,sr_le,mean_l1_to_delay0");
  std::map<std::string, std::pair<double, double>> rows;
  while (std::getline(f, line)) {
    std::stringstream s(line);
    std::string run, sr, l1;
    std::getline(s, run, ',');
    std::getline(s, sr, ',');
    std::getline(s, l1, ',');
    rows[run] = {std::stod(sr), std::stod(l1)};
  }
  return rows;
}

TEST(PredictiveCheck, DelayOrdersStrehlAndDistanceAndAnAgentJoins) {
  const std::string out = ::testing::TempDir() + "/strehl_predictive";
  std::filesystem::remove_all(out);
  const std::string small = std::string(STREHL_SOURCE_DIR) + "/configs/small.yaml --device cpu --cache " +
                            ::testing::TempDir() + "/strehl_predictive_cache ";
  auto train = run_strehl("train-rl " + small + "--set sac.batch=8 --set sac.replay=64 --set sac.hidden=4 --frames 20 --out " +
                          out + "/agent");
  ASSERT_EQ(train.code, 0) << train.output;
  auto check = run_strehl("predictive-check " + small + "--frames 200 --agents " + out + "/agent --out " + out + "/check");
  ASSERT_EQ(check.code, 0) << check.output;
  const auto rows = read_summary(out + "/check/summary.csv");
  ASSERT_EQ(rows.size(), 4u);
  EXPECT_GT(rows.at("integrator_delay0").first, rows.at("integrator_delay2").first);
  EXPECT_EQ(rows.at("integrator_delay1").second, 0.0);
  EXPECT_GT(rows.at("integrator_delay2").second, rows.at("integrator_delay1").second);
  EXPECT_GT(rows.at("rl_delay2").second, 0.0);
  for (const char* file : {"modes.csv", "timeseries.csv"}) EXPECT_TRUE(std::filesystem::exists(out + "/check/" + file));
  std::ifstream modes(out + "/check/modes.csv");
  std::string header;
  std::getline(modes, header);
  EXPECT_EQ(header, "mode,kind,l1_integrator_delay1,l1_integrator_delay2,l1_rl_delay2");
}

}  // namespace
}  // namespace strehl
