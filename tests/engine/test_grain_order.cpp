// The engine keeps the mobile grains in an order along space (simulation.hpp, grain_order()).
// That order is internal: it depends on the positions alone, so the caller's numbering of the
// grains changes no bit of the physics, and everything public speaks of the caller's numbers.
#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cstdint>
#include <numeric>
#include <vector>

#include "engine/random.hpp"
#include "engine/simulation.hpp"
#include "tests/engine/helpers.hpp"

namespace taplab {
namespace {

using engine::Vec3;

std::uint64_t bits(double a) { return std::bit_cast<std::uint64_t>(a); }

bool same_bits(const Vec3& a, const Vec3& b) {
  return bits(a.x) == bits(b.x) && bits(a.y) == bits(b.y) && bits(a.z) == bits(b.z);
}

// Runs the stirred pack dry (phase 0), then in an upward flow that stops (phase 1): rebuilds,
// Phi_l refreshes, contacts forming and sliding, a tap boundary's renumbering in between.
void stir(engine::Simulation& sim, int phase) {
  if (phase == 0) {
    sim.set_drag_enabled(false);
    sim.run(1200);
    return;
  }
  sim.restart_bookkeeping();  // renumbers from the positions, as every tap does
  sim.set_drag_enabled(true);
  sim.set_fluid_velocity(2.0);
  sim.run(800);
  sim.set_fluid_velocity(0.0);
  for (int k = 0; k < 10; ++k) sim.run(50);
}

// The same pack, its grains given in a shuffled order: the same bits for every grain, spring and
// local fraction, once the numbers are mapped back.
TEST(GrainOrder, RelabellingTheGrainsChangesNoBit) {
  const test::StirredPack pack = test::stirred_pack();
  const int n = static_cast<int>(pack.x.size());
  std::vector<int> perm(static_cast<std::size_t>(n));  // caller b's grain k is a's grain perm[k]
  std::iota(perm.begin(), perm.end(), 0);
  engine::Random rng(11);
  for (int k = n - 1; k > 0; --k)
    std::swap(perm[k], perm[static_cast<int>(rng.uniform(0, 1) * (k + 1)) % (k + 1)]);
  std::vector<Vec3> xb, vb, wb;
  for (int k = 0; k < n; ++k) {
    xb.push_back(pack.x[perm[k]]);
    vb.push_back(pack.v[perm[k]]);
    wb.push_back(pack.w[perm[k]]);
  }
  engine::Simulation a(pack.scene, pack.floor, pack.x, pack.v, pack.w);
  engine::Simulation b(pack.scene, pack.floor, xb, vb, wb);
  // b's springs in a's numbers (a pair named the other way round has the negated spring).
  auto expect_same_springs = [&](std::size_t at_least) {
    std::vector<engine::Spring> mapped;
    for (const auto& s : b.springs()) {
      const int i = perm[s.i], j = s.j < n ? perm[s.j] : s.j;
      mapped.push_back(j < i ? engine::Spring{j, i, -s.shear} : engine::Spring{i, j, s.shear});
    }
    std::sort(mapped.begin(), mapped.end(), [](const auto& p, const auto& q) {
      return p.i != q.i ? p.i < q.i : p.j < q.j;
    });
    const auto springs_a = a.springs();
    EXPECT_GE(springs_a.size(), at_least);
    ASSERT_EQ(mapped.size(), springs_a.size());
    for (std::size_t k = 0; k < mapped.size(); ++k) {
      EXPECT_EQ(mapped[k].i, springs_a[k].i);
      EXPECT_EQ(mapped[k].j, springs_a[k].j);
      EXPECT_TRUE(same_bits(mapped[k].shear, springs_a[k].shear)) << "spring " << k;
    }
  };
  for (int phase : {0, 1}) {
    stir(a, phase);
    stir(b, phase);
    if (phase == 0) expect_same_springs(100);  // the dry pack is full of contacts
  }
  expect_same_springs(1);
  ASSERT_GT(a.neighbor_builds(), 5);
  const engine::State& sa = a.state();
  const engine::State& sb = b.state();
  int differ = 0;
  for (int k = 0; k < n; ++k) {
    const int g = perm[k];
    differ += !same_bits(sb.x[k], sa.x[g]) || !same_bits(sb.v[k], sa.v[g]) ||
              !same_bits(sb.w[k], sa.w[g]) ||
              bits(b.local_fractions()[k]) != bits(a.local_fractions()[g]);
  }
  EXPECT_EQ(differ, 0);
  for (int j = n; j < sa.n(); ++j) EXPECT_TRUE(same_bits(sa.x[j], sb.x[j]));  // the floor
  EXPECT_EQ(a.max_overlap(), b.max_overlap());
}

// The engine's order follows space: after a renumbering, grains close in the order are close in
// height (layers of one diameter), and the order is a permutation of the caller's numbers.
TEST(GrainOrder, FollowsTheLayersOfThePack) {
  const test::StirredPack pack = test::stirred_pack();
  engine::Simulation sim(pack.scene, pack.floor, pack.x, pack.v, pack.w);
  sim.run(500);
  sim.restart_bookkeeping();
  const auto order = sim.grain_order();
  std::vector<int> sorted(order.begin(), order.end());
  std::sort(sorted.begin(), sorted.end());
  for (int k = 0; k < static_cast<int>(sorted.size()); ++k) ASSERT_EQ(sorted[k], k);
  const engine::State& s = sim.state();
  const double d = pack.scene.grains.diameter;
  double zmin = s.x[0].z;
  for (int k = 0; k < s.n_mobile; ++k) zmin = std::min(zmin, s.x[k].z);
  for (std::size_t k = 1; k < order.size(); ++k) {
    const int below = static_cast<int>((s.x[order[k - 1]].z - zmin) / d);
    const int here = static_cast<int>((s.x[order[k]].z - zmin) / d);
    EXPECT_LE(below, here) << "engine index " << k;
  }
  // The public views are in the caller's numbering: velocities set and read back by number.
  sim.set_velocity(7, {1.5, -2.0, 0.25});
  EXPECT_EQ(sim.state().v[7], (Vec3{1.5, -2.0, 0.25}));
  EXPECT_THROW(sim.set_velocity(s.n_mobile, {}), std::out_of_range);
}

// A checkpoint's springs are in the caller's numbers: restoring them into a fresh simulation of
// the same pack, numbered differently, gives the same next steps, bit for bit.
TEST(GrainOrder, RestoredSpringsFindTheirPairsUnderAnyNumbering) {
  const test::StirredPack pack = test::stirred_pack();
  engine::Simulation a(pack.scene, pack.floor, pack.x, pack.v, pack.w);
  a.set_drag_enabled(false);
  a.run(700);
  const engine::State sa = a.state();
  const auto springs = a.springs();
  ASSERT_GT(springs.size(), 50u);
  const std::vector<Vec3> xa(sa.x.begin(), sa.x.begin() + sa.n_mobile);
  engine::Simulation b(pack.scene, pack.floor, xa, sa.v, sa.w);
  b.set_drag_enabled(false);
  b.restore(sa.time, a.steps(), sa.wall_shear, springs);
  a.restart_bookkeeping();
  EXPECT_EQ(b.springs(), a.springs());
  a.run(300);
  b.run(300);
  EXPECT_EQ(test::state_hash(a.state()), test::state_hash(b.state()));
  // A spring whose pair is not listed is refused, naming the caller's numbers, and loses nothing.
  auto bad = springs;
  bad.back().shear = {1e-3, 0, 0};
  const int far = bad.back().i;
  bad.push_back({far, static_cast<int>(pack.x.size()) + static_cast<int>(pack.floor.size()) - 1,
                 Vec3{1e-4, 0, 0}});
  const auto before = b.springs();
  try {
    b.restore(b.time(), b.steps(), b.state().wall_shear, bad);
    ADD_FAILURE() << "restore accepted a spring of an unlisted pair";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("i = " + std::to_string(far)), std::string::npos) << e.what();
  }
  EXPECT_EQ(b.springs(), before);
}

}  // namespace
}  // namespace taplab
