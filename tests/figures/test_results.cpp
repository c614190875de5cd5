// Phi(n) across realizations, the compaction fit on it, and the plot and page rendered from it.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>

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

namespace {

std::size_t occurrences(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (auto at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

// The text of the first element <g class="`name`" ...> up to its closing tag (no nested groups).
std::string group_text(const std::string& svg, const std::string& name) {
  const auto at = svg.find("<g class=\"" + name + "\"");
  return at == std::string::npos ? "" : svg.substr(at, svg.find("</g>", at) - at);
}

// A job's row as the figures read it: its id, realizations and status.
store::JobRow job_row(std::int64_t id, int realizations, const std::string& status) {
  store::JobRow job;
  job.id = id;
  job.realizations = realizations;
  job.status = status;
  return job;
}

// The legend: the document's last group, with a group per marker sample inside.
std::string legend_text(const std::string& svg) {
  const auto at = svg.find("<g class=\"legend\"");
  return at == std::string::npos ? "" : svg.substr(at);
}

}  // namespace

// The legend gives each fitted parameter with its standard error and the fit's chi2/dof; the
// numbers are those of the fit, rounded to the error's second significant digit.
TEST(Results, PhiLegendGivesTheFitsErrorsAndChi2PerDof) {
  const store::JobRow job = job_row(4, 8, "done");
  const auto m = server::phi_mean(synthetic(8, 200, 0.002));
  const auto f = server::fit_phi(m, 0, 200, std::nullopt);
  ASSERT_TRUE(f.fit.converged) << f.fit.message;
  const std::string svg = server::phi_plot_svg(job, m, f);
  const std::string legend = legend_text(svg);
  EXPECT_NE(legend.find("χ²/dof = "), std::string::npos) << legend;
  EXPECT_NE(legend.find("(" + std::to_string(f.fit.dof) + " dof)"), std::string::npos);
  EXPECT_EQ(occurrences(legend, " ± "), 4u + 1u) << legend;  // four parameters, the data's bars
  char phi_inf[64];
  const int decimals = 1 - static_cast<int>(std::floor(std::log10(f.fit.sigma_phi_inf)));
  std::snprintf(phi_inf, sizeof phi_inf, "Φ∞ = %.*f ± %.*f", decimals, f.fit.phi_inf, decimals,
                f.fit.sigma_phi_inf);
  EXPECT_NE(legend.find(phi_inf), std::string::npos) << phi_inf << "\n" << legend;
  EXPECT_NE(legend.find("mean of 8 of 8 realization(s)"), std::string::npos);
  // A fixed exponent has no error and says so.
  const std::string fixed = server::phi_plot_svg(job, m, server::fit_phi(m, 0, 200, 1.0));
  EXPECT_NE(legend_text(fixed).find("c = 1 (fixed)"), std::string::npos);
}

// Tap 0 (the prepared pack) is drawn, left of a marked break in the log tap axis, with every
// other tap; nothing is left out; both axes carry a unit.
TEST(Results, PhiDrawsTapZeroLeftOfTheAxisBreak) {
  const store::JobRow job = job_row(5, 2, "done");
  const auto m = server::phi_mean(synthetic(2, 20, 0.002));
  const std::string svg = server::phi_plot_svg(job, m, std::nullopt);
  EXPECT_FALSE(test::check_xml(svg).error);
  EXPECT_EQ(svg.find("not shown"), std::string::npos);
  const std::string markers = group_text(svg, "markers");
  EXPECT_EQ(occurrences(markers, "<circle"), m.tap.size());  // taps 0..20, tap 0 among them
  ASSERT_NE(svg.find("<g class=\"axis-break\">"), std::string::npos);
  EXPECT_NE(group_text(svg, "tick-labels").find(">0</text>"), std::string::npos);
  EXPECT_NE(svg.find("tap 0: the prepared pack"), std::string::npos);
  EXPECT_NE(svg.find(">tap n [1]</text>"), std::string::npos);
  EXPECT_NE(svg.find(">Φ [1]</text>"), std::string::npos);
  // Tap 0's marker is left of the break, every other one right of it.
  const auto cx = [&](std::size_t from) {
    const auto at = markers.find("cx=\"", from);
    return std::pair{std::stod(markers.substr(at + 4)), at};
  };
  const std::string cut = group_text(svg, "axis-break");
  const auto dashed = cut.rfind("<path d=\"M");
  const double break_x = std::stod(cut.substr(dashed + 10));
  auto [x0, at] = cx(0);
  EXPECT_LT(x0, break_x);
  for (std::size_t k = 1; k < m.tap.size(); ++k) {
    auto [x, next] = cx(at + 1);
    EXPECT_GT(x, break_x) << "tap " << m.tap[k];
    at = next;
  }
}

// A job without taps (queued, or cancelled before its first tap) says so instead of drawing an
// empty 0-1 box.
TEST(Results, PhiOfAJobWithoutTapsSaysNoTapsYet) {
  const store::JobRow job = job_row(6, 2, "cancelled");
  const std::string svg = server::phi_plot_svg(job, server::phi_mean({}), std::nullopt);
  EXPECT_FALSE(test::check_xml(svg).error);
  EXPECT_NE(svg.find(">no taps yet (job cancelled)</text>"), std::string::npos);
  EXPECT_EQ(svg.find("class=\"tick-labels\""), std::string::npos);
  EXPECT_EQ(svg.find(">1.0</text>"), std::string::npos);
}

// The page of jobs links the newer and the older pages, and says where it is.
TEST(Results, IndexPageLinksTheNeighbouringPages) {
  store::JobRow job;
  job.id = 70;
  job.status = "queued";
  const std::string middle = server::index_html({job}, {{}}, {2, 50, 120});
  EXPECT_NE(middle.find("page 2 of 3 (jobs 51–51 of 120"), std::string::npos);
  EXPECT_NE(middle.find("<a rel=\"prev\" href=\"/?page=1\">"), std::string::npos);
  EXPECT_NE(middle.find("<a rel=\"next\" href=\"/?page=3\">"), std::string::npos);
  const std::string only = server::index_html({job}, {{}});
  EXPECT_NE(only.find("page 1 of 1"), std::string::npos);
  EXPECT_EQ(only.find("?page="), std::string::npos);
}

// While a job runs its last taps pool fewer realizations; the legend gives the range.
TEST(Results, PhiLegendSaysHowManyRealizationsEachMeanPools) {
  const store::JobRow job = job_row(7, 3, "running");
  auto taps = synthetic(2, 6, 0.002);
  taps.push_back(record(2, 0, 0.57));
  const std::string svg = server::phi_plot_svg(job, server::phi_mean(taps), std::nullopt);
  EXPECT_NE(svg.find("mean of 2–3 of 3 realization(s)"), std::string::npos);
}
