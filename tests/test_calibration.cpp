// Calibration on the small system: the push-pull interaction matrix, the actuator threshold, the
// Btt basis (B^T Delta B = I, HDDM modes free of piston and tip/tilt, TT modes on the stage only,
// P Btt = I) and the modal command matrix (cmat D Btt_f = I on the kept modes).
#include "engine/calibration/calibration.h"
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

}  // namespace
}  // namespace strehl
