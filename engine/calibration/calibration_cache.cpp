#include "engine/calibration/calibration_cache.h"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "engine/config/config_io.h"
#include "engine/core/error.h"
#include "engine/core/fits.h"
#include "engine/core/json_writer.h"
#include "engine/core/npy.h"

namespace strehl {

namespace {

constexpr int kFormatVersion = 1;  // bump when the files or their meaning change

template <class T>
std::vector<T> row_major(const Eigen::MatrixXd& m) {
  std::vector<T> out(size_t(m.rows()) * m.cols());
  for (Eigen::Index r = 0; r < m.rows(); ++r)
    for (Eigen::Index c = 0; c < m.cols(); ++c) out[size_t(r) * m.cols() + c] = T(m(r, c));
  return out;
}

// float32 matrices (what the loop uploads anyway), as .npy and FITS.
void save_float_matrix(const std::string& dir, const std::string& name, const Eigen::MatrixXd& m) {
  auto data = row_major<float>(m);
  write_npy(dir + "/" + name + ".npy", data.data(), {m.rows(), m.cols()});
  write_fits(dir + "/" + name + ".fits", data.data(), {m.rows(), m.cols()});
}

void save_double_matrix(const std::string& dir, const std::string& name, const Eigen::MatrixXd& m) {
  auto data = row_major<double>(m);
  write_npy(dir + "/" + name + ".npy", data.data(), {m.rows(), m.cols()});
}

NpyArray read_entry(const std::string& dir, const std::string& name) {
  const std::string path = dir + "/" + name + ".npy";
  if (!std::filesystem::exists(path))
    fail("calibration cache ", dir, " is incomplete: ", name, ".npy is missing (delete the folder to rebuild it)");
  return read_npy(path);
}

Eigen::MatrixXd load_matrix(const std::string& dir, const std::string& name) {
  NpyArray a = read_entry(dir, name);
  STREHL_REQUIRE(a.shape.size() == 2, "calibration cache ", dir, "/", name, ".npy: expected a matrix, got ",
                 a.shape.size(), " dimensions");
  Eigen::MatrixXd m(a.shape[0], a.shape[1]);
  for (int64_t r = 0; r < a.shape[0]; ++r)
    for (int64_t c = 0; c < a.shape[1]; ++c) {
      const size_t i = size_t(r * a.shape[1] + c);
      m(r, c) = a.data_f64.empty() ? double(a.data[i]) : a.data_f64[i];
    }
  return m;
}

std::vector<int> load_ints(const std::string& dir, const std::string& name) {
  NpyArray a = read_entry(dir, name);
  return std::vector<int>(a.data.begin(), a.data.end());
}

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// The first line where two key texts differ, for the error message.
std::string first_difference(const std::string& a, const std::string& b) {
  std::istringstream sa(a), sb(b);
  std::string la, lb;
  while (true) {
    const bool ga = bool(std::getline(sa, la)), gb = bool(std::getline(sb, lb));
    if (!ga && !gb) return "";
    if (!ga) la = "(nothing)";
    if (!gb) lb = "(nothing)";
    if (la != lb) return "cache has '" + la + "', the config has '" + lb + "'";
  }
}

}  // namespace

std::string calibration_key(const SystemConfig& config) {
  SystemConfig key;  // defaults everywhere but the fields that shape the calibration
  key.name = "calibration-v" + std::to_string(kFormatVersion);
  key.telescope = config.telescope;
  key.pupil = config.pupil;
  key.dm = config.dm;
  key.wfs = config.wfs;
  const WfsConfig defaults;
  // No noise in calibration, and the masked-pixel signal is normalised by the flux.
  key.wfs.magnitude = defaults.magnitude;
  key.wfs.zero_point = defaults.zero_point;
  key.wfs.throughput = defaults.throughput;
  key.wfs.photon_noise = defaults.photon_noise;
  key.wfs.read_noise_e = defaults.read_noise_e;
  key.control.actuator_threshold = config.control.actuator_threshold;
  key.control.filtered_modes = config.control.filtered_modes;
  return config_to_yaml(key);
}

std::string calibration_hash(const SystemConfig& config) {
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : calibration_key(config)) {
    h ^= c;
    h *= 1099511628211ull;
  }
  char text[17];
  std::snprintf(text, sizeof(text), "%016llx", static_cast<unsigned long long>(h));
  return text;
}

