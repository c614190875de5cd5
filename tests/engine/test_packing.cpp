// Bulk volume fraction of lattices, the rough floor, determinism, and a tap that really settles.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <set>
#include <stdexcept>
#include <utility>

#include "engine/protocol.hpp"
#include "engine/simulation.hpp"
#include "tests/engine/helpers.hpp"

using namespace taplab;
using engine::Vec3;

namespace {

// Phi of a lattice filling the box, measured by the engine's slab method. The slab is
// [0.5 d, top - 0.5 d]: its height is a whole number of lattice periods, and no missing layer
// beyond the lattice reaches into it, so the exact answer is the lattice's packing fraction.
double lattice_phi(const std::vector<Vec3>& x, double side) {
  engine::Scene sc = test::bare_scene({});
  sc.box.side = side;
  sc.grains.count = static_cast<int>(x.size());
  sc.measure.slab_bottom = 0.5;
  sc.measure.slab_top = 0.5;
  engine::Simulation sim(sc, {}, x);
  return sim.bulk_phi().phi;
}

}  // namespace

TEST(Phi, SimpleCubicLattice) {
  const double d = 1.0;
  std::vector<Vec3> x;
  const int n = 4, layers = 7;
  for (int k = 0; k < layers; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) x.push_back({(i + 0.5) * d, (j + 0.5) * d, (k + 0.5) * d});
  EXPECT_NEAR(lattice_phi(x, n * d), M_PI / 6, 1e-13);
}

TEST(Phi, FaceCentredCubicLattice) {
  const double a = std::sqrt(2.0);  // cubic cell of touching spheres of diameter 1
  std::vector<Vec3> x;
  const int n = 3, cells_z = 4;
  const Vec3 basis[4] = {{0, 0, 0}, {0.5, 0.5, 0}, {0.5, 0, 0.5}, {0, 0.5, 0.5}};
  for (int k = 0; k < cells_z; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i)
        for (const auto& b : basis)
          x.push_back({(i + b.x + 0.25) * a, (j + b.y + 0.25) * a, 0.5 + (k + b.z) * a});
  EXPECT_NEAR(lattice_phi(x, n * a), M_PI / (3 * std::sqrt(2.0)), 1e-13);
}

// On bases narrower than the hole search's span (5 d), a triangle of floor grains can use a
// farther periodic image of a grain; the search must see those holes too (a 3.5 cm base, seed 3,
// once let a grain through). Checked by brute force: every point of the base, every image.
TEST(Floor, NarrowPeriodicBasesHaveNoHoleEither) {
  int floors = 0;
  for (double side : {2.2, 2.5, 3.0, 3.5, 4.0, 4.5, 5.5})
    for (std::uint64_t seed = 1; seed <= 6; ++seed) {
      engine::Random rng(seed, 0);
      const auto floor = engine::make_rough_floor(side, 1.0, rng);
      double largest = 0;
      const int grid = 120;
      for (int gy = 0; gy < grid; ++gy)
        for (int gx = 0; gx < grid; ++gx) {
          const double x = (gx + 0.5) * side / grid, y = (gy + 0.5) * side / grid;
          double nearest2 = 1e300;
          for (const auto& p : floor)
            for (int sy = -1; sy <= 1; ++sy)
              for (int sx = -1; sx <= 1; ++sx) {
                const double dx = p.x + sx * side - x, dy = p.y + sy * side - y;
                nearest2 = std::min(nearest2, dx * dx + dy * dy);
              }
          largest = std::max(largest, std::sqrt(nearest2));
        }
      EXPECT_LT(largest, 1.0) << "side " << side << " seed " << seed;
      EXPECT_LT(engine::largest_floor_gap(floor, side, 1.0), 1.0) << "side " << side << " seed " << seed;
      ++floors;
    }
  EXPECT_EQ(floors, 42);
}

TEST(Floor, RoughFloorHasNoHoleAGrainFitsThrough) {
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    engine::Random rng(seed);
    const auto floor = engine::make_rough_floor(10.0, 1.0, rng);
    EXPECT_GT(floor.size(), 60u);
    // Every point of the plane z = d/2 is closer than d to some floor centre.
    EXPECT_LT(engine::largest_floor_gap(floor, 10.0, 1.0), 1.0) << "seed " << seed;
    // And the floor grains do not overlap (to the documented 1e-3 d).
    for (std::size_t i = 0; i < floor.size(); ++i)
      for (std::size_t j = i + 1; j < floor.size(); ++j) {
        double dx = floor[i].x - floor[j].x, dy = floor[i].y - floor[j].y;
        dx -= 10.0 * std::round(dx / 10.0);
        dy -= 10.0 * std::round(dy / 10.0);
        ASSERT_GE(std::hypot(dx, dy), 1.0 - 1e-3);
      }
  }
}

