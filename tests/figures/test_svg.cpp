// The SVG renderer: well-formed documents, 1-2-5 and decade ticks, escaping, gaps at points that
// cannot be drawn, notes for log axes, and byte-identical output for identical plots.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "server/figures/svg.hpp"
#include "tests/figures/xml_check.hpp"

using namespace taplab::server::svg;
using taplab::test::check_xml;

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

using taplab::test::count;

// The `d` of the first path inside the group of series `index`.
std::string series_path(const std::string& svg, int index) {
  const std::string tag = "<g class=\"series\" data-index=\"" + std::to_string(index) + "\">";
  const std::size_t g = svg.find(tag);
  if (g == std::string::npos) return "";
  const std::size_t end = svg.find("</g>", g);
  const std::size_t p = svg.find("<path d=\"", g);
  if (p == std::string::npos || p > end) return "";
  const std::size_t q = svg.find('"', p + 9);
  return svg.substr(p + 9, q - p - 9);
}

// The markers group of series `index`.
std::string markers(const std::string& svg, int index) {
  const std::string tag = "<g class=\"markers\" data-index=\"" + std::to_string(index) + "\"";
  const std::size_t g = svg.find(tag);
  if (g == std::string::npos) return "";
  return svg.substr(g, svg.find("</g>", g) - g);
}

double mantissa(double step) { return step / std::pow(10.0, std::floor(std::log10(step) + 1e-9)); }

bool is_multiple(double v, double step) {
  const double k = v / step;
  return std::abs(k - std::round(k)) < 1e-9;
}

bool is_power_of_ten(double v) {
  const double l = std::log10(v);
  const long k = std::lround(l);
  return std::abs(l - k) < 1e-12 && v == std::stod("1e" + std::to_string(k));
}

Plot sample_plot() {
  Plot p;
  p.title = "P(v) after 3 taps";
  p.x = {"v", "cm³", false, std::nullopt};
  p.y = {"P(v)", "cm⁻³", false, std::nullopt};
  Series a{"tap 1", {0.6, 0.7, 0.8, 0.9, 1.0}, {0.5, 2.0, 3.5, 2.2, 0.4}, {0.1, 0.2, 0.3, 0.2, 0.1},
           Series::points};
  Series b{"tap 10", {0.6, 0.7, 0.8, 0.9, 1.0}, {0.8, 2.8, 3.0, 1.5, 0.2}, {}, Series::line};
  Series c{"tap 100", {0.55, 0.65, 0.75, 0.85, 0.95, 1.05}, {1, 3, 3.2, 1.2, 0.3}, {}, Series::steps};
  p.series = {a, b, c};
  return p;
}

}  // namespace

TEST(XmlCheck, CatchesBrokenDocuments) {
  // The checker itself must not pass everything.
  EXPECT_FALSE(check_xml("<?xml version=\"1.0\"?>\n<svg><g></svg>").error == std::nullopt);
  EXPECT_FALSE(check_xml("<?xml version=\"1.0\"?>\n<svg>a < b</svg>").error == std::nullopt);
  EXPECT_FALSE(check_xml("<?xml version=\"1.0\"?>\n<svg>a & b</svg>").error == std::nullopt);
  EXPECT_FALSE(check_xml("<?xml version=\"1.0\"?>\n<svg a=\"1\" a=\"2\"/>").error == std::nullopt);
  EXPECT_FALSE(check_xml("<?xml version=\"1.0\"?>\n<svg a=1/>").error == std::nullopt);
  EXPECT_FALSE(check_xml("<?xml version=\"1.0\"?>\n<svg/><svg/>").error == std::nullopt);
  EXPECT_FALSE(check_xml("<?xml version=\"1.0\"?>\n<svg>\x01</svg>").error == std::nullopt);
  EXPECT_FALSE(check_xml("<?xml version=\"1.0\"?>\n<svg>\xC3</svg>").error == std::nullopt);
  EXPECT_FALSE(check_xml("<svg/>").error == std::nullopt);
  const auto ok = check_xml("<?xml version=\"1.0\"?>\n<svg x=\"&amp;&#38;&#x26;\"><a/>t&lt;</svg>\n");
  EXPECT_EQ(ok.error, std::nullopt) << *ok.error;
  EXPECT_EQ(ok.root, "svg");
}

