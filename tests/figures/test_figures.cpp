// The figures added for the paper's heterogeneity, correlation, trajectory and kurtosis figures,
// and the renderer's pieces they use (panels, notes, colours and dashes given per series). Inputs
// have the shape of the service's pooled results (docs/OBSERVABLES.md); every document must be
// well-formed, and the checks look at what the figure must show: one curve per tap or fraction,
// the right axes and units, error bars where the data has them, the reference curves and notes.
#include <gtest/gtest.h>

#include <cmath>
#include <set>
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

#include "engine/vec3.hpp"
#include "server/figures/results.hpp"
#include "server/figures/svg.hpp"
#include "tests/figures/xml_check.hpp"

using namespace taplab;
using nlohmann::json;
using server::svg::Plot;
using server::svg::Series;
using taplab::test::check_xml;

namespace {

using taplab::test::count;

std::string group(const std::string& svg, const std::string& cls, int index) {
  const std::string tag = "<g class=\"" + cls + "\" data-index=\"" + std::to_string(index) + "\"";
  const std::size_t g = svg.find(tag);
  if (g == std::string::npos) return "";
  return svg.substr(g, svg.find("</g>", g) - g);
}

// Markers drawn for series `index` (each marker is one element ending in "/>").
std::size_t marker_count(const std::string& svg, int index) {
  return count(group(svg, "markers", index), "/>");
}

// Error bars of series `index`: each bar is a vertical stroke and up to two caps, 3 subpaths when
// it fits the plot.
std::size_t error_subpaths(const std::string& svg, int index) {
  const std::string g = group(svg, "series", index);
  const std::size_t p = g.find("<path d=\"");
  if (p == std::string::npos || g.find("stroke-width=\"1\"", p) == std::string::npos) return 0;
  const std::string d = g.substr(p + 9, g.find('"', p + 9) - p - 9);
  return count(d, "M");
}

std::string legend(const std::string& svg) {
  const std::size_t g = svg.find("<g class=\"legend\"");
  return g == std::string::npos ? "" : svg.substr(g);
}

void well_formed(const std::string& svg) {
  const auto check = check_xml(svg);
  ASSERT_EQ(check.error, std::nullopt) << *check.error;
  EXPECT_EQ(check.root, "svg");
  EXPECT_EQ(svg.find("<script"), std::string::npos);
}

// A pooled heterogeneity result: xi_p per fraction, and their scatter over the realizations.
json heterogeneity(int tap, std::vector<double> xi, double error) {
  const std::vector<double> p = {0.01, 0.02, 0.05, 0.1};
  json fractions = json::array(), means = json::object();
  for (std::size_t k = 0; k < p.size(); ++k) {
    fractions.push_back({{"p", p[k]}, {"xi", xi[k]}});
    means["/fractions/" + std::to_string(k) + "/xi"] = {{"mean", xi[k]}, {"standard_error", error}, {"n", 4}};
  }
  return {{"observable", "heterogeneity"}, {"tap", {tap}}, {"fractions", fractions}, {"realization_means", means}};
}

// A pooled correlations result with `bins` bins, bin 2 empty (null mean, as the store has it).
json correlations(int bins, double slope) {
  json j = {{"observable", "correlations"}};
  for (const char* member : {"displacement_vs_free_volume", "displacement_vs_compression", "compression_vs_volume"}) {
    json centre = json::array(), mean = json::array(), se = json::array(), n = json::array();
    for (int k = 0; k < bins; ++k) {
      centre.push_back(0.1 + 0.05 * k);
      mean.push_back(k == 2 ? json(nullptr) : json(0.01 * (k + 1)));
      se.push_back(k == 2 || k == 3 ? json(nullptr) : json(0.001));
      n.push_back(k == 2 ? 0 : (k == 3 ? 1 : 10));
    }
    j[member] = {{"centre", centre}, {"mean", mean}, {"standard_error", se}, {"count", n}};
    j["fits"][member] = {{"slope", slope}, {"intercept", 0.0}};
  }
  return j;
}

}  // namespace

