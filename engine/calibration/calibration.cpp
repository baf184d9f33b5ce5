#include "engine/calibration/calibration.h"

#include <Eigen/Sparse>
#include <chrono>
#include <cmath>

#include "engine/core/buffer.h"
#include "engine/core/error.h"
#include "engine/calibration/influence.h"
#include "engine/optics/pyramid_wfs.h"

namespace strehl {

InteractionMatrix measure_interaction_matrix(const Context& ctx, const SystemConfig& config, const Pupil& pupil,
                                             const DeformableMirror& hddm, const TipTiltStage& tip_tilt, int batch) {
  STREHL_REQUIRE(batch >= 2 && batch % 2 == 0, "calibration batch = ", batch, " must be even and >= 2");
  const int n = hddm.actuator_count(), columns = n + 2, P = pupil.pixels();
  PyramidWfs wfs(ctx, config.wfs, config.telescope, pupil, batch, config.loop.frame_s, config.loop.seed);
  // Noise-free and normalised: the flux cancels, so fix it (the cache key leaves the magnitude out).
  wfs.set_photons(std::vector<double>(batch, PyramidWfs::kFluxFreePhotons));
  const int m = wfs.measurement_count();
  InteractionMatrix imat;
  imat.matrix.resize(m, columns);
  Buffer<float> opd(ctx, {batch, P, P});
  Buffer<float> hddm_v(ctx, {batch, n}), tt_v(ctx, {batch, 2});
  std::vector<float> hddm_host(size_t(batch) * n), tt_host(size_t(batch) * 2), signals(size_t(batch) * m);
  const int per_launch = batch / 2;
  for (int first = 0; first < columns; first += per_launch) {
    const int count = std::min(per_launch, columns - first);
    std::fill(hddm_host.begin(), hddm_host.end(), 0.f);
    std::fill(tt_host.begin(), tt_host.end(), 0.f);
    for (int k = 0; k < count; ++k) {
      const int j = first + k;
      for (int sign = 0; sign < 2; ++sign) {
        const int env = 2 * k + sign;
        const float s = sign == 0 ? 1.f : -1.f;
        if (j < n)
          hddm_host[size_t(env) * n + j] = s * float(imat.hddm_push_v);
        else
          tt_host[size_t(env) * 2 + (j - n)] = s * float(imat.tt_push_v);
      }
    }
    hddm_v.upload(hddm_host);
    tt_v.upload(tt_host);
    opd.fill_zero();
    hddm.add_opd(hddm_v.data(), batch, opd.data());
    tip_tilt.add_opd(tt_v.data(), batch, opd.data());
    wfs.sense(opd.data(), uint64_t(0), false);
    ctx.copy_to_host(signals.data(), wfs.measurement(), signals.size() * sizeof(float));
    for (int k = 0; k < count; ++k) {
      const int j = first + k;
      const double push = j < n ? imat.hddm_push_v : imat.tt_push_v;
      for (int i = 0; i < m; ++i)
        imat.matrix(i, j) = (double(signals[size_t(2 * k) * m + i]) - double(signals[size_t(2 * k + 1) * m + i])) / (2 * push);
    }
  }
  return imat;
}

std::vector<int> actuators_above_threshold(const InteractionMatrix& imat, int hddm_actuators, double threshold) {
  Eigen::VectorXd norms = imat.matrix.leftCols(hddm_actuators).colwise().norm();
  const double limit = threshold * norms.maxCoeff();
  std::vector<int> keep;
  for (int a = 0; a < hddm_actuators; ++a)
    if (norms(a) >= limit) keep.push_back(a);
  return keep;
}

InteractionMatrix keep_actuators(const InteractionMatrix& imat, int hddm_actuators, const std::vector<int>& keep) {
  InteractionMatrix out = imat;
  out.matrix.resize(imat.matrix.rows(), Eigen::Index(keep.size()) + 2);
  for (size_t k = 0; k < keep.size(); ++k) out.matrix.col(Eigen::Index(k)) = imat.matrix.col(keep[k]);
  out.matrix.rightCols(2) = imat.matrix.middleCols(hddm_actuators, 2);
  return out;
}

ModalBasis compute_btt_basis(const Pupil& pupil, const DeformableMirror& hddm, const TipTiltStage& tip_tilt) {
  return compute_btt_basis(sample_influence(pupil, hddm, tip_tilt));
}

ModalBasis compute_btt_basis(const PupilInfluence& f) {
  const int n = int(f.hddm.cols());
  const int N = int(f.pixels.size());
  const Eigen::SparseMatrix<double>& influence = f.hddm;
  const Eigen::MatrixXd& tt = f.tip_tilt;
  const Eigen::MatrixXd& tp = f.tip_tilt_piston;
  const Eigen::MatrixXd delta = Eigen::MatrixXd(influence.transpose() * influence) / N;
  // tau: least-squares HDDM commands reproducing tip, tilt and piston; G removes their span, Delta-orthogonally.
  const Eigen::MatrixXd tau = delta.ldlt().solve(Eigen::MatrixXd(influence.transpose() * tp) / N);
  const Eigen::MatrixXd G = Eigen::MatrixXd::Identity(n, n) - tau * (tau.transpose() * delta * tau).ldlt().solve(tau.transpose() * delta);
  const Eigen::MatrixXd M = G.transpose() * delta * G;
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(M);
  // Eigenvalues ascending: the 3 (near) null ones first; keep the rest, largest (lowest order) first.
  const int kept = n - 3;
  Eigen::MatrixXd B(n, kept);
  for (int k = 0; k < kept; ++k) {
    const int index = n - 1 - k;
    B.col(k) = G * eigen.eigenvectors().col(index) / std::sqrt(eigen.eigenvalues()(index));
  }
  for (int k = 0; k < kept; ++k) {  // sign convention: first non-negligible element positive (COMPASS)
    int i = 0;
    while (i < n && std::fabs(B(i, k)) < 1e-12) ++i;
    if (i < n && B(i, k) < 0) B.col(k) *= -1;
  }
  const Eigen::MatrixXd tt_delta = tt.transpose() * tt / N;
  ModalBasis basis;
  basis.btt = Eigen::MatrixXd::Zero(n + 2, n - 1);
  basis.btt.topLeftCorner(n, kept) = B;
  basis.btt(n, kept) = 1 / std::sqrt(tt_delta(0, 0));
  basis.btt(n + 1, kept + 1) = 1 / std::sqrt(tt_delta(1, 1));
  basis.delta = Eigen::MatrixXd::Zero(n + 2, n + 2);
  basis.delta.topLeftCorner(n, n) = delta;
  basis.delta(n, n) = tt_delta(0, 0);
  basis.delta(n + 1, n + 1) = tt_delta(1, 1);
  basis.projector = basis.btt.transpose() * basis.delta;
  return basis;
}

CommandMatrix compute_command_matrix(const InteractionMatrix& imat, const ModalBasis& basis, int filtered) {
  const int modes = int(basis.btt.cols()), hddm_modes = modes - 2;
  STREHL_REQUIRE(filtered >= 0 && filtered < hddm_modes, "control.filtered_modes = ", filtered, " must be in [0, ",
                 hddm_modes - 1, "]");
  STREHL_REQUIRE(imat.matrix.cols() == basis.btt.rows(), "interaction matrix has ", imat.matrix.cols(),
                 " columns but the basis ", basis.btt.rows(), " rows (actuator sets differ)");
  CommandMatrix c;
  c.kept_modes = modes - filtered;
  c.btt_filtered.resize(basis.btt.rows(), c.kept_modes);
  c.btt_filtered << basis.btt.leftCols(hddm_modes - filtered), basis.btt.rightCols(2);
  const Eigen::MatrixXd dm = imat.matrix * c.btt_filtered;
  const Eigen::MatrixXd normal = dm.transpose() * dm;
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(normal, Eigen::EigenvaluesOnly);
  const auto& l = eigen.eigenvalues();  // ascending; cond(Dm) = sqrt(l_max / l_min)
  c.condition_number = l(0) > 0 ? std::sqrt(l(l.size() - 1) / l(0)) : INFINITY;
  STREHL_REQUIRE(std::isfinite(c.condition_number) && c.condition_number < 1e8,
                 "the modal interaction matrix D Btt_f is singular or ill-conditioned (condition number ",
                 c.condition_number, "): check the WFS flux and valid pixels, the push amplitudes, or filter more modes");
  c.cmat = c.btt_filtered * normal.ldlt().solve(dm.transpose());
  return c;
}

Eigen::MatrixXd modal_filter_matrix(const CommandMatrix& cmat, const ModalBasis& basis) {
  const int kept_hddm = cmat.kept_modes - 2;
  Eigen::MatrixXd projector_kept(cmat.kept_modes, basis.projector.cols());
  projector_kept << basis.projector.topRows(kept_hddm), basis.projector.bottomRows(2);
  return cmat.btt_filtered * projector_kept;
}

Calibration calibrate_system(const Context& ctx, const SystemConfig& config, const Pupil& pupil, DeformableMirror& hddm,
                             const TipTiltStage& tip_tilt, int batch) {
  Calibration c;
  auto start = std::chrono::steady_clock::now();
  c.candidate_actuators = hddm.actuator_count();
  InteractionMatrix raw = measure_interaction_matrix(ctx, config, pupil, hddm, tip_tilt, batch);
  c.imat_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  c.valid_actuators = actuators_above_threshold(raw, c.candidate_actuators, config.control.actuator_threshold);
  c.imat = keep_actuators(raw, c.candidate_actuators, c.valid_actuators);
  hddm.select(c.valid_actuators);
  const PupilInfluence influence = sample_influence(pupil, hddm, tip_tilt);
  c.basis = compute_btt_basis(influence);
  c.tt_projectors = compute_tt_projectors(influence);
  c.vdm = build_virtual_dm(hddm);
  c.command = compute_command_matrix(c.imat, c.basis, config.control.filtered_modes);
  return c;
}

}  // namespace strehl
