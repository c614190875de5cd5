#include "store/sqlite/migrations.hpp"

#include <iterator>
#include <string>
#include <string_view>

namespace taplab::store::sqlite {

namespace {

// Migration i takes the schema from user_version i to i + 1, in one transaction. A new schema
// version appends a script here; a script, once released, is never edited.
constexpr std::string_view kMigrations[] = {
    // 1: jobs, per-tap records, positions after each tap, frozen floors.
    R"sql(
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
)sql",

    // 2: the job queue. A task is one realization of a job, claimed by one worker at a time
    // under a lease; its latest checkpoint lets another worker resume it. Jobs of schema 1 get
    // no tasks: the queue never runs them.
    R"sql(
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
)sql",

    // 3: observables computed after a tap (server/jobs/observe.hpp): one JSON result per tap and
    // observable, stored with its tap row and deleted with it (or with the job), and the
    // per-grain values behind a result, for export.
    R"sql(
CREATE TABLE observables (
  job_id      INTEGER NOT NULL,
  realization INTEGER NOT NULL,
  tap         INTEGER NOT NULL,
  name        TEXT NOT NULL CHECK (length(name) > 0),
  data        TEXT NOT NULL CHECK (json_valid(data)),  -- the result, JSON
  PRIMARY KEY (job_id, realization, tap, name),
  FOREIGN KEY (job_id, realization, tap)
    REFERENCES taps (job_id, realization, tap) ON DELETE CASCADE
);

-- One value per mobile grain, in the grains' order: N little-endian doubles (NaN: undefined).
CREATE TABLE observable_grains (
  job_id      INTEGER NOT NULL,
  realization INTEGER NOT NULL,
  tap         INTEGER NOT NULL,
  name        TEXT NOT NULL,
  data        BLOB NOT NULL,
  PRIMARY KEY (job_id, realization, tap, name),
  FOREIGN KEY (job_id, realization, tap, name)
    REFERENCES observables (job_id, realization, tap, name) ON DELETE CASCADE
);
)sql",

    // 4: the cost a job was predicted to take when it was submitted (server/jobs/cost.hpp), JSON.
    R"sql(
ALTER TABLE jobs ADD COLUMN prediction TEXT CHECK (prediction IS NULL OR json_valid(prediction));
)sql",

    // 5: how many threads stepped a tap (its wall time's context); NULL for the taps before.
    R"sql(
ALTER TABLE taps ADD COLUMN threads INTEGER CHECK (threads IS NULL OR threads >= 1);
)sql",

    // 6: where a tap's settling went (engine/records.hpp): the steps until the bulk stopped
    // sinking, and the rattlers the jammed rest criterion excused; NULL for the taps before.
    R"sql(
ALTER TABLE taps ADD COLUMN sink_steps INTEGER CHECK (sink_steps IS NULL OR sink_steps >= 0);
ALTER TABLE taps ADD COLUMN rattlers INTEGER CHECK (rattlers IS NULL OR rattlers >= 0);
)sql",

    // 7: sleeping grains (protocol.sleep_speed): the mean number asleep per settle step and the
    // number asleep at rest; NULL for the taps before (they had none).
    R"sql(
ALTER TABLE taps ADD COLUMN sleeping REAL CHECK (sleeping IS NULL OR sleeping >= 0);
ALTER TABLE taps ADD COLUMN sleeping_at_rest INTEGER CHECK (sleeping_at_rest IS NULL OR sleeping_at_rest >= 0);
)sql",

    // 8: a task's claims in a row that got no further than the furthest tap an attempt had
    // recorded before (a crash that repeats itself), and that furthest tap: a task whose daemon
    // is killed again and again but moves on between kills is not failed for it.
    R"sql(
ALTER TABLE tasks ADD COLUMN stalled INTEGER NOT NULL DEFAULT 0 CHECK (stalled >= 0);
ALTER TABLE tasks ADD COLUMN furthest_tap INTEGER NOT NULL DEFAULT -1 CHECK (furthest_tap >= -1);
)sql",

    // 9: sweeps -- a base scene and its axes, and the child jobs it was expanded into (each an
    // ordinary job; a job belongs to at most one sweep).
    R"sql(
CREATE TABLE sweeps (
  id          INTEGER PRIMARY KEY,
  created_at  REAL NOT NULL,       -- [s] Unix time
  body        TEXT NOT NULL CHECK (json_valid(body)),   -- the request as submitted
  axes        TEXT NOT NULL CHECK (json_valid(axes)),   -- {"pointer": [values]}
  prediction  TEXT CHECK (prediction IS NULL OR json_valid(prediction))  -- the whole sweep's cost
);
CREATE TABLE sweep_jobs (
  sweep_id    INTEGER NOT NULL REFERENCES sweeps (id) ON DELETE CASCADE,
  position    INTEGER NOT NULL CHECK (position >= 0),
  job_id      INTEGER NOT NULL UNIQUE REFERENCES jobs (id),
  point       TEXT NOT NULL CHECK (json_valid(point)),  -- the child's axis values
  PRIMARY KEY (sweep_id, position)
) WITHOUT ROWID;
)sql",

    // 10: owners (`taplab serve --auth`): the user whose token submitted a job or a sweep; NULL
    // for those submitted without authentication.
    R"sql(
ALTER TABLE jobs ADD COLUMN owner TEXT;
ALTER TABLE sweeps ADD COLUMN owner TEXT;
)sql",
};
static_assert(std::size(kMigrations) == kSchemaVersion,
              "kSchemaVersion must equal the number of migrations");

}  // namespace

int read_user_version(Database& db) {
  Statement s = db.prepare("PRAGMA user_version");
  StatementReset reset(s);
  if (!s.step()) throw StoreError("PRAGMA user_version returned no row");
  return static_cast<int>(s.column_int64(0));
}

void check_version_known(int version, const std::string& path) {
  if (version > kSchemaVersion)
    throw StoreError("database '" + path + "' has schema version " + std::to_string(version) +
                     ", newer than this build knows (" + std::to_string(kSchemaVersion) +
                     "): open it with a newer taplab");
  if (version < 0)
    throw StoreError("database '" + path + "' has an invalid schema version " +
                     std::to_string(version));
}

void migrate(Database& db, const std::string& path) {
  while (read_user_version(db) < kSchemaVersion) {
    // Read again under the write lock: another process opening the file may have migrated.
    Transaction tx(db);
    const int version = read_user_version(db);
    check_version_known(version, path);
    if (version == kSchemaVersion) break;  // tx rolls back an empty transaction
    db.exec(kMigrations[version]);
    db.exec("PRAGMA user_version = " + std::to_string(version + 1));
    tx.commit();
  }
}

}  // namespace taplab::store::sqlite
