// Tests of the job queue of schema 2: migration from schema 1, tasks, claims and leases (with a
// test clock, never a sleep), resuming from a checkpoint, the derivation of a job's status from
// its tasks', cancellation, releasing a dead daemon's tasks, counts, and concurrent claims.
#include "store/codec.hpp"
#include "store/sqlite/sqlite_store.hpp"
#include "store/store.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <string_view>
#include <thread>
#include <utility>
#include <vector>

#include "tests/store/helpers.hpp"

namespace taplab::store {
namespace {

using engine::TapRecord;
using engine::Vec3;
using namespace taplab::store::test;

constexpr double kT0 = 1000.0;  // [s] the test clock's start

NewJob job_with(int realizations) {
  NewJob j = new_job();
  j.realizations = realizations;
  return j;
}

std::vector<std::byte> bytes(std::string_view text) {
  std::vector<std::byte> out;
  for (char c : text) out.push_back(static_cast<std::byte>(c));
  return out;
}

// A store whose clock reads `clock`, which the test moves by hand.
struct ClockedStore {
  explicit ClockedStore(const std::string& location)
      : connection(open_store(location)), store(*connection) {
    store.set_clock_for_tests([this] { return clock; });
  }
  double clock = kT0;
  std::unique_ptr<Store> connection;
  Store& store;
};

// The suites that run on every backend (tests/store/helpers.hpp).
class StoreQueue : public BackendTest {};
class StoreQueueConcurrency : public BackendTest {};
TAPLAB_ON_EVERY_BACKEND(StoreQueue);
TAPLAB_ON_EVERY_BACKEND(StoreQueueConcurrency);

// Runs f, expects exactly a LeaseLost whose message contains `needle`.
template <class F>
void expect_lease_lost(F&& f, const std::string& needle) {
  try {
    f();
    ADD_FAILURE() << "no LeaseLost; expected one mentioning '" << needle << "'";
  } catch (const LeaseLost& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos)
        << "message '" << e.what() << "' does not mention '" << needle << "'";
  }
}


// ---- Migration ----------------------------------------------------------------------------

TEST(StoreMigration, Version1DatabaseIsMigratedWithoutInventingTasks) {
  TempDir dir;
  const std::string path = dir.file("v1.db");
  {
    Database raw(path);
    raw.exec(kSchemaV1);
    raw.exec("PRAGMA user_version = 1");
    raw.exec(
        "INSERT INTO jobs (id, created_at, started_at, status, scene_given, scene_resolved, seed, "
        "realizations, taps, grains, steps) VALUES "
        "(1, 1.7e9, 1.7e9, 'running', '{\"grains\":10}', '{\"grains\":10,\"seed\":9}', "
        "'18446744073709551615', 3, 5, 10, 77), "
        "(2, 1.7e9, NULL, 'queued', '{}', '{\"seed\":1}', '1', 2, 5, 10, 0)");
    const TapRecord r = record(0, 0);
    Statement tap = raw.prepare(
        "INSERT INTO taps VALUES (1, 0, 0, ?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)");
    tap.bind(1, r.phi)
        .bind(2, r.slab_lo)
        .bind(3, r.slab_hi)
        .bind(4, r.pulse_steps)
        .bind(5, r.settle_steps)
        .bind(6, r.settle_time)
        .bind(7, r.kinetic_energy)
        .bind(8, r.rotational_energy)
        .bind(9, r.max_overlap)
        .bind(10, r.wall_seconds)
        .run();
  }

  {
    SqliteStore store(path);
    EXPECT_EQ(store.schema_version(), kSchemaVersion);  // through 2 to the newest
    // The old jobs read as before.
    const auto old = store.job(1);
    ASSERT_TRUE(old.has_value());
    EXPECT_EQ(old->status, "running");
    EXPECT_EQ(old->seed, 18446744073709551615ull);
    EXPECT_EQ(old->realizations, 3);
    EXPECT_EQ(old->steps, 77);
    EXPECT_EQ(old->scene_resolved, R"({"grains":10,"seed":9})");
    const auto taps = store.taps(1);
    ASSERT_EQ(taps.size(), 1u);
    TapRecord old_tap = record(0, 0);
    old_tap.threads = 0;  // a tap of schema < 5 does not say
    expect_same_record(taps[0], old_tap);
    EXPECT_FALSE(store.cancel_requested(1));
    EXPECT_FALSE(store.cancel_requested(2));
    // No task is invented for them, so the queue never hands them out.
    EXPECT_TRUE(store.tasks(1).empty());
    EXPECT_TRUE(store.tasks(2).empty());
    EXPECT_FALSE(store.claim_task("w", 60).has_value());
    EXPECT_EQ(store.counts().queued_tasks, 0);
    // An old queued job can still be cancelled (it has no task that would end it).
    EXPECT_TRUE(store.request_cancel(2));
    EXPECT_EQ(store.job(2)->status, "cancelled");
    // New jobs get their tasks.
    const std::int64_t id = store.create_job(job_with(2));
    EXPECT_EQ(id, 3);
    EXPECT_EQ(store.tasks(id).size(), 2u);
  }

  Database raw(path);
  Statement cols = raw.prepare("SELECT name, \"notnull\", dflt_value FROM pragma_table_info('jobs') "
                               "WHERE name = 'cancel_requested'");
  ASSERT_TRUE(cols.step());
  EXPECT_EQ(cols.column_int64(1), 1);
  EXPECT_EQ(cols.column_text(2), "0");
  Statement v = raw.prepare("PRAGMA user_version");
  ASSERT_TRUE(v.step());
  EXPECT_EQ(v.column_int64(0), kSchemaVersion);
  // Opening again does not migrate again.
  SqliteStore again(path);
  EXPECT_EQ(again.schema_version(), kSchemaVersion);
  EXPECT_EQ(again.job(1)->status, "running");
}

// ---- Tasks --------------------------------------------------------------------------------

TEST_P(StoreQueue, CreateJobMakesOneQueuedTaskPerRealization) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t id = store.create_job(job_with(3));
  const auto tasks = store.tasks(id);
  ASSERT_EQ(tasks.size(), 3u);
  for (int r = 0; r < 3; ++r) {
    const TaskRow& t = tasks[static_cast<std::size_t>(r)];
    EXPECT_EQ(t.job, id);
    EXPECT_EQ(t.realization, r);
    EXPECT_EQ(t.status, "queued");
    EXPECT_FALSE(t.worker.has_value());
    EXPECT_FALSE(t.lease_until.has_value());
    EXPECT_EQ(t.taps_done, -1);
    EXPECT_EQ(t.attempts, 0);
    EXPECT_FALSE(t.error.has_value());
    EXPECT_FALSE(t.started_at.has_value());
    EXPECT_FALSE(t.finished_at.has_value());
  }
  EXPECT_FALSE(store.cancel_requested(id));
  EXPECT_TRUE(store.tasks(store.create_job(job_with(0))).empty());
  EXPECT_TRUE(store.tasks(999).empty());
  expect_store_error([&] { store.cancel_requested(999); }, "no job 999");
}

