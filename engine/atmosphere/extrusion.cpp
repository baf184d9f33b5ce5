// Builds the Fried & Clark extrusion operator the way COMPASS shesha/util/iterkolmo.py does: the same
// stencil, covariances relative to a reference pixel from the von Karman structure function (r0 = 1 px),
// A = Cxz Czz^+ without the smallest eigenvalue, B = U sqrt(S) of B B^T = Cxx - A Cxz^T.
#include "engine/atmosphere/extrusion.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <map>
#include <mutex>
#include <utility>

#include "engine/atmosphere/von_karman.h"
#include "engine/core/error.h"

namespace strehl {

std::vector<StencilPoint> extrusion_stencil(int n) {
  STREHL_REQUIRE(n >= 8 && n % 2 == 0, "extrusion screens need an even size >= 8 px (got ", n, ")");
  // Marks on an n x n array indexed [row][col] with col = distance to the new column - 1, set through
  // flat indices as iterkolmo does (a few of its far points wrap onto the next row by design).
  std::vector<char> marked(static_cast<size_t>(n) * n, 0);
  auto mark_flat = [&](int64_t flat) {
    if (flat >= 0 && flat < int64_t(n) * n) marked[flat] = 1;
  };
  int levels = 1;  // ns = floor(log2(n + 1)) + 1
  while ((int64_t(1) << levels) <= n + 1) ++levels;
  for (int row = 0; row < n; ++row) mark_flat(int64_t(row) * n);  // the full column next to the new one
  for (int i = 2; i < levels; ++i) {
    const int col = 1 << (i - 2), row_step = 1 << (i - 1);
    for (int row = 0; row < n; row += row_step) mark_flat(int64_t(row) * n + col);
    mark_flat((int64_t(1) << (i - 1)) - 1);
  }
  mark_flat((int64_t(1) << (levels - 1)) - 1);
  for (int64_t row = 0; row < n; row += int64_t(1) << (levels - 1)) mark_flat((int64_t(1) << (levels - 2)) + row * n);
  mark_flat((int64_t(1) << levels) - 1);
  for (int64_t row = 0; row < n; row += int64_t(1) << levels) mark_flat((int64_t(1) << (levels - 1)) + row * n);

  // Roll rows by n/2 (the sparse samples straddle the middle) and flip so that u grows towards the new
  // column; list the points in row-major order of the result, like np.where on the flattened array.
  std::vector<StencilPoint> points;
  for (int v = 0; v < n; ++v) {
    const int row = (v - n / 2 + n) % n;
    for (int u = 0; u < n; ++u)
      if (marked[static_cast<size_t>(row) * n + (n - 1 - u)]) points.push_back({u, v});
  }
  return points;
}

int32_t screen_index(int n, ExtrusionDirection direction, int u, int v) {
  switch (direction) {
    case ExtrusionDirection::plus_x: return v * n + u;
    case ExtrusionDirection::minus_x: return (n - 1 - v) * n + (n - 1 - u);
    case ExtrusionDirection::plus_y: return u * n + v;
    case ExtrusionDirection::minus_y: return (n - 1 - u) * n + (n - 1 - v);
  }
  fail("internal: unknown extrusion direction");
}

ExtrusionOperator make_extrusion_operator(int n, double L0_px) {
  STREHL_REQUIRE(L0_px > 0, "extrusion operator needs L0 > 0 px (got ", L0_px, ")");
  using Matrix = Eigen::MatrixXd;
  ExtrusionOperator op;
  op.n = n;
  op.L0_px = L0_px;
  op.stencil = extrusion_stencil(n);
  op.reference = {n - 1, 0};
  const int s = op.stencil_size();

  // Every pair of points involved is (du, dv) apart with |du| <= n, |dv| < n: tabulate D once.
  const int du_count = n + 1;
  std::vector<double> table(static_cast<size_t>(du_count) * n);
#pragma omp parallel for schedule(dynamic, 16)
  for (int du = 0; du < du_count; ++du)
    for (int dv = 0; dv < n; ++dv) table[size_t(du) * n + dv] = von_karman_structure_function(std::hypot(du, dv), 1.0, L0_px);
  auto structure = [&](StencilPoint a, StencilPoint b) { return table[size_t(std::abs(a.u - b.u)) * n + std::abs(a.v - b.v)]; };
  auto new_point = [n](int j) { return StencilPoint{n, j}; };

  std::vector<double> z_to_ref(s), x_to_ref(n);
  for (int k = 0; k < s; ++k) z_to_ref[k] = structure(op.stencil[k], op.reference);
  for (int j = 0; j < n; ++j) x_to_ref[j] = structure(new_point(j), op.reference);

  // Covariances relative to the reference pixel, C(a, b) = (D(a - ref) + D(b - ref) - D(a - b)) / 2:
  // well defined for Kolmogorov-like fields, which have a structure function but no finite variance.
  Matrix czz(s, s), cxz(n, s), cxx(n, n);
#pragma omp parallel for schedule(static)
  for (int k = 0; k < s; ++k) {
    for (int i = 0; i < s; ++i) czz(i, k) = 0.5 * (z_to_ref[i] + z_to_ref[k] - structure(op.stencil[i], op.stencil[k]));
    for (int j = 0; j < n; ++j) cxz(j, k) = 0.5 * (x_to_ref[j] + z_to_ref[k] - structure(new_point(j), op.stencil[k]));
  }
  for (int l = 0; l < n; ++l)
    for (int j = 0; j < n; ++j) cxx(j, l) = 0.5 * (x_to_ref[j] + x_to_ref[l] - structure(new_point(j), new_point(l)));

  // Czz is singular (the reference row and column are zero): pseudo-inverse without the eigenvalue of
  // smallest magnitude, as iterkolmo zeroes its smallest singular value.
  Eigen::SelfAdjointEigenSolver<Matrix> zz(czz);
  STREHL_REQUIRE(zz.info() == Eigen::Success, "extrusion operator: eigen-decomposition of Czz failed (n = ", n, ")");
  Eigen::VectorXd inverse = zz.eigenvalues();
  Eigen::Index dropped = 0;
  inverse.cwiseAbs().minCoeff(&dropped);
  for (Eigen::Index i = 0; i < inverse.size(); ++i) inverse[i] = i == dropped ? 0.0 : 1.0 / inverse[i];
  const Matrix& vectors = zz.eigenvectors();
  Matrix a = (cxz * vectors) * inverse.asDiagonal() * vectors.transpose();

  Matrix bbt = cxx - a * cxz.transpose();
  bbt = 0.5 * (bbt + bbt.transpose()).eval();
  Eigen::SelfAdjointEigenSolver<Matrix> bb(bbt);
  STREHL_REQUIRE(bb.info() == Eigen::Success, "extrusion operator: eigen-decomposition of B B^T failed (n = ", n, ")");
  Matrix b = bb.eigenvectors() * bb.eigenvalues().cwiseMax(0.0).cwiseSqrt().asDiagonal();

  op.ab.resize(static_cast<size_t>(n) * (s + n));
  for (int k = 0; k < s; ++k)
    for (int j = 0; j < n; ++j) op.ab[size_t(k) * n + j] = static_cast<float>(a(j, k));
  for (int l = 0; l < n; ++l)
    for (int j = 0; j < n; ++j) op.ab[size_t(s + l) * n + j] = static_cast<float>(b(j, l));
  return op;
}

std::shared_ptr<const ExtrusionOperator> shared_extrusion_operator(int n, double L0_px) {
  static std::mutex mutex;
  static std::map<std::pair<int, double>, std::shared_ptr<const ExtrusionOperator>> cache;
  std::lock_guard<std::mutex> lock(mutex);
  auto& entry = cache[{n, L0_px}];
  if (!entry) entry = std::make_shared<const ExtrusionOperator>(make_extrusion_operator(n, L0_px));
  return entry;
}

}  // namespace strehl
