#include "store/sqlite/rows.hpp"

#include "store/checks.hpp"

namespace taplab::store::sqlite {

using detail::parse_seed;
using detail::to_int;

JobRow read_job(const Statement& s) {
  JobRow row;
  row.id = s.column_int64(0);
  row.created_at = s.column_double(1);
  row.started_at = s.column_optional_double(2);
  row.finished_at = s.column_optional_double(3);
  row.status = s.column_text(4);
  row.scene_given = s.column_text(5);
  row.scene_resolved = s.column_text(6);
  row.seed = parse_seed(s.column_text(7), row.id);
  row.realizations = to_int(s.column_int64(8), "realizations");
  row.taps = to_int(s.column_int64(9), "taps");
  row.grains = to_int(s.column_int64(10), "grains");
  row.error = s.column_optional_text(11);
  row.steps = s.column_int64(12);
  row.particle_steps = s.column_int64(13);
  row.wall_seconds = s.column_double(14);
  row.prediction = s.column_optional_text(15);
  row.owner = s.column_optional_text(16);
  return row;
}

engine::TapRecord read_tap(const Statement& s) {
  engine::TapRecord r;
  r.realization = to_int(s.column_int64(0), "realization");
  r.tap = to_int(s.column_int64(1), "tap");
  r.phi = s.column_double(2);
  r.slab_lo = s.column_double(3);
  r.slab_hi = s.column_double(4);
  r.pulse_steps = s.column_int64(5);
  r.settle_steps = s.column_int64(6);
  r.settle_time = s.column_double(7);
  r.kinetic_energy = s.column_double(8);
  r.rotational_energy = s.column_double(9);
  r.max_overlap = s.column_double(10);
  r.wall_seconds = s.column_double(11);
  r.threads = s.column_is_null(12) ? 0 : to_int(s.column_int64(12), "threads");
  r.sink_steps = s.column_is_null(13) ? -1 : s.column_int64(13);
  r.rattlers = s.column_is_null(14) ? 0 : to_int(s.column_int64(14), "rattlers");
  r.sleeping = s.column_is_null(15) ? 0.0 : s.column_double(15);
  r.sleeping_at_rest = s.column_is_null(16) ? 0 : to_int(s.column_int64(16), "sleeping_at_rest");
  return r;
}

TaskRow read_task(const Statement& s) {
  TaskRow row;
  row.job = s.column_int64(0);
  row.realization = to_int(s.column_int64(1), "realization");
  row.status = s.column_text(2);
  row.worker = s.column_optional_text(3);
  row.lease_until = s.column_optional_double(4);
  row.taps_done = to_int(s.column_int64(5), "taps_done");
  row.attempts = to_int(s.column_int64(6), "attempts");
  row.error = s.column_optional_text(7);
  row.started_at = s.column_optional_double(8);
  row.finished_at = s.column_optional_double(9);
  row.stalled = to_int(s.column_int64(10), "stalled");
  return row;
}

std::string concat(std::initializer_list<std::string_view> parts) {
  std::string out;
  for (std::string_view p : parts) out += p;
  return out;
}

}  // namespace taplab::store::sqlite
