// The SAC training loop on the small system (CPU): the action path against an Eigen computation, the
// baseline environments bit for bit equal to the plain integrator loop on the same seed, a
// vanishing action scale leaving the agents' environments on the baseline, and train-rl through the
// command line (metrics, checkpoints, evaluation, a checkpoint of another width refused, a NaN stop).
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <random>
#include <sstream>

#include "engine/control/closed_loop.h"
#include "engine/core/npy.h"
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

// The critical path's form of the integration (SacTraining::control): F da by one product from the policy's map with
// F x the increment's map x the gather, and C_t = clip(F(C_{t-1} + z) + F da) by Integrator::prefilter and
// integrate_prefiltered (F da given) or integrate_prefiltered_product (the product's sums into the delay line: one
// kernel on the GPU), against F da in double and against integrate(da) (the same sum in another order: within float
// rounding), on the CPU and the GPU, where the two forms give the same bits; and the second half without the first
// refused.
void expect_prefiltered_integration_is_integrate(const Context& ctx) {
  const SystemConfig c = testing::small_config();
  const Calibration cal = testing::calibrate(ctx, c);
  const int n = int(cal.valid_actuators.size()), G = cal.vdm.size, agents = 2, total = n + 2;
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  std::vector<float> action(size_t(agents) * G * G, 0.f), measurement(size_t(agents) * cal.command.cmat.cols());
  for (int a = 0; a < agents; ++a)
    for (int c2 : cal.vdm.cell) action[size_t(a) * G * G + c2] = u(rng);
  for (float& m : measurement) m = 0.05f * u(rng);
  Integrator plain(ctx, c.control, cal.command, cal.basis, n, agents), split(ctx, c.control, cal.command, cal.basis, n, agents),
      fused(ctx, c.control, cal.command, cal.basis, n, agents);
  SacActionMap map(ctx, cal, 10.0, agents, &plain.filter_matrix());
  ASSERT_EQ(map.grid_cells(), G * G);
  const auto d_action = Buffer<float>::from_host(ctx, {agents, G, G}, action);
  const auto d_measurement = Buffer<float>::from_host(ctx, {agents, int64_t(cal.command.cmat.cols())}, measurement);
  Buffer<float> values(ctx, {agents, n}), increment(ctx, {agents, total}), filtered(ctx, {agents, total});
  map.gather(d_action.data(), values.data());
  map.increment(values.data(), increment.data());
  map.filtered_increment(d_action.data(), filtered.data());
  const std::vector<float> got_filtered = filtered.download(), got_increment = increment.download();
  const Eigen::MatrixXd& F = plain.filter_matrix();
  for (int a = 0; a < agents; ++a) {
    Eigen::VectorXd da(total);
    for (int j = 0; j < total; ++j) da[j] = got_increment[size_t(a) * total + j];
    const Eigen::VectorXd want = F * da;
    double worst = 0, scale = 0;
    for (int j = 0; j < total; ++j) {
      worst = std::max(worst, std::abs(got_filtered[size_t(a) * total + j] - want[j]));
      scale = std::max(scale, std::abs(want[j]));
    }
    EXPECT_GT(scale, 1e-3) << "agent " << a;  // a command that is not zero
    EXPECT_LT(worst, 1e-5 * scale) << "agent " << a;
  }
  for (int frame = 0; frame < 3; ++frame) {
    for (Integrator* i : {&plain, &split, &fused}) i->reconstruct(d_measurement.data());
    plain.integrate(increment.data());
    split.prefilter();
    split.integrate_prefiltered(filtered.data());
    fused.prefilter();
    fused.integrate_prefiltered_product(map.filtered_increment_matrix(), map.grid_cells(), d_action.data());
  }
  const auto commands = [&](const Integrator& i) { return testing::download(ctx, i.command(), size_t(agents) * total); };
  const std::vector<float> want = commands(plain), got = commands(split), got_fused = commands(fused);
  EXPECT_LT(testing::relative_l2(got, want), 1e-5);
  EXPECT_LT(testing::relative_l2(got_fused, want), 1e-5);
  if (ctx.on_gpu()) EXPECT_EQ(got_fused, got);  // the warp-a-row product's sums, stored or taken as they come
  double largest = 0;
  for (float v : want) largest = std::max(largest, double(std::abs(v)));
  EXPECT_GT(largest, 0.1);  // volts: commands, not zeros
  try {
    split.integrate_prefiltered(filtered.data());
    ADD_FAILURE() << "integrate_prefiltered() ran without prefilter()";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("without prefilter()"), std::string::npos) << e.what();
  }
}

TEST(SacAction, PrefilteredIntegrationIsIntegrate) { expect_prefiltered_integration_is_integrate(*testing::cpu_context()); }

