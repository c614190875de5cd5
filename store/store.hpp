// Persistence of jobs and per-tap records in SQLite: the only layer that talks SQL.
//
// The file is shared: several Store objects (threads of one process, or several processes) may
// open the same database at once. WAL lets readers run while one writer commits; the busy timeout
// makes a second writer wait its turn instead of failing. One Store object, however, is used by
// one thread at a time (callers lock): it caches prepared statements, which are not reentrant.
// A SQLite file on a network filesystem is unsafe; that is what a PostgreSQL store is for.
//
// sqlite3.h stays out of this header: the handles are forward-declared.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "engine/records.hpp"
#include "engine/vec3.hpp"

struct sqlite3;
struct sqlite3_stmt;

namespace taplab::store {

// Every failure of the store: SQLite's message (and the SQL it came from), or a rejected argument.
class StoreError : public std::runtime_error {
 public:
  // code: SQLite's extended result code, or 0 when the store itself rejected the call.
  explicit StoreError(const std::string& what, int code = 0);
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

// ---- Thin RAII wrappers over the C API. Store is built on them; tests use them to reach past
// ---- Store (to construct a damaged or future database). Other layers use Store.

class Statement;

// Owns one connection. Opens (creating the file if needed) with extended result codes on and
// nothing else configured: the pragmas are Store's choice.
class Database {
 public:
  explicit Database(const std::string& path);
  ~Database();
  Database(Database&& other) noexcept;
  Database& operator=(Database&& other) noexcept;
  Database(const Database&) = delete;
  Database& operator=(const Database&) = delete;

  // Runs one or more ;-separated statements that return nothing needed (DDL, pragmas).
  void exec(std::string_view sql);
  Statement prepare(std::string_view sql);

  std::int64_t last_insert_rowid() const;
  std::int64_t changes() const;        // rows changed by the last INSERT/UPDATE/DELETE
  bool in_transaction() const;
  std::string filename() const;        // "" for :memory: and temporary databases
  sqlite3* handle() const { return db_; }

 private:
  sqlite3* db_ = nullptr;
};

// One prepared statement; bind parameters by their 1-based index. Meant to be prepared once and
// reused: after use call reset() (or hold a StatementReset), so a cached SELECT never keeps a
// read snapshot open.
class Statement {
 public:
  Statement() = default;  // empty; assign a prepared one before use
  Statement(sqlite3* db, std::string_view sql);
  ~Statement();
  Statement(Statement&& other) noexcept;
  Statement& operator=(Statement&& other) noexcept;
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  Statement& bind(int index, std::int64_t value);
  Statement& bind(int index, int value);
  Statement& bind(int index, double value);
  Statement& bind(int index, std::string_view text);
  Statement& bind(int index, std::span<const std::byte> blob);
  Statement& bind(int index, std::nullptr_t);
  template <class T>
  Statement& bind(int index, const std::optional<T>& value) {
    return value ? bind(index, *value) : bind(index, nullptr);
  }

  // Advances: true when a row is ready to read, false when the statement is done.
  bool step();
  // Executes a statement that returns no row, then resets it (also when it fails).
  void run();
  // Rewinds and clears every binding. Safe to call at any time, any number of times.
  void reset() noexcept;

  bool column_is_null(int column) const;
  std::int64_t column_int64(int column) const;
  double column_double(int column) const;
  std::optional<double> column_optional_double(int column) const;
  std::string column_text(int column) const;
  std::optional<std::string> column_optional_text(int column) const;
  std::vector<std::byte> column_blob(int column) const;

  std::string sql() const;

 private:
  [[noreturn]] void fail(int rc, std::string_view doing) const;
  void check_bind(int rc, int index) const;

  sqlite3_stmt* stmt_ = nullptr;
};

// Resets a statement when the scope ends, whatever way it ends.
class StatementReset {
 public:
  explicit StatementReset(Statement& s) noexcept : s_(s) {}
  ~StatementReset() { s_.reset(); }
  StatementReset(const StatementReset&) = delete;
  StatementReset& operator=(const StatementReset&) = delete;