TEST(Svg, DocumentIsWellFormedSvg) {
  const std::string svg = render(sample_plot());
  const auto check = check_xml(svg);
  ASSERT_EQ(check.error, std::nullopt) << *check.error;
  EXPECT_EQ(check.root, "svg");
  const auto& root = check.elements.front();
  EXPECT_NE(std::find(root.attributes.begin(), root.attributes.end(),
                      std::pair<std::string, std::string>{"xmlns", "http://www.w3.org/2000/svg"}),
            root.attributes.end());
  EXPECT_EQ(svg.find("<script"), std::string::npos);
  // Axis titles carry their units.
  EXPECT_NE(svg.find(">v [cm³]</text>"), std::string::npos);
  EXPECT_NE(svg.find(">P(v) [cm⁻³]</text>"), std::string::npos);
}

TEST(Svg, LegendHasOneEntryPerSeriesInDistinctColours) {
  Plot p;
  for (int i = 0; i < 7; ++i)
    p.series.push_back({"s" + std::to_string(i), {0, 1}, {0, double(i)}, {}, Series::line});
  const std::string svg = render(p);
  const std::size_t g = svg.find("<g class=\"legend\"");
  ASSERT_NE(g, std::string::npos);
  const std::string legend = svg.substr(g, svg.find("</g>\n</svg>", g) - g);
  EXPECT_EQ(count(legend, "<text "), 7u);
  std::set<std::string> colours;
  for (int i = 0; i < 7; ++i) {
    const std::string d = series_path(svg, i);
    ASSERT_FALSE(d.empty());
    const std::size_t at = svg.find("d=\"" + d + "\"");
    const std::size_t s = svg.find("stroke=\"", at);
    colours.insert(svg.substr(s + 8, 7));
  }
  EXPECT_EQ(colours.size(), 7u);
}

TEST(Svg, LinearTicksAreOneTwoFiveStepsCoveringTheRange) {
  const Ticks t = linear_ticks(0.013, 0.987, 6, true);
  EXPECT_EQ(t.major, (std::vector<double>{0, 0.2, 0.4, 0.6, 0.8, 1.0}));
  EXPECT_DOUBLE_EQ(t.step, 0.2);
  EXPECT_EQ(t.lo, 0);
  EXPECT_EQ(t.hi, 1);
  // Over many ranges and magnitudes: the step is 1, 2 or 5 x 10^k, every tick a multiple of it,
  // the ticks cover the data (auto range) or lie inside the given range, about `target` of them.
  for (double scale : {1e-7, 1e-3, 0.37, 1.0, 42.0, 1e4, 3e8}) {
    for (double lo : {-3.3, -1.0, 0.0, 0.123, 2.5}) {
      for (double width : {0.011, 0.5, 1.0, 7.7, 99.0}) {
        const double a = lo * scale, b = (lo + width) * scale;
        for (bool extend : {true, false}) {
          const Ticks k = linear_ticks(a, b, 6, extend);
          const double m = mantissa(k.step);
          EXPECT_TRUE(std::abs(m - 1) < 1e-9 || std::abs(m - 2) < 1e-9 || std::abs(m - 5) < 1e-9)
              << a << " " << b << " step " << k.step;
          ASSERT_GE(k.major.size(), 3u) << a << " " << b;
          EXPECT_LE(k.major.size(), 11u) << a << " " << b;
          for (std::size_t i = 0; i < k.major.size(); ++i) {
            EXPECT_TRUE(is_multiple(k.major[i], k.step)) << k.major[i] << " step " << k.step;
            if (i) {
              EXPECT_NEAR(k.major[i] - k.major[i - 1], k.step, 1e-9 * k.step);
            }
          }
          if (extend) {
            EXPECT_LE(k.lo, a);
            EXPECT_GE(k.hi, b);
            EXPECT_LE(k.major.front(), a + 1e-9 * k.step);
            EXPECT_GE(k.major.back(), b - 1e-9 * k.step);
            EXPECT_GT(k.major.front(), a - k.step);
            EXPECT_LT(k.major.back(), b + k.step);
          } else {
            EXPECT_GE(k.major.front(), a - 1e-9 * k.step);
            EXPECT_LE(k.major.back(), b + 1e-9 * k.step);
            EXPECT_EQ(k.lo, a);
            EXPECT_EQ(k.hi, b);
          }
        }
      }
    }
  }
}

