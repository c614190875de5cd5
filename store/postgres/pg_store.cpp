// The PostgreSQL store: connecting, the clock, and what the job store and the task queue share --
// the job lock, the derivation of a job's status from its tasks', the tap and observable rows
// both append paths write. The two interfaces' methods are in job_store.cpp and task_queue.cpp.
#include "store/postgres/pg_store.hpp"

#include <tuple>
#include <utility>

#include "store/checks.hpp"
#include "store/codec.hpp"
#include "store/postgres/internal.hpp"
#include "store/postgres/migrations.hpp"

namespace taplab::store {

using detail::is_end_status;
using detail::job_name;
using detail::task_name;
using postgres::f8;
using postgres::i64;
using postgres::i32;
using postgres::opt;
using postgres::opt_str;
using postgres::str;

PgStore::PgStore(const std::string& url) {
  const std::string where = postgres::redacted(url);
  try {
    c_ = std::make_unique<postgres::Connection>(url);
  } catch (const std::exception& e) {
    std::string msg = e.what();
    while (!msg.empty() && (msg.back() == '\n' || msg.back() == ' ')) msg.pop_back();
    throw StoreError("cannot connect to PostgreSQL at '" + where + "': " + msg,
                     postgres::kConnectionCode);
  }
  try {
    // A transaction of this store never waits between its statements (nothing is computed inside
    // one), so one idle for seconds belongs to a process that was stopped or lost mid-transaction:
    // the server ends it, and with it the row locks that would keep its task from being claimed
    // (FOR UPDATE SKIP LOCKED skips locked rows) after its lease runs out. libpqxx restores the
    // variables it set when it reconnects.
    c_->conn.set_variable("idle_in_transaction_session_timeout", "10000");  // [ms]
    c_->conn.set_variable("application_name", "taplab");
    postgres::migrate(c_->conn, where);
  } catch (const StoreError&) {
    throw;
  } catch (...) {
    postgres::rethrow_as_store_error("opening '" + where + "'");
  }
}

PgStore::~PgStore() = default;

void PgStore::set_clock_for_tests(std::function<double()> clock) { clock_ = std::move(clock); }

double PgStore::now(Tx& tx) const {
  if (clock_) return clock_();
  return f8(tx.exec("SELECT extract(epoch FROM clock_timestamp())::float8")[0][0]);
}

int PgStore::schema_version() const {
  return read("schema_version", [&](Tx& tx) { return postgres::read_version(tx); });
}

// The job's row locked for this transaction (FOR NO KEY UPDATE: tap rows inserted by other
// transactions, whose foreign keys take KEY SHARE locks, are not blocked); its status, or nullopt
// for no such job. Taken first by every transaction that changes the status of a job's tasks, so
// that those transactions serialize per job and each sees the tasks as the one before left them.
std::optional<std::string> PgStore::lock_job(Tx& tx, std::int64_t job) const {
  const pqxx::result r =
      tx.exec_params("SELECT status FROM jobs WHERE id = $1 FOR NO KEY UPDATE", job);
  if (r.empty()) return std::nullopt;
  return str(r[0][0]);
}

void PgStore::throw_job_not_updated(Tx& tx, std::int64_t job, std::string_view doing,
                                    std::string_view expected_status) const {
  const pqxx::result r = tx.exec_params("SELECT status FROM jobs WHERE id = $1", job);
  if (r.empty()) throw StoreError(std::string(doing) + ": no " + job_name(job));
  throw StoreError(std::string(doing) + ": " + job_name(job) + " is '" + str(r[0][0]) +
                   "', must be " + std::string(expected_status));
}

void PgStore::throw_not_held(Tx& tx, std::int64_t job, int realization, std::string_view worker,
                             std::string_view doing) const {
  const pqxx::result r = tx.exec_params(
      "SELECT status, worker FROM tasks WHERE job_id = $1 AND realization = $2", job, realization);
  std::optional<detail::TaskHolder> task;
  if (!r.empty()) task = detail::TaskHolder{str(r[0][0]), opt_str(r[0][1])};
  detail::throw_not_held(job, realization, worker, doing, task);
}

// Ends a queued or running job (false if it is neither): the job row, its unfinished tasks (same
// status; the error too unless done) and its checkpoints. Inside the caller's transaction.
bool PgStore::end_job(Tx& tx, std::int64_t job, std::string_view status,
                      const std::optional<std::string>& error, double now) {
  const std::string s(status);
  const pqxx::result r = tx.exec_params(
      "UPDATE jobs SET status = $2, finished_at = $3::float8, error = $4 WHERE id = $1 AND "
      "(status = 'running' OR (status = 'queued' AND $2 <> 'done'))",
      job, s, f8(now), opt(error));
  if (r.affected_rows() == 0) return false;
  const std::optional<std::string> task_error = s == "done" ? std::nullopt : error;
  tx.exec_params(
      "UPDATE tasks SET status = $2, finished_at = $3::float8, error = $4, lease_until = NULL "
      "WHERE job_id = $1 AND status IN ('queued', 'running')",
      job, s, f8(now), opt(task_error));
  tx.exec_params("DELETE FROM checkpoints WHERE job_id = $1", job);
  return true;
}

// The job's status from its tasks', after a task ended. Inside the caller's transaction, which
// holds the job's lock (lock_job).
std::string PgStore::derive_job(Tx& tx, std::int64_t job, double now) {
  const pqxx::result j = tx.exec_params("SELECT status FROM jobs WHERE id = $1", job);
  if (j.empty()) throw StoreError("no " + job_name(job));
  const std::string status = str(j[0][0]);
  if (is_end_status(status)) return status;

  const pqxx::row s = tx.exec_params1(
      "SELECT count(*), count(*) FILTER (WHERE status IN ('queued', 'running')), "
      "count(*) FILTER (WHERE status = 'done'), count(*) FILTER (WHERE status = 'failed') "
      "FROM tasks WHERE job_id = $1",
      job);
  const std::int64_t total = i64(s[0]), unfinished = i64(s[1]), done = i64(s[2]),
                     failed = i64(s[3]);

  std::string end;
  std::optional<std::string> error;
  if (failed > 0) {
    const pqxx::row f = tx.exec_params1(
        "SELECT realization, error FROM tasks WHERE job_id = $1 AND status = 'failed' "
        "ORDER BY realization LIMIT 1",
        job);
    const int realization = i32(f[0], "realization");
    // The other unfinished tasks stop: their workers' next write throws LeaseLost.
    tx.exec_params(
        "UPDATE tasks SET status = 'cancelled', finished_at = $2::float8, error = $3, "
        "lease_until = NULL WHERE job_id = $1 AND status IN ('queued', 'running')",
        job, f8(now), detail::cancelled_by_failure(realization));
    end = "failed";
    error = detail::failed_job_error(realization, opt_str(f[1]));
  } else if (auto ended = detail::end_of_tasks(total, unfinished, done)) {
    std::tie(end, error) = *ended;
  } else {
    return status;
  }
  if (!end_job(tx, job, end, error, now))
    throw StoreError("cannot end " + job_name(job) + " as '" + end + "' from '" + status + "'");
  return end;
}

// The taps and positions rows of a tap, inside the caller's transaction.
void PgStore::insert_tap_rows(Tx& tx, std::int64_t job, const engine::TapRecord& rec,
                              std::span<const std::byte> data, std::string_view doing) {
  const std::string which = task_name(job, rec.realization) + " tap " + std::to_string(rec.tap);
  if (rec.threads < 1)
    throw StoreError(std::string(doing) + ": " + which + ": threads must be >= 1, got " +
                     std::to_string(rec.threads));
  try {
    tx.exec_params(
        "INSERT INTO taps (job_id, realization, tap, phi, slab_lo, slab_hi, pulse_steps, "
        "settle_steps, settle_time, kinetic_energy, rotational_energy, max_overlap, "
        "wall_seconds, threads, sink_steps, rattlers, sleeping, sleeping_at_rest) VALUES ($1, "
        "$2, $3, $4::float8, $5::float8, $6::float8, $7, $8, $9::float8, $10::float8, "
        "$11::float8, $12::float8, $13::float8, $14, $15::bigint, $16, $17::float8, $18)",
        job, rec.realization, rec.tap, f8(rec.phi), f8(rec.slab_lo), f8(rec.slab_hi),
        rec.pulse_steps, rec.settle_steps, f8(rec.settle_time), f8(rec.kinetic_energy),
        f8(rec.rotational_energy), f8(rec.max_overlap), f8(rec.wall_seconds), rec.threads,
        opt(postgres::text(rec.sink_steps >= 0 ? std::optional<std::int64_t>(rec.sink_steps)
                                               : std::nullopt)),
        rec.rattlers, f8(rec.sleeping), rec.sleeping_at_rest);
  } catch (const pqxx::unique_violation& e) {
    throw StoreError(std::string(doing) + ": " + which + " is already recorded",
                     postgres::state_code(e.sqlstate()));
  } catch (const pqxx::foreign_key_violation& e) {
    throw StoreError(std::string(doing) + ": no " + job_name(job),
                     postgres::state_code(e.sqlstate()));
  }
  try {
    tx.exec_params("INSERT INTO positions (job_id, realization, tap, data) VALUES ($1, $2, $3, $4)",
                   job, rec.realization, rec.tap, postgres::bytes(data));
  } catch (const pqxx::sql_error& e) {
    throw StoreError(std::string(doing) + ": positions of " + which + ": " + e.what(),
                     postgres::state_code(e.sqlstate()));
  }
}

// The observables and observable_grains rows of one result, inside the caller's transaction.
void PgStore::insert_observable_rows(Tx& tx, std::int64_t job, int realization, int tap,
                                     std::string_view name, std::string_view json,
                                     std::span<const double> per_grain, std::string_view doing) {
  const std::string which = "observable '" + std::string(name) + "' of " +
                            task_name(job, realization) + " tap " + std::to_string(tap);
  const std::string n(name);
  try {
    tx.exec_params(
        "INSERT INTO observables (job_id, realization, tap, name, data) "
        "VALUES ($1, $2, $3, $4, $5::json)",
        job, realization, tap, n, std::string(json));
  } catch (const pqxx::unique_violation& e) {
    throw StoreError(std::string(doing) + ": " + which + " is already stored",
                     postgres::state_code(e.sqlstate()));
  } catch (const pqxx::foreign_key_violation& e) {
    throw StoreError(std::string(doing) + ": " + which + ": that tap is not recorded",
                     postgres::state_code(e.sqlstate()));
  } catch (const pqxx::sql_error& e) {
    if (e.sqlstate() == postgres::kInvalidText || e.sqlstate() == postgres::kCheckViolation)
      throw StoreError(std::string(doing) + ": " + which + ": the data is not valid JSON",
                       postgres::state_code(e.sqlstate()));
    throw;
  }
  if (per_grain.empty()) return;
  const std::vector<std::byte> data = encode_doubles(per_grain);
  tx.exec_params(
      "INSERT INTO observable_grains (job_id, realization, tap, name, data) "
      "VALUES ($1, $2, $3, $4, $5)",
      job, realization, tap, n, postgres::bytes(data));
}

std::optional<JobRow> PgStore::read_job_row(Tx& tx, std::int64_t id) const {
  const pqxx::result r = tx.exec_params(
      "SELECT " + std::string(kJobColumns) + " FROM jobs WHERE id = $1", id);
  if (r.empty()) return std::nullopt;
  return postgres::read_job(r[0]);
}

std::vector<TaskRow> PgStore::read_tasks(Tx& tx, std::int64_t job) const {
  const pqxx::result r = tx.exec_params(
      "SELECT " + std::string(kTaskColumns) + " FROM tasks WHERE job_id = $1 ORDER BY realization",
      job);
  std::vector<TaskRow> rows;
  for (const auto& row : r) rows.push_back(postgres::read_task(row));
  return rows;
}

}  // namespace taplab::store
