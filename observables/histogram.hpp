// Histograms and binned means: the common currency of the paper's distributions (P(v), P(f/<f>),
// P(dz), P(dh), PHYSICS.md §5) and of its correlation plots (mean displacement against free volume
// or compression, mean compression against Voronoi volume).
#pragma once

#include <cstddef>
#include <optional>
#include <span>
#include <utility>
#include <vector>

namespace taplab::observables {

// A histogram on `bins` equal bins. edges has bins + 1 entries; counts[b] is the number of values
// in [edges[b], edges[b+1]) (the last bin also takes values equal to its upper edge); density[b] =
// counts[b] / (samples * width), so that sum(density * width) = 1 whenever samples > 0 (all zero
// otherwise); samples is the number of values that fell inside the range.
struct Histogram {
  std::vector<double> edges, counts, density;
  std::size_t samples = 0;
};

// `range` absent: [min, max] of the finite values (widened to [x - 1/2, x + 1/2] when all values
// are equal x, and [0, 1] when there are none). Non-finite values and values outside the range are
// not counted. Throws std::invalid_argument for bins < 1 or an empty or non-finite range.
Histogram histogram(std::span<const double> values, int bins,
                    std::optional<std::pair<double, double>> range = std::nullopt);

// The mean of y in bins of x (paper Figs. of <Delta> against V_F and C, <C> against v). Per bin:
// its centre, the number of points, the mean of their y and its standard error s / sqrt(count)
// with s the sample standard deviation (n - 1). An empty bin has mean NaN; a bin with one point
// has standard error NaN. `range` and the treatment of non-finite or out-of-range x are as for
// histogram(); pairs with a non-finite y are skipped.
struct BinnedMean {
  std::vector<double> edges;   // bins + 1
  std::vector<double> centre;  // bins
  std::vector<double> mean;
  std::vector<double> standard_error;
  std::vector<std::size_t> count;
};

// Throws std::invalid_argument when x and y differ in size, or as histogram() does.
BinnedMean binned_mean(std::span<const double> x, std::span<const double> y, int bins,
                       std::optional<std::pair<double, double>> range = std::nullopt);

}  // namespace taplab::observables
