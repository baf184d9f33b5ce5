// The extrusion operator of an infinite phase screen (Fried & Clark 2008, Assemat et al. 2006, as
// COMPASS iterkolmo builds it): a logarithmic stencil of known pixels and the matrices A, B that give
// the next column x = A (z - z_ref) + B w + z_ref, w ~ N(0, 1). Host-side, double, built once per (n, L0).
#pragma once
#include <cstdint>
#include <memory>
#include <vector>

namespace strehl {

// Where the new line enters an n x n row-major screen ([y][x]) and which way the content moves.
// plus_x: content moves one pixel towards -x, the new column is x = n-1 (COMPASS extrude(1));
// minus_x: the 180-degree mirror (content towards +x, new column x = 0); plus_y / minus_y: the same
// for rows (the transposed stencil), new row y = n-1 / y = 0.
enum class ExtrusionDirection : int { plus_x = 0, minus_x = 1, plus_y = 2, minus_y = 3 };

struct StencilPoint {
  int u;  // along the extrusion: 0 .. n-1; the new column sits at u = n
  int v;  // across it: 0 .. n-1, also the index into the new column
};

// Operator in canonical coordinates (u, v), shared by all four directions.
struct ExtrusionOperator {
  int n = 0;            // screen side in px
  double L0_px = 0.0;   // outer scale in px (r0 = 1 px)
  std::vector<StencilPoint> stencil;
  StencilPoint reference{0, 0};  // z_ref: the corner (u = n-1, v = 0) of the full column, itself in the stencil
  // [A | B] as float, n x (stencil + n), column-major: A is n x stencil, B is n x n with B B^T = Cxx - A Cxz^T.
  std::vector<float> ab;
  int stencil_size() const { return static_cast<int>(stencil.size()); }
};

// The COMPASS stencil for an n x n screen: the full column next to the new one, columns at 2^j from
// it sampled every 2^(j+1) rows, and a few far single points (946 points for n = 468, 133 for n = 64).
std::vector<StencilPoint> extrusion_stencil(int n);

// Builds A and B (double precision, stored as float). n >= 8, even; L0_px > 0.
ExtrusionOperator make_extrusion_operator(int n, double L0_px);
// The same, memoised per (n, L0_px) for the life of the process (thread-safe): the n = 468 build is
// the slow part of constructing an Atmosphere.
std::shared_ptr<const ExtrusionOperator> shared_extrusion_operator(int n, double L0_px);

// Flat screen index y*n + x of canonical point (u, v) for one direction.
int32_t screen_index(int n, ExtrusionDirection direction, int u, int v);

}  // namespace strehl
