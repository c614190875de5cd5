// Neighbour list against brute force, across the periodic faces; shear history bookkeeping.
#include <gtest/gtest.h>

#include <cmath>
#include <set>
#include <tuple>

#include "engine/neighbors.hpp"
#include "engine/random.hpp"
#include "engine/simulation.hpp"
#include "tests/engine/helpers.hpp"

using namespace taplab;
using engine::Vec3;

TEST(Neighbors, MatchBruteForceAcrossPeriodicFaces) {
  for (double L : {2.3, 3.0, 7.5}) {
    engine::Random rng(42);
    const int n_mobile = 400, n_frozen = 50;
    std::vector<Vec3> pos;
    // Mobile grains anywhere, including outside [0, L) (unwrapped), frozen ones in a layer.
    for (int k = 0; k < n_mobile; ++k)
      pos.push_back({rng.uniform(-2 * L, 3 * L), rng.uniform(-L, 2 * L), rng.uniform(0, 4)});
    for (int k = 0; k < n_frozen; ++k) pos.push_back({rng.uniform(0, L), rng.uniform(0, L), 0.5});
    const double cutoff = 1.1;
    engine::NeighborList nl;
    nl.build(pos, n_mobile, L, cutoff, 0.1, false);
    std::set<std::tuple<int, int, int, int>> listed, brute;
    auto collect = [&](const engine::PairList& pl) {
      for (int i = 0; i < n_mobile; ++i)
        for (int k = pl.start[i]; k < pl.start[i + 1]; ++k)
          listed.insert({i, pl.j[k], pl.kx[k], pl.ky[k]});
    };
    collect(nl.mobile);
    collect(nl.frozen);
    for (int i = 0; i < n_mobile; ++i)
      for (int j = i + 1; j < n_mobile + n_frozen; ++j)
        for (int kx = -6; kx <= 6; ++kx)
          for (int ky = -6; ky <= 6; ++ky) {
            const Vec3 d{pos[i].x - pos[j].x - kx * L, pos[i].y - pos[j].y - ky * L,
                         pos[i].z - pos[j].z};
            if (norm2(d) < cutoff * cutoff) brute.insert({i, j, kx, ky});
          }
    EXPECT_FALSE(brute.empty());
    EXPECT_EQ(listed, brute) << "L = " << L;
  }
}

TEST(CellGrid, FindsEveryImageWithinReachOnARectangularBase) {
  // Periods 1.7 and 6.1: a reach of 1.2 spans the shorter one (images of a grain one period apart
  // are both in reach), and the cells differ in x and y.
  const double lx = 1.7, ly = 6.1, reach = 1.2;
  engine::Random rng(7);
  std::vector<Vec3> pos;
  for (int k = 0; k < 120; ++k)
    pos.push_back({rng.uniform(-lx, 2 * lx), rng.uniform(-ly, 2 * ly), rng.uniform(0, 3)});
  // Cells of 0.5, and cells asked of 1e-6 (2e19 of them: the grid takes larger ones instead).
  for (double cell : {0.5, 1e-6}) {
  engine::CellGrid grid;
  grid.build(pos, lx, ly, cell);
  for (std::size_t i = 0; i < pos.size(); ++i) {
    std::multiset<std::tuple<int, int, int>> found;
    grid.for_each_near(pos[i], reach, [&](int j, std::int32_t kx, std::int32_t ky) {
      const Vec3 d{pos[j].x + kx * lx - pos[i].x, pos[j].y + ky * ly - pos[i].y, pos[j].z - pos[i].z};
      if (norm2(d) < reach * reach) found.insert({j, kx, ky});
    });
    std::multiset<std::tuple<int, int, int>> brute;
    for (std::size_t j = 0; j < pos.size(); ++j)
      for (int kx = -8; kx <= 8; ++kx)
        for (int ky = -4; ky <= 4; ++ky) {
          const Vec3 d{pos[j].x + kx * lx - pos[i].x, pos[j].y + ky * ly - pos[i].y,
                       pos[j].z - pos[i].z};
          if (norm2(d) < reach * reach) brute.insert({static_cast<int>(j), kx, ky});
        }
    ASSERT_EQ(found, brute) << "grain " << i << " cell " << cell;  // every image once, none missed
  }
  }
}

TEST(Neighbors, ShearHistorySurvivesRebuildAndVanishesOnSeparation) {
  engine::Scene sc = test::bare_scene({"contact", "friction"});
  sc.grains.count = 2;
  sc.integrator.skin = 1e-4;  // a tiny skin: the list is rebuilt every few steps of the contact
  const double d = sc.grains.diameter;
  // Two grains pressed together and sheared past each other, crossing the periodic face in x.
  engine::Simulation sim(sc, {}, {{19.9, 10, 10}, {19.9, 10, 10 + 0.999 * d}},
                         {{0, 0, 0}, {2.0, 0, 0}});
  sim.run(5);
  const auto& pl = sim.neighbors().mobile;
  ASSERT_EQ(pl.size(), 1u);
  const Vec3 shear = pl.shear(0);
  EXPECT_GT(norm(shear), 0);
  sim.restart_bookkeeping();  // a rebuild now must keep the spring
  ASSERT_EQ(sim.neighbors().mobile.size(), 1u);
  EXPECT_EQ(sim.neighbors().mobile.shear(0), shear);
  // Rebuilds triggered by motion keep it too, until the grains separate: then it is dropped.
  const auto builds = sim.neighbor_builds();
  sim.set_velocity(1, {2.0, 0, 0.5});
  bool separated = false;
  for (int k = 0; k < 200000 && !separated; ++k) {
    sim.step();
    const auto& s = sim.state();
    Vec3 dx = s.x[1] - s.x[0];
    dx.x -= sc.box.side * std::round(dx.x / sc.box.side);
    if (norm(dx) > d && sim.neighbors().mobile.size() == 1) {
      separated = true;
      EXPECT_EQ(sim.neighbors().mobile.shear(0), Vec3{});
    } else if (norm(dx) < d) {
      ASSERT_EQ(sim.neighbors().mobile.size(), 1u);
      EXPECT_GT(norm(sim.neighbors().mobile.shear(0)), 0);
    }
  }
  EXPECT_TRUE(separated);
  EXPECT_GT(sim.neighbor_builds(), builds);
}
