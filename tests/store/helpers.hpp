// Shared by the store tests: the backends the tests run on and a fresh store location of each,
// a temporary directory, sample jobs, records and point sets whose every bit matters, and
// bit-exact comparisons.
#pragma once

#include "tests/common/postgres.hpp"
#include "tests/common/temp_dir.hpp"

#include <gtest/gtest.h>

#include <bit>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <ostream>
#include <stdexcept>
#include <string>
#include <string_view>
#include <system_error>
#include <unistd.h>
#include <vector>

#include "engine/records.hpp"
#include "engine/vec3.hpp"
#include "store/codec.hpp"
#include "store/sqlite/sqlite_store.hpp"
#include "store/store.hpp"

namespace taplab::store::test {

using engine::TapRecord;
using engine::Vec3;

using taplab::test::TempDir;  // tests/common/temp_dir.hpp

// ---- The backends ----------------------------------------------------------------------------
//
// A test that holds for every backend is a TEST_P of a suite whose fixture derives from
// BackendTest, instantiated with TAPLAB_ON_EVERY_BACKEND(Suite): it runs once per backend, named
// Suite.Test/Sqlite and Suite.Test/Postgresql. It asks the fixture for store locations and opens
// them with open_store (store/store.hpp), as many times as it needs connections. A test of SQLite
// itself (its files, pragmas, migrations, SqliteStore's own methods) stays a plain TEST.

enum class Backend { sqlite, postgresql };

inline std::string backend_name(const testing::TestParamInfo<Backend>& info) {
  return info.param == Backend::sqlite ? "Sqlite" : "Postgresql";
}
inline void PrintTo(Backend backend, std::ostream* os) {
  *os << (backend == Backend::sqlite ? "sqlite" : "postgresql");
}

#define TAPLAB_ON_EVERY_BACKEND(suite)                                                       \
  INSTANTIATE_TEST_SUITE_P(, suite,                                                          \
                           testing::Values(::taplab::store::test::Backend::sqlite,           \
                                           ::taplab::store::test::Backend::postgresql),      \
                           ::taplab::store::test::backend_name)

// One fresh, empty store of a backend, for as long as the object lives: a file in a new
// temporary directory, or ":memory:" (`in_memory`: a private database per connection, for tests
// that open it once), for SQLite; a new database on the test server for PostgreSQL.
class StoreLocation {
 public:
  StoreLocation(Backend backend, bool in_memory) {
    if (backend == Backend::postgresql) {
      database_ = std::make_unique<taplab::test::TestDatabase>();
      location_ = database_->url();
    } else if (in_memory) {
      location_ = ":memory:";
    } else {
      dir_ = std::make_unique<TempDir>("store");
      location_ = dir_->file("store.db");
    }
  }
  const std::string& location() const { return location_; }

 private:
  std::unique_ptr<TempDir> dir_;
  std::unique_ptr<taplab::test::TestDatabase> database_;
  std::string location_;
};

// The fixture of the tests that run on every backend; GetParam() is the backend. On PostgreSQL
// the test fails at once when there is no server (what is missing is the message), and skips
// only when TAPLAB_SKIP_POSTGRES=1.
class BackendTest : public testing::TestWithParam<Backend> {
 protected:
  void SetUp() override {
    if (GetParam() != Backend::postgresql) return;
    if (taplab::test::postgres_skipped()) GTEST_SKIP() << taplab::test::kPostgresSkipReason;
    try {
      (void)taplab::test::postgres_server_url();
    } catch (const std::exception& e) {
      FAIL() << e.what();
    }
  }

  Backend backend() const { return GetParam(); }

  // A fresh, empty store for this test, kept until the test ends; every open_store of it is
  // another connection to the same store.
  std::string fresh_location() { return add(false); }
  // The same for a test that opens its store once: ":memory:" on SQLite.
  std::string single_connection_location() { return add(true); }
  // A location of this backend that cannot be opened: a file in a directory that does not
  // exist, a database that does not exist on the test server.
  std::string unopenable_location() {
    if (backend() == Backend::postgresql)
      return taplab::test::postgres_url_with_database(
          taplab::test::postgres_server_url(),
          "taplab_no_such_database_" + std::to_string(::getpid()));
    dirs_.push_back(std::make_unique<TempDir>("store"));
    return dirs_.back()->file("no/such/dir/x.db");
  }