// The dense random pack: every pair (and every grain against the floor) checked by brute force
// over the periodic images, at the density asked for, and the same bits from the same stream.
TEST(DensePack, NoOverlapAboveToleranceAndDense) {
  const double d = 1.0, side = 6.0;
  const int count = 300;
  engine::Random rng(5, 1);
  const std::vector<engine::Vec3> floor = engine::make_rough_floor(side, d, rng);
  engine::Random a(5, 2), b(5, 2);
  const std::vector<engine::Vec3> x = engine::make_dense_pack(count, side, d, floor, a);
  ASSERT_EQ(x.size(), static_cast<std::size_t>(count));
  double worst = 0, top = 0;
  auto overlap = [&](const engine::Vec3& p, const engine::Vec3& q) {
    double best = 0;
    for (int kx = -1; kx <= 1; ++kx)
      for (int ky = -1; ky <= 1; ++ky) {
        const engine::Vec3 e{q.x + kx * side - p.x, q.y + ky * side - p.y, q.z - p.z};
        best = std::max(best, d - std::sqrt(engine::norm2(e)));
      }
    return best;
  };
  for (int i = 0; i < count; ++i) {
    EXPECT_GE(x[i].z, d);
    EXPECT_GE(x[i].x, 0.0);
    EXPECT_LE(x[i].x, side);
    EXPECT_GE(x[i].y, 0.0);
    EXPECT_LE(x[i].y, side);
    top = std::max(top, x[i].z);
    for (int j = i + 1; j < count; ++j) worst = std::max(worst, overlap(x[i], x[j]));
    for (const auto& f : floor) worst = std::max(worst, overlap(x[i], f));
  }
  EXPECT_LE(worst, 1e-3 * d);
  // Dense: the grains' volume over the box they fill (from their lowest bottom, z = d/2, to the
  // highest top, top + d/2) is well above a loose pour's.
  const double fraction = count * (std::numbers::pi / 6) / (side * side * top);
  EXPECT_GT(fraction, 0.5) << "top " << top;
  const std::vector<engine::Vec3> y = engine::make_dense_pack(count, side, d, floor, b);
  for (int i = 0; i < count; ++i) EXPECT_EQ(x[i], y[i]) << i;
  EXPECT_THROW(engine::make_dense_pack(0, side, d, floor, b), std::invalid_argument);
  EXPECT_THROW(engine::make_dense_pack(10, side, d, floor, b, 0.8), std::invalid_argument);
}

TEST(Floor, NothingFallsThroughWhenPoured) {
  engine::Scene sc;
  sc.grains.count = 150;
  sc.box.side = 5.0;
  sc.effects = {"gravity", "contact", "friction"};
  engine::Realization r(sc, 0);
  const auto rec = r.prepare();  // throws if a grain passes below the floor centres
  const double floor_top = r.simulation().floor_top();
  for (const auto& p : r.mobile_positions()) EXPECT_GT(p.z, floor_top - 0.5);
  EXPECT_GT(rec.phi, 0.5);
  EXPECT_LT(rec.phi, 0.66);
}

// A sediment falls through the fluid at rest: after a second the same column that a dry pour
// has brought to rest is still sinking, slower than one grain alone settles (m g / gamma, the
// drag of a grain with no neighbours), however dense the column around it.
TEST(Preparation, ASedimentSinksAtMostAtTheSettlingSpeedWhereADryPourHasLanded) {
  engine::Scene sc;
  sc.grains.count = 50;
  sc.box.side = 2.5;
  sc.protocol.prepare_fraction = 0.4;
  sc.protocol.prepare_max_time = 1.0;
  engine::Realization dry(sc, 0);
  const engine::TapRecord poured = dry.prepare();
  EXPECT_LT(poured.settle_time, 1.0);
  EXPECT_GT(poured.phi, 0.55);

  sc.protocol.preparation = engine::Preparation::sediment;
  engine::Realization wet(sc, 0);
  try {
    wet.prepare();
    ADD_FAILURE() << "a sediment came to rest within 1 s";
  } catch (const engine::SimulationError& e) {
    EXPECT_NE(std::string(e.what()).find("preparation: not at rest after 1 s"), std::string::npos)
        << e.what();
  }
  const double vz = wet.simulation().mean_vertical_velocity();
  const double settling = sc.grains.mass * sc.gravity.acceleration / sc.fluid.gamma;
  EXPECT_LT(vz, -0.01 * settling);  // still sinking
  EXPECT_GT(vz, -settling);         // but no faster than a lone grain settles

  // Without the drag a sediment is refused, not poured dry in disguise.
  sc.effects = {"gravity", "contact", "friction"};
  engine::Realization no_fluid(sc, 0);
  EXPECT_THROW(no_fluid.prepare(), engine::SimulationError);
}

