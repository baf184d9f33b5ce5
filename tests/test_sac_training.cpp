// The SAC training loop on the small system (CPU): the action path against an Eigen computation, the
// baseline environments bit for bit equal to the plain integrator loop on the same seed, a
// vanishing action scale leaving the agents' environments on the baseline, and train-rl through the
// command line (metrics, checkpoints, evaluation, a checkpoint of another width refused, a NaN stop).
#include <filesystem>
#include <random>

#include "engine/control/closed_loop.h"
#include "rl/sac_action.h"
#include "rl/sac_training.h"
#include "tests/test_inputs.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

TEST(SacAction, StoredMapAndIncrementAreTheFilteredSplit) {
  auto ctx = testing::cpu_context();
  const SystemConfig c = testing::small_config();
  const Calibration cal = testing::calibrate(*ctx, c);
  const int n = int(cal.valid_actuators.size()), G = cal.vdm.size, agents = 2;
  std::mt19937 rng(4);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  std::vector<float> action(size_t(agents) * G * G, 0.f);
  for (int a = 0; a < agents; ++a)
    for (int c2 : cal.vdm.cell) action[size_t(a) * G * G + c2] = u(rng);
  SacActionMap map(*ctx, cal, 10.0, agents);
  Buffer<float> stored(*ctx, {agents, G, G}), increment(*ctx, {agents, n + 2});
  const auto d_action = Buffer<float>::from_host(*ctx, {agents, G, G}, action);
  map.apply(d_action.data(), stored.data(), increment.data());
  const std::vector<float> got_map = stored.download(), got_increment = increment.download();
  const Eigen::MatrixXd split = -negative_split_matrix(cal);
  const Eigen::MatrixXd filter = split.topRows(n) + cal.tt_projectors.tt2pzt * split.bottomRows(2);
  for (int a = 0; a < agents; ++a) {
    Eigen::VectorXd v(n);
    for (int j = 0; j < n; ++j) v[j] = action[size_t(a) * G * G + cal.vdm.cell[j]];
    const Eigen::VectorXd filtered = filter * v, da = 10.0 * split * filtered;
    for (int j = 0; j < n; ++j) EXPECT_NEAR(got_map[size_t(a) * G * G + cal.vdm.cell[j]], filtered[j], 1e-5);
    for (int j = 0; j < n + 2; ++j) EXPECT_NEAR(got_increment[size_t(a) * (n + 2) + j], da[j], 1e-4 * (1 + std::abs(da[j])));
    double off_mask = 0;
    for (int i = 0; i < G * G; ++i) off_mask += std::abs(got_map[size_t(a) * G * G + i]);
    for (int j = 0; j < n; ++j) off_mask -= std::abs(got_map[size_t(a) * G * G + cal.vdm.cell[j]]);
    EXPECT_NEAR(off_mask, 0, 1e-6);
  }
}

// LE Strehl per env after `frames` frames of a training run with A agents and their baselines.
std::vector<float> training_run(const SystemConfig& c, const Calibration& cal, SacConfigSection schedule, int frames) {
  auto ctx = testing::cpu_context();
  std::vector<EnvCondition> conditions;
  for (int copy = 0; copy < 2; ++copy)
    for (int a = 0; a < 2; ++a) conditions.push_back({c.loop.seed + uint32_t(a), c.atmosphere.r0_m, c.wfs.magnitude});
  AoEnv env(*ctx, c, conditions);
  env.hddm().select(cal.valid_actuators);
  SacTrainingSpec spec;
  spec.agents = 2;
  spec.baseline = true;
  spec.schedule = schedule;
  SacTraining training(env, cal, nullptr, spec);
  for (int f = 0; f < frames; ++f) training.step();
  const SacWindow w = training.window();
  EXPECT_EQ(w.frames, frames);
  EXPECT_EQ(w.updates, std::max(0, frames - 2 - schedule.batch));  // pushes from frame 2, updates once > batch
  return env.science().long_exposure_strehl_host();
}

SacConfigSection tiny_schedule() {
  SacConfigSection s;
  s.batch = 8;
  s.replay = 64;
  s.hidden = 4;
  return s;
}

