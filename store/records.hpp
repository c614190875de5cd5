// What the store keeps and hands out, whatever the backend: the rows of jobs, tasks, taps and
// observables, and the two errors every backend throws. Plain data; no SQL.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/records.hpp"

namespace taplab::store {

// Every failure of the store: the backend's message (and the SQL it came from), or a rejected
// argument.
class StoreError : public std::runtime_error {
 public:
  // code: the backend's result code (SQLite's extended result code), or 0 when the store itself
  // rejected the call.
  explicit StoreError(const std::string& what, int code = 0)
      : std::runtime_error(what), code_(code) {}
  int code() const noexcept { return code_; }

 private:
  int code_;
};

// A worker called renew_lease, append_task_tap or finish_task for a task it no longer holds: its
// lease ran out and another worker claimed the task, or the task was ended (its job failed, was
// cancelled or was finished by finish_job). The call changed nothing; the worker must drop the
// task (stop simulating it, write nothing more for it) and claim another.
class LeaseLost : public StoreError {
 public:
  explicit LeaseLost(const std::string& what) : StoreError(what, 0) {}
};

// Job status: queued -> running -> done | failed | cancelled; queued -> failed | cancelled.
struct JobRow {
  std::int64_t id = 0;
  double created_at = 0;                  // [s] Unix time
  std::optional<double> started_at;       // [s] Unix time, once running
  std::optional<double> finished_at;      // [s] Unix time, once done, failed or cancelled
  std::string status;                     // queued | running | done | failed | cancelled
  std::string scene_given;                // the scene as submitted (JSON text)
  std::string scene_resolved;             // with every default filled in (JSON text)
  std::uint64_t seed = 0;
  int realizations = 0;
  int taps = 0;
  int grains = 0;
  std::optional<std::string> error;       // why it failed (or was cancelled)
  std::int64_t steps = 0;                 // integration steps so far, all realizations
  std::int64_t particle_steps = 0;        // sum over steps of mobile grains
  double wall_seconds = 0;                // [s] wall time spent simulating
  // Schema 4: the cost predicted when the job was submitted (JSON text, server/jobs/cost.hpp); none
  // for jobs submitted before, or by a build that made no prediction.
  std::optional<std::string> prediction;
  // Schema 10: who submitted it (the token's user, `taplab serve --auth`); none without auth.
  std::optional<std::string> owner;
};

struct NewJob {
  std::string scene_given;
  std::string scene_resolved;
  std::uint64_t seed = 0;
  int realizations = 0;
  int taps = 0;
  int grains = 0;
  std::optional<std::string> prediction;  // valid JSON text, stored as given
  std::optional<std::string> owner;       // schema 10
};

// Schema 9: a sweep -- one base scene and its axes (scene fields by JSON pointer, each with a
// list of values), expanded into child jobs that are created with it in one transaction.
struct NewSweep {
  std::string body;                       // the request as submitted (JSON text)
  std::string axes;                       // {"pointer": [values, ...], ...} (JSON text)
  std::optional<std::string> prediction;  // the whole sweep's predicted cost (JSON text)
  std::vector<NewJob> jobs;               // the children, in the order of the expansion
  std::vector<std::string> points;        // per child, its axis values {"pointer": value} (JSON)
  std::optional<std::string> owner;       // schema 10
};

struct SweepRow {
  std::int64_t id = 0;
  double created_at = 0;  // [s] Unix time
  std::string body;
  std::string axes;
  std::optional<std::string> prediction;
  std::vector<std::int64_t> jobs;    // the children, in the order of the expansion
  std::vector<std::string> points;   // one per child
  std::optional<std::string> owner;  // schema 10
};

// One tap record's cost, with its job's grain count (recent_tap_costs).
struct TapCost {
  std::int64_t job = 0;
  int grains = 0;
  int realization = 0;
  int tap = 0;
  std::int64_t pulse_steps = 0;
  std::int64_t settle_steps = 0;
  double settle_time = 0;   // [s] simulated
  double wall_seconds = 0;  // [s]
  int threads = 0;          // threads that stepped it (0: not recorded, a tap of schema < 5)
};

// A task: one realization of one job, the unit a worker claims.
// Status: queued -> running -> done | failed | cancelled; queued -> cancelled. A running task
// whose lease has expired is claimable again (its worker is presumed dead).
struct TaskRow {
  std::int64_t job = 0;
  int realization = 0;
  std::string status;                     // queued | running | done | failed | cancelled
  std::optional<std::string> worker;      // who holds (or last held) it; none for `taplab run`
  std::optional<double> lease_until;      // [s] Unix time; none once ended (and for `taplab run`)
  int taps_done = -1;                     // highest tap recorded, -1 before tap 0
  int attempts = 0;                       // claims so far (mark_running counts as one)
  // Claims in a row, this one included, after which the task had got no further than the
  // furthest tap any attempt had recorded before: 1 after a claim that follows progress (or the
  // first one), one more for each claim that follows an attempt that stored nothing new. A
  // worker fails the task past a bound: a crash that repeats itself, not a daemon killed again
  // and again while its task moves on. 0 for the single-process path (and before schema 8).
  int stalled = 0;
  std::optional<std::string> error;       // why it failed (or was cancelled)
  std::optional<double> started_at;       // [s] Unix time of the first claim
  std::optional<double> finished_at;      // [s] Unix time, once ended
};

// What claim_task hands a worker. The recorded taps of the task are exactly 0..checkpoint_tap
// (none when checkpoint_tap is empty): the worker restores the checkpoint, if any, and appends
// from checkpoint_tap + 1 (or from tap 0, after put_floor, when there is no checkpoint).
struct Claim {
  std::int64_t job = 0;
  int realization = 0;
  std::string scene_resolved;             // the job's scene with every default filled in
  std::optional<int> checkpoint_tap;      // the tap the checkpoint was taken after
  std::vector<std::byte> checkpoint;      // empty when checkpoint_tap is empty
  bool resumed = false;                   // claimed before (attempts > 1 now)
};

// An observable computed after one tap of one realization (server/jobs/observe.hpp): its result as
// JSON text, exactly as stored.
struct ObservableRow {
  int realization = 0;
  int tap = 0;
  std::string name;
  std::string json;
};

// What observable_index lists: one entry per stored result.
struct ObservableKey {
  std::string name;
  int realization = 0;
  int tap = 0;
  bool per_grain = false;  // per-grain values are stored too (observable_grains)
};

// One observable to store with a tap record (append_tap, append_task_tap), as put_observable
// takes it: the JSON text of the result and, optionally, one value per mobile grain.
struct ObservableInput {
  std::string name;
  std::string json;
  std::vector<double> per_grain;  // empty: none stored
};

// For /metrics and /v1/health: one consistent snapshot.
struct Counts {
  std::int64_t queued_tasks = 0, running_tasks = 0;
  std::map<std::string, std::int64_t> jobs_by_status;  // all five statuses, zeros included
  std::int64_t taps_recorded = 0;                      // rows of the taps table
};

}  // namespace taplab::store
