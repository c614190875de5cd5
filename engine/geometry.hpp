// Exact volumes of sphere pieces, used for the bulk volume fraction (sphere-slab) and for the
// local packing fraction around a grain (sphere-cube), PHYSICS.md §3-4.
#pragma once

#include <span>

#include "engine/vec3.hpp"

namespace taplab::engine {

// Volume of the sphere of radius r centred at height zc that lies between the planes z = lo and
// z = hi (lo <= hi). Exact (spherical caps).
double sphere_slab_volume(double zc, double r, double lo, double hi);

// Volume of the sphere of radius r centred at c that lies inside the axis-aligned box
// [lo.x, hi.x] x [lo.y, hi.y] x [lo.z, hi.z]. Exact closed form (no quadrature), valid for
// any box whose sides are all at least 2 r (then at most one face per axis cuts the sphere);
// boxes with a side shorter than 2 r are still handled correctly by inclusion-exclusion.
double sphere_box_volume(const Vec3& c, double r, const Vec3& lo, const Vec3& hi);

// Many at once, for the cube [-half, half]^3: v[e] = sphere_box_volume(c[e], r, -half, half) bit
// for bit (v.size() >= c.size()). The cheap cases (inside, outside, one face cut) are formed
// without branching on the case; the rest (an edge or a corner cut) then one by one.
void sphere_cube_volumes(std::span<const Vec3> c, double r, double half, std::span<double> v);

}  // namespace taplab::engine