TEST(Svg, LogTicksArePowersOfTenWithMinorTicks) {
  const Ticks t = log_ticks(3e-4, 0.7, true);
  EXPECT_EQ(t.lo, 1e-4);
  EXPECT_EQ(t.hi, 1);
  EXPECT_EQ(t.major, (std::vector<double>{1e-4, 1e-3, 1e-2, 1e-1, 1}));
  for (double v : t.major) EXPECT_TRUE(is_power_of_ten(v)) << v;
  EXPECT_EQ(t.minor.size(), 4u * 8u);  // 2..9 in each of the four decades
  for (double v : t.minor) {
    const double m = v / std::pow(10.0, std::floor(std::log10(v) + 1e-9));
    EXPECT_NEAR(m, std::round(m), 1e-9);
    EXPECT_GE(std::round(m), 2);
    EXPECT_LE(std::round(m), 9);
  }
  // Eighteen decades: a labelled power of ten every third decade, the others minor ticks.
  const Ticks wide = log_ticks(3e-12, 5e5, true);
  EXPECT_EQ(wide.lo, 1e-12);
  EXPECT_EQ(wide.hi, 1e6);
  EXPECT_EQ(wide.step, 3);
  ASSERT_FALSE(wide.major.empty());
  for (double v : wide.major) EXPECT_TRUE(is_power_of_ten(v)) << v;
  for (double v : wide.minor) EXPECT_TRUE(is_power_of_ten(v)) << v;
  EXPECT_EQ(wide.major.size() + wide.minor.size(), 19u);
  // A given range inside one decade still has labelled ticks (1-2-5 x 10^k).
  const Ticks narrow = log_ticks(1.5, 9, false);
  EXPECT_EQ(narrow.major, (std::vector<double>{2, 5}));
  EXPECT_EQ(narrow.lo, 1.5);
  // An auto range of a single value becomes one decade around it.
  const Ticks one = log_ticks(20, 30, true);
  EXPECT_EQ(one.major, (std::vector<double>{10, 100}));
}

TEST(Svg, TickLabelsAreFixedAndUseTheMinusSign) {
  EXPECT_EQ(tick_label(0.2, 1), "0.2");
  EXPECT_EQ(tick_label(-1.5, 1), "\xE2\x88\x92" "1.5");
  EXPECT_EQ(tick_label(-0.0001, 2), "0.00");
  EXPECT_EQ(tick_label(-0.0, 0), "0");
  EXPECT_EQ(tick_label(1e6, 0), "1000000");
  // Log axis labels: decades written out near 1, as 10^k far from it.
  Plot p;
  p.x.log = true;
  p.y.log = true;
  p.series = {{"a", {1, 1000}, {1e-8, 1}, {}, Series::line}};
  const std::string svg = render(p);
  EXPECT_NE(svg.find(">1000</text>"), std::string::npos);
  EXPECT_NE(svg.find(">10⁻⁸</text>"), std::string::npos);
  EXPECT_NE(svg.find(">10⁰</text>"), std::string::npos);
}