TEST_P(StoreQueue, TwoWorkersClaimDifferentTasks) {
  const std::string path = fresh_location();
  ClockedStore a(path), b(path);
  const std::int64_t id = a.store.create_job(job_with(2));

  const auto ca = a.store.claim_task("worker-a", 60);
  const auto cb = b.store.claim_task("worker-b", 60);
  ASSERT_TRUE(ca.has_value());
  ASSERT_TRUE(cb.has_value());
  EXPECT_EQ(ca->job, id);
  EXPECT_EQ(cb->job, id);
  EXPECT_EQ(ca->realization, 0);
  EXPECT_EQ(cb->realization, 1);
  EXPECT_EQ(ca->scene_resolved, new_job().scene_resolved);
  EXPECT_FALSE(ca->resumed);
  EXPECT_FALSE(ca->checkpoint_tap.has_value());
  EXPECT_TRUE(ca->checkpoint.empty());
  EXPECT_FALSE(a.store.claim_task("worker-c", 60).has_value());  // both leases are live

  const auto tasks = a.store.tasks(id);
  ASSERT_EQ(tasks.size(), 2u);
  EXPECT_EQ(tasks[0].status, "running");
  EXPECT_EQ(tasks[0].worker, std::optional<std::string>("worker-a"));
  EXPECT_EQ(tasks[0].lease_until, std::optional<double>(kT0 + 60));
  EXPECT_EQ(tasks[0].attempts, 1);
  EXPECT_EQ(tasks[0].started_at, std::optional<double>(kT0));
  EXPECT_EQ(tasks[1].worker, std::optional<std::string>("worker-b"));
  const auto job = a.store.job(id);
  EXPECT_EQ(job->status, "running");
  EXPECT_EQ(job->started_at, std::optional<double>(kT0));
}

TEST_P(StoreQueue, ClaimsFollowJobIdThenRealizationAndSkipEndedJobs) {
  ClockedStore c(single_connection_location());
  Store& store = c.store;
  const std::int64_t a = store.create_job(job_with(2));
  const std::int64_t b = store.create_job(job_with(1));
  const std::int64_t d = store.create_job(job_with(3));
  const std::int64_t e = store.create_job(job_with(1));
  ASSERT_TRUE(store.request_cancel(b));
  store.finish_job(e, "failed", "refused by an operator");

  std::vector<std::pair<std::int64_t, int>> order;
  for (int i = 0; i < 10; ++i) {
    const auto claim = store.claim_task("w" + std::to_string(i), 60);
    if (!claim) break;
    order.emplace_back(claim->job, claim->realization);
  }
  using P = std::vector<std::pair<std::int64_t, int>>;
  EXPECT_EQ(order, (P{{a, 0}, {a, 1}, {d, 0}, {d, 1}, {d, 2}}));
}

TEST_P(StoreQueue, ExpiredLeaseIsClaimedAgainAndResumesFromTheCheckpoint) {
  ClockedStore c(single_connection_location());
  Store& store = c.store;
  const std::int64_t id = store.create_job(job_with(1));
  const auto first = store.claim_task("a", 30);
  ASSERT_TRUE(first.has_value());
  store.put_floor(id, 0, grains(3, -1.0));
  store.append_task_tap(id, record(0, 0), grains(4, 0.0), "a", 30);
  store.append_task_tap(id, record(0, 1), grains(4, 1.0), "a", 30, bytes("state after tap 1"));
  store.append_task_tap(id, record(0, 2), grains(4, 2.0), "a", 30);
  store.append_task_tap(id, record(0, 3), grains(4, 3.0), "a", 30);
  EXPECT_EQ(store.tasks(id)[0].taps_done, 3);

  // The lease (kT0 + 30) is live up to and including its last instant.
  c.clock = kT0 + 29.5;
  EXPECT_FALSE(store.claim_task("b", 30).has_value());
  c.clock = kT0 + 30;
  EXPECT_FALSE(store.claim_task("b", 30).has_value());
  c.clock = kT0 + 30.5;
  const auto second = store.claim_task("b", 30);
  ASSERT_TRUE(second.has_value());
  EXPECT_EQ(second->job, id);
  EXPECT_EQ(second->realization, 0);
  EXPECT_TRUE(second->resumed);
  EXPECT_EQ(second->checkpoint_tap, std::optional<int>(1));
  EXPECT_EQ(second->checkpoint, bytes("state after tap 1"));
  EXPECT_EQ(second->scene_resolved, new_job().scene_resolved);

  const TaskRow task = store.tasks(id).at(0);
  EXPECT_EQ(task.status, "running");
  EXPECT_EQ(task.worker, std::optional<std::string>("b"));
  EXPECT_EQ(task.attempts, 2);
  EXPECT_EQ(task.taps_done, 1);
  EXPECT_EQ(task.lease_until, std::optional<double>(kT0 + 60.5));
  EXPECT_EQ(task.started_at, std::optional<double>(kT0));  // the first claim's

  // Taps up to the checkpoint stay, with their positions and the floor; the rest is gone.
  const auto taps = store.taps(id);
  ASSERT_EQ(taps.size(), 2u);
  expect_same_record(taps[0], record(0, 0));
  expect_same_record(taps[1], record(0, 1));
  expect_same_bits(store.positions(id, 0, 1).value(), grains(4, 1.0));
  EXPECT_FALSE(store.positions(id, 0, 2).has_value());
  EXPECT_FALSE(store.positions(id, 0, 3).has_value());
  expect_same_bits(store.floor(id, 0).value(), grains(3, -1.0));

  // The new holder records tap 2 again; the old one can no longer write anything.
  store.append_task_tap(id, record(0, 2), grains(4, 2.0), "b", 30);
  expect_lease_lost([&] { store.append_task_tap(id, record(0, 3), grains(4, 3.0), "a", 30); },
                    "held by worker 'b'");
  EXPECT_EQ(store.taps(id).size(), 3u);
  EXPECT_EQ(store.job(id)->status, "running");
}

