// Exact sphere-slab and sphere-box volumes.
//
// sphere_box_volume works in coordinates centred on the sphere (radius R). One axis is kept
// as an interval [z1, z2] and integrated over; along the other two the box is a product of
// half-space constraints "x > a" (a lower face at a, or an upper face at u reflected to
// a = -u), combined by inclusion-exclusion when both faces of an axis cut the sphere. A
// constraint with a < 0 is replaced by its complement, vol{x > a} = vol{} - vol{x > -a}, so
// the base pieces only ever see a, b >= 0:
//
//   N:  no constraint,  area pi rho^2,                           rho^2(z) = R^2 - z^2
//   S:  x > a,          area rho^2 acos(a/rho) - a sqrt(rho^2 - a^2),    |z| < alpha_a
//   Q:  x > a, y > b,   area 1/2 rho^2 (pi/2 - asin(a/rho) - asin(b/rho))
//                            - 1/2 a sqrt(rho^2 - a^2) - 1/2 b sqrt(rho^2 - b^2) + a b,
//                                                                  |z| < h
//
// with alpha_a^2 = R^2 - a^2 and h^2 = R^2 - a^2 - b^2. Their z-antiderivatives follow from
//   E(z)   = R^2 z - z^3/3,
//   J_a(z) = 1/2 (z s + alpha^2 asin(z/alpha)),                      s = sqrt(alpha^2 - z^2)
//   K_a(z) = int (R^2 - z^2) asin(a/rho) dz
//          = E asin(a/rho) - a [(alpha^2 asin(z/alpha) - z s)/6 - (2R^2/3) asin(z/alpha)]
//            - (2R^3/3) atan(a z / (R s)),
//   int S  = (pi/2) E - K_a - a J_a,
//   int Q  = 1/2 [(pi/2) E - K_a - K_b - a J_a - b J_b] + a b z.
// Everything is written in terms of (z, s) with atan2, using asin(a/rho) = atan2(a, s) and
// asin(z/alpha) = atan2(z, s) (rho^2 = a^2 + s^2, alpha^2 = z^2 + s^2), which collapses to
//   F_S(z, s) = E atan2(s, a) - (a/3)(alpha^2 + 2R^2) atan2(z, s) - (2/3) a z s
//               + (2R^3/3) atan2(a z, R s).
// At the ends z = +-alpha (s = 0) F_S is exactly +-1/2 of the cap {x > a}; at z = +-h (where
// s_a = b, s_b = a) F_Q is the closed form quadrant_end below. F_S is insensitive to round-off
// in s to first order (dF_S/ds = 2 a R^2 z s^2 / (3 alpha^2 rho^2)), so s is taken as
// sqrt(max(0, alpha^2 - z^2)) without further care.

#include "engine/geometry.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numbers>
#include <vector>

