// The job store and the task queue on a PostgreSQL database: the lab-wide queue, shared by a
// daemon and any number of `taplab worker` processes on any number of hosts.
//
// Opened by store::open_store for a location "postgresql://…" (or "postgres://…"), a libpq
// connection URI. One object is one connection and is used by one thread at a time (callers
// lock); give each thread its own. Behaviour is that of the SQLite store, call for call (the
// store and queue test suites run against both), with what a server database adds:
//  - Workers claim with SELECT … FOR UPDATE SKIP LOCKED: claimers never wait for each other and
//    never take the same task.
//  - Every transaction that changes a task's status or derives its job's first locks the job's row
//    (FOR NO KEY UPDATE, which the tap rows' foreign keys do not conflict with): the last two
//    tasks of a job finishing at once on two hosts serialize, and the second sees the first.
//  - Times (created_at, leases) are the database server's clock, not each host's: hosts whose
//    clocks disagree do not take each other's leased tasks.
//  - A transaction the server aborts as a deadlock or a serialization failure is retried.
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

#include "store/store.hpp"

namespace pqxx {
class transaction_base;
}

namespace taplab::store {

namespace postgres {
struct Connection;
}

class PgStore final : public Store {
 public:
  // Connects to `url` and migrates the schema to the newest version this build knows (under an
  // advisory lock, so that several processes starting at once migrate once). Refuses a database
  // written by a newer build. Throws StoreError naming the URL without its password.
  explicit PgStore(const std::string& url);
  ~PgStore() override;
  PgStore(const PgStore&) = delete;
  PgStore& operator=(const PgStore&) = delete;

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

 private:
  using Tx = pqxx::transaction_base;
  double now(Tx& tx) const;
  std::int64_t insert_job(Tx& tx, const NewJob& job, double now);
  std::int64_t count_queued(Tx& tx) const;
  [[noreturn]] void throw_job_not_updated(Tx& tx, std::int64_t job, std::string_view doing,
                                          std::string_view expected_status) const;
  [[noreturn]] void throw_not_held(Tx& tx, std::int64_t job, int realization,
                                   std::string_view worker, std::string_view doing) const;
  std::optional<std::string> lock_job(Tx& tx, std::int64_t job) const;
  bool end_job(Tx& tx, std::int64_t job, std::string_view status,
               const std::optional<std::string>& error, double now);
  std::string derive_job(Tx& tx, std::int64_t job, double now);
  void insert_tap_rows(Tx& tx, std::int64_t job, const engine::TapRecord& rec,
                       std::span<const std::byte> data, std::string_view doing);
  void insert_observable_rows(Tx& tx, std::int64_t job, int realization, int tap,
                              std::string_view name, std::string_view json,
                              std::span<const double> per_grain, std::string_view doing);
  std::optional<JobRow> read_job_row(Tx& tx, std::int64_t id) const;
  std::vector<TaskRow> read_tasks(Tx& tx, std::int64_t job) const;

  // Runs f(tx) in one transaction and commits; retries a deadlock or serialization failure;
  // every libpqxx error becomes a StoreError naming `doing` (code: the SQLSTATE, nonzero).
  template <class F>
  auto write(std::string_view doing, F&& f);
  // Runs f(tx) on a read-only transaction (one snapshot).
  template <class F>
  auto read(std::string_view doing, F&& f) const;

  std::unique_ptr<postgres::Connection> c_;
  std::function<double()> clock_;  // empty: the database server's clock
};

}  // namespace taplab::store
