#include "server/figures/svg.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <stdexcept>

#include "server/utf8.hpp"

namespace taplab::server::svg {

namespace {

// Okabe and Ito's colour-blind-safe palette (2008), yellow left out (too faint on white). After
// the seventh series the colours repeat with a dash pattern, so every series stays distinct.
constexpr std::array<const char*, 7> kPalette = {"#0072B2", "#D55E00", "#009E73", "#CC79A7",
                                                 "#E69F00", "#56B4E9", "#000000"};
constexpr std::array<const char*, 3> kDashes = {"", "7 3", "2 2"};
constexpr const char* kMinus = "\xE2\x88\x92";  // U+2212
constexpr const char* kTimes = "\xC3\x97";      // U+00D7
// Tick labels at the document's size; axis titles larger, read from a slide or a printed page.
constexpr double kFontSize = 13, kAxisFontSize = 15, kLegendFontSize = 12, kTitleFontSize = 15,
                 kNoteFontSize = 11;
constexpr double kZeroSlot = 44;  // [px] left of a log x axis's break, where x = 0 is drawn
constexpr double kTolerance = 1e-9;  // in steps (linear) or decades (log) when matching ticks

// --- numbers ---------------------------------------------------------------------------------

std::string fixed(double v, int decimals) {
  char buf[400];
  const auto r = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::fixed, decimals);
  std::string s(buf, r.ptr);
  if (!s.empty() && s[0] == '-' && s.find_first_not_of("-0.") == std::string::npos) s.erase(0, 1);
  return s;
}

// A pixel coordinate: two decimals. Coordinates far outside the plot (an explicit range that cuts
// the data) are clamped; the clip path hides them.
std::string px(double v) { return fixed(std::clamp(v, -1e5, 1e5), 2); }

std::string superscript(int e) {
  static const char* kDigits[] = {"\xE2\x81\xB0", "\xC2\xB9",     "\xC2\xB2",     "\xC2\xB3",
                                  "\xE2\x81\xB4", "\xE2\x81\xB5", "\xE2\x81\xB6", "\xE2\x81\xB7",
                                  "\xE2\x81\xB8", "\xE2\x81\xB9"};
  std::string s = e < 0 ? "\xE2\x81\xBB" : "";  // U+207B superscript minus
  for (char c : std::to_string(e < 0 ? -static_cast<long>(e) : static_cast<long>(e)))
    s += kDigits[c - '0'];
  return s;
}

double pow10(int k) {
  double p = 1;
  for (int i = 0; i < std::abs(k); ++i) p *= 10;  // exact up to 10^22
  return k < 0 ? 1 / p : p;
}

// m x 10^e as the double nearest to the decimal (division by an exact power for e < 0).
double scaled(double m, int e) { return e < 0 ? m / pow10(-e) : m * pow10(e); }

std::string trim_zeros(std::string s) {
  if (s.find('.') == std::string::npos) return s;
  while (!s.empty() && s.back() == '0') s.pop_back();
  if (!s.empty() && s.back() == '.') s.pop_back();
  return s;
}

std::string with_minus(std::string s) {
  if (!s.empty() && s[0] == '-') s.replace(0, 1, kMinus);
  return s;
}

// --- text --------------------------------------------------------------------------------------

std::size_t code_points(std::string_view s) {
  std::size_t n = 0;
  for (unsigned char c : s) n += (c & 0xC0) != 0x80;
  return n;
}

// DejaVu Sans / Helvetica average advance, about 0.6 em; enough to size margins and the legend.
double text_width(std::string_view s, double font_size) { return 0.6 * font_size * code_points(s); }

std::string axis_title(const Axis& a) {
  return a.unit.empty() ? a.label : a.label + " [" + a.unit + "]";
}

// A legend entry's lines: its label split at '\n'.
std::vector<std::string> label_lines(const std::string& label) {
  std::vector<std::string> lines;
  std::size_t at = 0;
  for (std::size_t nl; (nl = label.find('\n', at)) != std::string::npos; at = nl + 1)
    lines.push_back(label.substr(at, nl - at));
  lines.push_back(label.substr(at));
  return lines;
}

// --- scales ------------------------------------------------------------------------------------

bool drawable(double v, bool log) { return std::isfinite(v) && (!log || v > 0); }

struct Scale {
  double lo, hi, p_lo, p_hi;  // data range and its pixels
  bool log;
  double zero_px = NAN;  // a log axis with a zero slot: where 0 is drawn, left of the break
  double t(double v) const { return log ? std::log10(v) : v; }
  bool shows(double v) const { return drawable(v, log) || (v == 0 && std::isfinite(zero_px)); }
  double operator()(double v) const {
    if (v == 0 && std::isfinite(zero_px)) return zero_px;
    return p_lo + (t(v) - t(lo)) / (t(hi) - t(lo)) * (p_hi - p_lo);
  }
};

struct Extent {
  double lo = INFINITY, hi = -INFINITY;
  void add(double v, bool log) {
    if (!drawable(v, log)) return;
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
  bool empty() const { return !(lo <= hi); }
};

Ticks axis_ticks(const Axis& a, Extent e, int target, const char* which) {
  if (a.range) {
    const auto [lo, hi] = *a.range;
    if (!(std::isfinite(lo) && std::isfinite(hi) && lo < hi))
      throw std::invalid_argument(std::string("svg: the ") + which +
                                  " range must be finite with lo < hi");
    if (a.log && !(lo > 0))
      throw std::invalid_argument(std::string("svg: the ") + which +
                                  " range of a log axis must be positive");
    return a.log ? log_ticks(lo, hi, false) : linear_ticks(lo, hi, target, false);
  }
  if (e.empty()) {
    e.lo = a.log ? 1 : 0;
    e.hi = a.log ? 10 : 1;
  } else if (e.lo == e.hi) {
    if (a.log) {
      e.lo /= 2;
      e.hi *= 2;
    } else {
      const double d = e.lo != 0 ? 0.1 * std::abs(e.lo) : 1;
      e.lo -= d;
      e.hi += d;
    }
  }
  return a.log ? log_ticks(e.lo, e.hi, true) : linear_ticks(e.lo, e.hi, target, true);
}

// Tick labels of one axis, formatted alike.
std::vector<std::string> tick_labels(const Ticks& t, bool log) {
  std::vector<std::string> out;
  if (log) {
    bool plain = true;  // 0.01 ... 1000 written out, otherwise every decade as 10^k
    for (double v : t.major) plain = plain && v >= 0.00999 && v <= 1000.1;
    for (double v : t.major) {
      const int k = static_cast<int>(std::floor(std::log10(v) + kTolerance));
      const double m = std::round(v / pow10(k));
      if (plain) {
        out.push_back(fixed(v, std::max(0, -k)));
      } else if (m == 1) {
        out.push_back("10" + superscript(k));
      } else {
        out.push_back(fixed(m, 0) + kTimes + "10" + superscript(k));
      }
    }
    return out;
  }
  const int e = static_cast<int>(std::floor(std::log10(t.step) + kTolerance));
  double biggest = 0;
  for (double v : t.major) biggest = std::max(biggest, std::abs(v));
  const bool scientific = biggest >= 1e5 || e <= -4;
  for (double v : t.major) {
    if (!scientific || std::abs(v) < 0.5 * t.step) {
      out.push_back(tick_label(std::abs(v) < 0.5 * t.step ? 0.0 : v, std::max(0, -e)));
      continue;
    }
    const int k = static_cast<int>(std::floor(std::log10(std::abs(v)) + kTolerance));
    const std::string mantissa = trim_zeros(fixed(v / pow10(k), std::max(0, k - e)));
    out.push_back(with_minus(mantissa) + kTimes + "10" + superscript(k));
  }
  return out;
}

// --- the drawing -------------------------------------------------------------------------------

struct Pt {
  double x, y;
};

struct Box {
  double x0, y0, x1, y1;
  bool contains(Pt p) const { return p.x >= x0 && p.x <= x1 && p.y >= y0 && p.y <= y1; }
};

std::uint64_t fnv1a(std::uint64_t h, const void* data, std::size_t n) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (std::size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 0x100000001b3ULL;
  return h;
}

// A stable id for the clip path, from the plot's content: several plots inlined in one HTML page
// must not share ids unless they are the same plot.
std::string plot_id(const Plot& p) {
  std::uint64_t h = 0xcbf29ce484222325ULL;
  auto text = [&](const std::string& s) {
    h = fnv1a(h, s.data(), s.size());
    h = fnv1a(h, "", 1);  // the terminator: ("ab", "c") and ("a", "bc") differ
  };
  auto nums = [&](const std::vector<double>& v) {
    for (double d : v) h = fnv1a(h, &d, sizeof d);
    h = fnv1a(h, "|", 1);
  };
  text(p.title);
  for (const auto& n : p.notes) text(n);
  if (!p.empty_text.empty()) text(p.empty_text);
  for (const Axis* a : {&p.x, &p.y}) {
    text(a->label);
    text(a->unit);
    h = fnv1a(h, &a->log, 1);
    if (a->zero_slot) text("zero slot");
    if (a->range) nums({a->range->first, a->range->second});
  }
  h = fnv1a(h, &p.width, sizeof p.width);
  h = fnv1a(h, &p.height, sizeof p.height);
  for (const auto& s : p.series) {
    text(s.label);
    nums(s.x);
    nums(s.y);
    nums(s.y_err);
    const int style = s.style, dashed = s.dashed;
    h = fnv1a(h, &style, sizeof style);
    h = fnv1a(h, &s.colour, sizeof s.colour);
    h = fnv1a(h, &dashed, sizeof dashed);
  }
  char buf[17];
  const auto r = std::to_chars(buf, buf + 16, h, 16);
  return "taplab-plot-" + std::string(buf, r.ptr);
}

void check_series(const Series& s, std::size_t index) {
  const std::string who = "svg: series " + std::to_string(index) + " (\"" + s.label + "\")";
  const bool edges = s.style == Series::steps && s.x.size() == s.y.size() + 1 && !s.y.empty();
  if (s.x.size() != s.y.size() && !edges)
    throw std::invalid_argument(who + " has " + std::to_string(s.x.size()) + " x and " +
                                std::to_string(s.y.size()) + " y values" +
                                (s.style == Series::steps ? " (steps take y.size() or y.size() + 1 x)"
                                                          : ""));
  if (!s.y_err.empty() && s.y_err.size() != s.y.size())
    throw std::invalid_argument(who + " has " + std::to_string(s.y_err.size()) +
                                " error bars for " + std::to_string(s.y.size()) + " points");
}

// The x pixel of every point (bin centres for steps), NaN where it cannot be drawn.
std::vector<double> centre_pixels(const Series& s, const Scale& sx) {
  std::vector<double> c(s.y.size(), NAN);
  const bool edges = s.x.size() == s.y.size() + 1;
  for (std::size_t i = 0; i < s.y.size(); ++i) {
    if (edges) {
      if (drawable(s.x[i], sx.log) && drawable(s.x[i + 1], sx.log))
        c[i] = 0.5 * (sx(s.x[i]) + sx(s.x[i + 1]));
    } else if (sx.shows(s.x[i])) {
      c[i] = sx(s.x[i]);
    }
  }
  return c;
}

struct Bin {
  double left, right, y;  // pixels
};

// Each bin of a steps series in pixels; NaN y where the bin cannot be drawn.
std::vector<Bin> step_bins(const Series& s, const Scale& sx, const Scale& sy) {
  const std::size_t n = s.y.size();
  std::vector<Bin> bins(n, Bin{NAN, NAN, NAN});
  const bool edges = s.x.size() == n + 1;
  const std::vector<double> c = centre_pixels(s, sx);
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(c[i]) || !drawable(s.y[i], sy.log)) continue;
    Bin b{0, 0, sy(s.y[i])};
    if (edges) {
      b.left = sx(s.x[i]);
      b.right = sx(s.x[i + 1]);
    } else {
      // Steps change half way between neighbouring centres (in the axis's scale).
      const bool has_prev = i > 0 && std::isfinite(c[i - 1]);
      const bool has_next = i + 1 < n && std::isfinite(c[i + 1]);
      const double half_prev = has_prev ? 0.5 * (c[i] - c[i - 1]) : NAN;
      const double half_next = has_next ? 0.5 * (c[i + 1] - c[i]) : NAN;
      const double fallback = has_prev ? half_prev : has_next ? half_next : 3.0;
      b.left = c[i] - (has_prev ? half_prev : fallback);
      b.right = c[i] + (has_next ? half_next : fallback);
    }
    bins[i] = b;
  }
  return bins;
}

