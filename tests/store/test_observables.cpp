// Tests of the observables of schema 3: the migration from schema 2, storing and reading results
// and their per-grain values bit for bit, what is refused (and that a refusal writes nothing),
// storing them with a tap in one transaction, and the deletion of a resumed task's observables
// beyond its checkpoint.
#include "store/codec.hpp"
#include "store/sqlite/sqlite_store.hpp"
#include "store/store.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "tests/store/helpers.hpp"

namespace taplab::store {
namespace {

using engine::TapRecord;
using engine::Vec3;
using namespace taplab::store::test;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

// A job with taps 0..taps-1 recorded for realization 0 (and 1 when `both`).
std::int64_t job_with_taps(Store& store, int taps, bool both = false) {
  const std::int64_t job = store.create_job(new_job());
  for (int r = 0; r < (both ? 2 : 1); ++r)
    for (int n = 0; n < taps; ++n) store.append_tap(job, record(r, n), grains(5, n));
  return job;
}

// The rows of `table` in the store at `location`, through a connection of its own.
std::int64_t count_rows(Backend backend, const std::string& location, const char* table) {
  const std::string sql = std::string("SELECT count(*) FROM ") + table;
  if (backend == Backend::postgresql) {
    pqxx::connection c(location);
    pqxx::nontransaction tx(c);
    return tx.exec1(sql)[0].as<std::int64_t>();
  }
  Database raw(location);
  Statement s = raw.prepare(sql);
  StatementReset reset(s);
  EXPECT_TRUE(s.step());
  return s.column_int64(0);
}

void expect_same_doubles(const std::vector<double>& got, const std::vector<double>& want) {
  ASSERT_EQ(got.size(), want.size());
  for (std::size_t i = 0; i < got.size(); ++i) EXPECT_TRUE(same_bits(got[i], want[i])) << "value " << i;
}

// The suite that runs on every backend (tests/store/helpers.hpp).
class StoreObservables : public BackendTest {};
TAPLAB_ON_EVERY_BACKEND(StoreObservables);

// ---- Encoding

TEST(StoreEncoding, PerGrainValuesAreLittleEndianBinary64) {
  const std::vector<double> v = {1.0, -0.0};
  const auto bytes = encode_doubles(v);
  ASSERT_EQ(bytes.size(), 16u);
  EXPECT_EQ(bytes[6], std::byte{0xf0});  // 1.0 = 0x3ff0000000000000, little-endian
  EXPECT_EQ(bytes[7], std::byte{0x3f});
  EXPECT_EQ(bytes[15], std::byte{0x80});  // the sign of -0.0
  expect_same_doubles(decode_doubles(bytes), v);
  EXPECT_THROW(decode_doubles(std::span(bytes).first(12)), StoreError);
  EXPECT_TRUE(decode_doubles({}).empty());
}

// ---- Storing and reading

TEST_P(StoreObservables, ResultAndPerGrainValuesRoundTripExactly) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t job = job_with_taps(store, 3);
  const std::string text = R"({"tap": 2, "histogram": {"edges": [0.6, 0.61], "counts": [3]}, "k": null})";
  // Subnormals, -0.0, a NaN (undefined for that grain), the extremes.
  const std::vector<double> values = {0.1 + 0.2, -0.0, 5e-324, kNaN, std::numeric_limits<double>::max(), -1e-300};
  store.put_observable(job, 0, 2, "voronoi", text, values);
  const auto rows = store.observables(job);
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(rows[0].realization, 0);
  EXPECT_EQ(rows[0].tap, 2);
  EXPECT_EQ(rows[0].name, "voronoi");
  EXPECT_EQ(rows[0].json, text);  // the text as given, not reformatted
  const auto back = store.observable_grains(job, 0, 2, "voronoi");
  ASSERT_TRUE(back.has_value());
  expect_same_doubles(*back, values);
  EXPECT_TRUE(std::isnan((*back)[3]));
  // Without per-grain values there is no per-grain row.
  store.put_observable(job, 0, 2, "gr", R"({"g": [1, 2]})");
  EXPECT_FALSE(store.observable_grains(job, 0, 2, "gr").has_value());
  EXPECT_FALSE(store.observable_grains(job, 0, 1, "voronoi").has_value());
  EXPECT_FALSE(store.observable_grains(job + 1, 0, 2, "voronoi").has_value());
}

TEST_P(StoreObservables, FiltersOrderAndIndex) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t job = job_with_taps(store, 3, true);
  const std::int64_t other = job_with_taps(store, 1);
  // Stored out of order on purpose.
  store.put_observable(job, 1, 2, "voronoi", "{\"r\":1,\"n\":2}", std::vector<double>{1, 2, 3});
  store.put_observable(job, 0, 2, "voronoi", "{\"r\":0,\"n\":2}", std::vector<double>{4});
  store.put_observable(job, 0, 1, "voronoi", "{\"r\":0,\"n\":1}");
  store.put_observable(job, 1, 1, "displacements", "{\"r\":1,\"n\":1}", std::vector<double>{kNaN});
  store.put_observable(job, 0, 2, "displacements", "{\"r\":0,\"n\":2}");
  store.put_observable(other, 0, 0, "voronoi", "{\"other\":true}");

