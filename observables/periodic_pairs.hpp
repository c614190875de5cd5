// Internal to observables/: neighbours within a distance, minimum image in x and y, through the
// engine's cell grid (the same periodic binning the contact loop uses).
#pragma once

#include <algorithm>
#include <span>
#include <stdexcept>
#include <string>

#include "engine/neighbors.hpp"
#include "engine/vec3.hpp"

namespace taplab::observables::detail {

// Points of `pos` binned once; within(p, reach, f) calls f(j, dr, r2) for every j whose image
// lies strictly closer than `reach` to p, with dr = (image of x_j) - p and r2 = |dr|^2. With
// reach <= side/2 at most one image of each j qualifies (two images are `side` apart); p's own
// index is not excluded (the caller skips it).
class PeriodicNeighbors {
 public:
  // `cells_per_reach`: 1 suits a reach of about a grain spacing (contacts); 2 a reach of several
  // spacings (g(r)), where cells of reach/2 visit 15.6 reach^3 instead of 27 reach^3.
  PeriodicNeighbors(std::span<const engine::Vec3> pos, double side, double reach,
                    const char* who, int cells_per_reach = 1)
      : pos_(pos), side_(side), reach_(reach) {
    if (!(side > 0.0)) throw std::invalid_argument(std::string(who) + ": side must be positive");
    if (!(reach > 0.0) || reach > 0.5 * side)
      throw std::invalid_argument(std::string(who) + ": the distance must be in (0, side/2]");
    // Never cells below side/32: a short reach must not make a huge grid.
    grid_.build(pos, side, std::max(reach / cells_per_reach, side / 32.0));
  }

  template <class F>
  void within(const engine::Vec3& p, F&& f) const {
    const double reach2 = reach_ * reach_;
    grid_.for_each_near(p, reach_, [&](int j, int kx, int ky) {
      const engine::Vec3 dr{pos_[j].x + kx * side_ - p.x, pos_[j].y + ky * side_ - p.y,
                            pos_[j].z - p.z};
      const double r2 = engine::norm2(dr);
      if (r2 < reach2) f(j, dr, r2);
    });
  }

 private:
  std::span<const engine::Vec3> pos_;
  double side_, reach_;
  engine::CellGrid grid_;
};

}  // namespace taplab::observables::detail