TEST(Figures, HeterogeneityAgainstPHasOneCurvePerTapAndTheRandomExpectation) {
  const std::vector<std::pair<int, json>> by_tap = {{1, heterogeneity(1, {1.4, 1.1, 0.8, 0.5}, 0.1)},
                                                   {10, heterogeneity(10, {1.2, 0.9, 0.7, 0.4}, 0.1)}};
  const std::string svg = server::observable_plot_svg(7, "heterogeneity", "", by_tap);
  well_formed(svg);
  EXPECT_NE(svg.find(">p [%]</text>"), std::string::npos);
  EXPECT_NE(svg.find(">ξ_p [1]</text>"), std::string::npos);
  // p = 1 % ... 10 % on a log axis: its decades are labelled.
  EXPECT_NE(svg.find(">1</text>"), std::string::npos);
  EXPECT_NE(svg.find(">10</text>"), std::string::npos);
  const std::string key = legend(svg);
  EXPECT_NE(key.find(">tap 1</text>"), std::string::npos);
  EXPECT_NE(key.find(">tap 10</text>"), std::string::npos);
  EXPECT_NE(key.find("random choice of n_p grains: ξ_p = 0"), std::string::npos);
  EXPECT_EQ(marker_count(svg, 0), 4u);
  EXPECT_EQ(marker_count(svg, 1), 4u);
  EXPECT_EQ(error_subpaths(svg, 0), 4u * 3u);
  // The reference is a dashed line at xi = 0, and the note says why 0 is the random expectation.
  EXPECT_NE(group(svg, "series", 2).find("stroke-dasharray=\"6 4\""), std::string::npos);
  EXPECT_NE(svg.find("exact mean for"), std::string::npos);
  // One realization: no scatter, no error bars.
  const std::string single = server::observable_plot_svg(
      7, "heterogeneity", "", {{1, heterogeneity(1, {1.4, 1.1, 0.8, 0.5}, std::nan(""))}});
  EXPECT_EQ(error_subpaths(single, 0), 0u);
}

TEST(Figures, HeterogeneityAgainstTapsHasOneCurvePerFraction) {
  std::vector<std::pair<int, json>> by_tap;
  for (int n : {1, 2, 5, 10, 20, 50}) by_tap.emplace_back(n, heterogeneity(n, {1.5, 1.0, 0.7, 0.5}, 0.05));
  const std::string svg = server::observable_plot_svg(7, "heterogeneity", "taps", by_tap);
  well_formed(svg);
  EXPECT_NE(svg.find(">tap n [1]</text>"), std::string::npos);
  const std::string key = legend(svg);
  for (const char* p : {"p = 1 %", "p = 2 %", "p = 5 %", "p = 10 %"}) EXPECT_NE(key.find(p), std::string::npos) << p;
  // The paper lists the fractions from top (p = 1 %, the largest xi) to bottom: largest p first here.
  EXPECT_LT(key.find("p = 10 %"), key.find("p = 1 %<"));
  for (int s = 0; s < 4; ++s) EXPECT_EQ(marker_count(svg, s), 6u) << s;
}

TEST(Figures, CorrelationPanelsHaveTheirAxesErrorBarsAndSlopes) {
  const std::vector<std::pair<int, json>> by_tap = {{1, correlations(6, 0.05)}, {300, correlations(6, -0.002)}};
  struct View {
    const char* view;
    const char* x;
    const char* y;
  };
  for (const View v : {View{"", "V_F = v − πd³/6 [d³]", "⟨Δ⟩ [d]"}, View{"compression", "C [m g]", "⟨Δ⟩ [d]"},
                       View{"volume", "v [d³]", "⟨C⟩ [m g]"}}) {
    const std::string svg = server::observable_plot_svg(3, "correlations", v.view, by_tap);
    well_formed(svg);
    EXPECT_NE(svg.find(std::string(">") + v.x + "</text>"), std::string::npos) << v.view;
    EXPECT_NE(svg.find(std::string(">") + v.y + "</text>"), std::string::npos) << v.view;
    // The empty bin is left out; the bin of one grain has a mean but no error bar.
    EXPECT_EQ(marker_count(svg, 0), 5u) << v.view;
    EXPECT_EQ(error_subpaths(svg, 0), 4u * 3u) << v.view;
    EXPECT_NE(legend(svg).find("tap 1 (slope 0.05)"), std::string::npos) << v.view;
    EXPECT_NE(legend(svg).find("tap 300 (slope -0.002)"), std::string::npos) << v.view;
  }
  EXPECT_THROW(server::observable_plot_svg(3, "correlations", "sideways", by_tap), std::invalid_argument);
}

