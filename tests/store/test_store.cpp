// Tests of store/: schema and pragmas, job lifecycle, exact round trips, what is refused, that a
// refused or failed write leaves nothing behind, and several connections sharing one file.
#include "store/codec.hpp"
#include "store/sqlite/sqlite_store.hpp"
#include "store/store.hpp"

#include <gtest/gtest.h>

#include <array>
#include <atomic>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>
#include <thread>
#include <vector>

#include "tests/store/helpers.hpp"

namespace taplab::store {
namespace {

using engine::TapRecord;
using engine::Vec3;
using namespace taplab::store::test;

// The suites that run on every backend (tests/store/helpers.hpp).
class OpenStore : public BackendTest {};
class StoreReopening : public BackendTest {};
class StoreJobs : public BackendTest {};
class StoreTaps : public BackendTest {};
class StoreFloors : public BackendTest {};
class StoreConcurrency : public BackendTest {};
TAPLAB_ON_EVERY_BACKEND(OpenStore);
TAPLAB_ON_EVERY_BACKEND(StoreReopening);
TAPLAB_ON_EVERY_BACKEND(StoreJobs);
TAPLAB_ON_EVERY_BACKEND(StoreTaps);
TAPLAB_ON_EVERY_BACKEND(StoreFloors);
TAPLAB_ON_EVERY_BACKEND(StoreConcurrency);

// ---- Schema and pragmas -------------------------------------------------------------------

TEST(StoreSchema, NewDatabaseIsAtVersion10WithAllTables) {
  TempDir dir;
  const std::string path = dir.file("t.db");
  {
    SqliteStore store(path);
    EXPECT_EQ(store.schema_version(), 10);
    EXPECT_EQ(kSchemaVersion, 10);
  }
  Database raw(path);
  Statement c = raw.prepare("SELECT count(*) FROM pragma_table_info('jobs') WHERE name = 'prediction'");
  ASSERT_TRUE(c.step());
  EXPECT_EQ(c.column_int64(0), 1);
  c.reset();
  Statement t = raw.prepare(
      "SELECT count(*) FROM pragma_table_info('taps') WHERE name IN ('threads', 'sink_steps', 'rattlers', "
      "'sleeping', 'sleeping_at_rest')");
  ASSERT_TRUE(t.step());
  EXPECT_EQ(t.column_int64(0), 5);
  t.reset();
  Statement s = raw.prepare("SELECT name FROM sqlite_schema WHERE type = 'table' ORDER BY name");
  std::vector<std::string> tables;
  while (s.step()) tables.push_back(s.column_text(0));
  EXPECT_EQ(tables, (std::vector<std::string>{"checkpoints", "floors", "jobs", "observable_grains",
                                              "observables", "positions", "sweep_jobs", "sweeps", "taps",
                                              "tasks"}));
  Statement i = raw.prepare(
      "SELECT name FROM sqlite_schema WHERE type = 'index' AND sql IS NOT NULL ORDER BY name");
  std::vector<std::string> indexes;
  while (i.step()) indexes.push_back(i.column_text(0));
  EXPECT_EQ(indexes, (std::vector<std::string>{"jobs_by_status", "tasks_claimable"}));
}

TEST(StoreSchema, InMemoryDatabaseWorks) {
  SqliteStore store(":memory:");
  EXPECT_EQ(store.schema_version(), kSchemaVersion);
  EXPECT_EQ(store.journal_mode(), "memory");
  EXPECT_TRUE(store.job(store.create_job(new_job())).has_value());
}

TEST(StoreSchema, FileDatabaseUsesWal) {
  TempDir dir;
  SqliteStore store(dir.file("wal.db"));
  EXPECT_EQ(store.journal_mode(), "wal");
}

// A caller that holds only the interfaces (store/store.hpp) runs a job's whole life: the job store
// writes and reads it, the task queue hands out its task and takes its tap, both on one store.
TEST_P(OpenStore, ALocationOpensTheStoreBehindBothInterfaces) {
  const std::string path = fresh_location();
  const std::unique_ptr<Store> opened = open_store(path, {.wal_autocheckpoint = 0});
  JobStore& jobs = *opened;
  TaskQueue& queue = *opened;
  EXPECT_EQ(jobs.schema_version(), kSchemaVersion);
  const std::int64_t id = jobs.create_job(new_job());
  const std::optional<Claim> claim = queue.claim_task("w/1", 30);
  ASSERT_TRUE(claim.has_value());
  EXPECT_EQ(claim->job, id);
  queue.append_task_tap(id, record(claim->realization, 0), grains(3, 0), "w/1", 30);
  ASSERT_EQ(jobs.taps(id, claim->realization).size(), 1u);
  // One of its two realizations done: the job runs on.
  EXPECT_EQ(queue.finish_task(id, claim->realization, "w/1", "done", std::nullopt), "running");
  EXPECT_EQ(jobs.job(id)->status, "running");
  // The same store through a second object sees what the first wrote.
  EXPECT_EQ(open_store(path)->taps(id).size(), 1u);
  // Where a store cannot be opened (SQLite: a file in a directory that does not exist;
  // PostgreSQL: a database that does not exist), the error names the location.
  const std::string unopenable = unopenable_location();
  expect_store_error([&] { open_store(unopenable); }, unopenable);
}

TEST_P(StoreReopening, ReopeningKeepsTheData) {
  const std::string path = fresh_location();
  std::int64_t id = 0;
  const std::vector<Vec3> pos = grains(5, 2.0);
  const std::vector<Vec3> floor = grains(3, -1.0);
  {
    const auto opened = open_store(path);
    Store& store = *opened;
    id = store.create_job(new_job(7));
    store.mark_running(id);
    store.append_tap(id, record(0, 0), pos);
    store.put_floor(id, 0, floor);
  }
  const auto opened = open_store(path);
  Store& store = *opened;
  EXPECT_EQ(store.schema_version(), kSchemaVersion);
  const auto job = store.job(id);
  ASSERT_TRUE(job.has_value());
  EXPECT_EQ(job->status, "running");
  EXPECT_EQ(job->seed, 7u);
  const auto taps = store.taps(id);
  ASSERT_EQ(taps.size(), 1u);
  expect_same_record(taps[0], record(0, 0));
  expect_same_bits(store.positions(id, 0, 0).value(), pos);
  expect_same_bits(store.floor(id, 0).value(), floor);
}

TEST(StoreSchema, FutureVersionIsRefused) {
  TempDir dir;
  const std::string path = dir.file("future.db");
  { SqliteStore store(path); }
  {
    Database raw(path);
    raw.exec("PRAGMA user_version = " + std::to_string(kSchemaVersion + 1));
  }
  expect_store_error([&] { SqliteStore store(path); }, "newer than this build knows");
  Database raw(path);  // and the refusal changed nothing
  Statement s = raw.prepare("PRAGMA user_version");
  ASSERT_TRUE(s.step());
  EXPECT_EQ(s.column_int64(0), kSchemaVersion + 1);
}

TEST(StoreSchema, FileThatIsNotADatabaseIsRefused) {
  TempDir dir;
  const std::string path = dir.file("text.db");
  std::ofstream(path) << "this is not an SQLite database, just enough text to fill a header......"
                         "..............................................................\n";
  EXPECT_THROW(SqliteStore store(path), StoreError);
}

TEST(StoreSchema, MissingDirectoryIsAnError) {
  TempDir dir;
  expect_store_error([&] { SqliteStore store(dir.file("no/such/dir/x.db")); }, "cannot open database");
}

// ---- Point encoding -----------------------------------------------------------------------

TEST(StoreEncoding, PointsAreLittleEndianBinary64InXyzOrder) {
  // 1.0 = 0x3FF0000000000000, -2.0 = 0xC000000000000000, 0.5 = 0x3FE0000000000000 (IEEE-754).
  const std::vector<Vec3> points = {{1.0, -2.0, 0.5}};
  const std::vector<std::byte> bytes = encode_points(points);
  ASSERT_EQ(bytes.size(), 24u);
  const std::array<unsigned, 24> want = {0, 0, 0, 0, 0, 0, 0xF0, 0x3F,   //
                                         0, 0, 0, 0, 0, 0, 0,    0xC0,   //
                                         0, 0, 0, 0, 0, 0, 0xE0, 0x3F};
  for (std::size_t i = 0; i < want.size(); ++i)
    EXPECT_EQ(std::to_integer<unsigned>(bytes[i]), want[i]) << "byte " << i;
  expect_same_bits(decode_points(bytes), points);
}

TEST(StoreEncoding, TruncatedDataIsAnError) {
  const std::vector<std::byte> bytes(25);
  EXPECT_THROW(decode_points(bytes), StoreError);
  EXPECT_TRUE(decode_points({}).empty());
}

// ---- Jobs ---------------------------------------------------------------------------------

TEST_P(StoreJobs, LifecycleSetsStatusAndOrderedTimes) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t id = store.create_job(new_job());
  auto job = store.job(id);
  ASSERT_TRUE(job.has_value());
  EXPECT_EQ(job->id, id);
  EXPECT_EQ(job->status, "queued");
  EXPECT_GT(job->created_at, 1.6e9);  // Unix seconds, after 2020
  EXPECT_FALSE(job->started_at.has_value());
  EXPECT_FALSE(job->finished_at.has_value());
  EXPECT_EQ(job->scene_given, new_job().scene_given);
  EXPECT_EQ(job->scene_resolved, new_job().scene_resolved);
  EXPECT_EQ(job->realizations, 2);
  EXPECT_EQ(job->taps, 10);
  EXPECT_EQ(job->grains, 100);
  EXPECT_FALSE(job->error.has_value());
  EXPECT_EQ(job->steps, 0);
  EXPECT_EQ(job->particle_steps, 0);
  EXPECT_EQ(job->wall_seconds, 0.0);

