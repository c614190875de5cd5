// Voronoi volumes against lattices (every cell known), the box-volume invariant, an independent
// Monte Carlo estimate of each cell, and the k-Gamma statistics of a sample with known shape.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <stdexcept>
#include <vector>

#include "engine/random.hpp"
#include "observables/voronoi.hpp"
#include "tests/observables/helpers.hpp"

using namespace taplab;
using namespace taplab::observables;
using engine::Vec3;

namespace {

double total(const std::vector<double>& v) { return std::accumulate(v.begin(), v.end(), 0.0); }

VoronoiOptions periodic_z(bool on = true) {
  VoronoiOptions o;
  o.periodic_z = on;
  return o;
}

VoronoiOptions margin(double m) {
  VoronoiOptions o;
  o.margin = m;
  return o;
}

}  // namespace

TEST(Voronoi, SimpleCubicLatticeBetweenWallsHasCubicCells) {
  const double a = 1.3;
  const int n = 5, layers = 6;  // walls at z = 0 and 6a lie half a spacing from the end layers
  const auto x = test::simple_cubic(n, layers, a);
  for (bool periodic : {false, true}) {
    const auto v = voronoi_volumes(x, n * a, 0.0, layers * a, periodic_z(periodic));
    ASSERT_EQ(v.size(), x.size());
    for (double c : v) ASSERT_NEAR(c / (a * a * a), 1.0, 1e-10) << "periodic_z " << periodic;
  }
}

TEST(Voronoi, FccOfTouchingSpheresInAPeriodicBoxHasCellsOfOneOverRootTwo) {
  const double d = 1.0, a = std::sqrt(2.0) * d;
  const int n = 3, cells_z = 3;
  const auto x = test::fcc(n, cells_z, d);
  const auto v = voronoi_volumes(x, n * a, 0.0, cells_z * a, periodic_z());
  for (double c : v) ASSERT_NEAR(c / (d * d * d / std::sqrt(2.0)), 1.0, 1e-10);
}

TEST(Voronoi, FccWithWallsThroughLatticePlanesHalvesTheWallCells) {
  // The (001) planes of fcc are mirror planes: walls through the bottom and top atomic layers
  // leave every cell exact, those of the grains on a wall cut in half.
  const double d = 1.0, a = std::sqrt(2.0) * d;
  const int n = 3, cells_z = 2;
  std::vector<Vec3> x = test::fcc(n, cells_z, d, 0.0);  // layers at z = 0, a/2, ..., a (cells_z - 1/2)
  const double top = cells_z * a;
  for (const auto& p : test::fcc(n, 1, d, 0.0))
    if (p.z == 0.0) x.push_back({p.x, p.y, top});  // the layer on the top wall
  const auto v = voronoi_volumes(x, n * a, 0.0, top);
  const double cell = d * d * d / std::sqrt(2.0);
  for (std::size_t i = 0; i < x.size(); ++i) {
    const bool on_wall = x[i].z == 0.0 || x[i].z == top;
    ASSERT_NEAR(v[i] / cell, on_wall ? 0.5 : 1.0, 1e-10) << "z " << x[i].z;
  }
  EXPECT_NEAR(total(v) / (n * a * n * a * top), 1.0, 1e-10);
}

TEST(Voronoi, CellsOfRandomPointsFillTheBox) {
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    engine::Random rng(seed);
    const double side = 6.0, z_lo = -0.5, z_hi = 7.5;
    auto x = test::uniform_points(600, side, z_lo, z_hi, rng);
    x[0].z = z_lo;  // one generator on each wall
    x[1].z = z_hi;
    const auto cells = voronoi_cells(x, side, z_lo, z_hi);
    EXPECT_NEAR(total(cells.volumes) / (side * side * (z_hi - z_lo)), 1.0, 1e-10) << seed;
    for (double c : cells.volumes) EXPECT_GT(c, 0.0);
  }
}

