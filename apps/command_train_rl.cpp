// strehl train-rl CONFIG --out DIR [--seeds 3] [--baseline]: trains A independent SAC agents (one per
// seed: own networks, optimisers, replay ring and turbulence) as the predictive residual controller
// on top of the config's integrator (control.controller: linear or unet+linear), all environments
// in one batch on one device (rl/sac_training.h). --baseline adds the integrator alone on the same
// seeds, so every window row of metrics.csv has RL and baseline side by side. Per window: LE and
// mean SE Strehl, reward and its HDDM / TT / penalty parts, the losses, alpha and the update time;
// checkpoints of every agent (agents/agent_<a>.safetensors) after every window, with the frame they
// hold in agents/progress.json; at the end learning_curves.png (profiling/plots/rl_curves.py) and the
// per-seed diagnostics.png (profiling/plots/rl_diagnostics.py).
// --resume DIR goes on from DIR's last checkpoint (SacTraining::resume_at: the frame count, the
// schedule, the turbulence and the noise continue, the loop's commands and histories from
// agents/loop_state.safetensors, and the replay rings from DIR's --save-replay files, else empty:
// rl/replay_checkpoint.h) up to the run's frames, into a new --out; --evaluate DIR runs trained policies
// deterministically with no updates. sac.change.* (experiment 7) changes the wind or r0 of every
// environment at one frame, empties the agents' rings, and (sac.change.scratch) adds
// A agents that start from scratch at the change (role "scratch", agents/scratch_<a>.safetensors);
// a window always ends at the change, and the column `phase` says before / after (none: no change).
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iostream>

#include <yaml-cpp/yaml.h>

#include "apps/calibration_options.h"
#include "apps/cli_common.h"
#include "apps/plot_script.h"
#include "engine/core/atomic_write.h"
#include "engine/core/csv_writer.h"
#include "engine/core/progress.h"
#include "rl/replay_checkpoint.h"
#include "rl/sac_training.h"

