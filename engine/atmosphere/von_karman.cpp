// Von Karman structure function and PSD. The small-argument branch is a series without the k2
// cancellation (so D(r -> 0) keeps full relative precision); large arguments use std::cyl_bessel_k.
#include "engine/atmosphere/von_karman.h"

#include <cmath>

#include "engine/core/error.h"

namespace strehl {
namespace {

constexpr double kPi = 3.14159265358979323846;

// k2 - x^a K_a(x) for a = 5/6. From K_a = pi/(2 sin(a pi)) (I_-a - I_a):
//   x^a K_a(x) = pi/(2 sin a pi) [2^a sum_n (x/2)^2n / (n! G(n+1-a)) - 2^-a x^2a sum_n (x/2)^2n / (n! G(n+1+a))],
// whose n = 0 term of the first sum is exactly k2. Dropping it leaves two positive series, both
// O(x^(5/3)) or smaller at small x: no cancellation there, and only mild cancellation up to x = 2.
double saturation_deficit_series(double x) {
  const double a = 5.0 / 6.0;
  const double prefactor = kPi / (2.0 * std::sin(a * kPi));
  const double q = 0.25 * x * x;  // (x/2)^2
  double first = 0.0, second = 0.0;
  double term_first = std::pow(2.0, a) / std::tgamma(1.0 - a);  // n = 0, dropped below
  double term_second = std::pow(2.0, -a) * std::pow(x, 2.0 * a) / std::tgamma(1.0 + a);
  second = term_second;
  for (int n = 1; n < 60; ++n) {
    term_first *= q / (n * (n - a));
    term_second *= q / (n * (n + a));
    first += term_first;
    second += term_second;
    if (term_first < 1e-18 * first && term_second < 1e-18 * second) break;
  }
  return -prefactor * (first - second);
}

}  // namespace

double von_karman_structure_function(double r, double r0, double L0) {
  STREHL_REQUIRE(r0 > 0 && L0 > 0, "von Karman structure function needs r0 > 0 and L0 > 0 (r0 = ", r0,
                 ", L0 = ", L0, ")");
  r = std::fabs(r);
  if (r == 0.0) return 0.0;
  const double x = 2.0 * kPi * r / L0;
  const double scale = kVonKarmanK1 * std::pow(L0 / r0, 5.0 / 3.0);
  if (x < 2.0) return scale * saturation_deficit_series(x);
  // cyl_bessel_k underflows to 0 beyond x ~ 700: D has saturated by then.
  const double bessel = x < 700.0 ? std::cyl_bessel_k(5.0 / 6.0, x) : 0.0;
  return scale * (kVonKarmanK2 - std::pow(x, 5.0 / 6.0) * bessel);
}

double kolmogorov_structure_function(double r, double r0) { return 6.88 * std::pow(std::fabs(r) / r0, 5.0 / 3.0); }

double von_karman_psd(double f, double r0, double L0) {
  return 0.0229 * std::pow(r0, -5.0 / 3.0) * std::pow(f * f + 1.0 / (L0 * L0), -11.0 / 6.0);
}

double r0_at_wavelength(double r0_500nm_m, double wavelength_um) {
  STREHL_REQUIRE(wavelength_um > 0, "wavelength_um = ", wavelength_um, " must be > 0");
  return r0_500nm_m * std::pow(wavelength_um / 0.5, 6.0 / 5.0);
}

std::vector<double> layer_r0(double r0_m, const std::vector<double>& fractions) {
  STREHL_REQUIRE(!fractions.empty(), "at least one turbulent layer is needed");
  double total = 0.0;
  for (double f : fractions) {
    STREHL_REQUIRE(f > 0, "layer fraction ", f, " must be > 0");
    total += f;
  }
  std::vector<double> out;
  out.reserve(fractions.size());
  for (double f : fractions) out.push_back(r0_m * std::pow(f / total, -3.0 / 5.0));
  return out;
}

}  // namespace strehl
