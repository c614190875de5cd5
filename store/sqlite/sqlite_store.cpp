// The SQLite store: opening the file, and what its job store and task queue share -- the
// derivation of a job's status from its tasks', the tap and observable rows both append paths
// write, the clock -- and the WAL. The two interfaces' methods are in job_store.cpp and
// task_queue.cpp.
#include "store/sqlite/sqlite_store.hpp"

#include <sqlite3.h>

#include <tuple>
#include <utility>

#include "store/checks.hpp"
#include "store/codec.hpp"
#include "store/sqlite/statements.hpp"

namespace taplab::store {

namespace {
constexpr int kBusyTimeoutMs = 5000;
}  // namespace

using detail::is_end_status;
using detail::job_name;
using detail::task_name;
using detail::to_int;
using detail::unix_now;
using sqlite::check_version_known;
using sqlite::migrate;
using sqlite::read_user_version;

SqliteStore::SqliteStore(const std::string& path) : db_(path) {
  sqlite3_busy_timeout(db_.handle(), kBusyTimeoutMs);
  // Refuse a newer database before changing anything in it.
  check_version_known(read_user_version(db_), path);

  db_.exec("PRAGMA foreign_keys = ON");
  {
    Statement fk = db_.prepare("PRAGMA foreign_keys");
    StatementReset reset(fk);
    if (!fk.step() || fk.column_int64(0) != 1)
      throw StoreError("this SQLite build cannot enforce foreign keys");
  }
  std::string mode;
  {
    Statement wal = db_.prepare("PRAGMA journal_mode = WAL");
    StatementReset reset(wal);
    if (wal.step()) mode = wal.column_text(0);
  }
  // :memory: and temporary databases have no file to share and keep their own journal mode.
  if (!db_.filename().empty() && mode != "wal")
    throw StoreError("database '" + path + "': cannot use WAL (journal mode is '" + mode +
                     "'); is it on a network filesystem?");
  db_.exec("PRAGMA synchronous = NORMAL");  // durable with WAL against a crash of the process

  migrate(db_, path);
  j_ = std::make_unique<sqlite::JobStatements>(db_);
  q_ = std::make_unique<sqlite::QueueStatements>(db_);
}

SqliteStore::~SqliteStore() = default;
SqliteStore::SqliteStore(SqliteStore&& other) noexcept = default;
SqliteStore& SqliteStore::operator=(SqliteStore&& other) noexcept = default;

double SqliteStore::now() const { return clock_ ? clock_() : unix_now(); }

void SqliteStore::set_clock_for_tests(std::function<double()> clock) { clock_ = std::move(clock); }

// Called when an UPDATE of a job changed nothing: says why, inside the same transaction.
void SqliteStore::require_job_for_update(std::int64_t job, std::string_view doing,
                                   std::string_view expected_status) {
  StatementReset reset(j_->select_status);
  j_->select_status.bind(1, job);
  if (!j_->select_status.step()) throw StoreError(std::string(doing) + ": no " + job_name(job));
  throw StoreError(std::string(doing) + ": " + job_name(job) + " is '" +
                   j_->select_status.column_text(0) + "', must be " + std::string(expected_status));
}

// Called when an UPDATE of a task guarded by its holder changed nothing: says why.
void SqliteStore::throw_not_held(std::int64_t job, int realization, std::string_view worker,
                           std::string_view doing) {
  std::optional<detail::TaskHolder> task;
  {
    StatementReset reset(q_->select_task_holder);
    q_->select_task_holder.bind(1, job).bind(2, realization);
    if (q_->select_task_holder.step())
      task = detail::TaskHolder{q_->select_task_holder.column_text(0),
                                q_->select_task_holder.column_optional_text(1)};
  }
  detail::throw_not_held(job, realization, worker, doing, task);
}

// Ends a queued or running job (false if it is neither): the job row, its unfinished tasks
// (same status; the error too unless done) and its checkpoints. Inside the caller's transaction.
bool SqliteStore::end_job(std::int64_t job, std::string_view status,
                    const std::optional<std::string>& error, double now) {
  j_->finish_job.bind(1, job).bind(2, status).bind(3, now).bind(4, error).run();
  if (db_.changes() == 0) return false;
  q_->end_job_tasks.bind(1, job)
      .bind(2, status)
      .bind(3, now)
      .bind(4, status == "done" ? std::optional<std::string>() : error)
      .run();
  q_->delete_job_checkpoints.bind(1, job).run();
  return true;
}

// The job's status from its tasks', after a task ended. Inside the caller's transaction.
std::string SqliteStore::derive_job(std::int64_t job, double now) {
  std::string status;
  {
    StatementReset reset(j_->select_job_flags);
    j_->select_job_flags.bind(1, job);
    if (!j_->select_job_flags.step()) throw StoreError("no " + job_name(job));
    status = j_->select_job_flags.column_text(0);
  }
  if (is_end_status(status)) return status;

  std::int64_t total = 0, unfinished = 0, done = 0, failed = 0;
  {
    StatementReset reset(q_->select_task_summary);
    q_->select_task_summary.bind(1, job);
    if (!q_->select_task_summary.step()) throw StoreError("task summary returned no row");
    total = q_->select_task_summary.column_int64(0);
    unfinished = q_->select_task_summary.column_int64(1);
    done = q_->select_task_summary.column_int64(2);
    failed = q_->select_task_summary.column_int64(3);
  }

  std::string end;
  std::optional<std::string> error;
  if (failed > 0) {
    int realization = 0;
    std::optional<std::string> reason;
    {
      StatementReset reset(q_->select_first_failure);
      q_->select_first_failure.bind(1, job);
      if (!q_->select_first_failure.step()) throw StoreError("first failure returned no row");
      realization = to_int(q_->select_first_failure.column_int64(0), "realization");
      reason = q_->select_first_failure.column_optional_text(1);
    }
    // The other unfinished tasks stop: their workers' next write throws LeaseLost.
    q_->end_job_tasks.bind(1, job)
        .bind(2, std::string_view("cancelled"))
        .bind(3, now)
        .bind(4, detail::cancelled_by_failure(realization))
        .run();
    end = "failed";
    error = detail::failed_job_error(realization, reason);
  } else if (auto ended = detail::end_of_tasks(total, unfinished, done)) {
    std::tie(end, error) = *ended;
  } else {
    return status;
  }
  if (!end_job(job, end, error, now))
    throw StoreError("cannot end " + job_name(job) + " as '" + end + "' from '" + status + "'");
  return end;
}

// The taps and positions rows of a tap, inside the caller's transaction.
void SqliteStore::insert_tap_rows(std::int64_t job, const engine::TapRecord& rec,
                            std::span<const std::byte> data, std::string_view doing) {
  const std::string which = task_name(job, rec.realization) + " tap " + std::to_string(rec.tap);
  if (rec.threads < 1)
    throw StoreError(std::string(doing) + ": " + which + ": threads must be >= 1, got " +
                     std::to_string(rec.threads));
  try {
    j_->insert_tap.bind(1, job)
        .bind(2, rec.realization)
        .bind(3, rec.tap)
        .bind(4, rec.phi)
        .bind(5, rec.slab_lo)
        .bind(6, rec.slab_hi)
        .bind(7, rec.pulse_steps)
        .bind(8, rec.settle_steps)
        .bind(9, rec.settle_time)
        .bind(10, rec.kinetic_energy)
        .bind(11, rec.rotational_energy)
        .bind(12, rec.max_overlap)
        .bind(13, rec.wall_seconds)
        .bind(14, rec.threads)
        .bind(15, rec.sink_steps >= 0 ? std::optional<std::int64_t>(rec.sink_steps) : std::nullopt)
        .bind(16, rec.rattlers)
        .bind(17, rec.sleeping)
        .bind(18, rec.sleeping_at_rest)
        .run();
  } catch (const StoreError& e) {
    if (e.code() == SQLITE_CONSTRAINT_PRIMARYKEY)
      throw StoreError(std::string(doing) + ": " + which + " is already recorded", e.code());
    if (e.code() == SQLITE_CONSTRAINT_FOREIGNKEY)
      throw StoreError(std::string(doing) + ": no " + job_name(job), e.code());
    throw;
  }
  try {
    j_->insert_positions.bind(1, job).bind(2, rec.realization).bind(3, rec.tap).bind(4, data).run();
  } catch (const StoreError& e) {
    throw StoreError(std::string(doing) + ": positions of " + which + ": " + e.what(), e.code());
  }
}

// The observables and observable_grains rows of one result, inside the caller's transaction.
void SqliteStore::insert_observable_rows(std::int64_t job, int realization, int tap,
                                   std::string_view name, std::string_view json,
                                   std::span<const double> per_grain, std::string_view doing) {
  const std::string which = "observable '" + std::string(name) + "' of " +
                            task_name(job, realization) + " tap " + std::to_string(tap);
  try {
    j_->insert_observable.bind(1, job).bind(2, realization).bind(3, tap).bind(4, name).bind(5, json).run();
  } catch (const StoreError& e) {
    if (e.code() == SQLITE_CONSTRAINT_PRIMARYKEY)
      throw StoreError(std::string(doing) + ": " + which + " is already stored", e.code());
    if (e.code() == SQLITE_CONSTRAINT_FOREIGNKEY)
      throw StoreError(std::string(doing) + ": " + which + ": that tap is not recorded", e.code());
    if (e.code() == SQLITE_CONSTRAINT_CHECK)
      throw StoreError(std::string(doing) + ": " + which + ": the data is not valid JSON", e.code());
    throw;
  }
  if (per_grain.empty()) return;
  const std::vector<std::byte> bytes = encode_doubles(per_grain);
  j_->insert_observable_grains.bind(1, job).bind(2, realization).bind(3, tap).bind(4, name).bind(5, bytes).run();
}

int SqliteStore::schema_version() const {
  StatementReset reset(j_->user_version);
  if (!j_->user_version.step()) throw StoreError("PRAGMA user_version returned no row");
  return static_cast<int>(j_->user_version.column_int64(0));
}

void SqliteStore::set_wal_autocheckpoint(int pages) {
  if (pages < 0) throw StoreError("wal_autocheckpoint must be >= 0 pages");
  sqlite3_wal_autocheckpoint(db_.handle(), pages);
}

SqliteStore::WalCheckpoint SqliteStore::checkpoint_wal() {
  WalCheckpoint out;
  const int rc = sqlite3_wal_checkpoint_v2(db_.handle(), nullptr, SQLITE_CHECKPOINT_PASSIVE,
                                           &out.log_frames, &out.checkpointed);
  if (rc == SQLITE_BUSY) {
    out.busy = true;
    return out;
  }
  if (rc != SQLITE_OK)
    throw StoreError(std::string("WAL checkpoint: ") + sqlite3_errmsg(db_.handle()), rc);
  return out;
}

std::string SqliteStore::journal_mode() const {
  StatementReset reset(j_->journal_mode);
  if (!j_->journal_mode.step()) throw StoreError("PRAGMA journal_mode returned no row");
  return j_->journal_mode.column_text(0);
}

}  // namespace taplab::store
