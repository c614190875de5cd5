#include "observables/histogram.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace taplab::observables {
namespace {

struct Binning {
  double lo = 0, hi = 1, width = 1;
  int bins = 1;

  // Bin of x, or -1 outside [lo, hi]; x == hi goes into the last bin.
  int bin_of(double x) const {
    if (!std::isfinite(x) || x < lo || x > hi) return -1;
    const int b = static_cast<int>((x - lo) / width);
    return std::clamp(b, 0, bins - 1);
  }
};

Binning make_binning(std::span<const double> x, int bins,
                     const std::optional<std::pair<double, double>>& range) {
  if (bins < 1) throw std::invalid_argument("histogram: bins must be at least 1");
  Binning b;
  b.bins = bins;
  if (range) {
    b.lo = range->first;
    b.hi = range->second;
    if (!std::isfinite(b.lo) || !std::isfinite(b.hi) || !(b.hi > b.lo))
      throw std::invalid_argument("histogram: range must be finite with hi > lo");
  } else {
    double lo = std::numeric_limits<double>::infinity(), hi = -lo;
    for (double v : x)
      if (std::isfinite(v)) { lo = std::min(lo, v); hi = std::max(hi, v); }
    if (!(lo <= hi)) { lo = 0; hi = 1; }                 // no finite value
    else if (lo == hi) { lo -= 0.5; hi += 0.5; }       // all equal
    b.lo = lo;
    b.hi = hi;
  }
  b.width = (b.hi - b.lo) / bins;
  return b;
}

std::vector<double> edges_of(const Binning& b) {
  std::vector<double> e(b.bins + 1);
  for (int k = 0; k <= b.bins; ++k) e[k] = b.lo + k * b.width;
  e[b.bins] = b.hi;
  return e;
}

}  // namespace

Histogram histogram(std::span<const double> values, int bins,
                    std::optional<std::pair<double, double>> range) {
  const Binning b = make_binning(values, bins, range);
  Histogram h;
  h.edges = edges_of(b);
  h.counts.assign(bins, 0.0);
  h.density.assign(bins, 0.0);
  for (double v : values) {
    const int k = b.bin_of(v);
    if (k < 0) continue;
    h.counts[k] += 1.0;
    ++h.samples;
  }
  if (h.samples > 0)
    for (int k = 0; k < bins; ++k) h.density[k] = h.counts[k] / (h.samples * b.width);
  return h;
}

BinnedMean binned_mean(std::span<const double> x, std::span<const double> y, int bins,
                       std::optional<std::pair<double, double>> range) {
  if (x.size() != y.size()) throw std::invalid_argument("binned_mean: x and y differ in size");
  const Binning b = make_binning(x, bins, range);
  BinnedMean out;
  out.edges = edges_of(b);
  out.centre.resize(bins);
  for (int k = 0; k < bins; ++k) out.centre[k] = 0.5 * (out.edges[k] + out.edges[k + 1]);
  out.count.assign(bins, 0);
  std::vector<double> sum(bins, 0.0);
  for (std::size_t i = 0; i < x.size(); ++i) {
    const int k = b.bin_of(x[i]);
    if (k < 0 || !std::isfinite(y[i])) continue;
    ++out.count[k];
    sum[k] += y[i];
  }
  const double nan = std::numeric_limits<double>::quiet_NaN();
  out.mean.assign(bins, nan);
  out.standard_error.assign(bins, nan);
  for (int k = 0; k < bins; ++k)
    if (out.count[k] > 0) out.mean[k] = sum[k] / out.count[k];
  // Second pass about the bin means (no cancellation from sum of squares).
  std::vector<double> ss(bins, 0.0);
  for (std::size_t i = 0; i < x.size(); ++i) {
    const int k = b.bin_of(x[i]);
    if (k < 0 || !std::isfinite(y[i])) continue;
    const double d = y[i] - out.mean[k];
    ss[k] += d * d;
  }
  for (int k = 0; k < bins; ++k)
    if (out.count[k] > 1) {
      const double n = static_cast<double>(out.count[k]);
      out.standard_error[k] = std::sqrt(ss[k] / (n - 1.0) / n);
    }
  return out;
}

}  // namespace taplab::observables