// A task's claims in a row that got no further than before (TaskRow::stalled): the first claim
// counts 1, a claim after an attempt that recorded a tap beyond the furthest before starts again
// at 1, a claim after one that got no further counts one more; lost taps beyond a checkpoint,
// recomputed by the next holder, are not progress the second time.
TEST_P(StoreQueue, StalledCountsOnlyTheClaimsThatFollowNoProgress) {
  ClockedStore c(single_connection_location());
  Store& store = c.store;
  const std::int64_t id = store.create_job(job_with(1));
  double lease_ends = kT0 + 30;
  auto claim = [&](const char* worker) {
    c.clock = lease_ends + 0.5;  // the last holder's lease has run out
    lease_ends = c.clock + 30;
    const auto got = store.claim_task(worker, 30);
    EXPECT_TRUE(got.has_value());
    return got ? got->checkpoint_tap.value_or(-1) + 1 : -1;  // the next tap to record
  };
  auto stalled = [&] { return store.tasks(id).at(0).stalled; };
  auto record_up_to = [&](int from, int last, const char* worker, int checkpoint_at = -1) {
    for (int n = from; n <= last; ++n)
      store.append_task_tap(id, record(0, n), grains(2, n), worker, 30,
                            n == checkpoint_at ? bytes("after " + std::to_string(n))
                                               : std::span<const std::byte>{});
  };
  EXPECT_EQ(claim("w1"), 0);
  EXPECT_EQ(stalled(), 1);
  record_up_to(0, 3, "w1", 2);  // taps 0-3, a checkpoint after tap 2; then w1 dies
  EXPECT_EQ(claim("w2"), 3);    // resumed after tap 2: tap 3 is recomputed
  EXPECT_EQ(stalled(), 1);      // w1 had got further than anyone before
  record_up_to(3, 3, "w2");     // w2 records tap 3 again and dies: nothing new
  EXPECT_EQ(claim("w3"), 3);
  EXPECT_EQ(stalled(), 2);
  EXPECT_EQ(claim("w4"), 3);    // w3 recorded nothing at all
  EXPECT_EQ(stalled(), 3);
  record_up_to(3, 5, "w4", 4);  // w4 gets to tap 5: progress
  EXPECT_EQ(claim("w5"), 5);
  EXPECT_EQ(stalled(), 1);
  EXPECT_EQ(store.tasks(id).at(0).attempts, 5);  // every claim still counts as an attempt
}

TEST_P(StoreQueue, ResumeWithoutACheckpointStartsTheTaskOver) {
  ClockedStore c(single_connection_location());
  Store& store = c.store;
  const std::int64_t id = store.create_job(job_with(2));
  ASSERT_EQ(store.claim_task("a", 10)->realization, 0);
  ASSERT_EQ(store.claim_task("x", 1000)->realization, 1);
  store.put_floor(id, 0, grains(3, -1.0));
  store.put_floor(id, 1, grains(3, -2.0));
  store.append_task_tap(id, record(0, 0), grains(2, 0.0), "a", 10);
  store.append_task_tap(id, record(0, 1), grains(2, 1.0), "a", 10);
  store.append_task_tap(id, record(1, 0), grains(2, 0.0), "x", 1000);

  c.clock = kT0 + 11;
  const auto claim = store.claim_task("b", 10);
  ASSERT_TRUE(claim.has_value());
  EXPECT_EQ(claim->realization, 0);
  EXPECT_TRUE(claim->resumed);
  EXPECT_FALSE(claim->checkpoint_tap.has_value());
  EXPECT_TRUE(claim->checkpoint.empty());
  EXPECT_TRUE(store.taps(id, 0).empty());
  EXPECT_FALSE(store.positions(id, 0, 0).has_value());
  EXPECT_FALSE(store.floor(id, 0).has_value());  // recomputed with the pack
  EXPECT_EQ(store.tasks(id)[0].taps_done, -1);
  // The other task is untouched.
  EXPECT_EQ(store.taps(id, 1).size(), 1u);
  EXPECT_TRUE(store.floor(id, 1).has_value());

  store.put_floor(id, 0, grains(3, -1.0));
  store.append_task_tap(id, record(0, 0), grains(2, 0.0), "b", 10);
  EXPECT_EQ(store.taps(id, 0).size(), 1u);
}