  store.mark_running(id);
  job = store.job(id);
  EXPECT_EQ(job->status, "running");
  ASSERT_TRUE(job->started_at.has_value());
  EXPECT_LE(job->created_at, *job->started_at);
  EXPECT_FALSE(job->finished_at.has_value());

  store.finish_job(id, "done", std::nullopt);
  job = store.job(id);
  EXPECT_EQ(job->status, "done");
  ASSERT_TRUE(job->finished_at.has_value());
  EXPECT_LE(*job->started_at, *job->finished_at);
  EXPECT_FALSE(job->error.has_value());
}

TEST_P(StoreJobs, FailedJobKeepsItsReason) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t id = store.create_job(new_job());
  store.mark_running(id);
  store.finish_job(id, "failed", "grain 17 left the box");
  const auto job = store.job(id);
  EXPECT_EQ(job->status, "failed");
  EXPECT_EQ(job->error, std::optional<std::string>("grain 17 left the box"));
}

TEST_P(StoreJobs, QueuedJobMayBeCancelledButNotDone) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t a = store.create_job(new_job());
  expect_store_error([&] { store.finish_job(a, "done", std::nullopt); }, "is 'queued'");
  EXPECT_EQ(store.job(a)->status, "queued");
  store.finish_job(a, "cancelled", "user request");
  EXPECT_EQ(store.job(a)->status, "cancelled");
  EXPECT_FALSE(store.job(a)->started_at.has_value());
  EXPECT_TRUE(store.job(a)->finished_at.has_value());
  // A cancelled job is never claimed by a worker afterwards.
  expect_store_error([&] { store.mark_running(a); }, "is 'cancelled'");
}

