// strehl predictive-check CONFIG --out DIR [--frames 2000] [--agents DIR]: experiment 5 of SPEC.md
// section 6. On identical turbulence and noise (one environment, loop.seed) it runs the integrator with
// delay 0 (the non-physical reference: the correction of a frame acts on that frame), delay 1 and delay
// 2, and with --agents the trained SAC policy of a train-rl folder (agent 0, mean action, delay 2).
// Every run reconstructs z as control.controller says (linear, unet or unet+linear with control.unet),
// which must be the controller the agent was trained on.
// Each run's command history is projected on the Btt modes; the per-mode mean L1 distance to the
// delay-0 run says how close a controller comes to having no delay. Writes modes.csv (per mode),
// timeseries.csv (modes 4 and 100 and tip over the last 50 frames), summary.csv (LE Strehl and mean
// distance per run) and predictive_check.png.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <memory>

#include "apps/calibration_options.h"
#include "apps/cli_common.h"
#include "apps/plot_script.h"
#include "engine/config/config_io.h"
#include "engine/control/closed_loop.h"
#include "engine/core/csv_writer.h"
#include "rl/sac_training.h"

namespace strehl::cli {

namespace {

struct PredictiveCheckOptions {
  CommonOptions common;
  CalibrationOptions calibration;
  int frames = 2000;
  std::string agents;
};

struct Run {
  std::string name;
  std::vector<Eigen::VectorXd> modes;  // per frame: Btt modal coefficients of C_t
  double sr_le = 0;
};

// The commands of `frames` frames of one controller, projected on the Btt modes.
Run run_controller(const Context& ctx, SystemConfig config, const CachedCalibration& cal, const TrainedUNet* unet,
                   const std::string& name, int delay, int frames, const std::string& agents) {
  config.control.delay_frames = delay;
  AoEnv env(ctx, config, 1);
  env.hddm().select(cal.calibration.valid_actuators);
  const int total = env.hddm().actuator_count() + 2;
  const Eigen::MatrixXd& projector = cal.calibration.basis.projector;
  Run run{name, {}, 0};
  auto record = [&](const float* command) {
    std::vector<float> c(total);
    ctx.copy_to_host(c.data(), command, sizeof(float) * total);
    run.modes.push_back(projector * Eigen::Map<Eigen::VectorXf>(c.data(), total).cast<double>());
  };
  if (agents.empty()) {
    Integrator integrator(ctx, config.control, cal.calibration.command, cal.calibration.basis, total - 2, 1);
    integrator.set_linear_enabled(config.control.controller != "unet");
    std::unique_ptr<UNetReconstructor> reconstructor;
    if (unet) reconstructor = std::make_unique<UNetReconstructor>(ctx, cal.calibration, env.wfs(), *unet, 1);
    ClosedLoop loop(env, &integrator, reconstructor.get());
    for (int f = 0; f < frames; ++f) {
      loop.step();
      record(integrator.command());
    }
  } else {
    const SystemConfig trained = load_config(agents + "/config.yaml");
    STREHL_REQUIRE(trained.control.controller == config.control.controller, "predictive-check --agents ", agents,
                   ": the agent was trained on control.controller '", trained.control.controller, "', this check runs '",
                   config.control.controller, "' (--set control.controller=", trained.control.controller, ")");
    SacTrainingSpec spec;
    spec.agents = 1;
    spec.evaluate = true;
    spec.schedule = trained.sac;  // the networks the agents were trained with
    spec.schedule.change = SacChangeConfig{};  // an experiment-7 run's change of conditions is not this check's
    SacTraining training(env, cal.calibration, unet, spec);
    training.agent(0).load(agents + "/agents/agent_0.safetensors");
    for (int f = 0; f < frames; ++f) {
      training.step();
      record(training.integrator().command());
    }
  }
  run.sr_le = env.science().long_exposure_strehl_host()[0];
  return run;
}

void run_predictive_check(const PredictiveCheckOptions& o) {
  Session s = open_session(o.common);
  const Context& ctx = *s.context;
  for (const char* file : {"/config.yaml", "/agents/agent_0.safetensors"})
    STREHL_REQUIRE(o.agents.empty() || std::filesystem::exists(o.agents + file), "--agents ", o.agents, ": ", file + 1,
                   " is missing (expected the output folder of strehl train-rl)");
  prepare_output_dir(o.common.out);
  AoEnv probe(ctx, s.config, 1);  // for the calibration's mirror geometry
  const CachedCalibration cal = calibrate_env(ctx, s.config, probe, o.calibration);
  const std::string& controller = s.config.control.controller;
  STREHL_REQUIRE(controller == "linear" || controller == "unet" || controller == "unet+linear",
                 "predictive-check: control.controller '", controller, "' must be linear, unet or unet+linear");
  const bool uses_unet = controller != "linear";
  STREHL_REQUIRE(!uses_unet || !s.config.control.unet.empty(), "predictive-check: control.controller '", controller,
                 "' needs control.unet: the folder of a strehl train-unet run (--set control.unet=DIR)");
  const TrainedUNet trained = uses_unet ? read_trained_unet(s.config.control.unet, s.config.control) : TrainedUNet{};
  const TrainedUNet* unet = uses_unet ? &trained : nullptr;
  std::vector<Run> runs;
  for (int delay : {0, 1, 2})
    runs.push_back(run_controller(ctx, s.config, cal, unet, "integrator_delay" + std::to_string(delay), delay, o.frames, ""));
  if (!o.agents.empty()) runs.push_back(run_controller(ctx, s.config, cal, unet, "rl_delay2", 2, o.frames, o.agents));
  JsonObject meta;
  meta.set("frames", o.frames).set("agents", o.agents.empty() ? std::string("(none)") : o.agents).set("controller", controller);
  write_run_files(o.common.out, s, meta);

  const Run& reference = runs[0];
  const int modes = int(reference.modes[0].size()), hddm_modes = modes - 2;
  std::vector<std::string> columns{"mode", "kind"};
  for (size_t r = 1; r < runs.size(); ++r) columns.push_back("l1_" + runs[r].name);
  CsvWriter per_mode(o.common.out + "/modes.csv", columns);
  std::vector<double> mean_distance(runs.size(), 0.0);
  for (int m = 0; m < modes; ++m) {
    std::vector<std::string> row{csv_value(m), m < hddm_modes ? "hddm" : (m == hddm_modes ? "tip" : "tilt")};
    for (size_t r = 1; r < runs.size(); ++r) {
      double l1 = 0;
      for (int f = 0; f < o.frames; ++f) l1 += std::abs(runs[r].modes[f][m] - reference.modes[f][m]);
      l1 /= o.frames;
      mean_distance[r] += l1 / modes;
      row.push_back(csv_value(l1));
    }
    per_mode.row(row);
  }
  const int shown[3] = {std::min(4, hddm_modes - 1), std::min(100, hddm_modes - 1), hddm_modes};
  CsvWriter series(o.common.out + "/timeseries.csv", {"frame", "run", "mode_" + std::to_string(shown[0]),
                                                      "mode_" + std::to_string(shown[1]), "tip"});
  for (const Run& r : runs)
    for (int f = std::max(0, o.frames - 50); f < o.frames; ++f)
      series.row({csv_value(f + 1), r.name, csv_value(r.modes[f][shown[0]]), csv_value(r.modes[f][shown[1]]),
                  csv_value(r.modes[f][shown[2]])});
  CsvWriter summary(o.common.out + "/summary.csv", {"run", "sr_le", "mean_l1_to_delay0"});
  std::printf("run                 LE Strehl   mean per-mode L1 to delay 0 (Btt units)\n");
  for (size_t r = 0; r < runs.size(); ++r) {
    summary.row({runs[r].name, csv_value(runs[r].sr_le), csv_value(mean_distance[r])});
    std::printf("%-18s  %9.4f   %.6g\n", runs[r].name.c_str(), runs[r].sr_le, mean_distance[r]);
  }
  const bool plotted = draw_plot("predictive_check.py", {o.common.out + "/predictive_check.png", o.common.out});
  std::cout << "predictive-check: wrote modes.csv, timeseries.csv, summary.csv" << (plotted ? ", predictive_check.png" : "")
            << " to " << o.common.out << "\n";
}

}  // namespace

void register_predictive_check(CLI::App& app) {
  auto o = std::make_shared<PredictiveCheckOptions>();
  auto* cmd = app.add_subcommand("predictive-check",
                                 "per-mode distance of delayed controllers (and a trained agent) to a zero-delay integrator");
  add_common_options(cmd, o->common, true, "output directory");
  cmd->get_option("--out")->required();
  add_calibration_options(cmd, o->calibration);
  cmd->add_option("--frames", o->frames, "frames per run (default 2000)")->check(kPositive);
  cmd->add_option("--agents", o->agents, "a train-rl folder: its agent 0 joins as a delay-2 controller");
  cmd->callback([o] { run_predictive_check(*o); });
}

}  // namespace strehl::cli
