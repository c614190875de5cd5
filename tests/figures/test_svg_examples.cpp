// One plot of each of the paper's figure styles, from synthetic data of the paper's shapes (a
// stretched-exponential compaction, k-Gamma Voronoi volumes, a g(r) with peaks at d, sqrt(3) d and
// 2 d, an exponential force tail, fat-tailed displacements, diffusive MSDs). Each must be a
// well-formed document that draws its data, axes and labels (check_drawn); with TAPLAB_SVG_EXAMPLES=DIR set the documents are also written to DIR, to
// be looked at (e.g. rsvg-convert -o fig.png fig.svg).
#include <gtest/gtest.h>

#include <charconv>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <string>
#include <vector>

#include "engine/random.hpp"
#include "observables/compaction_fit.hpp"
#include "observables/histogram.hpp"
#include "observables/voronoi.hpp"
#include "server/figures/svg.hpp"
#include "tests/figures/xml_check.hpp"

using namespace taplab;
using namespace taplab::server::svg;

namespace {

std::string fmt(double v, int decimals) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::fixed, decimals);
  return std::string(buf, r.ptr);
}

double normal(engine::Random& rng) {  // Box-Muller
  const double u = 1.0 - rng.uniform(), w = rng.uniform();
  return std::sqrt(-2.0 * std::log(u)) * std::cos(2.0 * std::numbers::pi * w);
}

// Gamma(shape, 1) for shape = whole + 1/2 * half: a sum of exponentials and a squared normal.
double gamma(engine::Random& rng, int whole, bool half) {
  double g = 0;
  for (int i = 0; i < whole; ++i) g -= std::log(1.0 - rng.uniform());
  if (half) {
    const double z = normal(rng);
    g += 0.5 * z * z;
  }
  return g;
}

std::vector<double> centres(const std::vector<double>& edges) {
  std::vector<double> c;
  for (std::size_t i = 0; i + 1 < edges.size(); ++i) c.push_back(0.5 * (edges[i] + edges[i + 1]));
  return c;
}

// The text between `open` (the start of an element) and the end of that element's group.
std::string group_of(const std::string& svg, const std::string& open) {
  const auto at = svg.find(open);
  if (at == std::string::npos) return {};
  const auto end = svg.find("</g>", at);
  return svg.substr(at, end == std::string::npos ? std::string::npos : end - at);
}

std::size_t count(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (auto at = text.find(what); at != std::string::npos; at = text.find(what, at + what.size())) ++n;
  return n;
}

// What a reader must see: every series drawn (a line or steps as a path; points as markers, at
// least half of those that can be drawn: the others may fall outside the ranges), tick labels on
// both axes, the axis titles and the plot's title. A blank plot fails.
void check_drawn(const std::string& name, const Plot& plot, const std::string& svg) {
  for (std::size_t si = 0; si < plot.series.size(); ++si) {
    const Series& s = plot.series[si];
    const std::string index = std::to_string(si);
    if (s.style == Series::points) {
      std::size_t finite = 0;
      for (std::size_t i = 0; i < s.y.size(); ++i) {
        finite += std::isfinite(s.y[i]) && (!plot.y.log || s.y[i] > 0);
      }
      const std::string markers = group_of(svg, "<g class=\"markers\" data-index=\"" + index + "\"");
      const std::size_t drawn = count(markers, "<circle") + count(markers, "<rect") + count(markers, "<path");
      EXPECT_GE(2 * drawn, finite) << name << ": series " << si << " (" << s.label << ") draws "
                                   << drawn << " of " << finite << " points";
    } else {
      const std::string group = group_of(svg, "<g class=\"series\" data-index=\"" + index + "\"");
      EXPECT_NE(group.find("<path d=\"M"), std::string::npos)
          << name << ": series " << si << " (" << s.label << ") draws no line";
    }
  }
  EXPECT_GE(count(group_of(svg, "<g class=\"tick-labels\""), "<text"), 4u) << name << ": tick labels";
  for (const std::string& label : {plot.title, plot.x.label, plot.y.label}) {
    if (!label.empty() && label.find_first_of("&<>\"") == std::string::npos) {
      EXPECT_NE(svg.find(label), std::string::npos) << name << ": \"" << label << "\" is not drawn";
    }
  }
}