 private:
  Statement& s_;
};

// BEGIN IMMEDIATE: takes the write lock up front (waiting up to the busy timeout), so a
// transaction never fails half-way for want of the lock. Rolls back unless commit() was called.
class Transaction {
 public:
  explicit Transaction(Database& db);
  ~Transaction();
  Transaction(const Transaction&) = delete;
  Transaction& operator=(const Transaction&) = delete;

  void commit();

 private:
  Database& db_;
  bool committed_ = false;
};

// ---- Encoding of point sets: N*3 little-endian IEEE-754 doubles, x0 y0 z0 x1 y1 z1 ...
// ---- Exact: the bytes of each double are copied, never formatted or rounded.

std::vector<std::byte> encode_points(std::span<const engine::Vec3> points);
// Throws StoreError if the size is not a multiple of 24 bytes.
std::vector<engine::Vec3> decode_points(std::span<const std::byte> bytes);

// ---- Encoding of per-grain values: N little-endian IEEE-754 doubles, copied bit for bit.

std::vector<std::byte> encode_doubles(std::span<const double> values);
// Throws StoreError if the size is not a multiple of 8 bytes.
std::vector<double> decode_doubles(std::span<const std::byte> bytes);

// ---- The store.

inline constexpr int kSchemaVersion = 7;  // the newest schema this build knows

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
  // Schema 4: the cost predicted when the job was submitted (JSON text, server/cost.hpp); none
  // for jobs submitted before, or by a build that made no prediction.
  std::optional<std::string> prediction;
};

struct NewJob {
  std::string scene_given;
  std::string scene_resolved;
  std::uint64_t seed = 0;
  int realizations = 0;
  int taps = 0;
  int grains = 0;
  std::optional<std::string> prediction;  // valid JSON text, stored as given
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

// An observable computed after one tap of one realization (server/observe.hpp): its result as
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

// Not thread-safe: one thread at a time per Store (callers lock), even for the const reads,
// which reuse cached statements. For parallel access give each thread its own Store.
class Store {
 public:
  // Opens or creates the database at path (":memory:" for a private in-memory one), sets WAL,
  // synchronous=NORMAL, foreign keys and a 5 s busy timeout, and migrates the schema to
  // kSchemaVersion. Refuses a database written by a newer build (its user_version is higher).
  explicit Store(const std::string& path);
  ~Store();
  Store(Store&& other) noexcept;
  Store& operator=(Store&& other) noexcept;  // a moved-from Store may only be destroyed or assigned
  Store(const Store&) = delete;
  Store& operator=(const Store&) = delete;

  // Every write is one transaction.

  // A new job, status 'queued', created_at = now, with one 'queued' task per realization.
  // Returns its id. Throws, writing nothing, for a prediction that is not valid JSON.
  std::int64_t create_job(const NewJob& job);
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
  std::optional<std::int64_t> create_job_if_room(const NewJob& job, std::int64_t max_queued,
                                                 Created* created = nullptr);

  // ---- The single-process path (`taplab run`): create_job, mark_running, append_tap,
  // ---- finish_job. Its tasks are 'running' with no worker and no lease, so the queue never
  // ---- hands them to a worker.

  // queued -> running, started_at = now; the job's queued tasks become running, unleased.
  // Throws if the job does not exist or is not queued (for instance cancelled before a worker
  // claimed it).
  void mark_running(std::int64_t job);
  // status: 'done' (from running), 'failed' or 'cancelled' (from queued or running);
  // finished_at = now. The job's unfinished tasks end with the same status (and error, unless
  // done) and its checkpoints are deleted. Throws for any other status, or if the job already
  // finished.
  void finish_job(std::int64_t job, std::string_view status,
                  const std::optional<std::string>& error);
  // Adds to the job's cost counters. Counts must be >= 0, wall_seconds finite and >= 0.
  void add_cost(std::int64_t job, std::int64_t steps, std::int64_t particle_steps,
                double wall_seconds);
  // The tap's record and the unwrapped positions of every mobile grain after it, together or
  // not at all. Throws if (job, realization, tap) is already recorded (the first record stays),
  // if the job does not exist, or if any double of the record or the positions is not finite
  // (naming the field): nothing non-finite is ever stored.
  // `observables` are stored in the same transaction, with put_observable's checks (all of them
  // made before anything is written).
  void append_tap(std::int64_t job, const engine::TapRecord& rec,
                  std::span<const engine::Vec3> positions,
                  std::span<const ObservableInput> observables = {});
  // The centres of a realization's frozen floor grains. Throws if already stored for
  // (job, realization), if the job does not exist, or if any value is not finite.
  void put_floor(std::int64_t job, int realization, std::span<const engine::Vec3> floor);

