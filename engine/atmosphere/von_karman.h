// Von Karman turbulence statistics: the phase structure function (rad^2 at the r0 wavelength), the
// phase power spectrum, and the r0 bookkeeping (wavelength scaling, per-layer split). Host-only, double.
#pragma once
#include <vector>

namespace strehl {

// D(r) = k1 (L0/r0)^(5/3) [k2 - x^(5/6) K_{5/6}(x)], x = 2 pi r / L0 (Conan's form, as COMPASS rodconan).
// k1 = 2 Gamma(11/6) 2^(-5/6) pi^(-8/3) ((24/5) Gamma(6/5))^(5/6), k2 = Gamma(5/6) 2^(-1/6).
constexpr double kVonKarmanK1 = 0.1716613621245709486;
constexpr double kVonKarmanK2 = 1.0056349179985892839;

// Phase structure function in rad^2 at the wavelength r0 is given for; r, r0, L0 in one length unit.
// Accurate to ~1e-14 relative from r = 0 (where it is 0) to r >> L0 (saturation k1 k2 (L0/r0)^(5/3)).
double von_karman_structure_function(double r, double r0, double L0);
// Kolmogorov limit 6.88 (r/r0)^(5/3).
double kolmogorov_structure_function(double r, double r0);
// Phase PSD 0.0229 r0^(-5/3) (f^2 + 1/L0^2)^(-11/6) in rad^2 length^2; f in cycles per length unit.
double von_karman_psd(double f, double r0, double L0);

// r0 at another wavelength: r0(lambda) = r0_500nm (lambda / 0.5 um)^(6/5).
double r0_at_wavelength(double r0_500nm_m, double wavelength_um);
// Per-layer r0 = r0 frac^(-3/5), with the fractions renormalised to sum 1 (so sum_l r0_l^(-5/3) = r0^(-5/3)).
std::vector<double> layer_r0(double r0_m, const std::vector<double>& fractions);

}  // namespace strehl