TEST(Voronoi, FccOnARectangularBaseHasCellsOfOneOverRootTwo) {
  // 2 x 5 cubic cells in x and y: the two periods differ by a factor 2.5.
  const double d = 1.0, a = std::sqrt(2.0) * d;
  const auto x = test::fcc(2, 5, 3, d);
  for (const auto& [lx, ly] : {std::pair{2 * a, 5 * a}, std::pair{5 * a, 2 * a}}) {
    // The same lattice turned by 90 degrees about z for the second base.
    std::vector<Vec3> turned = x;
    if (lx > ly)
      for (auto& p : turned) p = {p.y, p.x, p.z};
    const auto v = voronoi_volumes(turned, lx, ly, 0.0, 3 * a, periodic_z());
    ASSERT_EQ(v.size(), x.size());
    for (double c : v) ASSERT_NEAR(c / (d * d * d / std::sqrt(2.0)), 1.0, 1e-10) << lx << " x " << ly;
  }
}

TEST(Voronoi, CellsOfRandomPointsFillARectangularBox) {
  for (std::uint64_t seed : {1u, 2u}) {
    engine::Random rng(seed);
    const double lx = 3.0, ly = 9.0, z_lo = 0.0, z_hi = 6.0;
    auto x = test::uniform_points(500, lx, ly, z_lo, z_hi, rng);
    x[0].z = z_lo;  // one generator on each wall
    x[1].z = z_hi;
    x[2].x += 2 * lx;  // and unwrapped ones
    x[3].y -= ly;
    const auto cells = voronoi_cells(x, lx, ly, z_lo, z_hi);
    EXPECT_NEAR(total(cells.volumes) / (lx * ly * (z_hi - z_lo)), 1.0, 1e-10) << seed;
    for (double c : cells.volumes) EXPECT_GT(c, 0.0);
  }
}

TEST(Voronoi, AWallFarAboveThePackMakesTheTopCellsColumns) {
  // Simple cubic, 4 layers of spacing a, walls at 0 and far above (as a simulation box's top): the
  // cells of the lower layers stay cubes, those of the top layer reach from 3a to the wall; one
  // tessellation, with no more points than a few per generator (the margin in z starts at the gap,
  // not the one in x and y with it).
  const double a = 1.0;
  const int n = 4, layers = 4;
  const auto x = test::simple_cubic(n, layers, a);
  for (double top : {4.0, 40.0, 100.0}) {
    const auto cells = voronoi_cells(x, n * a, 0.0, top);
    for (std::size_t i = 0; i < x.size(); ++i) {
      const double expected = x[i].z < (layers - 1) * a ? a * a * a : a * a * (top - (layers - 1) * a);
      ASSERT_NEAR(cells.volumes[i], expected, 1e-10 * expected) << "top " << top << " grain " << i;
    }
    EXPECT_EQ(cells.attempts, 1) << top;
    EXPECT_LT(cells.points, 40 * x.size()) << top;
  }
}

TEST(Voronoi, AgreesWithAMonteCarloEstimateOfEveryCell) {
  // Independent reference: the fraction of random probe points nearest to each generator
  // (minimum image in x and y; the walls only clip, a mirror image is never nearer).
  engine::Random rng(7);
  const double side = 4.0, z_lo = 0.0, z_hi = 3.0, box = side * side * (z_hi - z_lo);
  const auto x = test::uniform_points(40, side, z_lo, z_hi, rng);
  const auto v = voronoi_volumes(x, side, z_lo, z_hi);
  const int probes = 400000;
  std::vector<int> hits(x.size(), 0);
  for (int k = 0; k < probes; ++k) {
    const Vec3 q{rng.uniform(0, side), rng.uniform(0, side), rng.uniform(z_lo, z_hi)};
    int best = 0;
    double best_r2 = 1e300;
    for (std::size_t i = 0; i < x.size(); ++i) {
      double dx = x[i].x - q.x, dy = x[i].y - q.y;
      dx -= side * std::round(dx / side);
      dy -= side * std::round(dy / side);
      const double r2 = dx * dx + dy * dy + (x[i].z - q.z) * (x[i].z - q.z);
      if (r2 < best_r2) { best_r2 = r2; best = static_cast<int>(i); }
    }
    ++hits[best];
  }
  for (std::size_t i = 0; i < x.size(); ++i) {
    const double p = v[i] / box;
    const double se = std::sqrt(p * (1 - p) / probes);
    EXPECT_NEAR(hits[i] / double(probes), p, 5 * se) << "cell " << i;
  }
}

