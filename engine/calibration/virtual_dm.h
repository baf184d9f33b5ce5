// The 2-D views of the HDDM that the networks use (SPEC.md section 3): the virtual-DM grid with one
// cell per valid actuator, and the least-squares projectors between TT-stage and HDDM commands
// through the phase they make on the pupil, piston removed.
#pragma once
#include <Eigen/Dense>
#include <cstdint>
#include <vector>

#include "engine/calibration/influence.h"
#include "engine/optics/deformable_mirror.h"

namespace strehl {

struct VirtualDm {
  int size = 0;               // the grid is size x size
  std::vector<int> cell;      // per actuator: y * size + x
  std::vector<uint8_t> mask;  // size x size, 1 where an actuator sits
};

// Actuator a sits at (round((x - xmin) / pitch), round((y - ymin) / pitch)), min over the actuators.
VirtualDm build_virtual_dm(const DeformableMirror& hddm);

struct TipTiltProjectors {
  Eigen::MatrixXd pzt2tt;  // 2 x n: TT volts giving the phase of n HDDM volts (least squares)
  Eigen::MatrixXd tt2pzt;  // n x 2: minimum-norm HDDM volts giving the phase of 2 TT volts
};

// pzt2tt = pinv(A_tt) A_pzt and tt2pzt = pinv(A_pzt) A_tt on piston-free pupil phase.
TipTiltProjectors compute_tt_projectors(const PupilInfluence& influence);

}  // namespace strehl
