#include "observables/contacts.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "observables/periodic_pairs.hpp"

namespace taplab::observables {

std::vector<Contact> normal_contacts(std::span<const engine::Vec3> all, int n_mobile, double side_x,
                                     double side_y, double diameter, const engine::ElasticLaw& law) {
  if (!(diameter > 0.0)) throw std::invalid_argument("normal_contacts: diameter must be > 0");
  if (!(side_x >= 2.0 * diameter) || !(side_y >= 2.0 * diameter))
    throw std::invalid_argument("normal_contacts: each side of the base must be at least 2 diameters");
  if (n_mobile < 0 || static_cast<std::size_t>(n_mobile) > all.size())
    throw std::invalid_argument("normal_contacts: n_mobile outside [0, all.size()]");
  std::vector<Contact> out;
  if (all.empty()) return out;
  const detail::PeriodicNeighbors near(all, side_x, side_y, diameter, "normal_contacts");
  std::vector<Contact> mine;
  for (int i = 0; i < n_mobile; ++i) {
    mine.clear();
    near.within(all[i], [&](int j, const engine::Vec3& dr, double r2) {
      if (j <= i || r2 == 0.0) return;  // each pair once; coincident centres have no normal
      const double r = std::sqrt(r2);
      Contact c;
      c.i = i;
      c.j = j;
      c.overlap = diameter - r;
      c.force = law.normal_force(c.overlap);
      c.normal = dr * (-1.0 / r);
      c.point = all[i] + 0.5 * dr;
      mine.push_back(c);
    });
    std::sort(mine.begin(), mine.end(), [](const Contact& a, const Contact& b) { return a.j < b.j; });
    out.insert(out.end(), mine.begin(), mine.end());
  }
  return out;
}

ForceDistribution forces_in_slab(std::span<const Contact> contacts, double z_lo, double z_hi,
                                 int bins, std::optional<std::pair<double, double>> range) {
  ForceDistribution out;
  std::vector<double> f;
  for (const auto& c : contacts)
    if (c.point.z > z_lo && c.point.z < z_hi) f.push_back(c.force);
  out.contacts = f.size();
  double sum = 0;
  for (double x : f) sum += x;
  if (!f.empty()) out.mean_force = sum / f.size();
  if (out.mean_force > 0)
    for (double& x : f) x /= out.mean_force;
  if (!range && !f.empty()) range = std::pair{0.0, std::max(*std::max_element(f.begin(), f.end()), 1e-300)};
  out.p = histogram(f, bins, range);
  return out;
}

std::vector<double> compression(std::span<const Contact> contacts, std::size_t n) {
  std::vector<double> c(n, 0.0);
  for (const auto& k : contacts) {
    if (k.i < 0 || k.j < 0 || static_cast<std::size_t>(k.i) >= n ||
        static_cast<std::size_t>(k.j) >= n)
      throw std::invalid_argument("compression: a contact names a grain outside [0, n)");
    c[k.i] += std::abs(k.force);
    c[k.j] += std::abs(k.force);
  }
  return c;
}

}  // namespace taplab::observables