TEST(Svg, EveryTextIsEscaped) {
  Plot p;
  p.title = "a<b & \"c\" 'd' > e";
  p.x = {"x<y", "g&cm", false, std::nullopt};
  p.y = {"\"q\"", "'u'", false, std::nullopt};
  p.series = {{"<script>alert(1)</script> & co", {0, 1}, {0, 1}, {}, Series::line}};
  const std::string svg = render(p);
  const auto check = check_xml(svg);
  ASSERT_EQ(check.error, std::nullopt) << *check.error;
  EXPECT_NE(svg.find("a&lt;b &amp; &quot;c&quot; &apos;d&apos; &gt; e"), std::string::npos);
  EXPECT_NE(svg.find("x&lt;y [g&amp;cm]"), std::string::npos);
  EXPECT_NE(svg.find("&quot;q&quot; [&apos;u&apos;]"), std::string::npos);
  EXPECT_NE(svg.find("&lt;script&gt;alert(1)&lt;/script&gt; &amp; co"), std::string::npos);
  EXPECT_EQ(svg.find("<script"), std::string::npos);
  EXPECT_EQ(escape("<&>\"'"), "&lt;&amp;&gt;&quot;&apos;");
  EXPECT_EQ(escape("Φ σ ⟨v⟩"), "Φ σ ⟨v⟩");  // UTF-8 passes through
}

TEST(Svg, BytesXmlCannotHoldAreReplaced) {
  EXPECT_EQ(escape(std::string("a\x01" "b", 3)), "a\xEF\xBF\xBD" "b");
  EXPECT_EQ(escape("\xC3"), "\xEF\xBF\xBD");          // truncated sequence
  EXPECT_EQ(escape("\xC0\xAF"), "\xEF\xBF\xBD\xEF\xBF\xBD");  // overlong
  EXPECT_EQ(escape("\xED\xA0\x80"), "\xEF\xBF\xBD\xEF\xBF\xBD\xEF\xBF\xBD");  // surrogate
  EXPECT_EQ(escape("tab\tnl\n"), "tab\tnl\n");
  Plot p;
  p.title = std::string("bad \x02 \xFF \xE2\x82 bytes");
  p.series = {{"\x7F\x1B[0m", {0, 1}, {0, 1}, {}, Series::line}};
  const auto check = check_xml(render(p));
  EXPECT_EQ(check.error, std::nullopt) << *check.error;
}

TEST(Svg, NonFinitePointsAreSkippedAndBreakTheLine) {
  Plot p;
  p.series = {{"line", {0, 1, 2, 3, 4, 5}, {1, 2, kNaN, 4, 5, 6}, {}, Series::line},
              {"points", {0, 1, 2, 3, 4, 5}, {1, kInf, 3, 4, -kInf, 6}, {}, Series::points},
              {"x gap", {0, 1, kNaN, 3, 4}, {1, 1, 1, 1, 1}, {}, Series::line}};
  const std::string svg = render(p);
  ASSERT_EQ(check_xml(svg).error, std::nullopt);
  const std::string d = series_path(svg, 0);
  EXPECT_EQ(count(d, "M"), 2u) << d;  // two pieces: 0-1 and 3-5
  EXPECT_EQ(count(d, "L"), 3u) << d;
  EXPECT_EQ(count(markers(svg, 1), "/>"), 4u);  // series 1 draws squares
  EXPECT_EQ(count(series_path(svg, 2), "M"), 2u);
  EXPECT_EQ(svg.find("nan"), std::string::npos);
  EXPECT_EQ(svg.find("inf"), std::string::npos);
  // The non-finite values do not stretch the auto range: y goes to 6.
  EXPECT_NE(svg.find(">6</text>"), std::string::npos);
}

TEST(Svg, LogAxesLeaveOutNonPositiveValuesWithANote) {
  Plot p;
  p.y.log = true;
  p.series = {{"P(f)", {0, 1, 2, 3, 4}, {1, 0.3, 0, 0.02, -1}, {}, Series::line}};
  const std::string svg = render(p);
  ASSERT_EQ(check_xml(svg).error, std::nullopt);
  EXPECT_NE(svg.find("note: 2 points with y ≤ 0 not shown (log y axis)"), std::string::npos);
  const std::string d = series_path(svg, 0);
  EXPECT_EQ(count(d, "M"), 2u) << d;  // 0-1, then 3 alone
  // The log x axis counts its own.
  Plot q;
  q.x.log = true;
  q.series = {{"msd", {0, 1, 10, 100}, {0, 1, 2, 3}, {}, Series::points}};
  const std::string s2 = render(q);
  EXPECT_NE(s2.find("note: 1 point with x ≤ 0 not shown (log x axis)"), std::string::npos);
  EXPECT_EQ(count(markers(s2, 0), "<circle"), 3u);
  // No note when nothing is hidden.
  EXPECT_EQ(render(sample_plot()).find("note:"), std::string::npos);
}

