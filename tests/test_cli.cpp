// End to end through the real command line: outputs, their shapes and metadata, and one clear
// error line for each kind of bad input.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "engine/config/config_io.h"
#include "engine/core/device.h"
#include "engine/core/npy.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

namespace fs = std::filesystem;

using Result = testing::CliResult;

Result strehl_cli(const std::string& args) {
  // Runs that calibrate keep their cache under the temp folder, not the user's home.
  const std::string cache = (std::filesystem::temp_directory_path() / "strehl_cli_cache").string();
  return testing::run_strehl(args, "STREHL_CACHE=" + cache);
}

std::string small() { return std::string(STREHL_SOURCE_DIR) + "/configs/small.yaml"; }

fs::path fresh_dir(const std::string& name) {
  fs::path p = fs::temp_directory_path() / ("strehl_cli_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  return p;
}

std::string read_text(const fs::path& p) { return testing::read_text(p.string()); }

void write_text(const fs::path& p, const std::string& text) { std::ofstream(p) << text; }

// Bad input: one line naming the problem, non-zero exit, never a crash.
void expect_error(const std::string& args, const std::string& needle) {
  auto r = strehl_cli(args);
  EXPECT_NE(r.code, 0) << args;
  EXPECT_LT(r.code, 128) << "crashed: " << args << "\n" << r.output;
  EXPECT_NE(r.output.find(needle), std::string::npos) << args << "\n" << r.output;
}

TEST(Cli, HelpForEverySubcommand) {
  for (std::string sub : {"run", "screens", "wfs", "psf", "calibrate", "scan-gain", "bench sim"}) {
    auto r = strehl_cli(sub + " --help");
    EXPECT_EQ(r.code, 0) << sub;
    EXPECT_NE(r.output.find("--set"), std::string::npos) << sub;
  }
}

TEST(Cli, RunWritesMetricsPsfAndResolvedConfig) {
  auto dir = fresh_dir("run");
  auto r = strehl_cli("run " + small() + " --device cpu --controller none --frames 40 --window 20 --envs 2 --out " +
                      dir.string());
  ASSERT_EQ(r.code, 0) << r.output;
  std::string csv = read_text(dir / "metrics.csv");
  EXPECT_EQ(csv.substr(0, csv.find('\n')), "env,seed,frame,r0_m,magnitude,gain_hddm,gain_tt,gain_nl,sr_le,sr_se_mean");
  EXPECT_NE(csv.find("\n1,1235,40,"), std::string::npos) << csv;
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 1 + 2 * 2);
  auto psf = read_npy((dir / "psf_le.npy").string());
  EXPECT_EQ(psf.shape, (std::vector<int64_t>{256, 256}));
  auto residual = read_npy((dir / "residual_opd.npy").string());
  EXPECT_EQ(residual.shape, (std::vector<int64_t>{2, 64, 64}));
  EXPECT_TRUE(fs::exists(dir / "psf_le.fits"));
  // The resolved config reloads to the same config.
  SystemConfig reloaded = load_config((dir / "config.yaml").string());
  EXPECT_EQ(config_to_yaml(reloaded), read_text(dir / "config.yaml"));
  EXPECT_EQ(reloaded.loop.envs, 2);
  std::string meta = read_text(dir / "meta.json");
  for (const char* key : {"\"pixel_size_m\"", "\"r0_m\"", "\"L0_m\"", "\"photons_per_frame\"", "\"wavelength_um\""})
    EXPECT_NE(meta.find(key), std::string::npos) << key;
  // The binary names its commit and build, there and on --version.
  auto version = strehl_cli("--version");
  ASSERT_EQ(version.code, 0) << version.output;
  EXPECT_EQ(version.output.rfind("strehl ", 0), 0u) << version.output;
  const std::string line = version.output.substr(0, version.output.find('\n'));
  EXPECT_NE(meta.find("\"strehl_version\": \"" + line + "\""), std::string::npos) << meta << "\n" << line;
}

