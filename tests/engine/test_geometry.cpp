#include "engine/geometry.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <numbers>
#include <random>
#include <string>
#include <vector>

namespace taplab::engine {

// Internal antiderivatives of engine/geometry.cpp, exposed there for these tests only.
namespace geometry_detail {
double segment_antiderivative(double r, double a, double z);
double quadrant_antiderivative(double r, double a, double b, double z);
}  // namespace geometry_detail

namespace {

constexpr double kPi = std::numbers::pi;

double ball_volume(double r) { return 4.0 / 3.0 * kPi * r * r * r; }

// ---------------------------------------------------------------------------------------------
// Independent reference: the exact area of a disk cut by a rectangle, integrated over z with
// tanh-sinh quadrature between all points where that area is not smooth.

// Area of {x^2 + y^2 < rho^2, x1 < x < x2, y1 < y < y2}, by integrating the chord length over x
// piecewise: between breakpoints the chord ends are each either the circle or a rectangle side.
double disk_rect_area(double rho, double x1, double x2, double y1, double y2) {
  if (!(rho > 0.0)) return 0.0;
  const double xa = std::max(x1, -rho), xb = std::min(x2, rho);
  if (!(xb > xa) || !(y2 > y1)) return 0.0;
  const double rho2 = rho * rho;
  const auto w = [&](double x) { return std::sqrt(std::max(0.0, rho2 - x * x)); };
  const auto W = [&](double x) {  // antiderivative of w
    return 0.5 * (x * w(x) + rho2 * std::asin(std::clamp(x / rho, -1.0, 1.0)));
  };
  std::array<double, 6> pts{};
  int n = 0;
  const auto insert = [&](double x) {  // keep pts sorted
    int k = n++;
    for (; k > 0 && pts[k - 1] > x; --k) pts[k] = pts[k - 1];
    pts[k] = x;
  };
  insert(xa);
  for (double y : {y1, y2}) {
    const double ay = std::abs(y);
    if (ay < rho) {
      const double xs = std::sqrt(std::max(0.0, (rho - ay) * (rho + ay)));
      for (double x : {-xs, xs})
        if (x > xa && x < xb) insert(x);
    }
  }
  insert(xb);
  double area = 0.0;
  for (int k = 0; k + 1 < n; ++k) {
    const double p = pts[k], q = pts[k + 1];
    if (!(q > p)) continue;
    // Which end is the circle is decided inside the piece (not at its midpoint, where a
    // circle tangent to a side would be ambiguous; a tangent circle is on the inner side).
    const double wm = w(p + 0.382 * (q - p));
    const bool top_circle = wm <= y2, bottom_circle = -wm >= y1;
    const double top = top_circle ? wm : y2, bottom = bottom_circle ? -wm : y1;
    if (!(top > bottom)) continue;
    double v = 0.0;
    v += top_circle ? W(q) - W(p) : y2 * (q - p);
    v -= bottom_circle ? -(W(q) - W(p)) : y1 * (q - p);
    area += v;
  }
  return area;
}

struct TanhSinh {
  std::vector<double> d, wt;  // node distance from the nearer end (on [-1, 1]), weight * step
  double centre_w = 0.0;
  explicit TanhSinh(double step, double tmax = 3.2) {
    centre_w = step * kPi / 2.0;
    for (double t = step; t <= tmax; t += step) {
      const double u = kPi / 2.0 * std::sinh(t);
      d.push_back(2.0 / (std::exp(2.0 * u) + 1.0));  // 1 - tanh(u), without cancellation
      const double cu = std::cosh(u);
      wt.push_back(step * kPi / 2.0 * std::cosh(t) / (cu * cu));
    }
  }
  template <class F>
  double integrate(F&& f, double p, double q) const {
    const double half = 0.5 * (q - p);
    double s = centre_w * f(0.5 * (p + q));
    for (std::size_t k = 0; k < d.size(); ++k)
      s += wt[k] * (f(p + half * d[k]) + f(q - half * d[k]));
    return half * s;
  }
};

double box_reference(const Vec3& c, double r, const Vec3& lo, const Vec3& hi,
                     const TanhSinh& quad) {
  const double x1 = lo.x - c.x, x2 = hi.x - c.x, y1 = lo.y - c.y, y2 = hi.y - c.y;
  const double za = std::max(lo.z - c.z, -r), zb = std::min(hi.z - c.z, r);
  if (!(zb > za)) return 0.0;
  std::vector<double> pts{za, zb, 0.0};
  const auto add_distance = [&](double dist2) {
    if (dist2 < r * r) {
      const double z = std::sqrt(r * r - dist2);
      pts.push_back(z);
      pts.push_back(-z);
    }
  };
  for (double x : {x1, x2}) add_distance(x * x);
  for (double y : {y1, y2}) add_distance(y * y);
  for (double x : {x1, x2})
    for (double y : {y1, y2}) add_distance(x * x + y * y);
  std::sort(pts.begin(), pts.end());
  const auto area = [&](double z) {
    return disk_rect_area(std::sqrt(std::max(0.0, r * r - z * z)), x1, x2, y1, y2);
  };
  double v = 0.0;
  for (std::size_t k = 0; k + 1 < pts.size(); ++k) {
    const double p = std::max(pts[k], za), q = std::min(pts[k + 1], zb);
    if (q > p) v += quad.integrate(area, p, q);
  }
  return v;
}

// ---------------------------------------------------------------------------------------------
// Random configurations.

struct Config {
  Vec3 c;
  double r;
  Vec3 lo, hi;
};

double& comp(Vec3& v, int i) { return i == 0 ? v.x : (i == 1 ? v.y : v.z); }
double comp(const Vec3& v, int i) { return i == 0 ? v.x : (i == 1 ? v.y : v.z); }

// Boxes with all sides >= 2r, each axis independently uncut, cut by its lower face, cut by its
// upper face, or placed at random (possibly missing the sphere).
Config wide_config(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> U(0.0, 1.0);
  const auto offset = [&]() {  // face position relative to the centre, in units of r
    const double special[] = {-1.0, -0.5, 0.0, 0.5, 1.0};
    if (U(rng) < 0.1) return special[std::size_t(U(rng) * 5.0) % 5];
    return 2.0 * U(rng) - 1.0;
  };
  Config k;
  k.r = 0.2 + 4.8 * U(rng);
  for (int i = 0; i < 3; ++i) {
    const double c = 20.0 * U(rng) - 10.0, r = k.r;
    double l = 0, u = 0;
    switch (int(U(rng) * 4.0)) {
      case 0:
        l = c - r - 2.0 * r * U(rng);
        u = c + r + 2.0 * r * U(rng);
        break;
      case 1:
        l = c + r * offset();
        u = l + 2.0 * r + 3.0 * r * U(rng);
        break;
      case 2:
        u = c + r * offset();
        l = u - 2.0 * r - 3.0 * r * U(rng);
        break;
      default:
        l = c + r * (6.0 * U(rng) - 3.5);
        u = l + 2.0 * r + 3.0 * r * U(rng);
        break;
    }
    comp(k.c, i) = c;
    comp(k.lo, i) = l;
    comp(k.hi, i) = u;
  }
  return k;
}

// Boxes with arbitrary sides, often shorter than 2r (both faces of an axis cut the sphere).
Config narrow_config(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> U(0.0, 1.0);
  Config k;
  k.r = 0.2 + 4.8 * U(rng);
  for (int i = 0; i < 3; ++i) {
    const double c = 20.0 * U(rng) - 10.0;
    const double side = k.r * (U(rng) < 0.6 ? 0.01 + 1.99 * U(rng) : 2.0 + 2.0 * U(rng));
    const double l = c + k.r * (3.0 * U(rng) - 1.5) - 0.5 * side;
    comp(k.c, i) = c;
    comp(k.lo, i) = l;
    comp(k.hi, i) = l + side;
  }
  return k;
}

std::string describe(const Config& k) {
  char buf[400];
  std::snprintf(buf, sizeof buf,
                "c={%.17g,%.17g,%.17g} r=%.17g lo={%.17g,%.17g,%.17g} hi={%.17g,%.17g,%.17g}",
                k.c.x, k.c.y, k.c.z, k.r, k.lo.x, k.lo.y, k.lo.z, k.hi.x, k.hi.y, k.hi.z);
  return buf;
}

double volume(const Config& k) { return sphere_box_volume(k.c, k.r, k.lo, k.hi); }

// ---------------------------------------------------------------------------------------------
// The derivation: E, J_a, K_a as written in the header comment of engine/geometry.cpp.

double E_ref(double R, double z) { return R * R * z - z * z * z / 3.0; }

// s = sqrt(alpha^2 - z^2) may be passed explicitly: at the ends z = +-alpha it is 0, while
// computing it from a rounded alpha gives O(sqrt(eps)) and an O(sqrt(eps)) error.
double J_ref(double R, double a, double z, double s = -1.0) {
  const double alpha2 = R * R - a * a, alpha = std::sqrt(alpha2);
  if (s < 0.0) s = std::sqrt(std::max(0.0, alpha2 - z * z));
  return 0.5 * (z * s + alpha2 * std::asin(std::clamp(z / alpha, -1.0, 1.0)));
}
// asin(a/rho) is evaluated as atan2(a, s) (rho^2 = a^2 + s^2): the same angle, but without the
// O(sqrt(eps)) error of asin(a/rho) near rho = a where a/rho rounds to 1 - eps.
double K_ref(double R, double a, double z, double s = -1.0) {
  const double alpha2 = R * R - a * a, alpha = std::sqrt(alpha2);
  if (s < 0.0) s = std::sqrt(std::max(0.0, alpha2 - z * z));
  const double as = std::asin(std::clamp(z / alpha, -1.0, 1.0));
  return E_ref(R, z) * std::atan2(a, s) -
         a * ((alpha2 * as - z * s) / 6.0 - (2.0 * R * R / 3.0) * as) -
         (2.0 * R * R * R / 3.0) * std::atan2(a * z, R * s);
}

double central_difference(auto&& f, double z, double step) {
  return (f(z + step) - f(z - step)) / (2.0 * step);
}

// Five-point stencil, O(step^4).
double derivative5(auto&& f, double z, double step) {
  return (8.0 * (f(z + step) - f(z - step)) - (f(z + 2.0 * step) - f(z - 2.0 * step))) /
         (12.0 * step);
}

// ===========================================================================================

TEST(SphereSlabVolume, AnalyticValues) {
  const double r = 0.75, zc = 2.5, V = ball_volume(r);
  EXPECT_NEAR(sphere_slab_volume(zc, r, -100.0, 100.0), V, 1e-15 * V);
  EXPECT_NEAR(sphere_slab_volume(zc, r, zc, 100.0), V / 2, 1e-15 * V);
  EXPECT_NEAR(sphere_slab_volume(zc, r, -100.0, zc), V / 2, 1e-15 * V);
  EXPECT_EQ(sphere_slab_volume(zc, r, zc + r, 100.0), 0.0);
  EXPECT_EQ(sphere_slab_volume(zc, r, -100.0, zc - r), 0.0);
  EXPECT_EQ(sphere_slab_volume(zc, r, 1.0, 1.0), 0.0);
  EXPECT_EQ(sphere_slab_volume(zc, r, 2.7, 2.6), 0.0);  // lo > hi: never negative
  for (double h : {0.0, 0.1, 0.3, 0.75, 1.2, 1.5}) {
    const double cap = kPi * h * h * (3.0 * r - h) / 3.0;
    EXPECT_NEAR(sphere_slab_volume(zc, r, zc + r - h, 7.0), cap, 1e-15 * V) << h;
    EXPECT_NEAR(sphere_slab_volume(zc, r, -7.0, zc - r + h), cap, 1e-15 * V) << h;
  }
  for (double t : {0.01, 0.2, 0.5, 0.75}) {  // symmetric slab |z - zc| < t
    const double v = kPi * (2.0 * r * r * t - 2.0 * t * t * t / 3.0);
    EXPECT_NEAR(sphere_slab_volume(zc, r, zc - t, zc + t), v, 1e-14 * V) << t;
  }
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> U(1.0, 4.0);
  for (int n = 0; n < 1000; ++n) {  // additivity
    double p[3] = {U(rng), U(rng), U(rng)};
    std::sort(p, p + 3);
    EXPECT_NEAR(sphere_slab_volume(zc, r, p[0], p[1]) + sphere_slab_volume(zc, r, p[1], p[2]),
                sphere_slab_volume(zc, r, p[0], p[2]), 1e-14 * V);
  }
}

TEST(SphereSlabVolume, MatchesBoxWithWideSides) {
  std::mt19937_64 rng(12);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  for (int n = 0; n < 2000; ++n) {
    const double r = 0.1 + 3.0 * U(rng), zc = 10.0 * U(rng) - 5.0;
    const double lo = zc + r * (3.0 * U(rng) - 2.0), hi = lo + r * 2.5 * U(rng);
    const double slab = sphere_slab_volume(zc, r, lo, hi);
    const double box = sphere_box_volume({1.0, -2.0, zc}, r, {-100, -100, lo}, {100, 100, hi});
    EXPECT_NEAR(slab, box, 1e-13 * ball_volume(r));
  }
}

TEST(SphereBoxVolume, InsideOutsideAndEmpty) {
  EXPECT_DOUBLE_EQ(sphere_box_volume({0, 0, 0}, 1.0, {-5e8, -5e8, -5e8}, {5e8, 5e8, 5e8}),
                   4.0 / 3.0 * kPi);
  EXPECT_DOUBLE_EQ(sphere_box_volume({3, -2, 7}, 1.0, {-1e9, -1e9, -1e9}, {1e9, 1e9, 1e9}),
                   4.0 / 3.0 * kPi);
  const Vec3 lo{0, 0, 0}, hi{4, 4, 4};
  EXPECT_DOUBLE_EQ(sphere_box_volume({2, 2, 2}, 1.0, lo, hi), 4.0 / 3.0 * kPi);
  EXPECT_DOUBLE_EQ(sphere_box_volume({1, 1, 1}, 1.0, lo, hi), 4.0 / 3.0 * kPi);  // touching
  EXPECT_EQ(sphere_box_volume({-1, 2, 2}, 1.0, lo, hi), 0.0);                     // touching
  EXPECT_EQ(sphere_box_volume({2, 5, 2}, 1.0, lo, hi), 0.0);
  EXPECT_EQ(sphere_box_volume({2, 2, 9}, 1.0, lo, hi), 0.0);
  EXPECT_EQ(sphere_box_volume({-0.8, 4.8, -0.8}, 1.0, lo, hi), 0.0);  // near a corner, outside
  EXPECT_EQ(sphere_box_volume({2, 2, 2}, 1.0, {1, 1, 1}, {1, 3, 3}), 0.0);  // zero thickness
  EXPECT_EQ(sphere_box_volume({2, 2, 2}, 1.0, {1, 3, 1}, {3, 1, 3}), 0.0);  // inverted
  EXPECT_EQ(sphere_box_volume({2, 2, 2}, 0.0, lo, hi), 0.0);
}

TEST(SphereBoxVolume, CentredOnFaceEdgeCorner) {
  const double r = 0.7, L = 3.0 * r, V = ball_volume(r);
  const Vec3 lo{1.0, -2.0, 0.5}, hi = lo + Vec3{L, L, L};
  const double pos[3] = {0.0, 0.5, 1.0};  // lo face, middle, hi face (in units of L)
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) {
        const Vec3 c = lo + Vec3{pos[i] * L, pos[j] * L, pos[k] * L};
        const int on_faces = (i != 1) + (j != 1) + (k != 1);
        const double expected = V / double(1 << on_faces);
        EXPECT_NEAR(sphere_box_volume(c, r, lo, hi), expected, 1e-14 * V)
            << i << j << k;
      }
}

TEST(SphereBoxVolume, SingleFaceIsACap) {
  const double r = 1.3, V = ball_volume(r);
  for (double a : {-1.2, -0.6, 0.0, 0.4, 1.1}) {
    const double h = r - a, cap = kPi * h * h * (3.0 * r - h) / 3.0;
    EXPECT_NEAR(sphere_box_volume({0, 0, 0}, r, {a, -5, -5}, {5, 5, 5}), cap, 1e-15 * V);
    EXPECT_NEAR(sphere_box_volume({0, 0, 0}, r, {-5, -5, -5}, {5, -a, 5}), cap, 1e-15 * V);
    EXPECT_NEAR(sphere_box_volume({0, 0, 0}, r, {-5, -5, a}, {5, 5, 5}), cap, 1e-15 * V);
  }
}

TEST(SphereBoxVolume, OctantsSumToSphere) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  const double big = 1e9;
  for (int n = 0; n < 3000; ++n) {
    const double r = 0.5 + 0.4 * U(rng);
    const Vec3 c{5.0 * U(rng), 5.0 * U(rng), 5.0 * U(rng)};
    const Vec3 p = c + 1.2 * r * Vec3{U(rng), U(rng), U(rng)};
    double sum = 0.0;
    for (int o = 0; o < 8; ++o) {
      Vec3 lo = p, hi = p;
      (o & 1 ? hi.x : lo.x) += (o & 1 ? big : -big);
      (o & 2 ? hi.y : lo.y) += (o & 2 ? big : -big);
      (o & 4 ? hi.z : lo.z) += (o & 4 ? big : -big);
      const double v = sphere_box_volume(c, r, lo, hi);
      EXPECT_GE(v, 0.0);
      sum += v;
    }
    EXPECT_NEAR(sum, ball_volume(r), 1e-13 * ball_volume(r)) << n;
  }
}