  auto keys_of = [](const std::vector<ObservableRow>& rows) {
    std::vector<std::string> out;
    for (const auto& r : rows) out.push_back(r.name + "/" + std::to_string(r.tap) + "/" + std::to_string(r.realization));
    return out;
  };
  // By name, then tap, then realization.
  EXPECT_EQ(keys_of(store.observables(job)),
            (std::vector<std::string>{"displacements/1/1", "displacements/2/0", "voronoi/1/0", "voronoi/2/0",
                                      "voronoi/2/1"}));
  EXPECT_EQ(keys_of(store.observables(job, 0)),
            (std::vector<std::string>{"displacements/2/0", "voronoi/1/0", "voronoi/2/0"}));
  EXPECT_EQ(keys_of(store.observables(job, std::nullopt, "voronoi")),
            (std::vector<std::string>{"voronoi/1/0", "voronoi/2/0", "voronoi/2/1"}));
  EXPECT_EQ(keys_of(store.observables(job, std::nullopt, std::nullopt, 2)),
            (std::vector<std::string>{"displacements/2/0", "voronoi/2/0", "voronoi/2/1"}));
  EXPECT_EQ(keys_of(store.observables(job, 1, "voronoi", 2)), (std::vector<std::string>{"voronoi/2/1"}));
  EXPECT_EQ(store.observables(job, 1, "voronoi", 2)[0].json, "{\"r\":1,\"n\":2}");
  EXPECT_TRUE(store.observables(job, 0, "gr").empty());
  EXPECT_TRUE(store.observables(job + 100).empty());

  const auto index = store.observable_index(job);
  ASSERT_EQ(index.size(), 5u);
  std::vector<std::string> listed;
  for (const auto& k : index)
    listed.push_back(k.name + "/" + std::to_string(k.tap) + "/" + std::to_string(k.realization) +
                     (k.per_grain ? "+grains" : ""));
  EXPECT_EQ(listed, (std::vector<std::string>{"displacements/1/1+grains", "displacements/2/0", "voronoi/1/0",
                                              "voronoi/2/0+grains", "voronoi/2/1+grains"}));
  EXPECT_EQ(store.observable_index(other).size(), 1u);
  EXPECT_TRUE(store.observable_index(job + 100).empty());
}

// ---- What is refused

TEST_P(StoreObservables, DuplicateIsRefusedAndTheFirstStays) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t job = job_with_taps(store, 1);
  store.put_observable(job, 0, 0, "forces", "{\"first\":1}", std::vector<double>{1.5});
  expect_store_error([&] { store.put_observable(job, 0, 0, "forces", "{\"second\":2}", std::vector<double>{2.5}); },
                     "already stored");
  expect_store_error([&] { store.put_observable(job, 0, 0, "forces", "{\"second\":2}"); }, "already stored");
  ASSERT_EQ(store.observables(job).size(), 1u);
  EXPECT_EQ(store.observables(job)[0].json, "{\"first\":1}");
  EXPECT_EQ(*store.observable_grains(job, 0, 0, "forces"), (std::vector<double>{1.5}));
}

