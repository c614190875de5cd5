// Per-tap displacements Delta_i = r_i(n+1) - r_i(n) (paper Sec. "Particle displacements",
// Figs. 8-10; PHYSICS.md §5): P(Delta z), P(Delta h), the excess kurtosis alpha_2 of the
// horizontal and vertical components, and the angle between successive displacements.
#pragma once

#include <cstddef>
#include <span>
#include <vector>

#include "engine/vec3.hpp"
#include "observables/histogram.hpp"

namespace taplab::observables {

// after[i] - before[i] for every i in `grains`, in that order. Positions must be unwrapped (the
// engine keeps them so): a wrapped position would show a jump of the period. Throws
// std::invalid_argument when before and after differ in size or an index is out of range.
std::vector<engine::Vec3> displacements(std::span<const engine::Vec3> before,
                                        std::span<const engine::Vec3> after,
                                        std::span<const int> grains);

// alpha_2 = <(x - <x>)^4> / (3 <(x - <x>)^2>^2) - 1 with population moments (PHYSICS.md §5; the
// paper prints the ratio inverted): 0 for a Gaussian, -2/3 for a symmetric two-point law.
// NaN for fewer than 2 values or zero variance.
double excess_kurtosis(std::span<const double> x);

// alpha_2 of a set of displacements: z from the Delta z; h from the signed Delta x and Delta y
// pooled into one sample (2 values per grain; the kurtosis of |Delta h| would not be the
// excess kurtosis of a component), as the paper pools the horizontal components.
struct DisplacementKurtosis {
  double h = 0, z = 0;
};
DisplacementKurtosis displacement_kurtosis(std::span<const engine::Vec3> displacement);
// Between two sets of positions: a single tap (n, n+1), or the total displacement since n0
// (paper Fig. 10: positions at n0 and n).
DisplacementKurtosis displacement_kurtosis(std::span<const engine::Vec3> before,
                                           std::span<const engine::Vec3> after,
                                           std::span<const int> grains);

struct DisplacementStats {
  std::size_t grains = 0;
  Histogram dz;                    // P(Delta z) on [min, max]
  Histogram dh;                    // P(Delta h), Delta h = |Delta x| and |Delta y| pooled
  DisplacementKurtosis alpha2;     // as displacement_kurtosis()
  double mean_dz = 0;              // <Delta z> (negative when the pack compacts)
  double mean_magnitude = 0;       // <|Delta|>
  std::vector<double> magnitude;   // |Delta_i| per grain, in `grains` order (for xi_p, V_F plots)
};
DisplacementStats displacement_stats(std::span<const engine::Vec3> before,
                                     std::span<const engine::Vec3> after,
                                     std::span<const int> grains, int bins);

// cos alpha_i = Delta_n . Delta_{n+1} / (|Delta_n| |Delta_{n+1}|) per grain (PHYSICS.md §5, the
// paper misprints the denominator as |Delta_{n+1}|^2); NaN where either displacement is zero.
// Throws std::invalid_argument when the two differ in size.
std::vector<double> cos_alpha(std::span<const engine::Vec3> previous,
                              std::span<const engine::Vec3> next);

}  // namespace taplab::observables
