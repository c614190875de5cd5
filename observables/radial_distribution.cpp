#include "observables/radial_distribution.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>

#include "engine/geometry.hpp"
#include "observables/periodic_pairs.hpp"

namespace taplab::observables {

RadialDistribution radial_distribution(std::span<const engine::Vec3> all,
                                       std::span<const int> bulk, double side_x, double side_y,
                                       double z_lo, double z_hi, double r_max, int bins) {
  if (bins < 1) throw std::invalid_argument("radial_distribution: bins must be at least 1");
  if (!(z_hi > z_lo)) throw std::invalid_argument("radial_distribution: need z_lo < z_hi");
  for (int i : bulk)
    if (i < 0 || static_cast<std::size_t>(i) >= all.size())
      throw std::invalid_argument("radial_distribution: bulk index out of range");
  const detail::PeriodicNeighbors near(all, side_x, side_y, r_max, "radial_distribution", 2);

  RadialDistribution out;
  out.edges.resize(bins + 1);
  out.r.resize(bins);
  const double width = r_max / bins;
  for (int b = 0; b <= bins; ++b) out.edges[b] = b * width;
  out.edges[bins] = r_max;
  for (int b = 0; b < bins; ++b) out.r[b] = 0.5 * (out.edges[b] + out.edges[b + 1]);
  out.pairs.assign(bins, 0.0);
  out.ideal.assign(bins, 0.0);
  out.bulk_grains = bulk.size();

  const auto in_range = [&](double z) { return z >= z_lo && z <= z_hi; };
  for (const auto& p : all) out.partners += in_range(p.z);
  const double slab_volume = side_x * side_y * (z_hi - z_lo);
  out.density = out.partners / slab_volume;

  std::vector<double> ball(bins + 1);
  for (int i : bulk) {
    const engine::Vec3& p = all[i];
    near.within(p, [&](int j, const engine::Vec3&, double r2) {
      if (j == i || !in_range(all[j].z)) return;
      const int b = std::min(bins - 1, static_cast<int>(std::sqrt(r2) / width));
      out.pairs[b] += 1.0;
    });
    const double rho = (static_cast<double>(out.partners) - (in_range(p.z) ? 1.0 : 0.0)) /
                       slab_volume;
    for (int b = 0; b <= bins; ++b)
      ball[b] = b == 0 ? 0.0 : engine::sphere_slab_volume(p.z, out.edges[b], z_lo, z_hi);
    for (int b = 0; b < bins; ++b) out.ideal[b] += rho * (ball[b + 1] - ball[b]);
  }
  for (int b = 0; b < bins; ++b)
    out.g.push_back(out.ideal[b] > 0 ? out.pairs[b] / out.ideal[b]
                                     : std::numeric_limits<double>::quiet_NaN());
  return out;
}

}  // namespace taplab::observables