TEST(Figures, TrajectoriesAreDrawnRelativeToTheirStartInDiameters) {
  // Grain 4 moves 0.1 cm in x and -0.2 cm in z per tap; with d = 0.5 cm that is 0.2 d and -0.4 d.
  json path = json::array();
  for (int k = 0; k <= 5; ++k) path.push_back({1.0 + 0.1 * k, 2.0, 3.0 - 0.2 * k});
  const json result = {{"observable", "trajectories"},
                       {"realization", 1},
                       {"first_tap", 0},
                       {"last_tap", 5},
                       {"grains", {{{"grain", 4}, {"positions", path}, {"cage_size", 0.6}, {"net_displacement", 2.2}}}}};
  const std::string xz = server::trajectories_plot_svg(9, "", result, 0.5);
  well_formed(xz);
  EXPECT_NE(xz.find(">x − x(0) [d]</text>"), std::string::npos);
  EXPECT_NE(xz.find(">z − z(0) [d]</text>"), std::string::npos);
  EXPECT_NE(xz.find("realization 1"), std::string::npos);
  // Relative to the start in d: x runs 0 .. 1 d and z 0 .. -2 d, so the axes end there.
  EXPECT_NE(xz.find(">1.0</text>"), std::string::npos);
  EXPECT_NE(xz.find(">−2.0</text>"), std::string::npos);
  EXPECT_NE(legend(xz).find("grain 4 (cage 0.6 d, net 2.2 d)"), std::string::npos);
  const std::string z = server::trajectories_plot_svg(9, "z", result, 0.5);
  well_formed(z);
  EXPECT_NE(z.find(">z [cm]</text>"), std::string::npos);
  EXPECT_NE(z.find(">tap n [1]</text>"), std::string::npos);
  const std::string xy = server::trajectories_plot_svg(9, "xy", result, 0.5);
  EXPECT_NE(xy.find(">y − y(0) [d]</text>"), std::string::npos);
  EXPECT_THROW(server::trajectories_plot_svg(9, "sideways", result, 0.5), std::invalid_argument);
  EXPECT_THROW(server::trajectories_plot_svg(9, "", result, 0.0), std::invalid_argument);
}

TEST(Figures, KurtosisSinceN0DecaysTowardsTheGaussianLine) {
  json t = json::array(), h = json::array(), z = json::array();
  for (int k = 1; k <= 50; ++k) {
    t.push_back(k);
    h.push_back(2.8 / k);
    z.push_back(k == 7 ? json(nullptr) : json(4.3 / k));
  }
  const json msd = {{"observable", "msd"}, {"t_w", 100}, {"t", t}, {"alpha2", {{"h", h}, {"z", z}}}, {"realizations", 4}};
  const std::string svg = server::kurtosis_plot_svg(2, msd);
  well_formed(svg);
  EXPECT_NE(svg.find("since tap 100"), std::string::npos);
  EXPECT_NE(svg.find(">n − n₀ [taps]</text>"), std::string::npos);
  EXPECT_EQ(marker_count(svg, 0), 50u);
  EXPECT_EQ(marker_count(svg, 1), 49u);  // the undefined value is not drawn
  EXPECT_NE(legend(svg).find("Gaussian: α₂ = 0"), std::string::npos);
  EXPECT_NE(svg.find("4 realization(s)"), std::string::npos);
}

