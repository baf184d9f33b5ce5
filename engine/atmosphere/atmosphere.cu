// Atmosphere: host bookkeeping of the wind (whole-pixel extrusions and the sub-pixel remainder) and
// the three kernels of one extrusion step (gather stencil + normals, [A | B] GEMM, shift + new line),
// plus the bilinear pupil read. Everything is batched over environments.
#include "engine/atmosphere/atmosphere.h"

#include <cmath>

#include "engine/atmosphere/von_karman.h"
#include "engine/core/gemm.h"
#include "kernels/launch.h"
#include "kernels/random.h"

namespace strehl {
namespace atmosphere_kernels {

// rhs[e] = [z - z_ref (stencil values) ; amplitude * w (n normals)]. Per extrusion and env this reads
// stencil + 1 floats and draws n normals: ~1.4k values for n = 468, nothing next to the GEMM.
void gather_extrusion_rhs(const Context& ctx, const float* screens, const int32_t* indices, int stencil, int n, int envs,
                          float* rhs, int rhs_ld, double amplitude, const uint32_t* seeds, uint32_t layer, uint64_t counter) {
  const int rows = stencil + n;
  const int64_t area = int64_t(n) * n;
  const uint32_t stream = static_cast<uint32_t>(RandomStream::screen_extrusion);
  for_each(ctx, int64_t(envs) * rows, [=] STREHL_HD(int64_t i) {
    const int e = static_cast<int>(i / rows), k = static_cast<int>(i % rows);
    const float* screen = screens + e * area;
    float value;
    if (k < stencil) {
      value = screen[indices[k]] - screen[indices[stencil]];
    } else {
      const RandomKey key{seeds[e], stream};
      value = static_cast<float>(amplitude * standard_normal(key, counter * uint64_t(n) + uint64_t(k - stencil), layer));
    }
    rhs[int64_t(e) * rhs_ld + k] = value;
  });
}

// dst = src moved one pixel along the direction's -u, with the new line = column + z_ref entering at
// u = n-1 (ExtrusionDirection documents the four layouts). Reads and writes n^2 floats per env.
void shift_and_insert(const Context& ctx, const float* src_screens, float* dst_screens, const float* column, int column_ld,
                      int n, int envs, int direction, int32_t reference) {
  const int64_t area = int64_t(n) * n;
  for_each(ctx, int64_t(envs) * area, [=] STREHL_HD(int64_t i) {
    const int64_t e = i / area;
    const int p = static_cast<int>(i % area), y = p / n, x = p % n;
    const float* src = src_screens + e * area;
    const float* line = column + e * column_ld;
    float value;
    switch (direction) {
      case 0: value = x < n - 1 ? src[p + 1] : line[y] + src[reference]; break;
      case 1: value = x > 0 ? src[p - 1] : line[n - 1 - y] + src[reference]; break;
      case 2: value = y < n - 1 ? src[p + n] : line[x] + src[reference]; break;
      default: value = y > 0 ? src[p - n] : line[n - 1 - x] + src[reference]; break;
    }
    dst_screens[i] = value;
  });
}

void scale_in_place(const Context& ctx, float* data, int64_t count, float factor) {
  for_each(ctx, count, [=] STREHL_HD(int64_t i) { data[i] *= factor; });
}

struct LayerReads {
  const float* screen[Atmosphere::kMaxLayers];
  float offset_x[Atmosphere::kMaxLayers];
  float offset_y[Atmosphere::kMaxLayers];
  int count;
};

// out[e][y][x] += scale * sum_l bilinear(screen_l, x + margin + ax_l, y + margin + ay_l). With a zero
// offset the weights are exactly (1, 0, 0, 0), so whole-pixel motion reads the screen bit-for-bit.
void add_layers(const Context& ctx, const LayerReads& reads, int envs, int n, int pupil, int margin, float* out,
                float scale, const float* env_scale) {
  const int64_t area = int64_t(n) * n, pupil_area = int64_t(pupil) * pupil;
  for_each(ctx, int64_t(envs) * pupil_area, [=] STREHL_HD(int64_t i) {
    const int64_t e = i / pupil_area;
    const int p = static_cast<int>(i % pupil_area), y = p / pupil, x = p % pupil;
    float sum = 0.0f;
    for (int l = 0; l < reads.count; ++l) {
      const float sx = static_cast<float>(x + margin) + reads.offset_x[l];
      const float sy = static_cast<float>(y + margin) + reads.offset_y[l];
      const float x0 = floorf(sx), y0 = floorf(sy);
      const float fx = sx - x0, fy = sy - y0;
      const float* s = reads.screen[l] + e * area + static_cast<int64_t>(y0) * n + static_cast<int64_t>(x0);
      const float top = (1.0f - fx) * s[0] + fx * s[1];
      const float bottom = (1.0f - fx) * s[n] + fx * s[n + 1];
      sum += (1.0f - fy) * top + fy * bottom;
    }
    out[i] += scale * env_scale[e] * sum;
  });
}

}  // namespace atmosphere_kernels

namespace {
constexpr double kPi = 3.14159265358979323846;
int round_up(int value, int multiple) { return (value + multiple - 1) / multiple * multiple; }
}  // namespace

Atmosphere::Atmosphere(const Context& ctx, const AtmosphereConfig& cfg, int envs, int pupil_px, double pixel_size_m,
                       double frame_s, uint32_t seed)
    : Atmosphere(ctx, cfg, envs, pupil_px, pixel_size_m, frame_s, consecutive_seeds(seed, envs)) {}

Atmosphere::Atmosphere(const Context& ctx, const AtmosphereConfig& cfg, int envs, int pupil_px, double pixel_size_m,
                       double frame_s, const std::vector<uint32_t>& seeds)
    : ctx_(ctx), envs_(envs), pupil_px_(pupil_px), pixel_size_m_(pixel_size_m), frame_s_(frame_s), r0_m_(cfg.r0_m) {
  STREHL_REQUIRE(envs >= 1, "atmosphere: envs = ", envs, " must be >= 1");
  STREHL_REQUIRE(int(seeds.size()) == envs, "atmosphere: ", seeds.size(), " seeds for ", envs, " environments");
  STREHL_REQUIRE(pupil_px >= 2, "atmosphere: pupil_px = ", pupil_px, " must be >= 2");
  STREHL_REQUIRE(pixel_size_m > 0 && frame_s > 0, "atmosphere: pixel_size_m = ", pixel_size_m, " and frame_s = ", frame_s,
                 " must be > 0");
  STREHL_REQUIRE(cfg.r0_m > 0 && cfg.L0_m > 0, "atmosphere: r0_m = ", cfg.r0_m, " and L0_m = ", cfg.L0_m, " must be > 0");
  STREHL_REQUIRE(!cfg.layers.empty() && static_cast<int>(cfg.layers.size()) <= kMaxLayers, "atmosphere: ",
                 cfg.layers.size(), " layers given, 1 to ", kMaxLayers, " allowed");
  n_ = pupil_px + 2 * kMarginPx;
  n_ += n_ % 2;  // the stencil rolls by n/2: keep n even like COMPASS
  operator_ = shared_extrusion_operator(n_, cfg.L0_m / pixel_size_m);
  const int stencil = operator_->stencil_size();
  rhs_ld_ = round_up(stencil + n_, 16);
  column_ld_ = round_up(n_, 16);

  ab_ = Buffer<float>::from_host(ctx, {stencil + n_, n_}, operator_->ab);
  std::vector<int32_t> indices;
  indices.reserve(4 * (stencil + 1));
  for (int d = 0; d < 4; ++d) {
    auto direction = static_cast<ExtrusionDirection>(d);
    for (const StencilPoint& point : operator_->stencil) indices.push_back(screen_index(n_, direction, point.u, point.v));
    indices.push_back(screen_index(n_, direction, operator_->reference.u, operator_->reference.v));
  }
  stencil_indices_ = Buffer<int32_t>::from_host(ctx, {4, stencil + 1}, indices);
  seeds_ = Buffer<uint32_t>::from_host(ctx, {envs}, seeds);
  env_r0_m_.assign(envs, cfg.r0_m);
  env_scale_ = Buffer<float>::from_host(ctx, {envs}, std::vector<float>(envs, 1.0f));
  rhs_ = Buffer<float>::zeros(ctx, {envs, rhs_ld_});
  column_ = Buffer<float>::zeros(ctx, {envs, column_ld_});

  for (const LayerConfig& layer_cfg : cfg.layers) fractions_.push_back(layer_cfg.fraction);
  for (const LayerConfig& layer_cfg : cfg.layers) {
    Layer layer;
    layer.screen = Buffer<float>::zeros(ctx, {envs, n_, n_});
    layer.spare = Buffer<float>::zeros(ctx, {envs, n_, n_});
    set_deltas(layer, layer_cfg.wind_speed_mps, layer_cfg.wind_direction_deg);
    layers_.push_back(std::move(layer));
  }
  set_amplitudes();

  // Initial fill: 2 n extrusions from zeros (COMPASS refresh_screen), along the axis the layer moves
  // most along (COMPASS always uses x) so that a screen is one extrusion process from the start; the
  // stencil reaches about n lines back, so the zero start is forgotten after the first n.
  for (int l = 0; l < layers(); ++l) {
    const Layer& layer = layers_[l];
    const bool along_x = std::fabs(layer.delta_x) >= std::fabs(layer.delta_y);
    const auto direction = along_x ? (layer.delta_x > 0 ? ExtrusionDirection::plus_x : ExtrusionDirection::minus_x)
                                   : (layer.delta_y > 0 ? ExtrusionDirection::plus_y : ExtrusionDirection::minus_y);
    for (int k = 0; k < 2 * n_; ++k) extrude(l, direction);
  }
}

Atmosphere::~Atmosphere() = default;

void Atmosphere::set_deltas(Layer& layer, double speed_mps, double direction_deg) const {
  const double shift_px = speed_mps * frame_s_ / pixel_size_m_;
  const double direction = direction_deg * kPi / 180.0;
  // COMPASS: dx = L sin(dir + pi), dy = L cos(dir + pi). Snap the 1e-16 residues of sin(pi) etc.
  auto snap = [](double value) { return std::fabs(value) < 1e-12 ? 0.0 : value; };
  layer.delta_x = snap(-shift_px * std::sin(direction));
  layer.delta_y = snap(-shift_px * std::cos(direction));
  layer.speed_mps = speed_mps;
  layer.direction_deg = direction_deg;
}

void Atmosphere::set_wind(const std::vector<double>& speeds_mps, const std::vector<double>& directions_deg) {
  STREHL_REQUIRE(int(speeds_mps.size()) == layers() && int(directions_deg.size()) == layers(), "atmosphere: wind of ",
                 speeds_mps.size(), " speeds and ", directions_deg.size(), " directions for ", layers(),
                 " layers (one of each per layer)");
  for (int l = 0; l < layers(); ++l)
    STREHL_REQUIRE(std::isfinite(speeds_mps[l]) && speeds_mps[l] >= 0 && std::isfinite(directions_deg[l]),
                   "atmosphere: layer ", l, " wind ", speeds_mps[l], " m/s towards ", directions_deg[l],
                   " deg (the speed must be >= 0, both finite)");
  // Only the deltas change: accum_x / accum_y carry the sub-pixel position over to the new motion.
  for (int l = 0; l < layers(); ++l) set_deltas(layers_[l], speeds_mps[l], directions_deg[l]);
}

double Atmosphere::wind_speed_mps(int layer) const {
  STREHL_REQUIRE(layer >= 0 && layer < layers(), "atmosphere: layer ", layer, " of ", layers());
  return layers_[layer].speed_mps;
}

double Atmosphere::wind_direction_deg(int layer) const {
  STREHL_REQUIRE(layer >= 0 && layer < layers(), "atmosphere: layer ", layer, " of ", layers());
  return layers_[layer].direction_deg;
}

void Atmosphere::set_amplitudes() {
  const std::vector<double> r0 = layer_r0(r0_m_, fractions_);
  for (int l = 0; l < layers(); ++l) {
    layers_[l].r0_m = r0[l];
    const double r0_px = r0[l] / pixel_size_m_;
    layers_[l].amplitude_um = static_cast<float>(std::pow(r0_px, -5.0 / 6.0) * 0.5 / (2.0 * kPi));
  }
}

void Atmosphere::extrude(int l, ExtrusionDirection direction) {
  Layer& layer = layers_[l];
  const int stencil = operator_->stencil_size();
  const int d = static_cast<int>(direction);
  const int32_t* indices = stencil_indices_.data() + d * (stencil + 1);
  const int32_t reference = screen_index(n_, direction, operator_->reference.u, operator_->reference.v);
  atmosphere_kernels::gather_extrusion_rhs(ctx_, layer.screen.data(), indices, stencil, n_, envs_, rhs_.data(), rhs_ld_,
                                           layer.amplitude_um, seeds_.data(), static_cast<uint32_t>(l), layer.extrusions);
  // column = A (z - z_ref) + B (amplitude w) for all envs. On the GPU one GEMM n x envs x (stencil + n).
  // On the CPU one product per env, so that env e's arithmetic (Eigen picks GEMV for one column, GEMM
  // blocking for several) and thus its bits do not depend on how many envs run beside it.
  const int k = stencil + n_;
  if (ctx_.on_gpu()) {
    gemm(ctx_, Transpose::no, Transpose::no, n_, envs_, k, 1.0f, ab_.data(), n_, rhs_.data(), rhs_ld_, 0.0f,
         column_.data(), column_ld_);
  } else {
#pragma omp parallel for schedule(static) if (envs_ > 1)
    for (int e = 0; e < envs_; ++e)
      gemm(ctx_, Transpose::no, Transpose::no, n_, 1, k, 1.0f, ab_.data(), n_, rhs_.data() + int64_t(e) * rhs_ld_, rhs_ld_,
           0.0f, column_.data() + int64_t(e) * column_ld_, column_ld_);
  }
  atmosphere_kernels::shift_and_insert(ctx_, layer.screen.data(), layer.spare.data(), column_.data(), column_ld_, n_, envs_,
                                       d, reference);
  std::swap(layer.screen, layer.spare);
  ++layer.extrusions;
}

void Atmosphere::advance() {
  for (int l = 0; l < layers(); ++l) {
    Layer& layer = layers_[l];
    layer.accum_x += layer.delta_x;
    const int steps_x = static_cast<int>(std::trunc(layer.accum_x));
    layer.accum_x -= steps_x;
    for (int s = 0; s < std::abs(steps_x); ++s) extrude(l, steps_x > 0 ? ExtrusionDirection::plus_x : ExtrusionDirection::minus_x);
    layer.accum_y += layer.delta_y;
    const int steps_y = static_cast<int>(std::trunc(layer.accum_y));
    layer.accum_y -= steps_y;
    for (int s = 0; s < std::abs(steps_y); ++s) extrude(l, steps_y > 0 ? ExtrusionDirection::plus_y : ExtrusionDirection::minus_y);
  }
}

void Atmosphere::add_opd(float* out_um, float scale) const {
  atmosphere_kernels::LayerReads reads{};
  reads.count = layers();
  for (int l = 0; l < layers(); ++l) {
    reads.screen[l] = layers_[l].screen.data();
    reads.offset_x[l] = static_cast<float>(layers_[l].accum_x);
    reads.offset_y[l] = static_cast<float>(layers_[l].accum_y);
  }
  atmosphere_kernels::add_layers(ctx_, reads, envs_, n_, pupil_px_, kMarginPx, out_um, scale, env_scale_.data());
}

void Atmosphere::set_r0(double r0_m) {
  STREHL_REQUIRE(r0_m > 0, "atmosphere: r0_m = ", r0_m, " must be > 0");
  // Screens are linear in the noise amplitude: rescaling gives exactly the screens a run at the new
  // r0 would have drawn from the same normals.
  const float factor = static_cast<float>(std::pow(r0_m / r0_m_, -5.0 / 6.0));
  for (Layer& layer : layers_) atmosphere_kernels::scale_in_place(ctx_, layer.screen.data(), layer.screen.size(), factor);
  r0_m_ = r0_m;
  set_amplitudes();
  set_env_r0(std::vector<double>(envs_, r0_m));
}

void Atmosphere::set_env_r0(const std::vector<double>& r0_m) {
  STREHL_REQUIRE(int(r0_m.size()) == envs_, "atmosphere: ", r0_m.size(), " r0 values for ", envs_, " environments");
  std::vector<float> scale(envs_);
  for (int e = 0; e < envs_; ++e) {
    STREHL_REQUIRE(r0_m[e] > 0, "atmosphere: r0_m = ", r0_m[e], " of environment ", e, " must be > 0");
    // Exactly 1 for r0_e == r0, so an unvaried run keeps its bits.
    scale[e] = r0_m[e] == r0_m_ ? 1.0f : static_cast<float>(std::pow(r0_m[e] / r0_m_, -5.0 / 6.0));
  }
  env_r0_m_ = r0_m;
  env_scale_.upload(scale);
}

double Atmosphere::layer_r0_m(int layer) const {
  STREHL_REQUIRE(layer >= 0 && layer < layers(), "atmosphere: layer ", layer, " of ", layers());
  return layers_[layer].r0_m;
}

const float* Atmosphere::screen(int layer) const {
  STREHL_REQUIRE(layer >= 0 && layer < layers(), "atmosphere: layer ", layer, " of ", layers());
  return layers_[layer].screen.data();
}

double Atmosphere::offset_x_px(int layer) const {
  STREHL_REQUIRE(layer >= 0 && layer < layers(), "atmosphere: layer ", layer, " of ", layers());
  return layers_[layer].accum_x;
}

double Atmosphere::offset_y_px(int layer) const {
  STREHL_REQUIRE(layer >= 0 && layer < layers(), "atmosphere: layer ", layer, " of ", layers());
  return layers_[layer].accum_y;
}

}  // namespace strehl