TEST_P(StoreJobs, IllegalTransitionsAreRefused) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t id = store.create_job(new_job());
  expect_store_error([&] { store.finish_job(id, "running", std::nullopt); }, "not one of");
  expect_store_error([&] { store.finish_job(id, "bogus", std::nullopt); }, "not one of");
  store.mark_running(id);
  expect_store_error([&] { store.mark_running(id); }, "is 'running'");
  store.finish_job(id, "done", std::nullopt);
  const double finished = store.job(id)->finished_at.value();
  expect_store_error([&] { store.finish_job(id, "failed", "late"); }, "is 'done'");
  EXPECT_EQ(store.job(id)->status, "done");
  EXPECT_EQ(store.job(id)->finished_at, finished);
  EXPECT_FALSE(store.job(id)->error.has_value());
}

TEST_P(StoreJobs, UnknownJobIsAbsentOrAnError) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  EXPECT_FALSE(store.job(99).has_value());
  expect_store_error([&] { store.mark_running(99); }, "no job 99");
  expect_store_error([&] { store.finish_job(99, "done", std::nullopt); }, "no job 99");
  expect_store_error([&] { store.add_cost(99, 1, 1, 1.0); }, "no job 99");
}

TEST_P(StoreJobs, CostAccumulates) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t id = store.create_job(new_job());
  store.add_cost(id, 1000, 100000, 0.5);
  store.add_cost(id, 3000, std::int64_t{1} << 40, 0.25);
  const auto job = store.job(id);
  EXPECT_EQ(job->steps, 4000);
  EXPECT_EQ(job->particle_steps, 100000 + (std::int64_t{1} << 40));
  EXPECT_EQ(job->wall_seconds, 0.75);  // exact in binary
  expect_store_error([&] { store.add_cost(id, -1, 0, 0.0); }, ">= 0");
  expect_store_error([&] { store.add_cost(id, 0, 0, std::nan("")); }, "wall_seconds");
  EXPECT_EQ(store.job(id)->steps, 4000);
}

