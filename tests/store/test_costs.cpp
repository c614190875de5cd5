// Schema 4: the cost predicted for a job when it was submitted, and the tap costs of one machine's
// workers that the next prediction reads (recent_tap_costs). Schema 5: how many threads stepped
// each tap.
#include "store/codec.hpp"
#include "store/sqlite/sqlite_store.hpp"
#include "store/store.hpp"

#include <gtest/gtest.h>

#include <stdexcept>
#include <string>
#include <vector>

#include "tests/store/helpers.hpp"

namespace taplab::store {
namespace {

using engine::TapRecord;
using namespace taplab::store::test;

// The suite that runs on every backend (tests/store/helpers.hpp).
class StoreCosts : public BackendTest {};
TAPLAB_ON_EVERY_BACKEND(StoreCosts);

NewJob one_realization(int grains) {
  NewJob j = new_job();
  j.realizations = 1;
  j.grains = grains;
  return j;
}

TEST_P(StoreCosts, PredictionRoundTripsAndMustBeJson) {
  const auto opened = open_store(single_connection_location());
  Store& st = *opened;
  NewJob j = new_job();
  j.prediction = R"({"steps_per_tap": 22014, "settle_basis": {"kind": "rough"}})";
  const std::int64_t id = st.create_job(j);
  ASSERT_TRUE(st.job(id)->prediction.has_value());
  EXPECT_EQ(*st.job(id)->prediction, *j.prediction);
  EXPECT_EQ(st.jobs(std::nullopt, 10, 0).front().prediction, j.prediction);
  // None given: none stored.
  EXPECT_FALSE(st.job(st.create_job(new_job()))->prediction.has_value());
  // Not JSON: refused, and no job (nor task) is left behind.
  const auto before = st.count_jobs(std::nullopt);
  j.prediction = "{steps: 3";
  EXPECT_THROW(st.create_job(j), StoreError);
  EXPECT_EQ(st.count_jobs(std::nullopt), before);
}

// Takes a database written by this build back to schema `version`, as a build of that schema
// left the file: the columns later migrations added are dropped (newest first).
void roll_back_to(const std::string& path, int version) {
  struct Added {
    int version;
    const char* table;
    const char* column;  // nullptr: the migration added the whole table
  };
  static constexpr Added kAdded[] = {
      {10, "jobs", "owner"},            {10, "sweeps", "owner"},
      {9, "sweep_jobs", nullptr},       {9, "sweeps", nullptr},
      {8, "tasks", "furthest_tap"},     {8, "tasks", "stalled"},  {7, "taps", "sleeping_at_rest"},
      {7, "taps", "sleeping"},          {6, "taps", "rattlers"},
      {6, "taps", "sink_steps"},       {5, "taps", "threads"},  {4, "jobs", "prediction"}};
  static_assert(kAdded[0].version == kSchemaVersion, "a new migration needs its columns here");
  Database raw(path);
  for (const Added& a : kAdded)
    if (a.version > version)
      raw.exec(a.column ? std::string("ALTER TABLE ") + a.table + " DROP COLUMN " + a.column
                        : std::string("DROP TABLE ") + a.table);
  raw.exec("PRAGMA user_version = " + std::to_string(version));
}

TEST(StoreMigration, Version3DatabaseGainsThePredictionColumn) {
  TempDir dir;
  const std::string path = dir.file("v3.db");
  { SqliteStore st(path); }
  {
    roll_back_to(path, 3);
    Database raw(path);
    raw.exec("INSERT INTO jobs (id, created_at, status, scene_given, scene_resolved, seed, realizations, taps, "
             "grains) VALUES (1, 1.7e9, 'done', '{}', '{}', '7', 1, 5, 10)");
  }
  SqliteStore st(path);
  EXPECT_EQ(st.schema_version(), kSchemaVersion);
  ASSERT_TRUE(st.job(1).has_value());
  EXPECT_FALSE(st.job(1)->prediction.has_value());
  EXPECT_EQ(st.job(1)->seed, 7u);
  NewJob j = new_job();
  j.prediction = "{\"wall_seconds\": 1.5}";
  EXPECT_EQ(st.job(st.create_job(j))->prediction, j.prediction);
}

TEST_P(StoreCosts, RecentTapCostsAreOneMachinesNewestFirst) {
  const auto opened = open_store(single_connection_location());
  Store& st = *opened;
  const std::int64_t a = st.create_job(one_realization(100));
  const std::int64_t b = st.create_job(one_realization(100));
  const std::int64_t c = st.create_job(one_realization(50));
  // Jobs a and c run on host A, job b on host B.
  auto run = [&](std::int64_t job, const std::string& worker, int taps, int grains) {
    const auto claim = st.claim_task(worker, 60);
    ASSERT_TRUE(claim.has_value());
    ASSERT_EQ(claim->job, job);
    for (int n = 0; n < taps; ++n) st.append_task_tap(job, record(0, n), test::grains(grains, 0), worker, 60);
  };
  run(a, "hostA/11/0", 3, 100);
  run(b, "hostB/12/0", 2, 100);
  run(c, "hostA/13/1", 2, 50);

  const auto all = st.recent_tap_costs("hostA/", std::nullopt, 100);
  ASSERT_EQ(all.size(), 5u);
  const std::vector<std::pair<std::int64_t, int>> order = {{c, 1}, {c, 0}, {a, 2}, {a, 1}, {a, 0}};
  for (std::size_t k = 0; k < order.size(); ++k) {
    EXPECT_EQ(all[k].job, order[k].first) << k;
    EXPECT_EQ(all[k].tap, order[k].second) << k;
  }
  // The record's cost fields, bit for bit, and the job's grain count.
  const TapRecord r = record(0, 2);
  EXPECT_EQ(all[2].grains, 100);
  EXPECT_EQ(all[0].grains, 50);
  EXPECT_EQ(all[2].pulse_steps, r.pulse_steps);
  EXPECT_EQ(all[2].settle_steps, r.settle_steps);
  EXPECT_TRUE(same_bits(all[2].settle_time, r.settle_time));
  EXPECT_TRUE(same_bits(all[2].wall_seconds, r.wall_seconds));

  const auto hundred = st.recent_tap_costs("hostA/", 100, 100);
  ASSERT_EQ(hundred.size(), 3u);
  for (const auto& t : hundred) EXPECT_EQ(t.job, a);
  EXPECT_EQ(st.recent_tap_costs("hostA/", std::nullopt, 2).size(), 2u);
  EXPECT_EQ(st.recent_tap_costs("hostB/", std::nullopt, 100).size(), 2u);
  EXPECT_TRUE(st.recent_tap_costs("hostC/", std::nullopt, 100).empty());
  // The prefix is a prefix, not a pattern: "host" + "_" would match anything in LIKE.
  EXPECT_TRUE(st.recent_tap_costs("host_/", std::nullopt, 100).empty());
  EXPECT_THROW(st.recent_tap_costs("", std::nullopt, 10), StoreError);
  EXPECT_THROW(st.recent_tap_costs("hostA/", std::nullopt, -1), StoreError);
}

TEST_P(StoreCosts, ATapSaysHowManyThreadsSteppedItAndCostsCanBeAskedPerCount) {
  const auto opened = open_store(single_connection_location());
  Store& st = *opened;
  const std::int64_t a = st.create_job(one_realization(100));
  ASSERT_TRUE(st.claim_task("hostA/11/0", 60).has_value());
  // helpers' record(): threads 1, 2, 3, 1, 2 for taps 0..4 of realization 0
  for (int n = 0; n < 5; ++n) st.append_task_tap(a, record(0, n), test::grains(100, 0), "hostA/11/0", 60);
  const auto taps = st.taps(a);
  ASSERT_EQ(taps.size(), 5u);
  for (int n = 0; n < 5; ++n) EXPECT_EQ(taps[n].threads, 1 + n % 3) << n;
  EXPECT_EQ(st.recent_tap_costs("hostA/", std::nullopt, 100).size(), 5u);  // any count
  const auto two = st.recent_tap_costs("hostA/", std::nullopt, 100, 2);
  ASSERT_EQ(two.size(), 2u);
  EXPECT_EQ(two[0].tap, 4);
  EXPECT_EQ(two[1].tap, 1);
  for (const auto& t : two) EXPECT_EQ(t.threads, 2);
  EXPECT_EQ(st.recent_tap_costs("hostA/", 100, 100, 1).size(), 2u);
  EXPECT_TRUE(st.recent_tap_costs("hostA/", 100, 100, 4).empty());
  EXPECT_THROW(st.recent_tap_costs("hostA/", std::nullopt, 10, 0), StoreError);
  // A record must say: 0 threads is refused, and nothing of the tap is stored.
  TapRecord bad = record(0, 5);
  bad.threads = 0;
  EXPECT_THROW(st.append_task_tap(a, bad, test::grains(100, 0), "hostA/11/0", 60), StoreError);
  EXPECT_EQ(st.taps(a).size(), 5u);
}

// A database of one job with one tap (realization 0, tap 0), taken back to schema `version` and
// returned to this build: the job's id. Opening it (Store) migrates it.
std::int64_t one_tap_at_version(const std::string& path, int version) {
  std::int64_t job = 0;
  {
    SqliteStore st(path);
    job = st.create_job(one_realization(10));
    if (!st.claim_task("hostA/1/0", 60).has_value()) throw std::runtime_error("no task to claim");
    st.append_task_tap(job, record(0, 0), test::grains(10, 0), "hostA/1/0", 60);
  }
  roll_back_to(path, version);
  return job;
}

TEST(StoreMigration, Version4TapsKeepAnUnknownThreadCount) {
  TempDir dir;
  const std::string path = dir.file("v4.db");
  const std::int64_t job = one_tap_at_version(path, 4);
  SqliteStore st(path);
  EXPECT_EQ(st.schema_version(), kSchemaVersion);
  const auto taps = st.taps(job);
  ASSERT_EQ(taps.size(), 1u);
  EXPECT_EQ(taps[0].threads, 0);  // not recorded
  const TapRecord want = record(0, 0);
  EXPECT_TRUE(same_bits(taps[0].phi, want.phi));
  // Such a tap is a cost of unknown configuration: no thread count asks for it.
  EXPECT_EQ(st.recent_tap_costs("hostA/", std::nullopt, 10).size(), 1u);
  EXPECT_TRUE(st.recent_tap_costs("hostA/", std::nullopt, 10, 1).empty());
  // New taps record theirs.
  st.append_task_tap(job, record(0, 1), test::grains(10, 0), "hostA/1/0", 60);
  EXPECT_EQ(st.taps(job).back().threads, record(0, 1).threads);
}

// Schema 6 added where a tap's settling went: a tap of an older build reads back with its sink
// unknown (-1) and no rattlers; new taps keep theirs.
TEST(StoreMigration, Version5TapsKeepAnUnknownSink) {
  TempDir dir;
  const std::string path = dir.file("v5.db");
  const std::int64_t job = one_tap_at_version(path, 5);
  SqliteStore st(path);
  EXPECT_EQ(st.schema_version(), kSchemaVersion);
  ASSERT_EQ(st.taps(job).size(), 1u);
  EXPECT_EQ(st.taps(job)[0].sink_steps, -1);
  EXPECT_EQ(st.taps(job)[0].rattlers, 0);
  TapRecord next = record(0, 1);
  next.sink_steps = 1234;
  next.rattlers = 5;
  st.append_task_tap(job, next, test::grains(10, 0), "hostA/1/0", 60);
  EXPECT_EQ(st.taps(job).back().sink_steps, 1234);
  EXPECT_EQ(st.taps(job).back().rattlers, 5);
}

// Schema 7 adds the sleeping grains of a tap: taps stored before read as none asleep, and new
// taps keep their counts.
TEST(StoreMigration, Version6TapsHadNoSleepingGrains) {
  TempDir dir;
  const std::string path = dir.file("v6.db");
  const std::int64_t job = one_tap_at_version(path, 6);
  SqliteStore st(path);
  EXPECT_EQ(st.schema_version(), kSchemaVersion);
  ASSERT_EQ(st.taps(job).size(), 1u);
  EXPECT_EQ(st.taps(job)[0].sleeping, 0.0);
  EXPECT_EQ(st.taps(job)[0].sleeping_at_rest, 0);
  TapRecord next = record(0, 1);
  next.sleeping = 812.25;
  next.sleeping_at_rest = 1530;
  st.append_task_tap(job, next, test::grains(10, 0), "hostA/1/0", 60);
  EXPECT_EQ(st.taps(job).back().sleeping, 812.25);
  EXPECT_EQ(st.taps(job).back().sleeping_at_rest, 1530);
}

}  // namespace
}  // namespace taplab::store
