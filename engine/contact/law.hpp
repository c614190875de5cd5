// What every contact law shares (PHYSICS.md §2): the constants of a pair list, what an evaluation
// does with the tangential springs, and the one evaluation of a contact, from its overlap, normal
// and velocities to its force, torque and spring. The vector kernel (contact_kernel.cpp) runs it
// lane by lane and the flat floor once per touching grain. A law (linear.hpp, hertz.hpp; the
// registry in laws.hpp) gives only the springs and dashpots at an overlap, its elastic force and
// energy, and how its damping and collision time follow from the scene.
//
// The evaluation is branch-free: every value is computed and the cases are selects, so that the
// compiler evaluates it in vector registers, and each contact is the same IEEE operations in the
// same order on every instruction set (no FMA contraction: -ffp-contract=off). Divisions and
// square roots whose result a contact does not use get a harmless operand (1) instead of 0.
#pragma once

#include <cmath>

namespace taplab::engine {

// What an evaluation does with the tangential springs.
enum class Springs {
  none,     // frictionless: normal force only; w, s and t are neither read nor written
  advance,  // friction, the springs advanced by one step (the integrator's evaluation)
  fixed,    // friction, the springs read but not advanced (re-evaluating a given state)
};

// Constants of one pair list (m_eff differs between mobile-mobile and mobile-frozen pairs).
struct ContactParams {
  double diameter = 0;  // d [cm]: the grains touch when |dx| < d
  double radius = 0;    // R = d/2 [cm]: lever arm of both grains
  double kn = 0, kt = 0;            // [dyn/cm]
  double damp_n = 0, damp_t = 0;    // m_eff gamma_n, m_eff gamma_t [g/s]
  double mu = 0;                    // Coulomb friction coefficient
  double dt = 0;                    // [s]
};

// What a law derives once from the scene's contact parameters.
struct LawInputs {
  double kn = 0;           // k_n [dyn/cm]
  double restitution = 0;  // e in (0, 1] (contact.restitution)
  double mass = 0;         // m [g] of a grain; two mobile grains have m_eff = m/2
  double diameter = 0;     // d [cm]
  double g = 0;            // g [cm/s^2] from the scene, even without the gravity effect
};
struct LawModel {
  double gamma_n = 0;             // [1/s] damping per unit m_eff
  double collision_time = 0;      // t_c between two mobile grains at impact_speed [s]; dt derives from it
  double restitution_frozen = 0;  // e against a frozen grain or the flat floor at impact_speed
  double impact_speed = 0;        // [cm/s] the impact speed that e and t_c are stated at
};

// The constants of a pair list as the evaluation reads them, formed once per list.
struct LawConstants {
  double kn, kt, damp_n, damp_t;  // [dyn/cm], [g/s]
  double neg_inv_kt;              // -1/k_t, 0 when k_t is 0 [cm/dyn]
  double inv_diameter;            // 1/d [1/cm]
  double radius, mu2, dt;         // R [cm], mu^2, [s]
  explicit LawConstants(const ContactParams& p)
      : kn(p.kn), kt(p.kt), damp_n(p.damp_n), damp_t(p.damp_t),
        neg_inv_kt(p.kt > 0 ? -1.0 / p.kt : 0.0), inv_diameter(1.0 / p.diameter),
        radius(p.radius), mu2(p.mu * p.mu), dt(p.dt) {}
};

// The springs and dashpots of one contact as its law sets them at its overlap (Law::local).
struct LocalStiffness {
  double kn, damp_n;   // normal spring [dyn/cm] and dashpot m_eff gamma_n [g/s]
  double kt, damp_t;   // tangential spring [dyn/cm] and dashpot m_eff gamma_t [g/s]
  double neg_inv_kt;   // -1/kt, 0 when kt is 0
};

// A contact's results: force and torque on i (on j: -f and the same t), and its spring.
struct ContactResult {
  double fx, fy, fz;
  double tx, ty, tz;  // Springs::none: not set
  double sx, sy, sz;  // Springs::advance: the spring after the step
};

// One contact between grain i and a partner j (another grain, a frozen grain or the flat floor),
// for `touch` (all results +0.0 when false). n = (nx, ny, nz) points from j to i, `overlap` is
// d - r, v = v_i - v_j, w = w_i + w_j, s the spring before the step (read unless Springs::none).
//   v_c = v - R w x n, v_n = v_c . n, v_t = v_c - v_n n;
//   F_n = (k_n overlap - m_eff gamma_n v_n) n;
//   advance: s <- s + v_t dt, turned back into the tangent plane with its length kept;
//   F_t = -k_t s - m_eff gamma_t v_t, capped at mu |F_n| (a sliding spring reset to the capped
//   force); torque on i -R n x F_t.
// k_n, gamma_n, k_t, gamma_t are the law's at this overlap (Law::local); kDampT: gamma_t != 0.
template <class Law, Springs kSprings, bool kDampT>
[[gnu::always_inline]] inline ContactResult evaluate_contact(
    const LawConstants& c, bool touch, double overlap, double nx, double ny, double nz,
    double vcx, double vcy, double vcz, double wx, double wy, double wz, double sx, double sy,
    double sz) {
  constexpr bool kFriction = kSprings != Springs::none;
  constexpr bool kAdvance = kSprings == Springs::advance;
  const double R = c.radius;
  const LocalStiffness l = Law::local(c, touch ? overlap : 0.0);
  ContactResult out;
  // Relative velocity of the contact point: v_i - v_j - R (w_i + w_j) x n.
  if constexpr (kFriction) {
    vcx -= R * (wy * nz - wz * ny);
    vcy -= R * (wz * nx - wx * nz);
    vcz -= R * (wx * ny - wy * nx);
  }
  const double vn = vcx * nx + vcy * ny + vcz * nz;
  const double fn = l.kn * overlap - l.damp_n * vn;  // along n
  if constexpr (!kFriction) {
    out.fx = touch ? fn * nx : 0.0;
    out.fy = touch ? fn * ny : 0.0;
    out.fz = touch ? fn * nz : 0.0;
  } else {
    const double vtx = vcx - vn * nx, vty = vcy - vn * ny, vtz = vcz - vn * nz;
    if constexpr (kAdvance) {
      sx += vtx * c.dt;
      sy += vty * c.dt;
      sz += vtz * c.dt;
      // Keep the spring in the tangent plane with its length (the contact frame rotates):
      // remove the normal part sn, then stretch by sqrt(1 + q), q = sn^2 / |s_t|^2. The frame
      // turns ~1e-5 rad a step, so q is tiny and 1 + q/2 is sqrt(1 + q) to double precision
      // (the next term, q^2/8, is below 2e-17 for q < 1e-8).
      const double sn = sx * nx + sy * ny + sz * nz;
      sx -= sn * nx;
      sy -= sn * ny;
      sz -= sn * nz;
      const double proj2 = sx * sx + sy * sy + sz * sz;
      const double q_any = sn * sn / (proj2 > 0 ? proj2 : 1.0);
      const double q = proj2 > 0 ? q_any : 0.0;
      const double root = std::sqrt(1.0 + q);
      const double stretch = q < 1e-8 ? 1.0 + 0.5 * q : root;
      sx *= stretch;
      sy *= stretch;
      sz *= stretch;
    }
    double ftx = -l.kt * sx, fty = -l.kt * sy, ftz = -l.kt * sz;
    if constexpr (kDampT) {  // Silbert's model has gamma_t = 0
      ftx -= l.damp_t * vtx;
      fty -= l.damp_t * vty;
      ftz -= l.damp_t * vtz;
    }
    // Coulomb cap |F_t| <= mu |F_n|, compared squared.
    const double ft2 = ftx * ftx + fty * fty + ftz * ftz;
    const double cap2 = c.mu2 * (fn * fn);
    const bool slide = ft2 > cap2;
    const double cap_scale = std::sqrt(cap2 / (slide ? ft2 : 1.0));
    const double scale = slide ? cap_scale : 1.0;
    ftx *= scale;
    fty *= scale;
    ftz *= scale;
    if constexpr (kAdvance) {
      // A sliding contact's spring is reset to the length consistent with the capped force.
      double rx = ftx, ry = fty, rz = ftz;
      if constexpr (kDampT) {
        rx += l.damp_t * vtx;
        ry += l.damp_t * vty;
        rz += l.damp_t * vtz;
      }
      rx *= l.neg_inv_kt;
      ry *= l.neg_inv_kt;
      rz *= l.neg_inv_kt;
      out.sx = touch ? (slide ? rx : sx) : 0.0;
      out.sy = touch ? (slide ? ry : sy) : 0.0;
      out.sz = touch ? (slide ? rz : sz) : 0.0;
    }
    out.fx = touch ? fn * nx + ftx : 0.0;
    out.fy = touch ? fn * ny + fty : 0.0;
    out.fz = touch ? fn * nz + ftz : 0.0;
    // Torque on i: -R n x F_t (the same vector on j: both lever arms point inward).
    out.tx = touch ? -R * (ny * ftz - nz * fty) : 0.0;
    out.ty = touch ? -R * (nz * ftx - nx * ftz) : 0.0;
    out.tz = touch ? -R * (nx * fty - ny * ftx) : 0.0;
  }
  return out;
}

}  // namespace taplab::engine
