// Mean square displacement over taps in the stationary state and the diffusion coefficient
// (paper Eq. 3, Figs. 3-4; PHYSICS.md §5: <r^2(t)> from unwrapped positions after a waiting time
// t_w ~ 3 tau, <r^2> = 6 D t, D ~ V^beta).
#pragma once

#include <cstddef>
#include <span>
#include <vector>

#include "engine/vec3.hpp"

namespace taplab::observables {

struct Msd {
  int t_w = 0;                      // waiting time: the time origin [taps]
  std::vector<int> t;               // lags 1 .. T - t_w [taps]
  std::vector<double> r2;           // <r^2(t)> = (1/N) sum_i |r_i(t_w + t) - r_i(t_w)|^2
  std::vector<double> standard_error;  // of r2 over grains, s / sqrt(N) at each lag
  std::size_t grains = 0;
  // |r_i(t_w + t) - r_i(t_w)|^2 per lag and grain, lag-major (t = 1 first): fit_diffusion()
  // estimates its uncertainty from the scatter between grains.
  std::vector<double> per_grain;
};

// unwrapped_by_tap[n] = unwrapped positions of all grains after tap n, n = 0 .. T. A single time
// origin t_w, as the paper's Eq. 3. Throws std::invalid_argument unless 0 <= t_w < T, the taps have
// equal sizes and the grain indices are in range and not empty.
Msd msd(const std::vector<std::vector<engine::Vec3>>& unwrapped_by_tap, int t_w,
        std::span<const int> grains);

struct DiffusionFit {
  double D = 0;                // [length^2 / tap]
  double standard_error = 0;   // of D
  int t_from = 0, t_to = 0;    // the lags fitted (inclusive)
  std::size_t points = 0;
  double residual_rms = 0;     // rms of <r^2> - 6 D t over the range
};

// D from <r^2(t)> = 6 D t by least squares through the origin over the lags t_from..t_to:
// D = sum t <r^2(t)> / (6 sum t^2). The lags of one trajectory are strongly correlated, so the
// scatter of the residuals would understate the error; instead, since D is linear in the
// per-grain squared displacements, D = (1/N) sum_i D_i with D_i the same fit on grain i alone,
// and the standard error is the standard deviation of the D_i over sqrt(N) (exact for
// independent grains; grains that move together in a pack make it a lower bound).
// Throws std::invalid_argument unless 1 <= t_from <= t_to <= the largest lag.
DiffusionFit fit_diffusion(const Msd& m, int t_from, int t_to);

}  // namespace taplab::observables