// Sum over an nx x ny x nz grid of adjacent boxes (grid lines per axis) covering the sphere.
double grid_sum(const Vec3& c, double r, const std::array<std::vector<double>, 3>& g) {
  double sum = 0.0;
  for (std::size_t i = 0; i + 1 < g[0].size(); ++i)
    for (std::size_t j = 0; j + 1 < g[1].size(); ++j)
      for (std::size_t k = 0; k + 1 < g[2].size(); ++k) {
        const double v = sphere_box_volume(c, r, {g[0][i], g[1][j], g[2][k]},
                                           {g[0][i + 1], g[1][j + 1], g[2][k + 1]});
        EXPECT_GE(v, 0.0);
        sum += v;
      }
  return sum;
}

TEST(SphereBoxVolume, GridOfWideBoxesSumsToSphere) {
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  for (int n = 0; n < 5000; ++n) {
    const double r = 0.1 + 2.0 * U(rng);
    std::array<std::vector<double>, 3> g;
    Vec3 c;
    for (int a = 0; a < 3; ++a) {
      double x = 10.0 * U(rng) - 5.0;
      for (int m = 0; m < 4; ++m) {
        g[a].push_back(x);
        x += r * (U(rng) < 0.2 ? 2.0 : 2.0 + 3.0 * U(rng));  // sides >= 2r
      }
      comp(c, a) = g[a][1] + (g[a][2] - g[a][1]) * (U(rng) < 0.1 ? 0.5 : U(rng));
    }
    EXPECT_NEAR(grid_sum(c, r, g), ball_volume(r), 1e-13 * ball_volume(r)) << n;
  }
}