 private:
  std::string add(bool in_memory) {
    locations_.push_back(std::make_unique<StoreLocation>(backend(), in_memory));
    return locations_.back()->location();
  }
  std::vector<std::unique_ptr<StoreLocation>> locations_;
  std::vector<std::unique_ptr<TempDir>> dirs_;
};

// The schema of version 1, exactly as migration 1 creates it.
inline constexpr std::string_view kSchemaV1 = R"sql(
CREATE TABLE jobs (
  id             INTEGER PRIMARY KEY,
  created_at     REAL NOT NULL,       -- [s] Unix time
  started_at     REAL,
  finished_at    REAL,
  status         TEXT NOT NULL
                 CHECK (status IN ('queued', 'running', 'done', 'failed', 'cancelled')),
  scene_given    TEXT NOT NULL,
  scene_resolved TEXT NOT NULL,
  seed           TEXT NOT NULL,       -- uint64 as decimal text: SQLite integers are signed
  realizations   INTEGER NOT NULL,
  taps           INTEGER NOT NULL,
  grains         INTEGER NOT NULL,
  error          TEXT,
  steps          INTEGER NOT NULL DEFAULT 0,
  particle_steps INTEGER NOT NULL DEFAULT 0,
  wall_seconds   REAL NOT NULL DEFAULT 0
);
CREATE INDEX jobs_by_status ON jobs (status, id);

CREATE TABLE taps (
  job_id            INTEGER NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
  realization       INTEGER NOT NULL,
  tap               INTEGER NOT NULL,
  phi               REAL NOT NULL,
  slab_lo           REAL NOT NULL,
  slab_hi           REAL NOT NULL,
  pulse_steps       INTEGER NOT NULL,
  settle_steps      INTEGER NOT NULL,
  settle_time       REAL NOT NULL,
  kinetic_energy    REAL NOT NULL,
  rotational_energy REAL NOT NULL,
  max_overlap       REAL NOT NULL,
  wall_seconds      REAL NOT NULL,
  PRIMARY KEY (job_id, realization, tap)
) WITHOUT ROWID;

-- Unwrapped positions of every mobile grain after the tap: N*3 little-endian doubles.
CREATE TABLE positions (
  job_id      INTEGER NOT NULL,
  realization INTEGER NOT NULL,
  tap         INTEGER NOT NULL,
  data        BLOB NOT NULL,
  PRIMARY KEY (job_id, realization, tap),
  FOREIGN KEY (job_id, realization, tap)
    REFERENCES taps (job_id, realization, tap) ON DELETE CASCADE
);

-- Centres of the frozen floor grains of a realization, same encoding.
CREATE TABLE floors (
  job_id      INTEGER NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
  realization INTEGER NOT NULL,
  data        BLOB NOT NULL,
  PRIMARY KEY (job_id, realization)
);
)sql";

// What migration 2 adds to it, exactly (the queue): kSchemaV1 then this is schema version 2.
inline constexpr std::string_view kSchemaV2Delta = R"sql(
ALTER TABLE jobs ADD COLUMN cancel_requested INTEGER NOT NULL DEFAULT 0
  CHECK (cancel_requested IN (0, 1));

CREATE TABLE tasks (
  job_id      INTEGER NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
  realization INTEGER NOT NULL CHECK (realization >= 0),
  status      TEXT NOT NULL
              CHECK (status IN ('queued', 'running', 'done', 'failed', 'cancelled')),
  worker      TEXT,                          -- who holds (or last held) it
  lease_until REAL,                          -- [s] Unix time; claimable again once passed
  taps_done   INTEGER NOT NULL DEFAULT -1,   -- highest tap recorded, -1 before tap 0
  attempts    INTEGER NOT NULL DEFAULT 0,    -- claims so far
  error       TEXT,
  started_at  REAL,                          -- [s] Unix time of the first claim
  finished_at REAL,
  PRIMARY KEY (job_id, realization)
) WITHOUT ROWID;
-- Claiming walks the unfinished tasks in (job, realization) order and nothing else.
CREATE INDEX tasks_claimable ON tasks (job_id, realization)
  WHERE status IN ('queued', 'running');

