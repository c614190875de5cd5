#include "store/store.hpp"

#include <sqlite3.h>

#include <bit>
#include <cassert>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstring>
#include <initializer_list>
#include <iterator>
#include <limits>
#include <utility>

namespace taplab::store {

// ---------------------------------------------------------------------------------------------
// Errors

StoreError::StoreError(const std::string& what, int code) : std::runtime_error(what), code_(code) {}

namespace {

std::string with_sql(std::string message, std::string_view sql) {
  message += " [SQL: ";
  message += sql;
  message += ']';
  return message;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Database

Database::Database(const std::string& path) {
  constexpr int kFlags = SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_NOMUTEX;
  const int rc = sqlite3_open_v2(path.c_str(), &db_, kFlags, nullptr);
  if (rc != SQLITE_OK) {
    const std::string message = db_ ? sqlite3_errmsg(db_) : sqlite3_errstr(rc);
    sqlite3_close_v2(db_);
    db_ = nullptr;
    throw StoreError("cannot open database '" + path + "': " + message, rc);
  }
  sqlite3_extended_result_codes(db_, 1);
}

Database::~Database() {
  // close_v2: if a statement outlived us, the connection closes when it is finalized.
  if (db_) sqlite3_close_v2(db_);
}

Database::Database(Database&& other) noexcept : db_(std::exchange(other.db_, nullptr)) {}

Database& Database::operator=(Database&& other) noexcept {
  if (this != &other) {
    if (db_) sqlite3_close_v2(db_);
    db_ = std::exchange(other.db_, nullptr);
  }
  return *this;
}

void Database::exec(std::string_view sql) {
  assert(db_);
  const std::string text(sql);  // sqlite3_exec wants a NUL-terminated string
  char* message = nullptr;
  const int rc = sqlite3_exec(db_, text.c_str(), nullptr, nullptr, &message);
  if (rc != SQLITE_OK) {
    std::string what = message ? message : sqlite3_errstr(rc);
    sqlite3_free(message);
    throw StoreError(with_sql(std::move(what), sql), rc);
  }
}

Statement Database::prepare(std::string_view sql) {
  assert(db_);
  return Statement(db_, sql);
}

std::int64_t Database::last_insert_rowid() const { return sqlite3_last_insert_rowid(db_); }
std::int64_t Database::changes() const { return sqlite3_changes64(db_); }
bool Database::in_transaction() const { return db_ && sqlite3_get_autocommit(db_) == 0; }

std::string Database::filename() const {
  const char* name = sqlite3_db_filename(db_, "main");
  return name ? name : "";
}

// ---------------------------------------------------------------------------------------------
// Statement

Statement::Statement(sqlite3* db, std::string_view sql) {
  assert(db);
  if (sql.size() > static_cast<std::size_t>(std::numeric_limits<int>::max()))
    throw StoreError("SQL text too long");
  const char* tail = nullptr;
  // PERSISTENT: these statements are kept for the life of the Store.
  const int rc = sqlite3_prepare_v3(db, sql.data(), static_cast<int>(sql.size()),
                                    SQLITE_PREPARE_PERSISTENT, &stmt_, &tail);
  if (rc != SQLITE_OK) {
    sqlite3_finalize(stmt_);
    stmt_ = nullptr;
    throw StoreError(with_sql(std::string("prepare: ") + sqlite3_errmsg(db), sql), rc);
  }
  if (!stmt_) throw StoreError(with_sql("prepare: no statement in the SQL", sql));
  const std::string_view rest(tail, static_cast<std::size_t>(sql.data() + sql.size() - tail));
  if (rest.find_first_not_of(" \t\r\n;") != std::string_view::npos) {
    sqlite3_finalize(stmt_);
    stmt_ = nullptr;
    throw StoreError(with_sql("prepare: more than one statement (use Database::exec)", sql));
  }
}

Statement::~Statement() { sqlite3_finalize(stmt_); }  // finalize(nullptr) is a no-op

Statement::Statement(Statement&& other) noexcept : stmt_(std::exchange(other.stmt_, nullptr)) {}

Statement& Statement::operator=(Statement&& other) noexcept {
  if (this != &other) {
    sqlite3_finalize(stmt_);
    stmt_ = std::exchange(other.stmt_, nullptr);
  }
  return *this;
}

void Statement::fail(int rc, std::string_view doing) const {
  std::string message(doing);
  message += ": ";
  message += sqlite3_errmsg(sqlite3_db_handle(stmt_));
  throw StoreError(with_sql(std::move(message), sql()), rc);
}

void Statement::check_bind(int rc, int index) const {
  if (rc != SQLITE_OK) fail(rc, "bind parameter " + std::to_string(index));
}

Statement& Statement::bind(int index, std::int64_t value) {
  assert(stmt_);
  check_bind(sqlite3_bind_int64(stmt_, index, value), index);
  return *this;
}

Statement& Statement::bind(int index, int value) {
  assert(stmt_);
  check_bind(sqlite3_bind_int(stmt_, index, value), index);
  return *this;
}

Statement& Statement::bind(int index, double value) {
  assert(stmt_);
  check_bind(sqlite3_bind_double(stmt_, index, value), index);
  return *this;
}

Statement& Statement::bind(int index, std::string_view text) {
  assert(stmt_);
  // A null data pointer would bind SQL NULL; an empty string is a value.
  const char* data = text.data() ? text.data() : "";
  check_bind(sqlite3_bind_text64(stmt_, index, data, text.size(), SQLITE_TRANSIENT, SQLITE_UTF8),
             index);
  return *this;
}

Statement& Statement::bind(int index, std::span<const std::byte> blob) {
  assert(stmt_);
  // Same trap as for text: an empty blob must not become NULL.
  const int rc = blob.empty()
                     ? sqlite3_bind_zeroblob(stmt_, index, 0)
                     : sqlite3_bind_blob64(stmt_, index, blob.data(), blob.size(), SQLITE_TRANSIENT);
  check_bind(rc, index);
  return *this;
}

Statement& Statement::bind(int index, std::nullptr_t) {
  assert(stmt_);
  check_bind(sqlite3_bind_null(stmt_, index), index);
  return *this;
}

bool Statement::step() {
  assert(stmt_);
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  fail(rc, "step");
}

void Statement::run() {
  StatementReset reset(*this);
  if (step()) throw StoreError(with_sql("run: the statement returned a row", sql()));
}

void Statement::reset() noexcept {
  if (!stmt_) return;
  sqlite3_reset(stmt_);  // returns the last step's error, already reported
  sqlite3_clear_bindings(stmt_);
}

bool Statement::column_is_null(int column) const {
  return sqlite3_column_type(stmt_, column) == SQLITE_NULL;
}

std::int64_t Statement::column_int64(int column) const {
  return sqlite3_column_int64(stmt_, column);
}

double Statement::column_double(int column) const { return sqlite3_column_double(stmt_, column); }

std::optional<double> Statement::column_optional_double(int column) const {
  if (column_is_null(column)) return std::nullopt;
  return column_double(column);
}

std::string Statement::column_text(int column) const {
  const auto* text = reinterpret_cast<const char*>(sqlite3_column_text(stmt_, column));
  const int bytes = sqlite3_column_bytes(stmt_, column);  // after _text, as the docs require
  return text ? std::string(text, static_cast<std::size_t>(bytes)) : std::string();
}

std::optional<std::string> Statement::column_optional_text(int column) const {
  if (column_is_null(column)) return std::nullopt;
  return column_text(column);
}

std::vector<std::byte> Statement::column_blob(int column) const {
  const auto* data = static_cast<const std::byte*>(sqlite3_column_blob(stmt_, column));
  const int bytes = sqlite3_column_bytes(stmt_, column);
  if (!data || bytes <= 0) return {};
  return std::vector<std::byte>(data, data + bytes);
}

std::string Statement::sql() const {
  const char* text = stmt_ ? sqlite3_sql(stmt_) : nullptr;
  return text ? text : "";
}

// ---------------------------------------------------------------------------------------------
// Transaction

Transaction::Transaction(Database& db) : db_(db) { db_.exec("BEGIN IMMEDIATE"); }

Transaction::~Transaction() {
  // Some errors (disk full, I/O) already rolled the transaction back: roll back only if open.
  if (!committed_ && db_.in_transaction())
    sqlite3_exec(db_.handle(), "ROLLBACK", nullptr, nullptr, nullptr);
}

void Transaction::commit() {
  assert(!committed_);
  db_.exec("COMMIT");
  committed_ = true;
}

// ---------------------------------------------------------------------------------------------
// Point encoding

namespace {

static_assert(std::endian::native == std::endian::little,
              "the point encoding is little-endian; this host needs a byte swap in encode/decode");
static_assert(std::numeric_limits<double>::is_iec559 && sizeof(double) == 8,
              "the point encoding is IEEE-754 binary64");
constexpr std::size_t kPointBytes = 3 * sizeof(double);

}  // namespace

std::vector<std::byte> encode_points(std::span<const engine::Vec3> points) {
  std::vector<std::byte> bytes(points.size() * kPointBytes);
  std::byte* out = bytes.data();
  for (const engine::Vec3& p : points) {
    std::memcpy(out, &p.x, sizeof(double));
    std::memcpy(out + sizeof(double), &p.y, sizeof(double));
    std::memcpy(out + 2 * sizeof(double), &p.z, sizeof(double));
    out += kPointBytes;
  }
  return bytes;
}

std::vector<engine::Vec3> decode_points(std::span<const std::byte> bytes) {
  if (bytes.size() % kPointBytes != 0)
    throw StoreError("point data of " + std::to_string(bytes.size()) +
                     " bytes is not a whole number of 3-vectors of doubles");
  std::vector<engine::Vec3> points(bytes.size() / kPointBytes);
  const std::byte* in = bytes.data();
  for (engine::Vec3& p : points) {
    std::memcpy(&p.x, in, sizeof(double));
    std::memcpy(&p.y, in + sizeof(double), sizeof(double));
    std::memcpy(&p.z, in + 2 * sizeof(double), sizeof(double));
    in += kPointBytes;
  }
  return points;
}

std::vector<std::byte> encode_doubles(std::span<const double> values) {
  std::vector<std::byte> bytes(values.size() * sizeof(double));
  if (!values.empty()) std::memcpy(bytes.data(), values.data(), bytes.size());
  return bytes;
}

std::vector<double> decode_doubles(std::span<const std::byte> bytes) {
  if (bytes.size() % sizeof(double) != 0)
    throw StoreError("per-grain data of " + std::to_string(bytes.size()) +
                     " bytes is not a whole number of doubles");
  std::vector<double> values(bytes.size() / sizeof(double));
  if (!values.empty()) std::memcpy(values.data(), bytes.data(), bytes.size());
  return values;
}

// ---------------------------------------------------------------------------------------------
// Schema

namespace {

constexpr int kBusyTimeoutMs = 5000;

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

    // 3: observables computed after a tap (server/observe.hpp): one JSON result per tap and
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

    // 4: the cost a job was predicted to take when it was submitted (server/cost.hpp), JSON.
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
};
static_assert(std::size(kMigrations) == kSchemaVersion,
              "kSchemaVersion must equal the number of migrations");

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

// ---------------------------------------------------------------------------------------------
// Helpers

double unix_now() {
  using namespace std::chrono;
  return duration<double>(system_clock::now().time_since_epoch()).count();
}

bool is_status(std::string_view s) {
  return s == "queued" || s == "running" || s == "done" || s == "failed" || s == "cancelled";
}

bool is_end_status(std::string_view s) { return s == "done" || s == "failed" || s == "cancelled"; }

std::string task_name(std::int64_t job, int realization) {
  return "job " + std::to_string(job) + " realization " + std::to_string(realization);
}


std::string job_name(std::int64_t job) { return "job " + std::to_string(job); }

int to_int(std::int64_t value, std::string_view what) {
  if (value < std::numeric_limits<int>::min() || value > std::numeric_limits<int>::max())
    throw StoreError("stored " + std::string(what) + " " + std::to_string(value) +
                     " does not fit an int");
  return static_cast<int>(value);
}

std::uint64_t parse_seed(const std::string& text, std::int64_t job) {
  std::uint64_t seed = 0;
  const char* end = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data(), end, seed);
  if (text.empty() || ec != std::errc{} || ptr != end)
    throw StoreError(job_name(job) + ": stored seed '" + text + "' is not a uint64");
  return seed;
}

void require_finite(double value, std::string_view doing, std::string_view field) {
  if (!std::isfinite(value))
    throw StoreError(std::string(doing) + ": " + std::string(field) + " is not finite (" +
                     std::to_string(value) + ")");
}

void require_finite(std::span<const engine::Vec3> points, std::string_view doing,
                    std::string_view name) {
  for (std::size_t i = 0; i < points.size(); ++i) {
    const engine::Vec3& p = points[i];
    const std::pair<char, double> components[] = {{'x', p.x}, {'y', p.y}, {'z', p.z}};
    for (const auto& [axis, value] : components)
      if (!std::isfinite(value))
        require_finite(value, doing,
                       std::string(name) + "[" + std::to_string(i) + "]." + std::string(1, axis));
  }
}

void require_finite(const engine::TapRecord& r, std::string_view doing) {
  const std::pair<std::string_view, double> fields[] = {
      {"phi", r.phi},
      {"slab_lo", r.slab_lo},
      {"slab_hi", r.slab_hi},
      {"settle_time", r.settle_time},
      {"kinetic_energy", r.kinetic_energy},
      {"rotational_energy", r.rotational_energy},
      {"max_overlap", r.max_overlap},
      {"wall_seconds", r.wall_seconds},
  };
  for (const auto& [field, value] : fields) require_finite(value, doing, field);
}

// Per-grain values: NaN means "undefined for this grain" and is kept; an infinity is an error.
void require_no_infinity(std::span<const double> values, std::string_view doing,
                         std::string_view name) {
  for (std::size_t i = 0; i < values.size(); ++i)
    if (std::isinf(values[i]))
      throw StoreError(std::string(doing) + ": per-grain value " + std::to_string(i) +
                       " of observable '" + std::string(name) + "' is " +
                       (values[i] > 0 ? "+inf" : "-inf") +
                       " (only finite values and NaN, for undefined, are stored)");
}

void require_observable_key(int realization, int tap, std::string_view name,
                            std::string_view doing) {
  if (realization < 0 || tap < 0)
    throw StoreError(std::string(doing) + ": realization and tap must be >= 0");
  if (name.empty()) throw StoreError(std::string(doing) + ": an observable needs a name");
}

void require_lease(double lease_seconds, std::string_view doing) {
  require_finite(lease_seconds, doing, "lease_seconds");
  if (lease_seconds <= 0) throw StoreError(std::string(doing) + ": lease_seconds must be > 0");
}

void require_worker(std::string_view worker, std::string_view doing) {
  if (worker.empty()) throw StoreError(std::string(doing) + ": worker must not be empty");
}

// Column lists shared by the SELECTs and the row readers below: keep them in step.
constexpr std::string_view kJobColumns =
    "id, created_at, started_at, finished_at, status, scene_given, scene_resolved, seed, "
    "realizations, taps, grains, error, steps, particle_steps, wall_seconds, prediction";

JobRow read_job(const Statement& s) {
  JobRow row;
  row.id = s.column_int64(0);
  row.created_at = s.column_double(1);
  row.started_at = s.column_optional_double(2);
  row.finished_at = s.column_optional_double(3);
  row.status = s.column_text(4);
  row.scene_given = s.column_text(5);
  row.scene_resolved = s.column_text(6);
  row.seed = parse_seed(s.column_text(7), row.id);
  row.realizations = to_int(s.column_int64(8), "realizations");
  row.taps = to_int(s.column_int64(9), "taps");
  row.grains = to_int(s.column_int64(10), "grains");
  row.error = s.column_optional_text(11);
  row.steps = s.column_int64(12);
  row.particle_steps = s.column_int64(13);
  row.wall_seconds = s.column_double(14);
  row.prediction = s.column_optional_text(15);
  return row;
}

constexpr std::string_view kTapColumns =
    "realization, tap, phi, slab_lo, slab_hi, pulse_steps, settle_steps, settle_time, "
    "kinetic_energy, rotational_energy, max_overlap, wall_seconds, threads, sink_steps, rattlers, "
    "sleeping, sleeping_at_rest";

engine::TapRecord read_tap(const Statement& s) {
  engine::TapRecord r;
  r.realization = to_int(s.column_int64(0), "realization");
  r.tap = to_int(s.column_int64(1), "tap");
  r.phi = s.column_double(2);
  r.slab_lo = s.column_double(3);
  r.slab_hi = s.column_double(4);
  r.pulse_steps = s.column_int64(5);
  r.settle_steps = s.column_int64(6);
  r.settle_time = s.column_double(7);
  r.kinetic_energy = s.column_double(8);
  r.rotational_energy = s.column_double(9);
  r.max_overlap = s.column_double(10);
  r.wall_seconds = s.column_double(11);
  r.threads = s.column_is_null(12) ? 0 : to_int(s.column_int64(12), "threads");
  r.sink_steps = s.column_is_null(13) ? -1 : s.column_int64(13);
  r.rattlers = s.column_is_null(14) ? 0 : to_int(s.column_int64(14), "rattlers");
  r.sleeping = s.column_is_null(15) ? 0.0 : s.column_double(15);
  r.sleeping_at_rest = s.column_is_null(16) ? 0 : to_int(s.column_int64(16), "sleeping_at_rest");
  return r;
}

constexpr std::string_view kTaskColumns =
    "job_id, realization, status, worker, lease_until, taps_done, attempts, error, started_at, "
    "finished_at";

TaskRow read_task(const Statement& s) {
  TaskRow row;
  row.job = s.column_int64(0);
  row.realization = to_int(s.column_int64(1), "realization");
  row.status = s.column_text(2);
  row.worker = s.column_optional_text(3);
  row.lease_until = s.column_optional_double(4);
  row.taps_done = to_int(s.column_int64(5), "taps_done");
  row.attempts = to_int(s.column_int64(6), "attempts");
  row.error = s.column_optional_text(7);
  row.started_at = s.column_optional_double(8);
  row.finished_at = s.column_optional_double(9);
  return row;
}

std::string concat(std::initializer_list<std::string_view> parts) {
  std::string out;
  for (std::string_view p : parts) out += p;
  return out;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Store

Store::Store(const std::string& path) : db_(path) {
  sqlite3_busy_timeout(db_.handle(), kBusyTimeoutMs);
  // Refuse a newer database before changing anything in it.
  check_version_known(read_user_version(db_), path);

  db_.exec("PRAGMA foreign_keys = ON");
  {
    Statement fk = db_.prepare("PRAGMA foreign_keys");
    StatementReset reset(fk);
    if (!fk.step() || fk.column_int64(0) != 1)
      throw StoreError("this SQLite build cannot enforce foreign keys");
  }
  std::string mode;
  {
    Statement wal = db_.prepare("PRAGMA journal_mode = WAL");
    StatementReset reset(wal);
    if (wal.step()) mode = wal.column_text(0);
  }
  // :memory: and temporary databases have no file to share and keep their own journal mode.
  if (!db_.filename().empty() && mode != "wal")
    throw StoreError("database '" + path + "': cannot use WAL (journal mode is '" + mode +
                     "'); is it on a network filesystem?");
  db_.exec("PRAGMA synchronous = NORMAL");  // durable with WAL against a crash of the process

  migrate(db_, path);

  insert_job_ = db_.prepare(
      "INSERT INTO jobs (created_at, status, scene_given, scene_resolved, seed, realizations, "
      "taps, grains, prediction) VALUES (?1, 'queued', ?2, ?3, ?4, ?5, ?6, ?7, ?8)");
  mark_running_ = db_.prepare(
      "UPDATE jobs SET status = 'running', started_at = ?2 WHERE id = ?1 AND status = 'queued'");
  finish_job_ = db_.prepare(
      "UPDATE jobs SET status = ?2, finished_at = ?3, error = ?4 WHERE id = ?1 AND "
      "(status = 'running' OR (status = 'queued' AND ?2 <> 'done'))");
  add_cost_ = db_.prepare(
      "UPDATE jobs SET steps = steps + ?2, particle_steps = particle_steps + ?3, "
      "wall_seconds = wall_seconds + ?4 WHERE id = ?1");
  insert_tap_ = db_.prepare(concat({"INSERT INTO taps (job_id, ", kTapColumns,
                                    ") VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, "
                                    "?12, ?13, ?14, ?15, ?16, ?17, ?18)"}));
  insert_positions_ = db_.prepare(
      "INSERT INTO positions (job_id, realization, tap, data) VALUES (?1, ?2, ?3, ?4)");
  insert_floor_ =
      db_.prepare("INSERT INTO floors (job_id, realization, data) VALUES (?1, ?2, ?3)");
  select_job_ = db_.prepare(concat({"SELECT ", kJobColumns, " FROM jobs WHERE id = ?1"}));
  select_status_ = db_.prepare("SELECT status FROM jobs WHERE id = ?1");
  select_jobs_ = db_.prepare(
      concat({"SELECT ", kJobColumns, " FROM jobs ORDER BY id DESC LIMIT ?1 OFFSET ?2"}));
  select_jobs_by_status_ = db_.prepare(concat(
      {"SELECT ", kJobColumns, " FROM jobs WHERE status = ?1 ORDER BY id DESC LIMIT ?2 OFFSET ?3"}));
  select_taps_ = db_.prepare(concat({"SELECT ", kTapColumns,
                                     " FROM taps WHERE job_id = ?1 AND tap BETWEEN ?2 AND ?3 "
                                     "ORDER BY realization, tap"}));
  select_taps_of_realization_ = db_.prepare(
      concat({"SELECT ", kTapColumns,
              " FROM taps WHERE job_id = ?1 AND realization = ?2 AND tap BETWEEN ?3 AND ?4 "
              "ORDER BY tap"}));
  select_positions_ = db_.prepare(
      "SELECT data FROM positions WHERE job_id = ?1 AND realization = ?2 AND tap = ?3");
  select_floor_ = db_.prepare("SELECT data FROM floors WHERE job_id = ?1 AND realization = ?2");
  select_recent_tap_costs_ = db_.prepare(
      "SELECT t.job_id, j.grains, t.realization, t.tap, t.pulse_steps, t.settle_steps, "
      "t.settle_time, t.wall_seconds, t.threads FROM taps t "
      "JOIN tasks k ON k.job_id = t.job_id AND k.realization = t.realization "
      "JOIN jobs j ON j.id = t.job_id "
      "WHERE substr(k.worker, 1, length(?1)) = ?1 AND (?2 IS NULL OR j.grains = ?2) "
      "AND (?4 IS NULL OR t.threads = ?4) "
      "ORDER BY t.job_id DESC, t.tap DESC, t.realization LIMIT ?3");
  insert_observable_ = db_.prepare(
      "INSERT INTO observables (job_id, realization, tap, name, data) VALUES (?1, ?2, ?3, ?4, ?5)");
  insert_observable_grains_ = db_.prepare(
      "INSERT INTO observable_grains (job_id, realization, tap, name, data) "
      "VALUES (?1, ?2, ?3, ?4, ?5)");
  select_observables_ = db_.prepare(
      "SELECT realization, tap, name, data FROM observables WHERE job_id = ?1 "
      "AND (?2 IS NULL OR realization = ?2) AND (?3 IS NULL OR name = ?3) "
      "AND (?4 IS NULL OR tap = ?4) ORDER BY name, tap, realization");
  select_observable_grains_ = db_.prepare(
      "SELECT data FROM observable_grains "
      "WHERE job_id = ?1 AND realization = ?2 AND tap = ?3 AND name = ?4");
  select_observable_index_ = db_.prepare(
      "SELECT o.name, o.realization, o.tap, EXISTS (SELECT 1 FROM observable_grains AS g "
      "WHERE g.job_id = o.job_id AND g.realization = o.realization AND g.tap = o.tap "
      "AND g.name = o.name) FROM observables AS o WHERE o.job_id = ?1 "
      "ORDER BY o.name, o.tap, o.realization");

  // The queue. Every statement that looks for unfinished tasks repeats tasks_claimable's WHERE
  // term literally (status IN ('queued', 'running')): only then may SQLite use that index. In
  // select_claimable_, the unary + keeps jobs_by_status out of the plan, so that the claim walks
  // tasks_claimable in (job, realization) order and stops at the first hit, with no sort.
  insert_task_ = db_.prepare(
      "INSERT INTO tasks (job_id, realization, status, taps_done) VALUES (?1, ?2, 'queued', -1)");
  start_job_tasks_ = db_.prepare(
      "UPDATE tasks SET status = 'running', worker = NULL, lease_until = NULL, "
      "attempts = attempts + 1, started_at = coalesce(started_at, ?2) "
      "WHERE job_id = ?1 AND status = 'queued'");
  end_job_tasks_ = db_.prepare(
      "UPDATE tasks SET status = ?2, finished_at = ?3, error = ?4, lease_until = NULL "
      "WHERE job_id = ?1 AND status IN ('queued', 'running')");
  delete_job_checkpoints_ = db_.prepare("DELETE FROM checkpoints WHERE job_id = ?1");
  select_claimable_ = db_.prepare(
      "SELECT t.job_id, t.realization, t.attempts, j.scene_resolved "
      "FROM tasks AS t JOIN jobs AS j ON j.id = t.job_id "
      "WHERE t.status IN ('queued', 'running') "
      "AND (t.status = 'queued' OR t.lease_until < ?1) "
      "AND +j.status IN ('queued', 'running') AND j.cancel_requested = 0 "
      "ORDER BY t.job_id, t.realization LIMIT 1");
  select_abandoned_ = db_.prepare(
      "SELECT t.job_id, t.realization FROM tasks AS t JOIN jobs AS j ON j.id = t.job_id "
      "WHERE t.status IN ('queued', 'running') AND t.status = 'running' AND t.lease_until < ?1 "
      "AND j.cancel_requested = 1 ORDER BY t.job_id, t.realization");
  claim_task_ = db_.prepare(
      "UPDATE tasks SET status = 'running', worker = ?3, lease_until = ?4, "
      "attempts = attempts + 1, started_at = coalesce(started_at, ?5), taps_done = ?6 "
      "WHERE job_id = ?1 AND realization = ?2");
  delete_positions_after_ = db_.prepare(
      "DELETE FROM positions WHERE job_id = ?1 AND realization = ?2 AND tap > ?3");
  delete_taps_after_ =
      db_.prepare("DELETE FROM taps WHERE job_id = ?1 AND realization = ?2 AND tap > ?3");
  delete_floor_ = db_.prepare("DELETE FROM floors WHERE job_id = ?1 AND realization = ?2");
  delete_observable_grains_after_ = db_.prepare(
      "DELETE FROM observable_grains WHERE job_id = ?1 AND realization = ?2 AND tap > ?3");
  delete_observables_after_ = db_.prepare(
      "DELETE FROM observables WHERE job_id = ?1 AND realization = ?2 AND tap > ?3");
  bump_taps_done_ = db_.prepare(
      "UPDATE tasks SET taps_done = max(taps_done, ?3) WHERE job_id = ?1 AND realization = ?2");
  renew_lease_ = db_.prepare(
      "UPDATE tasks SET lease_until = ?4 "
      "WHERE job_id = ?1 AND realization = ?2 AND status = 'running' AND worker = ?3");
  task_tap_ = db_.prepare(
      "UPDATE tasks SET taps_done = max(taps_done, ?4), lease_until = ?5 "
      "WHERE job_id = ?1 AND realization = ?2 AND status = 'running' AND worker = ?3");
  upsert_checkpoint_ = db_.prepare(
      "INSERT INTO checkpoints (job_id, realization, tap, data) VALUES (?1, ?2, ?3, ?4) "
      "ON CONFLICT (job_id, realization) DO UPDATE SET tap = excluded.tap, data = excluded.data");
  end_held_task_ = db_.prepare(
      "UPDATE tasks SET status = ?3, finished_at = ?4, error = ?5, lease_until = NULL "
      "WHERE job_id = ?1 AND realization = ?2 AND status = 'running' AND worker = ?6");
  end_task_ = db_.prepare(
      "UPDATE tasks SET status = ?3, finished_at = ?4, error = ?5, lease_until = NULL "
      "WHERE job_id = ?1 AND realization = ?2 AND status IN ('queued', 'running')");
  delete_checkpoint_ =
      db_.prepare("DELETE FROM checkpoints WHERE job_id = ?1 AND realization = ?2");
  select_task_summary_ = db_.prepare(
      "SELECT count(*), coalesce(sum(status IN ('queued', 'running')), 0), "
      "coalesce(sum(status = 'done'), 0), coalesce(sum(status = 'failed'), 0) "
      "FROM tasks WHERE job_id = ?1");
  select_first_failure_ = db_.prepare(
      "SELECT realization, error FROM tasks WHERE job_id = ?1 AND status = 'failed' "
      "ORDER BY realization LIMIT 1");
  cancel_queued_tasks_ = db_.prepare(
      "UPDATE tasks SET status = 'cancelled', finished_at = ?2, error = ?3 "
      "WHERE job_id = ?1 AND status = 'queued'");
  set_cancel_requested_ = db_.prepare("UPDATE jobs SET cancel_requested = 1 WHERE id = ?1");
  // substr, not LIKE: a worker name may contain % or _.
  release_tasks_ = db_.prepare(
      "UPDATE tasks SET lease_until = 0 WHERE status = 'running' AND worker IS NOT NULL "
      "AND substr(worker, 1, length(?1)) = ?1");
  select_task_holder_ =
      db_.prepare("SELECT status, worker FROM tasks WHERE job_id = ?1 AND realization = ?2");
  select_job_flags_ = db_.prepare("SELECT status, cancel_requested FROM jobs WHERE id = ?1");
  select_tasks_ = db_.prepare(concat(
      {"SELECT ", kTaskColumns, " FROM tasks WHERE job_id = ?1 ORDER BY realization"}));
  select_checkpoint_ =
      db_.prepare("SELECT tap, data FROM checkpoints WHERE job_id = ?1 AND realization = ?2");
  select_counts_ = db_.prepare(
      "SELECT 'job', status, count(*) FROM jobs GROUP BY status "
      "UNION ALL SELECT 'task', status, count(*) FROM tasks "
      "WHERE status IN ('queued', 'running') GROUP BY status "
      "UNION ALL SELECT 'taps', NULL, count(*) FROM taps");
  count_jobs_ = db_.prepare("SELECT count(*) FROM jobs");
  count_jobs_by_status_ = db_.prepare("SELECT count(*) FROM jobs WHERE status = ?1");

  user_version_ = db_.prepare("PRAGMA user_version");
  journal_mode_ = db_.prepare("PRAGMA journal_mode");
}

Store::~Store() = default;
Store::Store(Store&& other) noexcept = default;
Store& Store::operator=(Store&& other) noexcept = default;

double Store::now() const { return clock_ ? clock_() : unix_now(); }

void Store::set_clock_for_tests(std::function<double()> clock) { clock_ = std::move(clock); }

// Called when an UPDATE of a job changed nothing: says why, inside the same transaction.
void Store::require_job_for_update(std::int64_t job, std::string_view doing,
                                   std::string_view expected_status) {
  StatementReset reset(select_status_);
  select_status_.bind(1, job);
  if (!select_status_.step()) throw StoreError(std::string(doing) + ": no " + job_name(job));
  throw StoreError(std::string(doing) + ": " + job_name(job) + " is '" +
                   select_status_.column_text(0) + "', must be " + std::string(expected_status));
}

// Called when an UPDATE of a task guarded by its holder changed nothing: says why.
void Store::throw_not_held(std::int64_t job, int realization, std::string_view worker,
                           std::string_view doing) {
  std::string what = std::string(doing) + ": ";
  std::string status;
  std::optional<std::string> holder;
  {
    StatementReset reset(select_task_holder_);
    select_task_holder_.bind(1, job).bind(2, realization);
    if (!select_task_holder_.step())
      throw StoreError(what + "no task for " + task_name(job, realization));
    status = select_task_holder_.column_text(0);
    holder = select_task_holder_.column_optional_text(1);
  }
  what += task_name(job, realization);
  if (status != "running")
    throw LeaseLost(what + " is '" + status + "': worker '" + std::string(worker) +
                    "' no longer holds it");
  throw LeaseLost(what + " is held by " +
                  (holder ? "worker '" + *holder + "'" : std::string("a single-process run")) +
                  ", not by '" + std::string(worker) + "' (its lease was lost)");
}

// Ends a queued or running job (false if it is neither): the job row, its unfinished tasks
// (same status; the error too unless done) and its checkpoints. Inside the caller's transaction.
bool Store::end_job(std::int64_t job, std::string_view status,
                    const std::optional<std::string>& error, double now) {
  finish_job_.bind(1, job).bind(2, status).bind(3, now).bind(4, error).run();
  if (db_.changes() == 0) return false;
  end_job_tasks_.bind(1, job)
      .bind(2, status)
      .bind(3, now)
      .bind(4, status == "done" ? std::optional<std::string>() : error)
      .run();
  delete_job_checkpoints_.bind(1, job).run();
  return true;
}

// The job's status from its tasks', after a task ended. Inside the caller's transaction.
std::string Store::derive_job(std::int64_t job, double now) {
  std::string status;
  {
    StatementReset reset(select_job_flags_);
    select_job_flags_.bind(1, job);
    if (!select_job_flags_.step()) throw StoreError("no " + job_name(job));
    status = select_job_flags_.column_text(0);
  }
  if (is_end_status(status)) return status;

  std::int64_t total = 0, unfinished = 0, done = 0, failed = 0;
  {
    StatementReset reset(select_task_summary_);
    select_task_summary_.bind(1, job);
    if (!select_task_summary_.step()) throw StoreError("task summary returned no row");
    total = select_task_summary_.column_int64(0);
    unfinished = select_task_summary_.column_int64(1);
    done = select_task_summary_.column_int64(2);
    failed = select_task_summary_.column_int64(3);
  }

  std::string end;
  std::optional<std::string> error;
  if (failed > 0) {
    int realization = 0;
    std::optional<std::string> reason;
    {
      StatementReset reset(select_first_failure_);
      select_first_failure_.bind(1, job);
      if (!select_first_failure_.step()) throw StoreError("first failure returned no row");
      realization = to_int(select_first_failure_.column_int64(0), "realization");
      reason = select_first_failure_.column_optional_text(1);
    }
    const std::string r = "realization " + std::to_string(realization);
    // The other unfinished tasks stop: their workers' next write throws LeaseLost.
    end_job_tasks_.bind(1, job)
        .bind(2, std::string_view("cancelled"))
        .bind(3, now)
        .bind(4, "cancelled: " + r + " failed")
        .run();
    end = "failed";
    error = r + ": " + reason.value_or("failed, no reason given");
  } else if (total > 0 && unfinished == 0) {
    end = done == total ? "done" : "cancelled";
    if (end == "cancelled") error = "cancelled on request";
  } else {
    return status;
  }
  if (!end_job(job, end, error, now))
    throw StoreError("cannot end " + job_name(job) + " as '" + end + "' from '" + status + "'");
  return end;
}

std::int64_t Store::create_job(const NewJob& job) {
  Transaction tx(db_);
  const std::int64_t id = insert_job(job);
  tx.commit();
  return id;
}

std::optional<std::int64_t> Store::create_job_if_room(const NewJob& job, std::int64_t max_queued,
                                                      Created* created) {
  Transaction tx(db_);
  if (count_jobs(std::string_view("queued")) >= max_queued) return std::nullopt;
  const std::int64_t id = insert_job(job);
  if (created) {
    created->job = *this->job(id);
    created->tasks = tasks(id);
  }
  tx.commit();
  return id;
}

std::int64_t Store::insert_job(const NewJob& job) {
  if (job.realizations < 0 || job.taps < 0 || job.grains < 0)
    throw StoreError("create_job: realizations, taps and grains must be >= 0");
  insert_job_.bind(1, now())
      .bind(2, job.scene_given)
      .bind(3, job.scene_resolved)
      .bind(4, std::to_string(job.seed))
      .bind(5, job.realizations)
      .bind(6, job.taps)
      .bind(7, job.grains)
      .bind(8, job.prediction)
      .run();
  const std::int64_t id = db_.last_insert_rowid();
  for (int r = 0; r < job.realizations; ++r) insert_task_.bind(1, id).bind(2, r).run();
  return id;
}

void Store::mark_running(std::int64_t job) {
  Transaction tx(db_);
  const double t = now();
  mark_running_.bind(1, job).bind(2, t).run();
  if (db_.changes() == 0) require_job_for_update(job, "mark_running", "'queued'");
  start_job_tasks_.bind(1, job).bind(2, t).run();
  tx.commit();
}

void Store::finish_job(std::int64_t job, std::string_view status,
                       const std::optional<std::string>& error) {
  if (!is_end_status(status))
    throw StoreError("finish_job: status '" + std::string(status) +
                     "' is not one of done, failed, cancelled");
  Transaction tx(db_);
  if (!end_job(job, status, error, now()))
    require_job_for_update(job, "finish_job", status == "done" ? "'running'" : "'queued' or 'running'");
  tx.commit();
}

void Store::add_cost(std::int64_t job, std::int64_t steps, std::int64_t particle_steps,
                     double wall_seconds) {
  require_finite(wall_seconds, "add_cost", "wall_seconds");
  if (steps < 0 || particle_steps < 0 || wall_seconds < 0)
    throw StoreError("add_cost: steps, particle_steps and wall_seconds must be >= 0");
  Transaction tx(db_);
  add_cost_.bind(1, job).bind(2, steps).bind(3, particle_steps).bind(4, wall_seconds).run();
  if (db_.changes() == 0) throw StoreError("add_cost: no " + job_name(job));
  tx.commit();
}

// The taps and positions rows of a tap, inside the caller's transaction.
void Store::insert_tap_rows(std::int64_t job, const engine::TapRecord& rec,
                            std::span<const std::byte> data, std::string_view doing) {
  const std::string which = task_name(job, rec.realization) + " tap " + std::to_string(rec.tap);
  if (rec.threads < 1)
    throw StoreError(std::string(doing) + ": " + which + ": threads must be >= 1, got " +
                     std::to_string(rec.threads));
  try {
    insert_tap_.bind(1, job)
        .bind(2, rec.realization)
        .bind(3, rec.tap)
        .bind(4, rec.phi)
        .bind(5, rec.slab_lo)
        .bind(6, rec.slab_hi)
        .bind(7, rec.pulse_steps)
        .bind(8, rec.settle_steps)
        .bind(9, rec.settle_time)
        .bind(10, rec.kinetic_energy)
        .bind(11, rec.rotational_energy)
        .bind(12, rec.max_overlap)
        .bind(13, rec.wall_seconds)
        .bind(14, rec.threads)
        .bind(15, rec.sink_steps >= 0 ? std::optional<std::int64_t>(rec.sink_steps) : std::nullopt)
        .bind(16, rec.rattlers)
        .bind(17, rec.sleeping)
        .bind(18, rec.sleeping_at_rest)
        .run();
  } catch (const StoreError& e) {
    if (e.code() == SQLITE_CONSTRAINT_PRIMARYKEY)
      throw StoreError(std::string(doing) + ": " + which + " is already recorded", e.code());
    if (e.code() == SQLITE_CONSTRAINT_FOREIGNKEY)
      throw StoreError(std::string(doing) + ": no " + job_name(job), e.code());
    throw;
  }
  try {
    insert_positions_.bind(1, job).bind(2, rec.realization).bind(3, rec.tap).bind(4, data).run();
  } catch (const StoreError& e) {
    throw StoreError(std::string(doing) + ": positions of " + which + ": " + e.what(), e.code());
  }
}

void Store::append_tap(std::int64_t job, const engine::TapRecord& rec,
                       std::span<const engine::Vec3> positions,
                       std::span<const ObservableInput> observables) {
  // Everything is checked before the transaction starts: a rejected call holds no lock.
  require_finite(rec, "append_tap");
  require_finite(positions, "append_tap", "positions");
  if (rec.realization < 0 || rec.tap < 0)
    throw StoreError("append_tap: realization and tap must be >= 0");
  for (const ObservableInput& o : observables) {
    require_observable_key(rec.realization, rec.tap, o.name, "append_tap");
    require_no_infinity(o.per_grain, "append_tap", o.name);
  }
  const std::vector<std::byte> data = encode_points(positions);

  Transaction tx(db_);
  insert_tap_rows(job, rec, data, "append_tap");
  for (const ObservableInput& o : observables)
    insert_observable_rows(job, rec.realization, rec.tap, o.name, o.json, o.per_grain, "append_tap");
  bump_taps_done_.bind(1, job).bind(2, rec.realization).bind(3, rec.tap).run();
  tx.commit();  // on any throw above, tx's destructor rolls back the taps row too
}

void Store::put_floor(std::int64_t job, int realization, std::span<const engine::Vec3> floor) {
  require_finite(floor, "put_floor", "floor");
  if (realization < 0) throw StoreError("put_floor: realization must be >= 0");
  const std::vector<std::byte> data = encode_points(floor);

  Transaction tx(db_);
  try {
    insert_floor_.bind(1, job).bind(2, realization).bind(3, data).run();
  } catch (const StoreError& e) {
    if (e.code() == SQLITE_CONSTRAINT_PRIMARYKEY)
      throw StoreError("put_floor: the floor of " + job_name(job) + " realization " +
                           std::to_string(realization) + " is already stored",
                       e.code());
    if (e.code() == SQLITE_CONSTRAINT_FOREIGNKEY)
      throw StoreError("put_floor: no " + job_name(job), e.code());
    throw;
  }
  tx.commit();
}

// The observables and observable_grains rows of one result, inside the caller's transaction.
void Store::insert_observable_rows(std::int64_t job, int realization, int tap,
                                   std::string_view name, std::string_view json,
                                   std::span<const double> per_grain, std::string_view doing) {
  const std::string which = "observable '" + std::string(name) + "' of " +
                            task_name(job, realization) + " tap " + std::to_string(tap);
  try {
    insert_observable_.bind(1, job).bind(2, realization).bind(3, tap).bind(4, name).bind(5, json).run();
  } catch (const StoreError& e) {
    if (e.code() == SQLITE_CONSTRAINT_PRIMARYKEY)
      throw StoreError(std::string(doing) + ": " + which + " is already stored", e.code());
    if (e.code() == SQLITE_CONSTRAINT_FOREIGNKEY)
      throw StoreError(std::string(doing) + ": " + which + ": that tap is not recorded", e.code());
    if (e.code() == SQLITE_CONSTRAINT_CHECK)
      throw StoreError(std::string(doing) + ": " + which + ": the data is not valid JSON", e.code());
    throw;
  }
  if (per_grain.empty()) return;
  const std::vector<std::byte> bytes = encode_doubles(per_grain);
  insert_observable_grains_.bind(1, job).bind(2, realization).bind(3, tap).bind(4, name).bind(5, bytes).run();
}

void Store::put_observable(std::int64_t job, int realization, int tap, std::string_view name,
                           std::string_view json, std::span<const double> per_grain) {
  require_observable_key(realization, tap, name, "put_observable");
  require_no_infinity(per_grain, "put_observable", name);
  Transaction tx(db_);
  insert_observable_rows(job, realization, tap, name, json, per_grain, "put_observable");
  tx.commit();
}

std::vector<ObservableRow> Store::observables(std::int64_t job, std::optional<int> realization,
                                              std::optional<std::string> name,
                                              std::optional<int> tap) const {
  StatementReset reset(select_observables_);
  select_observables_.bind(1, job).bind(2, realization).bind(3, name).bind(4, tap);
  std::vector<ObservableRow> rows;
  while (select_observables_.step()) {
    ObservableRow row;
    row.realization = to_int(select_observables_.column_int64(0), "realization");
    row.tap = to_int(select_observables_.column_int64(1), "tap");
    row.name = select_observables_.column_text(2);
    row.json = select_observables_.column_text(3);
    rows.push_back(std::move(row));
  }
  return rows;
}

std::optional<std::vector<double>> Store::observable_grains(std::int64_t job, int realization,
                                                            int tap, std::string_view name) const {
  StatementReset reset(select_observable_grains_);
  select_observable_grains_.bind(1, job).bind(2, realization).bind(3, tap).bind(4, name);
  if (!select_observable_grains_.step()) return std::nullopt;
  return decode_doubles(select_observable_grains_.column_blob(0));
}

std::vector<ObservableKey> Store::observable_index(std::int64_t job) const {
  StatementReset reset(select_observable_index_);
  select_observable_index_.bind(1, job);
  std::vector<ObservableKey> keys;
  while (select_observable_index_.step()) {
    ObservableKey k;
    k.name = select_observable_index_.column_text(0);
    k.realization = to_int(select_observable_index_.column_int64(1), "realization");
    k.tap = to_int(select_observable_index_.column_int64(2), "tap");
    k.per_grain = select_observable_index_.column_int64(3) != 0;
    keys.push_back(std::move(k));
  }
  return keys;
}

std::optional<JobRow> Store::job(std::int64_t id) const {
  StatementReset reset(select_job_);
  select_job_.bind(1, id);
  if (!select_job_.step()) return std::nullopt;
  return read_job(select_job_);
}

std::vector<JobRow> Store::jobs(std::optional<std::string_view> status, int limit,
                                int offset) const {
  if (limit < 0 || offset < 0) throw StoreError("jobs: limit and offset must be >= 0");
  if (status && !is_status(*status))
    throw StoreError("jobs: unknown status '" + std::string(*status) + "'");
  Statement& s = status ? select_jobs_by_status_ : select_jobs_;
  StatementReset reset(s);
  int next = 1;
  if (status) s.bind(next++, *status);
  s.bind(next++, limit);
  s.bind(next, offset);
  std::vector<JobRow> rows;
  while (s.step()) rows.push_back(read_job(s));
  return rows;
}

std::vector<engine::TapRecord> Store::taps(std::int64_t job, std::optional<int> realization,
                                           std::optional<int> from_tap,
                                           std::optional<int> to_tap) const {
  Statement& s = realization ? select_taps_of_realization_ : select_taps_;
  StatementReset reset(s);
  int next = 1;
  s.bind(next++, job);
  if (realization) s.bind(next++, *realization);
  s.bind(next++, from_tap ? std::int64_t{*from_tap} : std::numeric_limits<std::int64_t>::min());
  s.bind(next, to_tap ? std::int64_t{*to_tap} : std::numeric_limits<std::int64_t>::max());
  std::vector<engine::TapRecord> records;
  while (s.step()) records.push_back(read_tap(s));
  return records;
}

std::optional<std::vector<engine::Vec3>> Store::positions(std::int64_t job, int realization,
                                                          int tap) const {
  StatementReset reset(select_positions_);
  select_positions_.bind(1, job).bind(2, realization).bind(3, tap);
  if (!select_positions_.step()) return std::nullopt;
  return decode_points(select_positions_.column_blob(0));
}

std::optional<std::vector<engine::Vec3>> Store::floor(std::int64_t job, int realization) const {
  StatementReset reset(select_floor_);
  select_floor_.bind(1, job).bind(2, realization);
  if (!select_floor_.step()) return std::nullopt;
  return decode_points(select_floor_.column_blob(0));
}

std::vector<TapCost> Store::recent_tap_costs(std::string_view worker_prefix,
                                             std::optional<int> grains, int limit,
                                             std::optional<int> threads) const {
  if (worker_prefix.empty()) throw StoreError("recent_tap_costs: the worker prefix must not be empty");
  if (limit < 0) throw StoreError("recent_tap_costs: limit must be >= 0");
  StatementReset reset(select_recent_tap_costs_);
  if (threads && *threads < 1) throw StoreError("recent_tap_costs: threads must be >= 1");
  select_recent_tap_costs_.bind(1, worker_prefix).bind(2, grains).bind(3, limit).bind(4, threads);
  std::vector<TapCost> out;
  while (select_recent_tap_costs_.step()) {
    const Statement& q = select_recent_tap_costs_;
    TapCost c;
    c.job = q.column_int64(0);
    c.grains = to_int(q.column_int64(1), "grains");
    c.realization = to_int(q.column_int64(2), "realization");
    c.tap = to_int(q.column_int64(3), "tap");
    c.pulse_steps = q.column_int64(4);
    c.settle_steps = q.column_int64(5);
    c.settle_time = q.column_double(6);
    c.wall_seconds = q.column_double(7);
    c.threads = q.column_is_null(8) ? 0 : to_int(q.column_int64(8), "threads");
    out.push_back(c);
  }
  return out;
}

// ---- The queue

std::optional<Claim> Store::claim_task(std::string_view worker, double lease_seconds) {
  require_worker(worker, "claim_task");
  require_lease(lease_seconds, "claim_task");
  Transaction tx(db_);
  const double t = now();

  // A cancel_requested job never hands out its tasks again, so a task whose worker died before
  // it could stop would keep the job running for ever: end such tasks here.
  std::vector<std::pair<std::int64_t, int>> abandoned;
  {
    StatementReset reset(select_abandoned_);
    select_abandoned_.bind(1, t);
    while (select_abandoned_.step())
      abandoned.emplace_back(select_abandoned_.column_int64(0),
                             to_int(select_abandoned_.column_int64(1), "realization"));
  }
  for (const auto& [job, realization] : abandoned) {
    end_task_.bind(1, job)
        .bind(2, realization)
        .bind(3, std::string_view("cancelled"))
        .bind(4, t)
        .bind(5, std::string_view("cancelled on request; its worker had stopped renewing the lease"))
        .run();
    delete_checkpoint_.bind(1, job).bind(2, realization).run();
    derive_job(job, t);
  }

  Claim claim;
  std::int64_t attempts = 0;
  {
    StatementReset reset(select_claimable_);
    select_claimable_.bind(1, t);
    if (!select_claimable_.step()) {
      tx.commit();  // what the sweep above ended
      return std::nullopt;
    }
    claim.job = select_claimable_.column_int64(0);
    claim.realization = to_int(select_claimable_.column_int64(1), "realization");
    attempts = select_claimable_.column_int64(2);
    claim.scene_resolved = select_claimable_.column_text(3);
  }
  claim.resumed = attempts > 0;
  {
    StatementReset reset(select_checkpoint_);
    select_checkpoint_.bind(1, claim.job).bind(2, claim.realization);
    if (select_checkpoint_.step()) {
      claim.checkpoint_tap = to_int(select_checkpoint_.column_int64(0), "checkpoint tap");
      claim.checkpoint = select_checkpoint_.column_blob(1);
    }
  }
  // What the previous holder recorded after its checkpoint is recomputed, bit for bit, by the
  // new one: drop it so that every tap is recorded once. (A fresh task has nothing to drop.)
  const std::int64_t keep = claim.checkpoint_tap.value_or(-1);
  // (The foreign keys would cascade from the taps; deleting explicitly says what goes.)
  delete_observable_grains_after_.bind(1, claim.job).bind(2, claim.realization).bind(3, keep).run();
  delete_observables_after_.bind(1, claim.job).bind(2, claim.realization).bind(3, keep).run();
  delete_positions_after_.bind(1, claim.job).bind(2, claim.realization).bind(3, keep).run();
  delete_taps_after_.bind(1, claim.job).bind(2, claim.realization).bind(3, keep).run();
  if (!claim.checkpoint_tap) delete_floor_.bind(1, claim.job).bind(2, claim.realization).run();
  claim_task_.bind(1, claim.job)
      .bind(2, claim.realization)
      .bind(3, worker)
      .bind(4, t + lease_seconds)
      .bind(5, t)
      .bind(6, keep)
      .run();
  mark_running_.bind(1, claim.job).bind(2, t).run();  // changes nothing unless queued
  tx.commit();
  return claim;
}

void Store::renew_lease(std::int64_t job, int realization, std::string_view worker,
                        double lease_seconds) {
  require_worker(worker, "renew_lease");
  require_lease(lease_seconds, "renew_lease");
  Transaction tx(db_);
  renew_lease_.bind(1, job)
      .bind(2, realization)
      .bind(3, worker)
      .bind(4, now() + lease_seconds)
      .run();
  if (db_.changes() == 0) throw_not_held(job, realization, worker, "renew_lease");
  tx.commit();
}

void Store::append_task_tap(std::int64_t job, const engine::TapRecord& rec,
                            std::span<const engine::Vec3> positions, std::string_view worker,
                            double lease_seconds, std::span<const std::byte> checkpoint,
                            std::span<const ObservableInput> observables) {
  constexpr std::string_view kDoing = "append_task_tap";
  require_worker(worker, kDoing);
  require_lease(lease_seconds, kDoing);
  require_finite(rec, kDoing);
  require_finite(positions, kDoing, "positions");
  if (rec.realization < 0 || rec.tap < 0)
    throw StoreError("append_task_tap: realization and tap must be >= 0");
  for (const ObservableInput& o : observables) {
    require_observable_key(rec.realization, rec.tap, o.name, kDoing);
    require_no_infinity(o.per_grain, kDoing, o.name);
  }
  const std::vector<std::byte> data = encode_points(positions);

  Transaction tx(db_);
  task_tap_.bind(1, job)
      .bind(2, rec.realization)
      .bind(3, worker)
      .bind(4, rec.tap)
      .bind(5, now() + lease_seconds)
      .run();
  if (db_.changes() == 0) throw_not_held(job, rec.realization, worker, kDoing);
  insert_tap_rows(job, rec, data, kDoing);
  for (const ObservableInput& o : observables)
    insert_observable_rows(job, rec.realization, rec.tap, o.name, o.json, o.per_grain, kDoing);
  if (!checkpoint.empty())
    upsert_checkpoint_.bind(1, job).bind(2, rec.realization).bind(3, rec.tap).bind(4, checkpoint).run();
  tx.commit();
}

std::string Store::finish_task(std::int64_t job, int realization, std::string_view worker,
                               std::string_view status, const std::optional<std::string>& error) {
  if (!is_end_status(status))
    throw StoreError("finish_task: status '" + std::string(status) +
                     "' is not one of done, failed, cancelled");
  require_worker(worker, "finish_task");
  Transaction tx(db_);
  const double t = now();
  end_held_task_.bind(1, job)
      .bind(2, realization)
      .bind(3, status)
      .bind(4, t)
      .bind(5, error)
      .bind(6, worker)
      .run();
  if (db_.changes() == 0) throw_not_held(job, realization, worker, "finish_task");
  if (status == "cancelled" && !cancel_requested(job))
    throw StoreError("finish_task: " + job_name(job) +
                     " has no cancel request, so its tasks cannot end 'cancelled' (a worker "
                     "that stops without ending its task lets the lease lapse)");
  delete_checkpoint_.bind(1, job).bind(2, realization).run();
  std::string job_status = derive_job(job, t);
  tx.commit();
  return job_status;
}

bool Store::request_cancel(std::int64_t job) {
  Transaction tx(db_);
  const double t = now();
  std::string status;
  {
    StatementReset reset(select_job_flags_);
    select_job_flags_.bind(1, job);
    if (!select_job_flags_.step()) throw StoreError("request_cancel: no " + job_name(job));
    status = select_job_flags_.column_text(0);
  }
  if (is_end_status(status)) return false;  // tx rolls back: nothing was changed
  set_cancel_requested_.bind(1, job).run();
  cancel_queued_tasks_.bind(1, job).bind(2, t).bind(3, std::string_view("cancelled on request")).run();
  status = derive_job(job, t);  // ends the job if no task is running any more
  // Still queued: a job without tasks (schema 1, or no realizations), which nothing will run.
  if (status == "queued" && !end_job(job, "cancelled", "cancelled on request", t))
    throw StoreError("request_cancel: cannot cancel queued " + job_name(job));
  tx.commit();
  return true;
}

bool Store::cancel_requested(std::int64_t job) const {
  StatementReset reset(select_job_flags_);
  select_job_flags_.bind(1, job);
  if (!select_job_flags_.step()) throw StoreError("cancel_requested: no " + job_name(job));
  return select_job_flags_.column_int64(1) != 0;
}

int Store::release_tasks_of(std::string_view worker_prefix) {
  if (worker_prefix.empty())
    throw StoreError("release_tasks_of: worker_prefix must not be empty");
  Transaction tx(db_);
  release_tasks_.bind(1, worker_prefix).run();
  const std::int64_t released = db_.changes();
  tx.commit();
  return static_cast<int>(released);
}

std::vector<TaskRow> Store::tasks(std::int64_t job) const {
  StatementReset reset(select_tasks_);
  select_tasks_.bind(1, job);
  std::vector<TaskRow> rows;
  while (select_tasks_.step()) rows.push_back(read_task(select_tasks_));
  return rows;
}

std::optional<std::vector<std::byte>> Store::checkpoint(std::int64_t job, int realization,
                                                        int* tap_out) const {
  StatementReset reset(select_checkpoint_);
  select_checkpoint_.bind(1, job).bind(2, realization);
  if (!select_checkpoint_.step()) return std::nullopt;
  if (tap_out) *tap_out = to_int(select_checkpoint_.column_int64(0), "checkpoint tap");
  return select_checkpoint_.column_blob(1);
}

Counts Store::counts() const {
  Counts c;
  for (const char* status : {"queued", "running", "done", "failed", "cancelled"})
    c.jobs_by_status[status] = 0;
  StatementReset reset(select_counts_);
  while (select_counts_.step()) {
    const std::string kind = select_counts_.column_text(0);
    const std::int64_t n = select_counts_.column_int64(2);
    if (kind == "job") {
      c.jobs_by_status[select_counts_.column_text(1)] = n;
    } else if (kind == "task") {
      (select_counts_.column_text(1) == "queued" ? c.queued_tasks : c.running_tasks) = n;
    } else {
      c.taps_recorded = n;
    }
  }
  return c;
}

std::int64_t Store::count_jobs(std::optional<std::string_view> status) const {
  if (status && !is_status(*status))
    throw StoreError("count_jobs: unknown status '" + std::string(*status) + "'");
  Statement& s = status ? count_jobs_by_status_ : count_jobs_;
  StatementReset reset(s);
  if (status) s.bind(1, *status);
  if (!s.step()) throw StoreError("count_jobs returned no row");
  return s.column_int64(0);
}

// ---- Versions

int Store::schema_version() const {
  StatementReset reset(user_version_);
  if (!user_version_.step()) throw StoreError("PRAGMA user_version returned no row");
  return static_cast<int>(user_version_.column_int64(0));
}

void Store::set_wal_autocheckpoint(int pages) {
  if (pages < 0) throw StoreError("wal_autocheckpoint must be >= 0 pages");
  sqlite3_wal_autocheckpoint(db_.handle(), pages);
}

Store::WalCheckpoint Store::checkpoint_wal() {
  WalCheckpoint out;
  const int rc = sqlite3_wal_checkpoint_v2(db_.handle(), nullptr, SQLITE_CHECKPOINT_PASSIVE,
                                           &out.log_frames, &out.checkpointed);
  if (rc == SQLITE_BUSY) {
    out.busy = true;
    return out;
  }
  if (rc != SQLITE_OK)
    throw StoreError(std::string("WAL checkpoint: ") + sqlite3_errmsg(db_.handle()), rc);
  return out;
}

std::string Store::journal_mode() const {
  StatementReset reset(journal_mode_);
  if (!journal_mode_.step()) throw StoreError("PRAGMA journal_mode returned no row");
  return journal_mode_.column_text(0);
}

}  // namespace taplab::store