TEST_P(StoreJobs, LargestUint64SeedRoundTrips) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::uint64_t seed = 18446744073709551615ull;
  static_assert(seed == std::numeric_limits<std::uint64_t>::max());
  const std::int64_t id = store.create_job(new_job(seed));
  EXPECT_EQ(store.job(id)->seed, seed);
  EXPECT_EQ(store.job(store.create_job(new_job(0)))->seed, 0u);
}

TEST_P(StoreJobs, FilterByStatusAndPageNewestFirst) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  std::vector<std::int64_t> ids;
  for (int i = 0; i < 6; ++i) ids.push_back(store.create_job(new_job(i)));
  store.mark_running(ids[1]);
  store.mark_running(ids[3]);
  store.finish_job(ids[3], "done", std::nullopt);
  store.finish_job(ids[4], "cancelled", std::nullopt);
  // queued: 0, 2, 5; running: 1; done: 3; cancelled: 4.

  auto ids_of = [](const std::vector<JobRow>& rows) {
    std::vector<std::int64_t> out;
    for (const auto& r : rows) out.push_back(r.id);
    return out;
  };
  using V = std::vector<std::int64_t>;
  EXPECT_EQ(ids_of(store.jobs(std::nullopt, 100, 0)),
            (V{ids[5], ids[4], ids[3], ids[2], ids[1], ids[0]}));
  EXPECT_EQ(ids_of(store.jobs("queued", 100, 0)), (V{ids[5], ids[2], ids[0]}));
  EXPECT_EQ(ids_of(store.jobs("running", 100, 0)), (V{ids[1]}));
  EXPECT_EQ(ids_of(store.jobs("done", 100, 0)), (V{ids[3]}));
  EXPECT_TRUE(store.jobs("failed", 100, 0).empty());
  EXPECT_EQ(ids_of(store.jobs(std::nullopt, 2, 0)), (V{ids[5], ids[4]}));
  EXPECT_EQ(ids_of(store.jobs(std::nullopt, 2, 2)), (V{ids[3], ids[2]}));
  EXPECT_EQ(ids_of(store.jobs(std::nullopt, 2, 4)), (V{ids[1], ids[0]}));
  EXPECT_TRUE(store.jobs(std::nullopt, 2, 6).empty());
  EXPECT_EQ(ids_of(store.jobs("queued", 1, 1)), (V{ids[2]}));
  EXPECT_TRUE(store.jobs(std::nullopt, 0, 0).empty());
  const auto rows = store.jobs("queued", 1, 0);
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(rows[0].seed, 5u);  // the whole row is read, not only the id

  expect_store_error([&] { store.jobs("queud", 10, 0); }, "unknown status");
  expect_store_error([&] { store.jobs(std::nullopt, -1, 0); }, ">= 0");
  expect_store_error([&] { store.jobs(std::nullopt, 1, -1); }, ">= 0");
}