void keep(const std::string& name, const Plot& plot) {
  const std::string svg = render(plot);
  const auto check = taplab::test::check_xml(svg);
  EXPECT_EQ(check.error, std::nullopt) << name << ": " << *check.error;
  check_drawn(name, plot, svg);
  const char* dir = std::getenv("TAPLAB_SVG_EXAMPLES");
  if (!dir || !*dir) return;
  std::filesystem::create_directories(dir);
  std::ofstream(std::filesystem::path(dir) / (name + ".svg"), std::ios::binary) << svg;
}

// Taps where the paper's figures have data: 1..10 every tap, then about 12 per decade.
std::vector<double> tap_numbers(int last) {
  std::vector<double> n;
  for (int k = 1; k <= last;) {
    n.push_back(k);
    k = k < 10 ? k + 1 : static_cast<int>(std::ceil(k * 1.2));
  }
  return n;
}

}  // namespace

TEST(SvgExamples, CompactionOnALogTapAxisWithItsFit) {
  engine::Random rng(1);
  const std::vector<double> n = tap_numbers(300);
  std::vector<double> phi, err;
  for (double k : n) {
    const double truth = observables::stretched_exponential(k, 0.617, 0.57, 18.0, 1.0);
    double sum = 0, sum2 = 0;
    const int realizations = 8;
    for (int r = 0; r < realizations; ++r) {
      const double x = truth + 0.004 * normal(rng);
      sum += x;
      sum2 += x * x;
    }
    const double mean = sum / realizations;
    phi.push_back(mean);
    err.push_back(std::sqrt((sum2 / realizations - mean * mean) / (realizations - 1)));
  }
  const auto fit = observables::fit_stretched_exponential(n, phi, err);
  ASSERT_TRUE(fit.converged) << fit.message;
  Series curve{"fit: Φ∞ = " + fmt(fit.phi_inf, 3) + ", τ = " + fmt(fit.tau, 1) + ", c = " +
                   fmt(fit.c, 2),
               {}, {}, {}, Series::line};
  for (int i = 0; i <= 100; ++i) {
    const double x = std::pow(10.0, 2.5 * i / 100);
    curve.x.push_back(x);
    curve.y.push_back(observables::stretched_exponential(x, fit.phi_inf, fit.phi_0, fit.tau, fit.c));
  }
  Plot p;
  p.title = "Compaction, V = 0.2 cm/s, τ₀ = 0.03 s";
  p.x = {"tap n", "", true, std::pair{1.0, 300.0}};
  p.y = {"Φ", "", false, std::nullopt};
  p.series = {{"Φ(n), 8 realizations", n, phi, err, Series::points}, curve};
  keep("phi_n", p);
}

// Tap 0, the prepared pack, in the slot left of the log axis's break, and a legend entry of
// several lines (the fit with its errors): drawn, marked and labelled.
TEST(SvgExamples, CompactionWithThePreparedPackLeftOfTheAxisBreak) {
  std::vector<double> n = {0}, phi = {0.570};
  for (double k : tap_numbers(300)) {
    n.push_back(k);
    phi.push_back(observables::stretched_exponential(k, 0.617, 0.57, 18.0, 1.0));
  }
  Plot p;
  p.title = "Compaction from the prepared pack";
  p.x = {"tap n", "1", true, std::nullopt, /*zero_slot=*/true};
  p.y = {"Φ", "1", false, std::nullopt};
  p.series = {{"Φ(n)", n, phi, {}, Series::points},
              {"fit: χ²/dof = 1.1 (40 dof)\nΦ∞ = 0.6170 ± 0.0004\nτ = 18.0 ± 0.6 taps", {1, 300},
               {0.58, 0.617}, {}, Series::line}};
  keep("phi_n_tap0", p);
  const std::string svg = render(p);
  EXPECT_EQ(svg.find("not shown"), std::string::npos);
  EXPECT_NE(svg.find("<g class=\"axis-break\">"), std::string::npos);
  EXPECT_NE(group_of(svg, "<g class=\"tick-labels\"").find(">0</text>"), std::string::npos);
  const std::string markers = group_of(svg, "<g class=\"markers\" data-index=\"0\"");
  EXPECT_EQ(count(markers, "<circle"), n.size());
  const std::string legend = svg.substr(svg.find("<g class=\"legend\""));  // holds marker groups
  for (const char* line : {">fit: χ²/dof = 1.1 (40 dof)</text>", ">Φ∞ = 0.6170 ± 0.0004</text>",
                           ">τ = 18.0 ± 0.6 taps</text>"})
    EXPECT_NE(legend.find(line), std::string::npos) << line;
  EXPECT_NE(svg.find(">tap n [1]</text>"), std::string::npos);
  // The axis titles are larger than the tick labels.
  EXPECT_NE(svg.find("class=\"axis-title\" font-size=\"15\""), std::string::npos);
}