TEST(Determinism, SameSceneAndSeedGiveTheSameBits) {
  engine::Scene sc = test::small_pack(80, 4.0, 0.005, 1.0);
  auto run = [&](std::uint64_t seed) {
    sc.seed = seed;
    engine::Realization r(sc, 0);
    r.prepare();
    const auto rec = r.tap(1);
    return std::pair{test::state_hash(r.simulation().state()), rec.phi};
  };
  const auto a = run(5), b = run(5), c = run(6);
  EXPECT_EQ(a.first, b.first);
  EXPECT_EQ(a.second, b.second);
  EXPECT_NE(a.first, c.first);
}

TEST(Rest, TapSettlesAfterThePackSinksNotAtTheVelocityReversal) {
  engine::Scene sc = test::small_pack(80, 4.0, 0.01, 2.0);
  sc.protocol.rest_criterion = engine::RestCriterion::strict;
  sc.fluid.gamma = 100.0;  // lifts the pack (V* ~ 0.5 cm/s) and lets it sink back quickly
  engine::Realization r(sc, 0);
  r.prepare();
  const double top_before = r.simulation().pack_top();
  const auto rec = r.tap(1);
  const auto& sim = r.simulation();
  const engine::Model& md = sim.model();
  // At rest by every strict measure...
  EXPECT_LT(rec.kinetic_energy, sc.protocol.rest_energy);
  EXPECT_LT(sim.max_speed(), sc.protocol.rest_speed * std::sqrt(md.g_unit * md.diameter));
  EXPECT_LT(sim.max_unbalanced_force(), sc.protocol.rest_force * md.mass * md.g_unit);
  // ...after sinking back: the pack rose by up to V tau0 during the pulse and came down again.
  EXPECT_GT(rec.settle_time, 0.5 * sc.protocol.fluid_velocity * sc.protocol.pulse_duration /
                                 (md.mass * md.g_unit / sim.mean_drag_coefficient()));
  EXPECT_NEAR(sim.pack_top(), top_before, 0.05 * md.diameter);
}

// A tap that cannot meet the strict criterion within max_settle_time fails loudly, and says which
// grains hold it (here the lifted pack has no time to come down).
TEST(Rest, TapNotAtRestByTheCapFailsAndNamesTheGrainsThatHoldIt) {
  engine::Scene sc = test::small_pack(80, 4.0, 0.01, 2.0);
  sc.protocol.rest_criterion = engine::RestCriterion::strict;
  sc.protocol.max_settle_time = 0.02;
  sc.fluid.gamma = 100.0;
  engine::Realization r(sc, 0);
  try {
    r.prepare();
    r.tap(1);
    FAIL() << "the tap came to rest";
  } catch (const engine::SimulationError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("not at rest after 0.02 s"), std::string::npos) << what;
    EXPECT_EQ(what.rfind("tap 1: not at rest after 0.02 s", 0), 0u) << what;
    EXPECT_NE(what.find("grain(s) above the strict force bound (0.1 m g): grain "), std::string::npos) << what;
    EXPECT_NE(what.find("mean vertical velocity"), std::string::npos) << what;
  }
}

