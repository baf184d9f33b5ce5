// Calibration on the small system: the push-pull interaction matrix, the actuator threshold, the
// Btt basis (B^T Delta B = I, HDDM modes free of piston and tip/tilt, TT modes on the stage only,
// P Btt = I), the modal command matrix (cmat D Btt_f = I on the kept modes), the virtual-DM map,
// the TT <-> HDDM projectors and the cache (exact reuse; an entry of another config is refused).
#include <filesystem>
#include <fstream>

#include "engine/calibration/calibration.h"
#include "engine/calibration/calibration_cache.h"
#include "tests/test_inputs.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

struct Calibrated {
  std::unique_ptr<Context> ctx = testing::cpu_context();
  SystemConfig config = testing::small_config();
  Pupil pupil{*ctx, config.telescope, config.pupil.pixels};
  DeformableMirror hddm{*ctx, config.dm, pupil};
  TipTiltStage tip_tilt{*ctx, config.dm.tt_arcsec_per_volt, pupil};
  int candidates = 0;
  InteractionMatrix imat;
  ModalBasis basis;
  Calibrated() {
    candidates = hddm.actuator_count();
    InteractionMatrix raw = measure_interaction_matrix(*ctx, config, pupil, hddm, tip_tilt, 16);
    std::vector<int> keep = actuators_above_threshold(raw, candidates, 0.3);
    imat = keep_actuators(raw, candidates, keep);
    hddm.select(keep);
    basis = compute_btt_basis(pupil, hddm, tip_tilt);
  }
};

const Calibrated& calibrated() {
  static Calibrated c;
  return c;
}

TEST(Calibration, InteractionMatrixColumnsSumToZeroAndThresholdDropsEdgeActuators) {
  const auto& c = calibrated();
  const int n = c.hddm.actuator_count();
  EXPECT_EQ(c.imat.matrix.cols(), n + 2);
  EXPECT_LT(n, c.candidates);
  EXPECT_GT(n, c.candidates / 2);
  // Masked pixels are normalised by their own sum: every column sums to zero.
  for (int j = 0; j < n + 2; ++j)
    EXPECT_LT(std::fabs(c.imat.matrix.col(j).sum()), 1e-4 * c.imat.matrix.col(j).norm() * std::sqrt(double(c.imat.matrix.rows())))
        << "column " << j;
  EXPECT_GT(c.imat.matrix.col(n).norm(), 0);  // the TT stage is seen
}

