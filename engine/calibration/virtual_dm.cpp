#include "engine/calibration/virtual_dm.h"

#include <algorithm>
#include <cmath>

#include "engine/core/error.h"

namespace strehl {

VirtualDm build_virtual_dm(const DeformableMirror& hddm) {
  const auto& actuators = hddm.actuators();
  STREHL_REQUIRE(!actuators.empty(), "virtual DM: the mirror has no actuators");
  double xmin = actuators[0].x_px, ymin = actuators[0].y_px;
  for (const Actuator& a : actuators) {
    xmin = std::min(xmin, a.x_px);
    ymin = std::min(ymin, a.y_px);
  }
  std::vector<int> gx, gy;
  int extent = 0;
  for (const Actuator& a : actuators) {
    gx.push_back(int(std::lround((a.x_px - xmin) / hddm.pitch_px())));
    gy.push_back(int(std::lround((a.y_px - ymin) / hddm.pitch_px())));
    extent = std::max({extent, gx.back() + 1, gy.back() + 1});
  }
  VirtualDm vdm;
  vdm.size = extent;
  vdm.mask.assign(size_t(extent) * extent, 0);
  for (size_t a = 0; a < actuators.size(); ++a) {
    const int cell = gy[a] * extent + gx[a];
    STREHL_REQUIRE(!vdm.mask[cell], "virtual DM: two actuators fall on cell (", gx[a], ", ", gy[a], ")");
    vdm.mask[cell] = 1;
    vdm.cell.push_back(cell);
  }
  return vdm;
}

namespace {
// Moore-Penrose inverse of a symmetric positive semi-definite matrix (eigenvalues below
// 1e-10 of the largest are treated as zero: the HDDM combination that makes a piston).
Eigen::MatrixXd symmetric_pinv(const Eigen::MatrixXd& g) {
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(g);
  const auto& l = eigen.eigenvalues();
  const double cut = 1e-10 * l.cwiseAbs().maxCoeff();
  Eigen::VectorXd inverse = l.unaryExpr([cut](double v) { return v > cut ? 1.0 / v : 0.0; });
  return eigen.eigenvectors() * inverse.asDiagonal() * eigen.eigenvectors().transpose();
}
}  // namespace

TipTiltProjectors compute_tt_projectors(const PupilInfluence& f) {
  const double N = double(f.pixels.size());
  // Piston-free Gram matrices without densifying the N x n HDDM matrix: A_c^T B_c = A^T B - N m_A m_B^T.
  const Eigen::VectorXd ones = Eigen::VectorXd::Ones(Eigen::Index(N));
  const Eigen::VectorXd mean_pzt = f.hddm.transpose() * ones / N;
  const Eigen::VectorXd mean_tt = f.tip_tilt.transpose() * ones / N;
  const Eigen::MatrixXd gram_pp = Eigen::MatrixXd(f.hddm.transpose() * f.hddm) - N * mean_pzt * mean_pzt.transpose();
  const Eigen::MatrixXd gram_pt = Eigen::MatrixXd(f.hddm.transpose() * f.tip_tilt) - N * mean_pzt * mean_tt.transpose();
  const Eigen::MatrixXd gram_tt = f.tip_tilt.transpose() * f.tip_tilt - N * mean_tt * mean_tt.transpose();
  TipTiltProjectors p;
  p.pzt2tt = gram_tt.ldlt().solve(gram_pt.transpose());
  p.tt2pzt = symmetric_pinv(gram_pp) * gram_pt;
  return p;
}

}  // namespace strehl