// ---- Taps, positions, floors --------------------------------------------------------------

TEST_P(StoreTaps, RecordAndPositionsRoundTripBitExact) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t id = store.create_job(new_job());
  const std::vector<Vec3> pos = {{1e-300, -0.0, 0.1 + 0.2},
                                 {5e-324, std::numeric_limits<double>::max(), -1.5e10},
                                 {std::numeric_limits<double>::min(), 1.0 / 3.0, -7.25}};
  store.append_tap(id, record(1, 3), pos);

  const auto taps = store.taps(id);
  ASSERT_EQ(taps.size(), 1u);
  expect_same_record(taps[0], record(1, 3));
  const auto got = store.positions(id, 1, 3);
  ASSERT_TRUE(got.has_value());
  expect_same_bits(*got, pos);
  EXPECT_TRUE(std::signbit(got->at(0).y));  // -0.0 stays negative zero

  EXPECT_FALSE(store.positions(id, 1, 4).has_value());
  EXPECT_FALSE(store.positions(id, 0, 3).has_value());
  EXPECT_FALSE(store.positions(id + 1, 1, 3).has_value());
}

TEST_P(StoreTaps, EmptyPositionsArePresentAndEmpty) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t id = store.create_job(new_job());
  store.append_tap(id, record(0, 0), {});
  const auto got = store.positions(id, 0, 0);
  ASSERT_TRUE(got.has_value());
  EXPECT_TRUE(got->empty());
}

TEST_P(StoreTaps, FilteredAndOrderedByRealizationThenTap) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t id = store.create_job(new_job());
  const std::int64_t other = store.create_job(new_job());
  // Appended out of order; read back sorted.
  for (int tap : {2, 0, 4, 1, 3})
    for (int r : {1, 0}) store.append_tap(id, record(r, tap), grains(2, tap));
  store.append_tap(other, record(0, 0), grains(2, 0));

  auto keys = [](const std::vector<TapRecord>& taps) {
    std::vector<std::pair<int, int>> out;
    for (const auto& t : taps) out.emplace_back(t.realization, t.tap);
    return out;
  };
  using K = std::vector<std::pair<int, int>>;
  EXPECT_EQ(keys(store.taps(id)), (K{{0, 0}, {0, 1}, {0, 2}, {0, 3}, {0, 4},
                                     {1, 0}, {1, 1}, {1, 2}, {1, 3}, {1, 4}}));
  EXPECT_EQ(keys(store.taps(id, 1)), (K{{1, 0}, {1, 1}, {1, 2}, {1, 3}, {1, 4}}));
  EXPECT_EQ(keys(store.taps(id, 0, 1, 3)), (K{{0, 1}, {0, 2}, {0, 3}}));  // inclusive bounds
  EXPECT_EQ(keys(store.taps(id, std::nullopt, 3)), (K{{0, 3}, {0, 4}, {1, 3}, {1, 4}}));
  EXPECT_EQ(keys(store.taps(id, std::nullopt, std::nullopt, 0)), (K{{0, 0}, {1, 0}}));
  EXPECT_TRUE(store.taps(id, 2).empty());
  EXPECT_TRUE(store.taps(id, 0, 3, 2).empty());
  EXPECT_EQ(keys(store.taps(other)), (K{{0, 0}}));
  for (const auto& t : store.taps(id)) expect_same_record(t, record(t.realization, t.tap));
}

