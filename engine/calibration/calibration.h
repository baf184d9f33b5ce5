// Calibration of the linear loop (SPEC.md section 2): the push-pull interaction matrix of the HDDM
// and the TT stage on the masked-pixel signal (no turbulence, no noise, many pushes per WFS launch),
// the 0.3-of-max threshold on HDDM columns, the Btt modal basis (Ferreira et al. 2018, as COMPASS
// compute_btt) and the modal command matrix with the highest HDDM modes filtered out.
// Host-side linear algebra in double (Eigen); the WFS work runs on the context's device.
#pragma once
#include <Eigen/Dense>
#include <vector>

#include "engine/calibration/influence.h"
#include "engine/calibration/virtual_dm.h"
#include "engine/config/system_config.h"
#include "engine/optics/deformable_mirror.h"
#include "engine/optics/pupil.h"
#include "engine/optics/tip_tilt_stage.h"

namespace strehl {

struct InteractionMatrix {
  Eigen::MatrixXd matrix;  // measurements x (HDDM actuators + 2): signal per volt
  double hddm_push_v = 1.0, tt_push_v = 10.0;
};

// D[:, j] = (s(+p) - s(-p)) / 2p for every HDDM actuator then the two TT axes. `batch` pushes
// (push and pull of batch/2 actuators) share one WFS exposure.
InteractionMatrix measure_interaction_matrix(const Context& ctx, const SystemConfig& config, const Pupil& pupil,
                                             const DeformableMirror& hddm, const TipTiltStage& tip_tilt, int batch);

// Indices of the HDDM actuators whose column norm reaches threshold x the largest (COMPASS thresh 0.3).
std::vector<int> actuators_above_threshold(const InteractionMatrix& imat, int hddm_actuators, double threshold);
// The matrix restricted to these HDDM actuators (in this order), TT columns kept last.
InteractionMatrix keep_actuators(const InteractionMatrix& imat, int hddm_actuators, const std::vector<int>& keep);

struct ModalBasis {
  Eigen::MatrixXd btt;        // (n + 2) x (n - 1): n - 3 HDDM modes (no piston, tip, tilt), then TT
  Eigen::MatrixXd projector;  // (n - 1) x (n + 2): volts -> modes, projector * btt = I
  Eigen::MatrixXd delta;      // (n + 2) x (n + 2) block-diagonal geometric covariance (IF^T IF / N)
};

// The Btt basis from the pupil-sampled influence functions of the HDDM and the TT stage.
ModalBasis compute_btt_basis(const Pupil& pupil, const DeformableMirror& hddm, const TipTiltStage& tip_tilt);
ModalBasis compute_btt_basis(const PupilInfluence& influence);

struct CommandMatrix {
  Eigen::MatrixXd cmat;         // (n + 2) x measurements: volts per unit signal
  Eigen::MatrixXd btt_filtered; // (n + 2) x kept modes
  int kept_modes = 0;
  double condition_number = 0;  // of D Btt_f
};

// cmat = Btt_f (Dm^T Dm)^-1 Dm^T with Dm = D Btt_f, dropping the `filtered` highest HDDM modes.
CommandMatrix compute_command_matrix(const InteractionMatrix& imat, const ModalBasis& basis, int filtered);

// The modal filter F = Btt_f P_f ((n + 2) x (n + 2)): project volts on the basis, keep the kept
// modes, back to volts. It removes HDDM piston, tip/tilt and the filtered modes.
Eigen::MatrixXd modal_filter_matrix(const CommandMatrix& cmat, const ModalBasis& basis);

struct Calibration {
  int candidate_actuators = 0;
  std::vector<int> valid_actuators;  // indices into the candidates, kept by the threshold
  InteractionMatrix imat;            // valid HDDM actuators + 2 TT columns
  ModalBasis basis;
  CommandMatrix command;
  VirtualDm vdm;
  TipTiltProjectors tt_projectors;
  double imat_seconds = 0;
};

// The whole calibration: measure, threshold (the HDDM keeps only the valid actuators afterwards),
// basis, command matrix, virtual DM and TT projectors, with config.control.actuator_threshold and
// filtered_modes.
Calibration calibrate_system(const Context& ctx, const SystemConfig& config, const Pupil& pupil, DeformableMirror& hddm,
                             const TipTiltStage& tip_tilt, int batch);

}  // namespace strehl
