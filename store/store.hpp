// The store: a job store and the task queue over its jobs, in one backend, and the one place
// that picks the backend from where the store is. Other layers include this header (or only
// job_store.hpp when they read results) and never name a backend; only store/ talks SQL.
#pragma once

#include <memory>
#include <string>
#include <string_view>

#include "store/job_store.hpp"
#include "store/records.hpp"
#include "store/task_queue.hpp"

namespace taplab::store {

// Both interfaces on one connection, so that a write of one (a claimed task's tap) and a read of
// the other (the job's taps) see the same data.
class Store : public JobStore, public TaskQueue {
 public:
  ~Store() override = default;
};

struct OpenOptions {
  // SQLite: pages past which a commit made through this connection checkpoints the WAL itself
  // (0: never; -1 leaves SQLite's 1000). Ignored by backends without a WAL of their own.
  int wal_autocheckpoint = -1;
};

// Opens the store at `location`: "postgresql://…" or "postgres://…" (a libpq connection URI)
// opens the PostgreSQL store, the lab-wide queue; a file path (created if missing) or ":memory:"
// opens the embedded SQLite store. Throws StoreError when it cannot be opened, naming the
// location (without a password).
std::unique_ptr<Store> open_store(const std::string& location, const OpenOptions& options = {});

// Whether open_store opens `location` with the PostgreSQL store.
bool is_postgres_location(std::string_view location);

}  // namespace taplab::store