TEST(SphereBoxVolume, GridOfNarrowBoxesSumsToSphere) {
  // Sides shorter than 2r: both faces of an axis cut the sphere (inclusion-exclusion).
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  for (int n = 0; n < 300; ++n) {
    const double r = 0.1 + 2.0 * U(rng);
    Vec3 c{10.0 * U(rng) - 5.0, 10.0 * U(rng) - 5.0, 10.0 * U(rng) - 5.0};
    std::array<std::vector<double>, 3> g;
    for (int a = 0; a < 3; ++a) {
      double x = comp(c, a) - r - r * U(rng);
      g[a].push_back(x);
      while (x < comp(c, a) + r) {
        x += r * (0.05 + 1.2 * U(rng));
        g[a].push_back(x);
      }
    }
    EXPECT_NEAR(grid_sum(c, r, g), ball_volume(r), 1e-12 * ball_volume(r)) << n;
  }
}

TEST(SphereBoxVolume, MatchesNumericalReferenceWideBoxes) {
  const TanhSinh quad(1.0 / 16.0);
  std::mt19937_64 rng(6);
  double worst = 0.0;
  for (int n = 0; n < 10000; ++n) {
    const Config k = wide_config(rng);
    const double v = volume(k), ref = box_reference(k.c, k.r, k.lo, k.hi, quad);
    const double err = std::abs(v - ref) / ball_volume(k.r);
    worst = std::max(worst, err);
    ASSERT_LE(err, 1e-12) << describe(k) << " v=" << v << " ref=" << ref;
  }
  RecordProperty("worst_relative_error", std::to_string(worst));
}

