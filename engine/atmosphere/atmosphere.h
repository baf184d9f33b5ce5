// Frozen-flow von Karman turbulence for B environments: per layer an infinite screen (um of OPD,
// achromatic) extruded column by column as COMPASS does, moved by the wind each frame, and read
// into the pupil with bilinear interpolation at the sub-pixel remainder of the motion.
#pragma once
#include <cstdint>
#include <memory>
#include <vector>

#include "engine/atmosphere/extrusion.h"
#include "engine/config/system_config.h"
#include "engine/core/buffer.h"

namespace strehl {

// Conventions (same arithmetic as COMPASS atmos/tscreen):
// - screens are envs x n x n, row-major [e][y][x]; the pupil reads the window at offset margin_px;
// - a layer of speed v and direction d moves its content by v frame_s / pixel (sin d, cos d) px per
//   frame: d is the direction the turbulence travels towards, from +y (0 deg) towards +x (90 deg).
//   COMPASS's extrusion deltas dx = L sin(d + pi), dy = L cos(d + pi) are minus this motion;
// - per frame the delta is accumulated, trunc(accum) whole lines are extruded and the remainder
//   (|accum| < 1) is the bilinear read offset: pupil pixel (x, y) reads screen (x + m + ax, y + m + ay);
// - initial fill: 2 n extrusions from a zero screen (COMPASS refresh_screen), along the axis of the
//   larger motion component (COMPASS: always x), so the four directions are exact mirrors of each other;
// - environment e draws its normals from Philox (seed + e, RandomStream::screen_extrusion) at
//   counter (extrusion number * n + row, layer): independent of thread order and of the env count.
class Atmosphere {
 public:
  static constexpr int kMarginPx = 10;  // n = pupil + 2 margin (+1 if odd): 468 for the 448-px pupil, as COMPASS
  static constexpr int kMaxLayers = 16;

  Atmosphere(const Context& ctx, const AtmosphereConfig& cfg, int envs, int pupil_px, double pixel_size_m, double frame_s,
             uint32_t seed);
  // The same with one seed per environment (seeds.size() == envs).
  Atmosphere(const Context& ctx, const AtmosphereConfig& cfg, int envs, int pupil_px, double pixel_size_m, double frame_s,
             const std::vector<uint32_t>& seeds);
  ~Atmosphere();
  Atmosphere(const Atmosphere&) = delete;
  Atmosphere& operator=(const Atmosphere&) = delete;

  // One frame of frozen flow for every layer of every environment. No allocation, no host sync.
  void advance();
  // out[e][y][x] (envs x pupil x pupil, on this context's device) += scale * sum of the layers, um of OPD.
  void add_opd(float* out_um, float scale = 1.0f) const;
  // New total r0 at 500 nm. The existing screens are rescaled by (r0_new / r0_old)^(-5/6), so the
  // statistics change at once (COMPASS changes only the amplitude of future extrusions).
  void set_r0(double r0_m);
  // A different r0 per environment (envs values, 500 nm): env e's OPD is scaled by
  // (r0_e / r0)^(-5/6) when read, which is exactly the screen a run at r0_e draws from the same normals.
  // set_r0 afterwards moves every environment to the new value.
  void set_env_r0(const std::vector<double>& r0_m);
  double env_r0_m(int env) const { return env_r0_m_.at(env); }
  // New wind, one speed (m/s, >= 0) and one direction (deg) per layer, for every environment
  // (changing conditions, experiment 7). The per-frame deltas are recomputed as the constructor does;
  // the screens, the sub-pixel accumulators and the extrusion counters are kept, so the flow goes on
  // from where it is without a jump. Host bookkeeping only: no kernel, no sync.
  void set_wind(const std::vector<double>& speeds_mps, const std::vector<double>& directions_deg);
  double wind_speed_mps(int layer) const;
  double wind_direction_deg(int layer) const;

  int screen_px() const { return n_; }
  int margin_px() const { return kMarginPx; }
  int pupil_px() const { return pupil_px_; }
  int envs() const { return envs_; }
  int layers() const { return static_cast<int>(layers_.size()); }
  double r0_m() const { return r0_m_; }
  double layer_r0_m(int layer) const;
  // The layer's screen, envs x n x n on the device, um of OPD. Valid until the next advance().
  const float* screen(int layer) const;
  // Current sub-pixel read offset (ax, ay) of a layer in px, |a| < 1.
  double offset_x_px(int layer) const;
  double offset_y_px(int layer) const;

 private:
  struct Layer {
    Buffer<float> screen, spare;  // double buffer: the shift kernel reads one and writes the other
    double delta_x = 0, delta_y = 0;  // COMPASS extrusion deltas per frame, px (= minus the motion)
    double speed_mps = 0, direction_deg = 0;  // the wind the deltas come from
    double accum_x = 0, accum_y = 0;
    double r0_m = 0;
    float amplitude_um = 0;  // r0_px^(-5/6) 0.5 / (2 pi): rad at 0.5 um (r0 = 1 px operator) to um
    uint64_t extrusions = 0;  // Philox counter of this layer
  };
  void extrude(int layer, ExtrusionDirection direction);
  void set_amplitudes();
  void set_deltas(Layer& layer, double speed_mps, double direction_deg) const;

  const Context& ctx_;
  int envs_, pupil_px_, n_;
  double pixel_size_m_, frame_s_;
  double r0_m_;
  std::vector<double> fractions_;
  std::vector<double> env_r0_m_;
  Buffer<uint32_t> seeds_;
  Buffer<float> env_scale_;         // envs: (r0_e / r0)^(-5/6)
  std::shared_ptr<const ExtrusionOperator> operator_;
  int rhs_ld_, column_ld_;          // per-env strides, padded to 16 floats so every env has one alignment
  Buffer<float> ab_;                // [A | B], n x (stencil + n), column-major
  Buffer<int32_t> stencil_indices_;  // 4 directions x (stencil + 1): flat screen indices, reference last
  Buffer<float> rhs_;               // envs x rhs_ld_: [z - z_ref ; amplitude w] per env
  Buffer<float> column_;            // envs x column_ld_: the new line, minus z_ref
  std::vector<Layer> layers_;
};

}  // namespace strehl