TEST(Figures, SingleTapKurtosisAgainstTheTap) {
  std::vector<std::pair<int, json>> by_tap;
  for (int n : {1, 2, 3, 10}) {
    json r = {{"alpha2", {{"h", 2.8}, {"z", 4.3}}},
              {"realization_means", {{"/alpha2/h", {{"standard_error", 0.1}}}, {"/alpha2/z", {{"standard_error", 0.2}}}}}};
    by_tap.emplace_back(n, r);
  }
  const std::string svg = server::observable_plot_svg(2, "displacements", "alpha2", by_tap);
  well_formed(svg);
  EXPECT_EQ(marker_count(svg, 0), 4u);
  EXPECT_EQ(marker_count(svg, 1), 4u);
  EXPECT_EQ(error_subpaths(svg, 1), 4u * 3u);
}

TEST(Figures, NotesAreWrappedToTheDocumentWidth) {
  Plot p;
  p.series = {{"a", {0, 1}, {0, 1}, {}, Series::line}};
  std::string note;
  for (int k = 0; k < 40; ++k) note += "word" + std::to_string(k) + " ";
  p.notes = {note};
  const std::string svg = render(p);
  well_formed(svg);
  // Every line of the note fits: at most (640 - 90) px of 6 px characters (10 px font).
  std::size_t lines = 0;
  for (std::size_t at = svg.find("fill=\"#555555\">"); at != std::string::npos;
       at = svg.find("fill=\"#555555\">", at + 1)) {
    const std::size_t start = at + 15, end = svg.find("</text>", start);
    EXPECT_LE(end - start, 92u);
    ++lines;
  }
  EXPECT_GE(lines, 3u);
  EXPECT_NE(svg.find("word39"), std::string::npos);
}

TEST(Figures, ColourAndDashGivenPerSeries) {
  Plot p;
  Series data{"data", {1, 2, 3}, {1, 2, 3}, {}, Series::points};
  data.colour = 2;
  Series fit{"fit", {1, 3}, {1, 3}, {}, Series::line};
  fit.colour = 2;
  fit.dashed = true;
  p.series = {data, fit};
  const std::string svg = render(p);
  well_formed(svg);
  // Both in the third palette colour (#009E73), the fit dashed; the markers take its shape.
  EXPECT_NE(svg.find("<g class=\"markers\" data-index=\"0\" fill=\"#009E73\">"), std::string::npos);
  const std::string line = group(svg, "series", 1);
  EXPECT_NE(line.find("stroke=\"#009E73\""), std::string::npos);
  EXPECT_NE(line.find("stroke-dasharray=\"6 4\""), std::string::npos);
  EXPECT_NE(group(svg, "markers", 0).find("<path"), std::string::npos);  // shape 2: a triangle
}

TEST(Figures, PanelsNestTheirPlotsSideBySide) {
  Plot a, b, c;
  a.title = "left";
  b.title = "right";
  c.title = "below";
  a.series = {{"a", {0, 1}, {0, 1}, {}, Series::line}};
  b.series = {{"b", {0, 1}, {1, 0}, {}, Series::line}};
  c.series = {{"c", {0, 1}, {1, 1}, {}, Series::line}};
  const std::string svg = server::svg::render_panels({a, b, c}, 2, "three panels");
  const auto check = check_xml(svg);
  ASSERT_EQ(check.error, std::nullopt) << *check.error;
  std::vector<std::pair<std::string, std::string>> places;
  std::set<std::string> clips;
  for (const auto& e : check.elements) {
    if (e.name == "svg" && &e != &check.elements.front()) {
      std::string x, y;
      for (const auto& [k, v] : e.attributes) {
        if (k == "x") x = v;
        if (k == "y") y = v;
      }
      places.emplace_back(x, y);
    }
    if (e.name == "clipPath")
      for (const auto& [k, v] : e.attributes)
        if (k == "id") clips.insert(v);
  }
  // Two columns of 640 px under a 28 px heading; the third panel starts the second row.
  ASSERT_EQ(places.size(), 3u);
  EXPECT_EQ(places[0], (std::pair<std::string, std::string>{"0", "28"}));
  EXPECT_EQ(places[1], (std::pair<std::string, std::string>{"640", "28"}));
  EXPECT_EQ(places[2], (std::pair<std::string, std::string>{"0", "448"}));
  EXPECT_EQ(clips.size(), 3u);  // distinct clip ids: the panels do not clip one another
  EXPECT_NE(svg.find("width=\"1280\" height=\"868\""), std::string::npos);
  EXPECT_EQ(count(svg, "<?xml"), 1u);
  EXPECT_THROW(server::svg::render_panels({}, 2), std::invalid_argument);
  EXPECT_THROW(server::svg::render_panels({a}, 0), std::invalid_argument);
}