TEST(SacTraining, BaselineEnvironmentsEqualThePlainIntegratorLoop) {
  auto ctx = testing::cpu_context();
  const SystemConfig c = testing::small_config();
  const Calibration cal = testing::calibrate(*ctx, c);
  const int frames = 30;
  const std::vector<float> le = training_run(c, cal, tiny_schedule(), frames);
  for (int a = 0; a < 2; ++a) {
    AoEnv env(*ctx, c, {EnvCondition{c.loop.seed + uint32_t(a), c.atmosphere.r0_m, c.wfs.magnitude}});
    env.hddm().select(cal.valid_actuators);
    Integrator integrator(*ctx, c.control, cal.command, cal.basis, env.hddm().actuator_count(), 1);
    ClosedLoop loop(env, &integrator);
    for (int f = 0; f < frames; ++f) loop.step();
    EXPECT_EQ(le[2 + a], env.science().long_exposure_strehl_host()[0]) << "baseline of agent " << a;
    EXPECT_NE(le[a], le[2 + a]) << "agent " << a << " acted: its env should differ from its baseline";
  }
  // With a vanishing action scale the agents' environments follow their baselines.
  SacConfigSection quiet = tiny_schedule();
  quiet.freedom_v = 1e-9;
  const std::vector<float> still = training_run(c, cal, quiet, frames);
  for (int a = 0; a < 2; ++a) EXPECT_NEAR(still[a], still[2 + a], 1e-5) << "agent " << a;
}

TEST(SacTraining, CommandLineTrainsEvaluatesAndRefusesBadCheckpoints) {
  const std::string out = ::testing::TempDir() + "/strehl_train_rl";
  std::filesystem::remove_all(out);
  const std::string small = std::string(STREHL_SOURCE_DIR) + "/configs/small.yaml --device cpu --cache " +
                            ::testing::TempDir() + "/strehl_rl_cache --set sac.batch=8 --set sac.replay=64 " +
                            "--set loop.window_frames=20 ";
  auto train = testing::run_strehl("train-rl " + small + "--set sac.hidden=4 --seeds 2 --baseline --frames 40 --out " + out + "/a");
  ASSERT_EQ(train.code, 0) << train.output;
  const std::string metrics = testing::read_text(out + "/a/metrics.csv");
  EXPECT_EQ(std::count(metrics.begin(), metrics.end(), '\n'), 1 + 2 * 4);  // 2 windows x (2 agents + 2 baselines)
  EXPECT_NE(metrics.find(",baseline,"), std::string::npos);
  EXPECT_TRUE(std::filesystem::exists(out + "/a/agents/agent_1.safetensors"));
  auto evaluate = testing::run_strehl("train-rl " + small + "--set sac.hidden=4 --seeds 2 --frames 20 --evaluate " + out + "/a --out " +
                             out + "/b");
  EXPECT_EQ(evaluate.code, 0) << evaluate.output;
  auto wider = testing::run_strehl("train-rl " + small + "--set sac.hidden=8 --seeds 1 --frames 20 --resume " + out + "/a --out " +
                          out + "/c");
  EXPECT_NE(wider.code, 0);
  EXPECT_NE(wider.output.find("weight"), std::string::npos) << wider.output;
  auto diverging = testing::run_strehl("train-rl " + small + "--set sac.hidden=4 --set sac.learning_rate=1e30 --frames 60 --out " +
                              out + "/d");
  EXPECT_NE(diverging.code, 0);
  EXPECT_NE(diverging.output.find("non-finite loss"), std::string::npos) << diverging.output;
}

}  // namespace
}  // namespace strehl

namespace strehl {
namespace {

// The learning test of issue 5: on the small system the agent, trained 2000 frames with sampled
// actions and then acting with its mean action (updates continuing), ends with a higher long-exposure
// Strehl and a higher reward than the integrator alone on the same turbulence and noise. Measured
// when written: 0.876 vs 0.849 (LE Strehl) and -0.068 vs -0.111 (reward) over frames 2500-3000.
TEST(SacLearning, AgentBeatsTheIntegratorOnTheSmallSystem) {
  auto ctx = testing::cpu_context();
  const SystemConfig c = testing::small_config();
  const Calibration cal = testing::calibrate(*ctx, c);
  const std::vector<EnvCondition> conditions(2, EnvCondition{c.loop.seed, c.atmosphere.r0_m, c.wfs.magnitude});
  AoEnv env(*ctx, c, conditions);
  env.hddm().select(cal.valid_actuators);
  SacTrainingSpec spec;
  spec.agents = 1;
  spec.baseline = true;
  spec.schedule.batch = 32;
  spec.schedule.replay = 3000;
  spec.schedule.hidden = 16;
  spec.schedule.explore_frames = 2000;
  SacTraining training(env, cal, nullptr, spec);
  for (int f = 0; f < 2500; ++f) training.step();
  training.window();
  env.science().reset_long_exposure();
  for (int f = 0; f < 500; ++f) training.step();
  const SacWindow w = training.window();
  const std::vector<float> le = env.science().long_exposure_strehl_host();
  EXPECT_GT(le[0], le[1] + 0.01) << "agent " << le[0] << " vs integrator " << le[1];
  EXPECT_GT(w.reward[0][reward_total], w.reward[1][reward_total]);
}

}  // namespace
}  // namespace strehl