  // ---- The job queue. A worker string names one live worker (e.g. "host:pid:thread/"): a
  // ---- worker holds a task while the task is 'running' with its name, lease or no lease.
  // ---- lease_seconds must be finite and > 0; worker must not be empty.

  // Atomically (one IMMEDIATE transaction) picks the first claimable task -- 'queued', or
  // 'running' with lease_until < now -- of a job that is neither ended nor cancel_requested,
  // ordered by job id then realization; sets it 'running', worker, lease_until = now +
  // lease_seconds, attempts += 1, started_at if unset; marks the job 'running' (started_at) if
  // it was 'queued'. Deletes the task's tap, positions and observables rows (with their per-grain
  // values) with tap > the checkpoint's tap (all of them, and the realization's floor, when there
  // is no checkpoint): they will be recomputed, so no tap is ever recorded twice. Also ends, as 'cancelled', every expired task
  // of a cancel_requested job (its worker died before it could stop), deriving the job's status.
  // Returns nullopt when nothing is claimable.
  std::optional<Claim> claim_task(std::string_view worker, double lease_seconds);
  // lease_until = now + lease_seconds. Throws LeaseLost if this worker no longer holds the task,
  // StoreError if there is no such task.
  void renew_lease(std::int64_t job, int realization, std::string_view worker,
                   double lease_seconds);
  // One transaction: the tap's record and positions (as append_tap, with the same checks),
  // taps_done = max(taps_done, rec.tap), the lease renewed, and -- when checkpoint is not empty
  // -- the task's checkpoint replaced by (rec.tap, checkpoint), and the tap's `observables`
  // (as put_observable, every check made before anything is written). The task is (job,
  // rec.realization). Throws LeaseLost (and writes nothing) if this worker no longer holds it.
  // A worker stores a tap's observables here rather than with put_observable afterwards: a tap
  // is then never recorded without them, and a worker that lost its lease writes none.
  void append_task_tap(std::int64_t job, const engine::TapRecord& rec,
                       std::span<const engine::Vec3> positions, std::string_view worker,
                       double lease_seconds, std::span<const std::byte> checkpoint = {},
                       std::span<const ObservableInput> observables = {});

  // ---- Observables (schema 3): one JSON result per (job, realization, tap, name), stored with
  // ---- the tap row and deleted with it (also by claim_task, beyond a checkpoint).

