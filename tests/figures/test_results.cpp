// Phi(n) across realizations, the compaction fit on it, and the plot and page rendered from it.
#include <gtest/gtest.h>

#include <cmath>

#include "engine/random.hpp"
#include "observables/compaction_fit.hpp"
#include "server/figures/results.hpp"
#include "tests/figures/xml_check.hpp"

using namespace taplab;

namespace {

engine::TapRecord record(int realization, int tap, double phi) {
  engine::TapRecord r;
  r.realization = realization;
  r.tap = tap;
  r.phi = phi;
  return r;
}

// Realizations of a known stretched exponential with Gaussian noise of amplitude `noise`.
std::vector<engine::TapRecord> synthetic(int realizations, int taps, double noise) {
  std::vector<engine::TapRecord> out;
  engine::Random rng(99);
  for (int r = 0; r < realizations; ++r)
    for (int n = 0; n <= taps; ++n) {
      // Box-Muller from our own generator (deterministic).
      const double u1 = std::max(rng.uniform(), 1e-300), u2 = rng.uniform();
      const double z = std::sqrt(-2 * std::log(u1)) * std::cos(2 * M_PI * u2);
      out.push_back(record(r, n, observables::stretched_exponential(n, 0.616, 0.576, 30.0, 1.0) +
                                     noise * z));
    }
  return out;
}

}  // namespace

TEST(Results, MeanAndStandardErrorPerTap) {
  const auto m = server::phi_mean({record(0, 0, 0.5), record(1, 0, 0.7), record(0, 1, 0.6)});
  ASSERT_EQ(m.tap, (std::vector<int>{0, 1}));
  EXPECT_DOUBLE_EQ(m.mean[0], 0.6);
  // Sample standard deviation 0.1414..., over sqrt(2).
  EXPECT_NEAR(m.standard_error[0], 0.1, 1e-15);
  EXPECT_TRUE(std::isnan(m.standard_error[1]));
  EXPECT_EQ(m.count, (std::vector<int>{2, 1}));
}

TEST(Results, FitRecoversTheCompactionLawWithinItsErrors) {
  const auto m = server::phi_mean(synthetic(8, 200, 0.002));
  const auto f = server::fit_phi(m, 0, 200, std::nullopt);
  ASSERT_TRUE(f.fit.converged) << f.fit.message;
  EXPECT_TRUE(f.weighted);
  EXPECT_EQ(f.points, 201);
  EXPECT_NEAR(f.fit.phi_inf, 0.616, 4 * f.fit.sigma_phi_inf);
  EXPECT_NEAR(f.fit.tau, 30.0, 4 * f.fit.sigma_tau);
  EXPECT_NEAR(f.fit.c, 1.0, 4 * f.fit.sigma_c);
  const auto fixed = server::fit_phi(m, 10, 150, 1.0);
  EXPECT_TRUE(fixed.fit.c_fixed);
  EXPECT_EQ(fixed.points, 141);
  const auto j = server::fit_json(7, f);
  EXPECT_EQ(j["job"], 7);
  EXPECT_TRUE(j["parameters"]["tau"]["error"].is_number());
}

TEST(Results, OneRealizationFitsUnweightedWithScaledErrors) {
  const auto f = server::fit_phi(server::phi_mean(synthetic(1, 100, 0.001)), 0, 100, std::nullopt);
  EXPECT_FALSE(f.weighted);
  EXPECT_TRUE(f.fit.errors_scaled);
}

TEST(Results, PlotAndPageAreWellFormedAndEscaped) {
  store::JobRow job;
  job.id = 3;
  job.realizations = 8;
  job.taps = 50;
  job.status = "failed";
  job.error = "tap 7: <not at rest> & \"stuck\"";
  const auto m = server::phi_mean(synthetic(8, 50, 0.002));
  const auto svg = server::phi_plot_svg(job, m, server::fit_phi(m, 0, 50, std::nullopt));
  const auto check = test::check_xml(svg);
  EXPECT_FALSE(check.error) << *check.error;
  EXPECT_EQ(check.root, "svg");
  EXPECT_NE(svg.find("fit:"), std::string::npos);
  const auto html = server::index_html({job}, {{}});
  EXPECT_NE(html.find("&lt;not at rest&gt; &amp; &quot;stuck&quot;"), std::string::npos);
  EXPECT_EQ(html.find("<not at rest>"), std::string::npos);
  EXPECT_NE(html.find("/v1/jobs/3/plots/phi.svg"), std::string::npos);
}