namespace taplab::engine {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kHalfPi = 0.5 * std::numbers::pi;

// Volume of the part x > a of a ball of radius r, for -r <= a <= r (a cap of height r - a).
inline double cap_above(double r, double a) {
  const double h = r - a;
  return kPi * h * h * (3.0 * r - h) / 3.0;
}

struct Ball {
  double r, r2, r3;
  explicit Ball(double radius) : r(radius), r2(radius * radius), r3(radius * radius * radius) {}
};

// E(z) = R^2 z - z^3/3, the antiderivative of rho^2.
inline double E(const Ball& B, double z) { return z * (B.r2 - z * z / 3.0); }

// F_S at an interior point, |z| < alpha, s = sqrt(alpha^2 - z^2) > 0; 0 <= a < R.
inline double segment_F(const Ball& B, double a, double alpha2, double z, double s) {
  return E(B, z) * std::atan2(s, a) - (a / 3.0) * (alpha2 + 2.0 * B.r2) * std::atan2(z, s) -
         (2.0 / 3.0) * a * z * s + (2.0 / 3.0) * B.r3 * std::atan2(a * z, B.r * s);
}

// int_{z1}^{z2} S_a dz for 0 <= a < R and -R <= z1 <= z2 <= R.
double segment_integral(const Ball& B, double a, double z1, double z2) {
  const double alpha2 = B.r2 - a * a;
  const double alpha = std::sqrt(alpha2);
  if (z2 <= -alpha || z1 >= alpha) return 0.0;
  const double half_cap = 0.5 * cap_above(B.r, a);
  const double f2 =
      z2 >= alpha ? half_cap
                  : segment_F(B, a, alpha2, z2, std::sqrt(std::max(0.0, alpha2 - z2 * z2)));
  const double f1 =
      z1 <= -alpha ? -half_cap
                   : segment_F(B, a, alpha2, z1, std::sqrt(std::max(0.0, alpha2 - z1 * z1)));
  return f2 - f1;
}

// F_Q at z = h (F_Q is odd, so -this at z = -h); a, b >= 0, h > 0.
inline double quadrant_end(const Ball& B, double a, double b, double h) {
  const double a2 = a * a, b2 = b * b;
  return -(a / 6.0) * (3.0 * B.r2 - a2) * std::atan2(h, b) -
         (b / 6.0) * (3.0 * B.r2 - b2) * std::atan2(h, a) + a * b * h / 3.0 +
         (B.r3 / 3.0) * std::atan2(h * B.r, a * b);
}

// F_Q at an interior point |z| < h; the two pairs of arctangents that admit it are merged by
// the addition theorem (both merged denominators are positive for |z| < h).
inline double quadrant_F(const Ball& B, double a, double b, double z) {
  const double alpha_a2 = B.r2 - a * a, alpha_b2 = B.r2 - b * b;
  const double sa = std::sqrt(std::max(0.0, alpha_a2 - z * z));
  const double sb = std::sqrt(std::max(0.0, alpha_b2 - z * z));
  const double cross = a * sb + b * sa;
  // atan2(sa, a) + atan2(sb, b) - pi/2
  const double t_e = std::atan2(sa * sb - a * b, cross);
  // atan2(a z, R sa) + atan2(b z, R sb)
  const double t_r = std::atan2(B.r * z * cross, B.r2 * sa * sb - a * b * z * z);
  return 0.5 * E(B, z) * t_e - (a / 6.0) * (alpha_a2 + 2.0 * B.r2) * std::atan2(z, sa) -
         (b / 6.0) * (alpha_b2 + 2.0 * B.r2) * std::atan2(z, sb) -
         (z / 3.0) * (a * sa + b * sb) + (B.r3 / 3.0) * t_r + a * b * z;
}

// int_{z1}^{z2} Q_{a,b} dz for a, b >= 0 and -R <= z1 <= z2 <= R.
double quadrant_integral(const Ball& B, double a, double b, double z1, double z2) {
  const double h2 = B.r2 - a * a - b * b;
  if (!(h2 > 0.0)) return 0.0;
  const double h = std::sqrt(h2);
  if (z2 <= -h || z1 >= h) return 0.0;
  const bool clip1 = z1 <= -h, clip2 = z2 >= h;
  if (clip1 && clip2) return 2.0 * quadrant_end(B, a, b, h);
  const double end = clip1 || clip2 ? quadrant_end(B, a, b, h) : 0.0;
  const double f2 = clip2 ? end : quadrant_F(B, a, b, z2);
  const double f1 = clip1 ? -end : quadrant_F(B, a, b, z1);
  return f2 - f1;
}

// int_{z1}^{z2} pi rho^2 dz.
inline double disk_integral(const Ball& B, double z1, double z2) {
  return kPi * (E(B, z2) - E(B, z1));
}

// Volume of {x > a, y > b, z1 < z < z2} in the ball; a <= -R (or b <= -R) means no
// constraint on that axis, a >= R an empty set.
double piece(const Ball& B, double a, double b, double z1, double z2) {
  if (a >= B.r || b >= B.r) return 0.0;
  bool has_a = a > -B.r;
  const bool has_b = b > -B.r;
  if (!has_a && !has_b) return disk_integral(B, z1, z2);
  if (!has_a) {
    a = b;
    has_a = true;
  } else if (has_b) {
    if (a >= 0.0 && b >= 0.0) return quadrant_integral(B, a, b, z1, z2);
    if (a < 0.0 && b >= 0.0)
      return segment_integral(B, b, z1, z2) - quadrant_integral(B, -a, b, z1, z2);
    if (a >= 0.0 && b < 0.0)
      return segment_integral(B, a, z1, z2) - quadrant_integral(B, a, -b, z1, z2);
    return disk_integral(B, z1, z2) - segment_integral(B, -a, z1, z2) -
           segment_integral(B, -b, z1, z2) + quadrant_integral(B, -a, -b, z1, z2);
  }
  // a single constraint x > a
  if (a >= 0.0) return segment_integral(B, a, z1, z2);
  return disk_integral(B, z1, z2) - segment_integral(B, -a, z1, z2);
}

// Up to two signed half-space constraints "x > a" whose signed sum is the box interval along
// one axis; a = -R stands for "no constraint".
struct AxisTerms {
  double a[2];
  double sign[2];
  int n;
};

inline AxisTerms axis_terms(double r, double l, double u, bool cut_l, bool cut_u) {
  if (cut_l && cut_u) return {{l, u}, {1.0, -1.0}, 2};  // vol{x > l} - vol{x > u}
  if (cut_l) return {{l, 0.0}, {1.0, 0.0}, 1};
  if (cut_u) return {{-u, 0.0}, {1.0, 0.0}, 1};  // x < u  <->  -x > -u
  return {{-r, 0.0}, {1.0, 0.0}, 1};
}

double general_box(double r, const double l[3], const double u[3], const bool cut_l[3],
                   const bool cut_u[3]) {
  // The integration axis: one cut on both faces if there is one (the others then need
  // inclusion-exclusion less often), otherwise the cut axis whose constraint x > a has the
  // smallest a, i.e. the one that would need the complement rule most.
  int k = -1;
  double best = 0.0;
  for (int i = 0; i < 3; ++i) {
    if (cut_l[i] && cut_u[i]) {
      k = i;
      break;
    }
    if (!cut_l[i] && !cut_u[i]) continue;
    const double a = cut_l[i] ? l[i] : -u[i];
    if (k < 0 || a < best) {
      k = i;
      best = a;
    }
  }
  const int i = (k + 1) % 3, j = (k + 2) % 3;
  const Ball B(r);
  const double z1 = std::max(l[k], -r), z2 = std::min(u[k], r);
  const AxisTerms tx = axis_terms(r, l[i], u[i], cut_l[i], cut_u[i]);
  const AxisTerms ty = axis_terms(r, l[j], u[j], cut_l[j], cut_u[j]);
  double v = 0.0;
  for (int p = 0; p < tx.n; ++p)
    for (int q = 0; q < ty.n; ++q)
      v += tx.sign[p] * ty.sign[q] * piece(B, tx.a[p], ty.a[q], z1, z2);
  return std::max(v, 0.0);
}

}  // namespace

