// Sleeping grains (protocol.sleep_speed, Simulation::set_sleep): grains at rest are held still
// and skipped while a pack settles; they wake when pressed, and never sleep during a pulse.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "engine/checkpoint.hpp"
#include "engine/protocol.hpp"
#include "tests/engine/helpers.hpp"

namespace taplab {
namespace {

// A poured bed of 150 grains on a 4 cm base, at rest by the strict criterion, and the same
// scene with sleeping on: sleep_speed 0.3 rest_speed (at the moment the strict bounds first
// hold, the median grain still moves at ~0.35 rest_speed) and a short sleep_time (this small
// pack comes to rest soon after its bulk stops sinking: grains must sleep within that tail).
struct Bed {
  engine::Scene plain, sleepy;
  engine::Checkpoint bed;
};

const Bed& bed() {
  static const Bed b = [] {
    Bed out;
    out.plain = test::small_pack(150, 4.0, 0.03, 0.2);
    out.plain.protocol.rest_criterion = engine::RestCriterion::strict;
    out.plain.protocol.max_settle_time = 30.0;
    engine::Realization poured(out.plain, 0);
    poured.prepare();
    out.bed = engine::make_checkpoint(poured, 0);
    out.sleepy = out.plain;
    out.sleepy.protocol.sleep_speed = 3e-4;
    out.sleepy.protocol.sleep_time = 5e-4;
    return out;
  }();
  return b;
}

// The scene's sleeping knobs as bed().sleepy has them but sleep_time, in engine units.
engine::Simulation::SleepParams sleep_params(const engine::Model& md, std::int64_t steps) {
  engine::Simulation::SleepParams sp;
  sp.speed = 3e-4 * std::sqrt(md.g_unit * md.diameter);
  sp.force = 0.05 * md.mass * md.g_unit;
  sp.wake = 0.02 * md.mass * md.g_unit;
  sp.steps = steps;
  return sp;
}

// The same bits for any number of threads sharing the steps, with grains falling asleep, waking
// and being skipped; and they did sleep.
TEST(Sleeping, SameBitsForAnyThreadCount) {
  const Bed& b = bed();
  std::uint64_t hash[3] = {};
  engine::TapRecord rec[3];
  std::int64_t skipped[3] = {};
  for (int threads = 1; threads <= 3; ++threads) {
    engine::Realization r(b.sleepy, b.bed);
    r.simulation().set_threads(threads);
    rec[threads - 1] = r.tap(1);
    hash[threads - 1] = test::state_hash(r.simulation().state());
    skipped[threads - 1] = r.simulation().skipped_grain_steps();
  }
  for (int k = 1; k < 3; ++k) {
    EXPECT_EQ(hash[k], hash[0]) << k + 1 << " threads";
    EXPECT_EQ(rec[k].settle_steps, rec[0].settle_steps);
    EXPECT_EQ(rec[k].phi, rec[0].phi);
    EXPECT_EQ(rec[k].sleeping, rec[0].sleeping);
    EXPECT_EQ(rec[k].sleeping_at_rest, rec[0].sleeping_at_rest);
    EXPECT_EQ(skipped[k], skipped[0]);
  }
  EXPECT_GT(rec[0].sleeping, 1.0) << "no grain slept: the test proves nothing";
  EXPECT_GT(rec[0].sleeping_at_rest, 20);
  EXPECT_GT(skipped[0], 0) << "no group was ever skipped";
}

// No grain is asleep while the fluid flows (checked at every poll of the pulse), every grain is
// awake after a tap, and a pack settled with sleeping grains is at rest by the strict bounds.
TEST(Sleeping, NeverDuringAPulseAndAtRestByTheStrictBounds) {
  const Bed& b = bed();
  engine::Realization r(b.sleepy, b.bed);
  int pulse_polls = 0, asleep_in_pulse = 0, settle_polls = 0, most_asleep = 0;
  r.set_cancel_check([&] {
    const auto& sim = r.simulation();
    if (sim.fluid_velocity() != 0) {
      ++pulse_polls;
      asleep_in_pulse = std::max(asleep_in_pulse, sim.sleeping_grains());
    } else {
      ++settle_polls;
      most_asleep = std::max(most_asleep, sim.sleeping_grains());
    }
    return false;
  });
  for (int n = 1; n <= 2; ++n) {
    const engine::TapRecord rec = r.tap(n);
    const auto& sim = r.simulation();
    EXPECT_EQ(sim.sleeping_grains(), 0) << "grains left asleep after tap " << n;
    const engine::Model& md = sim.model();
    EXPECT_LT(sim.max_speed(), b.sleepy.protocol.rest_speed * std::sqrt(md.g_unit * md.diameter));
    EXPECT_LT(sim.max_unbalanced_force(), b.sleepy.protocol.rest_force * md.mass * md.g_unit);
    EXPECT_GT(rec.sleeping_at_rest, 0);
    EXPECT_LE(rec.sleeping_at_rest, b.sleepy.grains.count);
  }
  EXPECT_GT(pulse_polls, 100);
  EXPECT_EQ(asleep_in_pulse, 0);
  EXPECT_GT(most_asleep, 75);
  EXPECT_GT(settle_polls, pulse_polls);
}

// A grain dropped onto a sleeping bed wakes the grains it lands on: the bed, asleep almost
// entirely while the grain falls, has fewer asleep after the impact; the dropped grain comes
// to rest on the bed and the whole pack settles again. With a weak drag (gamma 10 g/s), so that
// the grain falls in a few ten thousand steps.
TEST(Sleeping, AGrainLandingOnASleepingBedWakesIt) {
  const Bed& b = bed();
  engine::Realization bedr(b.plain, b.bed);
  const double d = b.plain.grains.diameter;
  engine::Scene sc = b.plain;
  sc.grains.count = b.plain.grains.count + 1;
  sc.fluid.gamma = 10.0;
  sc.floor.positions = bedr.floor();
  sc.initial.emplace();
  sc.initial->positions = bedr.mobile_positions();
  double top = 0;
  for (const auto& p : sc.initial->positions) top = std::max(top, p.z);
  const double drop_z = top + 3.0 * d;
  sc.initial->positions.push_back({0.5 * sc.box.side, 0.5 * sc.box.side, drop_z});
  engine::Simulation sim(sc, sc.floor.positions, sc.initial->positions);
  const engine::Model& md = sim.model();
  sim.set_sleep(sleep_params(md, 200));
  const int dropped = sc.grains.count - 1;
  int asleep_before = 0, least_after = sc.grains.count;
  // The impact: the dropped grain's fall stops (its vertical speed below half the fastest seen).
  bool landed = false;
  double fastest = 0;
  for (int k = 0; k < 10000 && !landed; ++k) {
    sim.run(10);
    const double vz = sim.state().v[dropped].z;
    fastest = std::max(fastest, -vz);
    if (fastest > 10.0 && -vz < 0.5 * fastest) landed = true;
    else asleep_before = sim.sleeping_grains();
  }
  ASSERT_TRUE(landed);
  EXPECT_GT(asleep_before, 120) << "the bed did not fall asleep while the grain fell";
  for (int k = 0; k < 200; ++k) {
    sim.run(10);
    least_after = std::min(least_after, sim.sleeping_grains());
  }
  EXPECT_LT(least_after, asleep_before - 3) << "the impact woke no grain";
  // Back to rest: the dropped grain on the bed, slower than the speed bound.
  for (int k = 0; k < 100000 && sim.max_speed() > 1e-3 * std::sqrt(md.g_unit * md.diameter); ++k)
    sim.run(10);
  EXPECT_LT(sim.max_speed(), 1e-3 * std::sqrt(md.g_unit * md.diameter));
  EXPECT_LT(sim.state().x[dropped].z, top + 0.8 * d);
  EXPECT_GT(sim.state().x[dropped].z, top - 2.0 * d);
}

// Switching sleeping off wakes every grain; a new flow velocity does too.
TEST(Sleeping, OffAndANewFlowWakeEveryGrain) {
  const Bed& b = bed();
  engine::Realization r(b.plain, b.bed);
  engine::Simulation& sim = r.simulation();
  const engine::Model& md = sim.model();
  sim.set_sleep(sleep_params(md, 50));
  sim.run(3000);
  ASSERT_GT(sim.sleeping_grains(), 100);
  sim.set_fluid_velocity(0.5);
  EXPECT_EQ(sim.sleeping_grains(), 0);
  sim.set_fluid_velocity(0.0);
  sim.run(3000);
  ASSERT_GT(sim.sleeping_grains(), 0);
  sim.set_sleep({});
  EXPECT_EQ(sim.sleeping_grains(), 0);
  EXPECT_THROW(sim.set_sleep({-1.0, 0.0, 0.0, 1}), std::invalid_argument);
  EXPECT_THROW(sim.set_sleep({1.0, 0.0, 0.0, 0}), std::invalid_argument);
}

}  // namespace
}  // namespace taplab
