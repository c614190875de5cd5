// Point sets with known answers for the observables' tests: lattices and uniform random points.
#pragma once

#include <cmath>
#include <numbers>
#include <vector>

#include "engine/random.hpp"
#include "engine/vec3.hpp"

namespace taplab::test {

using engine::Vec3;

// Simple cubic, spacing a, n x n x layers sites at ((i + 1/2) a, (j + 1/2) a, (k + 1/2) a).
inline std::vector<Vec3> simple_cubic(int n, int layers, double a) {
  std::vector<Vec3> x;
  for (int k = 0; k < layers; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) x.push_back({(i + 0.5) * a, (j + 0.5) * a, (k + 0.5) * a});
  return x;
}

// Face-centred cubic of touching spheres of diameter d (cubic cell a = sqrt(2) d), nx x ny cells
// in x and y and `cells_z` cells in z, origin shifted by `offset` (in units of a) so that no site
// lies on a face of the box [0, nx a) x [0, ny a) x [0, cells_z a).
inline std::vector<Vec3> fcc(int nx, int ny, int cells_z, double d, double offset = 0.25) {
  const double a = std::sqrt(2.0) * d;
  const Vec3 basis[4] = {{0, 0, 0}, {0.5, 0.5, 0}, {0.5, 0, 0.5}, {0, 0.5, 0.5}};
  std::vector<Vec3> x;
  for (int k = 0; k < cells_z; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i)
        for (const auto& b : basis)
          x.push_back({(i + b.x + offset) * a, (j + b.y + offset) * a, (k + b.z + offset) * a});
  return x;
}

// n x n cells in x and y.
inline std::vector<Vec3> fcc(int n, int cells_z, double d, double offset = 0.25) {
  return fcc(n, n, cells_z, d, offset);
}

// Uniform in [0, lx) x [0, ly) x [z_lo, z_hi).
inline std::vector<Vec3> uniform_points(int count, double lx, double ly, double z_lo, double z_hi,
                                        engine::Random& rng) {
  std::vector<Vec3> x(count);
  for (auto& p : x) p = {rng.uniform(0, lx), rng.uniform(0, ly), rng.uniform(z_lo, z_hi)};
  return x;
}

inline std::vector<Vec3> uniform_points(int count, double side, double z_lo, double z_hi,
                                        engine::Random& rng) {
  return uniform_points(count, side, side, z_lo, z_hi, rng);
}

// Standard normal by Box-Muller.
inline double gaussian(engine::Random& rng) {
  const double u1 = 1.0 - rng.uniform();  // (0, 1]
  const double u2 = rng.uniform();
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * std::numbers::pi * u2);
}

}  // namespace taplab::test