// Nothing to draw: the message, not an empty 0-1 box with ticks.
TEST(SvgExamples, AnEmptyPlotSaysWhy) {
  Plot p;
  p.title = "nothing yet";
  p.x = {"tap n", "1", true, std::nullopt, true};
  p.y = {"Φ", "1", false, std::nullopt};
  p.series = {{"Φ(n)", {}, {}, {}, Series::points}};
  p.empty_text = "no taps yet";
  const std::string svg = render(p);
  EXPECT_EQ(taplab::test::check_xml(svg).error, std::nullopt);
  EXPECT_NE(svg.find(">no taps yet</text>"), std::string::npos);
  EXPECT_EQ(svg.find("tick-labels"), std::string::npos);
  EXPECT_EQ(svg.find("class=\"legend\""), std::string::npos);
}

TEST(SvgExamples, VoronoiVolumesOfSeveralTapsAndTheirCollapse) {
  engine::Random rng(2);
  const double v_min = 0.694, k = 12;
  Plot pv, collapse;
  pv.title = "Voronoi volumes P(v)";
  pv.x = {"v", "cm³", false, std::nullopt};
  pv.y = {"P(v)", "cm⁻³", false, std::nullopt};
  collapse.title = "Collapse σ_v P(v)";
  collapse.x = {"(v − ⟨v⟩)/σ_v", "", false, std::nullopt};
  collapse.y = {"σ_v P(v)", "", false, std::nullopt};
  const double phis[] = {0.576, 0.596, 0.612};
  const int taps[] = {1, 10, 100};
  for (int t = 0; t < 3; ++t) {
    const double mean = std::numbers::pi / 6 / phis[t], theta = (mean - v_min) / k;
    std::vector<double> v;
    for (int i = 0; i < 1600; ++i) v.push_back(v_min + theta * gamma(rng, 12, false));
    const auto st = observables::voronoi_stats(v, 30, v_min);  // Aste's v_min = 0.694 d^3
    const std::string label = "n = " + std::to_string(taps[t]) + ", k = " + fmt(st.k, 1);
    pv.series.push_back({label, st.p_v.edges, st.p_v.density, {}, Series::steps});
    collapse.series.push_back({"n = " + std::to_string(taps[t]), centres(st.collapsed.edges),
                               st.collapsed.density, {}, Series::points});
  }
  // The k-Gamma law in reduced form: x = (v - <v>)/sigma, y = k + sqrt(k) x ~ Gamma(k, 1).
  Series law{"k-Gamma, k = 12", {}, {}, {}, Series::line};
  for (int i = 0; i <= 120; ++i) {
    const double x = -3.4 + 8.0 * i / 120, y = k + std::sqrt(k) * x;
    law.x.push_back(x);
    law.y.push_back(y <= 0 ? 0.0
                           : std::sqrt(k) * std::exp((k - 1) * std::log(y) - y - std::lgamma(k)));
  }
  collapse.series.push_back(law);
  keep("p_v", pv);
  keep("collapse", collapse);
}

TEST(SvgExamples, RadialDistribution) {
  Series g{"bulk grains, 8 < z < 10 cm", {}, {}, {}, Series::line};
  for (int i = 0; i <= 400; ++i) {
    const double r = 4.0 * i / 400;
    double y = 0;
    if (r >= 0.995) {
      y = 1 + 5.5 * std::exp(-(r - 1) / 0.025) + 0.9 * std::exp(-std::pow((r - std::sqrt(3.0)) / 0.07, 2)) +
          0.75 * std::exp(-std::pow((r - 2) / 0.05, 2)) - 0.45 * std::exp(-std::pow((r - 1.45) / 0.18, 2)) -
          0.25 * std::exp(-std::pow((r - 2.45) / 0.2, 2)) + 0.12 * std::cos(2 * std::numbers::pi * (r - 3) / 0.95) * std::exp(-(r - 2.6));
    }
    g.x.push_back(r);
    g.y.push_back(y);
  }
  Plot p;
  p.title = "Radial distribution function";
  p.x = {"r / d", "", false, std::pair{0.0, 4.0}};
  p.y = {"g(r)", "", false, std::nullopt};
  p.series = {g};
  keep("g_r", p);
}