TEST(Figures, FastestGrainsOnePanelPerFraction) {
  // 60 bulk grains on a line in x; grain i moved i / 100 d, so the fastest are the last ones.
  std::vector<engine::Vec3> bulk;
  std::vector<double> moved;
  for (int i = 0; i < 60; ++i) {
    bulk.push_back({0.1 * i + 10.0, 0.5, 2.0 + 0.01 * i});  // x beyond the 5 cm base: wrapped
    moved.push_back(i / 100.0);
  }
  const std::string svg = server::fast_grains_plot_svg(4, 9, 1, bulk, moved, 5.0, {0.01, 0.05, 0.1, 0.5});
  well_formed(svg);
  EXPECT_EQ(count(svg, "<svg "), 1u + 4u);
  // n_p = round(p N), at least 2: 2, 3, 6 and 30 of 60.
  for (const char* t : {"p = 1 %: the 2 fastest of 60", "p = 5 %: the 3 fastest of 60",
                        "p = 10 %: the 6 fastest of 60", "p = 50 %: the 30 fastest of 60"})
    EXPECT_NE(svg.find(t), std::string::npos) << t;
  EXPECT_NE(svg.find("realization 1: the grains that moved most in tap 9"), std::string::npos);
  // Per panel, the fast series (index 1) has n_p markers and the rest (index 0) N - n_p.
  std::size_t at = 0;
  for (std::size_t n_p : {2u, 3u, 6u, 30u}) {
    at = svg.find("<svg x=", at + 1);
    const std::string panel = svg.substr(at, svg.find("</svg>", at) - at);
    EXPECT_EQ(marker_count(panel, 1), n_p);
    EXPECT_EQ(marker_count(panel, 0), 60u - n_p);
  }
  // x is wrapped into the base: no tick label beyond 5 cm.
  EXPECT_EQ(svg.find(">10</text>"), std::string::npos);
  EXPECT_THROW(server::fast_grains_plot_svg(4, 9, 1, bulk, {0.1}, 5.0, {0.1}), std::invalid_argument);
  EXPECT_THROW(server::fast_grains_plot_svg(4, 9, 1, {bulk[0]}, {0.1}, 5.0, {0.1}), std::invalid_argument);
}

// Distributions carry the unit of their density, and say how much each curve pools.
TEST(Figures, DistributionsHaveUnitsAndSayWhatTheyPool) {
  auto pooled = [](int tap, int grains) {
    const json h = {{"edges", {0.5, 0.6, 0.7, 0.8}}, {"density", {1.0, 5.0, 2.0}}};
    return json{{"observable", "voronoi"}, {"tap", {tap}}, {"p_v", h}, {"p_dz", h},
                {"realizations", 3}, {"bulk", {{"grains", grains}}}};
  };
  const std::vector<std::pair<int, json>> by_tap = {{1, pooled(1, 900)}, {10, pooled(10, 912)}};
  const std::string v = server::observable_plot_svg(2, "voronoi", "", by_tap);
  EXPECT_NE(v.find(">P(v) [d⁻³]</text>"), std::string::npos);
  EXPECT_NE(v.find(">v [d³]</text>"), std::string::npos);
  EXPECT_NE(v.find("each curve pools 3 realization(s), 900–912 Voronoi cells (bulk grains)"),
            std::string::npos);
  const std::string dz = server::observable_plot_svg(2, "displacements", "", by_tap);
  EXPECT_NE(dz.find(">P(Δz) [d⁻¹]</text>"), std::string::npos);
  EXPECT_NE(dz.find("900–912 bulk grains"), std::string::npos);
}
