// Small scenes for the engine's physics tests, built directly as structs.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

#include <gtest/gtest.h>

#include "engine/protocol.hpp"
#include "engine/random.hpp"
#include "engine/scene.hpp"
#include "engine/simulation.hpp"

namespace taplab::test {

// A scene with only the given effects, no floor, in a large periodic box.
inline engine::Scene bare_scene(std::vector<std::string> effects) {
  engine::Scene s;
  s.effects = std::move(effects);
  s.floor.type = engine::FloorType::none;
  s.box.side = 20.0;
  s.grains.count = 0;
  return s;
}

// The paper's scene, shrunk to a small pack for tests: `count` grains on a `side` cm base, one
// pulse of `pulse_duration` s at `fluid_velocity` cm/s. The rest criterion is the paper's energy
// bound (cheap; the tests of rest set theirs).
inline engine::Scene small_pack(int count, double side, double pulse_duration,
                                double fluid_velocity) {
  engine::Scene s;
  s.grains.count = count;
  s.box.side = side;
  s.protocol.taps = 1;
  s.protocol.pulse_duration = pulse_duration;
  s.protocol.fluid_velocity = fluid_velocity;
  s.protocol.rest_criterion = engine::RestCriterion::energy;
  return s;
}

// A stirred, compressed lattice above a rough floor: layers 0.995 d apart of square lattices of
// spacing d, jittered by 0.002 d, so every grain starts pressed against the layers above and
// below and touching some in-layer neighbours; random velocities and spins make the grains
// collide at once. 300 grains on a 3 cm base, drag gamma = 100 g/s, Phi_l every 20 steps.
struct StirredPack {
  engine::Scene scene;
  std::vector<engine::Vec3> floor, x, v, w;
};

inline StirredPack stirred_pack(int count = 300, std::uint64_t seed = 7) {
  StirredPack p;
  p.scene = small_pack(count, 3.0, 0.01, 2.0);
  p.scene.fluid.gamma = 100.0;
  p.scene.fluid.refresh_steps = 20;
  engine::Random rng(seed);
  const double d = p.scene.grains.diameter;
  p.floor = engine::make_rough_floor(p.scene.box.side, d, rng);
  const int row = static_cast<int>(p.scene.box.side / d);
  const double a = p.scene.box.side / row;
  for (int i = 0; p.x.size() < static_cast<std::size_t>(count); ++i)
    p.x.push_back({(i % row + 0.5) * a + rng.uniform(-0.002, 0.002) * d,
                   ((i / row) % row + 0.5) * a + rng.uniform(-0.002, 0.002) * d,
                   1.6 * d + (i / (row * row)) * 0.995 * d});
  for (int i = 0; i < count; ++i) {
    p.v.push_back({rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-3, 3)});
    p.w.push_back({rng.uniform(-100, 100), rng.uniform(-100, 100), rng.uniform(-100, 100)});
  }
  return p;
}

// FNV-1a over the bits of every position, velocity and angular velocity.
inline std::uint64_t state_hash(const engine::State& s) {
  std::uint64_t h = 1469598103934665603ULL;
  auto mix = [&](const std::vector<engine::Vec3>& a) {
    for (const auto& v : a)
      for (double c : {v.x, v.y, v.z}) {
        std::uint64_t bits;
        std::memcpy(&bits, &c, sizeof bits);
        for (int k = 0; k < 8; ++k) { h ^= (bits >> (8 * k)) & 0xff; h *= 1099511628211ULL; }
      }
  };
  mix(s.x); mix(s.v); mix(s.w);
  return h;
}

// state_hash, then the bits of every pair spring and (with `local_fractions`) every Phi_l.
inline std::uint64_t simulation_hash(const engine::Simulation& sim, bool local_fractions = true) {
  std::uint64_t h = state_hash(sim.state());
  auto mix = [&](double c) {
    std::uint64_t bits;
    std::memcpy(&bits, &c, sizeof bits);
    h = h * 1099511628211ULL ^ bits;
  };
  for (const auto& sp : sim.springs())
    for (double c : {sp.shear.x, sp.shear.y, sp.shear.z}) mix(c);
  if (local_fractions)
    for (double phi : sim.local_fractions()) mix(phi);
  return h;
}

// The stirred pack run as the protocols call the engine: dry collisions (1500 steps), then a fluid
// that flows up (1000 steps) and stops (20 x 100 steps) -- drag with Phi_l refreshes, list
// rebuilds, contacts forming and sliding -- on `threads` threads.
struct StirredRun {
  std::uint64_t hash = 0;           // simulation_hash at the end
  std::size_t springs_mid = 0;      // springs after the dry part
  std::int64_t neighbor_builds = 0;
  double max_overlap = 0;
  friend bool operator==(const StirredRun&, const StirredRun&) = default;
};

inline StirredRun run_stirred(const StirredPack& pack, int threads) {
  engine::Simulation sim(pack.scene, pack.floor, pack.x, pack.v, pack.w);
  sim.set_threads(threads);
  sim.set_drag_enabled(false);  // stirred grains collide before any drag slows them
  sim.run(1500);
  StirredRun r;
  r.springs_mid = sim.springs().size();
  sim.set_drag_enabled(true);
  sim.set_fluid_velocity(2.0);
  sim.run(1000);
  sim.set_fluid_velocity(0.0);
  for (int k = 0; k < 20; ++k) sim.run(100);  // as the protocols call it: a few steps at a time
  r.hash = simulation_hash(sim);
  r.neighbor_builds = sim.neighbor_builds();
  r.max_overlap = sim.max_overlap();
  return r;
}

// A head-on collision of two mobile grains touching at t = 0 and approaching at `speed`
// (relative), run until they separate: the restitution, the contact's duration (the interpolated
// crossing of r = d) and the largest |E(t) - E(0)| / E(0) on the way.
struct Collision {
  double restitution = 0;
  double duration = 0;      // [s]
  double energy_error = 0;
};
inline Collision collide_pair(const engine::Scene& sc, double speed, int max_steps = 1000000) {
  const double d = sc.grains.diameter;
  engine::Simulation sim(sc, {}, {{10 - 0.5 * d, 10, 10}, {10 + 0.5 * d, 10, 10}},
                         {{0.5 * speed, 0, 0}, {-0.5 * speed, 0, 0}});
  const double e0 = sim.total_energy();
  double prev_r = d, t_prev = 0;
  Collision c;
  for (int k = 0; k < max_steps; ++k) {
    sim.step();
    c.energy_error = std::max(c.energy_error, std::abs(sim.total_energy() - e0) / e0);
    const auto& s = sim.state();
    const double r = s.x[1].x - s.x[0].x;
    if (k > 0 && r >= d) {
      c.duration = t_prev + (d - prev_r) / (r - prev_r) * (s.time - t_prev);
      // Both grains now move freely: their velocities are final.
      c.restitution = (s.v[1].x - s.v[0].x) / speed;
      return c;
    }
    prev_r = r;
    t_prev = s.time;
  }
  ADD_FAILURE() << "grains never separated";
  return c;
}

}  // namespace taplab::test
