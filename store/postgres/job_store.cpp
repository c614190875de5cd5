// The PostgreSQL store's JobStore: jobs, sweeps, taps, positions, floors and observables.
#include <limits>
#include <utility>

#include "store/checks.hpp"
#include "store/codec.hpp"
#include "store/postgres/internal.hpp"

namespace taplab::store {

using detail::is_end_status;
using detail::is_status;
using detail::job_name;
using detail::require_finite;
using detail::require_no_infinity;
using detail::require_observable_key;
using postgres::f8;
using postgres::i32;
using postgres::i64;
using postgres::opt;
using postgres::opt_str;
using postgres::str;
using postgres::text;

namespace {

// Serializes the count of queued jobs and the inserts that depend on it (create_*_if_room)
// between every connection: READ COMMITTED alone would let two callers both count, then insert.
constexpr std::int64_t kQueueRoomLock = 0x7461706c61620002;  // "taplab" 2

// Text ordered as SQLite orders it (byte by byte), whatever the database's collation.
constexpr const char* kByName = "name COLLATE \"C\"";

}  // namespace

std::int64_t PgStore::count_queued(Tx& tx) const {
  return i64(tx.exec("SELECT count(*) FROM jobs WHERE status = 'queued'")[0][0]);
}

std::int64_t PgStore::insert_job(Tx& tx, const NewJob& job, double now) {
  if (job.realizations < 0 || job.taps < 0 || job.grains < 0)
    throw StoreError("create_job: realizations, taps and grains must be >= 0");
  std::int64_t id = 0;
  try {
    id = i64(tx.exec_params1(
        "INSERT INTO jobs (created_at, status, scene_given, scene_resolved, seed, realizations, "
        "taps, grains, prediction, owner) VALUES ($1::float8, 'queued', $2, $3, $4, $5, $6, $7, "
        "$8::json, $9) RETURNING id",
        f8(now), job.scene_given, job.scene_resolved, std::to_string(job.seed), job.realizations,
        job.taps, job.grains, opt(job.prediction), opt(job.owner))[0]);
  } catch (const pqxx::sql_error& e) {
    if (e.sqlstate() == postgres::kInvalidText)
      throw StoreError("create_job: the prediction is not valid JSON",
                       postgres::state_code(e.sqlstate()));
    throw;
  }
  if (job.realizations > 0)
    tx.exec_params(
        "INSERT INTO tasks (job_id, realization, status, taps_done) "
        "SELECT $1, r, 'queued', -1 FROM generate_series(0, $2 - 1) AS r",
        id, job.realizations);
  return id;
}

std::int64_t PgStore::create_job(const NewJob& job) {
  return write("create_job", [&](Tx& tx) {
    tx.exec_params("SELECT pg_advisory_xact_lock($1)", kQueueRoomLock);
    return insert_job(tx, job, now(tx));
  });
}

std::optional<std::int64_t> PgStore::create_job_if_room(const NewJob& job, std::int64_t max_queued,
                                                        Created* created) {
  return write("create_job", [&](Tx& tx) -> std::optional<std::int64_t> {
    tx.exec_params("SELECT pg_advisory_xact_lock($1)", kQueueRoomLock);
    if (count_queued(tx) >= max_queued) return std::nullopt;
    const std::int64_t id = insert_job(tx, job, now(tx));
    if (created) {
      created->job = *read_job_row(tx, id);
      created->tasks = read_tasks(tx, id);
    }
    return id;
  });
}

std::optional<std::int64_t> PgStore::create_sweep_if_room(const NewSweep& sweep,
                                                          std::int64_t max_queued) {
  detail::require_sweep(sweep);
  return write("create_sweep", [&](Tx& tx) -> std::optional<std::int64_t> {
    tx.exec_params("SELECT pg_advisory_xact_lock($1)", kQueueRoomLock);
    if (count_queued(tx) + static_cast<std::int64_t>(sweep.jobs.size()) > max_queued)
      return std::nullopt;
    const double t = now(tx);
    const std::int64_t id = i64(tx.exec_params1(
        "INSERT INTO sweeps (created_at, body, axes, prediction, owner) "
        "VALUES ($1::float8, $2::json, $3::json, $4::json, $5) RETURNING id",
        f8(t), sweep.body, sweep.axes, opt(sweep.prediction), opt(sweep.owner))[0]);
    for (std::size_t k = 0; k < sweep.jobs.size(); ++k) {
      const std::int64_t job = insert_job(tx, sweep.jobs[k], t);
      tx.exec_params(
          "INSERT INTO sweep_jobs (sweep_id, position, job_id, point) VALUES ($1, $2, $3, $4::json)",
          id, static_cast<std::int64_t>(k), job, sweep.points[k]);
    }
    return id;
  });
}

std::optional<SweepRow> PgStore::sweep(std::int64_t id) const {
  return read("sweep", [&](Tx& tx) -> std::optional<SweepRow> {
    const pqxx::result r = tx.exec_params(
        "SELECT s.id, s.created_at, s.body, s.axes, s.prediction, j.job_id, j.point, s.owner "
        "FROM sweeps AS s LEFT JOIN sweep_jobs AS j ON j.sweep_id = s.id WHERE s.id = $1 "
        "ORDER BY j.position",
        id);
    if (r.empty()) return std::nullopt;
    SweepRow row;
    row.id = i64(r[0][0]);
    row.created_at = f8(r[0][1]);
    row.body = str(r[0][2]);
    row.axes = str(r[0][3]);
    row.prediction = opt_str(r[0][4]);
    row.owner = opt_str(r[0][7]);
    for (const auto& c : r) {
      if (c[5].is_null()) break;
      row.jobs.push_back(i64(c[5]));
      row.points.push_back(str(c[6]));
    }
    return row;
  });
}

std::vector<SweepRow> PgStore::sweeps(int limit, int offset) const {
  if (limit < 0 || offset < 0) throw StoreError("sweeps: limit and offset must be >= 0");
  const std::vector<std::int64_t> ids = read("sweeps", [&](Tx& tx) {
    std::vector<std::int64_t> out;
    for (const auto& r : tx.exec_params("SELECT id FROM sweeps ORDER BY id DESC LIMIT $1 OFFSET $2",
                                        limit, offset))
      out.push_back(i64(r[0]));
    return out;
  });
  std::vector<SweepRow> out;
  for (const std::int64_t id : ids)
    if (auto row = sweep(id)) out.push_back(std::move(*row));
  return out;
}

std::int64_t PgStore::count_sweeps() const {
  return read("count_sweeps",
              [&](Tx& tx) { return i64(tx.exec("SELECT count(*) FROM sweeps")[0][0]); });
}

void PgStore::mark_running(std::int64_t job) {
  write("mark_running", [&](Tx& tx) {
    lock_job(tx, job);
    const double t = now(tx);
    const pqxx::result r = tx.exec_params(
        "UPDATE jobs SET status = 'running', started_at = $2::float8 "
        "WHERE id = $1 AND status = 'queued'",
        job, f8(t));
    if (r.affected_rows() == 0) throw_job_not_updated(tx, job, "mark_running", "'queued'");
    tx.exec_params(
        "UPDATE tasks SET status = 'running', worker = NULL, lease_until = NULL, "
        "attempts = attempts + 1, started_at = coalesce(started_at, $2::float8) "
        "WHERE job_id = $1 AND status = 'queued'",
        job, f8(t));
  });
}

void PgStore::finish_job(std::int64_t job, std::string_view status,
                         const std::optional<std::string>& error) {
  if (!is_end_status(status))
    throw StoreError("finish_job: status '" + std::string(status) +
                     "' is not one of done, failed, cancelled");
  write("finish_job", [&](Tx& tx) {
    lock_job(tx, job);
    if (!end_job(tx, job, status, error, now(tx)))
      throw_job_not_updated(tx, job, "finish_job",
                            status == "done" ? "'running'" : "'queued' or 'running'");
  });
}

void PgStore::add_cost(std::int64_t job, std::int64_t steps, std::int64_t particle_steps,
                       double wall_seconds) {
  require_finite(wall_seconds, "add_cost", "wall_seconds");
  if (steps < 0 || particle_steps < 0 || wall_seconds < 0)
    throw StoreError("add_cost: steps, particle_steps and wall_seconds must be >= 0");
  write("add_cost", [&](Tx& tx) {
    const pqxx::result r = tx.exec_params(
        "UPDATE jobs SET steps = steps + $2, particle_steps = particle_steps + $3, "
        "wall_seconds = wall_seconds + $4::float8 WHERE id = $1",
        job, steps, particle_steps, f8(wall_seconds));
    if (r.affected_rows() == 0) throw StoreError("add_cost: no " + job_name(job));
  });
}

void PgStore::append_tap(std::int64_t job, const engine::TapRecord& rec,
                         std::span<const engine::Vec3> positions,
                         std::span<const ObservableInput> observables) {
  detail::require_tap(rec, positions, observables, "append_tap");
  const std::vector<std::byte> data = encode_points(positions);
  write("append_tap", [&](Tx& tx) {
    insert_tap_rows(tx, job, rec, data, "append_tap");
    for (const ObservableInput& o : observables)
      insert_observable_rows(tx, job, rec.realization, rec.tap, o.name, o.json, o.per_grain,
                             "append_tap");
    tx.exec_params(
        "UPDATE tasks SET taps_done = greatest(taps_done, $3) WHERE job_id = $1 AND realization = $2",
        job, rec.realization, rec.tap);
  });
}

void PgStore::put_floor(std::int64_t job, int realization, std::span<const engine::Vec3> floor) {
  require_finite(floor, "put_floor", "floor");
  if (realization < 0) throw StoreError("put_floor: realization must be >= 0");
  const std::vector<std::byte> data = encode_points(floor);
  write("put_floor", [&](Tx& tx) {
    try {
      tx.exec_params("INSERT INTO floors (job_id, realization, data) VALUES ($1, $2, $3)", job,
                     realization, postgres::bytes(data));
    } catch (const pqxx::unique_violation& e) {
      throw StoreError("put_floor: the floor of " + job_name(job) + " realization " +
                           std::to_string(realization) + " is already stored",
                       postgres::state_code(e.sqlstate()));
    } catch (const pqxx::foreign_key_violation& e) {
      throw StoreError("put_floor: no " + job_name(job), postgres::state_code(e.sqlstate()));
    }
  });
}

void PgStore::put_observable(std::int64_t job, int realization, int tap, std::string_view name,
                             std::string_view json, std::span<const double> per_grain) {
  require_observable_key(realization, tap, name, "put_observable");
  require_no_infinity(per_grain, "put_observable", name);
  write("put_observable", [&](Tx& tx) {
    insert_observable_rows(tx, job, realization, tap, name, json, per_grain, "put_observable");
  });
}

std::vector<ObservableRow> PgStore::observables(std::int64_t job, std::optional<int> realization,
                                                std::optional<std::string> name,
                                                std::optional<int> tap) const {
  return read("observables", [&](Tx& tx) {
    const auto r_text = text(realization);
    const auto t_text = text(tap);
    std::vector<ObservableRow> rows;
    for (const auto& r : tx.exec_params(
             std::string("SELECT realization, tap, name, data FROM observables WHERE job_id = $1 "
                         "AND ($2::integer IS NULL OR realization = $2::integer) "
                         "AND ($3::text IS NULL OR name = $3::text) "
                         "AND ($4::integer IS NULL OR tap = $4::integer) ORDER BY ") +
                 kByName + ", tap, realization",
             job, opt(r_text), opt(name), opt(t_text))) {
      ObservableRow row;
      row.realization = i32(r[0], "realization");
      row.tap = i32(r[1], "tap");
      row.name = str(r[2]);
      row.json = str(r[3]);
      rows.push_back(std::move(row));
    }
    return rows;
  });
}

std::optional<std::vector<double>> PgStore::observable_grains(std::int64_t job, int realization,
                                                              int tap,
                                                              std::string_view name) const {
  return read("observable_grains", [&](Tx& tx) -> std::optional<std::vector<double>> {
    const pqxx::result r = tx.exec_params(
        "SELECT data FROM observable_grains "
        "WHERE job_id = $1 AND realization = $2 AND tap = $3 AND name = $4",
        job, realization, tap, std::string(name));
    if (r.empty()) return std::nullopt;
    return decode_doubles(postgres::blob(r[0][0]));
  });
}

std::vector<ObservableKey> PgStore::observable_index(std::int64_t job) const {
  return read("observable_index", [&](Tx& tx) {
    std::vector<ObservableKey> keys;
    for (const auto& r : tx.exec_params(
             "SELECT o.name, o.realization, o.tap, EXISTS (SELECT 1 FROM observable_grains AS g "
             "WHERE g.job_id = o.job_id AND g.realization = o.realization AND g.tap = o.tap "
             "AND g.name = o.name) FROM observables AS o WHERE o.job_id = $1 "
             "ORDER BY o.name COLLATE \"C\", o.tap, o.realization",
             job)) {
      ObservableKey k;
      k.name = str(r[0]);
      k.realization = i32(r[1], "realization");
      k.tap = i32(r[2], "tap");
      k.per_grain = postgres::boolean(r[3]);
      keys.push_back(std::move(k));
    }
    return keys;
  });
}

std::optional<JobRow> PgStore::job(std::int64_t id) const {
  return read("job", [&](Tx& tx) { return read_job_row(tx, id); });
}

std::vector<JobRow> PgStore::jobs(std::optional<std::string_view> status, int limit, int offset,
                                  std::optional<std::string_view> owner) const {
  if (limit < 0 || offset < 0) throw StoreError("jobs: limit and offset must be >= 0");
  if (status && !is_status(*status))
    throw StoreError("jobs: unknown status '" + std::string(*status) + "'");
  return read("jobs", [&](Tx& tx) {
    std::vector<JobRow> rows;
    for (const auto& r : tx.exec_params(
             "SELECT " + std::string(kJobColumns) +
                 " FROM jobs WHERE ($1::text IS NULL OR status = $1::text) "
                 "AND ($2::text IS NULL OR owner = $2::text) ORDER BY id DESC LIMIT $3 OFFSET $4",
             opt(text(status)), opt(text(owner)), limit, offset))
      rows.push_back(postgres::read_job(r));
    return rows;
  });
}

std::vector<engine::TapRecord> PgStore::taps(std::int64_t job, std::optional<int> realization,
                                             std::optional<int> from_tap,
                                             std::optional<int> to_tap) const {
  const std::int64_t from = from_tap ? *from_tap : std::numeric_limits<std::int64_t>::min();
  const std::int64_t to = to_tap ? *to_tap : std::numeric_limits<std::int64_t>::max();
  return read("taps", [&](Tx& tx) {
    std::vector<engine::TapRecord> records;
    for (const auto& r : tx.exec_params(
             "SELECT " + std::string(kTapColumns) +
                 " FROM taps WHERE job_id = $1 AND ($2::integer IS NULL OR realization = "
                 "$2::integer) AND tap BETWEEN $3::bigint AND $4::bigint ORDER BY realization, tap",
             job, opt(text(realization)),
             from, to))
      records.push_back(postgres::read_tap(r));
    return records;
  });
}

std::optional<std::vector<engine::Vec3>> PgStore::positions(std::int64_t job, int realization,
                                                            int tap) const {
  return read("positions", [&](Tx& tx) -> std::optional<std::vector<engine::Vec3>> {
    const pqxx::result r = tx.exec_params(
        "SELECT data FROM positions WHERE job_id = $1 AND realization = $2 AND tap = $3", job,
        realization, tap);
    if (r.empty()) return std::nullopt;
    return decode_points(postgres::blob(r[0][0]));
  });
}

std::optional<std::vector<engine::Vec3>> PgStore::floor(std::int64_t job, int realization) const {
  return read("floor", [&](Tx& tx) -> std::optional<std::vector<engine::Vec3>> {
    const pqxx::result r = tx.exec_params(
        "SELECT data FROM floors WHERE job_id = $1 AND realization = $2", job, realization);
    if (r.empty()) return std::nullopt;
    return decode_points(postgres::blob(r[0][0]));
  });
}

std::vector<TapCost> PgStore::recent_tap_costs(std::string_view worker_prefix,
                                               std::optional<int> grains, int limit,
                                               std::optional<int> threads) const {
  if (worker_prefix.empty())
    throw StoreError("recent_tap_costs: the worker prefix must not be empty");
  if (limit < 0) throw StoreError("recent_tap_costs: limit must be >= 0");
  if (threads && *threads < 1) throw StoreError("recent_tap_costs: threads must be >= 1");
  return read("recent_tap_costs", [&](Tx& tx) {
    std::vector<TapCost> out;
    const auto g = text(grains);
    const auto th = text(threads);
    for (const auto& q : tx.exec_params(
             "SELECT t.job_id, j.grains, t.realization, t.tap, t.pulse_steps, t.settle_steps, "
             "t.settle_time, t.wall_seconds, t.threads FROM taps t "
             "JOIN tasks k ON k.job_id = t.job_id AND k.realization = t.realization "
             "JOIN jobs j ON j.id = t.job_id "
             "WHERE left(k.worker, length($1::text)) = $1::text "
             "AND ($2::integer IS NULL OR j.grains = $2::integer) "
             "AND ($4::integer IS NULL OR t.threads = $4::integer) "
             "ORDER BY t.job_id DESC, t.tap DESC, t.realization LIMIT $3",
             std::string(worker_prefix), opt(g), limit, opt(th))) {
      TapCost c;
      c.job = i64(q[0]);
      c.grains = i32(q[1], "grains");
      c.realization = i32(q[2], "realization");
      c.tap = i32(q[3], "tap");
      c.pulse_steps = i64(q[4]);
      c.settle_steps = i64(q[5]);
      c.settle_time = f8(q[6]);
      c.wall_seconds = f8(q[7]);
      c.threads = q[8].is_null() ? 0 : i32(q[8], "threads");
      out.push_back(c);
    }
    return out;
  });
}

Counts PgStore::counts() const {
  return read("counts", [&](Tx& tx) {
    Counts c;
    for (const char* status : {"queued", "running", "done", "failed", "cancelled"})
      c.jobs_by_status[status] = 0;
    for (const auto& r : tx.exec(
             "SELECT 'job', status, count(*) FROM jobs GROUP BY status "
             "UNION ALL SELECT 'task', status, count(*) FROM tasks "
             "WHERE status IN ('queued', 'running') GROUP BY status "
             "UNION ALL SELECT 'taps', NULL::text, count(*) FROM taps")) {
      const std::string kind = str(r[0]);
      const std::int64_t n = i64(r[2]);
      if (kind == "job") c.jobs_by_status[str(r[1])] = n;
      else if (kind == "task") (str(r[1]) == "queued" ? c.queued_tasks : c.running_tasks) = n;
      else c.taps_recorded = n;
    }
    return c;
  });
}

std::int64_t PgStore::count_jobs(std::optional<std::string_view> status,
                                 std::optional<std::string_view> owner) const {
  if (status && !is_status(*status))
    throw StoreError("count_jobs: unknown status '" + std::string(*status) + "'");
  return read("count_jobs", [&](Tx& tx) {
    return i64(tx.exec_params1("SELECT count(*) FROM jobs WHERE ($1::text IS NULL OR status = "
                               "$1::text) AND ($2::text IS NULL OR owner = $2::text)",
                               opt(text(status)), opt(text(owner)))[0]);
  });
}

}  // namespace taplab::store