TEST(Voronoi, AThinMarginIsGrownUntilTheCellsAreExact) {
  engine::Random rng(11);
  const double side = 5.0, z_lo = 0.0, z_hi = 5.0;
  const auto x = test::uniform_points(300, side, z_lo, z_hi, rng);
  const auto thin = voronoi_cells(x, side, z_lo, z_hi, margin(0.2));
  const auto wide = voronoi_cells(x, side, z_lo, z_hi, margin(6.0));
  EXPECT_GT(thin.attempts, 1);
  EXPECT_GT(std::min(thin.margin_xy, thin.margin_z), 0.2);
  EXPECT_EQ(wide.attempts, 1);
  for (std::size_t i = 0; i < x.size(); ++i)
    ASSERT_NEAR(thin.volumes[i], wide.volumes[i], 1e-12 * wide.volumes[i]);
  // The default margin: 1.5 spacings, at least 1.
  EXPECT_DOUBLE_EQ(default_voronoi_margin(125, 5.0, 0.0, 5.0), 1.5);
  EXPECT_DOUBLE_EQ(default_voronoi_margin(125000, 5.0, 0.0, 5.0), 1.0);
}

TEST(Voronoi, ImagesAThinMarginLeftOutAreAddedWhereACellNeedsThem) {
  // A pack with a rough top and the service's top wall, d above the highest centre: the cells of
  // the grains in the dips of the surface reach the wall, and need mirror images from deeper than
  // a thin margin. The check finds them inside circumspheres and inserts them, without a rebuild;
  // the cells are those of a margin wide enough to hold every image from the start.
  engine::Random rng(13);
  const double side = 6.0;
  std::vector<Vec3> x;
  for (const auto& p : test::uniform_points(400, side, 0.5, 6.0, rng))
    if (p.z < 4.0 + 1.5 * std::sin(p.x) * std::cos(p.y)) x.push_back(p);
  double top = 0;
  for (const auto& p : x) top = std::max(top, p.z);
  const double z_hi = top + 1.0;
  const auto thin = voronoi_cells(x, side, 0.0, z_hi, margin(1.0));
  const auto wide = voronoi_cells(x, side, 0.0, z_hi, margin(8.0));
  EXPECT_EQ(thin.attempts, 1);
  EXPECT_GT(thin.images_added, 0u);
  EXPECT_GT(thin.rounds, 1);
  EXPECT_LT(thin.points, wide.points);
  EXPECT_EQ(wide.images_added, 0u);
  for (std::size_t i = 0; i < x.size(); ++i)
    ASSERT_NEAR(thin.volumes[i], wide.volumes[i], 1e-12 * wide.volumes[i]) << "cell " << i;
  EXPECT_NEAR(total(thin.volumes) / (side * side * z_hi), 1.0, 1e-12);
}

TEST(Voronoi, TheSameInputsGiveTheSameBits) {
  // A resumed task recomputes a tap's observables and must store the same bits: the second call
  // runs on the memory the first one left to the thread (voronoi.cpp keeps CGAL's blocks).
  engine::Random rng(17);
  const auto x = test::uniform_points(500, 6.0, 0.0, 6.0, rng);
  const auto first = voronoi_volumes(x, 6.0, 0.0, 6.5);
  const auto again = voronoi_volumes(x, 6.0, 0.0, 6.5);
  EXPECT_EQ(first, again);
}

TEST(Voronoi, UnwrappedPositionsGiveTheSameCells) {
  engine::Random rng(5);
  const double side = 5.0;
  auto x = test::uniform_points(200, side, 0.0, 4.0, rng);
  const auto v = voronoi_volumes(x, side, 0.0, 4.0);
  for (std::size_t i = 0; i < x.size(); i += 3) { x[i].x += 2 * side; x[i].y -= 3 * side; }
  const auto w = voronoi_volumes(x, side, 0.0, 4.0);
  for (std::size_t i = 0; i < x.size(); ++i) ASSERT_NEAR(v[i], w[i], 1e-12 * v[i]);
}