TEST(SacActionGpu, PrefilteredIntegrationIsIntegrate) {
  STREHL_GPU_OR_SKIP(gpu);
  expect_prefiltered_integration_is_integrate(*gpu);
}

// A training run of 2 agents and their baselines on ctx: LE Strehl per env after `frames` frames and
// the window's mean losses per agent.
struct TrainingRun {
  std::vector<float> le;
  std::vector<SacLosses> losses;
};

TrainingRun training_run_on(const Context& ctx, const SystemConfig& c, const Calibration& cal, SacConfigSection schedule,
                            int frames, int agents = 2) {
  std::vector<EnvCondition> conditions;
  for (int copy = 0; copy < 2; ++copy)
    for (int a = 0; a < agents; ++a) conditions.push_back({c.loop.seed + uint32_t(a), c.atmosphere.r0_m, c.wfs.magnitude});
  AoEnv env(ctx, c, conditions);
  env.hddm().select(cal.valid_actuators);
  SacTrainingSpec spec;
  spec.agents = agents;
  spec.baseline = true;
  spec.schedule = schedule;
  SacTraining training(env, cal, nullptr, spec);
  for (int f = 0; f < frames; ++f) training.step();
  const SacWindow w = training.window();
  EXPECT_EQ(w.frames, frames);
  EXPECT_EQ(w.updates, std::max(0, frames - 2 - schedule.batch));  // pushes from frame 2, updates once > batch
  return {env.science().long_exposure_strehl_host(), w.losses};
}