double sphere_slab_volume(double zc, double r, double lo, double hi) {
  if (!(r > 0.0) || !(hi > lo)) return 0.0;
  const double bottom = zc - r;
  const auto below = [&](double p) {
    const double h = std::clamp(p - bottom, 0.0, 2.0 * r);
    return kPi * h * h * (3.0 * r - h) / 3.0;
  };
  return std::max(below(hi) - below(lo), 0.0);
}

double sphere_box_volume(const Vec3& c, double r, const Vec3& lo, const Vec3& hi) {
  if (!(r > 0.0)) return 0.0;
  const double l[3] = {lo.x - c.x, lo.y - c.y, lo.z - c.z};
  const double u[3] = {hi.x - c.x, hi.y - c.y, hi.z - c.z};
  // Entirely beyond a face (or an empty box).
  if (l[0] >= r || l[1] >= r || l[2] >= r || u[0] <= -r || u[1] <= -r || u[2] <= -r ||
      !(u[0] > l[0]) || !(u[1] > l[1]) || !(u[2] > l[2]))
    return 0.0;
  const bool cut_l[3] = {l[0] > -r, l[1] > -r, l[2] > -r};
  const bool cut_u[3] = {u[0] < r, u[1] < r, u[2] < r};
  const int n = int(cut_l[0]) + int(cut_l[1]) + int(cut_l[2]) + int(cut_u[0]) +
                int(cut_u[1]) + int(cut_u[2]);
  if (n == 0) return (4.0 / 3.0) * kPi * r * r * r;
  if (n == 1) {
    // A single cap; most often a z face, but any axis is the same formula.
    if (cut_l[2]) return cap_above(r, l[2]);
    if (cut_u[2]) return cap_above(r, -u[2]);
    for (int i = 0; i < 2; ++i) {
      if (cut_l[i]) return cap_above(r, l[i]);
      if (cut_u[i]) return cap_above(r, -u[i]);
    }
  }
  return general_box(r, l, u, cut_l, cut_u);
}

