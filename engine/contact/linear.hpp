// The linear spring-dashpot with shear history (PHYSICS.md §2; Silbert et al. 2001, model L; the
// convention of LAMMPS's gran/hooke/history): constant k_n, k_t and dashpots.
#pragma once

#include <cassert>
#include <cmath>
#include <limits>
#include <numbers>

#include "engine/contact/law.hpp"

namespace taplab::engine {

// e in (0, 1], kn [dyn/cm], m_eff [g]  ->  gamma_n [1/s], the damping per unit mass that gives a
// linear spring-dashpot restitution e: omega_0 = sqrt(k_n/m_eff),
// gamma_n = 2 omega_0 (-ln e)/sqrt(pi^2 + ln^2 e).
inline double damping_for_restitution(double e, double kn, double m_eff) {
  assert(e > 0 && e <= 1 && kn > 0 && m_eff > 0);
  const double omega0 = std::sqrt(kn / m_eff);
  const double log_e = std::log(e);
  return 2.0 * omega0 * (-log_e) / std::sqrt(std::numbers::pi * std::numbers::pi + log_e * log_e);
}

// Collision time of the linear spring-dashpot [s]: pi / sqrt(omega_0^2 - gamma_n^2/4).
inline double collision_time(double kn, double gamma_n, double m_eff) {
  const double omega2 = kn / m_eff - 0.25 * gamma_n * gamma_n;
  return omega2 > 0 ? std::numbers::pi / std::sqrt(omega2) : std::numeric_limits<double>::infinity();
}

// The restitution that gamma_n gives for another m_eff (e.g. against a frozen grain).
inline double restitution_for(double gamma_n, double kn, double m_eff) {
  const double omega2 = kn / m_eff - 0.25 * gamma_n * gamma_n;
  if (omega2 <= 0) return 0.0;  // overdamped: the grains stop together
  return std::exp(-0.5 * gamma_n * std::numbers::pi / std::sqrt(omega2));
}

struct Linear {
  static constexpr const char* kName = "linear";

  // The constants of the pair list, whatever the overlap.
  [[gnu::always_inline]] static LocalStiffness local(const LawConstants& c, double /*overlap*/) {
    return {c.kn, c.damp_n, c.kt, c.damp_t, c.neg_inv_kt};
  }
  // The elastic normal force k_n overlap [dyn] and the elastic energies [erg] of a contact.
  static double normal_force(double kn, double /*diameter*/, double overlap) { return kn * overlap; }
  static double normal_energy(double kn, double /*diameter*/, double overlap) {
    return 0.5 * kn * overlap * overlap;
  }
  static double tangential_energy(double kt, double /*diameter*/, double /*overlap*/, double shear2) {
    return 0.5 * kt * shear2;
  }
  // gamma_n from e for two mobile grains, their t_c, and e against a frozen grain. Neither
  // depends on the impact speed; the speed given is the one whose largest overlap is 1e-3 d
  // (what the service's integrated-restitution check collides at).
  static LawModel derive(const LawInputs& in) {
    const double m_pair = 0.5 * in.mass;
    LawModel m;
    m.gamma_n = damping_for_restitution(in.restitution, in.kn, m_pair);
    m.collision_time = engine::collision_time(in.kn, m.gamma_n, m_pair);
    m.restitution_frozen = restitution_for(m.gamma_n, in.kn, in.mass);
    m.impact_speed = 1e-3 * in.diameter * std::sqrt(in.kn / m_pair);
    return m;
  }
};

}  // namespace taplab::engine
