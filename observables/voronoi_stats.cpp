#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "observables/voronoi.hpp"

namespace taplab::observables {

VoronoiStats voronoi_stats(std::span<const double> volumes, int bins, std::optional<double> v_min) {
  if (volumes.size() < 2) throw std::invalid_argument("voronoi_stats: need at least 2 volumes");
  if (bins < 1) throw std::invalid_argument("voronoi_stats: bins must be at least 1");
  const double nan = std::numeric_limits<double>::quiet_NaN();
  VoronoiStats s;
  const double n = static_cast<double>(volumes.size());
  s.samples = volumes.size();
  double sum = 0;
  for (double v : volumes) sum += v;
  s.mean = sum / n;
  double m2 = 0, m3 = 0;
  for (double v : volumes) {
    const double d = v - s.mean;
    m2 += d * d;
    m3 += d * d * d;
  }
  s.sigma = std::sqrt(m2 / (n - 1.0));
  m2 /= n;
  m3 /= n;
  s.skewness = m2 > 0 ? m3 / std::pow(m2, 1.5) : nan;
  s.v_min_given = v_min.has_value();
  s.v_min = v_min ? *v_min : *std::min_element(volumes.begin(), volumes.end());
  const double gap = s.mean - s.v_min;
  s.k = s.sigma > 0 ? gap * gap / (s.sigma * s.sigma) : nan;
  if (s.skewness > 0) {
    s.k_moments = 4.0 / (s.skewness * s.skewness);
    s.v_min_moments = s.mean - 2.0 * s.sigma / s.skewness;
  } else {
    s.k_moments = s.v_min_moments = nan;
  }
  s.p_v = histogram(volumes, bins);
  if (s.sigma > 0) {
    std::vector<double> reduced(volumes.size());
    for (std::size_t i = 0; i < volumes.size(); ++i) reduced[i] = (volumes[i] - s.mean) / s.sigma;
    s.collapsed = histogram(reduced, bins);
  }
  return s;
}

}  // namespace taplab::observables
