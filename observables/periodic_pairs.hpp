// Internal to observables/: neighbours within a distance, minimum image in x and y, through the
// engine's cell grid (the same periodic binning the contact loop uses).
#pragma once

#include <algorithm>
#include <cmath>
#include <span>
#include <stdexcept>
#include <string>

#include "engine/neighbors.hpp"
#include "engine/vec3.hpp"

namespace taplab::observables::detail {

// Points of `pos` binned once; within(p, f) calls f(j, dr, r2) for every j whose image lies
// strictly closer than `reach` to p, with dr = (image of x_j) - p and r2 = |dr|^2. Periods
// side_x, side_y in x and y (a rectangular base; one side for a square one). With reach <= half
// the shorter period at most one image of each j qualifies (two images are a period apart); p's
// own index is not excluded (the caller skips it).
class PeriodicNeighbors {
 public:
  // `cells_per_reach`: 1 suits a reach of about a grain spacing (contacts); 2 a reach of several
  // spacings (g(r)), where cells of reach/2 visit 15.6 reach^3 instead of 27 reach^3.
  PeriodicNeighbors(std::span<const engine::Vec3> pos, double side_x, double side_y, double reach,
                    const char* who, int cells_per_reach = 1)
      : pos_(pos), side_x_(side_x), side_y_(side_y), reach_(reach) {
    if (!(side_x > 0.0) || !(side_y > 0.0))
      throw std::invalid_argument(std::string(who) + ": the base's sides must be positive");
    const double shorter = std::min(side_x, side_y);
    if (!(reach > 0.0) || reach > 0.5 * shorter)
      throw std::invalid_argument(std::string(who) +
                                  ": the distance must be in (0, half the base's shorter side]");
    // Never more than ~32 x 32 cells across the base (cells of sqrt(side_x side_y) / 32: side/32
    // on a square one): a short reach, or a long thin base, must not make a huge grid.
    grid_.build(pos, side_x, side_y,
                std::max(reach / cells_per_reach, std::sqrt(side_x * side_y) / 32.0));
  }

  template <class F>
  void within(const engine::Vec3& p, F&& f) const {
    const double reach2 = reach_ * reach_;
    grid_.for_each_near(p, reach_, [&](int j, int kx, int ky) {
      const engine::Vec3 dr{pos_[j].x + kx * side_x_ - p.x, pos_[j].y + ky * side_y_ - p.y,
                            pos_[j].z - p.z};
      const double r2 = engine::norm2(dr);
      if (r2 < reach2) f(j, dr, r2);
    });
  }

 private:
  std::span<const engine::Vec3> pos_;
  double side_x_, side_y_, reach_;
  engine::CellGrid grid_;
};

}  // namespace taplab::observables::detail
