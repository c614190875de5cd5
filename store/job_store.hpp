// The job store: what a job is and what it produced -- jobs, their per-tap records, the positions
// after each tap, frozen floors and observables. Every backend implements it (store/sqlite/ today);
// the HTTP service, the figures and the cost model use only this interface.
//
// One object is used by one thread at a time (callers lock), also for the const reads, which may
// reuse cached statements; for parallel access give each thread its own. Several objects, in one
// process or many, may open the same store at once.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "engine/records.hpp"
#include "engine/vec3.hpp"
#include "store/records.hpp"

namespace taplab::store {

class JobStore {
 public:
  virtual ~JobStore() = default;

  // Every write is one transaction.

  // A new job, status 'queued', created_at = now, with one 'queued' task per realization.
  // Returns its id. Throws, writing nothing, for a prediction that is not valid JSON.
  virtual std::int64_t create_job(const NewJob& job) = 0;
  // The same, unless `max_queued` jobs or more are queued already: then nullopt, and nothing is
  // written. The count and the insert are one write transaction, so that any number of threads
  // and processes sharing the file never queue more than max_queued between them (a count
  // followed by create_job could: each caller counts before any of them inserts).
  // With `created`, also the job and its tasks as they stand at the commit (queued), read in the
  // same transaction: a worker polling the queue may claim the job the moment it is committed.
  struct Created {
    JobRow job;
    std::vector<TaskRow> tasks;
  };
  virtual std::optional<std::int64_t> create_job_if_room(const NewJob& job, std::int64_t max_queued,
                                                         Created* created = nullptr) = 0;

  // ---- Sweeps (schema 9): a request expanded into child jobs, each an ordinary job.

  // The sweep and every child job (each with its tasks, as create_job makes them), all in one
  // transaction, unless the children would take the queued jobs above `max_queued`: then
  // nullopt, and nothing is written. Throws StoreError, writing nothing, when jobs and points
  // differ in length, there is no child, or any text that must be JSON is not.
  virtual std::optional<std::int64_t> create_sweep_if_room(const NewSweep& sweep,
                                                           std::int64_t max_queued) = 0;
  virtual std::optional<SweepRow> sweep(std::int64_t id) const = 0;
  // Newest first. limit, offset >= 0.
  virtual std::vector<SweepRow> sweeps(int limit, int offset) const = 0;
  virtual std::int64_t count_sweeps() const = 0;

  // ---- The single-process path (`taplab run`): create_job, mark_running, append_tap,
  // ---- finish_job. Its tasks are 'running' with no worker and no lease, so the queue never
  // ---- hands them to a worker.

  // queued -> running, started_at = now; the job's queued tasks become running, unleased.
  // Throws if the job does not exist or is not queued (for instance cancelled before a worker
  // claimed it).
  virtual void mark_running(std::int64_t job) = 0;
  // status: 'done' (from running), 'failed' or 'cancelled' (from queued or running);
  // finished_at = now. The job's unfinished tasks end with the same status (and error, unless
  // done) and its checkpoints are deleted. Throws for any other status, or if the job already
  // finished.
  virtual void finish_job(std::int64_t job, std::string_view status,
                          const std::optional<std::string>& error) = 0;
  // Adds to the job's cost counters. Counts must be >= 0, wall_seconds finite and >= 0.
  virtual void add_cost(std::int64_t job, std::int64_t steps, std::int64_t particle_steps,
                        double wall_seconds) = 0;
  // The tap's record and the unwrapped positions of every mobile grain after it, together or
  // not at all. Throws if (job, realization, tap) is already recorded (the first record stays),
  // if the job does not exist, or if any double of the record or the positions is not finite
  // (naming the field): nothing non-finite is ever stored.
  // `observables` are stored in the same transaction, with put_observable's checks (all of them
  // made before anything is written).
  virtual void append_tap(std::int64_t job, const engine::TapRecord& rec,
                          std::span<const engine::Vec3> positions,
                          std::span<const ObservableInput> observables = {}) = 0;
  // The centres of a realization's frozen floor grains. Throws if already stored for
  // (job, realization), if the job does not exist, or if any value is not finite.
  virtual void put_floor(std::int64_t job, int realization,
                         std::span<const engine::Vec3> floor) = 0;

