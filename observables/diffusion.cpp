#include "observables/diffusion.hpp"

#include <cmath>
#include <stdexcept>

namespace taplab::observables {

Msd msd(const std::vector<std::vector<engine::Vec3>>& unwrapped_by_tap, int t_w,
        std::span<const int> grains) {
  const int T = static_cast<int>(unwrapped_by_tap.size()) - 1;
  if (!(t_w >= 0 && t_w < T)) throw std::invalid_argument("msd: need 0 <= t_w < last tap");
  if (grains.empty()) throw std::invalid_argument("msd: no grains");
  const std::size_t n_all = unwrapped_by_tap[0].size();
  for (const auto& tap : unwrapped_by_tap)
    if (tap.size() != n_all) throw std::invalid_argument("msd: taps differ in grain count");
  for (int i : grains)
    if (i < 0 || static_cast<std::size_t>(i) >= n_all)
      throw std::invalid_argument("msd: grain index out of range");
  Msd m;
  m.t_w = t_w;
  m.grains = grains.size();
  const double N = static_cast<double>(grains.size());
  const auto& origin = unwrapped_by_tap[t_w];
  m.per_grain.reserve(static_cast<std::size_t>(T - t_w) * grains.size());
  for (int t = 1; t <= T - t_w; ++t) {
    const auto& now = unwrapped_by_tap[t_w + t];
    double sum = 0;
    for (int i : grains) {
      const double r2 = engine::norm2(now[i] - origin[i]);
      m.per_grain.push_back(r2);
      sum += r2;
    }
    const double mean = sum / N;
    double ss = 0;
    for (std::size_t k = m.per_grain.size() - grains.size(); k < m.per_grain.size(); ++k)
      ss += (m.per_grain[k] - mean) * (m.per_grain[k] - mean);
    m.t.push_back(t);
    m.r2.push_back(mean);
    m.standard_error.push_back(N > 1 ? std::sqrt(ss / (N - 1.0) / N) : 0.0);
  }
  return m;
}

DiffusionFit fit_diffusion(const Msd& m, int t_from, int t_to) {
  const int lags = static_cast<int>(m.t.size());
  if (!(t_from >= 1 && t_from <= t_to && t_to <= lags))
    throw std::invalid_argument("fit_diffusion: need 1 <= t_from <= t_to <= largest lag");
  const std::size_t n = m.grains;
  if (n == 0 || m.per_grain.size() != static_cast<std::size_t>(lags) * n ||
      m.r2.size() != m.t.size())
    throw std::invalid_argument("fit_diffusion: the Msd is inconsistent (not from msd())");
  DiffusionFit f;
  f.t_from = t_from;
  f.t_to = t_to;
  f.points = static_cast<std::size_t>(t_to - t_from + 1);
  double stt = 0;
  for (int t = t_from; t <= t_to; ++t) stt += static_cast<double>(t) * t;
  // D_i = sum_t t r_i^2(t) / (6 sum t^2).
  std::vector<double> d_i(n, 0.0);
  for (int t = t_from; t <= t_to; ++t) {
    const double* row = m.per_grain.data() + static_cast<std::size_t>(t - 1) * n;
    for (std::size_t i = 0; i < n; ++i) d_i[i] += t * row[i];
  }
  double sum = 0;
  for (double& d : d_i) {
    d /= 6.0 * stt;
    sum += d;
  }
  f.D = sum / n;
  double ss = 0;
  for (double d : d_i) ss += (d - f.D) * (d - f.D);
  f.standard_error = n > 1 ? std::sqrt(ss / (n - 1.0) / n) : 0.0;
  double rr = 0;
  for (int t = t_from; t <= t_to; ++t) {
    const double e = m.r2[t - 1] - 6.0 * f.D * t;
    rr += e * e;
  }
  f.residual_rms = std::sqrt(rr / f.points);
  return f;
}

}  // namespace taplab::observables