TEST(SvgExamples, ForceDistributionOnALogAxis) {
  engine::Random rng(3);
  std::vector<double> f;
  for (int i = 0; i < 6000; ++i) f.push_back(gamma(rng, 1, true) / 1.5);  // mean 1
  const auto h = observables::histogram(f, 30, std::pair{0.0, 6.0});
  // The exponential tail, ln P = a - beta x, fitted by least squares over the bins with x > 1.
  const std::vector<double> x = centres(h.edges);
  double sx = 0, sy = 0, sxx = 0, sxy = 0, m = 0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    if (x[i] <= 1 || h.density[i] <= 0) continue;
    const double ly = std::log(h.density[i]);
    sx += x[i];
    sy += ly;
    sxx += x[i] * x[i];
    sxy += x[i] * ly;
    ++m;
  }
  const double beta = -(m * sxy - sx * sy) / (m * sxx - sx * sx), a = (sy + beta * sx) / m;
  Series tail{"exp(−β f/⟨f⟩) tail, β = " + fmt(beta, 2), {}, {}, {}, Series::line};
  for (int i = 0; i <= 20; ++i) {
    const double xi = 1.0 + 5.0 * i / 20;
    tail.x.push_back(xi);
    tail.y.push_back(std::exp(a - beta * xi));
  }
  Plot p;
  p.title = "Normal contact forces, contacts with 8 < z < 10 cm";
  p.x = {"f/⟨f⟩", "", false, std::nullopt};
  p.y = {"P(f/⟨f⟩)", "", true, std::nullopt};
  p.series = {{"P(f/⟨f⟩)", x, h.density, {}, Series::points}, tail};
  keep("p_f", p);
}

TEST(SvgExamples, DisplacementDistributionOnALogAxis) {
  engine::Random rng(4);
  Plot p;
  p.title = "Vertical displacements in one tap";
  p.x = {"Δz", "cm", false, std::nullopt};
  p.y = {"P(Δz)", "cm⁻¹", true, std::nullopt};
  const int taps[] = {10, 100};
  for (int t = 0; t < 2; ++t) {
    std::vector<double> dz;
    const double scale = t == 0 ? 0.03 : 0.015;
    for (int i = 0; i < 1600; ++i) {
      // A Gaussian core with a fat tail: a scale mixture of Gaussians.
      const double s = rng.uniform() < 0.85 ? scale : 4 * scale;
      dz.push_back(s * normal(rng) - 0.2 * scale);
    }
    const auto h = observables::histogram(dz, 40, std::pair{-0.3, 0.3});
    p.series.push_back({"n = " + std::to_string(taps[t]), h.edges, h.density, {}, Series::steps});
  }
  keep("p_dz", p);
}

TEST(SvgExamples, MeanSquareDisplacementOnLogLog) {
  engine::Random rng(5);
  Plot p;
  p.title = "Mean square displacement from t_w = 3τ";
  p.x = {"t", "taps", true, std::nullopt};
  p.y = {"⟨r²(t)⟩", "cm²", true, std::nullopt};
  const double velocities[] = {0.1, 0.2, 0.4};
  const double D[] = {2e-5, 4.5e-5, 1e-4};
  const std::vector<double> t = tap_numbers(200);
  std::vector<Series> fits;
  for (int k = 0; k < 3; ++k) {
    Series s{"V = " + fmt(velocities[k], 1) + " cm/s", t, {}, {}, Series::points};
    Series fit{"6Dt, D = " + fmt(D[k] * 1e5, 1) + "×10⁻⁵ cm²/tap", {t.front(), t.back()},
               {6 * D[k] * t.front(), 6 * D[k] * t.back()}, {}, Series::line};
    for (double x : t) {
      const double r2 = 6 * D[k] * x * (1 + 0.08 * normal(rng)) + 1e-5 * (k + 1);
      s.y.push_back(r2);
      s.y_err.push_back(0.1 * r2);
    }
    p.series.push_back(s);
    fits.push_back(fit);
  }
  for (auto& f : fits) p.series.push_back(f);
  keep("msd", p);
}
