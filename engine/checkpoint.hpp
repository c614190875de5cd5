// Checkpoints of a realization at a tap boundary: the full state a tap starts from, so that a job
// killed mid-run resumes from its last checkpoint and produces the same per-tap results, bit for
// bit, as a run never interrupted (ARCHITECTURE.md, "A tap").
//
// Why the state below is complete: every tap begins with Simulation::restart_bookkeeping(), which
// builds a fresh neighbour list from the positions, carries the shear springs over by pair (i, j),
// refreshes Phi_l and the drag coefficients and recomputes the forces without advancing the
// springs. Everything else a tap reads is either set by the tap itself (fluid velocity, the
// largest overlap, drag switched on) or a constant of the scene; no random numbers are drawn after
// construction.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "engine/vec3.hpp"

namespace taplab::engine {

class Realization;

// The tangential spring of a listed pair in contact. i is a mobile grain; j indexes the full
// grain array (mobile grains first, then frozen floor grains), with j > i when j is mobile.
struct Spring {
  int i = 0, j = 0;
  Vec3 shear;
  friend bool operator==(const Spring&, const Spring&) = default;
};

struct Checkpoint {
  int realization = 0;
  int tap = 0;                 // the state after this tap (0 = the prepared pack)
  double time = 0;             // simulated time [s]
  std::int64_t steps = 0;      // steps integrated so far
  std::vector<Vec3> floor;     // frozen grains' centres
  std::vector<Vec3> x, v;      // mobile grains: unwrapped positions, velocities
  std::vector<Vec3> w;         // angular velocities (empty unless the scene simulates rotation)
  std::vector<Vec3> wall_shear;  // flat-floor springs, one per mobile grain (flat floor + friction)
  std::vector<Spring> springs;   // non-zero shear only, ordered by (i, j)
};

// The state of `r` as it stands after tap `tap` (call it between taps, or after prepare() with 0).
Checkpoint make_checkpoint(const Realization& r, int tap);

// Versioned little-endian binary, exact (raw IEEE-754 doubles). Layout, all integers little-endian:
//   "TAPCKPT1"                                  8 bytes, magic
//   u32 format version (1)
//   i32 realization, i32 tap, f64 time, i64 steps
//   u64 counts: floor, x, v, w, wall_shear, springs
//   floor, x, v, w, wall_shear                  3 f64 each
//   springs                                     i32 i, i32 j, 3 f64 shear (32 bytes each)
//   u64 FNV-1a 64 of every byte before it
// Size: 92 + 24 (floor + x + v + w + wall_shear) + 32 springs bytes.
// encode throws std::invalid_argument on an inconsistent checkpoint (the rules decode enforces);
// decode throws std::runtime_error naming what is wrong on any truncated, corrupt or inconsistent
// input, and never reads outside `bytes`.
std::vector<std::byte> encode_checkpoint(const Checkpoint& c);
Checkpoint decode_checkpoint(std::span<const std::byte> bytes);

}  // namespace taplab::engine