// The jammed criterion must not take a floating pack for rest: a settled pack lifted 0.02 d as a
// whole, at rest in still fluid, has no contacts at all and sinks at its terminal speed. The
// energy bound alone is met at once (the trap of PHYSICS.md section 4, shown here so that the test
// discriminates); jammed waits until the pack has landed, as strict does.
TEST(Rest, JammedDoesNotTakeAFloatingPackForRest) {
  engine::Scene sc = test::small_pack(60, 4.0, 0.0, 0.0);
  sc.protocol.rest_criterion = engine::RestCriterion::strict;
  engine::Realization poured(sc, 0);
  poured.prepare();
  const double d = sc.grains.diameter, lift = 0.02 * d;
  engine::Scene lifted = sc;
  lifted.floor.positions = poured.floor();
  lifted.initial.emplace();
  auto mean_z = [](const std::vector<engine::Vec3>& x) {
    double z = 0;
    for (const auto& p : x) z += p.z;
    return z / static_cast<double>(x.size());
  };
  const double z_rest = mean_z(poured.mobile_positions());
  for (engine::Vec3 p : poured.mobile_positions()) {
    p.z += lift;
    lifted.initial->positions.push_back(p);
  }
  auto settled_mean_z = [&](engine::RestCriterion c, engine::TapRecord& rec) {
    engine::Scene s = lifted;
    s.protocol.rest_criterion = c;
    engine::Realization r(s, 0);
    r.prepare();
    rec = r.tap(1);
    return mean_z(r.mobile_positions());
  };
  engine::TapRecord energy_rec, jammed_rec, strict_rec;
  const double z_energy = settled_mean_z(engine::RestCriterion::energy, energy_rec);
  const double z_jammed = settled_mean_z(engine::RestCriterion::jammed, jammed_rec);
  const double z_strict = settled_mean_z(engine::RestCriterion::strict, strict_rec);
  EXPECT_GT(z_energy, z_rest + 0.9 * lift) << "the energy bound was expected to stop at once";
  EXPECT_LT(z_jammed, z_rest + 0.1 * lift) << "jammed declared rest before the pack landed";
  EXPECT_NEAR(z_jammed, z_strict, 0.1 * lift);
  EXPECT_LE(jammed_rec.settle_steps, strict_rec.settle_steps);
  EXPECT_LE(jammed_rec.rattlers, static_cast<int>(sc.protocol.rest_max_rattlers * sc.grains.count));
}

// 150 grains poured and settled under strict rest (2 % of them may be rattlers), and the
// checkpoint of that bed, which the rest criteria below each tap from.
static std::pair<engine::Scene, engine::Checkpoint> strict_bed() {
  engine::Scene sc = test::small_pack(150, 4.0, 0.03, 0.2);
  sc.protocol.rest_criterion = engine::RestCriterion::strict;
  sc.protocol.rest_max_rattlers = 0.02;
  sc.protocol.max_settle_time = 30.0;
  engine::Realization poured(sc, 0);
  poured.prepare();
  return {sc, engine::make_checkpoint(poured, 0)};
}

// Jammed: at rest every grain is slower than the speed bound and every grain above the force
// bound has fewer than rest_rattler_contacts contacts, at most rest_max_rattlers of them, and the
// record counts them; it never takes longer than strict from the same pack. The record also says
// when the bulk stopped sinking, within the settling.
TEST(Rest, JammedExcusesOnlyFewRattlersAndRecordsThem) {
  const auto [sc, bed] = strict_bed();
  engine::Scene jam = sc;
  jam.protocol.rest_criterion = engine::RestCriterion::jammed;
  engine::Realization strict(sc, bed), jammed(jam, bed);
  const engine::Model& md = jammed.simulation().model();
  const double m_g = md.mass * md.g_unit;
  for (int n = 1; n <= 3; ++n) {
    const engine::TapRecord a = strict.tap(n), b = jammed.tap(n);
    EXPECT_EQ(a.rattlers, 0);
    for (const auto* rec : {&a, &b}) {
      EXPECT_GT(rec->sink_steps, 0);
      EXPECT_LE(rec->sink_steps, rec->settle_steps);
    }
    const auto& sim = jammed.simulation();
    EXPECT_LT(sim.max_speed(), jam.protocol.rest_speed * std::sqrt(md.g_unit * md.diameter));
    const auto held = sim.unbalanced_grains(jam.protocol.rest_force * m_g);
    EXPECT_EQ(static_cast<int>(held.size()), b.rattlers);
    EXPECT_LE(b.rattlers, static_cast<int>(jam.protocol.rest_max_rattlers * jam.grains.count));
    for (const auto& u : held) EXPECT_LT(u.contacts, jam.protocol.rest_rattler_contacts) << u.grain;
    // Both rest from the same state only in the first tap; later taps start from other packs.
    if (n == 1) {
      EXPECT_LE(b.settle_steps, a.settle_steps);
    }
  }
}

