// Inputs shared by the SAC building-block tests: a hand-made 5 x 5 virtual DM (corners and centre off
// the mask, actuators numbered column by column so that the 1-D order is not the grid's row-major
// order), the small system's real grid and TT projectors, and random command vectors.
#pragma once
#include <Eigen/Dense>
#include <random>
#include <vector>

#include "engine/calibration/influence.h"
#include "engine/calibration/virtual_dm.h"
#include "tests/test_inputs.h"

namespace strehl::testing {

struct GridInputs {
  VirtualDm vdm;
  Eigen::MatrixXd tt2pzt;  // n x 2
};

// Row r, column c of the 5 x 5 grid (cell r * 5 + c):    . X X X .
// 20 actuators; tt2pzt(a) = (0.1 (c - 2), 0.1 (r - 2)).   X X X X X
//                                                         X X . X X
//                                                         X X X X X
//                                                         . X X X .
inline GridInputs five_by_five() {
  GridInputs g;
  g.vdm.size = 5;
  g.vdm.mask.assign(25, 0);
  std::vector<double> tip, tilt;
  for (int c = 0; c < 5; ++c)
    for (int r = 0; r < 5; ++r) {
      const bool corner = (r == 0 || r == 4) && (c == 0 || c == 4);
      if (corner || (r == 2 && c == 2)) continue;
      g.vdm.cell.push_back(r * 5 + c);
      g.vdm.mask[r * 5 + c] = 1;
      tip.push_back(0.1 * (c - 2));
      tilt.push_back(0.1 * (r - 2));
    }
  g.tt2pzt.resize(Eigen::Index(tip.size()), 2);
  for (size_t a = 0; a < tip.size(); ++a) g.tt2pzt.row(Eigen::Index(a)) << tip[a], tilt[a];
  return g;
}

// The actuator on cell (row, col) of a virtual DM, -1 where none (host).
inline int actuator_on(const VirtualDm& vdm, int row, int col) {
  for (size_t a = 0; a < vdm.cell.size(); ++a)
    if (vdm.cell[a] == row * vdm.size + col) return int(a);
  return -1;
}

// The small system's candidate actuators (no imat threshold: no WFS work) and their projectors.
inline GridInputs small_system_grid() {
  auto ctx = cpu_context();
  const SystemConfig c = small_config();
  Pupil pupil(*ctx, c.telescope, c.pupil.pixels);
  DeformableMirror hddm(*ctx, c.dm, pupil);
  TipTiltStage tip_tilt(*ctx, c.dm.tt_arcsec_per_volt, pupil);
  GridInputs g;
  g.vdm = build_virtual_dm(hddm);
  g.tt2pzt = compute_tt_projectors(sample_influence(pupil, hddm, tip_tilt)).tt2pzt;
  return g;
}

inline std::vector<float> random_volts(size_t count, unsigned seed, float sigma_v) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal(0.f, sigma_v);
  std::vector<float> v(count);
  for (float& x : v) x = normal(rng);
  return v;
}

// Integers in [lowest, highest] volts: many equal neighbour differences, for the argmax's ties.
inline std::vector<float> random_integer_volts(size_t count, unsigned seed, int lowest, int highest) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> pick(lowest, highest);
  std::vector<float> v(count);
  for (float& x : v) x = float(pick(rng));
  return v;
}

}  // namespace strehl::testing
