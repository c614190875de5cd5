// The job store and the task queue on one SQLite file: the embedded store, and the default.
//
// The file is shared: several SqliteStore objects (threads of one process, or several processes)
// may open the same database at once. WAL lets readers run while one writer commits; the busy
// timeout makes a second writer wait its turn instead of failing. One object, however, is used by
// one thread at a time (callers lock): it caches prepared statements, which are not reentrant.
// A SQLite file on a network filesystem is unsafe; a lab-wide queue needs a server database.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "store/sqlite/database.hpp"
#include "store/sqlite/migrations.hpp"
#include "store/store.hpp"

namespace taplab::store {

namespace sqlite {
struct JobStatements;
struct QueueStatements;
}  // namespace sqlite

class SqliteStore final : public Store {
 public:
  // Opens or creates the database at path (":memory:" for a private in-memory one), sets WAL,
  // synchronous=NORMAL, foreign keys and a 5 s busy timeout, and migrates the schema to
  // kSchemaVersion. Refuses a database written by a newer build (its user_version is higher).
  explicit SqliteStore(const std::string& path);
  ~SqliteStore() override;
  SqliteStore(SqliteStore&& other) noexcept;
  // A moved-from SqliteStore may only be destroyed or assigned.
  SqliteStore& operator=(SqliteStore&& other) noexcept;
  SqliteStore(const SqliteStore&) = delete;
  SqliteStore& operator=(const SqliteStore&) = delete;

  // ---- JobStore (store/job_store.hpp says what each one does). Every write is one transaction.

  std::int64_t create_job(const NewJob& job) override;
  std::optional<std::int64_t> create_job_if_room(const NewJob& job, std::int64_t max_queued,
                                                 Created* created = nullptr) override;

  std::optional<std::int64_t> create_sweep_if_room(const NewSweep& sweep,
                                                   std::int64_t max_queued) override;
  std::optional<SweepRow> sweep(std::int64_t id) const override;
  std::vector<SweepRow> sweeps(int limit, int offset) const override;
  std::int64_t count_sweeps() const override;

  void mark_running(std::int64_t job) override;
  void finish_job(std::int64_t job, std::string_view status,
                  const std::optional<std::string>& error) override;
  void add_cost(std::int64_t job, std::int64_t steps, std::int64_t particle_steps,
                double wall_seconds) override;
  void append_tap(std::int64_t job, const engine::TapRecord& rec,
                  std::span<const engine::Vec3> positions,
                  std::span<const ObservableInput> observables = {}) override;
  void put_floor(std::int64_t job, int realization, std::span<const engine::Vec3> floor) override;

  void put_observable(std::int64_t job, int realization, int tap, std::string_view name,
                      std::string_view json, std::span<const double> per_grain = {}) override;
  std::vector<ObservableRow> observables(std::int64_t job, std::optional<int> realization = {},
                                         std::optional<std::string> name = {},
                                         std::optional<int> tap = {}) const override;
  std::optional<std::vector<double>> observable_grains(std::int64_t job, int realization, int tap,
                                                       std::string_view name) const override;
  std::vector<ObservableKey> observable_index(std::int64_t job) const override;

  Counts counts() const override;
  std::int64_t count_jobs(std::optional<std::string_view> status,
                          std::optional<std::string_view> owner = {}) const override;

  std::optional<JobRow> job(std::int64_t id) const override;
  std::vector<JobRow> jobs(std::optional<std::string_view> status, int limit, int offset,
                           std::optional<std::string_view> owner = {}) const override;
  std::vector<engine::TapRecord> taps(std::int64_t job, std::optional<int> realization = {},
                                      std::optional<int> from_tap = {},
                                      std::optional<int> to_tap = {}) const override;
  std::optional<std::vector<engine::Vec3>> positions(std::int64_t job, int realization,
                                                     int tap) const override;
  std::optional<std::vector<engine::Vec3>> floor(std::int64_t job, int realization) const override;
  std::vector<TapCost> recent_tap_costs(std::string_view worker_prefix, std::optional<int> grains,
                                        int limit, std::optional<int> threads = {}) const override;

  int schema_version() const override;

  // ---- TaskQueue (store/task_queue.hpp)

  std::optional<Claim> claim_task(std::string_view worker, double lease_seconds) override;
  void renew_lease(std::int64_t job, int realization, std::string_view worker,
                   double lease_seconds) override;
  void append_task_tap(std::int64_t job, const engine::TapRecord& rec,
                       std::span<const engine::Vec3> positions, std::string_view worker,
                       double lease_seconds, std::span<const std::byte> checkpoint = {},
                       std::span<const ObservableInput> observables = {}) override;

  std::string finish_task(std::int64_t job, int realization, std::string_view worker,
                          std::string_view status,
                          const std::optional<std::string>& error) override;
  void release_task(std::int64_t job, int realization, std::string_view worker,
                    std::string_view error) override;
  bool request_cancel(std::int64_t job) override;
  bool cancel_requested(std::int64_t job) const override;
  int release_tasks_of(std::string_view worker_prefix) override;

  std::vector<TaskRow> tasks(std::int64_t job) const override;
  std::optional<std::vector<std::byte>> checkpoint(std::int64_t job, int realization,
                                                   int* tap_out = nullptr) const override;

  void set_clock_for_tests(std::function<double()> clock) override;

  std::string journal_mode() const;  // "wal" for files, "memory" for ":memory:"

  // ---- The write-ahead log. SQLite copies the WAL back into the database file (a WAL
  // ---- checkpoint, not the engine checkpoints above) in the commit that takes the log past
  // ---- wal_autocheckpoint pages (1000, ~4 MB, by default), with an fsync of both files: measured
  // ---- 15-35 ms inside that commit, on the thread that made it. The daemon moves the work to a
  // ---- thread of its own (ServeOptions::wal_checkpoint_seconds) and keeps a high bound here.

  // Pages past which a commit made through this connection checkpoints the WAL itself (0: never).
  void set_wal_autocheckpoint(int pages);
  struct WalCheckpoint {
    bool busy = false;      // another connection was checkpointing: nothing was done
    int log_frames = -1;    // frames in the WAL (-1: no WAL, e.g. ":memory:")
    int checkpointed = -1;  // of which are now in the database file
  };
  // A PASSIVE checkpoint now: copies as much of the WAL as it can without waiting for readers
  // or writers (they go on meanwhile). Throws StoreError on an I/O error.
  WalCheckpoint checkpoint_wal();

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
  std::unique_ptr<sqlite::JobStatements> j_;
  std::unique_ptr<sqlite::QueueStatements> q_;
  std::function<double()> clock_;  // empty: the system clock
};

}  // namespace taplab::store