// The outline of a steps series and of a line series as path data, broken at every gap.
std::string step_path(const std::vector<Bin>& bins, std::vector<Pt>& vertices) {
  std::string d;
  bool open = false;
  double last_right = NAN;
  for (const Bin& b : bins) {
    if (!std::isfinite(b.y)) {
      open = false;
      continue;
    }
    if (open && std::abs(b.left - last_right) < 0.01) {
      d += " L" + px(b.left) + ' ' + px(b.y);
    } else {
      d += (d.empty() ? "M" : " M") + px(b.left) + ' ' + px(b.y);
    }
    d += " L" + px(b.right) + ' ' + px(b.y);
    vertices.push_back({b.left, b.y});
    vertices.push_back({0.5 * (b.left + b.right), b.y});
    vertices.push_back({b.right, b.y});
    last_right = b.right;
    open = true;
  }
  return d;
}

std::string line_path(const std::vector<Pt>& pts, std::vector<Pt>& vertices) {
  std::string d;
  bool open = false;
  Pt prev{0, 0};
  for (const Pt& p : pts) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y)) {
      open = false;
      continue;
    }
    d += (open ? " L" : d.empty() ? "M" : " M") + px(p.x) + ' ' + px(p.y);
    if (open)  // sample the segment too, so the legend avoids the lines and not only the vertices
      for (int k = 1; k < 4; ++k)
        vertices.push_back({prev.x + (p.x - prev.x) * k / 4, prev.y + (p.y - prev.y) * k / 4});
    vertices.push_back(p);
    prev = p;
    open = true;
  }
  return d;
}