TEST_P(StoreQueue, WorkerThatLostItsLeaseWritesNothing) {
  ClockedStore c(single_connection_location());
  Store& store = c.store;
  const std::int64_t id = store.create_job(job_with(1));
  ASSERT_TRUE(store.claim_task("a", 10).has_value());
  store.append_task_tap(id, record(0, 0), grains(2, 0.0), "a", 10, bytes("tap 0"));
  c.clock = kT0 + 20;
  ASSERT_TRUE(store.claim_task("b", 10).has_value());
  const TaskRow before = store.tasks(id).at(0);

  expect_lease_lost(
      [&] { store.append_task_tap(id, record(0, 1), grains(2, 1.0), "a", 10, bytes("tap 1")); },
      "held by worker 'b', not by 'a'");
  expect_lease_lost([&] { store.renew_lease(id, 0, "a", 10); }, "held by worker 'b'");
  expect_lease_lost([&] { store.finish_task(id, 0, "a", "done", std::nullopt); },
                    "held by worker 'b'");

  EXPECT_EQ(store.taps(id).size(), 1u);
  EXPECT_FALSE(store.positions(id, 0, 1).has_value());
  int tap = -1;
  EXPECT_EQ(store.checkpoint(id, 0, &tap), std::optional(bytes("tap 0")));
  EXPECT_EQ(tap, 0);
  const TaskRow after = store.tasks(id).at(0);
  EXPECT_EQ(after.status, "running");
  EXPECT_EQ(after.worker, before.worker);
  EXPECT_EQ(after.lease_until, before.lease_until);
  EXPECT_EQ(after.taps_done, before.taps_done);

  // LeaseLost is a StoreError; a task that does not exist is a plain StoreError.
  EXPECT_THROW(store.renew_lease(id, 0, "a", 10), StoreError);
  try {
    store.renew_lease(id, 5, "b", 10);
    ADD_FAILURE() << "no error for a task that does not exist";
  } catch (const LeaseLost&) {
    ADD_FAILURE() << "LeaseLost for a task that does not exist";
  } catch (const StoreError& e) {
    EXPECT_NE(std::string(e.what()).find("no task for job"), std::string::npos) << e.what();
  }
  // The holder's renewal works and moves the lease.
  store.renew_lease(id, 0, "b", 45);
  EXPECT_EQ(store.tasks(id)[0].lease_until, std::optional<double>(kT0 + 65));
}

TEST_P(StoreQueue, CheckpointIsReplacedOnlyByAppendsThatCarryOne) {
  ClockedStore c(single_connection_location());
  Store& store = c.store;
  const std::int64_t id = store.create_job(job_with(1));
  ASSERT_TRUE(store.claim_task("a", 10).has_value());
  int tap = -1;
  EXPECT_FALSE(store.checkpoint(id, 0, &tap).has_value());
  EXPECT_EQ(tap, -1);

  store.append_task_tap(id, record(0, 0), grains(2, 0.0), "a", 10, bytes("first"));
  EXPECT_EQ(store.checkpoint(id, 0, &tap), std::optional(bytes("first")));
  EXPECT_EQ(tap, 0);

  c.clock = kT0 + 5;
  store.append_task_tap(id, record(0, 1), grains(2, 1.0), "a", 10);
  EXPECT_EQ(store.checkpoint(id, 0, &tap), std::optional(bytes("first")));
  EXPECT_EQ(tap, 0);
  EXPECT_EQ(store.tasks(id)[0].lease_until, std::optional<double>(kT0 + 15));  // renewed
  EXPECT_EQ(store.tasks(id)[0].taps_done, 1);

  std::vector<std::byte> big(100000);
  for (std::size_t i = 0; i < big.size(); ++i) big[i] = static_cast<std::byte>(i * 7);
  store.append_task_tap(id, record(0, 2), grains(2, 2.0), "a", 10, big);
  EXPECT_EQ(store.checkpoint(id, 0, &tap), std::optional(big));
  EXPECT_EQ(tap, 2);
  EXPECT_TRUE(store.checkpoint(id, 0).has_value());  // tap_out is optional

  // Every checked append_tap rule holds here too, and writes nothing.
  expect_store_error([&] { store.append_task_tap(id, record(0, 2), grains(2, 9.0), "a", 10); },
                     "already recorded");
  TapRecord bad = record(0, 3);
  bad.phi = std::numeric_limits<double>::quiet_NaN();
  expect_store_error(
      [&] { store.append_task_tap(id, bad, grains(2, 3.0), "a", 10, bytes("bad")); }, "phi");
  expect_store_error([&] { store.append_task_tap(id, record(0, 3), grains(2, 3.0), "a", 0); },
                     "lease_seconds");
  expect_store_error([&] { store.append_task_tap(id, record(0, 3), grains(2, 3.0), "", 10); },
                     "worker");
  EXPECT_EQ(store.taps(id).size(), 3u);
  EXPECT_EQ(store.checkpoint(id, 0, &tap), std::optional(big));
  EXPECT_EQ(store.tasks(id)[0].taps_done, 2);
}

// ---- Ending tasks and deriving the job ----------------------------------------------------

TEST_P(StoreQueue, AllTasksDoneMakeTheJobDone) {
  ClockedStore c(single_connection_location());
  Store& store = c.store;
  const std::int64_t id = store.create_job(job_with(2));
  ASSERT_TRUE(store.claim_task("a", 10).has_value());
  ASSERT_TRUE(store.claim_task("b", 10).has_value());
  store.append_task_tap(id, record(0, 0), grains(2, 0.0), "a", 10, bytes("ckpt a"));
  store.append_task_tap(id, record(1, 0), grains(2, 0.0), "b", 10, bytes("ckpt b"));

  c.clock = kT0 + 3;
  EXPECT_EQ(store.finish_task(id, 1, "b", "done", std::nullopt), "running");
  EXPECT_FALSE(store.checkpoint(id, 1).has_value());  // deleted when its task ended
  EXPECT_TRUE(store.checkpoint(id, 0).has_value());
  EXPECT_EQ(store.job(id)->status, "running");
  c.clock = kT0 + 4;
  EXPECT_EQ(store.finish_task(id, 0, "a", "done", std::nullopt), "done");
  EXPECT_FALSE(store.checkpoint(id, 0).has_value());

  const auto job = store.job(id);
  EXPECT_EQ(job->status, "done");
  EXPECT_EQ(job->finished_at, std::optional<double>(kT0 + 4));
  EXPECT_FALSE(job->error.has_value());
  const auto tasks = store.tasks(id);
  EXPECT_EQ(tasks[0].status, "done");
  EXPECT_EQ(tasks[0].finished_at, std::optional<double>(kT0 + 4));
  EXPECT_FALSE(tasks[0].lease_until.has_value());
  EXPECT_EQ(tasks[0].worker, std::optional<std::string>("a"));  // who ran it stays
  EXPECT_EQ(tasks[1].finished_at, std::optional<double>(kT0 + 3));
  // An ended task is not held any more.
  expect_lease_lost([&] { store.finish_task(id, 0, "a", "done", std::nullopt); }, "is 'done'");
  expect_store_error([&] { store.finish_task(id, 0, "a", "running", std::nullopt); },
                     "not one of");
}