TEST(Voronoi, RejectsGeneratorsOutsideTheWallsOrCoincident) {
  std::vector<Vec3> x{{1, 1, 1}, {2, 2, 2}};
  EXPECT_THROW(voronoi_volumes(x, 4.0, 1.5, 3.0), std::invalid_argument);
  x.push_back({1, 1, 1});
  EXPECT_THROW(voronoi_volumes(x, 4.0, 0.0, 3.0), std::invalid_argument);
  std::vector<Vec3> y{{0, 1, 1}, {4, 1, 1}, {2, 2, 2}};  // x = 0 and x = side are one point
  EXPECT_THROW(voronoi_volumes(y, 4.0, 0.0, 3.0), std::invalid_argument);
  EXPECT_THROW(voronoi_volumes(x, 0.0, 0.0, 3.0), std::invalid_argument);
  EXPECT_TRUE(voronoi_volumes(std::vector<Vec3>{}, 4.0, 0.0, 3.0).empty());
  // Too sparse for the box: one generator in a long thin box (spacing 4.3 > 4 x 1), not in a
  // shorter one (spacing 3.1, its cell the whole box).
  const std::vector<Vec3> one{{0.5, 0.5, 0.5}};
  EXPECT_THROW(voronoi_volumes(one, 80.0, 1.0, 0.0, 1.0), std::invalid_argument);
  const auto whole = voronoi_volumes(one, 30.0, 1.0, 0.0, 1.0);
  ASSERT_EQ(whole.size(), 1u);
  EXPECT_NEAR(whole[0], 30.0, 1e-9);
}

TEST(VoronoiStats, MomentsAndKOfASmallSample) {
  const std::vector<double> v{1.0, 2.0, 3.0, 4.0, 10.0};
  const auto s = voronoi_stats(v, 4);
  EXPECT_DOUBLE_EQ(s.mean, 4.0);
  EXPECT_NEAR(s.sigma, std::sqrt(50.0 / 4.0), 1e-14);  // deviations -3 -2 -1 0 6
  EXPECT_DOUBLE_EQ(s.v_min, 1.0);
  EXPECT_FALSE(s.v_min_given);
  EXPECT_NEAR(s.k, 9.0 / 12.5, 1e-14);
  const double m2 = 10.0, m3 = (-27 - 8 - 1 + 216) / 5.0;
  EXPECT_NEAR(s.skewness, m3 / std::pow(m2, 1.5), 1e-14);
  const auto g = voronoi_stats(v, 4, 0.5);
  EXPECT_TRUE(g.v_min_given);
  EXPECT_NEAR(g.k, 3.5 * 3.5 / 12.5, 1e-14);
}

TEST(VoronoiStats, RecoversTheShapeOfAKGammaSample) {
  // v = v_min + theta * (sum of k unit exponentials) is k-Gamma with shape k (integer k).
  const int k = 12, samples = 40000;
  const double v_min = 0.694, mean = 0.95, theta = (mean - v_min) / k;
  engine::Random rng(3);
  std::vector<double> v(samples);
  for (auto& x : v) {
    double g = 0;
    for (int j = 0; j < k; ++j) g -= std::log(1.0 - rng.uniform());
    x = v_min + theta * g;
  }
  const auto s = voronoi_stats(v, 40, v_min);
  EXPECT_NEAR(s.mean, mean, 5 * std::sqrt(k * theta * theta / samples));
  EXPECT_NEAR(s.k, k, 0.05 * k);               // sigma^2 to ~0.8 %, so k to ~2 % (1 sigma)
  EXPECT_NEAR(s.k_moments, k, 0.25 * k);       // skewness to ~3 %, k to ~6 % (1 sigma)
  EXPECT_NEAR(s.v_min_moments, v_min, 0.03);
  // The sample minimum sits above v_min, so k from it is smaller.
  EXPECT_LT(voronoi_stats(v, 40).k, s.k);
  // The collapse: the reduced histogram has zero mean, unit variance and unit integral.
  double integral = 0, first = 0, second = 0;
  for (std::size_t b = 0; b + 1 < s.collapsed.edges.size(); ++b) {
    const double w = s.collapsed.edges[b + 1] - s.collapsed.edges[b];
    const double c = 0.5 * (s.collapsed.edges[b + 1] + s.collapsed.edges[b]);
    integral += s.collapsed.density[b] * w;
    first += s.collapsed.density[b] * w * c;
    second += s.collapsed.density[b] * w * c * c;
  }
  EXPECT_NEAR(integral, 1.0, 1e-12);
  EXPECT_NEAR(first, 0.0, 0.02);
  EXPECT_NEAR(second, 1.0, 0.05);  // binning adds w^2/12
  // sigma P(v) at a volume equals the reduced density at the matching reduced volume.
  EXPECT_NEAR(s.p_v.samples, samples, 0);
  EXPECT_THROW(voronoi_stats(std::vector<double>{1.0}, 4), std::invalid_argument);
}