TEST_P(StoreObservables, RefusalsWriteNothing) {
  const std::string path = fresh_location();
  const auto opened = open_store(path);
  Store& store = *opened;
  const std::int64_t job = job_with_taps(store, 2);
  // A tap that is not recorded, a job that does not exist.
  expect_store_error([&] { store.put_observable(job, 0, 2, "voronoi", "{}"); }, "not recorded");
  expect_store_error([&] { store.put_observable(job, 1, 0, "voronoi", "{}"); }, "not recorded");
  expect_store_error([&] { store.put_observable(job + 1, 0, 0, "voronoi", "{}"); }, "not recorded");
  // Not JSON (NaN is not JSON either: a writer must use null), with per-grain values that would
  // otherwise be stored: neither row is written.
  for (const char* bad : {"", "{", "{'a': 1}", "{\"a\": NaN}", "[1, 2", "tap 3"})
    expect_store_error([&] { store.put_observable(job, 0, 0, "voronoi", bad, std::vector<double>{1.0}); },
                       "not valid JSON");
  // Infinities in the per-grain values, named by index; NaN is fine.
  expect_store_error([&] { store.put_observable(job, 0, 0, "voronoi", "{}", std::vector<double>{1, 2, kInf}); },
                     "per-grain value 2 of observable 'voronoi' is +inf");
  expect_store_error([&] { store.put_observable(job, 0, 0, "voronoi", "{}", std::vector<double>{-kInf}); },
                     "-inf");
  // Keys.
  expect_store_error([&] { store.put_observable(job, 0, 0, "", "{}"); }, "needs a name");
  expect_store_error([&] { store.put_observable(job, -1, 0, "voronoi", "{}"); }, ">= 0");
  expect_store_error([&] { store.put_observable(job, 0, -1, "voronoi", "{}"); }, ">= 0");
  EXPECT_EQ(count_rows(backend(), path, "observables"), 0);
  EXPECT_EQ(count_rows(backend(), path, "observable_grains"), 0);
  // And after all that the same key can be stored.
  store.put_observable(job, 0, 0, "voronoi", "{}", std::vector<double>{kNaN});
  EXPECT_EQ(count_rows(backend(), path, "observables"), 1);
  EXPECT_EQ(count_rows(backend(), path, "observable_grains"), 1);
}

// ---- With the tap, in one transaction

TEST_P(StoreObservables, AppendTapStoresTheTapsObservablesOrNothing) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t job = store.create_job(new_job());
  const std::vector<ObservableInput> good = {{"voronoi", "{\"v\":1}", {0.9, 1.1}}, {"gr", "{\"g\":[]}", {}}};
  store.append_tap(job, record(0, 0), grains(2, 0), good);
  ASSERT_EQ(store.observables(job).size(), 2u);
  EXPECT_EQ(*store.observable_grains(job, 0, 0, "voronoi"), (std::vector<double>{0.9, 1.1}));
  // One bad observable: neither the tap nor any observable is recorded.
  const std::vector<ObservableInput> bad_json = {{"voronoi", "{\"v\":1}", {}}, {"gr", "{oops", {}}};
  expect_store_error([&] { store.append_tap(job, record(0, 1), grains(2, 1), bad_json); }, "not valid JSON");
  const std::vector<ObservableInput> twice = {{"voronoi", "{}", {}}, {"voronoi", "{}", {}}};
  expect_store_error([&] { store.append_tap(job, record(0, 1), grains(2, 1), twice); }, "already stored");
  const std::vector<ObservableInput> infinite = {{"voronoi", "{}", {kInf}}};
  expect_store_error([&] { store.append_tap(job, record(0, 1), grains(2, 1), infinite); }, "+inf");
  const std::vector<ObservableInput> unnamed = {{"", "{}", {}}};
  expect_store_error([&] { store.append_tap(job, record(0, 1), grains(2, 1), unnamed); }, "needs a name");
  EXPECT_EQ(store.taps(job).size(), 1u);
  EXPECT_EQ(store.observables(job).size(), 2u);
  EXPECT_FALSE(store.positions(job, 0, 1).has_value());
}