TEST_P(StoreQueue, OneFailedTaskFailsTheJobAndCancelsTheOthers) {
  ClockedStore c(single_connection_location());
  Store& store = c.store;
  const std::int64_t id = store.create_job(job_with(3));
  ASSERT_TRUE(store.claim_task("a", 10).has_value());  // realization 0
  ASSERT_TRUE(store.claim_task("b", 10).has_value());  // realization 1; 2 stays queued
  store.append_task_tap(id, record(0, 0), grains(2, 0.0), "a", 10, bytes("ckpt a"));

  EXPECT_EQ(store.finish_task(id, 1, "b", "failed", "grain 3 left the box"), "failed");
  const auto job = store.job(id);
  EXPECT_EQ(job->status, "failed");
  EXPECT_EQ(job->error, std::optional<std::string>("realization 1: grain 3 left the box"));
  EXPECT_TRUE(job->finished_at.has_value());
  const auto tasks = store.tasks(id);
  EXPECT_EQ(tasks[0].status, "cancelled");
  EXPECT_EQ(tasks[1].status, "failed");
  EXPECT_EQ(tasks[1].error, std::optional<std::string>("grain 3 left the box"));
  EXPECT_EQ(tasks[2].status, "cancelled");
  EXPECT_EQ(tasks[2].error, std::optional<std::string>("cancelled: realization 1 failed"));
  EXPECT_FALSE(store.checkpoint(id, 0).has_value());

  // The other worker learns it at its next write.
  expect_lease_lost([&] { store.append_task_tap(id, record(0, 1), grains(2, 1.0), "a", 10); },
                    "is 'cancelled'");
  expect_lease_lost([&] { store.finish_task(id, 0, "a", "done", std::nullopt); },
                    "is 'cancelled'");
  EXPECT_EQ(store.taps(id).size(), 1u);
  EXPECT_FALSE(store.claim_task("c", 10).has_value());
  EXPECT_FALSE(store.request_cancel(id));
}

TEST_P(StoreQueue, FailureWithoutAReasonIsStillExplained) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t id = store.create_job(job_with(1));
  ASSERT_TRUE(store.claim_task("a", 10).has_value());
  EXPECT_EQ(store.finish_task(id, 0, "a", "failed", std::nullopt), "failed");
  const auto error = store.job(id)->error;
  ASSERT_TRUE(error.has_value());
  EXPECT_EQ(error->rfind("realization 0: ", 0), 0u) << *error;
}

TEST_P(StoreQueue, CancellingAQueuedJobEndsItAtOnce) {
  ClockedStore c(single_connection_location());
  Store& store = c.store;
  const std::int64_t id = store.create_job(job_with(3));
  c.clock = kT0 + 2;
  EXPECT_TRUE(store.request_cancel(id));
  const auto job = store.job(id);
  EXPECT_EQ(job->status, "cancelled");
  EXPECT_EQ(job->finished_at, std::optional<double>(kT0 + 2));
  EXPECT_FALSE(job->started_at.has_value());
  EXPECT_TRUE(store.cancel_requested(id));
  for (const TaskRow& t : store.tasks(id)) {
    EXPECT_EQ(t.status, "cancelled");
    EXPECT_EQ(t.finished_at, std::optional<double>(kT0 + 2));
  }
  EXPECT_FALSE(store.claim_task("w", 10).has_value());
  EXPECT_FALSE(store.request_cancel(id));  // already ended
}

TEST_P(StoreQueue, CancellingARunningJobWaitsForItsWorkers) {
  ClockedStore c(single_connection_location());
  Store& store = c.store;
  const std::int64_t id = store.create_job(job_with(3));
  const std::int64_t other = store.create_job(job_with(1));
  ASSERT_EQ(store.claim_task("a", 10)->realization, 0);
  ASSERT_EQ(store.claim_task("b", 10)->realization, 1);

  EXPECT_TRUE(store.request_cancel(id));
  EXPECT_TRUE(store.cancel_requested(id));
  EXPECT_EQ(store.job(id)->status, "running");
  auto tasks = store.tasks(id);
  EXPECT_EQ(tasks[0].status, "running");
  EXPECT_EQ(tasks[1].status, "running");
  EXPECT_EQ(tasks[2].status, "cancelled");
  EXPECT_TRUE(store.request_cancel(id));  // repeated: still accepted, nothing new

  // The queue moves on to the next job; the running tasks keep writing until they notice.
  const auto next = store.claim_task("c", 10);
  ASSERT_TRUE(next.has_value());
  EXPECT_EQ(next->job, other);
  store.append_task_tap(id, record(0, 0), grains(2, 0.0), "a", 10);

  EXPECT_EQ(store.finish_task(id, 0, "a", "cancelled", std::nullopt), "running");
  EXPECT_EQ(store.finish_task(id, 1, "b", "done", std::nullopt), "cancelled");
  const auto job = store.job(id);
  EXPECT_EQ(job->status, "cancelled");
  EXPECT_TRUE(job->finished_at.has_value());
  tasks = store.tasks(id);
  EXPECT_EQ(tasks[0].status, "cancelled");
  EXPECT_EQ(tasks[1].status, "done");
  EXPECT_FALSE(store.request_cancel(id));
  EXPECT_EQ(store.job(other)->status, "running");  // untouched
}