std::string marker(int shape, Pt p) {
  const double r = 3.2;
  switch (shape % 5) {
    case 0:
      return "<circle cx=\"" + px(p.x) + "\" cy=\"" + px(p.y) + "\" r=\"" + px(r) + "\"/>";
    case 1:
      return "<rect x=\"" + px(p.x - 0.9 * r) + "\" y=\"" + px(p.y - 0.9 * r) + "\" width=\"" +
             px(1.8 * r) + "\" height=\"" + px(1.8 * r) + "\"/>";
    case 2:
      return "<path d=\"M" + px(p.x) + ' ' + px(p.y - 1.2 * r) + " L" + px(p.x + 1.1 * r) + ' ' +
             px(p.y + 0.8 * r) + " L" + px(p.x - 1.1 * r) + ' ' + px(p.y + 0.8 * r) + " Z\"/>";
    case 3:
      return "<path d=\"M" + px(p.x) + ' ' + px(p.y - 1.25 * r) + " L" + px(p.x + 1.25 * r) + ' ' +
             px(p.y) + " L" + px(p.x) + ' ' + px(p.y + 1.25 * r) + " L" + px(p.x - 1.25 * r) +
             ' ' + px(p.y) + " Z\"/>";
    default:
      return "<path d=\"M" + px(p.x) + ' ' + px(p.y + 1.2 * r) + " L" + px(p.x + 1.1 * r) + ' ' +
             px(p.y - 0.8 * r) + " L" + px(p.x - 1.1 * r) + ' ' + px(p.y - 0.8 * r) + " Z\"/>";
  }
}

std::string stroke_attrs(std::size_t index, double width, bool dashed = false) {
  std::string a = "fill=\"none\" stroke=\"" + std::string(kPalette[index % kPalette.size()]) +
                  "\" stroke-width=\"" + fixed(width, 1) + "\" stroke-linejoin=\"round\"";
  const char* dash = dashed ? "6 4" : kDashes[(index / kPalette.size()) % kDashes.size()];
  if (*dash) a += " stroke-dasharray=\"" + std::string(dash) + "\"";
  return a;
}

// The palette entry of a series: its own, or its position.
std::size_t style_index(const Series& s, std::size_t position) {
  return s.colour >= 0 ? static_cast<std::size_t>(s.colour) : position;
}

std::string text_element(double x, double y, const char* anchor, std::string_view content,
                         const std::string& extra = "") {
  return "<text x=\"" + px(x) + "\" y=\"" + px(y) + "\" text-anchor=\"" + anchor + "\"" +
         (extra.empty() ? "" : " " + extra) + ">" + escape(content) + "</text>\n";
}

}  // namespace

// --- public pieces -----------------------------------------------------------------------------