TEST(SphereBoxVolume, MatchesNumericalReferenceNarrowBoxes) {
  const TanhSinh quad(1.0 / 16.0);
  std::mt19937_64 rng(7);
  for (int n = 0; n < 3000; ++n) {
    const Config k = narrow_config(rng);
    const double v = volume(k), ref = box_reference(k.c, k.r, k.lo, k.hi, quad);
    ASSERT_NEAR(v, ref, 1e-12 * ball_volume(k.r)) << describe(k);
  }
}

TEST(SphereBoxVolume, TranslationReflectionPermutation) {
  std::mt19937_64 rng(8);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  for (int n = 0; n < 4000; ++n) {
    const Config k = n % 2 ? wide_config(rng) : narrow_config(rng);
    const double v = volume(k), tol = 1e-12 * ball_volume(k.r);
    const Vec3 t{3.0 * U(rng), 3.0 * U(rng), 3.0 * U(rng)};
    EXPECT_NEAR(sphere_box_volume(k.c + t, k.r, k.lo + t, k.hi + t), v, tol);
    for (int i = 0; i < 3; ++i) {  // reflect axis i
      Config m = k;
      comp(m.c, i) = -comp(k.c, i);
      comp(m.lo, i) = -comp(k.hi, i);
      comp(m.hi, i) = -comp(k.lo, i);
      EXPECT_NEAR(volume(m), v, tol);
    }
    const auto perm = [](const Vec3& p, int s) {
      return s == 0 ? Vec3{p.y, p.z, p.x} : (s == 1 ? Vec3{p.z, p.x, p.y} : Vec3{p.y, p.x, p.z});
    };
    for (int s = 0; s < 3; ++s)
      EXPECT_NEAR(sphere_box_volume(perm(k.c, s), k.r, perm(k.lo, s), perm(k.hi, s)), v, tol);
  }
}

