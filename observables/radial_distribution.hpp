// The radial distribution function g(r) of the bulk grains (paper Fig. 5; PHYSICS.md §5: peaks at
// d, sqrt(3) d and 2 d, normalised to 1 at large r, x and y periodic).
#pragma once

#include <cstddef>
#include <span>
#include <vector>

#include "engine/vec3.hpp"

namespace taplab::observables {

struct RadialDistribution {
  std::vector<double> edges;   // bins + 1, from 0 to r_max
  std::vector<double> r;       // bin centres
  std::vector<double> g;       // pairs / ideal; NaN where ideal is 0
  std::vector<double> pairs;   // (bulk grain, partner) pairs counted in the bin
  std::vector<double> ideal;   // their expectation for uniform points at the same density
  std::size_t bulk_grains = 0;
  std::size_t partners = 0;    // grains with z in [z_lo, z_hi]
  double density = 0;          // partners / (side_x side_y (z_hi - z_lo))
};

// g(r) around the grains `bulk` (indices into `all`), every other grain of `all` with z in
// [z_lo, z_hi] counting as a partner, at the minimum-image distance in x and y (periods side_x and
// side_y).
// Normalisation for a slab of finite height: for bulk grain i the ideal count in the shell
// [r_b, r_b+1) is rho_i (V(r_b+1) - V(r_b)), V(r) the volume of the ball of radius r about x_i
// that lies inside z_lo <= z <= z_hi (exact, engine::sphere_slab_volume), and
// rho_i = (partners other than i) / (side_x side_y (z_hi - z_lo)); g = sum_i count_i / sum_i ideal_i.
// For uniform random points this makes E[pairs] = ideal exactly in every bin, walls included.
// Throws std::invalid_argument for r_max outside (0, half the shorter side], bins < 1,
// z_hi <= z_lo, or a bulk index outside `all`.
RadialDistribution radial_distribution(std::span<const engine::Vec3> all,
                                       std::span<const int> bulk, double side_x, double side_y,
                                       double z_lo, double z_hi, double r_max, int bins);
// A square base.
inline RadialDistribution radial_distribution(std::span<const engine::Vec3> all,
                                              std::span<const int> bulk, double side, double z_lo,
                                              double z_hi, double r_max, int bins) {
  return radial_distribution(all, bulk, side, side, z_lo, z_hi, r_max, bins);
}

}  // namespace taplab::observables