void save_calibration(const std::string& dir, const Calibration& c, const SystemConfig& config) {
  std::filesystem::create_directories(dir);
  save_float_matrix(dir, "imat", c.imat.matrix);
  save_float_matrix(dir, "cmat", c.command.cmat);
  save_float_matrix(dir, "btt", c.basis.btt);
  save_double_matrix(dir, "btt_f64", c.basis.btt);
  save_double_matrix(dir, "projector_f64", c.basis.projector);
  save_double_matrix(dir, "delta_f64", c.basis.delta);
  save_double_matrix(dir, "tt2pzt", c.tt_projectors.tt2pzt);
  save_double_matrix(dir, "pzt2tt", c.tt_projectors.pzt2tt);
  std::vector<int32_t> valid(c.valid_actuators.begin(), c.valid_actuators.end());
  write_npy(dir + "/valid_actuators.npy", valid.data(), {int64_t(valid.size())});
  std::vector<int32_t> cells(c.vdm.cell.begin(), c.vdm.cell.end());
  write_npy(dir + "/vdm_cell.npy", cells.data(), {int64_t(cells.size())});
  write_npy(dir + "/vdm_mask.npy", c.vdm.mask.data(), {c.vdm.size, c.vdm.size});
  JsonObject meta;
  meta.set("hash", calibration_hash(config))
      .set("candidate_actuators", c.candidate_actuators)
      .set("valid_actuators", int(c.valid_actuators.size()))
      .set("measurements", int(c.imat.matrix.rows()))
      .set("modes", int(c.basis.btt.cols()))
      .set("kept_modes", c.command.kept_modes)
      .set("condition_number", c.command.condition_number)
      .set("imat_seconds", c.imat_seconds)
      .set("hddm_push_v", c.imat.hddm_push_v)
      .set("tt_push_v", c.imat.tt_push_v)
      .set("vdm_size", c.vdm.size)
      .set("imat_unit", "masked-pixel signal per volt")
      .set("cmat_unit", "volts per unit signal");
  meta.save(dir + "/calibration.json");
  // key.yaml last: an entry without it is incomplete and is rebuilt, never half-read.
  std::ofstream(dir + "/key.yaml") << calibration_key(config);
}

Calibration load_calibration(const std::string& dir, const SystemConfig& config, DeformableMirror& hddm) {
  const std::string key_path = dir + "/key.yaml";
  if (!std::filesystem::exists(key_path))
    fail("calibration cache ", dir, " has no key.yaml: not a complete calibration entry");
  const std::string stored = read_text(key_path), wanted = calibration_key(config);
  if (stored != wanted)
    fail("calibration cache ", dir, " was built for another config (", first_difference(stored, wanted),
         "); it is not reused: calibrate again or point at the right entry");
  Calibration c;
  c.candidate_actuators = hddm.actuator_count();
  c.valid_actuators = load_ints(dir, "valid_actuators");
  for (int a : c.valid_actuators)
    STREHL_REQUIRE(a >= 0 && a < c.candidate_actuators, "calibration cache ", dir, ": valid actuator ", a,
                   " is not one of the ", c.candidate_actuators, " candidates");
  hddm.select(c.valid_actuators);
  const int n = hddm.actuator_count();
  c.imat.matrix = load_matrix(dir, "imat");
  c.basis.btt = load_matrix(dir, "btt_f64");
  c.basis.projector = load_matrix(dir, "projector_f64");
  c.basis.delta = load_matrix(dir, "delta_f64");
  c.tt_projectors.tt2pzt = load_matrix(dir, "tt2pzt");
  c.tt_projectors.pzt2tt = load_matrix(dir, "pzt2tt");
  c.command.cmat = load_matrix(dir, "cmat");
  STREHL_REQUIRE(c.imat.matrix.cols() == n + 2 && c.basis.btt.rows() == n + 2 && c.command.cmat.rows() == n + 2,
                 "calibration cache ", dir, ": matrix sizes do not match its ", n, " valid actuators");
  const int modes = int(c.basis.btt.cols()), filtered = config.control.filtered_modes;
  c.command.kept_modes = modes - filtered;
  c.command.btt_filtered.resize(n + 2, c.command.kept_modes);
  c.command.btt_filtered << c.basis.btt.leftCols(modes - 2 - filtered), c.basis.btt.rightCols(2);
  // The scalars from calibration.json would need a JSON reader; the condition number is cheap to redo.
  const Eigen::MatrixXd dm = c.imat.matrix * c.command.btt_filtered;
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(dm.transpose() * dm, Eigen::EigenvaluesOnly);
  const auto& l = eigen.eigenvalues();
  c.command.condition_number = l(0) > 0 ? std::sqrt(l(l.size() - 1) / l(0)) : INFINITY;
  c.vdm.cell = load_ints(dir, "vdm_cell");
  NpyArray mask = read_entry(dir, "vdm_mask");
  STREHL_REQUIRE(mask.shape.size() == 2 && mask.shape[0] == mask.shape[1], "calibration cache ", dir,
                 ": vdm_mask.npy must be square");
  c.vdm.size = int(mask.shape[0]);
  c.vdm.mask.assign(mask.data.begin(), mask.data.end());
  return c;
}

CachedCalibration calibrate_cached(const Context& ctx, const SystemConfig& config, const Pupil& pupil,
                                   DeformableMirror& hddm, const TipTiltStage& tip_tilt, int batch,
                                   const std::string& root) {
  CachedCalibration out;
  if (!root.empty()) {
    out.dir = root + "/" + calibration_hash(config);
    if (std::filesystem::exists(out.dir + "/key.yaml")) {
      out.calibration = load_calibration(out.dir, config, hddm);
      out.reused = true;
      return out;
    }
  }
  out.calibration = calibrate_system(ctx, config, pupil, hddm, tip_tilt, batch);
  if (!root.empty()) save_calibration(out.dir, out.calibration, config);
  return out;
}

}  // namespace strehl