TEST(SphereBoxVolume, ScalesAsRCubed) {
  std::mt19937_64 rng(9);
  for (int n = 0; n < 2000; ++n) {
    const Config k = n % 2 ? wide_config(rng) : narrow_config(rng);
    const double v = volume(k);
    for (double s : {2.0, 1e-3, 37.0, 1e3}) {
      const double vs = sphere_box_volume(s * k.c, s * k.r, s * k.lo, s * k.hi);
      EXPECT_NEAR(vs, s * s * s * v, 1e-12 * s * s * s * ball_volume(k.r));
    }
  }
}

TEST(SphereBoxVolume, ContinuousAsTheSphereCrossesFaces) {
  // Move the sphere along lines through a box and check for jumps at every point where the
  // formula changes regime: first/last contact with a face, the centre on a face (complement
  // switch), equal distances to two faces (integration-axis switch), corner contact.
  std::mt19937_64 rng(10);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  const double r = 0.8, V = ball_volume(r);
  for (int line = 0; line < 200; ++line) {
    const bool narrow = line % 4 == 3;
    const Vec3 lo{0.0, 0.0, 0.0};
    const Vec3 hi = narrow ? Vec3{1.2, 3.0, 0.9} : Vec3{2.5, 3.0, 4.0};
    Vec3 dir{U(rng), U(rng), U(rng)};
    dir *= 1.0 / norm(dir);
    const Vec3 p0 = Vec3{1.0, 1.5, 2.0} + 0.8 * Vec3{U(rng), U(rng), U(rng)};
    const auto V_at = [&](double t) { return sphere_box_volume(p0 + t * dir, r, lo, hi); };
    // |dV/dt| <= sum over axes |dir_i| * (max cross-section, pi r^2) * 2 faces.
    const double L = 2.0 * kPi * r * r * (std::abs(dir.x) + std::abs(dir.y) + std::abs(dir.z));
    std::vector<double> crit;
    const double pc[3] = {p0.x, p0.y, p0.z}, dc[3] = {dir.x, dir.y, dir.z};
    const double los[3] = {lo.x, lo.y, lo.z}, his[3] = {hi.x, hi.y, hi.z};
    for (int i = 0; i < 3; ++i)
      for (double f : {los[i], his[i]})
        for (double off : {-r, 0.0, r}) crit.push_back((f + off - pc[i]) / dc[i]);
    for (int i = 0; i < 3; ++i)  // equal constraint values on two axes
      for (int j = i + 1; j < 3; ++j)
        for (double fi : {los[i], his[i]})
          for (double fj : {los[j], his[j]})
            for (double si : {-1.0, 1.0})
              for (double sj : {-1.0, 1.0}) {
                // si (fi - pi - t di) = sj (fj - pj - t dj)
                const double den = si * dc[i] - sj * dc[j];
                if (std::abs(den) > 1e-6)
                  crit.push_back((si * (fi - pc[i]) - sj * (fj - pc[j])) / den);
              }
    // coarse sweep
    double prev = V_at(-8.0);
    for (double t = -8.0 + 1e-3; t <= 8.0; t += 1e-3) {
      const double v = V_at(t);
      ASSERT_LE(std::abs(v - prev), L * 1e-3 + 1e-13 * V) << line << " t=" << t;
      prev = v;
    }
    for (double tc : crit) {
      if (!(std::abs(tc) < 8.0)) continue;
      for (double eps : {1e-5, 1e-8, 1e-11}) {
        const double dv = std::abs(V_at(tc + eps) - V_at(tc - eps));
        ASSERT_LE(dv, L * 2.0 * eps + 1e-13 * V) << line << " tc=" << tc << " eps=" << eps;
      }
    }
  }
}

