// g(r): uniform random points give 1 in every bin (within the counting error), also right next to
// the walls of the slab; the fcc lattice has its shells at d, sqrt(2) d, sqrt(3) d and 2 d.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <vector>

#include "engine/random.hpp"
#include "observables/radial_distribution.hpp"
#include "tests/observables/helpers.hpp"

using namespace taplab;
using namespace taplab::observables;
using engine::Vec3;

namespace {

// Pairs between bulk grains are counted from both ends, so a bin's count is twice a nearly
// Poisson number of pairs: variance 2 * ideal. Checks every bin to 4.5 sigma and the overall
// chi^2 per bin.
void expect_ideal_gas(const RadialDistribution& g, const char* what) {
  double chi2 = 0;
  int used = 0;
  for (std::size_t b = 0; b < g.g.size(); ++b) {
    if (g.ideal[b] < 20) continue;
    const double sigma = std::sqrt(2.0 * g.ideal[b]);
    EXPECT_NEAR(g.pairs[b], g.ideal[b], 4.5 * sigma) << what << " bin " << b << " r " << g.r[b];
    chi2 += (g.pairs[b] - g.ideal[b]) * (g.pairs[b] - g.ideal[b]) / (sigma * sigma);
    ++used;
  }
  ASSERT_GT(used, 10);
  EXPECT_LT(chi2 / used, 1.0 + 5.0 * std::sqrt(2.0 / used)) << what;
}

}  // namespace

TEST(RadialDistribution, UniformPointsGiveOneEverywhere) {
  const double side = 8.0, z_lo = 0.0, z_hi = 6.0;
  for (std::uint64_t seed : {1u, 2u}) {
    engine::Random rng(seed);
    const auto x = test::uniform_points(3000, side, z_lo, z_hi, rng);
    std::vector<int> bulk(x.size());
    for (std::size_t i = 0; i < x.size(); ++i) bulk[i] = static_cast<int>(i);
    const auto g = radial_distribution(x, bulk, side, z_lo, z_hi, 3.5, 35);
    EXPECT_EQ(g.partners, x.size());
    EXPECT_NEAR(g.density, 3000 / (side * side * (z_hi - z_lo)), 1e-12);
    expect_ideal_gas(g, "all grains");
  }
}

TEST(RadialDistribution, UniformPointsOnARectangularBaseGiveOne) {
  const double lx = 5.0, ly = 12.0, z_lo = 0.0, z_hi = 7.0;
  engine::Random rng(3);
  const auto x = test::uniform_points(3000, lx, ly, z_lo, z_hi, rng);
  std::vector<int> bulk(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) bulk[i] = static_cast<int>(i);
  // Up to half the shorter period: pairs across both periodic faces are counted.
  const auto g = radial_distribution(x, bulk, lx, ly, z_lo, z_hi, 2.5, 25);
  EXPECT_NEAR(g.density, 3000 / (lx * ly * (z_hi - z_lo)), 1e-12);
  expect_ideal_gas(g, "rectangular base");
  EXPECT_THROW(radial_distribution(x, bulk, lx, ly, z_lo, z_hi, 2.6, 25), std::invalid_argument);
}

TEST(RadialDistribution, SlabNormalisationHoldsRightAtTheWalls) {
  // Centres within 0.5 of the bottom wall: their shells of radius up to 3 are mostly outside the
  // slab. A bulk normalisation 4 pi r^2 dr would give g ~ 0.5 there; the exact shell-in-slab
  // volume keeps g = 1.
  engine::Random rng(9);
  const double side = 8.0, z_lo = 0.0, z_hi = 6.0;
  const auto x = test::uniform_points(4000, side, z_lo, z_hi, rng);
  std::vector<int> near_wall;
  for (std::size_t i = 0; i < x.size(); ++i)
    if (x[i].z < 0.5) near_wall.push_back(static_cast<int>(i));
  const auto g = radial_distribution(x, near_wall, side, z_lo, z_hi, 3.0, 30);
  // Pairs between two near-wall centres are counted twice, others once: variance <= 2 ideal.
  expect_ideal_gas(g, "near the wall");
  EXPECT_LT(g.ideal.back(), 0.7 * g.bulk_grains * g.density * 4 * M_PI * 2.95 * 2.95 * 0.1);
}

TEST(RadialDistribution, FccLatticeHasItsShellsAtTheRightDistances) {
  const double d = 1.0, a = std::sqrt(2.0) * d;
  const int n = 4, cells_z = 6;
  const auto x = test::fcc(n, cells_z, d);
  const double side = n * a, z_lo = 0.0, z_hi = cells_z * a;
  std::vector<int> bulk;
  for (std::size_t i = 0; i < x.size(); ++i)
    if (x[i].z > 2.3 && x[i].z < z_hi - 2.3) bulk.push_back(static_cast<int>(i));
  ASSERT_FALSE(bulk.empty());
  const double r_max = 2.205;  // below the next shell, sqrt(5) d
  const int bins = 147;        // width 0.015: no shell on a bin edge
  const auto g = radial_distribution(x, bulk, side, z_lo, z_hi, r_max, bins);
  const double width = r_max / bins;
  const double shells[4] = {d, std::sqrt(2.0) * d, std::sqrt(3.0) * d, 2.0 * d};
  const double neighbours[4] = {12, 6, 24, 12};
  std::vector<int> expected_bins;
  for (double s : shells) expected_bins.push_back(static_cast<int>(s / width));
  std::vector<int> nonzero;
  for (int b = 0; b < bins; ++b)
    if (g.pairs[b] > 0) nonzero.push_back(b);
  EXPECT_EQ(nonzero, expected_bins);
  for (int k = 0; k < 4; ++k)
    EXPECT_DOUBLE_EQ(g.pairs[expected_bins[k]], neighbours[k] * bulk.size()) << "shell " << k;
}

TEST(RadialDistribution, RejectsARangeBeyondHalfTheBox) {
  const std::vector<Vec3> x{{1, 1, 1}, {2, 2, 2}};
  const std::vector<int> bulk{0};
  EXPECT_THROW(radial_distribution(x, bulk, 4.0, 0.0, 3.0, 2.5, 10), std::invalid_argument);
  EXPECT_THROW(radial_distribution(x, std::vector<int>{2}, 4.0, 0.0, 3.0, 1.5, 10),
               std::invalid_argument);
}