std::string escape(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  constexpr const char* kReplacement = "\xEF\xBF\xBD";  // U+FFFD
  const auto* s = reinterpret_cast<const unsigned char*>(text.data());
  const std::size_t n = text.size();
  for (std::size_t i = 0; i < n;) {
    const unsigned char c = s[i];
    if (c < 0x80) {
      switch (c) {
        case '&': out += "&amp;"; break;
        case '<': out += "&lt;"; break;
        case '>': out += "&gt;"; break;
        case '"': out += "&quot;"; break;
        case '\'': out += "&apos;"; break;
        default:
          if (c < 0x20 && c != '\t' && c != '\n' && c != '\r') out += kReplacement;
          else out += static_cast<char>(c);
      }
      ++i;
      continue;
    }
    // A multi-byte UTF-8 sequence: copied when well formed (utf8::at) and not U+FFFE or U+FFFF
    // (not XML characters), otherwise one U+FFFD for its first byte.
    const utf8::Sequence q = utf8::at(text, i);
    if (q.length > 1 && q.code != 0xFFFE && q.code != 0xFFFF) {
      out.append(text.substr(i, static_cast<std::size_t>(q.length)));
      i += static_cast<std::size_t>(q.length);
    } else {
      out += kReplacement;
      ++i;
    }
  }
  return out;
}

std::string tick_label(double v, int decimals) { return with_minus(fixed(v, decimals)); }

Ticks linear_ticks(double lo, double hi, int target, bool extend) {
  if (!(std::isfinite(lo) && std::isfinite(hi) && lo < hi) || target < 2)
    throw std::invalid_argument("svg::linear_ticks: needs finite lo < hi and target >= 2");
  const int e0 = static_cast<int>(std::floor(std::log10((hi - lo) / (target - 1))));
  double best_step = 0, best_cost = 0;
  int best_e = 0, best_m = 1;
  for (int e = e0 - 1; e <= e0 + 1; ++e) {
    for (int m : {1, 2, 5}) {
      const double s = scaled(m, e);
      const double klo = extend ? std::floor(lo / s + kTolerance) : std::ceil(lo / s - kTolerance);
      const double khi = extend ? std::ceil(hi / s - kTolerance) : std::floor(hi / s + kTolerance);
      const double count = khi - klo + 1;
      // Closest to the target count, and (auto range) the least axis left empty by the widening:
      // -0.3..0.3 gets a 0.1 step rather than -0.4..0.4 in steps of 0.2. Ties: the larger step.
      const double waste = extend ? 1 - (hi - lo) / ((khi - klo) * s) : 0;
      const double cost = std::abs(count - target) + 2 * waste;
      if (best_step == 0 || cost <= best_cost + 1e-12) {
        best_step = s;
        best_e = e;
        best_m = m;
        best_cost = cost;
      }
    }
  }
  Ticks t;
  t.step = best_step;
  const double klo = extend ? std::floor(lo / best_step + kTolerance)
                            : std::ceil(lo / best_step - kTolerance);
  const double khi = extend ? std::ceil(hi / best_step - kTolerance)
                            : std::floor(hi / best_step + kTolerance);
  for (double k = klo; k <= khi; ++k) t.major.push_back(scaled(k * best_m, best_e));
  // Extended, the range is the outer ticks, or the data where rounding left it a hair outside.
  t.lo = extend ? std::min(t.major.front(), lo) : lo;
  t.hi = extend ? std::max(t.major.back(), hi) : hi;
  return t;
}

Ticks log_ticks(double lo, double hi, bool extend) {
  if (!(std::isfinite(lo) && std::isfinite(hi) && lo > 0 && lo < hi))
    throw std::invalid_argument("svg::log_ticks: needs finite 0 < lo < hi");
  Ticks t;
  if (extend) {
    const int klo = static_cast<int>(std::floor(std::log10(lo) + kTolerance));
    int khi = static_cast<int>(std::ceil(std::log10(hi) - kTolerance));
    if (khi <= klo) khi = klo + 1;
    lo = pow10(klo);
    hi = pow10(khi);
  }
  t.lo = lo;
  t.hi = hi;
  const double llo = std::log10(lo), lhi = std::log10(hi);
  auto inside = [&](double v) {
    const double l = std::log10(v);
    return l >= llo - kTolerance && l <= lhi + kTolerance;
  };
  const int kfirst = static_cast<int>(std::ceil(llo - kTolerance));
  const int klast = static_cast<int>(std::floor(lhi + kTolerance));
  const double span = lhi - llo;
  if (klast - kfirst >= 1) {
    const int every = span > 8 ? static_cast<int>(std::ceil(span / 8)) : 1;
    t.step = every;
    for (int k = kfirst; k <= klast; ++k) {
      const bool labelled = ((k % every) + every) % every == 0;
      (labelled ? t.major : t.minor).push_back(pow10(k));
    }
    if (every == 1 && span <= 6) {
      for (int k = kfirst - 1; k <= klast; ++k)
        for (int m = 2; m <= 9; ++m)
          if (const double v = scaled(m, k); inside(v)) t.minor.push_back(v);
      std::sort(t.minor.begin(), t.minor.end());
    }
    return t;
  }
  // Less than two powers of ten inside: 1-2-5 x 10^k, or every m x 10^k if that is too few.
  t.step = 0;
  for (const auto& ms : {std::vector<int>{1, 2, 5}, std::vector<int>{1, 2, 3, 4, 5, 6, 7, 8, 9}}) {
    t.major.clear();
    t.minor.clear();
    for (int k = kfirst - 1; k <= klast; ++k)
      for (int m = 1; m <= 9; ++m) {
        const double v = scaled(m, k);
        if (!inside(v)) continue;
        (std::find(ms.begin(), ms.end(), m) != ms.end() ? t.major : t.minor).push_back(v);
      }
    if (t.major.size() >= 2) break;
  }
  if (t.major.size() < 2) {  // a range narrower than 1..2: its ends
    t.major = {lo, hi};
    t.minor.clear();
  }
  return t;
}

// --- the document ------------------------------------------------------------------------------