TEST(SphereBoxVolume, FaceDerivativeIsTheCrossSection) {
  // d/dhi.z of the volume is the area of the disk-rectangle section at z = hi.z (and the same
  // for every face): checks the z-antiderivatives through the public function.
  std::mt19937_64 rng(13);
  int nonzero = 0;
  for (int n = 0; n < 3000; ++n) {
    const Config k = n % 3 == 2 ? narrow_config(rng) : wide_config(rng);
    const double r = k.r, step = 1e-5 * r;
    for (int axis = 0; axis < 3; ++axis) {
      for (int upper = 0; upper < 2; ++upper) {
        const int i = (axis + 1) % 3, j = (axis + 2) % 3;
        const auto V_face = [&](double f) {
          Config q = k;
          comp(upper ? q.hi : q.lo, axis) = f;
          return volume(q);
        };
        const double f0 = comp(upper ? k.hi : k.lo, axis);
        const double other = comp(upper ? k.lo : k.hi, axis);
        if (std::abs(f0 - other) < 3.0 * step) continue;
        const double z = f0 - comp(k.c, axis);
        if (std::abs(std::abs(z) - r) < 3.0 * step) continue;
        const double rho = std::sqrt(std::max(0.0, r * r - z * z));
        const double area =
            disk_rect_area(rho, comp(k.lo, i) - comp(k.c, i), comp(k.hi, i) - comp(k.c, i),
                           comp(k.lo, j) - comp(k.c, j), comp(k.hi, j) - comp(k.c, j));
        const double d = central_difference(V_face, f0, step) * (upper ? 1.0 : -1.0);
        EXPECT_NEAR(d, area, 2e-6 * r * r) << describe(k) << " axis " << axis << " upper "
                                           << upper;
        nonzero += area > 1e-3 * r * r;
      }
    }
  }
  EXPECT_GT(nonzero, 3000);
}

