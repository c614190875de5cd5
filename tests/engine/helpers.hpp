// Small scenes for the engine's physics tests, built directly as structs.
#pragma once

#include <cstdint>
#include <cstring>
#include <vector>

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
// pulse of `pulse_duration` s at `fluid_velocity` cm/s.
inline engine::Scene small_pack(int count, double side, double pulse_duration,
                                double fluid_velocity) {
  engine::Scene s;
  s.grains.count = count;
  s.box.side = side;
  s.protocol.taps = 1;
  s.protocol.pulse_duration = pulse_duration;
  s.protocol.fluid_velocity = fluid_velocity;
  return s;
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

}  // namespace taplab::test
