// The SQLite store's JobStore: jobs, taps, positions, floors and observables.
#include <sqlite3.h>

#include <limits>
#include <utility>

#include "store/checks.hpp"
#include "store/codec.hpp"
#include "store/sqlite/rows.hpp"
#include "store/sqlite/sqlite_store.hpp"
#include "store/sqlite/statements.hpp"

namespace taplab::store {

namespace sqlite {

JobStatements::JobStatements(Database& db) {
  insert_job = db.prepare(
      "INSERT INTO jobs (created_at, status, scene_given, scene_resolved, seed, realizations, "
      "taps, grains, prediction, owner) VALUES (?1, 'queued', ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)");
  mark_running = db.prepare(
      "UPDATE jobs SET status = 'running', started_at = ?2 WHERE id = ?1 AND status = 'queued'");
  finish_job = db.prepare(
      "UPDATE jobs SET status = ?2, finished_at = ?3, error = ?4 WHERE id = ?1 AND "
      "(status = 'running' OR (status = 'queued' AND ?2 <> 'done'))");
  add_cost = db.prepare(
      "UPDATE jobs SET steps = steps + ?2, particle_steps = particle_steps + ?3, "
      "wall_seconds = wall_seconds + ?4 WHERE id = ?1");
  insert_tap = db.prepare(concat({"INSERT INTO taps (job_id, ", kTapColumns,
                                    ") VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, "
                                    "?12, ?13, ?14, ?15, ?16, ?17, ?18)"}));
  insert_positions = db.prepare(
      "INSERT INTO positions (job_id, realization, tap, data) VALUES (?1, ?2, ?3, ?4)");
  insert_floor =
      db.prepare("INSERT INTO floors (job_id, realization, data) VALUES (?1, ?2, ?3)");
  select_job = db.prepare(concat({"SELECT ", kJobColumns, " FROM jobs WHERE id = ?1"}));
  select_status = db.prepare("SELECT status FROM jobs WHERE id = ?1");
  select_jobs = db.prepare(
      concat({"SELECT ", kJobColumns, " FROM jobs ORDER BY id DESC LIMIT ?1 OFFSET ?2"}));
  select_jobs_by_status = db.prepare(concat(
      {"SELECT ", kJobColumns, " FROM jobs WHERE status = ?1 ORDER BY id DESC LIMIT ?2 OFFSET ?3"}));
  select_taps = db.prepare(concat({"SELECT ", kTapColumns,
                                     " FROM taps WHERE job_id = ?1 AND tap BETWEEN ?2 AND ?3 "
                                     "ORDER BY realization, tap"}));
  select_taps_of_realization = db.prepare(
      concat({"SELECT ", kTapColumns,
              " FROM taps WHERE job_id = ?1 AND realization = ?2 AND tap BETWEEN ?3 AND ?4 "
              "ORDER BY tap"}));
  select_positions = db.prepare(
      "SELECT data FROM positions WHERE job_id = ?1 AND realization = ?2 AND tap = ?3");
  select_floor = db.prepare("SELECT data FROM floors WHERE job_id = ?1 AND realization = ?2");
  select_recent_tap_costs = db.prepare(
      "SELECT t.job_id, j.grains, t.realization, t.tap, t.pulse_steps, t.settle_steps, "
      "t.settle_time, t.wall_seconds, t.threads FROM taps t "
      "JOIN tasks k ON k.job_id = t.job_id AND k.realization = t.realization "
      "JOIN jobs j ON j.id = t.job_id "
      "WHERE substr(k.worker, 1, length(?1)) = ?1 AND (?2 IS NULL OR j.grains = ?2) "
      "AND (?4 IS NULL OR t.threads = ?4) "
      "ORDER BY t.job_id DESC, t.tap DESC, t.realization LIMIT ?3");
  insert_observable = db.prepare(
      "INSERT INTO observables (job_id, realization, tap, name, data) VALUES (?1, ?2, ?3, ?4, ?5)");
  insert_observable_grains = db.prepare(
      "INSERT INTO observable_grains (job_id, realization, tap, name, data) "
      "VALUES (?1, ?2, ?3, ?4, ?5)");
  select_observables = db.prepare(
      "SELECT realization, tap, name, data FROM observables WHERE job_id = ?1 "
      "AND (?2 IS NULL OR realization = ?2) AND (?3 IS NULL OR name = ?3) "
      "AND (?4 IS NULL OR tap = ?4) ORDER BY name, tap, realization");
  select_observable_grains = db.prepare(
      "SELECT data FROM observable_grains "
      "WHERE job_id = ?1 AND realization = ?2 AND tap = ?3 AND name = ?4");
  select_observable_index = db.prepare(
      "SELECT o.name, o.realization, o.tap, EXISTS (SELECT 1 FROM observable_grains AS g "
      "WHERE g.job_id = o.job_id AND g.realization = o.realization AND g.tap = o.tap "
      "AND g.name = o.name) FROM observables AS o WHERE o.job_id = ?1 "
      "ORDER BY o.name, o.tap, o.realization");
  delete_positions_after = db.prepare(
      "DELETE FROM positions WHERE job_id = ?1 AND realization = ?2 AND tap > ?3");
  delete_taps_after =
      db.prepare("DELETE FROM taps WHERE job_id = ?1 AND realization = ?2 AND tap > ?3");
  delete_floor = db.prepare("DELETE FROM floors WHERE job_id = ?1 AND realization = ?2");
  delete_observable_grains_after = db.prepare(
      "DELETE FROM observable_grains WHERE job_id = ?1 AND realization = ?2 AND tap > ?3");
  delete_observables_after = db.prepare(
      "DELETE FROM observables WHERE job_id = ?1 AND realization = ?2 AND tap > ?3");
  set_cancel_requested = db.prepare("UPDATE jobs SET cancel_requested = 1 WHERE id = ?1");
  select_job_flags = db.prepare("SELECT status, cancel_requested FROM jobs WHERE id = ?1");
  select_counts = db.prepare(
      "SELECT 'job', status, count(*) FROM jobs GROUP BY status "
      "UNION ALL SELECT 'task', status, count(*) FROM tasks "
      "WHERE status IN ('queued', 'running') GROUP BY status "
      "UNION ALL SELECT 'taps', NULL, count(*) FROM taps");
  count_jobs = db.prepare("SELECT count(*) FROM jobs");
  count_jobs_by_status = db.prepare("SELECT count(*) FROM jobs WHERE status = ?1");
  select_jobs_of_owner = db.prepare(concat({"SELECT ", kJobColumns,
                                            " FROM jobs WHERE owner = ?1 AND (?2 IS NULL OR status = ?2) "
                                            "ORDER BY id DESC LIMIT ?3 OFFSET ?4"}));
  count_jobs_of_owner =
      db.prepare("SELECT count(*) FROM jobs WHERE owner = ?1 AND (?2 IS NULL OR status = ?2)");
  user_version = db.prepare("PRAGMA user_version");
  journal_mode = db.prepare("PRAGMA journal_mode");
  insert_sweep = db.prepare(
      "INSERT INTO sweeps (created_at, body, axes, prediction, owner) VALUES (?1, ?2, ?3, ?4, ?5)");
  insert_sweep_job =
      db.prepare("INSERT INTO sweep_jobs (sweep_id, position, job_id, point) VALUES (?1, ?2, ?3, ?4)");
  select_sweep = db.prepare(
      "SELECT s.id, s.created_at, s.body, s.axes, s.prediction, j.job_id, j.point, s.owner FROM sweeps AS s "
      "LEFT JOIN sweep_jobs AS j ON j.sweep_id = s.id WHERE s.id = ?1 ORDER BY j.position");
  select_sweeps = db.prepare(
      "SELECT id, created_at, body, axes, prediction FROM sweeps ORDER BY id DESC LIMIT ?1 OFFSET ?2");
  count_sweeps = db.prepare("SELECT count(*) FROM sweeps");
}

}  // namespace sqlite

using detail::is_end_status;
using detail::is_status;
using detail::job_name;
using detail::require_finite;
using detail::require_no_infinity;
using detail::require_observable_key;
using detail::to_int;
using sqlite::read_job;
using sqlite::read_tap;

std::int64_t SqliteStore::create_job(const NewJob& job) {
  Transaction tx(db_);
  const std::int64_t id = insert_job(job);
  tx.commit();
  return id;
}

std::optional<std::int64_t> SqliteStore::create_job_if_room(const NewJob& job, std::int64_t max_queued,
                                                      Created* created) {
  Transaction tx(db_);
  if (count_jobs(std::string_view("queued")) >= max_queued) return std::nullopt;
  const std::int64_t id = insert_job(job);
  if (created) {
    created->job = *this->job(id);
    created->tasks = tasks(id);
  }
  tx.commit();
  return id;
}

std::int64_t SqliteStore::insert_job(const NewJob& job) {
  if (job.realizations < 0 || job.taps < 0 || job.grains < 0)
    throw StoreError("create_job: realizations, taps and grains must be >= 0");
  j_->insert_job.bind(1, now())
      .bind(2, job.scene_given)
      .bind(3, job.scene_resolved)
      .bind(4, std::to_string(job.seed))
      .bind(5, job.realizations)
      .bind(6, job.taps)
      .bind(7, job.grains)
      .bind(8, job.prediction)
      .bind(9, job.owner)
      .run();
  const std::int64_t id = db_.last_insert_rowid();
  for (int r = 0; r < job.realizations; ++r) q_->insert_task.bind(1, id).bind(2, r).run();
  return id;
}

void SqliteStore::mark_running(std::int64_t job) {
  Transaction tx(db_);
  const double t = now();
  j_->mark_running.bind(1, job).bind(2, t).run();
  if (db_.changes() == 0) require_job_for_update(job, "mark_running", "'queued'");
  q_->start_job_tasks.bind(1, job).bind(2, t).run();
  tx.commit();
}

void SqliteStore::finish_job(std::int64_t job, std::string_view status,
                       const std::optional<std::string>& error) {
  if (!is_end_status(status))
    throw StoreError("finish_job: status '" + std::string(status) +
                     "' is not one of done, failed, cancelled");
  Transaction tx(db_);
  if (!end_job(job, status, error, now()))
    require_job_for_update(job, "finish_job", status == "done" ? "'running'" : "'queued' or 'running'");
  tx.commit();
}

void SqliteStore::add_cost(std::int64_t job, std::int64_t steps, std::int64_t particle_steps,
                     double wall_seconds) {
  require_finite(wall_seconds, "add_cost", "wall_seconds");
  if (steps < 0 || particle_steps < 0 || wall_seconds < 0)
    throw StoreError("add_cost: steps, particle_steps and wall_seconds must be >= 0");
  Transaction tx(db_);
  j_->add_cost.bind(1, job).bind(2, steps).bind(3, particle_steps).bind(4, wall_seconds).run();
  if (db_.changes() == 0) throw StoreError("add_cost: no " + job_name(job));
  tx.commit();
}

void SqliteStore::append_tap(std::int64_t job, const engine::TapRecord& rec,
                       std::span<const engine::Vec3> positions,
                       std::span<const ObservableInput> observables) {
  detail::require_tap(rec, positions, observables, "append_tap");
  const std::vector<std::byte> data = encode_points(positions);

  Transaction tx(db_);
  insert_tap_rows(job, rec, data, "append_tap");
  for (const ObservableInput& o : observables)
    insert_observable_rows(job, rec.realization, rec.tap, o.name, o.json, o.per_grain, "append_tap");
  q_->bump_taps_done.bind(1, job).bind(2, rec.realization).bind(3, rec.tap).run();
  tx.commit();  // on any throw above, tx's destructor rolls back the taps row too
}

void SqliteStore::put_floor(std::int64_t job, int realization, std::span<const engine::Vec3> floor) {
  require_finite(floor, "put_floor", "floor");
  if (realization < 0) throw StoreError("put_floor: realization must be >= 0");
  const std::vector<std::byte> data = encode_points(floor);

  Transaction tx(db_);
  try {
    j_->insert_floor.bind(1, job).bind(2, realization).bind(3, data).run();
  } catch (const StoreError& e) {
    if (e.code() == SQLITE_CONSTRAINT_PRIMARYKEY)
      throw StoreError("put_floor: the floor of " + job_name(job) + " realization " +
                           std::to_string(realization) + " is already stored",
                       e.code());
    if (e.code() == SQLITE_CONSTRAINT_FOREIGNKEY)
      throw StoreError("put_floor: no " + job_name(job), e.code());
    throw;
  }
  tx.commit();
}

void SqliteStore::put_observable(std::int64_t job, int realization, int tap, std::string_view name,
                           std::string_view json, std::span<const double> per_grain) {
  require_observable_key(realization, tap, name, "put_observable");
  require_no_infinity(per_grain, "put_observable", name);
  Transaction tx(db_);
  insert_observable_rows(job, realization, tap, name, json, per_grain, "put_observable");
  tx.commit();
}

std::vector<ObservableRow> SqliteStore::observables(std::int64_t job, std::optional<int> realization,
                                              std::optional<std::string> name,
                                              std::optional<int> tap) const {
  StatementReset reset(j_->select_observables);
  j_->select_observables.bind(1, job).bind(2, realization).bind(3, name).bind(4, tap);
  std::vector<ObservableRow> rows;
  while (j_->select_observables.step()) {
    ObservableRow row;
    row.realization = to_int(j_->select_observables.column_int64(0), "realization");
    row.tap = to_int(j_->select_observables.column_int64(1), "tap");
    row.name = j_->select_observables.column_text(2);
    row.json = j_->select_observables.column_text(3);
    rows.push_back(std::move(row));
  }
  return rows;
}

std::optional<std::vector<double>> SqliteStore::observable_grains(std::int64_t job, int realization,
                                                            int tap, std::string_view name) const {
  StatementReset reset(j_->select_observable_grains);
  j_->select_observable_grains.bind(1, job).bind(2, realization).bind(3, tap).bind(4, name);
  if (!j_->select_observable_grains.step()) return std::nullopt;
  return decode_doubles(j_->select_observable_grains.column_blob(0));
}

std::vector<ObservableKey> SqliteStore::observable_index(std::int64_t job) const {
  StatementReset reset(j_->select_observable_index);
  j_->select_observable_index.bind(1, job);
  std::vector<ObservableKey> keys;
  while (j_->select_observable_index.step()) {
    ObservableKey k;
    k.name = j_->select_observable_index.column_text(0);
    k.realization = to_int(j_->select_observable_index.column_int64(1), "realization");
    k.tap = to_int(j_->select_observable_index.column_int64(2), "tap");
    k.per_grain = j_->select_observable_index.column_int64(3) != 0;
    keys.push_back(std::move(k));
  }
  return keys;
}

std::optional<JobRow> SqliteStore::job(std::int64_t id) const {
  StatementReset reset(j_->select_job);
  j_->select_job.bind(1, id);
  if (!j_->select_job.step()) return std::nullopt;
  return read_job(j_->select_job);
}

std::vector<JobRow> SqliteStore::jobs(std::optional<std::string_view> status, int limit, int offset,
                                      std::optional<std::string_view> owner) const {
  if (limit < 0 || offset < 0) throw StoreError("jobs: limit and offset must be >= 0");
  if (status && !is_status(*status))
    throw StoreError("jobs: unknown status '" + std::string(*status) + "'");
  Statement& s = owner ? j_->select_jobs_of_owner : status ? j_->select_jobs_by_status : j_->select_jobs;
  StatementReset reset(s);
  int next = 1;
  if (owner) {
    s.bind(next++, *owner);
    if (status) s.bind(next++, *status);
    else s.bind(next++, nullptr);
  } else if (status) {
    s.bind(next++, *status);
  }
  s.bind(next++, limit);
  s.bind(next, offset);
  std::vector<JobRow> rows;
  while (s.step()) rows.push_back(read_job(s));
  return rows;
}

std::vector<engine::TapRecord> SqliteStore::taps(std::int64_t job, std::optional<int> realization,
                                           std::optional<int> from_tap,
                                           std::optional<int> to_tap) const {
  Statement& s = realization ? j_->select_taps_of_realization : j_->select_taps;
  StatementReset reset(s);
  int next = 1;
  s.bind(next++, job);
  if (realization) s.bind(next++, *realization);
  s.bind(next++, from_tap ? std::int64_t{*from_tap} : std::numeric_limits<std::int64_t>::min());
  s.bind(next, to_tap ? std::int64_t{*to_tap} : std::numeric_limits<std::int64_t>::max());
  std::vector<engine::TapRecord> records;
  while (s.step()) records.push_back(read_tap(s));
  return records;
}

std::optional<std::vector<engine::Vec3>> SqliteStore::positions(std::int64_t job, int realization,
                                                          int tap) const {
  StatementReset reset(j_->select_positions);
  j_->select_positions.bind(1, job).bind(2, realization).bind(3, tap);
  if (!j_->select_positions.step()) return std::nullopt;
  return decode_points(j_->select_positions.column_blob(0));
}

std::optional<std::vector<engine::Vec3>> SqliteStore::floor(std::int64_t job, int realization) const {
  StatementReset reset(j_->select_floor);
  j_->select_floor.bind(1, job).bind(2, realization);
  if (!j_->select_floor.step()) return std::nullopt;
  return decode_points(j_->select_floor.column_blob(0));
}

std::vector<TapCost> SqliteStore::recent_tap_costs(std::string_view worker_prefix,
                                             std::optional<int> grains, int limit,
                                             std::optional<int> threads) const {
  if (worker_prefix.empty()) throw StoreError("recent_tap_costs: the worker prefix must not be empty");
  if (limit < 0) throw StoreError("recent_tap_costs: limit must be >= 0");
  StatementReset reset(j_->select_recent_tap_costs);
  if (threads && *threads < 1) throw StoreError("recent_tap_costs: threads must be >= 1");
  j_->select_recent_tap_costs.bind(1, worker_prefix).bind(2, grains).bind(3, limit).bind(4, threads);
  std::vector<TapCost> out;
  while (j_->select_recent_tap_costs.step()) {
    const Statement& q = j_->select_recent_tap_costs;
    TapCost c;
    c.job = q.column_int64(0);
    c.grains = to_int(q.column_int64(1), "grains");
    c.realization = to_int(q.column_int64(2), "realization");
    c.tap = to_int(q.column_int64(3), "tap");
    c.pulse_steps = q.column_int64(4);
    c.settle_steps = q.column_int64(5);
    c.settle_time = q.column_double(6);
    c.wall_seconds = q.column_double(7);
    c.threads = q.column_is_null(8) ? 0 : to_int(q.column_int64(8), "threads");
    out.push_back(c);
  }
  return out;
}

Counts SqliteStore::counts() const {
  Counts c;
  for (const char* status : {"queued", "running", "done", "failed", "cancelled"})
    c.jobs_by_status[status] = 0;
  StatementReset reset(j_->select_counts);
  while (j_->select_counts.step()) {
    const std::string kind = j_->select_counts.column_text(0);
    const std::int64_t n = j_->select_counts.column_int64(2);
    if (kind == "job") {
      c.jobs_by_status[j_->select_counts.column_text(1)] = n;
    } else if (kind == "task") {
      (j_->select_counts.column_text(1) == "queued" ? c.queued_tasks : c.running_tasks) = n;
    } else {
      c.taps_recorded = n;
    }
  }
  return c;
}

std::int64_t SqliteStore::count_jobs(std::optional<std::string_view> status,
                                     std::optional<std::string_view> owner) const {
  if (status && !is_status(*status))
    throw StoreError("count_jobs: unknown status '" + std::string(*status) + "'");
  Statement& s = owner ? j_->count_jobs_of_owner : status ? j_->count_jobs_by_status : j_->count_jobs;
  StatementReset reset(s);
  if (owner) {
    s.bind(1, *owner);
    if (status) s.bind(2, *status);
    else s.bind(2, nullptr);
  } else if (status) {
    s.bind(1, *status);
  }
  if (!s.step()) throw StoreError("count_jobs returned no row");
  return s.column_int64(0);
}

}  // namespace taplab::store