  // Stores one result in one transaction: `json` (must be valid JSON text; stored as given) and,
  // when per_grain is not empty, its per-grain values (N little-endian doubles, bit for bit).
  // NaN is allowed in per_grain and means "undefined for this grain" (e.g. cos alpha of a zero
  // displacement); +-infinity is refused, naming the index. Throws StoreError, writing nothing,
  // when (job, realization, tap, name) is already stored (the first result stays), when the tap
  // is not recorded (or the job does not exist), for an empty name, a negative realization or
  // tap, or JSON that is not valid.
  void put_observable(std::int64_t job, int realization, int tap, std::string_view name,
                      std::string_view json, std::span<const double> per_grain = {});
  // The stored results of a job, each filter optional; ordered by name, then tap, then
  // realization (the results one endpoint pools across realizations are adjacent).
  std::vector<ObservableRow> observables(std::int64_t job, std::optional<int> realization = {},
                                         std::optional<std::string> name = {},
                                         std::optional<int> tap = {}) const;
  // The per-grain values of one result; nullopt when none were stored (or no such result).
  std::optional<std::vector<double>> observable_grains(std::int64_t job, int realization, int tap,
                                                       std::string_view name) const;
  // What is stored for a job: (name, realization, tap, per_grain), ordered as observables().
  std::vector<ObservableKey> observable_index(std::int64_t job) const;
  // Ends the task this worker holds as 'done', 'failed' or 'cancelled' (the task keeps error)
  // and deletes its checkpoint; then, in the same transaction, derives the job: a failed task ->
  // job 'failed' with error "realization N: <error>" and every other unfinished task
  // 'cancelled'; every task done -> job 'done'; every task ended, some cancelled -> job
  // 'cancelled'. Returns the job's status afterwards. 'cancelled' is refused (StoreError,
  // nothing changed) unless the job has cancel_requested: a worker that merely stops (shutdown)
  // should let its lease lapse or call release_tasks_of. Throws LeaseLost if this worker no
  // longer holds the task.
  std::string finish_task(std::int64_t job, int realization, std::string_view worker,
                          std::string_view status, const std::optional<std::string>& error);
  // Sets cancel_requested and cancels the job's queued tasks; if then no task is running (a
  // queued job, or one whose remaining tasks were all waiting), the job is 'cancelled' at once.
  // Otherwise it stays 'running' until its workers, which poll cancel_requested, stop within a
  // tap and call finish_task(..., "cancelled"). Returns false, changing nothing, when the job had
  // already ended (done, failed or cancelled); true again for a repeated request. Throws
  // StoreError for an unknown job.
  bool request_cancel(std::int64_t job);
  // Throws StoreError for an unknown job. Stays true once requested, also after the job ended.
  bool cancel_requested(std::int64_t job) const;
  // Makes every 'running' task whose worker string starts with worker_prefix (non-empty)
  // claimable now (lease_until = 0). For a daemon restarting on a host after a crash: call it
  // before its own workers claim anything, with a prefix that cannot match another live
  // process. Returns how many tasks it released.
  int release_tasks_of(std::string_view worker_prefix);

  // Reads. Each one is a single statement, so it sees one consistent snapshot.

  // Ordered by realization; empty for an unknown job (and for a job migrated from schema 1).
  std::vector<TaskRow> tasks(std::int64_t job) const;
  // The task's latest checkpoint, and (if tap_out is not null) the tap it was taken after.
  std::optional<std::vector<std::byte>> checkpoint(std::int64_t job, int realization,
                                                   int* tap_out = nullptr) const;
  Counts counts() const;
  // status (if given) must be one of the five statuses.
  std::int64_t count_jobs(std::optional<std::string_view> status) const;

  std::optional<JobRow> job(std::int64_t id) const;
  // Newest first; status (if given) must be one of the five statuses. limit, offset >= 0.
  std::vector<JobRow> jobs(std::optional<std::string_view> status, int limit, int offset) const;
  // Ordered by realization, then tap; from_tap and to_tap are inclusive bounds.
  std::vector<engine::TapRecord> taps(std::int64_t job, std::optional<int> realization = {},
                                      std::optional<int> from_tap = {},
                                      std::optional<int> to_tap = {}) const;
  std::optional<std::vector<engine::Vec3>> positions(std::int64_t job, int realization,
                                                     int tap) const;
  std::optional<std::vector<engine::Vec3>> floor(std::int64_t job, int realization) const;
  // The most recent tap records -- highest job id first, then the highest taps -- of the tasks
  // whose worker string starts with worker_prefix (non-empty; e.g. "host/" for the daemons of one
  // machine), at most `limit` (>= 0). `grains`, when given, keeps only jobs of that grain count;
  // `threads`, only taps stepped by that many threads (a wall time means nothing without it).
  std::vector<TapCost> recent_tap_costs(std::string_view worker_prefix, std::optional<int> grains,
                                        int limit, std::optional<int> threads = {}) const;

  int schema_version() const;        // PRAGMA user_version
  std::string journal_mode() const;  // "wal" for files, "memory" for ":memory:"

