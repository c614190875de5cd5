// xi_p: a known cluster of fast grains on a lattice, and random selections that average to 0.
#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>
#include <vector>

#include "engine/random.hpp"
#include "observables/heterogeneity.hpp"
#include "tests/observables/helpers.hpp"

using namespace taplab;
using namespace taplab::observables;
using engine::Vec3;

TEST(Heterogeneity, FastBlockOnASimpleCubicLattice) {
  // 6 x 6 x 6 sites, spacing 1, x and y periodic, cutoff 1.2: nearest neighbours only.
  // S_total = 6 layers x 2 x 36 in-plane + 5 x 36 vertical = 612. The fast grains are a 2x2x2
  // block, which holds 12 bonds.
  const int n = 6;
  const auto x = test::simple_cubic(n, n, 1.0);
  std::vector<double> speed(x.size(), 0.0);
  for (std::size_t i = 0; i < x.size(); ++i)
    if (x[i].x < 2 && x[i].y < 2 && x[i].z > 2 && x[i].z < 4) speed[i] = 1.0 + 0.01 * i;
  const double p = 8.0 / x.size();
  const auto h = heterogeneity(x, speed, p, 1.2, n * 1.0);
  EXPECT_EQ(h.n, 216u);
  EXPECT_EQ(h.n_p, 8u);
  EXPECT_EQ(h.s_total, 612u);
  EXPECT_EQ(h.s_p, 12u);
  const double expected = 612.0 * 8 * 7 / (216.0 * 215.0);
  EXPECT_NEAR(h.s_random, expected, 1e-12);
  EXPECT_NEAR(h.xi, (12 - expected) / expected, 1e-12);
  EXPECT_DOUBLE_EQ(xi_p(x, speed, p, 1.2, 6.0), h.xi);
  // A block across the periodic boundary in x holds the same 12 bonds.
  for (std::size_t i = 0; i < x.size(); ++i)
    speed[i] = (x[i].x > 5 || x[i].x < 1) && x[i].y < 2 && x[i].z < 2 ? 1.0 : 0.0;
  EXPECT_EQ(heterogeneity(x, speed, p, 1.2, 6.0).s_p, 12u);
}

TEST(Heterogeneity, NumberOfFastGrainsRoundsToNearest) {
  const auto x = test::simple_cubic(4, 4, 1.0);  // N = 64
  const std::vector<double> speed(x.size(), 1.0);  // all tied: lowest indices win
  EXPECT_EQ(heterogeneity(x, speed, 0.07, 1.2, 4.0).n_p, 4u);   // 4.48 -> 4
  EXPECT_EQ(heterogeneity(x, speed, 0.0703125, 1.2, 4.0).n_p, 5u);  // 4.5 -> 5
  EXPECT_EQ(heterogeneity(x, speed, 0.001, 1.2, 4.0).n_p, 2u);  // at least one pair
  EXPECT_EQ(heterogeneity(x, speed, 1.0, 1.2, 4.0).xi, 0.0);    // all grains: s_p = S_total
  EXPECT_THROW(heterogeneity(x, speed, 0.0, 1.2, 4.0), std::invalid_argument);
  EXPECT_THROW(heterogeneity(x, speed, 0.1, 2.5, 4.0), std::invalid_argument);
  EXPECT_THROW(heterogeneity(x, std::vector<double>(3, 1.0), 0.1, 1.2, 4.0),
               std::invalid_argument);
}

TEST(Heterogeneity, RandomSelectionsAverageToZero) {
  // The fastest n_p of independent random speeds are a uniformly random subset, so E[s_p] is the
  // exact s_random and E[xi] = 0; the tolerance is the standard error of the mean over draws.
  engine::Random rng(21);
  const double side = 8.0;
  const auto x = test::uniform_points(800, side, 0.0, 6.0, rng);
  for (double p : {0.02, 0.1}) {
    const int draws = 1000;
    double sum = 0, sum2 = 0;
    std::vector<double> speed(x.size());
    for (int k = 0; k < draws; ++k) {
      for (auto& s : speed) s = rng.uniform();
      const double xi = xi_p(x, speed, p, 1.2, side);
      sum += xi;
      sum2 += xi * xi;
    }
    const double mean = sum / draws, var = sum2 / draws - mean * mean;
    EXPECT_NEAR(mean, 0.0, 4.0 * std::sqrt(var / draws)) << "p " << p;
    EXPECT_GT(var, 0.0);
  }
}