TEST_P(StoreObservables, AppendTaskTapStoresThemUnderTheLease) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  const std::int64_t job = store.create_job(new_job());
  const auto claim = store.claim_task("w1", 60);
  ASSERT_TRUE(claim.has_value());
  const std::vector<ObservableInput> obs = {{"displacements", "{\"alpha2\":{\"h\":null}}", {kNaN, 0.5}}};
  store.append_task_tap(job, record(0, 0), grains(2, 0), "w1", 60, {}, obs);
  ASSERT_EQ(store.observables(job, 0, "displacements", 0).size(), 1u);
  expect_same_doubles(*store.observable_grains(job, 0, 0, "displacements"), {kNaN, 0.5});
  // Another worker does not hold the task: LeaseLost, nothing written.
  EXPECT_THROW(store.append_task_tap(job, record(0, 1), grains(2, 1), "w2", 60, {}, obs), LeaseLost);
  EXPECT_TRUE(store.observables(job, 0, std::nullopt, 1).empty());
  // A bad observable rolls back the tap too (and the lease renewal with it).
  const std::vector<ObservableInput> bad = {{"gr", "not json", {}}};
  expect_store_error([&] { store.append_task_tap(job, record(0, 1), grains(2, 1), "w1", 60, {}, bad); },
                     "not valid JSON");
  EXPECT_EQ(store.taps(job, 0).size(), 1u);
  EXPECT_EQ(store.tasks(job)[0].taps_done, 0);
}

// ---- Resuming

TEST_P(StoreObservables, ResumedClaimDeletesTheObservablesBeyondTheCheckpoint) {
  const auto opened = open_store(single_connection_location());
  Store& store = *opened;
  double clock = 1000;
  store.set_clock_for_tests([&] { return clock; });
  NewJob nj = new_job();
  nj.realizations = 2;
  const std::int64_t job = store.create_job(nj);
  const auto first = store.claim_task("w1", 10);
  const auto second = store.claim_task("w2", 10);
  ASSERT_TRUE(first && second);
  ASSERT_EQ(first->realization, 0);
  const std::vector<std::byte> ck = {std::byte{1}, std::byte{2}};
  for (int n = 0; n <= 4; ++n) {
    const std::vector<ObservableInput> obs = {{"voronoi", "{\"n\":" + std::to_string(n) + "}", {double(n)}},
                                              {"gr", "{}", {}}};
    store.append_task_tap(job, record(0, n), grains(3, n), "w1", 10, n == 2 ? std::span(ck) : std::span<const std::byte>{},
                          obs);
    store.append_task_tap(job, record(1, n), grains(3, n), "w2", 10, {}, obs);
  }
  ASSERT_EQ(store.observables(job, 0).size(), 10u);
  // w1's lease expires (w2 renews); the next claim resumes realization 0 from tap 2.
  clock += 5;
  store.renew_lease(job, 1, "w2", 10);
  clock += 6;
  const auto resumed = store.claim_task("w3", 10);
  ASSERT_TRUE(resumed.has_value());
  EXPECT_EQ(resumed->realization, 0);
  ASSERT_EQ(resumed->checkpoint_tap, 2);
  std::vector<int> taps;
  for (const auto& row : store.observables(job, 0, "voronoi")) taps.push_back(row.tap);
  EXPECT_EQ(taps, (std::vector<int>{0, 1, 2}));
  EXPECT_EQ(store.observables(job, 0, "gr").size(), 3u);
  EXPECT_TRUE(store.observable_grains(job, 0, 2, "voronoi").has_value());
  EXPECT_FALSE(store.observable_grains(job, 0, 3, "voronoi").has_value());
  EXPECT_FALSE(store.observable_grains(job, 0, 4, "voronoi").has_value());
  // The other realization is untouched.
  EXPECT_EQ(store.observables(job, 1).size(), 10u);
  // The resumed worker records tap 3 again, observables included.
  store.append_task_tap(job, record(0, 3), grains(3, 3), "w3", 10, {}, std::vector<ObservableInput>{{"voronoi", "{}", {}}});
  EXPECT_EQ(store.observables(job, 0, "voronoi", 3).size(), 1u);

  // Realization 1 without a checkpoint: a resume drops all its observables.
  clock += 20;
  const auto restarted = store.claim_task("w4", 10);
  ASSERT_TRUE(restarted.has_value());
  ASSERT_EQ(restarted->realization, 0);  // realization 0's w3 lease expired too: it comes first
  const auto restarted1 = store.claim_task("w5", 10);
  ASSERT_TRUE(restarted1.has_value());
  EXPECT_EQ(restarted1->realization, 1);
  EXPECT_FALSE(restarted1->checkpoint_tap.has_value());
  EXPECT_TRUE(store.observables(job, 1).empty());
  EXPECT_FALSE(store.observable_grains(job, 1, 0, "voronoi").has_value());
}

// ---- Migration

