// Pruned pyramid propagation: pupil rows -> row FFTs -> the K stop columns -> column FFTs -> mask on
// the K x K block (+ Parseval power) -> inverse column FFTs -> the 2 bands of pupil-image rows ->
// inverse row FFTs -> |.|^2 binned over the 2 bands of pupil-image columns. Layouts (e env, y/n row
// or focal bin, j kept column): rows [e][y][N]; columns [n][e][j], so that a column FFT strides by
// envs x K and one batch of envs x K transforms covers every env (and gathers stay coalesced in j).
#include "engine/optics/pyramid_propagation.h"

#include <cmath>

#include "kernels/launch.h"
#include "kernels/reduce.h"

namespace strehl {

namespace {
// Native FFT index of kept bin j: the non-negative bins 0 .. positive-1 first, then the negative ones.
STREHL_HD inline int64_t native_bin(int64_t j, int positive, int64_t skipped) { return j < positive ? j : j + skipped; }
}  // namespace

PrunedPyramidPropagation::PrunedPyramidPropagation(const Context& ctx, int envs, const PrunedPyramidSetup& setup,
                                                   const std::vector<cfloat>& focal_mask)
    : ctx_(ctx), envs_(envs), setup_(setup) {
  const int N = setup.fft_size, P = setup.pupil_px, bin = setup.binning, R = setup.stop_radius_px;
  STREHL_REQUIRE(envs > 0, "pruned pyramid propagation for ", envs, " environments");
  STREHL_REQUIRE(P > 0 && N > P && bin > 0 && P % bin == 0, "pruned pyramid propagation: pupil ", P, " px, FFT ", N,
                 " px, binning ", bin);
  STREHL_REQUIRE(!setup.tilts.empty() && setup.pupil_mask, "pruned pyramid propagation needs a pupil and a modulation point");
  STREHL_REQUIRE(R < 0 || 2 * R + 1 <= N, "wfs.field_stop_arcsec gives a field-stop radius of ", R,
                 " focal px, which must stay below wfs.fft_size / 2 = ", N / 2,
                 " for wfs.propagation = pruned (use a smaller stop, or wfs.propagation = full)");
  for (int band : setup.band_origin_px)
    STREHL_REQUIRE(band >= 0 && band + P <= N, "wfs.pupil_separation_px puts a pupil image (", P,
                   " px from high-resolution px ", band, ") outside the ", N, " px focal plane (wfs.fft_size)");
  STREHL_REQUIRE(static_cast<int64_t>(focal_mask.size()) == int64_t(N) * N, "focal mask of ", focal_mask.size(),
                 " values for a ", N, " x ", N, " FFT");
  kept_ = R < 0 ? N : 2 * R + 1;
  kept_positive_ = R < 0 ? N : R + 1;
  const int K = kept_;
  const int64_t skipped = N - K;

  // The K x K block of the mask ([i][j]: ky bin i, kx bin j), and a check that pruning drops nothing.
  std::vector<char> kept_axis(N, 0);
  for (int j = 0; j < K; ++j) kept_axis[native_bin(j, kept_positive_, skipped)] = 1;
  for (int ky = 0; ky < N; ++ky)
    for (int kx = 0; kx < N; ++kx) {
      const cfloat m = focal_mask[static_cast<std::size_t>(ky) * N + kx];
      STREHL_REQUIRE((kept_axis[ky] && kept_axis[kx]) || (m.re == 0.f && m.im == 0.f),
                     "internal: the focal mask passes bin (", kx, ", ", ky, ") outside the pruned ", K, " x ", K, " block");
    }
  std::vector<cfloat> block(static_cast<std::size_t>(K) * K);
  for (int i = 0; i < K; ++i)
    for (int j = 0; j < K; ++j)
      block[static_cast<std::size_t>(i) * K + j] =
          focal_mask[static_cast<std::size_t>(native_bin(i, kept_positive_, skipped)) * N + native_bin(j, kept_positive_, skipped)];
  mask_block_ = Buffer<cfloat>::from_host(ctx, {K, K}, block);

  // Work buffers. Zero-padded inputs are zeroed once here. wide_rows_ holds the forward row spectra
  // (envs x P x N, its first half) and later the inverse band rows (envs x 2P x N); column_spectra_
  // holds the forward column spectra and later the inverse columns: each is dead before its reuse.
  const int S = P / bin;
  pupil_rows_ = Buffer<cfloat>::zeros(ctx, {envs, P, N});
  wide_rows_ = Buffer<cfloat>(ctx, {envs, 2 * P, N});
  stop_columns_ = Buffer<cfloat>::zeros(ctx, {N, envs, K});
  column_spectra_ = Buffer<cfloat>(ctx, {N, envs, K});
  masked_columns_ = Buffer<cfloat>::zeros(ctx, {N, envs, K});
  band_rows_ = Buffer<cfloat>::zeros(ctx, {envs, 2 * P, N});
  focal_power_ = Buffer<float>(ctx, {envs, K, K});
  pupil_images_ = Buffer<float>(ctx, {envs, 4, S, S});
  flux_ = Buffer<float>(ctx, {envs});

  const FftLayout rows{1, N}, columns{int64_t(envs) * K, 1};
  rows_forward_ = std::make_unique<Fft1d>(ctx, N, envs * P, rows, rows, FftPlacement::out_of_place);
  columns_ = std::make_unique<Fft1d>(ctx, N, envs * K, columns, columns, FftPlacement::out_of_place);
  rows_inverse_ = std::make_unique<Fft1d>(ctx, N, envs * 2 * P, rows, rows, FftPlacement::out_of_place);
}

PrunedPyramidPropagation::~PrunedPyramidPropagation() = default;

void PrunedPyramidPropagation::propagate(const float* opd_um) {
  for (std::size_t point = 0; point < setup_.tilts.size(); ++point) {
    write_pupil_field(opd_um, setup_.tilts[point][0], setup_.tilts[point][1]);
    rows_forward_->forward(pupil_rows_.data(), wide_rows_.data());
    gather_stop_columns();
    columns_->forward(stop_columns_.data(), column_spectra_.data());
    // The first point overwrites the accumulators, later ones add (no separate clearing pass).
    const bool first = point == 0;
    apply_focal_mask(first);
    columns_->inverse(masked_columns_.data(), column_spectra_.data());
    gather_band_rows();
    rows_inverse_->inverse(band_rows_.data(), wide_rows_.data());
    bin_pupil_images(first);
  }
  segmented_sum(ctx_, focal_power_.data(), envs_, int64_t(kept_) * kept_, flux_.data());
}

void PrunedPyramidPropagation::write_pupil_field(const float* opd_um, float tilt_x, float tilt_y) {
  const int P = setup_.pupil_px, N = setup_.fft_size, origin = (N - P) / 2;
  const int64_t pupil_plane = int64_t(P) * P;
  const float k = setup_.wavenumber_per_um, centre = setup_.pupil_centre_px;
  const float* pupil_mask = setup_.pupil_mask;
  cfloat* field = pupil_rows_.data();
  // exp(i k OPD) x amplitude into columns [origin, origin + P) of the P pupil rows (the same values
  // as the full path's field). Napkin: reads 8 B, writes 8 B per pupil sample (1.5 MiB per env).
  for_each(ctx_, pupil_plane * envs_, [=] STREHL_HD(int64_t i) {
    const int64_t e = i / pupil_plane, q = i - e * pupil_plane;
    const int y = int(q / P), x = int(q % P);
    cfloat value{0.f, 0.f};
    const float a = pupil_mask[q];
    if (a != 0.f) {
      const float phase = k * opd_um[i] + tilt_x * (x - centre) + tilt_y * (y - centre);
      value = {a * cosf(phase), a * sinf(phase)};
    }
    field[(e * P + y) * N + origin + x] = value;
  });
}

void PrunedPyramidPropagation::gather_stop_columns() {
  const int P = setup_.pupil_px, N = setup_.fft_size, K = kept_, positive = kept_positive_, E = envs_;
  const int origin = (N - P) / 2;
  const int64_t skipped = N - K, per_env = int64_t(P) * K;
  const cfloat* spectra = wide_rows_.data();
  cfloat* columns = stop_columns_.data();
  // Row spectra [e][y][kx] -> kept columns [origin + y][e][j]; rows outside the pupil stay zero.
  // Napkin: P x K x 8 B read and written per env (1.8 MiB each way), coalesced along j on both sides.
  for_each(ctx_, per_env * E, [=] STREHL_HD(int64_t t) {
    const int64_t e = t / per_env, rest = t - e * per_env, y = rest / K, j = rest - y * K;
    columns[((origin + y) * E + e) * K + j] = spectra[(e * P + y) * N + native_bin(j, positive, skipped)];
  });
}

void PrunedPyramidPropagation::apply_focal_mask(bool first) {
  const int K = kept_, positive = kept_positive_, E = envs_;
  const int64_t skipped = setup_.fft_size - K, block = int64_t(K) * K;
  const float n2 = float(setup_.fft_size) * float(setup_.fft_size);
  const cfloat* spectra = column_spectra_.data();
  const cfloat* mask = mask_block_.data();
  cfloat* masked = masked_columns_.data();
  float* power = focal_power_.data();
  // Napkin: per env and bin reads 8 B spectrum + 8 B mask, writes 8 B + 4 B power (~8 MiB at K = 521).
  for_each(ctx_, block * E, [=] STREHL_HD(int64_t t) {
    const int64_t i = t / (int64_t(E) * K), rest = t - i * (int64_t(E) * K), e = rest / K, j = rest - e * K;
    const int64_t at = (native_bin(i, positive, skipped) * E + e) * K + j;
    const cfloat f = spectra[at], m = mask[i * K + j];
    const cfloat v{f.re * m.re - f.im * m.im, f.re * m.im + f.im * m.re};
    masked[at] = v;
    // Parseval in the full path's units: sum over all N^2 camera samples of |g|^2 = N^2 sum |F M|^2.
    const float p = n2 * (v.re * v.re + v.im * v.im);
    float& acc = power[(e * K + i) * K + j];
    acc = first ? p : acc + p;
  });
}

void PrunedPyramidPropagation::gather_band_rows() {
  const int P = setup_.pupil_px, N = setup_.fft_size, K = kept_, positive = kept_positive_, E = envs_;
  const int band_low = setup_.band_origin_px[0], band_high = setup_.band_origin_px[1];
  const int64_t skipped = N - K, per_env = int64_t(2) * P * K;
  const cfloat* columns = column_spectra_.data();
  cfloat* rows = band_rows_.data();
  // Inverse columns [y][e][j] on the 2 bands of pupil-image rows -> rows [e][r][kx]; the other kx stay
  // zero. Napkin: 2P x K x 8 B read and written per env (3.6 MiB each way).
  for_each(ctx_, per_env * E, [=] STREHL_HD(int64_t t) {
    const int64_t e = t / per_env, rest = t - e * per_env, r = rest / K, j = rest - r * K;
    const int64_t y = (r < P ? band_low : band_high - P) + r;
    rows[(e * 2 * P + r) * N + native_bin(j, positive, skipped)] = columns[(y * E + e) * K + j];
  });
}

void PrunedPyramidPropagation::bin_pupil_images(bool first) {
  const int P = setup_.pupil_px, N = setup_.fft_size, bin = setup_.binning, S = P / bin;
  const int band_low = setup_.band_origin_px[0], band_high = setup_.band_origin_px[1];
  const int64_t image = int64_t(S) * S, per_env = 4 * image;
  const cfloat* rows = wide_rows_.data();
  float* images = pupil_images_.data();
  // |E|^2 summed over bin x bin blocks, one thread per camera pixel of the four pupil images.
  // Napkin: per env reads 4 P^2 x 8 B (6.1 MiB), writes 4 S^2 x 4 B.
  for_each(ctx_, per_env * envs_, [=] STREHL_HD(int64_t t) {
    const int64_t e = t / per_env, rest = t - e * per_env;
    const int q = int(rest / image), c = int(rest - int64_t(q) * image), cy = c / S, cx = c % S;
    const int64_t row0 = int64_t(e) * 2 * P + (q >> 1) * P + cy * bin;
    const int col0 = ((q & 1) ? band_high : band_low) + cx * bin;
    float acc = 0.f;
    for (int dy = 0; dy < bin; ++dy) {
      const cfloat* line = rows + (row0 + dy) * N + col0;
      for (int dx = 0; dx < bin; ++dx) acc += line[dx].re * line[dx].re + line[dx].im * line[dx].im;
    }
    images[t] = first ? acc : images[t] + acc;
  });
}

}  // namespace strehl
