// The influence functions of the HDDM and the TT stage sampled on the valid pupil pixels: the
// geometric matrices the modal basis and the TT <-> HDDM projectors are built from (host, double).
#pragma once
#include <Eigen/Dense>
#include <Eigen/Sparse>
#include <vector>

#include "engine/optics/deformable_mirror.h"
#include "engine/optics/pupil.h"
#include "engine/optics/tip_tilt_stage.h"

namespace strehl {

struct PupilInfluence {
  std::vector<int> pixels;             // P x P indices of the N pupil pixels (rows)
  Eigen::SparseMatrix<double> hddm;    // N x n, um per volt
  Eigen::MatrixXd tip_tilt;            // N x 2, um per volt
  Eigen::MatrixXd tip_tilt_piston;     // N x 3: x, y (px from the centre) and 1
};

PupilInfluence sample_influence(const Pupil& pupil, const DeformableMirror& hddm, const TipTiltStage& tip_tilt);

}  // namespace strehl
