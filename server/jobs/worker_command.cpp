#include "server/jobs/worker_command.hpp"

#include <pthread.h>

#include <chrono>
#include <csignal>
#include <atomic>
#include <thread>

#include "server/http/metrics.hpp"
#include "server/jobs/worker_pool.hpp"
#include "server/log.hpp"
#include "store/store.hpp"

namespace taplab::server {

int worker_command(const WorkerCommandOptions& options) {
  // Signals go to one thread that waits for them; the others never see them.
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGTERM);
  sigaddset(&set, SIGINT);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
  signal(SIGPIPE, SIG_IGN);
  signal(SIGXFSZ, SIG_IGN);  // a file-size limit fails writes (as a full disk does), not the process

  WorkerOptions wo;
  wo.db = options.store;
  wo.workers = options.workers;
  wo.threads_per_worker = options.threads;
  wo.checkpoint_every = options.checkpoint_every;
  wo.lease_seconds = options.lease_seconds;
  wo.id_prefix = process_worker_prefix();
  try {
    // Creates and migrates the store if this is its first user; gives back what a dead process of
    // this host held.
    const auto db = store::open_store(options.store);
    if (const int released = release_tasks_of_dead_processes(*db, host_worker_prefix()); released > 0)
      log_line("resuming " + std::to_string(released) + " task(s) left by a process that stopped");
  } catch (const std::exception& e) {
    log_line(std::string("cannot start: ") + e.what());
    return 1;
  }

  Metrics metrics;
  WorkerPool pool(wo, metrics);
  std::atomic<bool> stop{false};
  std::thread waiter([&] {
    int sig = 0;
    sigwait(&set, &sig);
    if (!stop.exchange(true))
      log_line(std::string("received ") + (sig == SIGTERM ? "SIGTERM" : "SIGINT") +
               ": running taps finish and checkpoint");
  });
  pool.start();
  log_line("taplab worker " + wo.id_prefix + " on " + (store::is_postgres_location(options.store)
                                                          ? std::string("a PostgreSQL store")
                                                          : options.store) +
           " with " + std::to_string(options.workers) + " worker(s) x " +
           std::to_string(options.threads) + " thread(s)");
  // Idle twice in a row, a second apart: a worker between two claims is not mistaken for idle.
  int idle_polls = 0;
  while (!stop) {
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    if (!options.exit_when_idle) continue;
    idle_polls = pool.idle() ? idle_polls + 1 : 0;
    if (idle_polls >= 3) {
      log_line("nothing left to claim: exiting (--exit-when-idle)");
      break;
    }
  }
  pool.stop();
  if (!stop.exchange(true)) pthread_kill(waiter.native_handle(), SIGTERM);  // wakes the waiter
  waiter.join();
  log_line("stopped");
  return 0;
}

}  // namespace taplab::server
