// What a tap produces: the per-tap record the store keeps and the command line prints.
#pragma once

#include <cstdint>

namespace taplab::engine {

struct TapRecord {
  int realization = 0;
  int tap = 0;                   // 0 = the prepared pack, 1.. = after tap n
  double phi = 0;                // bulk volume fraction in the slab
  double slab_lo = 0;            // [cm] slab bounds used for phi
  double slab_hi = 0;
  std::int64_t pulse_steps = 0;  // steps with the fluid flowing
  std::int64_t settle_steps = 0; // steps from the end of the pulse to rest
  double settle_time = 0;        // [s] simulated settle time
  double kinetic_energy = 0;     // translational kinetic energy per grain at rest [m g d]
  double rotational_energy = 0;  // rotational kinetic energy per grain at rest [m g d]
  double max_overlap = 0;        // largest overlap seen during the tap, / d
  double wall_seconds = 0;       // wall time of the tap
  int threads = 1;               // threads that stepped the realization (0: not recorded)
};

}  // namespace taplab::engine
