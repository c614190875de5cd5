// Two-body contacts against the analytic linear spring-dashpot (PHYSICS.md §2, §6).
#include <gtest/gtest.h>

#include <cmath>

#include "engine/simulation.hpp"
#include "tests/engine/helpers.hpp"

using namespace taplab;
using engine::Vec3;

namespace {

using test::Collision;

// Two mobile grains touching at t = 0, approaching head-on at `speed` (relative), under the
// linear law with restitution e.
Collision collide_pair(double speed, double e, double dt_fraction = 0.02) {
  engine::Scene sc = test::bare_scene({"contact"});
  sc.contact.restitution = e;
  sc.integrator.dt_fraction = dt_fraction;
  sc.grains.count = 2;
  return test::collide_pair(sc, speed, 100000);
}

// A mobile grain falling onto a frozen grain (no gravity), touching at t = 0.
double collide_frozen(double speed, double e, double dt_fraction = 0.02) {
  engine::Scene sc = test::bare_scene({"contact"});
  sc.contact.restitution = e;
  sc.integrator.dt_fraction = dt_fraction;
  sc.floor.type = engine::FloorType::rough;
  sc.grains.count = 1;
  const double d = sc.grains.diameter;
  engine::Simulation sim(sc, {{10, 10, 10}}, {{10, 10, 10 + d}}, {{0, 0, -speed}});
  for (int k = 0; k < 100000; ++k) {
    sim.step();
    if (sim.state().x[0].z - 10 >= d) return sim.state().v[0].z / speed;
  }
  ADD_FAILURE() << "grain never left the frozen grain";
  return 0;
}

}  // namespace

TEST(Collision, DampingReproducesRestitutionAnalytically) {
  const double kn = 1.962e8, m_eff = 0.5;
  for (double e : {0.1, 0.5, 0.8, 0.99}) {
    const double g = engine::damping_for_restitution(e, kn, m_eff);
    EXPECT_NEAR(engine::restitution_for(g, kn, m_eff), e, 1e-14);
  }
  // PHYSICS.md §2 numbers for the paper's scene.
  const double g = engine::damping_for_restitution(0.8, kn, m_eff);
  EXPECT_NEAR(g, 2807, 1);
  EXPECT_NEAR(engine::collision_time(kn, g, m_eff), 1.59e-4, 0.01e-4);
  EXPECT_NEAR(engine::restitution_for(g, kn, 1.0), 0.73, 0.01);
}

// The dashpot force -m_eff gamma_n v_n jumps to zero when the grains separate; a step that
// straddles the separation misses part of that impulse, so the discrete restitution exceeds the
// analytic one by at most gamma_n dt (first order in dt). It is the same at every impact speed,
// since the linear model has no velocity scale.
TEST(Collision, PairRestitutionAndDurationAtAnySpeed) {
  const engine::Model md = engine::derive_model(test::bare_scene({"contact"}));
  const double bound = md.gamma_n * md.dt;
  const double e_ref = collide_pair(10.0, 0.8).restitution;
  for (double speed : {1.0, 10.0, 100.0}) {
    const Collision c = collide_pair(speed, 0.8);
    EXPECT_GE(c.restitution, 0.8) << "speed " << speed;
    EXPECT_LE(c.restitution - 0.8, bound) << "speed " << speed;
    EXPECT_NEAR(c.restitution, e_ref, 1e-9) << "speed " << speed;
    EXPECT_NEAR(c.duration, md.collision_time, 0.5 * md.dt) << "speed " << speed;
    // At dt = t_c / 400 the measured e equals the analytic e to 1e-3 (PHYSICS.md §6).
    EXPECT_NEAR(collide_pair(speed, 0.8, 0.0025).restitution, 0.8, 1e-3) << "speed " << speed;
  }
  // First order: halving dt halves the deviation.
  const double e1 = collide_pair(10.0, 0.8, 0.01).restitution - 0.8;
  const double e2 = collide_pair(10.0, 0.8, 0.005).restitution - 0.8;
  EXPECT_NEAR(e1 / e2, 2.0, 0.1);
}

TEST(Collision, RestitutionAgainstFrozenGrainUsesMobileMass) {
  engine::Scene sc = test::bare_scene({"contact"});
  const engine::Model md = engine::derive_model(sc);
  const double expected = engine::restitution_for(md.gamma_n, md.kn, md.mass);
  EXPECT_NEAR(md.restitution_frozen, expected, 1e-15);
  for (double speed : {1.0, 10.0, 100.0}) {
    const double e = collide_frozen(speed, 0.8, 0.0025);
    EXPECT_NEAR(e, expected, 1e-3) << "speed " << speed;
    EXPECT_LE(collide_frozen(speed, 0.8) - expected, md.gamma_n * md.dt) << "speed " << speed;
  }
}

TEST(Collision, ElasticLimitConvergesWithTimestep) {
  // e = 1: the discrete restitution approaches 1 as dt^2 (velocity Verlet is second order).
  const double err_coarse = std::abs(collide_pair(10.0, 1.0, 0.04).restitution - 1.0);
  const double err_fine = std::abs(collide_pair(10.0, 1.0, 0.02).restitution - 1.0);
  EXPECT_LT(err_coarse, 2e-3);
  EXPECT_LT(err_fine, err_coarse / 3.0 + 1e-12);
}

