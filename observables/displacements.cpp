#include "observables/displacements.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace taplab::observables {

std::vector<engine::Vec3> displacements(std::span<const engine::Vec3> before,
                                        std::span<const engine::Vec3> after,
                                        std::span<const int> grains) {
  if (before.size() != after.size())
    throw std::invalid_argument("displacements: before and after differ in size");
  std::vector<engine::Vec3> d;
  d.reserve(grains.size());
  for (int i : grains) {
    if (i < 0 || static_cast<std::size_t>(i) >= before.size())
      throw std::invalid_argument("displacements: grain index out of range");
    d.push_back(after[i] - before[i]);
  }
  return d;
}

double excess_kurtosis(std::span<const double> x) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  if (x.size() < 2) return nan;
  double mean = 0;
  for (double v : x) mean += v;
  mean /= x.size();
  double m2 = 0, m4 = 0;
  for (double v : x) {
    const double d2 = (v - mean) * (v - mean);
    m2 += d2;
    m4 += d2 * d2;
  }
  m2 /= x.size();
  m4 /= x.size();
  if (!(m2 > 0)) return nan;
  return m4 / (3.0 * m2 * m2) - 1.0;
}

DisplacementKurtosis displacement_kurtosis(std::span<const engine::Vec3> displacement) {
  std::vector<double> h, z;
  h.reserve(2 * displacement.size());
  z.reserve(displacement.size());
  for (const auto& d : displacement) {
    h.push_back(d.x);
    h.push_back(d.y);
    z.push_back(d.z);
  }
  return {excess_kurtosis(h), excess_kurtosis(z)};
}

DisplacementKurtosis displacement_kurtosis(std::span<const engine::Vec3> before,
                                           std::span<const engine::Vec3> after,
                                           std::span<const int> grains) {
  return displacement_kurtosis(displacements(before, after, grains));
}

DisplacementStats displacement_stats(std::span<const engine::Vec3> before,
                                     std::span<const engine::Vec3> after,
                                     std::span<const int> grains, int bins) {
  const std::vector<engine::Vec3> d = displacements(before, after, grains);
  DisplacementStats s;
  s.grains = d.size();
  std::vector<double> dz, dh;
  dz.reserve(d.size());
  dh.reserve(2 * d.size());
  s.magnitude.reserve(d.size());
  for (const auto& v : d) {
    dz.push_back(v.z);
    dh.push_back(std::abs(v.x));
    dh.push_back(std::abs(v.y));
    s.magnitude.push_back(engine::norm(v));
    s.mean_dz += v.z;
    s.mean_magnitude += s.magnitude.back();
  }
  if (!d.empty()) {
    s.mean_dz /= d.size();
    s.mean_magnitude /= d.size();
  }
  s.dz = histogram(dz, bins);
  s.dh = histogram(dh, bins);
  s.alpha2 = displacement_kurtosis(d);
  return s;
}

std::vector<double> cos_alpha(std::span<const engine::Vec3> previous,
                              std::span<const engine::Vec3> next) {
  if (previous.size() != next.size())
    throw std::invalid_argument("cos_alpha: the two sets of displacements differ in size");
  std::vector<double> c(previous.size());
  for (std::size_t i = 0; i < c.size(); ++i) {
    const double den = engine::norm(previous[i]) * engine::norm(next[i]);
    c[i] = den > 0 ? std::clamp(engine::dot(previous[i], next[i]) / den, -1.0, 1.0)
                   : std::numeric_limits<double>::quiet_NaN();
  }
  return c;
}

}  // namespace taplab::observables
