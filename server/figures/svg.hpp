// A small SVG plot renderer for the service's figures (no JavaScript, no dependencies): the paper's
// plot styles, Phi(n) on a log-n axis with its fit, P(v) of several taps, the sigma_v P(v) collapse,
// g(r), P(f/<f>) and P(dz) on a log-y axis, the MSD on log-log (PHYSICS.md §5).
//
// The output is a standalone SVG 1.1 document. It is deterministic: the same Plot gives the same
// bytes (fixed-point coordinates with two decimals, std::to_chars, no locale, no clock).
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace taplab::server::svg {

struct Series {
  std::string label;          // the legend entry ("" shows as "series N"); '\n' starts a new line
  std::vector<double> x, y;   // one x per y; for `steps` x may also be the y.size() + 1 bin edges
  std::vector<double> y_err;  // empty, or one half-length of the error bar per point
  // line: a polyline, broken at every point that cannot be drawn (non-finite, or <= 0 on a log
  // axis); points: a marker per point; steps: a histogram outline, flat over each bin (x as bin
  // centres: the steps change half way between them, in the axis's own scale).
  enum Style { line, points, steps } style = line;
  int colour = -1;      // palette entry (colour, marker shape); -1: the series' position
  bool dashed = false;  // a fit or a reference: a dashed line (and a dash in the legend)
};

struct Axis {
  std::string label;  // e.g. "v"
  std::string unit;   // e.g. "cm³": the axis reads "v [cm³]"; "1" a dimensionless quantity or a
                      // count (ISO 80000-1), read "Φ [1]"; "" for none
  bool log = false;   // base-10 axis: values <= 0 are left out, with a note under the plot
  // Absent: the finite data (with error bars), widened to the enclosing ticks: 1-2-5 steps on a
  // linear axis, whole decades on a log axis. Given: exactly this range, ticks inside it.
  std::optional<std::pair<double, double>> range;
  // x axis on a log scale only: a slot left of a marked break in the axis where x = 0 is drawn
  // (tap 0, the prepared pack, on a log tap axis), its tick labelled "0". Ignored elsewhere.
  bool zero_slot = false;
};

struct Plot {
  std::string title;
  Axis x, y;
  std::vector<Series> series;
  // Lines of text under the plot (what a reference curve means, where the data come from),
  // after the renderer's own notes on points a log axis cannot show.
  std::vector<std::string> notes;
  int width = 640, height = 420;  // [px], at least 200 x 150
  // Shown in the middle of the plot area, without ticks, when no point can be drawn (e.g.
  // "no taps yet"); "" draws the empty axes as they are.
  std::string empty_text;
};

// The SVG document. Throws std::invalid_argument for a series whose sizes do not match, a size
// below 200 x 150 px or above 20000 px, or a given range that is empty, non-finite, or not
// positive on a log axis.
std::string render(const Plot& plot);

// Several plots side by side in one SVG document, `columns` per row (the paper's multi-panel
// figures): each panel is rendered as by render() and nested at its place; the document is as
// wide as a row of panels and as high as the rows. Throws std::invalid_argument for no panels,
// columns < 1, or what render() refuses.
std::string render_panels(const std::vector<Plot>& panels, int columns = 2,
                          const std::string& title = "");

// --- the pieces, exposed for the tests ---------------------------------------------------------

struct Ticks {
  double lo = 0, hi = 1;       // the range the axis spans
  std::vector<double> major;   // labelled, ascending, inside [lo, hi]
  std::vector<double> minor;   // unlabelled, inside [lo, hi] (log: 2..9 x 10^k)
  double step = 0;             // linear: the 1-2-5 step between majors; log: decades between them
};

// Ticks of a linear axis over [lo, hi] with a 1, 2 or 5 x 10^k step giving about `target` of
// them; `extend` widens the range to the enclosing multiples of the step (auto range).
// Requires finite lo < hi and target >= 2.
Ticks linear_ticks(double lo, double hi, int target, bool extend);

// Ticks of a log axis over [lo, hi], 0 < lo < hi: majors at powers of ten (every decade, or every
// few decades when there are more than 8), minors at 2..9 x 10^k when there are at most 6 decades.
// `extend` widens the range to whole decades. A range inside one decade gets 1-2-5 x 10^k majors.
Ticks log_ticks(double lo, double hi, bool extend);

// `text` as XML character data and attribute content: & < > " ' escaped; bytes that are not
// UTF-8 and characters XML 1.0 forbids (C0 controls other than tab, newline, carriage return)
// replaced with U+FFFD.
std::string escape(std::string_view text);

// The tick label of v: fixed with `decimals` digits, "−" (U+2212) for negatives, never "−0".
std::string tick_label(double v, int decimals);

}  // namespace taplab::server::svg
