// Writes the checkpoint seeds of fuzz/corpus/checkpoint/ from real engine runs: a small frictional
// pack on a rough floor (rotation, pair springs), the same on a flat floor (flat-floor springs),
// and a frictionless one (no w, no springs). Usage: fuzz_seed_checkpoint DIR
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>

#include "api/scene_json.hpp"
#include "engine/checkpoint.hpp"
#include "engine/protocol.hpp"

using namespace taplab::engine;

namespace {

// The HTTP target's finished job (fuzz_http.cpp), as `taplab run` reads it: 8 grains on a 3 cm
// base, which settle within a second.
Scene small_pack(int seed) {
  Scene s = taplab::api::parse_scene(R"({"grains": {"count": 8}, "box": {"side": 3.0},
    "protocol": {"type": "tap", "taps": 3, "pulse_duration": 0.01, "fluid_velocity": 2.0,
                 "rest_criterion": "energy", "max_settle_time": 3.0}})");
  s.seed = static_cast<std::uint64_t>(seed);
  return s;
}

// The checkpoint after `taps` taps of the first seed from 1 whose pack settles in time.
void write(const std::string& path, Scene scene, int taps) {
  for (int seed = 1; seed <= 20; ++seed) {
    scene.seed = static_cast<std::uint64_t>(seed);
    try {
      Realization r(scene, 0);
      r.prepare();
      for (int n = 1; n <= taps; ++n) r.tap(n);
      const auto bytes = encode_checkpoint(make_checkpoint(r, taps));
      std::ofstream(path, std::ios::binary)
          .write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
      std::printf("%s: %zu bytes (seed %d)\n", path.c_str(), bytes.size(), seed);
      return;
    } catch (const SimulationError& e) {
      std::printf("seed %d: %s\n", seed, e.what());
    }
  }
  std::fprintf(stderr, "%s: no seed settled\n", path.c_str());
  std::exit(1);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s DIR\n", argv[0]);
    return 2;
  }
  const std::string dir = argv[1];
  write(dir + "/rough_friction_tap1.ckpt", small_pack(1), 1);
  Scene flat = small_pack(1);
  flat.floor.type = FloorType::flat;
  write(dir + "/flat_friction_tap0.ckpt", flat, 0);
  Scene dry = small_pack(1);
  dry.effects = {"gravity", "contact"};
  write(dir + "/frictionless_tap0.ckpt", dry, 0);
  return 0;
}
