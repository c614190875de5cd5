// MSD and D: exact for uniform motion, and a Gaussian random walk with known D recovers it within
// the reported standard error (which is calibrated: the pulls over many seeds have unit spread).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <vector>

#include "engine/random.hpp"
#include "observables/diffusion.hpp"
#include "tests/observables/helpers.hpp"

using namespace taplab;
using namespace taplab::observables;
using engine::Vec3;

namespace {

// T + 1 snapshots of `grains` independent walks with steps N(0, 2 D) per component.
std::vector<std::vector<Vec3>> random_walks(int grains, int T, double D, std::uint64_t seed) {
  engine::Random rng(seed);
  const double s = std::sqrt(2.0 * D);
  std::vector<std::vector<Vec3>> taps(T + 1, std::vector<Vec3>(grains));
  for (int g = 0; g < grains; ++g) taps[0][g] = {rng.uniform(0, 10), rng.uniform(0, 10), 5.0};
  for (int t = 1; t <= T; ++t)
    for (int g = 0; g < grains; ++g)
      taps[t][g] = taps[t - 1][g] + Vec3{s * test::gaussian(rng), s * test::gaussian(rng),
                                         s * test::gaussian(rng)};
  return taps;
}

std::vector<int> all_grains(int n) {
  std::vector<int> g(n);
  for (int i = 0; i < n; ++i) g[i] = i;
  return g;
}

}  // namespace

TEST(Msd, UniformMotionFromTheWaitingTime) {
  // r(t) = r0 + v t: <r^2(t)> = |v|^2 t^2 whatever t_w; a still grain excluded from `grains`.
  std::vector<std::vector<Vec3>> taps;
  for (int t = 0; t <= 10; ++t) taps.push_back({{0.1 * t, 0.2 * t, -0.2 * t}, {5, 5, 5}});
  const std::vector<int> moving{0};
  const auto m = msd(taps, 3, moving);
  ASSERT_EQ(m.t.size(), 7u);
  for (std::size_t k = 0; k < m.t.size(); ++k)
    EXPECT_NEAR(m.r2[k], 0.09 * m.t[k] * m.t[k], 1e-13);
  const auto both = msd(taps, 0, all_grains(2));
  EXPECT_NEAR(both.r2[1], 0.5 * 0.09 * 4, 1e-13);
  EXPECT_THROW(msd(taps, 10, moving), std::invalid_argument);
  EXPECT_THROW(msd(taps, 0, std::vector<int>{2}), std::invalid_argument);
}

TEST(Diffusion, RandomWalkRecoversItsCoefficient) {
  const double D = 0.004;  // cm^2 per tap
  const int grains = 400, T = 60, t_w = 10;
  double pull2 = 0;
  const int seeds = 30;
  for (int seed = 1; seed <= seeds; ++seed) {
    const auto taps = random_walks(grains, T, D, seed);
    const auto m = msd(taps, t_w, all_grains(grains));
    const auto f = fit_diffusion(m, 1, 40);
    EXPECT_EQ(f.points, 40u);
    ASSERT_GT(f.standard_error, 0.0);
    const double pull = (f.D - D) / f.standard_error;
    EXPECT_LT(std::abs(pull), 3.5) << "seed " << seed << " D " << f.D << " +- " << f.standard_error;
    pull2 += pull * pull;
  }
  // The reported error is the real spread of the estimate: rms pull ~ 1 (30 seeds: +- 0.13).
  const double rms = std::sqrt(pull2 / seeds);
  EXPECT_GT(rms, 0.6);
  EXPECT_LT(rms, 1.4);
}

TEST(Diffusion, RejectsARangeOutsideTheLags) {
  const auto taps = random_walks(10, 20, 0.01, 1);
  const auto m = msd(taps, 5, all_grains(10));
  EXPECT_THROW(fit_diffusion(m, 0, 5), std::invalid_argument);
  EXPECT_THROW(fit_diffusion(m, 3, 16), std::invalid_argument);
  EXPECT_THROW(fit_diffusion(m, 6, 5), std::invalid_argument);
  EXPECT_NO_THROW(fit_diffusion(m, 15, 15));
}