namespace {

// The data's extents on both axes, and the points a log axis cannot show.
struct Extents {
  Extent ex, ey;
  std::size_t hidden_x = 0, hidden_y = 0;
};
Extents data_extents(const Plot& plot) {
  Extents e;
  const bool zero_slot = plot.x.log && plot.x.zero_slot;
  Extent &ex = e.ex, &ey = e.ey;
  std::size_t &hidden_x = e.hidden_x, &hidden_y = e.hidden_y;
  for (const auto& s : plot.series) {
    const bool edges = s.x.size() == s.y.size() + 1;
    if (edges)
      for (double x : s.x) {
        ex.add(x, plot.x.log);
        if (plot.x.log && std::isfinite(x) && x <= 0) ++hidden_x;
      }
    for (std::size_t i = 0; i < s.y.size(); ++i) {
      const double x = edges ? 0.5 * (s.x[i] + s.x[i + 1]) : s.x[i], y = s.y[i];
      if (!std::isfinite(x) || !std::isfinite(y)) continue;
      const bool at_zero = zero_slot && !edges && x == 0;  // drawn in the slot, not on the axis
      if (plot.x.log && x <= 0 && !edges && !at_zero) ++hidden_x;
      if (plot.y.log && y <= 0) ++hidden_y;
      if (!(at_zero || drawable(x, plot.x.log)) || !drawable(y, plot.y.log)) continue;
      if (!edges) ex.add(x, plot.x.log);
      ey.add(y, plot.y.log);
      if (!s.y_err.empty() && std::isfinite(s.y_err[i]) && s.y_err[i] > 0) {
        ey.add(y + s.y_err[i], plot.y.log);
        ey.add(y - s.y_err[i], plot.y.log);
      }
    }
  }
  return e;
}

// Notes are wrapped at spaces to the width under the plot area (its left margin is at most
// about 90 px), so a long one does not run off the document.
std::vector<std::string> wrap_notes(const std::vector<std::string>& notes, double width) {
  std::vector<std::string> lines;
  const double room = std::max(100.0, width - 90.0);
  for (const auto& n : notes) {
    std::string line;
    std::size_t at = 0;
    while (at <= n.size()) {
      const std::size_t space = std::min(n.find(' ', at), n.size());
      const std::string word = n.substr(at, space - at);
      const std::string longer = line.empty() ? word : line + ' ' + word;
      if (!line.empty() && text_width(longer, kNoteFontSize) > room) {
        lines.push_back(line);
        line = "  " + word;
      } else {
        line = longer;
      }
      at = space + 1;
    }
    if (!line.empty()) lines.push_back(line);
  }
  return lines;
}

// Where the plot area is and how data maps onto it.
struct Frame {
  double left, top, pw, ph;
  Ticks tx, ty;
  std::vector<std::string> lx, ly;  // the major ticks' labels
  Scale sx, sy;
  bool empty = false;  // nothing to draw: plot.empty_text instead of ticks
};

// The series, clipped to the plot area: error bars, then lines, then markers (drawn whole on the
// frame, after the clipped group). `occupied` gets the pixels the data covers.
std::string series_svg(const Plot& plot, const Frame& f, const std::string& id,
                       std::vector<Pt>& occupied) {
  const double left = f.left, top = f.top, pw = f.pw, ph = f.ph;
  const Scale &sx = f.sx, &sy = f.sy;
  std::string o;
  std::string markers;
  o += "<g clip-path=\"url(#" + id + ")\">\n";
  for (std::size_t si = 0; si < plot.series.size(); ++si) {
    const Series& s = plot.series[si];
    const std::size_t look = style_index(s, si);
    const char* colour = kPalette[look % kPalette.size()];
    const std::vector<double> cx = centre_pixels(s, sx);
    std::vector<Pt> pts(s.y.size());
    for (std::size_t i = 0; i < s.y.size(); ++i)
      pts[i] = {cx[i], drawable(s.y[i], sy.log) ? sy(s.y[i]) : NAN};
    o += "<g class=\"series\" data-index=\"" + std::to_string(si) + "\">\n";
    if (!s.y_err.empty()) {
      std::string d;
      for (std::size_t i = 0; i < pts.size(); ++i) {
        const double err = s.y_err[i];
        if (!std::isfinite(pts[i].x) || !std::isfinite(pts[i].y) || !std::isfinite(err) ||
            err <= 0)
          continue;
        const double y_hi = sy(s.y[i] + err);
        const double y_lo = drawable(s.y[i] - err, sy.log) ? sy(s.y[i] - err) : top + ph + 2;
        const double x = pts[i].x, cap = 3;
        d += (d.empty() ? "M" : " M") + px(x) + ' ' + px(y_lo) + " L" + px(x) + ' ' + px(y_hi);
        d += " M" + px(x - cap) + ' ' + px(y_hi) + " L" + px(x + cap) + ' ' + px(y_hi);
        if (y_lo <= top + ph)
          d += " M" + px(x - cap) + ' ' + px(y_lo) + " L" + px(x + cap) + ' ' + px(y_lo);
        occupied.push_back({x, y_hi});
        occupied.push_back({x, y_lo});
      }
      if (!d.empty())
        o += "<path d=\"" + d + "\" fill=\"none\" stroke=\"" + colour +
             "\" stroke-width=\"1\"/>\n";
    }
    if (s.style == Series::line) {
      if (std::isfinite(sx.zero_px))  // a line does not run across the axis break
        for (std::size_t i = 0; i < pts.size(); ++i)
          if (s.x[i] == 0) pts[i].x = NAN;
      const std::string d = line_path(pts, occupied);
      if (!d.empty()) o += "<path d=\"" + d + "\" " + stroke_attrs(look, 1.8, s.dashed) + "/>\n";
    } else if (s.style == Series::steps) {
      const std::string d = step_path(step_bins(s, sx, sy), occupied);
      if (!d.empty()) o += "<path d=\"" + d + "\" " + stroke_attrs(look, 1.5, s.dashed) + "/>\n";
    } else {
      std::string g;
      for (const Pt& p : pts) {
        // Markers on the frame are drawn whole (outside the clip), markers outside are not.
        if (!std::isfinite(p.x) || !std::isfinite(p.y) ||
            !Box{left - 0.01, top - 0.01, left + pw + 0.01, top + ph + 0.01}.contains(p))
          continue;
        g += marker(static_cast<int>(look), p) + "\n";
        occupied.push_back(p);
      }
      if (!g.empty())
        markers += "<g class=\"markers\" data-index=\"" + std::to_string(si) + "\" fill=\"" +
                   colour + "\">\n" + g + "</g>\n";
    }
    o += "</g>\n";
  }
  o += "</g>\n" + markers;

  return o;
}

// The ticks, their labels and the break of a zero slot.
std::string ticks_svg(const Frame& f) {
  const double left = f.left, top = f.top, ph = f.ph;
  const Scale &sx = f.sx, &sy = f.sy;
  const Ticks &tx = f.tx, &ty = f.ty;
  const std::vector<std::string> &lx = f.lx, &ly = f.ly;
  std::string o;
  std::string ticks;
  for (double v : tx.major)
    ticks += " M" + px(sx(v)) + ' ' + px(top + ph) + " L" + px(sx(v)) + ' ' + px(top + ph + 6);
  for (double v : tx.minor)
    ticks += " M" + px(sx(v)) + ' ' + px(top + ph) + " L" + px(sx(v)) + ' ' + px(top + ph + 3);
  for (double v : ty.major)
    ticks += " M" + px(left - 6) + ' ' + px(sy(v)) + " L" + px(left) + ' ' + px(sy(v));
  for (double v : ty.minor)
    ticks += " M" + px(left - 3) + ' ' + px(sy(v)) + " L" + px(left) + ' ' + px(sy(v));
  if (!ticks.empty())
    o += "<path d=\"" + ticks.substr(1) + "\" fill=\"none\" stroke=\"#000000\" stroke-width=\"1\"/>\n";
  o += "<g class=\"tick-labels\">\n";
  for (std::size_t i = 0; i < tx.major.size(); ++i)
    o += text_element(sx(tx.major[i]), top + ph + 6 + 14, "middle", lx[i]);
  for (std::size_t i = 0; i < ty.major.size(); ++i)
    o += text_element(left - 8, sy(ty.major[i]) + 4, "end", ly[i]);
  if (std::isfinite(sx.zero_px)) o += text_element(sx.zero_px, top + ph + 6 + 14, "middle", "0");
  o += "</g>\n";
  if (std::isfinite(sx.zero_px)) {
    // The break: the frame cut between the slot of x = 0 and the log axis, marked // top and
    // bottom, and a dashed line through the plot area so the slot reads as apart from the axis.
    const double b = left + kZeroSlot - 10;
    o += "<g class=\"axis-break\">\n<path d=\"M" + px(sx.zero_px) + ' ' + px(top + ph) + " L" +
         px(sx.zero_px) + ' ' + px(top + ph + 6) + "\" fill=\"none\" stroke=\"#000000\" stroke-width=\"1\"/>\n";
    for (const double y : {top, top + ph})
      o += "<rect x=\"" + px(b - 3) + "\" y=\"" + px(y - 1.5) + "\" width=\"6\" height=\"3\" fill=\"#ffffff\"/>\n"
           "<path d=\"M" + px(b - 6) + ' ' + px(y + 5) + " L" + px(b - 1) + ' ' + px(y - 5) + " M" +
           px(b + 1) + ' ' + px(y + 5) + " L" + px(b + 6) + ' ' + px(y - 5) +
           "\" fill=\"none\" stroke=\"#000000\" stroke-width=\"1\"/>\n";
    o += "<path d=\"M" + px(b) + ' ' + px(top) + " L" + px(b) + ' ' + px(top + ph) +
         "\" fill=\"none\" stroke=\"#999999\" stroke-width=\"0.8\" stroke-dasharray=\"3 3\"/>\n</g>\n";
  }
  return o;
}

// Frame, ticks and their labels, the axis titles, the plot title and the notes.
std::string axes_svg(const Plot& plot, const Frame& f, const std::vector<std::string>& notes) {
  const double left = f.left, top = f.top, pw = f.pw, ph = f.ph, H = plot.height;
  std::string o;
  o += "<rect x=\"" + px(left) + "\" y=\"" + px(top) + "\" width=\"" + px(pw) + "\" height=\"" +
       px(ph) + "\" fill=\"none\" stroke=\"#000000\" stroke-width=\"1\"/>\n";
  if (!f.empty) o += ticks_svg(f);  // no ticks for axes without data
  // Axis titles, the plot title, the notes.
  const std::string axis_font = "font-size=\"" + fixed(kAxisFontSize, 0) + "\"";
  if (!plot.x.label.empty() || !plot.x.unit.empty())
    o += text_element(left + pw / 2, top + ph + 6 + 17 + 18, "middle", axis_title(plot.x),
                      "class=\"axis-title\" " + axis_font);
  if (!plot.y.label.empty() || !plot.y.unit.empty()) {
    const double x = 18, y = top + ph / 2;
    o += text_element(x, y, "middle", axis_title(plot.y),
                      "class=\"axis-title\" " + axis_font + " transform=\"rotate(-90 " + px(x) +
                          ' ' + px(y) + ")\"");
  }
  if (f.empty)
    o += text_element(left + pw / 2, top + ph / 2, "middle", plot.empty_text,
                      "class=\"empty\" font-size=\"" + fixed(kTitleFontSize + 3, 0) + "\" fill=\"#555555\"");
  if (!plot.title.empty())
    o += text_element(left + pw / 2, 22, "middle", plot.title,
                      "font-size=\"" + fixed(kTitleFontSize, 0) + "\" font-weight=\"bold\"");
  for (std::size_t i = 0; i < notes.size(); ++i)
    o += text_element(left, H - 8 - 15.0 * (notes.size() - 1 - i), "start", notes[i],
                      "font-size=\"" + fixed(kNoteFontSize, 0) + "\" fill=\"#555555\"");

  return o;
}

// The legend, in the corner of the plot area that covers the fewest data pixels.
std::string legend_svg(const Plot& plot, const Frame& f, const std::vector<Pt>& occupied) {
  if (plot.series.empty()) return {};
  const double left = f.left, top = f.top, pw = f.pw, ph = f.ph;
  std::string o;
  std::vector<std::vector<std::string>> labels;  // the lines of each entry
  double text_w = 0;
  std::size_t rows = 0;
  for (std::size_t i = 0; i < plot.series.size(); ++i) {
    labels.push_back(label_lines(plot.series[i].label.empty() ? "series " + std::to_string(i + 1)
                                                              : plot.series[i].label));
    for (const auto& l : labels.back()) text_w = std::max(text_w, text_width(l, kLegendFontSize));
    rows += labels.back().size();
  }
  const double row = 17, pad = 6, sample = 24;
  const double bw = pad + sample + 6 + text_w + pad, bh = pad + row * rows + pad - 2;
  const double inset = 8;
  const std::array<Pt, 4> corners = {Pt{left + pw - inset - bw, top + inset},
                                     Pt{left + inset, top + inset},
                                     Pt{left + pw - inset - bw, top + ph - inset - bh},
                                     Pt{left + inset, top + ph - inset - bh}};
  std::size_t best = 0, best_count = SIZE_MAX;
  for (std::size_t c = 0; c < corners.size(); ++c) {
    const Box b{corners[c].x - 3, corners[c].y - 3, corners[c].x + bw + 3, corners[c].y + bh + 3};
    std::size_t count = 0;
    for (const Pt& p : occupied) count += b.contains(p);
    if (count < best_count) {
      best = c;
      best_count = count;
    }
  }
  const Pt at = corners[best];
  o += "<g class=\"legend\" font-size=\"" + fixed(kLegendFontSize, 0) + "\">\n";
  o += "<rect x=\"" + px(at.x) + "\" y=\"" + px(at.y) + "\" width=\"" + px(bw) + "\" height=\"" +
       px(bh) + "\" fill=\"#ffffff\" fill-opacity=\"0.85\" stroke=\"#999999\" stroke-width=\"0.8\"/>\n";
  std::size_t row_at = 0;
  for (std::size_t i = 0; i < labels.size(); ++i) {
    const Series& s = plot.series[i];
    const std::size_t look = style_index(s, i);
    const double yc = at.y + pad + row * row_at + row / 2 - 1;
    const double x0 = at.x + pad, x1 = x0 + sample;
    if (s.style == Series::points) {
      o += "<g fill=\"" + std::string(kPalette[look % kPalette.size()]) + "\">" +
           marker(static_cast<int>(look), {0.5 * (x0 + x1), yc}) + "</g>\n";
    } else {
      if (!s.y_err.empty())
        o += "<path d=\"M" + px(0.5 * (x0 + x1)) + ' ' + px(yc - 5) + " L" +
             px(0.5 * (x0 + x1)) + ' ' + px(yc + 5) + "\" fill=\"none\" stroke=\"" +
             kPalette[look % kPalette.size()] + "\" stroke-width=\"1\"/>\n";
      o += "<path d=\"M" + px(x0) + ' ' + px(yc) + " L" + px(x1) + ' ' + px(yc) + "\" " +
           stroke_attrs(look, s.style == Series::steps ? 1.5 : 1.8, s.dashed) + "/>\n";
    }
    for (std::size_t l = 0; l < labels[i].size(); ++l)
      o += text_element(x1 + 6, yc + 4 + row * l, "start", labels[i][l]);
    row_at += labels[i].size();
  }
  o += "</g>\n";
  return o;
}

}  // namespace

