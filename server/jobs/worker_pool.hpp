// The worker pool: threads that claim tasks (one realization of one job) from the store, run them
// on the engine tap by tap, and append every tap's record (and, every few taps, a checkpoint of
// the full state) in one transaction. Never runs on an HTTP thread.
#pragma once

#include <atomic>
#include <condition_variable>
#include <functional>
#include <cstdint>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "server/http/metrics.hpp"

namespace taplab::store {
class Store;
struct Claim;
}  // namespace taplab::store

namespace taplab::server {

// The bound past which one of the daemon's own commits checkpoints the store's WAL itself, when
// the daemon's checkpoint thread runs (ServeOptions::wal_checkpoint_seconds): 64 MB of log, which
// only a stalled checkpoint thread lets it reach.
inline constexpr int kDaemonWalAutocheckpointPages = 16384;

struct WorkerOptions {
  std::string db;
  int workers = 1;
  int threads_per_worker = 1;
  int checkpoint_every = 5;     // taps between checkpoints (tap 0 is always checkpointed)
  double lease_seconds = 30.0;  // a task whose worker stops renewing is claimed again after this
  std::string id_prefix;        // "host/pid/": worker k is id_prefix + k
  // Pages past which a worker's own commit checkpoints the store's WAL (Store::
  // set_wal_autocheckpoint); -1 leaves SQLite's 1000. The daemon, which checkpoints on a
  // thread of its own, sets a high bound that only a stalled checkpoint thread lets a log reach.
  int wal_autocheckpoint = -1;
  // Tests only: called before each record a task runs (job, realization, tap); what it throws is
  // handled as a fault of the worker's own.
  std::function<void(std::int64_t, int, int)> before_tap_for_tests;
};

// Worker names are "host/pid/k": the host's prefix "host/" (its taps give the cost model this
// machine's speed), the process's "host/pid/".
std::string host_worker_prefix();
std::string process_worker_prefix();

// Gives back (TaskQueue::release_tasks_of) every running task held by a worker of this host whose
// process is no longer alive -- or has this process's own pid, which before our workers start can
// only be an earlier process's (a container's first process is pid 1 on every start). Returns how
// many tasks it released. Call before this process's workers claim anything.
int release_tasks_of_dead_processes(store::Store& db, const std::string& host_prefix);

class WorkerPool {
 public:
  WorkerPool(WorkerOptions options, Metrics& metrics);
  ~WorkerPool();

  void start();
  void notify();                      // new work may be queued
  // Every worker's latest claim found nothing to claim, and none is running a task.
  bool idle() const;
  void cancel(std::int64_t job);      // prompt in-process cancellation (the store holds the flag too)
  // Stops claiming; running tasks finish their current tap, write a checkpoint and are released
  // for the next daemon to resume. Blocks until every worker has stopped.
  void stop();

 private:
  void work(int k);
  void run_task(const std::string& worker, store::Store& db, const store::Claim& claim);
  bool job_cancelled(std::int64_t job);

  WorkerOptions opt_;
  Metrics& metrics_;
  std::vector<std::thread> threads_;
  std::atomic<bool> stopping_{false};
  std::mutex mu_;
  std::condition_variable cv_;
  std::set<std::int64_t> cancelled_;
  std::uint64_t wakeups_ = 0;
  std::atomic<int> waiting_{0};  // workers whose latest claim found nothing
};

}  // namespace taplab::server