TEST_P(StoreQueue, CancellingARunningJobWithOnlyQueuedTasksLeftEndsIt) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t id = store.create_job(job_with(2));
  ASSERT_EQ(store.claim_task("a", 10)->realization, 0);
  EXPECT_EQ(store.finish_task(id, 0, "a", "done", std::nullopt), "running");
  EXPECT_TRUE(store.request_cancel(id));
  EXPECT_EQ(store.job(id)->status, "cancelled");
  EXPECT_EQ(store.tasks(id)[0].status, "done");
  EXPECT_EQ(store.tasks(id)[1].status, "cancelled");
}

TEST_P(StoreQueue, RequestCancelOnAnEndedJobReturnsFalseAndChangesNothing) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t done = store.create_job(job_with(1));
  ASSERT_TRUE(store.claim_task("a", 10).has_value());
  ASSERT_EQ(store.finish_task(done, 0, "a", "done", std::nullopt), "done");
  const std::int64_t failed = store.create_job(job_with(1));
  store.finish_job(failed, "failed", "bad scene");

  EXPECT_FALSE(store.request_cancel(done));
  EXPECT_FALSE(store.request_cancel(failed));
  EXPECT_FALSE(store.cancel_requested(done));
  EXPECT_EQ(store.job(done)->status, "done");
  EXPECT_EQ(store.job(failed)->status, "failed");
  EXPECT_EQ(store.job(failed)->error, std::optional<std::string>("bad scene"));
  expect_store_error([&] { store.request_cancel(12345); }, "no job 12345");
}

TEST_P(StoreQueue, TaskMayEndCancelledOnlyWhenItsJobWasCancelled) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t id = store.create_job(job_with(1));
  ASSERT_TRUE(store.claim_task("a", 10).has_value());
  try {
    store.finish_task(id, 0, "a", "cancelled", std::nullopt);
    ADD_FAILURE() << "a task ended 'cancelled' without a cancel request";
  } catch (const LeaseLost& e) {
    ADD_FAILURE() << "LeaseLost: " << e.what();
  } catch (const StoreError& e) {
    EXPECT_NE(std::string(e.what()).find("no cancel request"), std::string::npos) << e.what();
  }
  EXPECT_EQ(store.tasks(id)[0].status, "running");  // rolled back
  EXPECT_EQ(store.job(id)->status, "running");
  store.renew_lease(id, 0, "a", 10);  // still held
}

TEST_P(StoreQueue, DeadWorkerOfACancelledJobIsEndedByTheNextClaim) {
  ClockedStore c(single_connection_location());
  Store& store = c.store;
  const std::int64_t id = store.create_job(job_with(2));
  ASSERT_TRUE(store.claim_task("a", 10).has_value());
  ASSERT_TRUE(store.claim_task("b", 100).has_value());
  store.append_task_tap(id, record(0, 0), grains(2, 0.0), "a", 10, bytes("ckpt"));
  EXPECT_TRUE(store.request_cancel(id));
  EXPECT_EQ(store.finish_task(id, 1, "b", "cancelled", std::nullopt), "running");

  c.clock = kT0 + 5;  // a's lease is live: nothing to do
  EXPECT_FALSE(store.claim_task("c", 10).has_value());
  EXPECT_EQ(store.job(id)->status, "running");
  c.clock = kT0 + 11;  // a died: its task is ended rather than handed out
  EXPECT_FALSE(store.claim_task("c", 10).has_value());
  EXPECT_EQ(store.job(id)->status, "cancelled");
  EXPECT_EQ(store.tasks(id)[0].status, "cancelled");
  EXPECT_FALSE(store.checkpoint(id, 0).has_value());
  expect_lease_lost([&] { store.renew_lease(id, 0, "a", 10); }, "is 'cancelled'");
}

// ---- The single-process path --------------------------------------------------------------

TEST_P(StoreQueue, SingleProcessRunKeepsItsTasksOutOfTheQueue) {
  ClockedStore c(single_connection_location());
  Store& store = c.store;
  const std::int64_t id = store.create_job(job_with(2));
  store.mark_running(id);
  for (const TaskRow& t : store.tasks(id)) {
    EXPECT_EQ(t.status, "running");
    EXPECT_FALSE(t.worker.has_value());
    EXPECT_FALSE(t.lease_until.has_value());
  }
  c.clock = kT0 + 1e9;  // no lease to expire
  EXPECT_FALSE(store.claim_task("w", 10).has_value());
  EXPECT_EQ(store.release_tasks_of("w"), 0);
  store.append_tap(id, record(1, 0), grains(2, 0.0));
  store.append_tap(id, record(1, 1), grains(2, 1.0));
  EXPECT_EQ(store.tasks(id)[1].taps_done, 1);
  expect_lease_lost([&] { store.renew_lease(id, 0, "w", 10); }, "single-process run");

  store.finish_job(id, "done", std::nullopt);
  for (const TaskRow& t : store.tasks(id)) {
    EXPECT_EQ(t.status, "done");
    EXPECT_FALSE(t.error.has_value());
    EXPECT_EQ(t.finished_at, std::optional<double>(kT0 + 1e9));
  }

  const std::int64_t failed = store.create_job(job_with(2));
  store.mark_running(failed);
  store.finish_job(failed, "failed", "realization 1: boom");
  for (const TaskRow& t : store.tasks(failed)) {
    EXPECT_EQ(t.status, "failed");
    EXPECT_EQ(t.error, std::optional<std::string>("realization 1: boom"));
  }
}