TEST_P(StoreTaps, DuplicateTapIsRefusedAndTheFirstStays) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t id = store.create_job(new_job());
  const std::vector<Vec3> first = grains(4, 1.0);
  store.append_tap(id, record(0, 5), first);

  TapRecord again = record(0, 5);
  again.phi = 0.5;
  expect_store_error([&] { store.append_tap(id, again, grains(4, 9.0)); }, "already recorded");

  const auto taps = store.taps(id);
  ASSERT_EQ(taps.size(), 1u);
  expect_same_record(taps[0], record(0, 5));
  expect_same_bits(store.positions(id, 0, 5).value(), first);
}

TEST_P(StoreTaps, NonFiniteRecordFieldIsRefusedByName) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t id = store.create_job(new_job());
  const double bad[] = {std::nan(""), std::numeric_limits<double>::infinity(),
                        -std::numeric_limits<double>::infinity()};
  struct Field {
    const char* name;
    double TapRecord::*member;
  };
  const Field fields[] = {{"phi", &TapRecord::phi},
                          {"slab_lo", &TapRecord::slab_lo},
                          {"slab_hi", &TapRecord::slab_hi},
                          {"settle_time", &TapRecord::settle_time},
                          {"kinetic_energy", &TapRecord::kinetic_energy},
                          {"rotational_energy", &TapRecord::rotational_energy},
                          {"max_overlap", &TapRecord::max_overlap},
                          {"wall_seconds", &TapRecord::wall_seconds}};
  for (const Field& f : fields) {
    for (double value : bad) {
      TapRecord r = record(0, 1);
      r.*f.member = value;
      expect_store_error([&] { store.append_tap(id, r, grains(3, 0.0)); }, f.name);
    }
  }
  EXPECT_TRUE(store.taps(id).empty());
  EXPECT_FALSE(store.positions(id, 0, 1).has_value());
}

TEST_P(StoreTaps, NonFinitePositionIsRefusedByIndex) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t id = store.create_job(new_job());
  std::vector<Vec3> pos = grains(4, 0.0);
  pos[2].y = std::numeric_limits<double>::infinity();
  expect_store_error([&] { store.append_tap(id, record(0, 1), pos); }, "positions[2].y");
  pos[2].y = 0;
  pos[3].z = std::nan("");
  expect_store_error([&] { store.append_tap(id, record(0, 1), pos); }, "positions[3].z");
  EXPECT_TRUE(store.taps(id).empty());
  EXPECT_FALSE(store.positions(id, 0, 1).has_value());
}

TEST_P(StoreTaps, TapOfUnknownJobIsRefused) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  expect_store_error([&] { store.append_tap(5, record(0, 0), grains(1, 0)); }, "no job 5");
  expect_store_error([&] { store.put_floor(5, 0, grains(1, 0)); }, "no job 5");
  EXPECT_TRUE(store.taps(5).empty());
}

TEST(StoreTapsSqlite, FailedPositionsInsertRollsBackTheTapRow) {
  TempDir dir;
  const std::string path = dir.file("atomic.db");
  SqliteStore store(path);
  const std::int64_t id = store.create_job(new_job());
  store.append_tap(id, record(0, 6), grains(2, 0.0));

  // Plant an orphan positions row for tap 7 through a connection without foreign keys, so that
  // append_tap's taps insert succeeds (the tap is new) and its positions insert then fails.
  const std::vector<std::byte> planted = encode_points(grains(1, 123.0));
  {
    Database raw(path);
    raw.exec("PRAGMA foreign_keys = OFF");
    Statement s = raw.prepare(
        "INSERT INTO positions (job_id, realization, tap, data) VALUES (?1, 0, 7, ?2)");
    s.bind(1, id).bind(2, std::span<const std::byte>(planted)).run();
  }

  try {
    store.append_tap(id, record(0, 7), grains(2, 7.0));
    ADD_FAILURE() << "the positions insert should have failed";
  } catch (const StoreError& e) {
    EXPECT_NE(std::string(e.what()).find("positions of job"), std::string::npos) << e.what();
  }

  const auto taps = store.taps(id);
  ASSERT_EQ(taps.size(), 1u) << "the tap 7 row must have been rolled back";
  EXPECT_EQ(taps[0].tap, 6);
  expect_same_bits(store.positions(id, 0, 7).value(), grains(1, 123.0));  // untouched

  // The connection is left clean: no transaction open, the next append works.
  store.append_tap(id, record(0, 8), grains(2, 8.0));
  EXPECT_EQ(store.taps(id).size(), 2u);
}

