// The column lists every backend's SELECTs name, in the order its row readers take them apart:
// the same tables and columns in SQLite and PostgreSQL. Keep each list and the readers in step
// (store/sqlite/rows.cpp, store/postgres/rows.cpp).
#pragma once

#include <string_view>

namespace taplab::store {

inline constexpr std::string_view kJobColumns =
    "id, created_at, started_at, finished_at, status, scene_given, scene_resolved, seed, "
    "realizations, taps, grains, error, steps, particle_steps, wall_seconds, prediction, owner";

inline constexpr std::string_view kTapColumns =
    "realization, tap, phi, slab_lo, slab_hi, pulse_steps, settle_steps, settle_time, "
    "kinetic_energy, rotational_energy, max_overlap, wall_seconds, threads, sink_steps, rattlers, "
    "sleeping, sleeping_at_rest";

inline constexpr std::string_view kTaskColumns =
    "job_id, realization, status, worker, lease_until, taps_done, attempts, error, started_at, "
    "finished_at, stalled";

}  // namespace taplab::store