TEST_P(StoreQueue, FinishJobEndsAQueueJobsTasksAndCheckpoints) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t id = store.create_job(job_with(2));
  ASSERT_TRUE(store.claim_task("a", 10).has_value());
  store.append_task_tap(id, record(0, 0), grains(2, 0.0), "a", 10, bytes("ckpt"));
  store.finish_job(id, "cancelled", "operator");
  EXPECT_FALSE(store.checkpoint(id, 0).has_value());
  for (const TaskRow& t : store.tasks(id)) EXPECT_EQ(t.status, "cancelled");
  expect_lease_lost([&] { store.append_task_tap(id, record(0, 1), grains(2, 1.0), "a", 10); },
                    "is 'cancelled'");
}

// ---- Releasing a dead daemon's tasks ------------------------------------------------------

TEST_P(StoreQueue, ReleaseTasksOfMakesAPrefixsTasksClaimableNow) {
  ClockedStore c(single_connection_location());
  Store& store = c.store;
  const std::int64_t id = store.create_job(job_with(4));
  ASSERT_EQ(store.claim_task("hostA:100/0", 3600)->realization, 0);
  ASSERT_EQ(store.claim_task("hostA:100/1", 3600)->realization, 1);
  ASSERT_EQ(store.claim_task("hostB:7/0", 3600)->realization, 2);
  ASSERT_EQ(store.claim_task("hostA:100/2", 3600)->realization, 3);
  EXPECT_EQ(store.finish_task(id, 3, "hostA:100/2", "done", std::nullopt), "running");

  EXPECT_EQ(store.release_tasks_of("host%"), 0);  // a literal prefix, not a pattern
  EXPECT_EQ(store.release_tasks_of("hostA:1000"), 0);
  EXPECT_EQ(store.release_tasks_of("hostA:"), 2);  // the done task is not touched
  const auto tasks = store.tasks(id);
  EXPECT_EQ(tasks[0].lease_until, std::optional<double>(0));
  EXPECT_EQ(tasks[1].lease_until, std::optional<double>(0));
  EXPECT_EQ(tasks[2].lease_until, std::optional<double>(kT0 + 3600));
  EXPECT_EQ(tasks[3].status, "done");

  const auto first = store.claim_task("hostA:200/0", 3600);
  const auto second = store.claim_task("hostA:200/1", 3600);
  ASSERT_TRUE(first && second);
  EXPECT_EQ(first->realization, 0);
  EXPECT_EQ(second->realization, 1);
  EXPECT_TRUE(first->resumed);
  EXPECT_FALSE(store.claim_task("hostA:200/2", 3600).has_value());
  expect_store_error([&] { store.release_tasks_of(""); }, "must not be empty");
}

// ---- Counts -------------------------------------------------------------------------------

TEST_P(StoreQueue, CountsAndJobTotals) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  Counts c = store.counts();
  EXPECT_EQ(c.queued_tasks, 0);
  EXPECT_EQ(c.running_tasks, 0);
  EXPECT_EQ(c.taps_recorded, 0);
  EXPECT_EQ(c.jobs_by_status, (std::map<std::string, std::int64_t>{
                                  {"cancelled", 0}, {"done", 0}, {"failed", 0},
                                  {"queued", 0}, {"running", 0}}));

  const std::int64_t a = store.create_job(job_with(3));
  const std::int64_t b = store.create_job(job_with(2));
  const std::int64_t d = store.create_job(job_with(1));
  store.create_job(job_with(2));
  ASSERT_TRUE(store.request_cancel(d));
  ASSERT_TRUE(store.claim_task("w0", 10).has_value());  // a/0
  ASSERT_TRUE(store.claim_task("w1", 10).has_value());  // a/1
  store.append_task_tap(a, record(0, 0), grains(2, 0.0), "w0", 10);
  store.append_task_tap(a, record(0, 1), grains(2, 1.0), "w0", 10);
  store.append_task_tap(a, record(1, 0), grains(2, 0.0), "w1", 10);
  ASSERT_EQ(store.finish_task(a, 1, "w1", "done", std::nullopt), "running");
  store.mark_running(b);  // a single-process run: its 2 tasks run unleased
  store.append_tap(b, record(0, 0), grains(2, 0.0));

  c = store.counts();
  EXPECT_EQ(c.queued_tasks, 1 + 2);   // a/2 and the last job's two
  EXPECT_EQ(c.running_tasks, 1 + 2);  // a/0 and b's two
  EXPECT_EQ(c.taps_recorded, 4);
  EXPECT_EQ(c.jobs_by_status, (std::map<std::string, std::int64_t>{
                                  {"cancelled", 1}, {"done", 0}, {"failed", 0},
                                  {"queued", 1}, {"running", 2}}));
  EXPECT_EQ(store.count_jobs(std::nullopt), 4);
  EXPECT_EQ(store.count_jobs("running"), 2);
  EXPECT_EQ(store.count_jobs("queued"), 1);
  EXPECT_EQ(store.count_jobs("done"), 0);
  expect_store_error([&] { store.count_jobs("finished"); }, "unknown status");
}

// ---- Arguments ----------------------------------------------------------------------------

TEST_P(StoreQueue, BadArgumentsAreRefusedBeforeAnythingChanges) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t id = store.create_job(job_with(1));
  expect_store_error([&] { store.claim_task("", 10); }, "worker must not be empty");
  expect_store_error([&] { store.claim_task("w", 0); }, "lease_seconds must be > 0");
  expect_store_error([&] { store.claim_task("w", -1); }, "lease_seconds");
  expect_store_error([&] { store.claim_task("w", std::numeric_limits<double>::infinity()); },
                     "lease_seconds");
  EXPECT_EQ(store.tasks(id)[0].status, "queued");
  ASSERT_TRUE(store.claim_task("w", 10).has_value());
  expect_store_error([&] { store.renew_lease(id, 0, "w", std::nan("")); }, "lease_seconds");
  expect_store_error([&] { store.finish_task(id, 0, "w", "queued", std::nullopt); }, "not one of");
  EXPECT_EQ(store.tasks(id)[0].status, "running");
}

// ---- Concurrent claims --------------------------------------------------------------------

