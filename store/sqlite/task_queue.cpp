// The SQLite store's TaskQueue: claims under a lease, heartbeats, checkpoints, the end of a task.
#include <sqlite3.h>

#include <utility>

#include "store/checks.hpp"
#include "store/codec.hpp"
#include "store/sqlite/rows.hpp"
#include "store/sqlite/sqlite_store.hpp"
#include "store/sqlite/statements.hpp"

namespace taplab::store {

namespace sqlite {

QueueStatements::QueueStatements(Database& db) {
  // The queue. Every statement that looks for unfinished tasks repeats tasks_claimable's WHERE
  // term literally (status IN ('queued', 'running')): only then may SQLite use that index. In
  // select_claimable, the unary + keeps jobs_by_status out of the plan, so that the claim walks
  // tasks_claimable in (job, realization) order and stops at the first hit, with no sort.
  insert_task = db.prepare(
      "INSERT INTO tasks (job_id, realization, status, taps_done) VALUES (?1, ?2, 'queued', -1)");
  start_job_tasks = db.prepare(
      "UPDATE tasks SET status = 'running', worker = NULL, lease_until = NULL, "
      "attempts = attempts + 1, started_at = coalesce(started_at, ?2) "
      "WHERE job_id = ?1 AND status = 'queued'");
  end_job_tasks = db.prepare(
      "UPDATE tasks SET status = ?2, finished_at = ?3, error = ?4, lease_until = NULL "
      "WHERE job_id = ?1 AND status IN ('queued', 'running')");
  delete_job_checkpoints = db.prepare("DELETE FROM checkpoints WHERE job_id = ?1");
  select_claimable = db.prepare(
      "SELECT t.job_id, t.realization, t.attempts, j.scene_resolved "
      "FROM tasks AS t JOIN jobs AS j ON j.id = t.job_id "
      "WHERE t.status IN ('queued', 'running') "
      "AND (t.status = 'queued' OR t.lease_until < ?1) "
      "AND +j.status IN ('queued', 'running') AND j.cancel_requested = 0 "
      "ORDER BY t.job_id, t.realization LIMIT 1");
  select_abandoned = db.prepare(
      "SELECT t.job_id, t.realization FROM tasks AS t JOIN jobs AS j ON j.id = t.job_id "
      "WHERE t.status IN ('queued', 'running') AND t.status = 'running' AND t.lease_until < ?1 "
      "AND j.cancel_requested = 1 ORDER BY t.job_id, t.realization");
  claim_task = db.prepare(
      "UPDATE tasks SET status = 'running', worker = ?3, lease_until = ?4, "
      "attempts = attempts + 1, started_at = coalesce(started_at, ?5), taps_done = ?6, "
      // Every expression reads the row as it was: taps_done is what the last holder recorded.
      "stalled = CASE WHEN taps_done > furthest_tap THEN 1 ELSE stalled + 1 END, "
      "furthest_tap = max(furthest_tap, taps_done) "
      "WHERE job_id = ?1 AND realization = ?2");
  bump_taps_done = db.prepare(
      "UPDATE tasks SET taps_done = max(taps_done, ?3) WHERE job_id = ?1 AND realization = ?2");
  renew_lease = db.prepare(
      "UPDATE tasks SET lease_until = ?4 "
      "WHERE job_id = ?1 AND realization = ?2 AND status = 'running' AND worker = ?3");
  task_tap = db.prepare(
      "UPDATE tasks SET taps_done = max(taps_done, ?4), lease_until = ?5 "
      "WHERE job_id = ?1 AND realization = ?2 AND status = 'running' AND worker = ?3");
  upsert_checkpoint = db.prepare(
      "INSERT INTO checkpoints (job_id, realization, tap, data) VALUES (?1, ?2, ?3, ?4) "
      "ON CONFLICT (job_id, realization) DO UPDATE SET tap = excluded.tap, data = excluded.data");
  end_held_task = db.prepare(
      "UPDATE tasks SET status = ?3, finished_at = ?4, error = ?5, lease_until = NULL "
      "WHERE job_id = ?1 AND realization = ?2 AND status = 'running' AND worker = ?6");
  end_task = db.prepare(
      "UPDATE tasks SET status = ?3, finished_at = ?4, error = ?5, lease_until = NULL "
      "WHERE job_id = ?1 AND realization = ?2 AND status IN ('queued', 'running')");
  delete_checkpoint =
      db.prepare("DELETE FROM checkpoints WHERE job_id = ?1 AND realization = ?2");
  select_task_summary = db.prepare(
      "SELECT count(*), coalesce(sum(status IN ('queued', 'running')), 0), "
      "coalesce(sum(status = 'done'), 0), coalesce(sum(status = 'failed'), 0) "
      "FROM tasks WHERE job_id = ?1");
  select_first_failure = db.prepare(
      "SELECT realization, error FROM tasks WHERE job_id = ?1 AND status = 'failed' "
      "ORDER BY realization LIMIT 1");
  cancel_queued_tasks = db.prepare(
      "UPDATE tasks SET status = 'cancelled', finished_at = ?2, error = ?3 "
      "WHERE job_id = ?1 AND status = 'queued'");
  // substr, not LIKE: a worker name may contain % or _.
  release_held_task = db.prepare(
      "UPDATE tasks SET lease_until = 0, error = ?4 "
      "WHERE job_id = ?1 AND realization = ?2 AND status = 'running' AND worker = ?3");
  release_tasks = db.prepare(
      "UPDATE tasks SET lease_until = 0 WHERE status = 'running' AND worker IS NOT NULL "
      "AND substr(worker, 1, length(?1)) = ?1");
  select_task_holder =
      db.prepare("SELECT status, worker FROM tasks WHERE job_id = ?1 AND realization = ?2");
  select_tasks = db.prepare(concat(
      {"SELECT ", kTaskColumns, " FROM tasks WHERE job_id = ?1 ORDER BY realization"}));
  select_checkpoint =
      db.prepare("SELECT tap, data FROM checkpoints WHERE job_id = ?1 AND realization = ?2");
}

}  // namespace sqlite

using detail::is_end_status;
using detail::job_name;
using detail::require_finite;
using detail::require_lease;
using detail::require_no_infinity;
using detail::require_observable_key;
using detail::require_worker;
using detail::to_int;
using sqlite::read_task;

std::optional<Claim> SqliteStore::claim_task(std::string_view worker, double lease_seconds) {
  require_worker(worker, "claim_task");
  require_lease(lease_seconds, "claim_task");
  Transaction tx(db_);
  const double t = now();

  // A cancel_requested job never hands out its tasks again, so a task whose worker died before
  // it could stop would keep the job running for ever: end such tasks here.
  std::vector<std::pair<std::int64_t, int>> abandoned;
  {
    StatementReset reset(q_->select_abandoned);
    q_->select_abandoned.bind(1, t);
    while (q_->select_abandoned.step())
      abandoned.emplace_back(q_->select_abandoned.column_int64(0),
                             to_int(q_->select_abandoned.column_int64(1), "realization"));
  }
  for (const auto& [job, realization] : abandoned) {
    q_->end_task.bind(1, job)
        .bind(2, realization)
        .bind(3, std::string_view("cancelled"))
        .bind(4, t)
        .bind(5, std::string_view("cancelled on request; its worker had stopped renewing the lease"))
        .run();
    q_->delete_checkpoint.bind(1, job).bind(2, realization).run();
    derive_job(job, t);
  }

  Claim claim;
  std::int64_t attempts = 0;
  {
    StatementReset reset(q_->select_claimable);
    q_->select_claimable.bind(1, t);
    if (!q_->select_claimable.step()) {
      tx.commit();  // what the sweep above ended
      return std::nullopt;
    }
    claim.job = q_->select_claimable.column_int64(0);
    claim.realization = to_int(q_->select_claimable.column_int64(1), "realization");
    attempts = q_->select_claimable.column_int64(2);
    claim.scene_resolved = q_->select_claimable.column_text(3);
  }
  claim.resumed = attempts > 0;
  {
    StatementReset reset(q_->select_checkpoint);
    q_->select_checkpoint.bind(1, claim.job).bind(2, claim.realization);
    if (q_->select_checkpoint.step()) {
      claim.checkpoint_tap = to_int(q_->select_checkpoint.column_int64(0), "checkpoint tap");
      claim.checkpoint = q_->select_checkpoint.column_blob(1);
    }
  }
  // What the previous holder recorded after its checkpoint is recomputed, bit for bit, by the
  // new one: drop it so that every tap is recorded once. (A fresh task has nothing to drop.)
  const std::int64_t keep = claim.checkpoint_tap.value_or(-1);
  // (The foreign keys would cascade from the taps; deleting explicitly says what goes.)
  j_->delete_observable_grains_after.bind(1, claim.job).bind(2, claim.realization).bind(3, keep).run();
  j_->delete_observables_after.bind(1, claim.job).bind(2, claim.realization).bind(3, keep).run();
  j_->delete_positions_after.bind(1, claim.job).bind(2, claim.realization).bind(3, keep).run();
  j_->delete_taps_after.bind(1, claim.job).bind(2, claim.realization).bind(3, keep).run();
  if (!claim.checkpoint_tap) j_->delete_floor.bind(1, claim.job).bind(2, claim.realization).run();
  q_->claim_task.bind(1, claim.job)
      .bind(2, claim.realization)
      .bind(3, worker)
      .bind(4, t + lease_seconds)
      .bind(5, t)
      .bind(6, keep)
      .run();
  j_->mark_running.bind(1, claim.job).bind(2, t).run();  // changes nothing unless queued
  tx.commit();
  return claim;
}

void SqliteStore::renew_lease(std::int64_t job, int realization, std::string_view worker,
                        double lease_seconds) {
  require_worker(worker, "renew_lease");
  require_lease(lease_seconds, "renew_lease");
  Transaction tx(db_);
  q_->renew_lease.bind(1, job)
      .bind(2, realization)
      .bind(3, worker)
      .bind(4, now() + lease_seconds)
      .run();
  if (db_.changes() == 0) throw_not_held(job, realization, worker, "renew_lease");
  tx.commit();
}

void SqliteStore::append_task_tap(std::int64_t job, const engine::TapRecord& rec,
                            std::span<const engine::Vec3> positions, std::string_view worker,
                            double lease_seconds, std::span<const std::byte> checkpoint,
                            std::span<const ObservableInput> observables) {
  constexpr std::string_view kDoing = "append_task_tap";
  require_worker(worker, kDoing);
  require_lease(lease_seconds, kDoing);
  detail::require_tap(rec, positions, observables, kDoing);
  const std::vector<std::byte> data = encode_points(positions);

  Transaction tx(db_);
  q_->task_tap.bind(1, job)
      .bind(2, rec.realization)
      .bind(3, worker)
      .bind(4, rec.tap)
      .bind(5, now() + lease_seconds)
      .run();
  if (db_.changes() == 0) throw_not_held(job, rec.realization, worker, kDoing);
  insert_tap_rows(job, rec, data, kDoing);
  for (const ObservableInput& o : observables)
    insert_observable_rows(job, rec.realization, rec.tap, o.name, o.json, o.per_grain, kDoing);
  if (!checkpoint.empty())
    q_->upsert_checkpoint.bind(1, job).bind(2, rec.realization).bind(3, rec.tap).bind(4, checkpoint).run();
  tx.commit();
}

std::string SqliteStore::finish_task(std::int64_t job, int realization, std::string_view worker,
                               std::string_view status, const std::optional<std::string>& error) {
  if (!is_end_status(status))
    throw StoreError("finish_task: status '" + std::string(status) +
                     "' is not one of done, failed, cancelled");
  require_worker(worker, "finish_task");
  Transaction tx(db_);
  const double t = now();
  q_->end_held_task.bind(1, job)
      .bind(2, realization)
      .bind(3, status)
      .bind(4, t)
      .bind(5, error)
      .bind(6, worker)
      .run();
  if (db_.changes() == 0) throw_not_held(job, realization, worker, "finish_task");
  if (status == "cancelled" && !cancel_requested(job))
    throw StoreError("finish_task: " + job_name(job) +
                     " has no cancel request, so its tasks cannot end 'cancelled' (a worker "
                     "that stops without ending its task lets the lease lapse)");
  q_->delete_checkpoint.bind(1, job).bind(2, realization).run();
  std::string job_status = derive_job(job, t);
  tx.commit();
  return job_status;
}

void SqliteStore::release_task(std::int64_t job, int realization, std::string_view worker,
                               std::string_view error) {
  require_worker(worker, "release_task");
  Transaction tx(db_);
  q_->release_held_task.bind(1, job).bind(2, realization).bind(3, worker).bind(4, error).run();
  if (db_.changes() == 0) throw_not_held(job, realization, worker, "release_task");
  tx.commit();
}

bool SqliteStore::request_cancel(std::int64_t job) {
  Transaction tx(db_);
  const double t = now();
  std::string status;
  {
    StatementReset reset(j_->select_job_flags);
    j_->select_job_flags.bind(1, job);
    if (!j_->select_job_flags.step()) throw StoreError("request_cancel: no " + job_name(job));
    status = j_->select_job_flags.column_text(0);
  }
  if (is_end_status(status)) return false;  // tx rolls back: nothing was changed
  j_->set_cancel_requested.bind(1, job).run();
  q_->cancel_queued_tasks.bind(1, job).bind(2, t).bind(3, std::string_view("cancelled on request")).run();
  status = derive_job(job, t);  // ends the job if no task is running any more
  // Still queued: a job without tasks (schema 1, or no realizations), which nothing will run.
  if (status == "queued" && !end_job(job, "cancelled", "cancelled on request", t))
    throw StoreError("request_cancel: cannot cancel queued " + job_name(job));
  tx.commit();
  return true;
}

bool SqliteStore::cancel_requested(std::int64_t job) const {
  StatementReset reset(j_->select_job_flags);
  j_->select_job_flags.bind(1, job);
  if (!j_->select_job_flags.step()) throw StoreError("cancel_requested: no " + job_name(job));
  return j_->select_job_flags.column_int64(1) != 0;
}

int SqliteStore::release_tasks_of(std::string_view worker_prefix) {
  if (worker_prefix.empty())
    throw StoreError("release_tasks_of: worker_prefix must not be empty");
  Transaction tx(db_);
  q_->release_tasks.bind(1, worker_prefix).run();
  const std::int64_t released = db_.changes();
  tx.commit();
  return static_cast<int>(released);
}

std::vector<TaskRow> SqliteStore::tasks(std::int64_t job) const {
  StatementReset reset(q_->select_tasks);
  q_->select_tasks.bind(1, job);
  std::vector<TaskRow> rows;
  while (q_->select_tasks.step()) rows.push_back(read_task(q_->select_tasks));
  return rows;
}

std::optional<std::vector<std::byte>> SqliteStore::checkpoint(std::int64_t job, int realization,
                                                        int* tap_out) const {
  StatementReset reset(q_->select_checkpoint);
  q_->select_checkpoint.bind(1, job).bind(2, realization);
  if (!q_->select_checkpoint.step()) return std::nullopt;
  if (tap_out) *tap_out = to_int(q_->select_checkpoint.column_int64(0), "checkpoint tap");
  return q_->select_checkpoint.column_blob(1);
}

}  // namespace taplab::store