void sphere_cube_volumes(std::span<const Vec3> c, double r, double half, std::span<double> v) {
  const std::size_t n = c.size();
  if (!(r > 0.0) || !(half > -half)) {  // the degenerate cases, as the single call has them
    for (std::size_t e = 0; e < n; ++e) v[e] = sphere_box_volume(c[e], r, Vec3{-half, -half, -half}, Vec3{half, half, half});
    return;
  }
  const double ball = (4.0 / 3.0) * kPi * r * r * r;
  // The general cases are collected here and done after the sweep (index, in order).
  thread_local std::vector<std::uint32_t> rest;
  rest.resize(n);
  std::size_t nrest = 0;
  for (std::size_t e = 0; e < n; ++e) {
    const double l[3] = {-half - c[e].x, -half - c[e].y, -half - c[e].z};
    const double u[3] = {half - c[e].x, half - c[e].y, half - c[e].z};
    // Bitwise operators and selects, not short circuits: no branch on the case.
    const bool out = (l[0] >= r) | (l[1] >= r) | (l[2] >= r) | (u[0] <= -r) | (u[1] <= -r) |
                     (u[2] <= -r) | !(u[0] > l[0]) | !(u[1] > l[1]) | !(u[2] > l[2]);
    const bool cl0 = l[0] > -r, cl1 = l[1] > -r, cl2 = l[2] > -r;
    const bool cu0 = u[0] < r, cu1 = u[1] < r, cu2 = u[2] < r;
    const int cuts = int(cl0) + int(cl1) + int(cl2) + int(cu0) + int(cu1) + int(cu2);
    // With one face cut, the cap beyond it (the face sphere_box_volume picks first: lower z,
    // upper z, lower x, upper x, lower y, upper y).
    double a = -u[1];
    a = cl1 ? l[1] : a;
    a = cu0 ? -u[0] : a;
    a = cl0 ? l[0] : a;
    a = cu2 ? -u[2] : a;
    a = cl2 ? l[2] : a;
    const double cap = cap_above(r, a);
    double ve = cuts == 0 ? ball : cap;
    ve = out ? 0.0 : ve;
    v[e] = ve;
    rest[nrest] = static_cast<std::uint32_t>(e);
    nrest += static_cast<std::size_t>(!out && cuts > 1);
  }
  for (std::size_t q = 0; q < nrest; ++q) {
    const std::size_t e = rest[q];
    const double l[3] = {-half - c[e].x, -half - c[e].y, -half - c[e].z};
    const double u[3] = {half - c[e].x, half - c[e].y, half - c[e].z};
    const bool cut_l[3] = {l[0] > -r, l[1] > -r, l[2] > -r};
    const bool cut_u[3] = {u[0] < r, u[1] < r, u[2] < r};
    v[e] = general_box(r, l, u, cut_l, cut_u);
  }
}

// Exposed for tests only (declared there, not in the header): the z-antiderivatives of the
// segment and quadrant cross-sections, with a, b >= 0, exactly as the volume code uses them.
namespace geometry_detail {

double segment_antiderivative(double r, double a, double z) {
  const Ball B(r);
  const double alpha2 = B.r2 - a * a, alpha = std::sqrt(alpha2);
  if (z >= alpha) return 0.5 * cap_above(r, a);
  if (z <= -alpha) return -0.5 * cap_above(r, a);
  return segment_F(B, a, alpha2, z, std::sqrt(std::max(0.0, alpha2 - z * z)));
}

double quadrant_antiderivative(double r, double a, double b, double z) {
  const Ball B(r);
  const double h = std::sqrt(B.r2 - a * a - b * b);
  if (z >= h) return quadrant_end(B, a, b, h);
  if (z <= -h) return -quadrant_end(B, a, b, h);
  return quadrant_F(B, a, b, z);
}

}  // namespace geometry_detail
}  // namespace taplab::engine
