// The SQLite store's rows as C++ values: the column lists its SELECTs name and the readers that
// take a stepped statement apart in the same order. Keep each list and its reader in step.
#pragma once

#include <initializer_list>
#include <string>
#include <string_view>

#include "engine/records.hpp"
#include "store/records.hpp"
#include "store/sqlite/database.hpp"

namespace taplab::store::sqlite {

inline constexpr std::string_view kJobColumns =
    "id, created_at, started_at, finished_at, status, scene_given, scene_resolved, seed, "
    "realizations, taps, grains, error, steps, particle_steps, wall_seconds, prediction, owner";
JobRow read_job(const Statement& s);

inline constexpr std::string_view kTapColumns =
    "realization, tap, phi, slab_lo, slab_hi, pulse_steps, settle_steps, settle_time, "
    "kinetic_energy, rotational_energy, max_overlap, wall_seconds, threads, sink_steps, rattlers, "
    "sleeping, sleeping_at_rest";
engine::TapRecord read_tap(const Statement& s);

inline constexpr std::string_view kTaskColumns =
    "job_id, realization, status, worker, lease_until, taps_done, attempts, error, started_at, "
    "finished_at, stalled";
TaskRow read_task(const Statement& s);

std::string concat(std::initializer_list<std::string_view> parts);

}  // namespace taplab::store::sqlite