TEST(Cli, ClosedLoopCalibratesOnceThenReusesTheCache) {
  auto dir = fresh_dir("closed"), cache = fresh_dir("closed_cache");
  const std::string args = "run " + small() + " --device cpu --frames 30 --window 30 --cache " + cache.string();
  auto first = strehl_cli(args + " --out " + (dir / "a").string());
  ASSERT_EQ(first.code, 0) << first.output;
  EXPECT_NE(first.output.find("calibration measured"), std::string::npos) << first.output;
  // Another r0 and magnitude: the same calibration serves, found by its hash.
  auto second = strehl_cli(args + " --set atmosphere.r0_m=0.16 --set wfs.magnitude=3 --out " + (dir / "b").string());
  ASSERT_EQ(second.code, 0) << second.output;
  EXPECT_NE(second.output.find("calibration reused from " + cache.string()), std::string::npos) << second.output;
  EXPECT_EQ(read_text(dir / "a/metrics.csv").size() > 0, true);
  // An entry used explicitly with another mirror is refused, naming the key.
  std::string entry;
  for (const auto& e : fs::directory_iterator(cache)) entry = e.path().string();
  auto refused = strehl_cli(args + " --set dm.coupling=0.2 --calibration " + entry + " --out " + (dir / "c").string());
  EXPECT_NE(refused.code, 0);
  EXPECT_NE(refused.output.find("was built for another config"), std::string::npos) << refused.output;
  EXPECT_NE(refused.output.find("coupling"), std::string::npos) << refused.output;
}

TEST(Cli, ScanGainWritesTableAndBestGainPerCase) {
  auto dir = fresh_dir("scan"), cache = fresh_dir("scan_cache");
  auto r = strehl_cli("scan-gain " + small() + " --device cpu --gains 0.6,0.2 --seeds 2 --frames 30 --eval-seeds 1 " +
                      "--vary r0=0.1,0.2 --cache " + cache.string() + " --out " + dir.string());
  ASSERT_EQ(r.code, 0) << r.output;
  std::string scan = read_text(dir / "scan.csv");
  EXPECT_EQ(scan.substr(0, scan.find('\n')), "case,r0_m,magnitude,gain_hddm,gain_tt,gain_nl,seed,sr_le,sr_se_mean");
  EXPECT_EQ(std::count(scan.begin(), scan.end(), '\n'), 1 + 2 * 2 * 2);  // cases x gains x seeds
  std::string best = read_text(dir / "best.csv");
  EXPECT_EQ(std::count(best.begin(), best.end(), '\n'), 1 + 2);
  EXPECT_NE(best.find("\n0,0.1,6,"), std::string::npos) << best;
  EXPECT_NE(best.find("\n1,0.2,6,"), std::string::npos) << best;
  EXPECT_TRUE(fs::exists(dir / "eval/metrics.csv"));
  EXPECT_TRUE(fs::exists(dir / "scan/metrics.csv"));
  expect_error("scan-gain " + small() + " --device cpu --vary wind=3 --out " + dir.string(), "unknown key 'wind'");
  expect_error("scan-gain " + small() + " --device cpu --gains 0.5:0.9 --out " + dir.string(), "first:last:count");
  expect_error("run " + small() + " --device cpu --vary gain=3 --out " + dir.string(), "must be in [0, 2]");
}

TEST(Cli, ScreensWfsPsfProducts) {
  auto dir = fresh_dir("probe");
  auto r = strehl_cli("screens " + small() + " --device cpu --frames 5 --out " + (dir / "screens").string());
  ASSERT_EQ(r.code, 0) << r.output;
  auto opd = read_npy((dir / "screens/opd.npy").string());
  EXPECT_EQ(opd.shape, (std::vector<int64_t>{5, 64, 64}));
  EXPECT_EQ(read_npy((dir / "screens/pupil.npy").string()).shape, (std::vector<int64_t>{64, 64}));
  std::string meta = read_text(dir / "screens/meta.json");
  EXPECT_NE(meta.find("\"pixel_size_m\": 0.03125"), std::string::npos) << meta;
  EXPECT_NE(meta.find("\"L0_m\": 30"), std::string::npos) << meta;

  // One frame of turbulence as the WFS and PSF input.
  std::vector<float> frame(opd.data.begin(), opd.data.begin() + 64 * 64);
  write_npy((dir / "phase.npy").string(), frame.data(), {64, 64});
  r = strehl_cli("wfs " + small() + " --device cpu --phase " + (dir / "phase.npy").string() + " --out " + (dir / "wfs").string());
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_EQ(read_npy((dir / "wfs/image.npy").string()).shape, (std::vector<int64_t>{64, 64}));
  EXPECT_EQ(read_npy((dir / "wfs/image_noisy.npy").string()).shape, (std::vector<int64_t>{64, 64}));
  auto meas = read_npy((dir / "wfs/measurement.npy").string());
  EXPECT_EQ(meas.shape.size(), 1u);
  EXPECT_NE(read_text(dir / "wfs/meta.json").find("\"photons_per_frame\""), std::string::npos);

  std::vector<float> flat(64 * 64, 0.f);
  write_npy((dir / "flat.npy").string(), flat.data(), {64, 64});
  r = strehl_cli("psf " + small() + " --device cpu --phase " + (dir / "flat.npy").string() + " --out " + (dir / "psf").string());
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("Strehl 1 "), std::string::npos) << r.output;
  EXPECT_TRUE(fs::exists(dir / "psf/psf.fits"));
  EXPECT_NE(read_text(dir / "psf/meta.json").find("\"strehl\": 1"), std::string::npos);
}