  // ---- Observables (schema 3): one JSON result per (job, realization, tap, name), stored with
  // ---- the tap row and deleted with it (also by claim_task, beyond a checkpoint).

  // Stores one result in one transaction: `json` (must be valid JSON text; stored as given) and,
  // when per_grain is not empty, its per-grain values (N little-endian doubles, bit for bit).
  // NaN is allowed in per_grain and means "undefined for this grain" (e.g. cos alpha of a zero
  // displacement); +-infinity is refused, naming the index. Throws StoreError, writing nothing,
  // when (job, realization, tap, name) is already stored (the first result stays), when the tap
  // is not recorded (or the job does not exist), for an empty name, a negative realization or
  // tap, or JSON that is not valid.
  virtual void put_observable(std::int64_t job, int realization, int tap, std::string_view name,
                              std::string_view json, std::span<const double> per_grain = {}) = 0;
  // The stored results of a job, each filter optional; ordered by name, then tap, then
  // realization (the results one endpoint pools across realizations are adjacent).
  virtual std::vector<ObservableRow> observables(std::int64_t job,
                                                 std::optional<int> realization = {},
                                                 std::optional<std::string> name = {},
                                                 std::optional<int> tap = {}) const = 0;
  // The per-grain values of one result; nullopt when none were stored (or no such result).
  virtual std::optional<std::vector<double>> observable_grains(std::int64_t job, int realization,
                                                               int tap,
                                                               std::string_view name) const = 0;
  // What is stored for a job: (name, realization, tap, per_grain), ordered as observables().
  virtual std::vector<ObservableKey> observable_index(std::int64_t job) const = 0;

  // Reads. Each one is a single statement, so it sees one consistent snapshot.

  virtual Counts counts() const = 0;
  // status (if given) must be one of the five statuses; owner (if given) keeps that owner's.
  virtual std::int64_t count_jobs(std::optional<std::string_view> status,
                                  std::optional<std::string_view> owner = {}) const = 0;

  virtual std::optional<JobRow> job(std::int64_t id) const = 0;
  // Newest first; status (if given) must be one of the five statuses. limit, offset >= 0.
  virtual std::vector<JobRow> jobs(std::optional<std::string_view> status, int limit, int offset,
                                   std::optional<std::string_view> owner = {}) const = 0;
  // Ordered by realization, then tap; from_tap and to_tap are inclusive bounds.
  virtual std::vector<engine::TapRecord> taps(std::int64_t job, std::optional<int> realization = {},
                                              std::optional<int> from_tap = {},
                                              std::optional<int> to_tap = {}) const = 0;
  virtual std::optional<std::vector<engine::Vec3>> positions(std::int64_t job, int realization,
                                                             int tap) const = 0;
  virtual std::optional<std::vector<engine::Vec3>> floor(std::int64_t job,
                                                         int realization) const = 0;
  // The most recent tap records -- highest job id first, then the highest taps -- of the tasks
  // whose worker string starts with worker_prefix (non-empty; e.g. "host/" for the daemons of one
  // machine), at most `limit` (>= 0). `grains`, when given, keeps only jobs of that grain count;
  // `threads`, only taps stepped by that many threads (a wall time means nothing without it).
  virtual std::vector<TapCost> recent_tap_costs(std::string_view worker_prefix,
                                                std::optional<int> grains, int limit,
                                                std::optional<int> threads = {}) const = 0;

  // The newest schema migration applied to the store.
  virtual int schema_version() const = 0;

  // Replaces the clock (Unix seconds) of every time this store writes or compares (created_at,
  // started_at, finished_at, leases); an empty function restores the system clock.
  virtual void set_clock_for_tests(std::function<double()> clock) = 0;
};

}  // namespace taplab::store