std::vector<float> training_run(const SystemConfig& c, const Calibration& cal, SacConfigSection schedule, int frames) {
  auto ctx = testing::cpu_context();
  return training_run_on(*ctx, c, cal, schedule, frames).le;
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

// train-rl's arguments for the tests below: the small system on the CPU, batch 8, windows of 20
// frames, then `extra`. `out` (emptied here) is where their runs go.
std::string small_train_rl_arguments(const std::string& out, const std::string& extra = "") {
  std::filesystem::remove_all(out);
  return std::string(STREHL_SOURCE_DIR) + "/configs/small.yaml --device cpu --cache " + ::testing::TempDir() +
         "/strehl_rl_cache --set sac.batch=8 --set sac.replay=64 --set loop.window_frames=20 " + extra;
}

TEST(SacTraining, CommandLineTrainsEvaluatesAndRefusesBadCheckpoints) {
  const std::string out = ::testing::TempDir() + "/strehl_train_rl";
  const std::string small = small_train_rl_arguments(out);
  auto train = testing::run_strehl("train-rl " + small + "--set sac.hidden=4 --seeds 2 --baseline --frames 40 --out " + out + "/a");
  ASSERT_EQ(train.code, 0) << train.output;
  const std::string metrics = testing::read_text(out + "/a/metrics.csv");
  EXPECT_EQ(std::count(metrics.begin(), metrics.end(), '\n'), 1 + 2 * 4);  // 2 windows x (2 agents + 2 baselines)
  EXPECT_NE(metrics.find(",baseline,"), std::string::npos);
  EXPECT_TRUE(std::filesystem::exists(out + "/a/agents/agent_1.safetensors"));
  // Experiment 4's table reads the run: one row, 40 frames, 2 seeds, a worst window named by agent and frame.
  const auto table = testing::run_command("python3 " + std::string(STREHL_SOURCE_DIR) + "/profiling/rl_table.py small=" +
                                          out + "/a/metrics.csv");
  if (table.code != 127) {
    EXPECT_EQ(table.code, 0) << table.output;
    EXPECT_NE(table.output.find("| small | 40 | 2 |"), std::string::npos) << table.output;
    EXPECT_NE(table.output.find("(agent "), std::string::npos) << table.output;
  }
  for (const char* file : {"agent_1", "loop_state"}) {  // by the format's own rules, in a reader of none of our code
    const auto check = testing::run_command("python3 " + std::string(STREHL_SOURCE_DIR) + "/profiling/check_safetensors.py " +
                                            out + "/a/agents/" + file + ".safetensors");
    if (check.code != 127) EXPECT_EQ(check.code, 0) << check.output;
  }
  if (testing::have_matplotlib()) {
    EXPECT_TRUE(std::filesystem::exists(out + "/a/learning_curves.png")) << train.output;
    EXPECT_TRUE(std::filesystem::exists(out + "/a/diagnostics.png")) << train.output;
  }
  auto evaluate = testing::run_strehl("train-rl " + small + "--set sac.hidden=4 --seeds 2 --frames 20 --evaluate " + out + "/a --out " +
                             out + "/b");
  EXPECT_EQ(evaluate.code, 0) << evaluate.output;
  auto wider = testing::run_strehl("train-rl " + small + "--set sac.hidden=8 --seeds 1 --frames 60 --resume " + out + "/a --out " +
                          out + "/c");
  EXPECT_NE(wider.code, 0);
  EXPECT_NE(wider.output.find("weight"), std::string::npos) << wider.output;
  auto diverging = testing::run_strehl("train-rl " + small + "--set sac.hidden=4 --set sac.learning_rate=1e30 --frames 60 --out " +
                              out + "/d");
  EXPECT_NE(diverging.code, 0);
  EXPECT_NE(diverging.output.find("non-finite loss"), std::string::npos) << diverging.output;
}

// sac.math: bf16 through the command line: the mixed-precision trunks train (finite losses, updates
// counted) and a width they cannot take is refused with the keys named.
TEST(SacTraining, CommandLineTrainsInMixedPrecision) {
  const std::string out = ::testing::TempDir() + "/strehl_train_rl_bf16";
  const std::string small = small_train_rl_arguments(out, "--set sac.math=bf16 ");
  auto train = testing::run_strehl("train-rl " + small + "--set sac.hidden=8 --frames 40 --out " + out + "/a");
  ASSERT_EQ(train.code, 0) << train.output;
  const std::string metrics = testing::read_text(out + "/a/metrics.csv");
  EXPECT_EQ(std::count(metrics.begin(), metrics.end(), '\n'), 1 + 2);  // 2 windows x 1 agent
  EXPECT_EQ(metrics.find("nan"), std::string::npos) << metrics;
  EXPECT_NE(metrics.find(",20,0,none"), std::string::npos) << metrics;  // 20 updates by frame 40
  auto odd = testing::run_strehl("train-rl " + small + "--set sac.hidden=4 --frames 20 --out " + out + "/b");
  EXPECT_NE(odd.code, 0);
  EXPECT_NE(odd.output.find("sac.hidden"), std::string::npos) << odd.output;
}

// Experiment 7 through the API (r0 0.12 -> 0.16 after 30 of 60 frames): one agent, its baseline and
// one scratch agent. Before the change the scratch env runs the integrator alone, bit for bit its
// baseline, with no updates and an empty ring; explore_always keeps the agent sampling past
// explore_frames. At the change every env gets the new r0, the agent's ring empties (and, with
// reset_optimisers, its Adam steps), and both agents then fill their rings and update alike.
// sac.agent_streams: each agent on its own context (stream, handles, scratch; GPU only) gives the
// run of one shared context, bit for bit (every env's Strehl, every agent's losses), fork and join
// included; so does sac.overlap_updates (a frame's updates beside the next frame's env step, which
// gives one agent a stream of its own too). On the CPU the options must change nothing.
void expect_agent_streams_change_nothing(const Context& ctx) {
  const SystemConfig c = testing::small_config();
  const Calibration cal = testing::calibrate(ctx, c);
  SacConfigSection schedule = tiny_schedule();
  schedule.conv_algorithms = "heuristic";  // timed (measured) picks could differ between the two runs
  schedule.agent_streams = false;
  const TrainingRun shared = training_run_on(ctx, c, cal, schedule, 30);
  schedule.agent_streams = true;
  const TrainingRun streams = training_run_on(ctx, c, cal, schedule, 30);
  schedule.overlap_updates = true;  // and the updates beside the next frame's env step
  const TrainingRun overlapped = training_run_on(ctx, c, cal, schedule, 30);
  for (const TrainingRun* run : {&streams, &overlapped}) {
    const char* name = run == &streams ? "agent streams" : "overlapped updates";
    EXPECT_EQ(shared.le, run->le) << name;
    ASSERT_EQ(shared.losses.size(), 2u);
    ASSERT_EQ(run->losses.size(), 2u) << name;
    for (int a = 0; a < 2; ++a) {
      const SacLosses &x = shared.losses[a], &y = run->losses[a];
      EXPECT_NE(x.critic, 0.f) << "agent " << a << " updated";
      EXPECT_EQ(x.critic, y.critic) << name << ", agent " << a;
      EXPECT_EQ(x.actor, y.actor) << name << ", agent " << a;
      EXPECT_EQ(x.alpha, y.alpha) << name << ", agent " << a;
    }
  }
  schedule.agent_streams = schedule.overlap_updates = false;
  const TrainingRun one_shared = training_run_on(ctx, c, cal, schedule, 30, 1);
  schedule.agent_streams = schedule.overlap_updates = true;
  const TrainingRun one_overlapped = training_run_on(ctx, c, cal, schedule, 30, 1);
  EXPECT_EQ(one_shared.le, one_overlapped.le) << "one agent, overlapped updates";
  ASSERT_EQ(one_overlapped.losses.size(), 1u);
  EXPECT_EQ(one_shared.losses[0].critic, one_overlapped.losses[0].critic) << "one agent, overlapped updates";
  EXPECT_EQ(one_shared.losses[0].actor, one_overlapped.losses[0].actor) << "one agent, overlapped updates";
}

TEST(SacTraining, AgentStreamsGiveTheSameRun) {
  auto ctx = testing::cpu_context();
  expect_agent_streams_change_nothing(*ctx);
}

TEST(SacTrainingGpu, AgentStreamsGiveTheSameRun) {
  STREHL_GPU_OR_SKIP(gpu);
  expect_agent_streams_change_nothing(*gpu);
}

TEST(SacTrainingChange, ScratchAgentStartsAtTheChangeAndTheRingEmpties) {
  auto ctx = testing::cpu_context();
  const SystemConfig c = testing::small_config();
  const Calibration cal = testing::calibrate(*ctx, c);
  SacTrainingSpec spec;
  spec.agents = 1;
  spec.baseline = true;
  spec.schedule = tiny_schedule();
  spec.schedule.frames = 60;
  spec.schedule.explore_frames = 10;
  spec.schedule.change.frame = 30;
  spec.schedule.change.kind = "r0";
  spec.schedule.change.r0_m = 0.16;
  spec.schedule.change.reset_optimisers = true;
  ASSERT_EQ(spec.envs(), 3);
  ASSERT_EQ(spec.scratch_env(0), 2);
  AoEnv env(*ctx, c, std::vector<EnvCondition>(3, EnvCondition{c.loop.seed, c.atmosphere.r0_m, c.wfs.magnitude}));
  env.hddm().select(cal.valid_actuators);
  SacTraining training(env, cal, nullptr, spec);
  ASSERT_EQ(training.scratch_agents(), 1);
  const int half = 30, updates = half - 2 - spec.schedule.batch;  // pushes from 2 frames in, updates once > batch
  for (int f = 0; f < half; ++f) {
    EXPECT_TRUE(training.exploring()) << "frame " << f << ": explore_always";
    EXPECT_FALSE(training.scratch_exploring()) << "frame " << f;
    training.step();
  }
  const SacWindow before = training.window();
  const std::vector<float> le_before = env.science().long_exposure_strehl_host();
  env.science().reset_long_exposure();
  EXPECT_EQ(le_before[2], le_before[1]) << "before the change the scratch env is its baseline";
  EXPECT_EQ(before.reward[2], before.reward[1]);
  EXPECT_EQ(before.updates, updates);
  EXPECT_EQ(before.scratch_updates, 0);
  EXPECT_EQ(training.scratch_agent(0).updates(), 0);
  EXPECT_EQ(training.scratch_replay_size(), 0);
  EXPECT_EQ(training.replay_size(), half - 2);
  EXPECT_EQ(training.agent(0).updates(), updates);
  EXPECT_EQ(env.atmosphere().env_r0_m(0), c.atmosphere.r0_m);
  EXPECT_TRUE(training.changed());
  training.step();  // frame 30: the new r0 first
  for (int e = 0; e < 3; ++e) EXPECT_EQ(env.atmosphere().env_r0_m(e), 0.16) << "env " << e;
  EXPECT_EQ(training.replay_size(), 0) << "emptied at the change, the next push two frames later";
  EXPECT_EQ(training.agent(0).updates(), 0) << "reset_optimisers: new Adam steps";
  for (nn::ParameterSlab* slab : {&training.agent(0).policy_slab(), &training.agent(0).critic_slab()}) {
    std::vector<float> moments(size_t(2 * slab->parameter_count()));
    ctx->copy_to_host(moments.data(), slab->adam_m(), moments.size() * sizeof(float));  // adam_m, then adam_v
    EXPECT_EQ(*std::max_element(moments.begin(), moments.end()), 0.f);
    EXPECT_EQ(*std::min_element(moments.begin(), moments.end()), 0.f);
  }
  EXPECT_TRUE(training.scratch_exploring());
  for (int f = half + 1; f < 2 * half; ++f) training.step();
  const SacWindow after = training.window();
  const std::vector<float> le_after = env.science().long_exposure_strehl_host();
  EXPECT_EQ(after.updates, updates);
  EXPECT_EQ(after.scratch_updates, updates);
  EXPECT_EQ(training.scratch_agent(0).updates(), updates);
  EXPECT_EQ(training.replay_size(), half - 2);
  EXPECT_EQ(training.scratch_replay_size(), half - 2);
  ASSERT_EQ(after.scratch_losses.size(), 1u);
  EXPECT_TRUE(std::isfinite(after.scratch_losses[0].critic));
  EXPECT_NE(le_after[2], le_after[1]) << "the scratch agent acts after the change";
  training.reset_replay();
  EXPECT_EQ(training.replay_size(), 0);
  EXPECT_EQ(training.scratch_replay_size(), 0);
}

struct MetricsRow {
  std::map<std::string, std::string> value;
  const std::string& operator[](const std::string& column) const { return value.at(column); }
};

std::vector<MetricsRow> read_metrics(const std::string& path) {
  std::istringstream text(testing::read_text(path));
  std::vector<std::string> header;
  std::vector<MetricsRow> rows;
  for (std::string line; std::getline(text, line);) {
    std::vector<std::string> cells;
    std::stringstream cell_stream(line);
    for (std::string cell; std::getline(cell_stream, cell, ',');) cells.push_back(cell);
    if (!line.empty() && line.back() == ',') cells.push_back("");
    if (header.empty()) {
      header = cells;
      continue;
    }
    EXPECT_EQ(cells.size(), header.size()) << line;
    MetricsRow row;
    for (size_t i = 0; i < header.size() && i < cells.size(); ++i) row.value[header[i]] = cells[i];
    rows.push_back(row);
  }
  return rows;
}

// train-rl with each kind of change at frame 40 of 80 (windows of 20): rows for rl, baseline and
// scratch with the phase; the scratch rows are their baseline's before the change, with no updates,
// and have updates after it; the r0 column shows the new r0; scratch checkpoints are written. Also
// without --baseline, two seeds.
TEST(SacTrainingChange, CommandLineRunsEveryKind) {
  const std::string out = ::testing::TempDir() + "/strehl_train_rl_change";
  std::filesystem::remove_all(out);
  const std::string small = std::string(STREHL_SOURCE_DIR) + "/configs/small.yaml --device cpu --cache " +
                            ::testing::TempDir() + "/strehl_rl_cache --set sac.batch=8 --set sac.replay=64 " +
                            "--set sac.hidden=4 --set loop.window_frames=20 --frames 80 --set sac.change.frame=40 ";
  const std::vector<std::pair<std::string, std::string>> kinds = {
      {"wind_direction", ""}, {"wind_speed", "--set sac.change.wind_speeds_mps=30,30,40 "},
      {"r0", "--set sac.change.r0_m=0.16 "}, {"r0", "--set sac.change.r0_m=0.08 "}};
  for (size_t k = 0; k < kinds.size(); ++k) {
    const auto& [kind, extra] = kinds[k];
    const std::string dir = out + "/" + std::to_string(k);
    auto run = testing::run_strehl("train-rl " + small + "--set sac.change.kind=" + kind + " " + extra +
                                   "--seeds 1 --baseline --out " + dir);
    ASSERT_EQ(run.code, 0) << run.output;
    EXPECT_NE(run.output.find("vs scratch"), std::string::npos) << run.output;
    const std::vector<MetricsRow> rows = read_metrics(dir + "/metrics.csv");
    ASSERT_EQ(rows.size(), 4u * 3u) << kind;  // 4 windows x (agent, baseline, scratch)
    const double new_r0 = kind == "r0" ? std::stod(extra.substr(extra.find('=') + 1)) : 0.12;
    std::map<std::string, std::string> baseline_le;  // frame -> the baseline's LE Strehl
    for (const MetricsRow& r : rows)
      if (r["role"] == "baseline") baseline_le[r["frame"]] = r["sr_le"];
    int scratch_rows = 0;
    for (const MetricsRow& r : rows) {
      const bool after = std::stoi(r["frame"]) > 40;
      EXPECT_EQ(r["phase"], after ? "after" : "before") << kind << " frame " << r["frame"];
      EXPECT_DOUBLE_EQ(std::stod(r["r0_m"]), after ? new_r0 : 0.12) << kind << " frame " << r["frame"];
      EXPECT_EQ(r["exploring"], r["role"] == "scratch" && !after ? "0" : "1") << r["role"] << " frame " << r["frame"];
      if (r["role"] != "scratch") continue;
      ++scratch_rows;
      EXPECT_EQ(r["env"], "2");
      if (after) {
        EXPECT_GT(std::stoi(r["updates"]), 0) << kind << " frame " << r["frame"];
        EXPECT_FALSE(r["critic_loss"].empty());
      } else {
        EXPECT_EQ(r["updates"], "0") << kind << " frame " << r["frame"];
        EXPECT_TRUE(r["critic_loss"].empty());
        EXPECT_EQ(r["sr_le"], baseline_le[r["frame"]]) << "before the change the scratch env is its baseline";
      }
    }
    EXPECT_EQ(scratch_rows, 4);
    EXPECT_TRUE(std::filesystem::exists(dir + "/agents/scratch_0.safetensors"));
    const std::string meta = testing::read_text(dir + "/meta.json");
    EXPECT_NE(meta.find("\"kind\": \"" + kind + "\""), std::string::npos) << meta;
  }
  auto two = testing::run_strehl("train-rl " + small + "--set sac.change.kind=wind_direction --seeds 2 --out " + out + "/two");
  ASSERT_EQ(two.code, 0) << two.output;
  const std::vector<MetricsRow> rows = read_metrics(out + "/two/metrics.csv");
  ASSERT_EQ(rows.size(), 4u * 4u);  // 4 windows x (2 agents, 2 scratch)
  for (const MetricsRow& r : rows) {
    EXPECT_EQ(r["role"], std::stoi(r["env"]) < 2 ? "rl" : "scratch");
    EXPECT_GT(std::stod(r["window_wall_s"]), 0.0) << "frame " << r["frame"];  // the window's wall time
  }
  EXPECT_TRUE(std::filesystem::exists(out + "/two/agents/scratch_1.safetensors"));
}

// Bad sac.change values stop train-rl before it runs, naming the key.
TEST(SacTrainingChange, CommandLineRefusesBadChangeValues) {
  const std::string out = ::testing::TempDir() + "/strehl_train_rl_change_bad";
  std::filesystem::remove_all(out);
  const std::string small = std::string(STREHL_SOURCE_DIR) + "/configs/small.yaml --device cpu --cache " +
                            ::testing::TempDir() + "/strehl_rl_cache --set sac.batch=8 --set sac.replay=64 " +
                            "--set sac.hidden=4 --frames 80 --out " + out + " ";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"--set sac.change.frame=40 --set sac.change.kind=gust", "sac.change.kind = 'gust' is not allowed"},
      {"--set sac.change.frame=40", "sac.change.frame = 40 needs sac.change.kind"},
      {"--set sac.change.kind=wind_direction", "needs sac.change.frame >= 1"},
      {"--set sac.change.frame=80 --set sac.change.kind=r0", "sac.change.frame = 80 must be below"},
      {"--set sac.change.frame=40 --set sac.change.kind=wind_speed --set sac.change.wind_speeds_mps=30",
       "sac.change.wind_speeds_mps has 1 value(s) for 3 atmosphere.layers"},
      {"--set sac.change.wind_speeds_mps=30,x,40", "sac.change.wind_speeds_mps = '30,x,40' is not a list of numbers"},
      {"--set sac.change.r0_m=-0.1", "sac.change.r0_m = -0.1 must be > 0"},
      {"--set sac.change.reset_optimisers=yes_please", "sac.change.reset_optimisers"}};
  for (const auto& [flags, message] : cases) {
    auto run = testing::run_strehl("train-rl " + small + flags);
    EXPECT_NE(run.code, 0) << flags;
    EXPECT_NE(run.output.find(message), std::string::npos) << flags << "\n" << run.output;
  }
}