TEST(StoreMigration, Version2DatabaseGainsTheObservablesTables) {
  TempDir dir;
  const std::string path = dir.file("v2.db");
  {
    Database raw(path);
    raw.exec(kSchemaV1);
    raw.exec(kSchemaV2Delta);
    raw.exec("PRAGMA user_version = 2");
    raw.exec(
        "INSERT INTO jobs (id, created_at, status, scene_given, scene_resolved, seed, realizations, taps, "
        "grains, cancel_requested) VALUES (1, 1.7e9, 'running', '{}', '{\"seed\":1}', '7', 1, 5, 10, 0)");
    raw.exec("INSERT INTO tasks (job_id, realization, status, worker, lease_until, taps_done, attempts) "
             "VALUES (1, 0, 'running', 'w', 2e9, 0, 1)");
    const TapRecord r = record(0, 0);
    Statement tap = raw.prepare("INSERT INTO taps VALUES (1, 0, 0, ?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)");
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
    EXPECT_EQ(store.schema_version(), kSchemaVersion);
    // The old job, task and tap read as before; no observables.
    EXPECT_EQ(store.job(1)->seed, 7u);
    EXPECT_EQ(store.tasks(1).at(0).worker, "w");
    ASSERT_EQ(store.taps(1).size(), 1u);
    TapRecord old = record(0, 0);
    old.threads = 0;  // a tap of schema < 5 does not say
    expect_same_record(store.taps(1)[0], old);
    EXPECT_TRUE(store.observables(1).empty());
    EXPECT_TRUE(store.observable_index(1).empty());
    // The old tap takes observables; the old worker still holds its task and appends with them.
    store.put_observable(1, 0, 0, "voronoi", "{}", std::vector<double>{0.75});
    store.append_task_tap(1, record(0, 1), grains(10, 1), "w", 60, {}, std::vector<ObservableInput>{{"gr", "{}", {}}});
    EXPECT_EQ(store.observable_index(1).size(), 2u);
  }
  Database raw(path);
  Statement v = raw.prepare("PRAGMA user_version");
  ASSERT_TRUE(v.step());
  EXPECT_EQ(v.column_int64(0), kSchemaVersion);
  v.reset();
  Statement fk = raw.prepare("SELECT \"table\", on_delete FROM pragma_foreign_key_list('observables')");
  ASSERT_TRUE(fk.step());
  EXPECT_EQ(fk.column_text(0), "taps");
  EXPECT_EQ(fk.column_text(1), "CASCADE");
  fk.reset();
  Statement fk2 = raw.prepare("SELECT \"table\", on_delete FROM pragma_foreign_key_list('observable_grains')");
  ASSERT_TRUE(fk2.step());
  EXPECT_EQ(fk2.column_text(0), "observables");
  EXPECT_EQ(fk2.column_text(1), "CASCADE");
  fk2.reset();
  SqliteStore again(path);
  EXPECT_EQ(again.schema_version(), kSchemaVersion);
  EXPECT_EQ(again.observable_index(1).size(), 2u);
}

TEST(StoreObservablesSqlite, DeletingTheTapOrTheJobDeletesItsObservables) {
  TempDir dir;
  const std::string path = dir.file("c.db");
  std::int64_t job = 0;
  {
    SqliteStore store(path);
    job = job_with_taps(store, 2);
    store.put_observable(job, 0, 0, "voronoi", "{}", std::vector<double>{1});
    store.put_observable(job, 0, 1, "voronoi", "{}", std::vector<double>{2});
  }
  Database raw(path);
  raw.exec("PRAGMA foreign_keys = ON");
  raw.exec("DELETE FROM taps WHERE job_id = " + std::to_string(job) + " AND tap = 1");
  Statement n = raw.prepare("SELECT count(*), (SELECT count(*) FROM observable_grains) FROM observables");
  ASSERT_TRUE(n.step());
  EXPECT_EQ(n.column_int64(0), 1);
  EXPECT_EQ(n.column_int64(1), 1);
  n.reset();
  raw.exec("DELETE FROM jobs WHERE id = " + std::to_string(job));
  ASSERT_TRUE(n.step());
  EXPECT_EQ(n.column_int64(0), 0);
  EXPECT_EQ(n.column_int64(1), 0);
  n.reset();
}

}  // namespace
}  // namespace taplab::store