TEST(Cli, CalibrateWritesMatricesAndCounts) {
  auto dir = fresh_dir("calibrate");
  auto r = strehl_cli("calibrate " + small() + " --device cpu --set control.filtered_modes=5 --out " + dir.string());
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("valid actuators 60 of 76 candidates"), std::string::npos) << r.output;
  auto imat = read_npy((dir / "imat.npy").string());
  auto cmat = read_npy((dir / "cmat.npy").string());
  ASSERT_EQ(imat.shape.size(), 2u);
  EXPECT_EQ(imat.shape[1], 62);                                      // 60 HDDM + 2 TT
  EXPECT_EQ(cmat.shape, (std::vector<int64_t>{62, imat.shape[0]}));  // volts x signals
  EXPECT_TRUE(fs::exists(dir / "btt.fits"));
  EXPECT_TRUE(fs::exists(dir / "key.yaml"));
  EXPECT_NE(read_text(dir / "calibration.json").find("\"condition_number\""), std::string::npos);
}

TEST(Cli, BadInputGivesOneClearError) {
  auto dir = fresh_dir("bad");
  fs::create_directories(dir);
  expect_error("run /no/such/config.yaml --device cpu", "config file '/no/such/config.yaml' does not exist");
  write_text(dir / "broken.yaml", "atmosphere: {r0_m: [0.1\n");
  expect_error("run " + (dir / "broken.yaml").string() + " --device cpu", "is not valid YAML");
  write_text(dir / "unknown.yaml", "wfs:\n  magnitud: 3\n");
  expect_error("run " + (dir / "unknown.yaml").string() + " --device cpu", "unknown key 'wfs.magnitud'");
  write_text(dir / "negative.yaml", "atmosphere:\n  r0_m: -0.1\n");
  expect_error("run " + (dir / "negative.yaml").string() + " --device cpu", "atmosphere.r0_m = -0.1 must be > 0");
  write_text(dir / "type.yaml", "pupil:\n  pixels: many\n");
  expect_error("run " + (dir / "type.yaml").string() + " --device cpu", "pupil.pixels = 'many' is not an integer");
  expect_error("run " + small() + " --device cpu --set atmosphere.r0_m=-1", "atmosphere.r0_m = -1 must be > 0");
  expect_error("run " + small() + " --device cpu --set wfs.apex=middle", "choose one of: pixel, corner");
  expect_error("run " + small() + " --device cpu --set nonsense", "expected key.path=value");
  expect_error("run " + small() + " --device cpu --frames 0", "--frames: 0 is not allowed: give a number greater than 0");
  expect_error("run " + small() + " --device cpu --envs 100000000", "environments in one batch; at most 16384");
  expect_error("train-rl " + small() + " --device cpu --max-minutes -1 --out " + (dir / "o").string(),
               "--max-minutes: -1 is not allowed: give a number of 0 or more");
  std::vector<float> wrong(10 * 12, 0.f);
  write_npy((dir / "wrong.npy").string(), wrong.data(), {10, 12});
  expect_error("wfs " + small() + " --device cpu --phase " + (dir / "wrong.npy").string() + " --out " + (dir / "o").string(),
               "shape (10, 12) does not match the pupil; expected (64, 64)");
  expect_error("psf " + small() + " --device cpu --phase " + (dir / "missing.npy").string() + " --out " + (dir / "o").string(),
               "missing.npy");
  if (!cuda_device_present()) expect_error("run " + small() + " --device cuda", "--device cuda");
}

}  // namespace
}  // namespace strehl