// --resume goes on from the last checkpoint (frame 40 of 80, windows of 20) into a new folder: rows
// for frames 60 and 80 only, on the original schedule (sampling to frame 70), the turbulence, the
// noise and the loop's commands continued: the baseline's rows are the uninterrupted run's, bit for
// bit (the agents' differ: their replay rings start empty without --save-replay). Past a change of r0 at
// frame 30, the new r0 holds and the scratch agent is loaded and updates. The --resume folder as --out,
// and a run that ends at the checkpoint, are refused.
TEST(SacTraining, CommandLineResumesWhereTheCheckpointsStopped) {
  const std::string out = ::testing::TempDir() + "/strehl_train_rl_resume";
  const std::string small = small_train_rl_arguments(out, "--set sac.hidden=4 --set sac.explore_frames=70 --seeds 1 --baseline ");
  const std::string change = "--set sac.change.kind=r0 --set sac.change.r0_m=0.16 --set sac.change.frame=30 ";
  for (const std::string& extra : {std::string(), change}) {
    SCOPED_TRACE(extra.empty() ? "no change" : "r0 change at frame 30");
    for (const auto& [frames, dir] : {std::pair{"80", "/full"}, std::pair{"40", "/first"}}) {
      auto r = testing::run_strehl("train-rl " + small + extra + "--frames " + frames + " --out " + out + dir);
      ASSERT_EQ(r.code, 0) << r.output;
    }
    EXPECT_NE(testing::read_text(out + "/first/agents/progress.json").find("\"frame\": 40"), std::string::npos);
    auto resumed = testing::run_strehl("train-rl " + small + extra + "--frames 80 --resume " + out + "/first --out " + out +
                                       "/second");
    ASSERT_EQ(resumed.code, 0) << resumed.output;
    EXPECT_NE(resumed.output.find("frames 41-80"), std::string::npos) << resumed.output;
    const std::vector<MetricsRow> full = read_metrics(out + "/full/metrics.csv"), second = read_metrics(out + "/second/metrics.csv");
    for (const MetricsRow& f : full) {  // the agents add a residual, the baselines none; a share of commands clipped
      const double action = std::stod(f["action_rms_v"]), tt_action = std::stod(f["tt_action_rms_v"]);
      const double clipped = std::stod(f["clipped_fraction"]);
      if (f["role"] == "rl") EXPECT_GT(action, 0.0) << "frame " << f["frame"];
      if (f["role"] == "rl") EXPECT_GT(tt_action, 0.0) << "frame " << f["frame"];
      if (f["role"] == "baseline") EXPECT_EQ(action + tt_action, 0.0) << "frame " << f["frame"];
      EXPECT_GE(clipped, 0.0);
      EXPECT_LE(clipped, 1.0);
    }
    const size_t roles = extra.empty() ? 2 : 3;
    ASSERT_EQ(second.size(), 2 * roles);
    std::map<std::pair<std::string, std::string>, MetricsRow> uninterrupted;  // (frame, role) -> row
    for (const MetricsRow& f : full) uninterrupted[{f["frame"], f["role"]}] = f;
    for (const MetricsRow& r : second) {
      ASSERT_TRUE(uninterrupted.count({r["frame"], r["role"]})) << r["role"] << " frame " << r["frame"];
      const MetricsRow& f = uninterrupted[{r["frame"], r["role"]}];
      EXPECT_EQ(r["exploring"], f["exploring"]) << r["role"] << " frame " << r["frame"];
      EXPECT_EQ(r["r0_m"], f["r0_m"]) << r["role"] << " frame " << r["frame"];
      if (r["role"] != "baseline" && r["frame"] == "80") EXPECT_GT(std::stoi(r["updates"]), 0) << r["role"];
      if (r["role"] == "baseline")
        for (const char* column : {"sr_le", "sr_se_mean", "reward", "reward_hddm", "reward_tt", "reward_penalty",
                                   "action_rms_v", "tt_action_rms_v", "clipped_fraction"})
          EXPECT_EQ(r[column], f[column]) << "baseline frame " << r["frame"] << " " << column;
    }
    if (extra.empty()) {  // (a change samples all run long: sac.change.explore_always)
      EXPECT_EQ(second[0]["exploring"], "1");  // frame 60's row: still sampling
      EXPECT_EQ(second[roles]["exploring"], "0");
    }
  }
  auto same = testing::run_strehl("train-rl " + small + "--frames 80 --resume " + out + "/first --out " + out + "/first");
  EXPECT_NE(same.code, 0);
  EXPECT_NE(same.output.find("is the --resume folder"), std::string::npos) << same.output;
  auto done = testing::run_strehl("train-rl " + small + "--frames 40 --resume " + out + "/first --out " + out + "/third");
  EXPECT_NE(done.code, 0);
  EXPECT_NE(done.output.find("nothing is left to train"), std::string::npos) << done.output;
}