namespace strehl::cli {

namespace {

struct TrainRlOptions {
  CommonOptions common;
  CalibrationOptions calibration;
  int seeds = 1;
  int frames = 0;
  bool baseline = false;
  bool save_replay = false;
  double max_minutes = 0;  // 0: no time budget
  std::string resume, evaluate;
};

std::string agent_file(const std::string& dir, int a) { return dir + "/agent_" + std::to_string(a) + ".safetensors"; }

void check_finite(const std::vector<SacLosses>& losses, const char* who, int64_t frame, const std::string& checkpoints,
                  bool saved) {
  for (size_t a = 0; a < losses.size(); ++a) {
    const SacLosses& l = losses[a];
    for (float v : {l.critic, l.actor, l.alpha_loss, l.alpha})
      STREHL_REQUIRE(std::isfinite(v), who, a, ": a non-finite loss in the window ending at frame ", frame,
                     " (critic ", l.critic, ", actor ", l.actor, ", alpha loss ", l.alpha_loss, ", alpha ", l.alpha,
                     "); training stopped, ", saved ? "the last good checkpoints are in " + checkpoints
                                                            : std::string("no checkpoint had been written yet"));
  }
}

void save_atomically(SacAgent& agent, const std::string& path) {
  write_atomically(path, [&](const std::string& tmp) { agent.save(tmp); });
}

// agents/progress.json: the frame the checkpoints beside it hold (written after them).
void save_progress(const std::string& checkpoints, int64_t frame, int64_t frames) {
  const std::string path = checkpoints + "/progress.json";
  JsonObject progress;
  progress.set("frame", (long long)frame).set("frames", (long long)frames);
  write_atomically(path, [&](const std::string& tmp) { progress.save(tmp); });
}

// The frame of a train-rl folder's last checkpoint, for --resume.
int64_t checkpoint_frame(const std::string& run) {
  const std::string path = run + "/agents/progress.json";
  STREHL_REQUIRE(std::filesystem::exists(path), "--resume ", run, ": no ", path,
                 " (the frame its checkpoints hold; train-rl writes it beside every checkpoint)");
  try {
    const int64_t frame = YAML::LoadFile(path)["frame"].as<int64_t>();
    STREHL_REQUIRE(frame > 0, "--resume ", run, ": ", path, " gives frame ", frame, ", expected > 0");
    return frame;
  } catch (const YAML::Exception& e) {
    fail("--resume ", run, ": cannot read the frame from ", path, " (", e.what(), ")");
  }
}

void run_train_rl(const TrainRlOptions& o) {
  const auto began = std::chrono::steady_clock::now();  // --max-minutes counts from here (the resume's reads included)
  Session s = open_session(o.common);
  SystemConfig& config = s.config;
  const Context& ctx = *s.context;
  STREHL_REQUIRE(o.resume.empty() || o.evaluate.empty(), "--resume and --evaluate exclude each other");
  STREHL_REQUIRE(!o.save_replay || o.evaluate.empty(), "--save-replay and --evaluate exclude each other (an evaluation keeps no replay)");
  STREHL_REQUIRE(o.max_minutes == 0 || o.evaluate.empty(),
                 "--max-minutes and --evaluate exclude each other (an evaluation writes no checkpoint to go on from)");
  if (o.frames > 0) config.sac.frames = o.frames;
  const int64_t start = o.resume.empty() ? 0 : checkpoint_frame(o.resume);
  STREHL_REQUIRE(start < config.sac.frames, "--resume ", o.resume, ": its checkpoints hold frame ", start,
                 " and this run ends at frame ", config.sac.frames, " (--frames or sac.frames): nothing is left to train");
  STREHL_REQUIRE(o.resume.empty() || !std::filesystem::exists(o.common.out) ||
                     !std::filesystem::equivalent(o.resume, o.common.out),
                 "--out ", o.common.out, " is the --resume folder: a resumed run writes its own metrics.csv (frames ",
                 start + 1, " on) and checkpoints into a new folder");
  prepare_output_dir(o.common.out);
  const std::string checkpoints = o.common.out + "/agents";
  std::filesystem::create_directories(checkpoints);

  SacTrainingSpec spec;
  spec.agents = o.seeds;
  spec.baseline = o.baseline;
  spec.evaluate = !o.evaluate.empty();
  spec.schedule = config.sac;
  const SacChangeConfig& change = config.sac.change;
  // Env layout [agents | baselines | scratch], every copy on the agents' seeds.
  std::vector<EnvCondition> conditions;
  for (int e = 0; e < spec.envs(); ++e)
    conditions.push_back({config.loop.seed + uint32_t(e % o.seeds), config.atmosphere.r0_m, config.wfs.magnitude});
  AoEnv env(ctx, config, conditions);
  CachedCalibration cal = calibrate_env(ctx, config, env, o.calibration);
  const bool uses_unet = config.control.controller != "linear";
  STREHL_REQUIRE(!uses_unet || !config.control.unet.empty(), "control.controller '", config.control.controller,
                 "' needs control.unet: the folder of a strehl train-unet run (--set control.unet=DIR)");
  const TrainedUNet trained = uses_unet ? read_trained_unet(config.control.unet, config.control) : TrainedUNet{};
  SacTraining training(env, cal.calibration, uses_unet ? &trained : nullptr, spec);
  const std::string load_dir = !o.resume.empty() ? o.resume : o.evaluate;
  for (int a = 0; a < o.seeds && !load_dir.empty(); ++a) training.agent(a).load(agent_file(load_dir + "/agents", a));
  const int64_t change_frame = training.change_frame();  // 0: no change
  const bool scratch = training.scratch_agents() > 0;
  std::string replay_resumed;
  if (start > 0) {
    for (int a = 0; a < training.scratch_agents() && start > change_frame; ++a)
      training.scratch_agent(a).load(o.resume + "/agents/scratch_" + std::to_string(a) + ".safetensors");
    const std::string loop_state = o.resume + "/agents/loop_state.safetensors";
    const bool loop_restored = std::filesystem::exists(loop_state);
    if (loop_restored) training.load_loop_state(loop_state);
    replay_resumed = (loop_restored ? "the loop's commands and histories restored; "
                                    : "the loop closes again from flat mirrors (no " + loop_state + "); ") +
                     restore_replay_checkpoint(training, o.resume + "/agents", start);
    std::cerr << "strehl: resuming " << o.resume << " at frame " << start << " (skipping the environments " << start
              << " frames on; " << replay_resumed << ")\n";
    training.resume_at(start);
  }

  JsonObject meta;
  meta.set("calibration", cal.dir.empty() ? std::string("(not cached)") : cal.dir)
      .set("agents", o.seeds)
      .set("baseline", o.baseline ? "env A + a: the integrator alone on agent a's seed" : "none")
      .set("mode", spec.evaluate ? "evaluate " + o.evaluate
                                 : (o.resume.empty() ? "train" : "resume " + o.resume + " at frame " + std::to_string(start)))
      .set("replay", o.resume.empty() ? std::string(spec.evaluate ? "none (evaluation)" : "from empty rings") : replay_resumed)
      .set("first_frame", (long long)(start + 1))
      .set("controller", config.control.controller)
      .set("valid_actuators", env.hddm().actuator_count())
      .set("grid_px", cal.calibration.vdm.size);
  if (change_frame > 0) {
    JsonObject c;
    c.set("frame", (long long)change_frame).set("kind", change.kind);
    if (change.kind == "wind_direction") c.set("wind_direction_offset_deg", change.wind_direction_offset_deg);
    if (change.kind == "wind_speed") c.set("wind_speeds_mps", change.wind_speeds_mps);
    if (change.kind == "r0") c.set("r0_m", change.r0_m);
    c.set("replay", spec.evaluate ? "none (evaluation)" : "emptied at the change")
        .set("reset_optimisers", change.reset_optimisers ? "true" : "false")
        .set("explore_always", change.explore_always ? "true" : "false")
        .set("scratch", scratch ? "the last A envs: the integrator alone, a fresh agent from the change on" : "none");
    meta.set("change", c);
  }
  meta.set("env_layout", std::string("[agents") + (o.baseline ? " | baselines" : "") + (scratch ? " | scratch" : "") +
                             "], " + std::to_string(o.seeds) + " each, env e on seed loop.seed + e % agents");
  write_run_files(o.common.out, s, meta);
  CsvWriter metrics(o.common.out + "/metrics.csv",
                    {"frame", "env", "role", "agent", "seed", "r0_m", "magnitude", "exploring", "sr_le", "sr_se_mean",
                     "reward", "reward_hddm", "reward_tt", "reward_penalty", "action_rms_v", "tt_action_rms_v", "clipped_fraction",
                     "critic_loss", "actor_loss", "alpha_loss", "alpha", "updates", "update_ms", "phase", "window_wall_s"});
  const int64_t frames = config.sac.frames;
  const int window = std::min<int64_t>(config.loop.window_frames, frames), E = env.envs();
  std::cerr << "strehl: " << o.seeds << " agent(s)" << (o.baseline ? " + baseline" : "") << (scratch ? " + scratch" : "")
            << ", " << frames << " frames";
  if (change_frame > 0) std::cerr << ", " << change.kind << " change at frame " << change_frame;
  std::cerr << ", writing to " << o.common.out << "\n";
  Progress progress(spec.evaluate ? "evaluate-rl" : "train-rl", frames - start);
  progress.set_unit(E > 1 ? "frames (x" + std::to_string(E) + " envs)" : "frames");
  std::string extra;
  bool saved = false;
  int64_t last = frames;  // the last frame run (before frames when the time budget ran out)
  auto window_began = std::chrono::steady_clock::now();  // the wall time of a window's row, checkpoints included
  for (int64_t f = start + 1; f <= frames; ++f) {
    const bool exploring = training.exploring(), scratch_exploring = training.scratch_exploring();
    training.step();
    // A window always ends at the change, so that no row mixes the two conditions.
    if (f % window == 0 || f == frames || f == change_frame) {
      const SacWindow w = training.window();
      const auto window_end = std::chrono::steady_clock::now();
      const double window_wall_s = std::chrono::duration<double>(window_end - window_began).count();
      window_began = window_end;
      const std::vector<float> le = env.science().long_exposure_strehl_host();
      const std::vector<float> se = env.science().mean_short_exposure_strehl_host();
      env.science().reset_long_exposure();
      const bool after = change_frame > 0 && f > change_frame;
      const std::string phase = change_frame == 0 ? "none" : (after ? "after" : "before");
      double rl = 0, base = 0, from_scratch = 0;
      for (int e = 0; e < E; ++e) {
        const int a = e % o.seeds;
        const bool agent_env = e < o.seeds, scratch_env = scratch && e >= spec.scratch_env(0);
        const bool learning = agent_env || (scratch_env && after);  // losses and update time to show
        const SacLosses l = agent_env ? w.losses[a] : (learning ? w.scratch_losses[a] : SacLosses{0, 0, 0, 0, 0, 0});
        const std::string role = agent_env ? "rl" : (scratch_env ? "scratch" : "baseline");
        auto loss = [&](float v) { return learning ? csv_value(double(v)) : std::string(); };
        metrics.row({csv_value((long long)f), csv_value(e), role, csv_value(a), csv_value(conditions[e].seed),
                     csv_value(env.atmosphere().env_r0_m(e)), csv_value(conditions[e].magnitude),
                     csv_value((scratch_env ? scratch_exploring : exploring) ? 1 : 0), csv_value(double(le[e])),
                     csv_value(double(se[e])), csv_value(w.reward[e][reward_total]), csv_value(w.reward[e][reward_hddm]),
                     csv_value(w.reward[e][reward_tt]), csv_value(w.reward[e][reward_penalty]),
                     csv_value(w.commands[e].action_rms_v), csv_value(w.commands[e].tt_action_rms_v),
                     csv_value(w.commands[e].clipped_fraction), loss(l.critic),
                     loss(l.actor), loss(l.alpha_loss), loss(l.alpha),
                     csv_value((long long)(scratch_env ? w.scratch_updates : w.updates)),
                     learning ? csv_value(w.update_ms) : std::string(), phase, csv_value(window_wall_s)});
        (agent_env ? rl : (scratch_env ? from_scratch : base)) += le[e] / o.seeds;
      }
      const bool show_scratch = scratch && after;
      extra = "SR_LE RL " + csv_value(rl) + (show_scratch ? ", scratch " + csv_value(from_scratch) : "") +
              (o.baseline ? ", baseline " + csv_value(base) : "") + (change_frame > 0 ? " (" + phase + " change)" : "");
      std::cerr << "\nframe " << f << ": LE Strehl RL " << rl << (show_scratch ? " vs scratch " + csv_value(from_scratch) : "")
                << (o.baseline ? " vs baseline " + csv_value(base) : "") << " (mean of " << o.seeds << ")"
                << (change_frame > 0 ? ", " + phase + " the " + change.kind + " change" : "") << ", updates " << w.updates
                << (show_scratch ? " (scratch " + std::to_string(w.scratch_updates) + ")" : "") << ", update "
                << w.update_ms << " ms\n";
      if (!spec.evaluate) {
        check_finite(w.losses, "SAC agent ", f, checkpoints, saved);
        if (show_scratch) check_finite(w.scratch_losses, "SAC scratch agent ", f, checkpoints, saved);
        saved = true;
        for (int a = 0; a < o.seeds; ++a) save_atomically(training.agent(a), agent_file(checkpoints, a));
        for (int a = 0; a < training.scratch_agents() && after; ++a)
          save_atomically(training.scratch_agent(a), checkpoints + "/scratch_" + std::to_string(a) + ".safetensors");
        write_atomically(checkpoints + "/loop_state.safetensors",
                         [&](const std::string& tmp) { training.save_loop_state(tmp); });
        save_progress(checkpoints, f, frames);
      }
    }
    progress.update(f - start, extra);
    // The time budget ends a run at a window's end, just after its checkpoint (a device call's limit
    // then cuts nothing: --resume goes on from here).
    if (o.max_minutes > 0 && f < frames && f % window == 0 &&
        std::chrono::duration<double>(std::chrono::steady_clock::now() - began).count() > 60.0 * o.max_minutes) {
      last = f;
      break;
    }
  }
  progress.finish();
  if (last < frames)
    std::cerr << "strehl: stopped at frame " << last << " of " << frames << ": the time budget (--max-minutes "
              << o.max_minutes << ") ran out; go on with --resume " << o.common.out << "\n";
  if (o.save_replay) {
    const auto begin = std::chrono::steady_clock::now();
    const int64_t bytes = save_replay_checkpoint(training, checkpoints, last);
    const std::chrono::duration<double> took = std::chrono::steady_clock::now() - begin;
    std::cerr << "strehl: wrote the replay rings (" << training.replay_size() << " transitions per agent, "
              << double(bytes) / 1e9 << " GB) to " << checkpoints << " in " << took.count() << " s\n";
  }
  // The curves of this run (a resumed one: its own frames; merge_resumed_metrics.py joins the parts).
  const std::string title = config.name + (spec.evaluate ? ", evaluation" : "") + ", r0 " + csv_value(config.atmosphere.r0_m) +
                            " m, M " + csv_value(config.wfs.magnitude);
  const bool plotted = draw_plot("rl_curves.py", {o.common.out + "/learning_curves.png", title,
                                                  std::filesystem::path(o.common.out).filename().string() + "=" + o.common.out + "/metrics.csv"});
  const bool diagnosed =
      plotted && draw_plot("rl_diagnostics.py", {o.common.out + "/diagnostics.png", title, o.common.out + "/metrics.csv"});
  std::cout << "train-rl: "
            << (start > 0 || last < frames ? "frames " + std::to_string(start + 1) + "-" + std::to_string(last)
                                           : std::to_string(frames) + " frames")
            << "; wrote metrics.csv"
            << (spec.evaluate ? "" : ", agents/agent_<a>.safetensors, agents/loop_state.safetensors, agents/progress.json")
            << (scratch ? ", agents/scratch_<a>.safetensors" : "") << (o.save_replay ? ", agents/replay_<a>.npy, agents/replay.json" : "") << (plotted ? ", learning_curves.png" : "") << (diagnosed ? ", diagnostics.png" : "") << " to "
            << o.common.out << "\n";
}

}  // namespace

void register_train_rl(CLI::App& app) {
  auto o = std::make_shared<TrainRlOptions>();
  auto* cmd = app.add_subcommand("train-rl", "train SAC predictive controllers (one per seed) on the batched loop");
  add_common_options(cmd, o->common, true, "output directory");
  cmd->get_option("--out")->required();
  add_calibration_options(cmd, o->calibration);
  cmd->add_option("--seeds", o->seeds, "independent agents, seeds loop.seed + a (default 1)")->check(CLI::Range(1, 64));
  cmd->add_option("--frames", o->frames, "frames (default sac.frames)")->check(kPositive);
  cmd->add_flag("--baseline", o->baseline, "also step the integrator alone on the same seeds");
  cmd->add_option("--resume", o->resume, "a train-rl folder: go on from its last checkpoint up to the run's frames (new --out)");
  cmd->add_flag("--save-replay", o->save_replay,
               "at the end, also write the replay rings (7 GB an agent at 50k transitions) for an exact --resume");
  cmd->add_option("--max-minutes", o->max_minutes,
                  "stop at the first window's end past this wall time, checkpointed (and --save-replay's rings): "
                  "--resume goes on")
      ->check(kNonNegative);
  cmd->add_option("--evaluate", o->evaluate, "a train-rl folder: run its agents deterministically, no updates");
  cmd->callback([o] { run_train_rl(*o); });
}

}  // namespace strehl::cli