TEST_P(StoreQueue, CreateJobIfRoomCountsQueuedJobsOnly) {
  const auto opened = open_store(single_connection_location());
  Store& st = *opened;
  const auto a = st.create_job_if_room(job_with(2), 2);
  ASSERT_TRUE(a.has_value());
  EXPECT_EQ(st.tasks(*a).size(), 2u);
  ASSERT_TRUE(st.create_job_if_room(job_with(1), 2).has_value());
  // Full: nothing written.
  EXPECT_FALSE(st.create_job_if_room(job_with(1), 2).has_value());
  EXPECT_EQ(st.count_jobs(std::nullopt), 2);
  // A job that leaves the queue (a worker claims it) makes room.
  ASSERT_TRUE(st.claim_task("w/1/0", 60).has_value());
  Store::Created created;
  const auto c = st.create_job_if_room(job_with(3), 2, &created);
  ASSERT_TRUE(c.has_value());
  EXPECT_EQ(st.count_jobs(std::string_view("queued")), 2);
  // The job as the transaction that made it left it (a worker may claim it right after).
  EXPECT_EQ(created.job.id, *c);
  EXPECT_EQ(created.job.status, "queued");
  ASSERT_EQ(created.tasks.size(), 3u);
  for (const auto& t : created.tasks) EXPECT_EQ(t.status, "queued");
}

// Many connections at once, each submitting until refused: the limit holds between them (a
// count followed by an insert let every caller pass the count before any inserted).
TEST_P(StoreQueueConcurrency, EightThreadsNeverQueueMoreThanTheLimit) {
  const std::string path = fresh_location();
  { const auto setup = open_store(path); }
  constexpr int kThreads = 8, kLimit = 5;
  std::vector<int> created(kThreads, 0);
  std::vector<std::string> errors(kThreads);
  std::vector<std::thread> threads;
  for (int k = 0; k < kThreads; ++k) {
    threads.emplace_back([&, k] {
      try {
        const auto opened = open_store(path);
        Store& store = *opened;
        for (int i = 0; i < kLimit + 1; ++i)
          if (store.create_job_if_room(job_with(1), kLimit)) ++created[static_cast<std::size_t>(k)];
      } catch (const std::exception& e) {
        errors[static_cast<std::size_t>(k)] = e.what();
      }
    });
  }
  for (auto& t : threads) t.join();
  int total = 0;
  for (int k = 0; k < kThreads; ++k) {
    EXPECT_EQ(errors[static_cast<std::size_t>(k)], "") << "thread " << k;
    total += created[static_cast<std::size_t>(k)];
  }
  EXPECT_EQ(total, kLimit);
  const auto check_connection = open_store(path);
  Store& check = *check_connection;
  EXPECT_EQ(check.count_jobs(std::nullopt), kLimit);
}

TEST_P(StoreQueueConcurrency, FourThreadsNeverClaimTheSameTask) {
  const std::string path = fresh_location();
  constexpr int kJobs = 8;
  constexpr int kRealizations = 5;
  constexpr int kThreads = 4;
  std::vector<std::int64_t> ids;
  {
    const auto setup_connection = open_store(path);
    Store& setup = *setup_connection;
    for (int j = 0; j < kJobs; ++j) ids.push_back(setup.create_job(job_with(kRealizations)));
  }

  std::vector<std::vector<std::pair<std::int64_t, int>>> claimed(kThreads);
  std::vector<std::string> errors(kThreads);
  std::vector<std::thread> threads;
  for (int k = 0; k < kThreads; ++k) {
    threads.emplace_back([&, k] {
      try {
        const auto opened = open_store(path);  // a connection per thread
        Store& store = *opened;
        const std::string worker = "w" + std::to_string(k) + "/";
        // Bounded: never more claims than there are tasks, plus the one that finds none.
        for (int i = 0; i <= kJobs * kRealizations; ++i) {
          const auto claim = store.claim_task(worker, 3600);
          if (!claim) break;
          claimed[static_cast<std::size_t>(k)].emplace_back(claim->job, claim->realization);
          store.append_task_tap(claim->job, record(claim->realization, 0), grains(3, k), worker,
                                3600, bytes("ckpt"));
          store.finish_task(claim->job, claim->realization, worker, "done", std::nullopt);
        }
      } catch (const std::exception& e) {
        errors[static_cast<std::size_t>(k)] = e.what();
      }
    });
  }
  for (auto& t : threads) t.join();

  std::set<std::pair<std::int64_t, int>> seen;
  std::size_t total = 0;
  for (int k = 0; k < kThreads; ++k) {
    EXPECT_EQ(errors[static_cast<std::size_t>(k)], "") << "thread " << k;
    for (const auto& key : claimed[static_cast<std::size_t>(k)]) {
      EXPECT_TRUE(seen.insert(key).second)
          << "job " << key.first << " realization " << key.second << " claimed twice";
      ++total;
    }
  }
  EXPECT_EQ(total, static_cast<std::size_t>(kJobs * kRealizations));
  EXPECT_EQ(seen.size(), static_cast<std::size_t>(kJobs * kRealizations));

  const auto check_connection = open_store(path);
  Store& check = *check_connection;
  for (std::int64_t id : ids) {
    EXPECT_EQ(check.job(id)->status, "done") << "job " << id;
    EXPECT_EQ(check.taps(id).size(), static_cast<std::size_t>(kRealizations));
    for (const TaskRow& t : check.tasks(id)) {
      EXPECT_EQ(t.status, "done");
      EXPECT_EQ(t.attempts, 1);
      EXPECT_EQ(t.taps_done, 0);
    }
  }
  const Counts c = check.counts();
  EXPECT_EQ(c.queued_tasks, 0);
  EXPECT_EQ(c.running_tasks, 0);
  EXPECT_EQ(c.jobs_by_status.at("done"), kJobs);
  EXPECT_EQ(c.taps_recorded, kJobs * kRealizations);
}

}  // namespace
}  // namespace taplab::store