TEST(GeometryDerivation, AntiderivativesDifferentiateToTheirIntegrands) {
  std::mt19937_64 rng(14);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  int checked = 0, checked_q = 0;
  for (int n = 0; n < 20000; ++n) {
    const double R = 0.3 + 2.0 * U(rng);
    const double a = R * (U(rng) < 0.05 ? 0.0 : 0.999 * U(rng));
    const double b = R * (U(rng) < 0.05 ? 0.0 : 0.999 * U(rng));
    const double z = R * (2.0 * U(rng) - 1.0), step = 1e-5 * R, margin = 1e-3 * R;
    const double alpha = std::sqrt(R * R - a * a);
    const auto rho = [&](double zz) { return std::sqrt(std::max(0.0, R * R - zz * zz)); };
    // Away from the square-root end points |z| = alpha (where the integrands are not smooth).
    if (std::abs(z) < alpha - margin) {
      // The derivation's E, J_a, K_a.
      const double dE = derivative5([&](double t) { return E_ref(R, t); }, z, step);
      EXPECT_NEAR(dE, R * R - z * z, 1e-9 * R * R);
      const double dJ = derivative5([&](double t) { return J_ref(R, a, t); }, z, step);
      EXPECT_NEAR(dJ, std::sqrt(alpha * alpha - z * z), 1e-8 * R);
      const double dK = derivative5([&](double t) { return K_ref(R, a, t); }, z, step);
      EXPECT_NEAR(dK, (R * R - z * z) * std::asin(std::min(1.0, a / rho(z))), 1e-8 * R * R);
      // The engine's segment antiderivative is (pi/2) E - K_a - a J_a, and differentiates to
      // the segment area.
      EXPECT_NEAR(geometry_detail::segment_antiderivative(R, a, z),
                  kPi / 2.0 * E_ref(R, z) - K_ref(R, a, z) - a * J_ref(R, a, z),
                  1e-13 * R * R * R);
      const double dS = derivative5(
          [&](double t) { return geometry_detail::segment_antiderivative(R, a, t); }, z, step);
      EXPECT_NEAR(dS, disk_rect_area(rho(z), a, 10 * R, -10 * R, 10 * R), 1e-8 * R * R);
      ++checked;
    }
    const double h2 = R * R - a * a - b * b;
    if (h2 > 0.0 && std::abs(z) < std::sqrt(h2) - margin) {
      EXPECT_NEAR(geometry_detail::quadrant_antiderivative(R, a, b, z),
                  0.5 * (kPi / 2.0 * E_ref(R, z) - K_ref(R, a, z) - K_ref(R, b, z) -
                         a * J_ref(R, a, z) - b * J_ref(R, b, z)) +
                      a * b * z,
                  1e-13 * R * R * R);
      const double dQ = derivative5(
          [&](double t) { return geometry_detail::quadrant_antiderivative(R, a, b, t); }, z,
          step);
      EXPECT_NEAR(dQ, disk_rect_area(rho(z), a, 10 * R, b, 10 * R), 1e-8 * R * R);
      ++checked_q;
    }
  }
  EXPECT_GT(checked_q, 3000);
  EXPECT_GT(checked, 10000);
  // Ends: F_S(+-alpha) = +-cap/2 and the quadrant piece integrates to the edge volume.
  const double R = 1.0;
  for (double a : {0.0, 0.3, 0.9}) {
    const double h = R - a, cap = kPi * h * h * (3.0 * R - h) / 3.0;
    const double alpha = std::sqrt(R * R - a * a);
    EXPECT_NEAR(geometry_detail::segment_antiderivative(R, a, alpha), cap / 2.0, 1e-15);
    EXPECT_NEAR(kPi / 2.0 * E_ref(R, alpha) - K_ref(R, a, alpha, 0.0) - a * J_ref(R, a, alpha, 0.0),
                cap / 2.0, 1e-15);
  }
  EXPECT_NEAR(2.0 * geometry_detail::quadrant_antiderivative(R, 0.0, 0.0, R),
              ball_volume(R) / 4.0, 1e-15);
}