std::string render(const Plot& plot) {
  if (plot.width < 200 || plot.height < 150 || plot.width > 20000 || plot.height > 20000)
    throw std::invalid_argument("svg: the plot must be between 200 x 150 and 20000 x 20000 px");
  for (std::size_t i = 0; i < plot.series.size(); ++i) check_series(plot.series[i], i);

  const Extents e = data_extents(plot);
  std::vector<std::string> notes;
  auto note = [&](std::size_t count, const char* axis) {
    if (count == 0) return;
    notes.push_back("note: " + std::to_string(count) + (count == 1 ? " point" : " points") +
                    " with " + axis + " \xE2\x89\xA4 0 not shown (log " + axis + " axis)");
  };
  note(e.hidden_x, "x");
  note(e.hidden_y, "y");
  notes.insert(notes.end(), plot.notes.begin(), plot.notes.end());
  notes = wrap_notes(notes, plot.width);

  // Layout: vertical margins first (they fix the y ticks), then the y labels fix the left margin.
  const double W = plot.width, H = plot.height;
  const double top = plot.title.empty() ? 14 : 36;
  const double bottom = 6 + 17 + (plot.x.label.empty() && plot.x.unit.empty() ? 0 : 24) +
                        15.0 * notes.size() + 8;
  const double ph = H - top - bottom;
  if (ph < 40) throw std::invalid_argument("svg: the plot is too short for its notes");
  Ticks ty = axis_ticks(plot.y, e.ey, std::clamp(static_cast<int>(ph / 55), 3, 9), "y");
  std::vector<std::string> ly = tick_labels(ty, plot.y.log);
  double ly_width = 0;
  for (const auto& l : ly) ly_width = std::max(ly_width, text_width(l, kFontSize));
  const double left =
      (plot.y.label.empty() && plot.y.unit.empty() ? 8 : 30) + ly_width + 6 + 6;
  const double right = 22;
  const double pw = W - left - right;
  if (pw < 40) throw std::invalid_argument("svg: the plot is too narrow for its labels");
  // A zero slot takes the left of the plot area; the log axis starts after its break.
  const double slot = plot.x.log && plot.x.zero_slot ? kZeroSlot : 0;
  Ticks tx = axis_ticks(plot.x, e.ex, std::clamp(static_cast<int>((pw - slot) / 90), 3, 9), "x");
  std::vector<std::string> lx = tick_labels(tx, plot.x.log);
  const Scale sx{tx.lo, tx.hi, left + slot, left + pw, plot.x.log, slot > 0 ? left + 16 : NAN};
  const Scale sy{ty.lo, ty.hi, top + ph, top, plot.y.log};
  const bool empty = e.ey.empty() && !plot.empty_text.empty();
  const Frame f{left, top, pw, ph, std::move(tx), std::move(ty), std::move(lx), std::move(ly),
                sx, sy, empty};
  const std::string id = plot_id(plot);

  std::string o;
  o.reserve(16384);
  o += "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n";
  o += "<svg xmlns=\"http://www.w3.org/2000/svg\" version=\"1.1\" width=\"" +
       std::to_string(plot.width) + "\" height=\"" + std::to_string(plot.height) +
       "\" viewBox=\"0 0 " + std::to_string(plot.width) + ' ' + std::to_string(plot.height) +
       "\" font-family=\"DejaVu Sans, Helvetica, Arial, sans-serif\" font-size=\"" +
       fixed(kFontSize, 0) + "\">\n";
  o += "<title>" + escape(plot.title.empty() ? "plot" : plot.title) + "</title>\n";
  o += "<defs><clipPath id=\"" + id + "\"><rect x=\"" + px(left) + "\" y=\"" + px(top) +
       "\" width=\"" + px(pw) + "\" height=\"" + px(ph) + "\"/></clipPath></defs>\n";
  o += "<rect x=\"0\" y=\"0\" width=\"" + std::to_string(plot.width) + "\" height=\"" +
       std::to_string(plot.height) + "\" fill=\"#ffffff\"/>\n";

  // Grid at the major ticks.
  o += "<g stroke=\"#e3e3e3\" stroke-width=\"1\">\n";
  for (double v : empty ? std::vector<double>{} : f.tx.major)
    if (const double x = sx(v); x > left + 0.5 && x < left + pw - 0.5)
      o += "<path d=\"M" + px(x) + ' ' + px(top) + " L" + px(x) + ' ' + px(top + ph) + "\"/>\n";
  for (double v : empty ? std::vector<double>{} : f.ty.major)
    if (const double y = sy(v); y > top + 0.5 && y < top + ph - 0.5)
      o += "<path d=\"M" + px(left) + ' ' + px(y) + " L" + px(left + pw) + ' ' + px(y) + "\"/>\n";
  o += "</g>\n";

  std::vector<Pt> occupied;  // pixels the data covers, for the legend's placement
  o += series_svg(plot, f, id, occupied);
  o += axes_svg(plot, f, notes);
  if (!empty) o += legend_svg(plot, f, occupied);
  o += "</svg>\n";
  return o;
}