// --save-replay writes the rings at the run's end (replay_<a>.npy, replay.json), and --resume from
// there samples them: the resumed run is the uninterrupted one bit for bit (every column but the
// update time), where a resume from a run without them waits for the emptied ring to hold a batch.
// So is a run stopped by --max-minutes and resumed. Another sac.replay, another environment count
// for the loop state, and --save-replay with --evaluate, are refused.
TEST(SacTraining, ResumeWithTheSavedReplayIsTheUninterruptedRun) {
  const std::string out = ::testing::TempDir() + "/strehl_train_rl_replay";
  const std::string small = small_train_rl_arguments(out, "--set sac.hidden=4 --seeds 2 ");
  for (const char* save : {"--save-replay ", ""}) {
    auto first = testing::run_strehl("train-rl " + small + save + "--frames 40 --out " + out + (*save ? "/saved" : "/unsaved"));
    ASSERT_EQ(first.code, 0) << first.output;
  }
  auto whole = testing::run_strehl("train-rl " + small + "--frames 60 --out " + out + "/whole");
  ASSERT_EQ(whole.code, 0) << whole.output;
  const std::string info = testing::read_text(out + "/saved/agents/replay.json");
  EXPECT_NE(info.find("\"frame\": 40"), std::string::npos) << info;
  EXPECT_NE(info.find("\"capacity\": 64"), std::string::npos) << info;
  const NpyArray ring = read_npy(out + "/saved/agents/replay_1.npy");
  ASSERT_EQ(ring.shape.size(), 2u);
  EXPECT_GE(ring.shape[0], 36);  // a transition a frame from the third one on (delayed assignment)
  EXPECT_LE(ring.shape[0], 40);
  EXPECT_FALSE(std::filesystem::exists(out + "/unsaved/agents/replay.json"));

  std::map<std::string, std::string> first_updates;  // saved / unsaved -> updates in window 41-60
  for (const char* from : {"saved", "unsaved"}) {
    auto resumed = testing::run_strehl("train-rl " + small + "--frames 60 --resume " + out + "/" + from + " --out " + out +
                                       "/resumed_" + from);
    ASSERT_EQ(resumed.code, 0) << resumed.output;
    const bool saved = std::string(from) == "saved";
    EXPECT_NE(resumed.output.find(saved ? "replay rings restored" : "replay rings start empty"), std::string::npos)
        << resumed.output;
    EXPECT_NE(testing::read_text(out + "/resumed_" + from + "/meta.json").find(saved ? "restored" : "start empty"),
              std::string::npos);
    first_updates[from] = read_metrics(out + "/resumed_" + from + "/metrics.csv").at(0)["updates"];
  }
  EXPECT_EQ(first_updates["saved"], "20");
  EXPECT_LT(std::stoi(first_updates["unsaved"]), 20);
  std::vector<MetricsRow> uninterrupted;
  for (const MetricsRow& r : read_metrics(out + "/whole/metrics.csv"))
    if (r["frame"] == "60") uninterrupted.push_back(r);
  const std::vector<MetricsRow> resumed = read_metrics(out + "/resumed_saved/metrics.csv");
  ASSERT_EQ(resumed.size(), uninterrupted.size());
  for (size_t i = 0; i < resumed.size(); ++i)
    for (const char* column : {"frame", "env", "role", "exploring", "sr_le", "sr_se_mean", "reward", "reward_hddm",
                               "reward_tt", "reward_penalty", "action_rms_v", "tt_action_rms_v", "clipped_fraction", "critic_loss", "actor_loss",
                               "alpha_loss", "alpha", "updates"})
      EXPECT_EQ(resumed[i][column], uninterrupted[i][column]) << "row " << i << " " << column;

  // --max-minutes stops at the first window's end past the budget, checkpointed with its rings; the
  // resume from there finishes the uninterrupted run too.
  auto budget = testing::run_strehl("train-rl " + small + "--save-replay --max-minutes 1e-9 --frames 60 --out " + out + "/budget");
  ASSERT_EQ(budget.code, 0) << budget.output;
  EXPECT_NE(budget.output.find("stopped at frame 20 of 60"), std::string::npos) << budget.output;
  EXPECT_NE(testing::read_text(out + "/budget/agents/replay.json").find("\"frame\": 20"), std::string::npos);
  EXPECT_EQ(read_metrics(out + "/budget/metrics.csv").size(), 2u);  // one window, 2 agents
  auto finish = testing::run_strehl("train-rl " + small + "--frames 60 --resume " + out + "/budget --out " + out + "/finish");
  ASSERT_EQ(finish.code, 0) << finish.output;
  const std::vector<MetricsRow> finished = read_metrics(out + "/finish/metrics.csv");
  ASSERT_EQ(finished.size(), 4u);  // frames 40 and 60
  for (size_t i = 2; i < 4; ++i)
    for (const char* column : {"frame", "sr_le", "reward", "critic_loss", "alpha"})
      EXPECT_EQ(finished[i][column], uninterrupted[i - 2][column]) << "row " << i << " " << column;

  auto more_envs = testing::run_strehl("train-rl " + small + "--baseline --frames 60 --resume " + out + "/saved --out " +
                                       out + "/more_envs");
  EXPECT_NE(more_envs.code, 0);
  EXPECT_NE(more_envs.output.find("tensor 'integrator.command' has shape"), std::string::npos) << more_envs.output;

  auto other = testing::run_strehl("train-rl " + small + "--set sac.replay=32 --frames 60 --resume " + out +
                                   "/saved --out " + out + "/other");
  EXPECT_NE(other.code, 0);
  EXPECT_NE(other.output.find("capacity 64, this run's sac.replay is 32"), std::string::npos) << other.output;
  auto evaluate = testing::run_strehl("train-rl " + small + "--save-replay --frames 20 --evaluate " + out + "/saved --out " +
                                      out + "/evaluated");
  EXPECT_NE(evaluate.code, 0);
  EXPECT_NE(evaluate.output.find("--save-replay and --evaluate exclude each other"), std::string::npos) << evaluate.output;
  auto timed = testing::run_strehl("train-rl " + small + "--max-minutes 5 --frames 20 --evaluate " + out + "/saved --out " +
                                   out + "/evaluated");
  EXPECT_NE(timed.code, 0);
  EXPECT_NE(timed.output.find("--max-minutes and --evaluate exclude each other"), std::string::npos) << timed.output;
}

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
