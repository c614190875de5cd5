// The PostgreSQL store's TaskQueue: claims under a lease (FOR UPDATE SKIP LOCKED), heartbeats,
// checkpoints, the end of a task.
#include <utility>

#include "store/checks.hpp"
#include "store/codec.hpp"
#include "store/postgres/internal.hpp"

namespace taplab::store {

using detail::is_end_status;
using detail::job_name;
using detail::require_finite;
using detail::require_lease;
using detail::require_no_infinity;
using detail::require_observable_key;
using detail::require_worker;
using postgres::f8;
using postgres::i32;
using postgres::i64;
using postgres::opt;

std::optional<Claim> PgStore::claim_task(std::string_view worker, double lease_seconds) {
  require_worker(worker, "claim_task");
  require_lease(lease_seconds, "claim_task");
  const std::string w(worker);
  return write("claim_task", [&](Tx& tx) -> std::optional<Claim> {
    const double t = now(tx);

    // A cancel_requested job never hands out its tasks again, so a task whose worker died before
    // it could stop would keep the job running for ever: end such tasks here. Rows another
    // transaction holds are left to a later claim.
    const pqxx::result abandoned = tx.exec_params(
        "SELECT t.job_id, t.realization FROM tasks AS t JOIN jobs AS j ON j.id = t.job_id "
        "WHERE t.status = 'running' AND t.lease_until < $1::float8 AND j.cancel_requested "
        "ORDER BY t.job_id, t.realization FOR NO KEY UPDATE OF j, t SKIP LOCKED",
        f8(t));
    for (const auto& a : abandoned) {
      const std::int64_t job = i64(a[0]);
      const int realization = i32(a[1], "realization");
      tx.exec_params(
          "UPDATE tasks SET status = 'cancelled', finished_at = $3::float8, error = $4, "
          "lease_until = NULL WHERE job_id = $1 AND realization = $2 "
          "AND status IN ('queued', 'running')",
          job, realization, f8(t),
          "cancelled on request; its worker had stopped renewing the lease");
      tx.exec_params("DELETE FROM checkpoints WHERE job_id = $1 AND realization = $2", job,
                     realization);
      derive_job(tx, job, t);
    }

    // The first claimable task, its row and its job's locked; rows another claimer holds are
    // skipped, never waited for. Locking the job too orders this transaction with every other
    // that changes the job's tasks (they lock the job first).
    const pqxx::result c = tx.exec_params(
        "SELECT t.job_id, t.realization, t.attempts, j.scene_resolved "
        "FROM tasks AS t JOIN jobs AS j ON j.id = t.job_id "
        "WHERE t.status IN ('queued', 'running') "
        "AND (t.status = 'queued' OR t.lease_until < $1::float8) "
        "AND j.status IN ('queued', 'running') AND NOT j.cancel_requested "
        "ORDER BY t.job_id, t.realization LIMIT 1 FOR NO KEY UPDATE OF j, t SKIP LOCKED",
        f8(t));
    if (c.empty()) return std::nullopt;  // the commit keeps what the sweep above ended
    Claim claim;
    claim.job = i64(c[0][0]);
    claim.realization = i32(c[0][1], "realization");
    claim.resumed = i64(c[0][2]) > 0;
    claim.scene_resolved = postgres::str(c[0][3]);

    const pqxx::result ck = tx.exec_params(
        "SELECT tap, data FROM checkpoints WHERE job_id = $1 AND realization = $2", claim.job,
        claim.realization);
    if (!ck.empty()) {
      claim.checkpoint_tap = i32(ck[0][0], "checkpoint tap");
      claim.checkpoint = postgres::blob(ck[0][1]);
    }
    // What the previous holder recorded after its checkpoint is recomputed, bit for bit, by the
    // new one: drop it so that every tap is recorded once.
    const std::int64_t keep = claim.checkpoint_tap.value_or(-1);
    for (const char* table : {"observable_grains", "observables", "positions", "taps"})
      tx.exec_params(std::string("DELETE FROM ") + table +
                         " WHERE job_id = $1 AND realization = $2 AND tap > $3",
                     claim.job, claim.realization, keep);
    if (!claim.checkpoint_tap)
      tx.exec_params("DELETE FROM floors WHERE job_id = $1 AND realization = $2", claim.job,
                     claim.realization);
    // Every expression reads the row as it was: taps_done is what the last holder recorded.
    tx.exec_params(
        "UPDATE tasks SET status = 'running', worker = $3, lease_until = $4::float8, "
        "attempts = attempts + 1, started_at = coalesce(started_at, $5::float8), taps_done = $6, "
        "stalled = CASE WHEN taps_done > furthest_tap THEN 1 ELSE stalled + 1 END, "
        "furthest_tap = greatest(furthest_tap, taps_done) "
        "WHERE job_id = $1 AND realization = $2",
        claim.job, claim.realization, w, f8(t + lease_seconds), f8(t), keep);
    tx.exec_params(
        "UPDATE jobs SET status = 'running', started_at = $2::float8 "
        "WHERE id = $1 AND status = 'queued'",
        claim.job, f8(t));
    return claim;
  });
}

void PgStore::renew_lease(std::int64_t job, int realization, std::string_view worker,
                          double lease_seconds) {
  require_worker(worker, "renew_lease");
  require_lease(lease_seconds, "renew_lease");
  write("renew_lease", [&](Tx& tx) {
    const pqxx::result r = tx.exec_params(
        "UPDATE tasks SET lease_until = $4::float8 "
        "WHERE job_id = $1 AND realization = $2 AND status = 'running' AND worker = $3",
        job, realization, std::string(worker), f8(now(tx) + lease_seconds));
    if (r.affected_rows() == 0) throw_not_held(tx, job, realization, worker, "renew_lease");
  });
}

void PgStore::append_task_tap(std::int64_t job, const engine::TapRecord& rec,
                              std::span<const engine::Vec3> positions, std::string_view worker,
                              double lease_seconds, std::span<const std::byte> checkpoint,
                              std::span<const ObservableInput> observables) {
  constexpr std::string_view kDoing = "append_task_tap";
  require_worker(worker, kDoing);
  require_lease(lease_seconds, kDoing);
  detail::require_tap(rec, positions, observables, kDoing);
  const std::vector<std::byte> data = encode_points(positions);
  write(kDoing, [&](Tx& tx) {
    const pqxx::result r = tx.exec_params(
        "UPDATE tasks SET taps_done = greatest(taps_done, $4), lease_until = $5::float8 "
        "WHERE job_id = $1 AND realization = $2 AND status = 'running' AND worker = $3",
        job, rec.realization, std::string(worker), rec.tap, f8(now(tx) + lease_seconds));
    if (r.affected_rows() == 0) throw_not_held(tx, job, rec.realization, worker, kDoing);
    insert_tap_rows(tx, job, rec, data, kDoing);
    for (const ObservableInput& o : observables)
      insert_observable_rows(tx, job, rec.realization, rec.tap, o.name, o.json, o.per_grain,
                             kDoing);
    if (!checkpoint.empty())
      tx.exec_params(
          "INSERT INTO checkpoints (job_id, realization, tap, data) VALUES ($1, $2, $3, $4) "
          "ON CONFLICT (job_id, realization) DO UPDATE SET tap = excluded.tap, data = excluded.data",
          job, rec.realization, rec.tap, postgres::bytes(checkpoint));
  });
}

std::string PgStore::finish_task(std::int64_t job, int realization, std::string_view worker,
                                 std::string_view status,
                                 const std::optional<std::string>& error) {
  if (!is_end_status(status))
    throw StoreError("finish_task: status '" + std::string(status) +
                     "' is not one of done, failed, cancelled");
  require_worker(worker, "finish_task");
  return write("finish_task", [&](Tx& tx) {
    lock_job(tx, job);
    const double t = now(tx);
    const pqxx::result r = tx.exec_params(
        "UPDATE tasks SET status = $3, finished_at = $4::float8, error = $5, lease_until = NULL "
        "WHERE job_id = $1 AND realization = $2 AND status = 'running' AND worker = $6",
        job, realization, std::string(status), f8(t), opt(error), std::string(worker));
    if (r.affected_rows() == 0) throw_not_held(tx, job, realization, worker, "finish_task");
    if (status == "cancelled" &&
        !postgres::boolean(
            tx.exec_params1("SELECT cancel_requested FROM jobs WHERE id = $1", job)[0]))
      throw StoreError("finish_task: " + job_name(job) +
                       " has no cancel request, so its tasks cannot end 'cancelled' (a worker "
                       "that stops without ending its task lets the lease lapse)");
    tx.exec_params("DELETE FROM checkpoints WHERE job_id = $1 AND realization = $2", job,
                   realization);
    return derive_job(tx, job, t);
  });
}

void PgStore::release_task(std::int64_t job, int realization, std::string_view worker,
                           std::string_view error) {
  require_worker(worker, "release_task");
  write("release_task", [&](Tx& tx) {
    const pqxx::result r = tx.exec_params(
        "UPDATE tasks SET lease_until = 0, error = $4 "
        "WHERE job_id = $1 AND realization = $2 AND status = 'running' AND worker = $3",
        job, realization, std::string(worker), std::string(error));
    if (r.affected_rows() == 0) throw_not_held(tx, job, realization, worker, "release_task");
  });
}

bool PgStore::request_cancel(std::int64_t job) {
  return write("request_cancel", [&](Tx& tx) {
    const std::optional<std::string> status = lock_job(tx, job);
    if (!status) throw StoreError("request_cancel: no " + job_name(job));
    if (is_end_status(*status)) return false;
    const double t = now(tx);
    tx.exec_params("UPDATE jobs SET cancel_requested = true WHERE id = $1", job);
    tx.exec_params(
        "UPDATE tasks SET status = 'cancelled', finished_at = $2::float8, error = $3 "
        "WHERE job_id = $1 AND status = 'queued'",
        job, f8(t), "cancelled on request");
    const std::string derived = derive_job(tx, job, t);  // ends the job if no task runs any more
    // Still queued: a job without tasks (no realizations), which nothing will run.
    if (derived == "queued" && !end_job(tx, job, "cancelled", "cancelled on request", t))
      throw StoreError("request_cancel: cannot cancel queued " + job_name(job));
    return true;
  });
}

bool PgStore::cancel_requested(std::int64_t job) const {
  return read("cancel_requested", [&](Tx& tx) {
    const pqxx::result r =
        tx.exec_params("SELECT cancel_requested FROM jobs WHERE id = $1", job);
    if (r.empty()) throw StoreError("cancel_requested: no " + job_name(job));
    return postgres::boolean(r[0][0]);
  });
}

int PgStore::release_tasks_of(std::string_view worker_prefix) {
  if (worker_prefix.empty())
    throw StoreError("release_tasks_of: worker_prefix must not be empty");
  return write("release_tasks_of", [&](Tx& tx) {
    // left(), not LIKE: a worker name may contain % or _.
    const pqxx::result r = tx.exec_params(
        "UPDATE tasks SET lease_until = 0 WHERE status = 'running' AND worker IS NOT NULL "
        "AND left(worker, length($1::text)) = $1::text",
        std::string(worker_prefix));
    return static_cast<int>(r.affected_rows());
  });
}

std::vector<TaskRow> PgStore::tasks(std::int64_t job) const {
  return read("tasks", [&](Tx& tx) { return read_tasks(tx, job); });
}

std::optional<std::vector<std::byte>> PgStore::checkpoint(std::int64_t job, int realization,
                                                          int* tap_out) const {
  return read("checkpoint", [&](Tx& tx) -> std::optional<std::vector<std::byte>> {
    const pqxx::result r = tx.exec_params(
        "SELECT tap, data FROM checkpoints WHERE job_id = $1 AND realization = $2", job,
        realization);
    if (r.empty()) return std::nullopt;
    if (tap_out) *tap_out = i32(r[0][0], "checkpoint tap");
    return postgres::blob(r[0][1]);
  });
}

}  // namespace taplab::store