// With rest_rattler_speed, a rattler may also be above the speed bound, up to that bound: at rest
// every grain is slower than it, every grain above the speed or the force bound is a rattler, the
// record counts them together, and from the same bed the first tap rests no later than plain
// jammed's.
TEST(Rest, JammedWithARattlerSpeedExcusesOnlySlowRattlers) {
  const auto [sc, bed] = strict_bed();
  engine::Scene jam = sc, loose = sc;
  jam.protocol.rest_criterion = loose.protocol.rest_criterion = engine::RestCriterion::jammed;
  loose.protocol.rest_rattler_speed = 3e-3;
  engine::Realization jammed(jam, bed), excused(loose, bed);
  const engine::Model& md = excused.simulation().model();
  const double m_g = md.mass * md.g_unit, unit = std::sqrt(md.g_unit * md.diameter);
  for (int n = 1; n <= 3; ++n) {
    const engine::TapRecord a = jammed.tap(n), b = excused.tap(n);
    const auto& sim = excused.simulation();
    EXPECT_LT(sim.max_speed(), loose.protocol.rest_rattler_speed * unit);
    std::set<int> held;
    for (const auto& u : sim.unbalanced_grains(loose.protocol.rest_force * m_g)) {
      EXPECT_LT(u.contacts, loose.protocol.rest_rattler_contacts) << u.grain;
      held.insert(u.grain);
    }
    for (const auto& u : sim.fast_grains(loose.protocol.rest_speed * unit)) {
      EXPECT_LT(u.contacts, loose.protocol.rest_rattler_contacts) << u.grain;
      held.insert(u.grain);
    }
    EXPECT_EQ(static_cast<int>(held.size()), b.rattlers);
    EXPECT_LE(b.rattlers, static_cast<int>(loose.protocol.rest_max_rattlers * loose.grains.count));
    if (n == 1) {
      EXPECT_LE(b.settle_steps, a.settle_steps);
    }
  }
}

// The grains not held: a free grain has no contact and feels its weight; two touching grains in
// mid-air one contact each; numbered as the caller numbered them.
TEST(Rest, UnbalancedGrainsCountTheirContacts) {
  engine::Scene sc = test::small_pack(3, 6.0, 0.01, 0.0);
  sc.effects = {"gravity", "contact", "friction"};
  sc.floor.type = engine::FloorType::flat;
  const double d = sc.grains.diameter;
  // Grain 0 alone high up, grains 1 and 2 overlapping by 1e-4 d (20 m g of spring), both in the air.
  engine::Simulation sim(sc, {}, {{1.0, 1.0, 8.0}, {3.0, 3.0, 5.0}, {3.0 + 0.9999 * d, 3.0, 5.0}});
  const double m_g = sc.grains.mass * sc.gravity.acceleration;
  const auto all = sim.unbalanced_grains(0.5 * m_g);
  ASSERT_EQ(all.size(), 3u);
  for (const auto& u : all) {
    EXPECT_EQ(u.contacts, u.grain == 0 ? 0 : 1) << u.grain;
    if (u.grain == 0) {
      EXPECT_NEAR(u.value, m_g, 1e-9 * m_g);
    }
  }
  EXPECT_GE(all[0].value, all[1].value);  // largest first
  EXPECT_TRUE(sim.unbalanced_grains(1e3 * m_g).empty());
  // After 1000 steps of falling (and of the pair pushing apart) every grain moves: by speed,
  // fastest first, with the contacts contact_counts() gives.
  sim.run(1000);
  const auto fast = sim.fast_grains(0.0);
  ASSERT_EQ(fast.size(), 3u);
  const std::vector<int> contacts = sim.contact_counts();
  for (const auto& u : fast) EXPECT_EQ(u.contacts, contacts[static_cast<std::size_t>(u.grain)]) << u.grain;
  EXPECT_EQ(fast[0].value, sim.max_speed());
  EXPECT_GE(fast[1].value, fast[2].value);
  EXPECT_GT(fast[2].value, 0.0);
  EXPECT_TRUE(sim.fast_grains(1.5 * sim.max_speed()).empty());
}

TEST(Determinism, RealizationsAreIndependentOfEachOtherAndOfOrder) {
  // What --threads relies on: realization k gives the same bits whether or not others ran first.
  engine::Scene sc;
  sc.grains.count = 60;
  sc.box.side = 4.0;
  sc.realizations = 3;
  auto prepared = [&](int k) {
    engine::Realization r(sc, k);
    r.prepare();
    return test::state_hash(r.simulation().state());
  };
  const auto h2_alone = prepared(2);
  const auto h0 = prepared(0);
  const auto h1 = prepared(1);
  EXPECT_EQ(prepared(2), h2_alone);
  EXPECT_NE(h0, h1);
  EXPECT_NE(h1, h2_alone);
}