std::string render_panels(const std::vector<Plot>& panels, int columns, const std::string& title) {
  if (panels.empty()) throw std::invalid_argument("svg: render_panels needs at least one panel");
  if (columns < 1) throw std::invalid_argument("svg: render_panels needs columns >= 1");
  const int n = static_cast<int>(panels.size());
  const int cols = std::min(columns, n), rows = (n + cols - 1) / cols;
  // Every panel of a row is as wide as the widest, every row as high as its highest panel.
  int cell_w = 0;
  std::vector<int> row_h(rows, 0);
  for (int k = 0; k < n; ++k) {
    cell_w = std::max(cell_w, panels[k].width);
    row_h[k / cols] = std::max(row_h[k / cols], panels[k].height);
  }
  const int head = title.empty() ? 0 : 28;
  int height = head;
  for (int h : row_h) height += h;
  const int width = cell_w * cols;
  std::string o = "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n";
  o += "<svg xmlns=\"http://www.w3.org/2000/svg\" version=\"1.1\" width=\"" +
       std::to_string(width) + "\" height=\"" + std::to_string(height) + "\" viewBox=\"0 0 " +
       std::to_string(width) + ' ' + std::to_string(height) +
       "\" font-family=\"DejaVu Sans, Helvetica, Arial, sans-serif\" font-size=\"" +
       fixed(kFontSize, 0) + "\">\n";
  std::string heading = title;
  if (heading.empty())
    for (const auto& p : panels) heading += (heading.empty() ? "" : "; ") + p.title;
  o += "<title>" + escape(heading.empty() ? "plots" : heading) + "</title>\n";
  o += "<rect x=\"0\" y=\"0\" width=\"" + std::to_string(width) + "\" height=\"" +
       std::to_string(height) + "\" fill=\"#ffffff\"/>\n";
  if (!title.empty())
    o += text_element(width / 2.0, 20, "middle", title,
                      "font-size=\"" + fixed(kTitleFontSize + 1, 0) + "\" font-weight=\"bold\"");
  int y = head;
  for (int k = 0; k < n; ++k) {
    if (k > 0 && k % cols == 0) y += row_h[k / cols - 1];
    std::string panel = render(panels[k]);
    panel.erase(0, panel.find('\n') + 1);  // the XML declaration: one per document
    // The panel's root <svg> becomes a nested viewport at its place in the grid.
    const std::string at = "<svg x=\"" + std::to_string((k % cols) * cell_w) + "\" y=\"" +
                           std::to_string(y) + "\" ";
    panel.replace(0, 5, at);
    o += panel;
  }
  o += "</svg>\n";
  return o;
}

}  // namespace taplab::server::svg
