#include "server/jobs/worker_pool.hpp"

#include <chrono>
#include <csignal>
#include <cerrno>
#include <fstream>
#include <set>
#include <unistd.h>
#include <iostream>
#include <memory>
#include <sstream>

#include "api/scene_json.hpp"
#include "engine/checkpoint.hpp"
#include "engine/protocol.hpp"
#include "server/log.hpp"
#include "server/jobs/stored_pack.hpp"
#include "server/jobs/tap_runner.hpp"
#include "store/store.hpp"

namespace taplab::server {

namespace {

using Clock = std::chrono::steady_clock;

double seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

// A task claimed more than this many times in a row without getting further than before
// (TaskRow::stalled) keeps killing its workers: fail it. Claims after progress do not count, so
// a daemon killed any number of times while its tasks move on fails nothing.
constexpr int kMaxStalledClaims = 4;

}  // namespace

std::string host_worker_prefix() {
  char host[256] = "host";
  gethostname(host, sizeof host - 1);
  return std::string(host) + "/";
}

std::string process_worker_prefix() { return host_worker_prefix() + std::to_string(getpid()) + "/"; }

namespace {

// Whether a process with this pid may still be running workers. kill(pid, 0) alone took EPERM (a
// live process of another user) for dead, and a zombie (exited, not yet reaped by its parent) for
// alive.
bool process_alive(pid_t pid) {
  if (kill(pid, 0) != 0) return errno == EPERM;
  std::ifstream stat("/proc/" + std::to_string(pid) + "/stat");
  std::string line;
  if (!std::getline(stat, line)) return true;  // no /proc: trust kill()
  const auto close = line.rfind(')');          // "pid (comm) S ...": comm may hold spaces
  if (close == std::string::npos || close + 2 >= line.size()) return true;
  const char state = line[close + 2];
  return state != 'Z' && state != 'X';
}

}  // namespace

int release_tasks_of_dead_processes(store::Store& db, const std::string& prefix) {
  // Each dead process's prefix is released once, so the count counts each task once.
  std::set<pid_t> gone;
  for (const auto& job : db.jobs(std::string_view("running"), 100000, 0))
    for (const auto& t : db.tasks(job.id)) {
      if (t.status != "running" || !t.worker || t.worker->rfind(prefix, 0) != 0) continue;
      const std::string rest = t.worker->substr(prefix.size());
      const pid_t pid = static_cast<pid_t>(std::atol(rest.c_str()));
      if (pid > 0 && (pid == getpid() || !process_alive(pid))) gone.insert(pid);
    }
  int released = 0;
  for (const pid_t pid : gone) released += db.release_tasks_of(prefix + std::to_string(pid) + "/");
  return released;
}

WorkerPool::WorkerPool(WorkerOptions options, Metrics& metrics)
    : opt_(std::move(options)), metrics_(metrics) {}

WorkerPool::~WorkerPool() { stop(); }

void WorkerPool::start() {
  for (int k = 0; k < opt_.workers; ++k) threads_.emplace_back([this, k] { work(k); });
}

bool WorkerPool::idle() const { return waiting_.load() == opt_.workers; }

void WorkerPool::notify() {
  {
    std::lock_guard lock(mu_);
    ++wakeups_;
  }
  cv_.notify_all();
}

void WorkerPool::cancel(std::int64_t job) {
  std::lock_guard lock(mu_);
  cancelled_.insert(job);
}

bool WorkerPool::job_cancelled(std::int64_t job) {
  std::lock_guard lock(mu_);
  return cancelled_.count(job) > 0;
}

void WorkerPool::stop() {
  if (stopping_.exchange(true)) {
    for (auto& t : threads_)
      if (t.joinable()) t.join();
    return;
  }
  // Taking the lock orders this after any worker's check of the wait predicate: without it a
  // worker between its check and its wait missed the notification and slept out its timeout.
  { std::lock_guard lock(mu_); }
  cv_.notify_all();
  for (auto& t : threads_)
    if (t.joinable()) t.join();
  threads_.clear();
  try {
    const int released = store::open_store(opt_.db)->release_tasks_of(opt_.id_prefix);
    if (released > 0)
      log_line("released " + std::to_string(released) + " running task(s) for the next start");
  } catch (const std::exception& e) {
    log_line(std::string("could not release tasks: ") + e.what());
  }
}

void WorkerPool::work(int k) {
  const std::string worker = opt_.id_prefix + std::to_string(k);
  std::unique_ptr<store::Store> db;
  bool waiting = false;  // counted in waiting_
  while (!stopping_) {
    try {
      if (!db) db = store::open_store(opt_.db, {.wal_autocheckpoint = opt_.wal_autocheckpoint});
      std::optional<store::Claim> claim = db->claim_task(worker, opt_.lease_seconds);
      if (!claim) {
        if (!waiting) waiting_.fetch_add(1);
        waiting = true;
        std::unique_lock lock(mu_);
        const std::uint64_t seen = wakeups_;
        cv_.wait_for(lock, std::chrono::milliseconds(500),
                     [&] { return stopping_ || wakeups_ != seen; });
        continue;
      }
      if (waiting) waiting_.fetch_sub(1);
      waiting = false;
      run_task(worker, *db, *claim);
    } catch (const std::exception& e) {
      log_line(worker + ": " + e.what());
      db.reset();  // reopen on the next round
      std::unique_lock lock(mu_);
      cv_.wait_for(lock, std::chrono::seconds(1), [&] { return stopping_.load(); });
    }
  }
}

void WorkerPool::run_task(const std::string& worker, store::Store& db, const store::Claim& claim) {
  const std::int64_t job = claim.job;
  const int r = claim.realization;
  const std::string who = "job " + std::to_string(job) + " r" + std::to_string(r);
  const engine::Scene scene = api::parse_scene(claim.scene_resolved);
  const bool tap_protocol = scene.protocol.type == engine::ProtocolType::tap;

  // Renew the lease and look for a cancellation about once a second, from inside the engine's
  // loops, so a running task stops within a tap.
  auto last_poll = Clock::now();
  auto cancel_check = [&]() -> bool {
    if (job_cancelled(job)) return true;
    const auto now = Clock::now();
    if (now - last_poll < std::chrono::seconds(1)) return false;
    last_poll = now;
    db.renew_lease(job, r, worker, opt_.lease_seconds);  // store::LeaseLost: abandon the task
    return db.cancel_requested(job);
  };

  auto checkpoint_bytes = [&](const engine::Realization& real, int tap) {
    const auto t0 = Clock::now();
    std::vector<std::byte> bytes = engine::encode_checkpoint(engine::make_checkpoint(real, tap));
    metrics_.checkpoint_written(seconds(Clock::now() - t0), bytes.size());
    return bytes;
  };

  // A tap's record, positions, observables and checkpoint go into one transaction.
  auto store_tap = [&](engine::Realization& real, const TapResult& t, bool checkpoint) {
    for (const std::string& e : t.observable_errors)
      log_line(who + ": tap " + std::to_string(t.record.tap) + ": " + e);
    const std::vector<std::byte> ck = checkpoint ? checkpoint_bytes(real, t.record.tap)
                                                 : std::vector<std::byte>{};
    db.append_task_tap(job, t.record, t.mobile, worker, opt_.lease_seconds, ck, t.observables);
    db.add_cost(job, t.steps, t.steps * scene.grains.count, t.record.wall_seconds);
    metrics_.tap_finished(t.steps * scene.grains.count, t.record.wall_seconds);
  };
  // How a fault ends the claim: the task fails with the reason, or goes back to the queue with
  // it, to be retried from its checkpoint.
  auto fail = [&](const std::string& why) {
    const std::string status = db.finish_task(job, r, worker, "failed", why);
    log_line(who + ": failed: " + why + "; job " + std::to_string(job) + " is " + status);
  };
  auto release = [&](const std::string& why) {
    db.release_task(job, r, worker, why);
    log_line(who + ": " + why + "; released, to be retried from its checkpoint");
  };

  try {
    for (const auto& t : db.tasks(job))
      if (t.realization == r && t.stalled > kMaxStalledClaims) {
        const std::string why =
            "claimed " + std::to_string(t.stalled) +
            " times in a row without getting further than before" +
            (t.error ? "; last error: " + *t.error
                     : " (its workers died each time: a crash that repeats itself?)");
        log_line(who + ": " + why);
        db.finish_task(job, r, worker, "failed", why);
        return;
      }
    std::unique_ptr<engine::Realization> real;
    std::unique_ptr<TapRunner> runner;
    if (claim.checkpoint_tap) {
      const int c = *claim.checkpoint_tap;
      const engine::Checkpoint ck = engine::decode_checkpoint(claim.checkpoint);
      if (ck.realization != r || ck.tap != c)
        throw std::runtime_error("checkpoint of realization " + std::to_string(ck.realization) +
                                 " after tap " + std::to_string(ck.tap) + " stored for realization " +
                                 std::to_string(r) + " after tap " + std::to_string(c));
      real = std::make_unique<engine::Realization>(scene, ck);
      std::vector<engine::Vec3> after, before;
      if (auto p = db.positions(job, r, c)) after = std::move(*p);
      if (c >= 1)
        if (auto p = db.positions(job, r, c - 1)) before = std::move(*p);
      runner = std::make_unique<TapRunner>(scene, *real, c, std::move(after), std::move(before));
      log_line(who + ": resumed from the checkpoint after tap " + std::to_string(c) + " (" +
               worker + ")");
    } else {
      log_line(who + (claim.resumed ? ": restarted from the beginning (" : ": started (") +
               worker + ")");
      real = std::make_unique<engine::Realization>(with_stored_pack(scene, db, r), r);
      if (!db.floor(job, r)) db.put_floor(job, r, real->floor());
    }
    real->set_cancel_check(cancel_check);
    // The realization's steps are shared by this many threads: the same bits for any count.
    real->simulation().set_threads(opt_.threads_per_worker);
    if (!runner) runner = std::make_unique<TapRunner>(scene, *real);
    // The state the next tap starts from is in a checkpoint: after tap 0, after a resume, and
    // after every checkpointed tap. A stop that finds it so returns at once, before the next tap.
    bool checkpointed = true;
    while (!runner->done()) {
      const int n = runner->next_tap();
      if (n >= 1 && stopping_ && checkpointed) {
        log_line(who + ": stopping before tap " + std::to_string(n) + " (tap " +
                 std::to_string(n - 1) + " is checkpointed)");
        return;  // released by stop(); the next daemon resumes it
      }
      if (opt_.before_tap_for_tests) opt_.before_tap_for_tests(job, r, n);
      const TapResult t = runner->next();
      const bool last = runner->done();
      // Read once: a stop arriving between two reads would return after a tap recorded without
      // its checkpoint.
      const bool stop_now = stopping_;
      // Tap 0 always; a run protocol's one record never (nothing follows it).
      const bool checkpoint =
          tap_protocol && (n == 0 || (!last && (stop_now || n % opt_.checkpoint_every == 0)));
      store_tap(*real, t, checkpoint);
      checkpointed = checkpoint;
      if (n >= 1 && stop_now && !last) {
        log_line(who + ": stopping after tap " + std::to_string(n) + " (checkpointed)");
        return;  // released by stop(); the next daemon resumes it
      }
    }
    const std::string status = db.finish_task(job, r, worker, "done", std::nullopt);
    log_line(who + ": done; job " + std::to_string(job) + " is " + status);
  } catch (const engine::Cancelled&) {
    try {
      const std::string status = db.finish_task(job, r, worker, "cancelled", std::nullopt);
      log_line(who + ": cancelled; job " + std::to_string(job) + " is " + status);
    } catch (const store::LeaseLost&) {
      log_line(who + ": cancelled (the job had already ended)");
    }
  } catch (const store::LeaseLost& e) {
    log_line(who + ": lost its lease, abandoned (" + e.what() + ")");
  } catch (const engine::SimulationError& e) {
    // The engine is deterministic: from the same checkpoint it would fail the same way again.
    fail(e.what());
  } catch (const store::StoreError& e) {
    // The store refused what this tap would write (code 0: a non-finite value, an observable it
    // cannot take): the replay from the checkpoint computes the same bits and is refused again.
    // The backend failing (busy, I/O, full) may not happen again.
    if (e.code() == 0) fail(std::string("the store refused this realization's results: ") + e.what());
    else release(e.what());
  } catch (const std::exception& e) {
    // Anything else (memory, a fault of this worker) may not come again: the next claim retries
    // from the checkpoint. Claims that get no further are counted (TaskRow::stalled) and end the
    // task, with this reason.
    release(e.what());
  }
}

}  // namespace taplab::server
