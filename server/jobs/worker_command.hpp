// `taplab worker`: a process that only runs the queue's tasks -- the shared queue's compute on any
// host, next to a daemon (`taplab serve --workers 0`) that answers the HTTP API on another.
#pragma once

#include <string>

namespace taplab::server {

struct WorkerCommandOptions {
  std::string store;            // where the queue is: a postgresql:// URL (or an SQLite file)
  int workers = 1;              // tasks run side by side
  int threads = 1;              // threads that share one task's steps (the same bits for any)
  int checkpoint_every = 5;     // taps between checkpoints
  double lease_seconds = 30.0;  // another worker resumes a task this long after its last renewal
  // Exit once nothing is claimable and no task is running (a batch job's worker: a Slurm array
  // element ends when the queue is drained).
  bool exit_when_idle = false;
};

// Runs until SIGTERM or SIGINT (running tasks finish their tap, checkpoint and are released for
// the next worker) or, with exit_when_idle, until the queue has nothing left to claim. Returns
// the exit code.
int worker_command(const WorkerCommandOptions& options);

}  // namespace taplab::server