TEST(Calibration, BttIsDeltaOrthonormalWithTtLast) {
  const auto& c = calibrated();
  const int n = c.hddm.actuator_count();
  const Eigen::MatrixXd& b = c.basis.btt;
  ASSERT_EQ(b.rows(), n + 2);
  ASSERT_EQ(b.cols(), n - 1);
  const Eigen::MatrixXd gram = b.transpose() * c.basis.delta * b;
  EXPECT_LT((gram - Eigen::MatrixXd::Identity(n - 1, n - 1)).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_LT((c.basis.projector * b - Eigen::MatrixXd::Identity(n - 1, n - 1)).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_EQ(b.topRightCorner(n, 2).cwiseAbs().maxCoeff(), 0.0) << "TT modes must not move the HDDM";
  EXPECT_EQ(b.bottomLeftCorner(2, n - 3).cwiseAbs().maxCoeff(), 0.0) << "HDDM modes must not move the TT stage";
}

TEST(Calibration, HddmModesHaveNoPistonTipOrTilt) {
  const auto& c = calibrated();
  const int n = c.hddm.actuator_count(), P = c.pupil.pixels();
  for (int k = 0; k < n - 3; ++k) {
    double mean = 0, tip = 0, tilt = 0, norm = 0, count = 0;
    for (int y = 0; y < P; ++y)
      for (int x = 0; x < P; ++x) {
        if (c.pupil.host_mask()[y * P + x] == 0) continue;
        double opd = 0;
        for (int a = 0; a < n; ++a) opd += c.basis.btt(a, k) * c.hddm.influence(a, x, y);
        double dx = x - c.pupil.centre(), dy = y - c.pupil.centre();
        mean += opd;
        tip += opd * dx;
        tilt += opd * dy;
        norm += dx * dx;
        ++count;
      }
    // Each mode has unit RMS OPD; piston and tilt components must be orders of magnitude below.
    EXPECT_LT(std::fabs(mean / count), 1e-6) << "mode " << k;
    EXPECT_LT(std::fabs(tip / std::sqrt(norm * count)), 1e-6) << "mode " << k;
    EXPECT_LT(std::fabs(tilt / std::sqrt(norm * count)), 1e-6) << "mode " << k;
  }
}

TEST(Calibration, CommandMatrixInvertsTheKeptModes) {
  const auto& c = calibrated();
  const int filtered = 5;
  CommandMatrix cm = compute_command_matrix(c.imat, c.basis, filtered);
  EXPECT_EQ(cm.kept_modes, int(c.basis.btt.cols()) - filtered);
  const Eigen::MatrixXd identity = c.basis.projector * cm.cmat * c.imat.matrix * cm.btt_filtered;
  // P cmat D Btt_f: the modal coefficients of the kept modes come back exactly.
  Eigen::MatrixXd kept = c.basis.projector * cm.btt_filtered;  // selects the kept modes' rows
  Eigen::MatrixXd expected = kept;
  EXPECT_LT((identity - expected).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_GT(cm.condition_number, 1.0);
  EXPECT_THROW(compute_command_matrix(c.imat, c.basis, int(c.basis.btt.cols())), Error);
}

TEST(Calibration, VirtualDmHasOneCellPerActuatorOnTheActuatorGrid) {
  const auto& c = calibrated();
  VirtualDm vdm = build_virtual_dm(c.hddm);
  EXPECT_LE(vdm.size, c.config.dm.actuators);
  EXPECT_GE(vdm.size, c.config.dm.actuators - 2);
  int marked = 0;
  for (uint8_t m : vdm.mask) marked += m;
  EXPECT_EQ(marked, c.hddm.actuator_count());
  // Neighbours on the mirror are neighbours on the grid: cell distance = position distance / pitch.
  const auto& a = c.hddm.actuators();
  for (size_t k = 1; k < a.size(); ++k) {
    const double dx = (a[k].x_px - a[0].x_px) / c.hddm.pitch_px(), dy = (a[k].y_px - a[0].y_px) / c.hddm.pitch_px();
    EXPECT_EQ(vdm.cell[k] % vdm.size - vdm.cell[0] % vdm.size, std::lround(dx));
    EXPECT_EQ(vdm.cell[k] / vdm.size - vdm.cell[0] / vdm.size, std::lround(dy));
  }
}

TEST(Calibration, TipTiltProjectorsReproduceTheTiltPhase) {
  const auto& c = calibrated();
  const PupilInfluence f = sample_influence(c.pupil, c.hddm, c.tip_tilt);
  const TipTiltProjectors p = compute_tt_projectors(f);
  ASSERT_EQ(p.tt2pzt.rows(), c.hddm.actuator_count());
  ASSERT_EQ(p.pzt2tt.cols(), c.hddm.actuator_count());
  // The HDDM made to carry 1 V of each TT axis: its pupil phase equals the stage's, piston aside,
  // to the fitting error of a tilt on this coarse mirror; and pzt2tt takes it back to 1 V.
  for (int axis = 0; axis < 2; ++axis) {
    Eigen::VectorXd hddm_phase = f.hddm * p.tt2pzt.col(axis), tt_phase = f.tip_tilt.col(axis);
    hddm_phase.array() -= hddm_phase.mean();
    tt_phase.array() -= tt_phase.mean();
    EXPECT_LT((hddm_phase - tt_phase).norm(), 0.05 * tt_phase.norm()) << "axis " << axis;
    Eigen::Vector2d back = p.pzt2tt * p.tt2pzt.col(axis);
    EXPECT_NEAR(back(axis), 1.0, 0.01);
    EXPECT_NEAR(back(1 - axis), 0.0, 0.01);
  }
}

TEST(Calibration, CacheReusesExactlyAndRefusesAnotherConfig) {
  auto ctx = testing::cpu_context();
  SystemConfig config = testing::small_config();
  const std::string root = ::testing::TempDir() + "/strehl_cache_test";
  std::filesystem::remove_all(root);
  Pupil pupil(*ctx, config.telescope, config.pupil.pixels);
  DeformableMirror first(*ctx, config.dm, pupil), second(*ctx, config.dm, pupil);
  TipTiltStage tip_tilt(*ctx, config.dm.tt_arcsec_per_volt, pupil);
  CachedCalibration fresh = calibrate_cached(*ctx, config, pupil, first, tip_tilt, 16, root);
  EXPECT_FALSE(fresh.reused);
  // Turbulence, flux, noise and gains do not change the calibration: the same entry serves.
  SystemConfig other_conditions = config;
  other_conditions.atmosphere.r0_m = 0.08;
  other_conditions.wfs.magnitude = 2;
  other_conditions.control.gain_hddm = 0.1;
  EXPECT_EQ(calibration_hash(other_conditions), calibration_hash(config));
  CachedCalibration again = calibrate_cached(*ctx, other_conditions, pupil, second, tip_tilt, 16, root);
  EXPECT_TRUE(again.reused);
  EXPECT_EQ(again.dir, fresh.dir);
  EXPECT_EQ(second.actuator_count(), first.actuator_count());
  EXPECT_EQ(again.calibration.valid_actuators, fresh.calibration.valid_actuators);
  // What the loop uploads (float cmat, double basis) is exactly the fresh calibration's.
  EXPECT_EQ(again.calibration.command.cmat.cast<float>(), fresh.calibration.command.cmat.cast<float>());
  EXPECT_EQ(again.calibration.basis.btt, fresh.calibration.basis.btt);
  EXPECT_EQ(again.calibration.basis.projector, fresh.calibration.basis.projector);
  EXPECT_EQ(again.calibration.command.btt_filtered, fresh.calibration.command.btt_filtered);
  EXPECT_EQ(again.calibration.vdm.mask, fresh.calibration.vdm.mask);
  EXPECT_NEAR(again.calibration.command.condition_number, fresh.calibration.command.condition_number,
              1e-4 * fresh.calibration.command.condition_number);
  // Another mirror is another key; its entry is refused by name, never reused.
  SystemConfig other_mirror = config;
  other_mirror.dm.coupling = 0.2;
  EXPECT_NE(calibration_hash(other_mirror), calibration_hash(config));
  DeformableMirror third(*ctx, other_mirror.dm, pupil);
  try {
    load_calibration(fresh.dir, other_mirror, third);
    ADD_FAILURE() << "an entry of another config was loaded";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("another config"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("coupling"), std::string::npos) << e.what();
  }
  // An entry with a file missing names it.
  std::filesystem::remove(fresh.dir + "/cmat.npy");
  DeformableMirror fourth(*ctx, config.dm, pupil);
  try {
    load_calibration(fresh.dir, config, fourth);
    ADD_FAILURE() << "an incomplete entry was loaded";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("cmat.npy"), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(root);
}

}  // namespace
}  // namespace strehl