  // ---- The write-ahead log. SQLite copies the WAL back into the database file (a WAL
  // ---- checkpoint, not the engine checkpoints above) in the commit that takes the log past
  // ---- wal_autocheckpoint pages (1000, ~4 MB, by default), with an fsync of both files: measured
  // ---- 15-35 ms inside that commit, on the thread that made it. The daemon moves the work to a
  // ---- thread of its own (ServeOptions::wal_checkpoint_seconds) and keeps a high bound here.

  // Pages past which a commit made through this connection checkpoints the WAL itself (0: never).
  void set_wal_autocheckpoint(int pages);
  struct WalCheckpoint {
    bool busy = false;         // another connection was checkpointing: nothing was done
    int log_frames = -1;       // frames in the WAL (-1: no WAL, e.g. ":memory:")
    int checkpointed = -1;     // of which are now in the database file
  };
  // A PASSIVE checkpoint now: copies as much of the WAL as it can without waiting for readers
  // or writers (they go on meanwhile). Throws StoreError on an I/O error.
  WalCheckpoint checkpoint_wal();

  // Replaces the clock (Unix seconds) of every time this Store writes or compares (created_at,
  // started_at, finished_at, leases); an empty function restores the system clock.
  void set_clock_for_tests(std::function<double()> clock);

 private:
  double now() const;
  std::int64_t insert_job(const NewJob& job);  // inside the caller's transaction
  void require_job_for_update(std::int64_t job, std::string_view doing,
                              std::string_view expected_status);
  void insert_tap_rows(std::int64_t job, const engine::TapRecord& rec,
                       std::span<const std::byte> data, std::string_view doing);
  void insert_observable_rows(std::int64_t job, int realization, int tap, std::string_view name,
                              std::string_view json, std::span<const double> per_grain,
                              std::string_view doing);
  [[noreturn]] void throw_not_held(std::int64_t job, int realization, std::string_view worker,
                                   std::string_view doing);
  std::string derive_job(std::int64_t job, double now);
  bool end_job(std::int64_t job, std::string_view status, const std::optional<std::string>& error,
               double now);

  // db_ first: members are destroyed in reverse order, so statements finalize before it closes.
  Database db_;
  Statement insert_job_;
  Statement mark_running_;
  Statement finish_job_;
  Statement add_cost_;
  Statement insert_tap_;
  Statement insert_positions_;
  Statement insert_floor_;
  Statement insert_observable_;
  Statement insert_observable_grains_;
  mutable Statement select_observables_;
  mutable Statement select_observable_grains_;
  mutable Statement select_observable_index_;
  Statement delete_observable_grains_after_;
  Statement delete_observables_after_;
  mutable Statement select_job_;
  mutable Statement select_status_;
  mutable Statement select_jobs_;
  mutable Statement select_jobs_by_status_;
  mutable Statement select_taps_;
  mutable Statement select_taps_of_realization_;
  mutable Statement select_positions_;
  mutable Statement select_floor_;
  mutable Statement select_recent_tap_costs_;
  Statement insert_task_;
  Statement start_job_tasks_;
  Statement end_job_tasks_;
  Statement delete_job_checkpoints_;
  Statement select_claimable_;
  Statement select_abandoned_;
  Statement claim_task_;
  Statement delete_positions_after_;
  Statement delete_taps_after_;
  Statement delete_floor_;
  Statement bump_taps_done_;
  Statement renew_lease_;
  Statement task_tap_;
  Statement upsert_checkpoint_;
  Statement end_held_task_;
  Statement end_task_;
  Statement delete_checkpoint_;
  Statement select_task_summary_;
  Statement select_first_failure_;
  Statement cancel_queued_tasks_;
  Statement set_cancel_requested_;
  Statement release_tasks_;
  mutable Statement select_task_holder_;
  mutable Statement select_job_flags_;
  mutable Statement select_tasks_;
  mutable Statement select_checkpoint_;
  mutable Statement select_counts_;
  mutable Statement count_jobs_;
  mutable Statement count_jobs_by_status_;
  mutable Statement user_version_;
  mutable Statement journal_mode_;
  std::function<double()> clock_;  // empty: the system clock
};

}  // namespace taplab::store