TEST(Svg, ErrorBarsAreDrawnWhenGiven) {
  Plot p;
  p.series = {{"with", {1, 2, 3}, {1, 2, 3}, {0.1, kNaN, 3}, Series::points},
              {"without", {1, 2, 3}, {3, 2, 1}, {}, Series::points}};
  const std::string svg = render(p);
  const std::string bars = series_path(svg, 0);
  EXPECT_EQ(count(bars, "M"), 2u * 3u);  // two bars (NaN error skipped), each bar and two caps
  EXPECT_EQ(series_path(svg, 1), "");
  // The auto range includes the bars: 0 to 6 rather than 1 to 3.
  EXPECT_NE(svg.find(">6</text>"), std::string::npos);
  EXPECT_NE(svg.find(">0</text>"), std::string::npos);
}

TEST(Svg, StepsTakeBinEdgesOrCentres) {
  Plot p;
  p.series = {{"edges", {0, 1, 2, 3}, {1, 3, 2}, {}, Series::steps},
              {"centres", {0.5, 1.5, 2.5}, {1, 3, 2}, {}, Series::steps}};
  const std::string svg = render(p);
  ASSERT_EQ(check_xml(svg).error, std::nullopt);
  EXPECT_EQ(series_path(svg, 0), series_path(svg, 1));
  EXPECT_EQ(count(series_path(svg, 0), "M"), 1u);
}

TEST(Svg, IdenticalPlotsGiveIdenticalBytes) {
  const Plot a = sample_plot();
  const Plot b = sample_plot();
  EXPECT_EQ(render(a), render(b));
  EXPECT_EQ(render(a), render(a));
  Plot c = sample_plot();
  c.series[0].y[2] = 3.6;
  EXPECT_NE(render(a), render(c));
  // Different plots get different clip-path ids (several may be inlined in one page).
  auto clip = [](const std::string& s) {
    const std::size_t at = s.find("clipPath id=\"");
    return s.substr(at, s.find('"', at + 13) - at);
  };
  EXPECT_NE(clip(render(a)), clip(render(c)));
}

TEST(Svg, GivenRangesAreKept) {
  Plot p;
  p.x.range = std::pair{0.0, 2.5};
  p.y.range = std::pair{-1.0, 1.0};
  p.series = {{"wide", {-5, 0, 1, 10}, {-3, 0, 0.5, 9}, {}, Series::line}};
  const std::string svg = render(p);
  ASSERT_EQ(check_xml(svg).error, std::nullopt);
  EXPECT_NE(svg.find(">2.5</text>"), std::string::npos);
  EXPECT_EQ(svg.find(">10</text>"), std::string::npos);
  EXPECT_NE(svg.find(">" "\xE2\x88\x92" "1.0</text>"), std::string::npos);
}

TEST(Svg, RejectsWhatCannotBeDrawn) {
  Plot p;
  p.series = {{"bad", {0, 1, 2}, {0, 1}, {}, Series::line}};
  EXPECT_THROW(render(p), std::invalid_argument);
  p.series = {{"bad", {0, 1}, {0, 1}, {0.1}, Series::line}};
  EXPECT_THROW(render(p), std::invalid_argument);
  p.series = {{"ok", {0, 1}, {0, 1}, {}, Series::line}};
  p.y.log = true;
  p.y.range = std::pair{0.0, 10.0};
  EXPECT_THROW(render(p), std::invalid_argument);
  p.y.range = std::pair{5.0, 5.0};
  EXPECT_THROW(render(p), std::invalid_argument);
  p.y = {};
  p.width = 50;
  EXPECT_THROW(render(p), std::invalid_argument);
}

TEST(Svg, EmptyPlotStillRenders) {
  Plot p;
  p.title = "nothing yet";
  const auto check = check_xml(render(p));
  EXPECT_EQ(check.error, std::nullopt) << *check.error;
  p.x.log = p.y.log = true;
  EXPECT_EQ(check_xml(render(p)).error, std::nullopt);
}
