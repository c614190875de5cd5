// Hertz-Mindlin with shear history (PHYSICS.md §2), the convention of LAMMPS's
// gran/hertz/history (LAMMPS manual, pair_style granular): the linear law's springs and dashpots,
// normal and tangential, scaled by h = sqrt(overlap / d). Then
//   F_n = h (k_n overlap - m_eff gamma_n v_n) = K overlap^{3/2} - ...,  K = k_n / sqrt(d),
// k_n keeps its meaning (the stiffness at overlap d), the tangential stiffness h k_t grows as
// sqrt(overlap) like Mindlin's, and the Coulomb cap is the linear law's. The dashpot scaled by h
// makes the restitution depend on the impact speed v (e = E(zeta), zeta ~ v^{1/5}; below), so the
// scene's `restitution` is stated at one impact speed, v* = sqrt(g d), and so is the collision
// time that dt derives from.
#pragma once

#include <cmath>
#include <limits>

#include "engine/contact/law.hpp"

namespace taplab::engine {

// A head-on Hertz collision with the dashpot scaled by h, in units of delta_0 and delta_0 / v:
//   x'' = -x^{3/2} - zeta sqrt(x) x',  x(0) = 0, x'(0) = 1,
// with delta_0 = (m_eff v^2 / K)^{2/5} and zeta = gamma_n delta_0^{3/2} / (v sqrt(d)) (so zeta is
// gamma_n (m_eff/K)^{3/5} v^{1/5} / sqrt(d)). Its restitution -x'(end) and duration; undamped
// (zeta = 0) the duration is 2 (5/4)^{2/5} (2/5) B(2/5, 1/2) = 3.21807 (t_c = 3.21807
// (m_eff/K)^{2/5} v^{-1/5}; Johnson, Contact Mechanics, §11.4, writes the same as 2.87 (m_eff^2 /
// (R E*^2 v))^{1/5} with K = 4/3 E* sqrt(R)). Fourth-order Runge-Kutta; the restitution to ~1e-7.
struct HertzCollision {
  double restitution = 0;  // 0: still touching after 10^6 steps (zeta far beyond e = 1e-6)
  double duration = 0;     // [delta_0 / v]
};

inline HertzCollision hertz_collision(double zeta) {
  const double h = (1.0 + zeta) / 4096.0;  // a damped collision lasts ~ zeta longer
  auto accel = [zeta](double x, double y) {
    const double root = std::sqrt(x > 0 ? x : 0.0);
    return -x * root - zeta * root * y;
  };
  double x = 0, y = 1, t = 0;
  for (int step = 0; step < 1000000; ++step) {
    const double k1x = y, k1y = accel(x, y);
    const double k2x = y + 0.5 * h * k1y, k2y = accel(x + 0.5 * h * k1x, y + 0.5 * h * k1y);
    const double k3x = y + 0.5 * h * k2y, k3y = accel(x + 0.5 * h * k2x, y + 0.5 * h * k2y);
    const double k4x = y + h * k3y, k4y = accel(x + h * k3x, y + h * k3y);
    const double x1 = x + h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x);
    const double y1 = y + h / 6 * (k1y + 2 * k2y + 2 * k3y + k4y);
    if (x1 <= 0 && step > 0) {  // separated within this step: interpolate the crossing
      const double f = x / (x - x1);
      return {-(y + f * (y1 - y)), t + f * h};
    }
    x = x1;
    y = y1;
    t += h;
  }
  return {0.0, t};
}

// The zeta whose collision has restitution e in (0, 1] (bisection: E decreases with zeta).
inline double hertz_zeta_for(double e) {
  if (!(e < 1)) return 0.0;
  double lo = 0, hi = 1;
  while (hertz_collision(hi).restitution > e && hi < 1e6) hi *= 2;
  for (int k = 0; k < 60 && hi - lo > 1e-13 * hi; ++k) {
    const double mid = 0.5 * (lo + hi);
    (hertz_collision(mid).restitution > e ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

struct Hertz {
  static constexpr const char* kName = "hertz";

  // The pair list's constants scaled by h = sqrt(overlap / d) (overlap 0 for a pair apart).
  [[gnu::always_inline]] static LocalStiffness local(const LawConstants& c, double overlap) {
    const double h = std::sqrt(overlap * c.inv_diameter);
    return {h * c.kn, h * c.damp_n, h * c.kt, h * c.damp_t, c.neg_inv_kt / (h > 0 ? h : 1.0)};
  }
  // K overlap^{3/2} [dyn], (2/5) K overlap^{5/2} [erg] and the tangential spring's h k_t |s|^2 / 2.
  static double normal_force(double kn, double diameter, double overlap) {
    return kn * overlap * std::sqrt(overlap / diameter);
  }
  static double normal_energy(double kn, double diameter, double overlap) {
    return 0.4 * kn * overlap * overlap * std::sqrt(overlap / diameter);
  }
  static double tangential_energy(double kt, double diameter, double overlap, double shear2) {
    return 0.5 * kt * std::sqrt((overlap > 0 ? overlap : 0.0) / diameter) * shear2;
  }
  // gamma_n such that two mobile grains meeting head-on at v* = sqrt(g d) rebound with e; their
  // collision time at v*; e against a frozen grain (m_eff = m) at v*. Without a positive v*
  // (g = 0) nothing is derived: the scene's check reports it.
  static LawModel derive(const LawInputs& in) {
    LawModel m;
    const double v = std::sqrt(in.g * in.diameter);
    m.impact_speed = v;
    if (!(v > 0 && std::isfinite(v))) {
      m.gamma_n = m.restitution_frozen = std::numeric_limits<double>::quiet_NaN();
      m.collision_time = std::numeric_limits<double>::infinity();
      return m;
    }
    const double K = in.kn / std::sqrt(in.diameter);
    const double root_d = std::sqrt(in.diameter);
    const double delta_pair = std::pow(0.5 * in.mass * v * v / K, 0.4);
    const double zeta = hertz_zeta_for(in.restitution);
    m.gamma_n = zeta * v * root_d / std::pow(delta_pair, 1.5);
    m.collision_time = hertz_collision(zeta).duration * delta_pair / v;
    const double delta_frozen = std::pow(in.mass * v * v / K, 0.4);
    m.restitution_frozen =
        hertz_collision(m.gamma_n * std::pow(delta_frozen, 1.5) / (v * root_d)).restitution;
    return m;
  }
};

}  // namespace taplab::engine
