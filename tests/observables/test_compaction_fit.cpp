// The compaction fit on synthetic data with known parameters: recovered within 3 reported
// standard errors, errors calibrated over many seeds, c fixed, exact data, and a flat line that
// must not pass for a fit.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/random.hpp"
#include "observables/compaction_fit.hpp"
#include "tests/observables/helpers.hpp"

using namespace taplab;
using namespace taplab::observables;

namespace {

struct Truth {
  double phi_inf, phi_0, tau, c;
};

struct Data {
  std::vector<double> n, phi, sigma;
};

// Phi after taps 1..taps with Gaussian noise `noise` (0: exact).
Data synthetic(const Truth& t, int taps, double noise, std::uint64_t seed) {
  engine::Random rng(seed);
  Data d;
  for (int k = 1; k <= taps; ++k) {
    d.n.push_back(k);
    d.phi.push_back(stretched_exponential(k, t.phi_inf, t.phi_0, t.tau, t.c) +
                    noise * test::gaussian(rng));
    d.sigma.push_back(noise);
  }
  return d;
}

// Paper-like: Phi = 0.576 after 1 tap, 0.616 near 300.
constexpr Truth kTruth{0.618, 0.570, 30.0, 0.8};

}  // namespace

TEST(CompactionFit, RecoversKnownParametersWithinThreeStandardErrors) {
  for (std::uint64_t seed : {1u, 2u, 3u, 4u, 5u}) {
    const Data d = synthetic(kTruth, 300, 0.002, seed);
    const auto f = fit_stretched_exponential(d.n, d.phi, d.sigma);
    ASSERT_TRUE(f.converged) << f.message;
    EXPECT_FALSE(f.errors_scaled);
    EXPECT_EQ(f.dof, 296);
    EXPECT_NEAR(f.phi_inf, kTruth.phi_inf, 3 * f.sigma_phi_inf) << seed;
    EXPECT_NEAR(f.phi_0, kTruth.phi_0, 3 * f.sigma_phi_0) << seed;
    EXPECT_NEAR(f.tau, kTruth.tau, 3 * f.sigma_tau) << seed;
    EXPECT_NEAR(f.c, kTruth.c, 3 * f.sigma_c) << seed;
    EXPECT_NEAR(f.chi2_per_dof, 1.0, 5 * std::sqrt(2.0 / f.dof));
    EXPECT_GT(f.iterations, 0);
  }
}

TEST(CompactionFit, ReportedErrorsAreTheRealSpread) {
  const int seeds = 40;
  double pull2[4] = {0, 0, 0, 0};
  for (int seed = 100; seed < 100 + seeds; ++seed) {
    const Data d = synthetic(kTruth, 300, 0.002, seed);
    const auto f = fit_stretched_exponential(d.n, d.phi, d.sigma);
    ASSERT_TRUE(f.converged) << f.message;
    const double p[4] = {(f.phi_inf - kTruth.phi_inf) / f.sigma_phi_inf,
                         (f.phi_0 - kTruth.phi_0) / f.sigma_phi_0,
                         (f.tau - kTruth.tau) / f.sigma_tau, (f.c - kTruth.c) / f.sigma_c};
    for (int k = 0; k < 4; ++k) pull2[k] += p[k] * p[k];
  }
  for (int k = 0; k < 4; ++k) {  // 40 seeds: rms pull 1 +- 0.11
    const double rms = std::sqrt(pull2[k] / seeds);
    EXPECT_GT(rms, 0.65) << "parameter " << k;
    EXPECT_LT(rms, 1.4) << "parameter " << k;
  }
}

TEST(CompactionFit, UnknownErrorsAreScaledByChiSquare) {
  const Data d = synthetic(kTruth, 300, 0.002, 7);
  const auto known = fit_stretched_exponential(d.n, d.phi, d.sigma);
  const auto unknown = fit_stretched_exponential(d.n, d.phi, {});
  ASSERT_TRUE(unknown.converged) << unknown.message;
  EXPECT_TRUE(unknown.errors_scaled);
  EXPECT_NEAR(unknown.tau, known.tau, 1e-6 * known.tau);  // equal weights: the same minimum
  // Unit weights: sigma = 1 in chi2, rescaled by chi2/dof = (0.002)^2 chi2_known/dof.
  EXPECT_NEAR(unknown.sigma_tau / known.sigma_tau, std::sqrt(known.chi2_per_dof), 1e-5);
  // Given sigmas ten times too large: the errors grow tenfold, they are not rescaled.
  std::vector<double> big(d.sigma.size(), 0.02);
  const auto wide = fit_stretched_exponential(d.n, d.phi, big);
  EXPECT_NEAR(wide.sigma_tau / known.sigma_tau, 10.0, 1e-4);
  EXPECT_NEAR(wide.chi2_per_dof, known.chi2_per_dof / 100, 1e-6);
}

