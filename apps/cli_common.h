// What every subcommand shares: the config path, --set overrides, --device, --out, and the files
// every output directory holds (the resolved config.yaml and meta.json).
#pragma once
#include <CLI/CLI.hpp>

#include <cstdlib>
#include <memory>
#include <string>
#include <vector>

#include "engine/config/system_config.h"
#include "engine/core/context.h"
#include "engine/core/json_writer.h"

namespace strehl::cli {

// Number checks whose refusals say what is allowed (CLI11's PositiveNumber names a range up to 1.8e308):
// "--frames: 0 is not allowed: give a number greater than 0".
inline CLI::Validator number_check(bool zero_allowed) {
  return CLI::Validator(
      [zero_allowed](std::string& text) -> std::string {
        char* end = nullptr;
        const double v = std::strtod(text.c_str(), &end);
        if (end == text.c_str() || *end != '\0') return "'" + text + "' is not a number";
        if (v > 0 || (zero_allowed && v == 0)) return "";
        return text + " is not allowed: give a number " + (zero_allowed ? "of 0 or more" : "greater than 0");
      },
      zero_allowed ? "NUMBER >= 0" : "NUMBER > 0");
}
inline const CLI::Validator kPositive = number_check(false);
inline const CLI::Validator kNonNegative = number_check(true);

struct CommonOptions {
  std::string config_path;  // empty: the built-in paper system
  std::vector<std::string> sets;
  std::string device = "auto";
  std::string out;
};

// Adds CONFIG (positional; required or optional), --set and --device; --out when out_help is given.
void add_common_options(CLI::App* command, CommonOptions& options, bool config_required, const char* out_help);

struct Session {
  SystemConfig config;
  std::unique_ptr<Context> context;
};
// Loads and validates the config, resolves the device and prints one line naming both.
Session open_session(const CommonOptions& options);

// Creates the output directory (and parents); an existing file there or no permission is an error.
void prepare_output_dir(const std::string& dir);
// config.yaml and meta.json in dir; meta gets the device and the config's name added.
void write_run_files(const std::string& dir, const Session& session, JsonObject meta);
// The shape check every --phase input gets: P x P (or 1 x P x P) of um.
std::vector<float> read_phase_file(const std::string& path, int pupil_px);
// A default run directory: runs/<name>-<YYYYmmdd-HHMMSS>.
std::string default_run_dir(const std::string& name);

void register_run(CLI::App& app);
void register_screens(CLI::App& app);
void register_wfs(CLI::App& app);
void register_psf(CLI::App& app);
void register_bench(CLI::App& app);
void register_bench_loop(CLI::App* bench);
void register_bench_nn(CLI::App* bench);
void register_bench_sac(CLI::App* bench);
void register_bench_conv(CLI::App* bench);
void register_bench_critical_path(CLI::App* bench);
// "1,8,64" -> {1, 8, 64}; a clear error for anything else.
std::vector<int> parse_batch_sizes(const std::string& text);
void register_calibrate(CLI::App& app);
void register_scan_gain(CLI::App& app);
void register_dataset(CLI::App& app);
void register_train_unet(CLI::App& app);
void register_eval_reconstruction(CLI::App& app);
void register_train_rl(CLI::App& app);
void register_predictive_check(CLI::App& app);
void register_reproduce(CLI::App& app);

}  // namespace strehl::cli