TEST_P(StoreFloors, RoundTripDuplicateAndNonFinite) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t id = store.create_job(new_job());
  const std::vector<Vec3> floor = {{0.5, 0.25, -0.0}, {1e-300, 2.0 / 3.0, 0.1 + 0.2}};
  store.put_floor(id, 1, floor);
  expect_same_bits(store.floor(id, 1).value(), floor);
  EXPECT_FALSE(store.floor(id, 0).has_value());

  expect_store_error([&] { store.put_floor(id, 1, grains(2, 0.0)); }, "already stored");
  expect_same_bits(store.floor(id, 1).value(), floor);

  std::vector<Vec3> bad = grains(3, 0.0);
  bad[1].x = std::nan("");
  expect_store_error([&] { store.put_floor(id, 0, bad); }, "floor[1].x");
  EXPECT_FALSE(store.floor(id, 0).has_value());
}

TEST(StoreMove, MovedStoreKeepsWorking) {
  SqliteStore a(":memory:");
  const std::int64_t id = a.create_job(new_job());
  SqliteStore b(std::move(a));
  b.append_tap(id, record(0, 0), grains(1, 0.0));
  SqliteStore c(":memory:");
  c = std::move(b);
  EXPECT_EQ(c.taps(id).size(), 1u);
  EXPECT_EQ(c.job(id)->status, "queued");
}

// ---- Several connections on one file ------------------------------------------------------

TEST_P(StoreConcurrency, ReaderSeesAConsistentPrefixWhileAWriterAppends) {
  const std::string path = fresh_location();
  const auto writer_connection = open_store(path);
  const auto reader_connection = open_store(path);
  Store& writer = *writer_connection;
  Store& reader = *reader_connection;
  const std::int64_t id = writer.create_job(new_job());
  constexpr int kTaps = 150;
  constexpr int kGrains = 20;

  std::atomic<bool> writer_done{false};
  std::string writer_error, reader_error;
  int reads = 0;
  std::size_t last_seen = 0;

  std::thread write_thread([&] {
    try {
      for (int t = 0; t < kTaps; ++t) writer.append_tap(id, record(0, t), grains(kGrains, t));
    } catch (const std::exception& e) {
      writer_error = e.what();
    }
    writer_done = true;
  });
  std::thread read_thread([&] {
    try {
      // Stops after the first read that began once the writer had finished.
      for (bool last = false; !last;) {
        last = writer_done.load();
        const auto taps = reader.taps(id);
        ++reads;
        if (taps.size() < last_seen) throw std::runtime_error("a read saw fewer taps than before");
        last_seen = taps.size();
        for (std::size_t i = 0; i < taps.size(); ++i) {
          const TapRecord want = record(0, static_cast<int>(i));
          if (taps[i].tap != want.tap || !same_bits(taps[i].phi, want.phi) ||
              taps[i].pulse_steps != want.pulse_steps)
            throw std::runtime_error("not a prefix at index " + std::to_string(i));
        }
        if (!taps.empty()) {
          // A visible tap always has its positions: they were committed together.
          const int t = taps.back().tap;
          const auto pos = reader.positions(id, 0, t);
          if (!pos || *pos != grains(kGrains, t))
            throw std::runtime_error("tap " + std::to_string(t) + " without its positions");
        }
        std::this_thread::yield();
      }
    } catch (const std::exception& e) {
      reader_error = e.what();
    }
  });
  write_thread.join();
  read_thread.join();

  EXPECT_EQ(writer_error, "");
  EXPECT_EQ(reader_error, "");
  EXPECT_GE(reads, 1);
  EXPECT_EQ(last_seen, static_cast<std::size_t>(kTaps));
  EXPECT_EQ(reader.taps(id).size(), static_cast<std::size_t>(kTaps));
}

