// The SQLite store's prepared statements, in two sets: those on the job tables (jobs, taps,
// positions, floors, observables) and those on the queue's (tasks, checkpoints). Each set is
// prepared once per connection, by the file that uses it most (job_store.cpp, task_queue.cpp).
// Internal to store/sqlite/.
#pragma once

#include "store/sqlite/database.hpp"

namespace taplab::store::sqlite {

struct JobStatements {
  explicit JobStatements(Database& db);
  Statement insert_job;
  Statement mark_running;
  Statement finish_job;
  Statement add_cost;
  Statement insert_tap;
  Statement insert_positions;
  Statement insert_floor;
  Statement select_job;
  Statement select_status;
  Statement select_jobs;
  Statement select_jobs_by_status;
  Statement select_taps;
  Statement select_taps_of_realization;
  Statement select_positions;
  Statement select_floor;
  Statement select_recent_tap_costs;
  Statement insert_observable;
  Statement insert_observable_grains;
  Statement select_observables;
  Statement select_observable_grains;
  Statement select_observable_index;
  Statement delete_positions_after;
  Statement delete_taps_after;
  Statement delete_floor;
  Statement delete_observable_grains_after;
  Statement delete_observables_after;
  Statement set_cancel_requested;
  Statement select_job_flags;
  Statement select_counts;
  Statement count_jobs;
  Statement count_jobs_by_status;
  Statement select_jobs_of_owner;
  Statement count_jobs_of_owner;
  Statement user_version;
  Statement journal_mode;
  // sweeps (store/sqlite/sweeps.cpp)
  Statement insert_sweep;
  Statement insert_sweep_job;
  Statement select_sweep;
  Statement select_sweeps;
  Statement count_sweeps;
};

struct QueueStatements {
  explicit QueueStatements(Database& db);
  Statement insert_task;
  Statement start_job_tasks;
  Statement end_job_tasks;
  Statement delete_job_checkpoints;
  Statement select_claimable;
  Statement select_abandoned;
  Statement claim_task;
  Statement bump_taps_done;
  Statement renew_lease;
  Statement task_tap;
  Statement upsert_checkpoint;
  Statement end_held_task;
  Statement end_task;
  Statement delete_checkpoint;
  Statement select_task_summary;
  Statement select_first_failure;
  Statement cancel_queued_tasks;
  Statement release_held_task;
  Statement release_tasks;
  Statement select_task_holder;
  Statement select_tasks;
  Statement select_checkpoint;
};

}  // namespace taplab::store::sqlite
