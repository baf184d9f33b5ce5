#include "apps/cli_common.h"

#include <ctime>
#include <filesystem>
#include <iostream>

#include "apps/version.h"
#include "engine/config/config_io.h"
#include "engine/core/error.h"
#include "engine/core/npy.h"

namespace strehl::cli {

void add_common_options(CLI::App* command, CommonOptions& options, bool config_required, const char* out_help) {
  auto* config = command->add_option("config", options.config_path,
                                     "YAML system config (configs/paper/*.yaml, configs/small.yaml)");
  if (config_required)
    config->required();
  else
    config->description("YAML system config; default: the built-in paper system (M = 9, r0 = 0.12 m)");
  command->add_option("--set", options.sets, "override a config field, e.g. --set atmosphere.r0_m=0.16 (repeatable)")
      ->take_all()
      ->allow_extra_args(false);
  command->add_option("--device", options.device, "auto (GPU if present), cpu or cuda")
      ->check(CLI::IsMember({"auto", "cpu", "cuda"}));
  if (out_help) command->add_option("--out", options.out, out_help);
}

Session open_session(const CommonOptions& options) {
  Session s;
  s.config = load_config(options.config_path, options.sets);
  Device device = resolve_device(options.device);
  s.context = std::make_unique<Context>(device);
  std::cerr << "strehl: system '" << s.config.name << "' on " << describe_device(device) << "\n";
  return s;
}

void prepare_output_dir(const std::string& dir) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (fs::exists(dir) && !fs::is_directory(dir)) fail("--out ", dir, ": exists and is not a directory");
  fs::create_directories(dir, ec);
  if (ec) fail("--out ", dir, ": cannot create the directory (", ec.message(), ")");
}

void write_run_files(const std::string& dir, const Session& session, JsonObject meta) {
  save_config(session.config, dir + "/config.yaml");
  meta.set("system", session.config.name);
  meta.set("device", describe_device(session.context->device()));
  meta.set("strehl_version", strehl_version());  // ("strehl" is the psf command's Strehl ratio)
  meta.save(dir + "/meta.json");
}

std::vector<float> read_phase_file(const std::string& path, int pupil_px) {
  NpyArray a = read_npy(path);
  bool square = a.shape.size() == 2 && a.shape[0] == pupil_px && a.shape[1] == pupil_px;
  bool single = a.shape.size() == 3 && a.shape[0] == 1 && a.shape[1] == pupil_px && a.shape[2] == pupil_px;
  if (!square && !single) {
    std::string shape = "(";
    for (size_t i = 0; i < a.shape.size(); ++i) shape += (i ? ", " : "") + std::to_string(a.shape[i]);
    fail("--phase ", path, ": shape ", shape, ") does not match the pupil; expected (", pupil_px, ", ", pupil_px,
         ") of OPD in um");
  }
  for (float v : a.data)
    if (!std::isfinite(v)) fail("--phase ", path, ": holds NaN or infinite values");
  return a.data;
}

std::string default_run_dir(const std::string& name) {
  std::time_t t = std::time(nullptr);
  char stamp[32];
  std::strftime(stamp, sizeof stamp, "%Y%m%d-%H%M%S", std::localtime(&t));
  return "runs/" + name + "-" + stamp;
}

}  // namespace strehl::cli
