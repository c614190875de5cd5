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
  // Steps from the end of the pulse until the bulk stopped sinking: the first rest check, once
  // the pack has sunk, with the mean vertical velocity above -0.01 rest_speed sqrt(g d). Equal
  // to settle_steps when rest came first (or the pack never sank); -1: not recorded.
  std::int64_t sink_steps = -1;
  int rattlers = 0;              // grains excused from the force bound at rest ("jammed")
  // Sleeping grains (protocol.sleep_speed): the mean number asleep per settle step, and the
  // number asleep when rest was found; 0 without sleeping.
  double sleeping = 0;
  int sleeping_at_rest = 0;
  double kinetic_energy = 0;     // translational kinetic energy per grain at rest [m g d]
  double rotational_energy = 0;  // rotational kinetic energy per grain at rest [m g d]
  double max_overlap = 0;        // largest overlap seen during the tap, / d
  double wall_seconds = 0;       // wall time of the tap
  int threads = 1;               // threads that stepped the realization (0: not recorded)
};

}  // namespace taplab::engine