TEST(CompactionFit, FixedExponentOfOne) {
  const Truth t{0.62, 0.575, 40.0, 1.0};
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    const Data d = synthetic(t, 300, 0.002, seed);
    const auto f = fit_stretched_exponential(d.n, d.phi, d.sigma, 1.0);
    ASSERT_TRUE(f.converged) << f.message;
    EXPECT_TRUE(f.c_fixed);
    EXPECT_EQ(f.c, 1.0);
    EXPECT_EQ(f.sigma_c, 0.0);
    EXPECT_EQ(f.dof, 297);
    EXPECT_EQ(f.covariance[3][3], 0.0);
    EXPECT_NEAR(f.phi_inf, t.phi_inf, 3 * f.sigma_phi_inf);
    EXPECT_NEAR(f.phi_0, t.phi_0, 3 * f.sigma_phi_0);
    EXPECT_NEAR(f.tau, t.tau, 3 * f.sigma_tau);
  }
}

TEST(CompactionFit, ExactDataIsFitExactly) {
  const Data d = synthetic(kTruth, 300, 0.0, 1);
  const auto f = fit_stretched_exponential(d.n, d.phi, {});
  ASSERT_TRUE(f.converged) << f.message;
  EXPECT_NEAR(f.phi_inf, kTruth.phi_inf, 1e-9);
  EXPECT_NEAR(f.phi_0, kTruth.phi_0, 1e-9);
  EXPECT_NEAR(f.tau, kTruth.tau, 1e-6 * kTruth.tau);
  EXPECT_NEAR(f.c, kTruth.c, 1e-7);
}

TEST(CompactionFit, AFlatLineIsNotPassedOffAsAFit) {
  // Phi_inf = Phi_0: tau and c do not exist. Either the fit says it did not converge, or the
  // uncertainties it reports are larger than the values.
  for (double noise : {0.0, 0.002}) {
    for (std::uint64_t seed : {1u, 2u, 3u, 4u}) {
      const Data d = synthetic({0.6, 0.6, 30.0, 1.0}, 100, noise, seed);
      const auto f =
          fit_stretched_exponential(d.n, d.phi, noise > 0 ? d.sigma : std::vector<double>{});
      const bool undetermined = !f.converged || !(f.sigma_tau < f.tau) || !(f.sigma_c < f.c);
      EXPECT_TRUE(undetermined) << "noise " << noise << " seed " << seed << ": tau " << f.tau
                                << " +- " << f.sigma_tau << ", c " << f.c << " +- " << f.sigma_c
                                << " (" << f.message << ")";
      if (!f.converged) {
        EXPECT_TRUE(std::isnan(f.sigma_tau));
        EXPECT_NE(f.message.find("not converged"), std::string::npos);
      }
    }
  }
}

TEST(CompactionFit, RejectsBadInput) {
  const std::vector<double> n{1, 2, 3, 4, 5}, phi{0.5, 0.55, 0.57, 0.58, 0.585};
  EXPECT_THROW(fit_stretched_exponential(n, std::vector<double>{0.5}, {}), std::invalid_argument);
  EXPECT_THROW(fit_stretched_exponential(std::vector<double>{1, 2, 3, 4}, std::vector<double>{1, 2, 3, 4}, {}),
               std::invalid_argument);  // 4 points, 4 parameters
  EXPECT_THROW(fit_stretched_exponential(n, phi, std::vector<double>{1, 1, 0, 1, 1}),
               std::invalid_argument);
  EXPECT_THROW(fit_stretched_exponential(n, phi, {}, -1.0), std::invalid_argument);
  EXPECT_NO_THROW(fit_stretched_exponential(n, phi, {}));
}