-- The latest checkpoint of a task (full engine state after `tap`), for resuming only.
CREATE TABLE checkpoints (
  job_id      INTEGER NOT NULL,
  realization INTEGER NOT NULL,
  tap         INTEGER NOT NULL CHECK (tap >= 0),
  data        BLOB NOT NULL,
  PRIMARY KEY (job_id, realization),
  FOREIGN KEY (job_id, realization)
    REFERENCES tasks (job_id, realization) ON DELETE CASCADE
);
)sql";

inline NewJob new_job(std::uint64_t seed = 42) {
  return NewJob{.scene_given = R"({"grains":100})",
                .scene_resolved = R"({"grains":100,"seed":42})",
                .seed = seed,
                .realizations = 2,
                .taps = 10,
                .grains = 100,
                .prediction = std::nullopt,
                .owner = std::nullopt};
}

// Every field distinct and not representable in few digits, so a swapped or rounded column shows.
inline TapRecord record(int realization, int tap) {
  TapRecord r;
  r.realization = realization;
  r.tap = tap;
  r.phi = 0.6 + 1e-3 * tap + 0.1 / 3.0;
  r.slab_lo = 1.0 / 7.0;
  r.slab_hi = 10.0 + 1.0 / 9.0;
  r.pulse_steps = (std::int64_t{1} << 40) + tap;  // beyond 32 bits
  r.settle_steps = 123456789 + realization;
  r.settle_time = 0.25 + 1e-17 * tap;
  r.kinetic_energy = 1e-300;
  r.rotational_energy = 5e-324;  // the smallest subnormal
  r.max_overlap = 0.1 + 0.2;
  r.wall_seconds = 3.5e-3 * (tap + 1);
  r.threads = 1 + (tap + realization) % 3;
  return r;
}

inline std::vector<Vec3> grains(int n, double shift) {
  std::vector<Vec3> p;
  for (int i = 0; i < n; ++i) p.push_back({shift + i / 3.0, -shift - i * 0.1, 1e-9 * i});
  return p;
}

inline bool same_bits(double a, double b) {
  return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b);
}

inline void expect_same_bits(const std::vector<Vec3>& got, const std::vector<Vec3>& want) {
  ASSERT_EQ(got.size(), want.size());
  for (std::size_t i = 0; i < got.size(); ++i) {
    EXPECT_TRUE(same_bits(got[i].x, want[i].x)) << "grain " << i << " x";
    EXPECT_TRUE(same_bits(got[i].y, want[i].y)) << "grain " << i << " y";
    EXPECT_TRUE(same_bits(got[i].z, want[i].z)) << "grain " << i << " z";
  }
}

inline void expect_same_record(const TapRecord& got, const TapRecord& want) {
  EXPECT_EQ(got.realization, want.realization);
  EXPECT_EQ(got.tap, want.tap);
  EXPECT_TRUE(same_bits(got.phi, want.phi));
  EXPECT_TRUE(same_bits(got.slab_lo, want.slab_lo));
  EXPECT_TRUE(same_bits(got.slab_hi, want.slab_hi));
  EXPECT_EQ(got.pulse_steps, want.pulse_steps);
  EXPECT_EQ(got.settle_steps, want.settle_steps);
  EXPECT_TRUE(same_bits(got.settle_time, want.settle_time));
  EXPECT_TRUE(same_bits(got.kinetic_energy, want.kinetic_energy));
  EXPECT_TRUE(same_bits(got.rotational_energy, want.rotational_energy));
  EXPECT_TRUE(same_bits(got.max_overlap, want.max_overlap));
  EXPECT_TRUE(same_bits(got.wall_seconds, want.wall_seconds));
  EXPECT_EQ(got.threads, want.threads);
}

// Runs f, expects a StoreError whose message contains `needle`.
template <class F>
void expect_store_error(F&& f, const std::string& needle) {
  try {
    f();
    ADD_FAILURE() << "no StoreError; expected one mentioning '" << needle << "'";
  } catch (const StoreError& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos)
        << "message '" << e.what() << "' does not mention '" << needle << "'";
  }
}

}  // namespace taplab::store::test