TEST_P(StoreConcurrency, TwoWritersOnOneFileBothSucceed) {
  const std::string path = fresh_location();
  const auto a_connection = open_store(path);
  const auto b_connection = open_store(path);
  Store& a = *a_connection;
  Store& b = *b_connection;
  const std::int64_t id = a.create_job(new_job());
  constexpr int kTaps = 100;

  std::string errors[2];
  auto append_all = [&](Store& store, int realization, std::string& error) {
    try {
      for (int t = 0; t < kTaps; ++t) {
        store.append_tap(id, record(realization, t), grains(10, t));
        store.add_cost(id, 10, 100, 0.5);
      }
    } catch (const std::exception& e) {
      error = e.what();
    }
  };
  std::thread ta([&] { append_all(a, 0, errors[0]); });
  std::thread tb([&] { append_all(b, 1, errors[1]); });
  ta.join();
  tb.join();

  EXPECT_EQ(errors[0], "");
  EXPECT_EQ(errors[1], "");
  const auto check_connection = open_store(path);
  Store& check = *check_connection;
  EXPECT_EQ(check.taps(id, 0).size(), static_cast<std::size_t>(kTaps));
  EXPECT_EQ(check.taps(id, 1).size(), static_cast<std::size_t>(kTaps));
  const auto job = check.job(id);
  EXPECT_EQ(job->steps, 2 * kTaps * 10);  // no lost update between the two connections
  EXPECT_EQ(job->particle_steps, 2 * kTaps * 100);
  EXPECT_EQ(job->wall_seconds, 2 * kTaps * 0.5);
}

// The daemon's WAL checkpoints: a connection told not to checkpoint lets the log grow past SQLite's
// 1000-page bound, and a PASSIVE checkpoint from another connection then copies all of it; the
// next commit starts the log again from the beginning.
TEST(StoreWal, CheckpointsMoveToTheConnectionThatAsks) {
  TempDir dir;
  const std::string path = dir.file("wal.db");
  constexpr int kTaps = 120, kGrains = 2000;  // 48 kB of positions a tap: ~1400 pages in all
  auto fill = [&](Store& w, std::int64_t id, int realization) {
    for (int t = 0; t < kTaps; ++t) w.append_tap(id, record(realization, t), grains(kGrains, t));
  };
  {
    SqliteStore w(path);  // SQLite's default: the writer checkpoints at 1000 pages
    const std::int64_t id = w.create_job(new_job());
    fill(w, id, 0);
    const auto after = SqliteStore(path).checkpoint_wal();
    EXPECT_FALSE(after.busy);
    EXPECT_GT(after.log_frames, 0);
    EXPECT_LT(after.log_frames, 1000 + 100) << "the writer checkpointed (and restarted the log) itself";
  }
  SqliteStore w(path);
  w.set_wal_autocheckpoint(0);
  const std::int64_t id = w.create_job(new_job(7));
  fill(w, id, 0);
  SqliteStore checkpointer(path);
  const auto done = checkpointer.checkpoint_wal();
  EXPECT_FALSE(done.busy);
  EXPECT_GT(done.log_frames, 1000 + 100) << "the writer left the log alone";
  EXPECT_EQ(done.checkpointed, done.log_frames);
  // Everything is in the database file: a fresh connection reads it, and the next commit
  // restarts the log.
  EXPECT_EQ(SqliteStore(path).taps(id).size(), static_cast<std::size_t>(kTaps));
  w.append_tap(id, record(1, 0), grains(10, 0));
  const auto next = checkpointer.checkpoint_wal();
  EXPECT_GT(next.log_frames, 0);
  EXPECT_LT(next.log_frames, 20);
  EXPECT_THROW(w.set_wal_autocheckpoint(-1), StoreError);
  const auto memory = SqliteStore(":memory:").checkpoint_wal();
  EXPECT_FALSE(memory.busy);
  EXPECT_EQ(memory.log_frames, -1);
}

}  // namespace
}  // namespace taplab::store
