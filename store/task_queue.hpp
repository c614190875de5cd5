// The task queue: the realizations of the jobs in a job store, handed to workers under a lease.
// A worker claims a task (with its checkpoint, if an earlier holder left one), appends its taps
// while renewing the lease, and finishes it; a worker that dies loses its lease and the next claim
// resumes from the checkpoint. Every backend implements it (store/sqlite/ today), over the same
// tables as its job store: a tap appended here is a tap the job store reads.
//
// One object is used by one thread at a time (callers lock); several, in one process or many, may
// share one queue.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "engine/records.hpp"
#include "engine/vec3.hpp"
#include "store/records.hpp"

namespace taplab::store {

class TaskQueue {
 public:
  virtual ~TaskQueue() = default;

  // ---- The job queue. A worker string names one live worker (e.g. "host:pid:thread/"): a
  // ---- worker holds a task while the task is 'running' with its name, lease or no lease.
  // ---- lease_seconds must be finite and > 0; worker must not be empty.

  // Atomically (one write transaction) picks the first claimable task -- 'queued', or
  // 'running' with lease_until < now -- of a job that is neither ended nor cancel_requested,
  // ordered by job id then realization; sets it 'running', worker, lease_until = now +
  // lease_seconds, attempts += 1, stalled counted (TaskRow), started_at if unset; marks the job
  // 'running' (started_at) if it was 'queued'. Deletes the task's tap, positions and observables
  // rows (with their per-grain values) with tap > the checkpoint's tap (all of them, and the
  // realization's floor, when there is no checkpoint): they will be recomputed, so no tap is ever
  // recorded twice. Also ends, as
  // 'cancelled', every expired task of a cancel_requested job (its worker died before it could
  // stop), deriving the job's status. Returns nullopt when nothing is claimable.
  virtual std::optional<Claim> claim_task(std::string_view worker, double lease_seconds) = 0;
  // lease_until = now + lease_seconds. Throws LeaseLost if this worker no longer holds the task,
  // StoreError if there is no such task.
  virtual void renew_lease(std::int64_t job, int realization, std::string_view worker,
                           double lease_seconds) = 0;
  // One transaction: the tap's record and positions (as append_tap, with the same checks),
  // taps_done = max(taps_done, rec.tap), the lease renewed, and -- when checkpoint is not empty
  // -- the task's checkpoint replaced by (rec.tap, checkpoint), and the tap's `observables`
  // (as put_observable, every check made before anything is written). The task is (job,
  // rec.realization). Throws LeaseLost (and writes nothing) if this worker no longer holds it.
  // A worker stores a tap's observables here rather than with put_observable afterwards: a tap
  // is then never recorded without them, and a worker that lost its lease writes none.
  virtual void append_task_tap(std::int64_t job, const engine::TapRecord& rec,
                               std::span<const engine::Vec3> positions, std::string_view worker,
                               double lease_seconds, std::span<const std::byte> checkpoint = {},
                               std::span<const ObservableInput> observables = {}) = 0;

  // Ends the task this worker holds as 'done', 'failed' or 'cancelled' (the task keeps error)
  // and deletes its checkpoint; then, in the same transaction, derives the job: a failed task ->
  // job 'failed' with error "realization N: <error>" and every other unfinished task
  // 'cancelled'; every task done -> job 'done'; every task ended, some cancelled -> job
  // 'cancelled'. Returns the job's status afterwards. 'cancelled' is refused (StoreError,
  // nothing changed) unless the job has cancel_requested: a worker that merely stops (shutdown)
  // should let its lease lapse or call release_tasks_of. Throws LeaseLost if this worker no
  // longer holds the task.
  virtual std::string finish_task(std::int64_t job, int realization, std::string_view worker,
                                  std::string_view status,
                                  const std::optional<std::string>& error) = 0;
  // Gives back a task this worker holds without ending it, to be claimed again at once (lease_until
  // = 0), keeping `error` as the reason (TaskRow::error while it runs on): for a worker that
  // threw and lets the next claim retry from the checkpoint. Throws LeaseLost if this worker no
  // longer holds the task.
  virtual void release_task(std::int64_t job, int realization, std::string_view worker,
                            std::string_view error) = 0;
  // Sets cancel_requested and cancels the job's queued tasks; if then no task is running (a
  // queued job, or one whose remaining tasks were all waiting), the job is 'cancelled' at once.
  // Otherwise it stays 'running' until its workers, which poll cancel_requested, stop within a
  // tap and call finish_task(..., "cancelled"). Returns false, changing nothing, when the job had
  // already ended (done, failed or cancelled); true again for a repeated request. Throws
  // StoreError for an unknown job.
  virtual bool request_cancel(std::int64_t job) = 0;
  // Throws StoreError for an unknown job. Stays true once requested, also after the job ended.
  virtual bool cancel_requested(std::int64_t job) const = 0;
  // Makes every 'running' task whose worker string starts with worker_prefix (non-empty)
  // claimable now (lease_until = 0). For a daemon restarting on a host after a crash: call it
  // before its own workers claim anything, with a prefix that cannot match another live
  // process. Returns how many tasks it released.
  virtual int release_tasks_of(std::string_view worker_prefix) = 0;

  // Reads. Each one is a single statement, so it sees one consistent snapshot.
  // Ordered by realization; empty for an unknown job (and for a job migrated from schema 1).
  virtual std::vector<TaskRow> tasks(std::int64_t job) const = 0;
  // The task's latest checkpoint, and (if tap_out is not null) the tap it was taken after.
  virtual std::optional<std::vector<std::byte>> checkpoint(std::int64_t job, int realization,
                                                           int* tap_out = nullptr) const = 0;
};

}  // namespace taplab::store
