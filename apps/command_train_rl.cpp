// strehl train-rl CONFIG --out DIR [--seeds 3] [--baseline]: trains A independent SAC agents (one per
// seed: own networks, optimisers, replay ring and turbulence) as the predictive residual controller
// on top of the config's integrator (control.controller: linear or unet+linear), all environments
// in one batch on one device (rl/sac_training.h). --baseline adds the integrator alone on the same
// seeds, so every window row of metrics.csv has RL and baseline side by side. Per window: LE and
// mean SE Strehl, reward and its HDDM / TT / penalty parts, the losses, alpha and the update time;
// checkpoints of every agent (agents/agent_<a>.safetensors) after every window. --resume DIR loads
// the agents of an earlier run and trains on (the replay ring starts empty); --evaluate DIR runs
// trained policies deterministically with no updates.
#include <cmath>
#include <filesystem>
#include <iostream>

#include "apps/calibration_options.h"
#include "apps/cli_common.h"
#include "engine/core/csv_writer.h"
#include "engine/core/progress.h"
#include "rl/sac_training.h"

namespace strehl::cli {

namespace {

struct TrainRlOptions {
  CommonOptions common;
  CalibrationOptions calibration;
  int seeds = 1;
  int frames = 0;
  bool baseline = false;
  std::string resume, evaluate;
};

std::string agent_file(const std::string& dir, int a) { return dir + "/agent_" + std::to_string(a) + ".safetensors"; }

void check_finite(const SacWindow& w, int64_t frame, const std::string& checkpoints, bool saved) {
  for (size_t a = 0; a < w.losses.size(); ++a) {
    const SacLosses& l = w.losses[a];
    for (float v : {l.critic, l.actor, l.alpha_loss, l.alpha})
      STREHL_REQUIRE(std::isfinite(v), "SAC agent ", a, ": a non-finite loss in the window ending at frame ", frame,
                     " (critic ", l.critic, ", actor ", l.actor, ", alpha loss ", l.alpha_loss, ", alpha ", l.alpha,
                     "); training stopped, ", saved ? "the last good checkpoints are in " + checkpoints
                                                            : std::string("no checkpoint had been written yet"));
  }
}

void run_train_rl(const TrainRlOptions& o) {
  Session s = open_session(o.common);
  SystemConfig& config = s.config;
  const Context& ctx = *s.context;
  STREHL_REQUIRE(o.resume.empty() || o.evaluate.empty(), "--resume and --evaluate exclude each other");
  if (o.frames > 0) config.sac.frames = o.frames;
  prepare_output_dir(o.common.out);
  const std::string checkpoints = o.common.out + "/agents";
  std::filesystem::create_directories(checkpoints);

  SacTrainingSpec spec;
  spec.agents = o.seeds;
  spec.baseline = o.baseline;
  spec.evaluate = !o.evaluate.empty();
  spec.schedule = config.sac;
  std::vector<EnvCondition> conditions;
  for (int copy = 0; copy < (o.baseline ? 2 : 1); ++copy)
    for (int a = 0; a < o.seeds; ++a)
      conditions.push_back({config.loop.seed + uint32_t(a), config.atmosphere.r0_m, config.wfs.magnitude});
  AoEnv env(ctx, config, conditions);
  CachedCalibration cal = calibrate_env(ctx, config, env, o.calibration);
  const bool uses_unet = config.control.controller != "linear";
  STREHL_REQUIRE(!uses_unet || !config.control.unet.empty(), "control.controller '", config.control.controller,
                 "' needs control.unet: the folder of a strehl train-unet run (--set control.unet=DIR)");
  const TrainedUNet trained = uses_unet ? read_trained_unet(config.control.unet) : TrainedUNet{};
  SacTraining training(env, cal.calibration, uses_unet ? &trained : nullptr, spec);
  const std::string load_dir = !o.resume.empty() ? o.resume : o.evaluate;
  for (int a = 0; a < o.seeds && !load_dir.empty(); ++a) training.agent(a).load(agent_file(load_dir + "/agents", a));

  JsonObject meta;
  meta.set("calibration", cal.dir.empty() ? std::string("(not cached)") : cal.dir)
      .set("agents", o.seeds)
      .set("baseline", o.baseline ? "env A + a: the integrator alone on agent a's seed" : "none")
      .set("mode", spec.evaluate ? "evaluate " + o.evaluate : (o.resume.empty() ? "train" : "resume " + o.resume))
      .set("controller", config.control.controller)
      .set("valid_actuators", env.hddm().actuator_count())
      .set("grid_px", cal.calibration.vdm.size);
  write_run_files(o.common.out, s, meta);
  CsvWriter metrics(o.common.out + "/metrics.csv",
                    {"frame", "env", "role", "agent", "seed", "r0_m", "magnitude", "exploring", "sr_le", "sr_se_mean",
                     "reward", "reward_hddm", "reward_tt", "reward_penalty", "critic_loss", "actor_loss", "alpha_loss",
                     "alpha", "updates", "update_ms"});
  const int64_t frames = config.sac.frames;
  const int window = std::min<int64_t>(config.loop.window_frames, frames), E = env.envs();
  std::cerr << "strehl: " << o.seeds << " agent(s)" << (o.baseline ? " + baseline" : "") << ", " << frames
            << " frames, writing to " << o.common.out << "\n";
  Progress progress(spec.evaluate ? "evaluate-rl" : "train-rl", frames);
  progress.set_unit(E > 1 ? "frames (x" + std::to_string(E) + " envs)" : "frames");
  std::string extra;
  bool saved = false;
  for (int64_t f = 1; f <= frames; ++f) {
    const bool exploring = training.exploring();
    training.step();
    if (f % window == 0 || f == frames) {
      const SacWindow w = training.window();
      const std::vector<float> le = env.science().long_exposure_strehl_host();
      const std::vector<float> se = env.science().mean_short_exposure_strehl_host();
      env.science().reset_long_exposure();
      double rl = 0, base = 0;
      for (int e = 0; e < E; ++e) {
        const bool agent_env = e < o.seeds;
        const int a = e % o.seeds;
        const SacLosses l = agent_env ? w.losses[a] : SacLosses{0, 0, 0, 0, 0, 0};
        metrics.row({csv_value((long long)f), csv_value(e), std::string(agent_env ? "rl" : "baseline"), csv_value(a),
                     csv_value(conditions[e].seed), csv_value(conditions[e].r0_m), csv_value(conditions[e].magnitude),
                     csv_value(exploring ? 1 : 0), csv_value(double(le[e])), csv_value(double(se[e])),
                     csv_value(w.reward[e][reward_total]), csv_value(w.reward[e][reward_hddm]),
                     csv_value(w.reward[e][reward_tt]), csv_value(w.reward[e][reward_penalty]),
                     agent_env ? csv_value(double(l.critic)) : std::string(), agent_env ? csv_value(double(l.actor)) : std::string(),
                     agent_env ? csv_value(double(l.alpha_loss)) : std::string(), agent_env ? csv_value(double(l.alpha)) : std::string(),
                     csv_value((long long)w.updates), agent_env ? csv_value(w.update_ms) : std::string()});
        (agent_env ? rl : base) += le[e] / o.seeds;
      }
      extra = "SR_LE RL " + csv_value(rl) + (o.baseline ? ", baseline " + csv_value(base) : "");
      std::cerr << "\nframe " << f << ": LE Strehl RL " << rl << (o.baseline ? " vs baseline " + csv_value(base) : "")
                << " (mean of " << o.seeds << "), updates " << w.updates << ", update " << w.update_ms << " ms\n";
      if (!spec.evaluate) {
        check_finite(w, f, checkpoints, saved);
        saved = true;
        for (int a = 0; a < o.seeds; ++a) {
          const std::string path = agent_file(checkpoints, a);
          training.agent(a).save(path + ".tmp");  // a crash mid-write keeps the previous checkpoint
          std::filesystem::rename(path + ".tmp", path);
        }
      }
    }
    progress.update(f, extra);
  }
  progress.finish();
  std::cout << "train-rl: " << frames << " frames; wrote metrics.csv" << (spec.evaluate ? "" : ", agents/agent_<a>.safetensors")
            << " to " << o.common.out << "\n";
}

}  // namespace

void register_train_rl(CLI::App& app) {
  auto o = std::make_shared<TrainRlOptions>();
  auto* cmd = app.add_subcommand("train-rl", "train SAC predictive controllers (one per seed) on the batched loop");
  add_common_options(cmd, o->common, true, "output directory");
  cmd->get_option("--out")->required();
  add_calibration_options(cmd, o->calibration);
  cmd->add_option("--seeds", o->seeds, "independent agents, seeds loop.seed + a (default 1)")->check(CLI::Range(1, 64));
  cmd->add_option("--frames", o->frames, "frames (default sac.frames)")->check(CLI::PositiveNumber);
  cmd->add_flag("--baseline", o->baseline, "also step the integrator alone on the same seeds");
  cmd->add_option("--resume", o->resume, "a train-rl folder: load its agents and train on");
  cmd->add_option("--evaluate", o->evaluate, "a train-rl folder: run its agents deterministically, no updates");
  cmd->callback([o] { run_train_rl(*o); });
}

}  // namespace strehl::cli
