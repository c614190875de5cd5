// Invariants: energy for e = 1 without friction, momentum for any pair law (PHYSICS.md §6).
#include <gtest/gtest.h>

#include <cmath>

#include "engine/random.hpp"
#include "engine/simulation.hpp"
#include "tests/engine/helpers.hpp"

using namespace taplab;
using engine::Vec3;

namespace {

// A small elastic cluster bouncing on the flat floor under gravity; largest |E - E0| / E0.
double energy_error(double dt_fraction, double duration) {
  engine::Scene sc = test::bare_scene({"gravity", "contact"});
  sc.floor.type = engine::FloorType::flat;
  sc.contact.restitution = 1.0;
  sc.integrator.dt_fraction = dt_fraction;
  sc.box.side = 4.0;
  std::vector<Vec3> x, v;
  engine::Random rng(7);
  for (int k = 0; k < 27; ++k) {
    x.push_back({0.7 + 1.2 * (k % 3), 0.7 + 1.2 * ((k / 3) % 3), 1.0 + 1.2 * (k / 9)});
    v.push_back({rng.uniform(-20, 20), rng.uniform(-20, 20), rng.uniform(-20, 20)});
  }
  sc.grains.count = static_cast<int>(x.size());
  engine::Simulation sim(sc, {}, x, v);
  const double e0 = sim.total_energy();
  double worst = 0;
  while (sim.state().time < duration) {
    sim.step();
    worst = std::max(worst, std::abs(sim.total_energy() - e0) / e0);
  }
  return worst;
}

}  // namespace

TEST(Conservation, ElasticEnergyErrorIsBoundedAndScalesAsDtSquared) {
  const double coarse = energy_error(0.02, 0.05);
  const double fine = energy_error(0.01, 0.05);
  EXPECT_LT(coarse, 1e-2);
  // Velocity Verlet: the energy error of a contact is O(dt^2); the ratio for dt/2 is ~4
  // (collision sequences differ slightly between the two runs, hence the band).
  EXPECT_GT(coarse / fine, 2.5);
  EXPECT_LT(coarse / fine, 6.0);
}

TEST(Conservation, MomentumOfAFreeFrictionalClusterIsConserved) {
  engine::Scene sc = test::bare_scene({"contact", "friction"});
  sc.box.side = 5.0;
  engine::Random rng(11);
  std::vector<Vec3> x, v, w;
  for (int k = 0; k < 64; ++k) {
    x.push_back({0.6 * (k % 4) + 1.0, 0.6 * ((k / 4) % 4) + 1.0, 0.6 * (k / 16) + 1.0});
    v.push_back({rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-50, 50)});
    w.push_back({rng.uniform(-100, 100), rng.uniform(-100, 100), rng.uniform(-100, 100)});
  }
  // Spread them so they start almost without overlaps.
  for (auto& p : x) p = p * 1.7;
  sc.grains.count = static_cast<int>(x.size());
  engine::Simulation sim(sc, {}, x, v, w);
  const Vec3 p0 = sim.total_momentum();
  double scale = 0;
  for (const auto& vi : v) scale += norm(vi) * sim.model().mass;
  sim.run(20000);
  EXPECT_GT(sim.neighbor_builds(), 1);
  const Vec3 p1 = sim.total_momentum();
  EXPECT_NEAR(p1.x, p0.x, 1e-12 * scale);
  EXPECT_NEAR(p1.y, p0.y, 1e-12 * scale);
  EXPECT_NEAR(p1.z, p0.z, 1e-12 * scale);
}

TEST(Friction, SlidingGrainDeceleratesAtMuGThenRolls) {
  engine::Scene sc = test::bare_scene({"gravity", "contact", "friction"});
  sc.floor.type = engine::FloorType::flat;
  sc.grains.count = 1;
  const engine::Model md = engine::derive_model(sc);
  const double v0 = 10.0;
  // Start at the equilibrium overlap m g / k_n so the normal force is m g from the first step.
  engine::Simulation sim(sc, {}, {{1, 1, md.radius - md.mass * md.g / md.kn}}, {{v0, 0, 0}});
  const double mu_g = md.mu * md.g;
  const double t_roll = 2 * v0 / (7 * mu_g);  // slipping ends when v = R w
  // Fit the deceleration between 10% and 80% of the slipping phase.
  double t1 = 0.1 * t_roll, t2 = 0.8 * t_roll, v1 = 0, v2 = 0;
  while (sim.state().time < t1) sim.step();
  v1 = sim.state().v[0].x; t1 = sim.state().time;
  while (sim.state().time < t2) sim.step();
  v2 = sim.state().v[0].x; t2 = sim.state().time;
  EXPECT_NEAR((v1 - v2) / (t2 - t1), mu_g, 2e-3 * mu_g);
  // Then it rolls without slipping at 5/7 of the initial speed.
  while (sim.state().time < 2 * t_roll) sim.step();
  EXPECT_NEAR(sim.state().v[0].x, 5.0 / 7.0 * v0, 2e-3 * v0);
  EXPECT_NEAR(sim.state().w[0].y * md.radius, sim.state().v[0].x, 2e-3 * v0);
}