// The batch form the Phi_l refresh uses gives the single call's bits, in every case it sorts
// the spheres into (inside, outside, one face, edge, corner; cubes narrower than the sphere;
// degenerate inputs).
TEST(SphereCubeVolumes, SameBitsAsOneByOne) {
  std::mt19937_64 rng(7);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  for (const auto& [r, half] : std::vector<std::pair<double, double>>{
           {0.5, 1.5}, {0.5, 0.3}, {1.0, 1.0}, {2.3e-3, 7e-3}, {0.0, 1.5}, {0.5, 0.0}, {0.5, -1.0}}) {
    std::uniform_real_distribution<double> U(-(half + r) * 1.2 - 0.1, (half + r) * 1.2 + 0.1);
    std::vector<Vec3> c;
    for (int n = 0; n < 4000; ++n) c.push_back({U(rng), U(rng), U(rng)});
    // On faces, edges and corners exactly, touching from outside, and degenerate values.
    for (double a : {half - r, half + r, half, -half + r, -(half + r)})
      for (double b : {0.0, half, half - r, -half - r}) {
        c.push_back({a, b, 0.0});
        c.push_back({b, 0.0, a});
        c.push_back({a, a, b});
      }
    for (double bad : {nan, inf, -inf, 1e300, -1e300}) {
      c.push_back({bad, 0.0, 0.0});
      c.push_back({0.0, bad, 0.0});
      c.push_back({0.0, 0.0, bad});
    }
    std::vector<double> v(c.size() + 3, -1.0);
    sphere_cube_volumes(c, r, half, v);
    int zero = 0, whole = 0, other = 0;
    for (std::size_t e = 0; e < c.size(); ++e) {
      const double one = sphere_box_volume(c[e], r, Vec3{-half, -half, -half}, Vec3{half, half, half});
      ASSERT_EQ(std::memcmp(&one, &v[e], sizeof one), 0)
          << "r " << r << " half " << half << " c " << c[e].x << " " << c[e].y << " " << c[e].z
          << ": " << one << " vs " << v[e];
      (one == 0 ? zero : one == ball_volume(r) ? whole : other)++;
    }
    EXPECT_EQ(v[c.size()], -1.0);  // nothing written past the inputs
    if (r > 0 && half > r) {
      EXPECT_GT(zero * whole * other, 0) << "every kind of case was met";
    }
  }
  std::vector<double> none;
  sphere_cube_volumes({}, 0.5, 1.5, none);  // an empty batch
}

// Local packing fraction of a simple-cubic lattice of touching spheres (spacing 2r) in a cube
// of side 3 (2r): the indicator of the spheres is periodic with the lattice spacing along each
// axis and the cube spans three periods on each axis, so Phi = pi/6 wherever the cube sits.
double lattice_fraction(double r, const Vec3& centre) {
  const double a = 2.0 * r, half = 1.5 * a;
  const Vec3 lo = centre - Vec3{half, half, half}, hi = centre + Vec3{half, half, half};
  const auto range = [&](double lo_c, double hi_c) {
    return std::array<int, 2>{int(std::floor((lo_c - r) / a)) - 1,
                              int(std::ceil((hi_c + r) / a)) + 1};
  };
  const auto ix = range(lo.x, hi.x), iy = range(lo.y, hi.y), iz = range(lo.z, hi.z);
  double sum = 0.0;
  for (int i = ix[0]; i <= ix[1]; ++i)
    for (int j = iy[0]; j <= iy[1]; ++j)
      for (int k = iz[0]; k <= iz[1]; ++k)
        sum += sphere_box_volume(Vec3{i * a, j * a, k * a}, r, lo, hi);
  return sum / (27.0 * a * a * a);
}

TEST(LocalPackingFraction, SimpleCubicCentredOnASite) {
  for (double r : {0.5, 0.37, 1.0, 2.3e-3}) {
    const double a = 2.0 * r;
    EXPECT_NEAR(lattice_fraction(r, {0, 0, 0}), kPi / 6.0, 1e-13) << r;
    EXPECT_NEAR(lattice_fraction(r, {3 * a, -2 * a, 5 * a}), kPi / 6.0, 1e-13) << r;
  }
}

TEST(LocalPackingFraction, SimpleCubicCentredOnACellCorner) {
  // The cube faces pass through lattice sites: spheres are halved, quartered and cut in eight.
  for (double r : {0.5, 0.37, 1.0, 2.3e-3}) {
    EXPECT_NEAR(lattice_fraction(r, {r, r, r}), kPi / 6.0, 1e-13) << r;
    EXPECT_NEAR(lattice_fraction(r, {r, -r, 0.0}), kPi / 6.0, 1e-13) << r;  // an edge midpoint
    EXPECT_NEAR(lattice_fraction(r, {r, 0.0, 0.0}), kPi / 6.0, 1e-13) << r;  // a face centre
  }
}

TEST(LocalPackingFraction, SimpleCubicAnyOffset) {
  std::mt19937_64 rng(15);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  for (int n = 0; n < 500; ++n) {
    const double r = 0.5;
    EXPECT_NEAR(lattice_fraction(r, {2 * r * U(rng), 2 * r * U(rng), 2 * r * U(rng)}),
                kPi / 6.0, 1e-13)
        << n;
  }
}

}  // namespace
}  // namespace taplab::engine
