// Normal contact forces of a pack at rest: their distribution in a horizontal slice (paper
// Sec. "Force distribution", contact points with 8 < z < 10 cm; PHYSICS.md §5) and the
// compression C_i = sum_j |f_ij| of each grain (paper Eq. 4).
#pragma once

#include <cstddef>
#include <optional>
#include <span>
#include <utility>
#include <vector>

#include "engine/contact/laws.hpp"
#include "engine/vec3.hpp"
#include "observables/histogram.hpp"

namespace taplab::observables {

struct Contact {
  int i = 0, j = 0;        // i mobile, i < j; j mobile or frozen
  double overlap = 0;      // delta = d - r [length]
  double force = 0;        // |f_n|, the law's elastic normal force (k_n delta: linear) [force]
  engine::Vec3 normal;     // unit vector from j (nearest image) to i
  engine::Vec3 point;      // contact point: the midpoint of the centres, in i's (unwrapped) frame
};

// Every pair of grains closer than `diameter` (minimum image in x and y, periods side_x and
// side_y), between two mobile grains ([0, n_mobile)) or a mobile and a frozen one ([n_mobile,
// all.size())); pairs of frozen grains carry no force that the pack feels and are left out.
// Ordered by (i, j).
// The force is the elastic normal part of the scene's contact law (PHYSICS.md §2; k_n delta for
// the linear law): at rest the dashpot term vanishes with the velocities, and the tangential
// (friction) force is not a normal force. Throws std::invalid_argument for a side < 2 diameter (a
// pair could then touch through two images), diameter <= 0 or n_mobile outside [0, all.size()].
std::vector<Contact> normal_contacts(std::span<const engine::Vec3> all, int n_mobile, double side_x,
                                     double side_y, double diameter, const engine::ElasticLaw& law);
// The linear law, k_n [dyn/cm].
inline std::vector<Contact> normal_contacts(std::span<const engine::Vec3> all, int n_mobile,
                                            double side_x, double side_y, double diameter,
                                            double kn) {
  const engine::ElasticLaw linear{engine::contact_law_index<engine::Linear>(), kn, 0.0, diameter};
  return normal_contacts(all, n_mobile, side_x, side_y, diameter, linear);
}
// A square base.
template <class Law>
std::vector<Contact> normal_contacts(std::span<const engine::Vec3> all, int n_mobile, double side,
                                     double diameter, const Law& law) {
  return normal_contacts(all, n_mobile, side, side, diameter, law);
}

struct ForceDistribution {
  std::size_t contacts = 0;  // contacts with z_lo < z(point) < z_hi
  double mean_force = 0;     // <f> over them; 0 if none
  Histogram p;               // P(f/<f>)
};

// P(f/<f>) of the contacts whose contact point lies strictly between z_lo and z_hi. The histogram
// spans [0, max f/<f>] unless `range` is given.
ForceDistribution forces_in_slab(std::span<const Contact> contacts, double z_lo, double z_hi,
                                 int bins = 30,
                                 std::optional<std::pair<double, double>> range = std::nullopt);

// C_i = sum over the contacts of grain i of |f_ij|, for i in [0, n): a contact adds its force to
// both of its grains (frozen grains get only their mobile partners' forces). Throws
// std::invalid_argument when a contact names a grain >= n.
std::vector<double> compression(std::span<const Contact> contacts, std::size_t n);

}  // namespace taplab::observables
