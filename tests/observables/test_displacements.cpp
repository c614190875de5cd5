// Displacements: the excess kurtosis of laws where it is known exactly, the pooling of the
// horizontal components, cos(alpha) with the corrected denominator, and the central-limit decay
// alpha_2(t) = alpha_2(1)/t of the total displacement of independent steps.
#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>
#include <vector>

#include "engine/random.hpp"
#include "observables/displacements.hpp"
#include "tests/observables/helpers.hpp"

using namespace taplab;
using namespace taplab::observables;
using engine::Vec3;

TEST(Kurtosis, ExactForDiscreteLaws) {
  // Symmetric two-point law: m4 = m2^2, alpha_2 = 1/3 - 1.
  EXPECT_NEAR(excess_kurtosis(std::vector<double>{-2, 2, -2, 2}), -2.0 / 3.0, 1e-15);
  // 0 with probability 3/4, +-a with 1/8 each: m2 = a^2/4, m4 = a^4/4, alpha_2 = 4/3 - 1.
  EXPECT_NEAR(excess_kurtosis(std::vector<double>{0, 0, 0, 0, 0, 0, 1.5, -1.5}), 1.0 / 3.0,
              1e-15);
  // A shift changes nothing (central moments).
  EXPECT_NEAR(excess_kurtosis(std::vector<double>{5, 5, 5, 5, 5, 5, 6.5, 3.5}), 1.0 / 3.0, 1e-14);
  EXPECT_TRUE(std::isnan(excess_kurtosis(std::vector<double>{1, 1, 1})));
  EXPECT_TRUE(std::isnan(excess_kurtosis(std::vector<double>{1})));
}

TEST(Kurtosis, ZeroForAGaussianSample) {
  engine::Random rng(2);
  const int n = 200000;
  std::vector<double> x(n);
  for (auto& v : x) v = 0.3 + 0.01 * test::gaussian(rng);
  // Var(sample excess kurtosis) = 24/n for a Gaussian; alpha_2 is a third of it.
  EXPECT_NEAR(excess_kurtosis(x), 0.0, 4.0 * std::sqrt(24.0 / n) / 3.0);
}

TEST(Displacements, HorizontalComponentsArePooled) {
  // Delta x = +-1, Delta y = +-3, Delta z = 0.5 (+ tiny): the pooled signed sample is {+-1, +-3}
  // with m2 = 5, m4 = 41, alpha_2^h = 41/75 - 1; P(Delta h) has two samples per grain.
  std::vector<Vec3> before, after;
  const int n = 8;
  for (int i = 0; i < n; ++i) {
    const double s = i % 2 ? 1.0 : -1.0, t = (i / 2) % 2 ? 1.0 : -1.0;
    before.push_back({10.0 * i, 0.0, 2.0});
    after.push_back({10.0 * i + s, 3.0 * t, 2.5 + (i == 0 ? 0.1 : 0.0)});
  }
  std::vector<int> grains{0, 1, 2, 3, 4, 5, 6, 7};
  const auto st = displacement_stats(before, after, grains, 2);
  EXPECT_EQ(st.grains, 8u);
  EXPECT_NEAR(st.alpha2.h, 41.0 / 75.0 - 1.0, 1e-14);
  EXPECT_EQ(st.dh.samples, 16u);
  EXPECT_DOUBLE_EQ(st.dh.edges.front(), 1.0);
  EXPECT_DOUBLE_EQ(st.dh.edges.back(), 3.0);
  EXPECT_EQ(st.dh.counts, (std::vector<double>{8, 8}));
  EXPECT_EQ(st.dz.samples, 8u);
  EXPECT_NEAR(st.mean_dz, 0.5 + 0.1 / 8, 1e-14);
  EXPECT_NEAR(st.magnitude[1], std::sqrt(1 + 9 + 0.25), 1e-14);
  // One grain only: a subset in the caller's order.
  const std::vector<int> one{3};
  const auto d = displacements(before, after, one);
  ASSERT_EQ(d.size(), 1u);
  EXPECT_DOUBLE_EQ(d[0].x, 1.0);
  EXPECT_THROW(displacements(before, after, std::vector<int>{8}), std::invalid_argument);
}

TEST(Displacements, CosAlphaUsesBothLengths) {
  const std::vector<Vec3> prev{{1, 0, 0}, {1, 0, 0}, {0, 2, 0}, {1, 1, 1}, {0, 0, 0}};
  const std::vector<Vec3> next{{2, 2, 0}, {-3, 0, 0}, {0, 0, 5}, {2, 2, 2}, {1, 0, 0}};
  const auto c = cos_alpha(prev, next);
  EXPECT_NEAR(c[0], 1.0 / std::sqrt(2.0), 1e-15);  // the misprint would give 2/8
  EXPECT_DOUBLE_EQ(c[1], -1.0);
  EXPECT_DOUBLE_EQ(c[2], 0.0);
  EXPECT_DOUBLE_EQ(c[3], 1.0);
  EXPECT_TRUE(std::isnan(c[4]));
  EXPECT_THROW(cos_alpha(prev, std::vector<Vec3>{}), std::invalid_argument);
}

TEST(Displacements, TotalDisplacementKurtosisDecaysAsOneOverT) {
  // Every sequence of t steps of +-1 in x, y and z, one grain each: the sample is exactly the
  // binomial law of the sum, whose excess kurtosis is that of one step (-2/3) over t.
  for (int t : {1, 2, 4, 8}) {
    const int grains = 1 << t;
    std::vector<Vec3> at_n0(grains), at_n(grains);
    std::vector<int> index(grains);
    for (int g = 0; g < grains; ++g) {
      index[g] = g;
      at_n0[g] = {1.0 * g, 2.0, 3.0};
      double s = 0;
      for (int k = 0; k < t; ++k) s += (g >> k) & 1 ? 0.1 : -0.1;
      at_n[g] = at_n0[g] + Vec3{s, -s, s};
    }
    const auto k = displacement_kurtosis(at_n0, at_n, index);
    EXPECT_NEAR(k.h, -2.0 / (3.0 * t), 1e-12) << "t " << t;
    EXPECT_NEAR(k.z, -2.0 / (3.0 * t), 1e-12) << "t " << t;
  }
}
