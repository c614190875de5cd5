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

void require_finite(const engine::TapRecord& r) {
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
  for (const auto& [field, value] : fields) require_finite(value, "append_tap", field);
}

// Column lists shared by the SELECTs and the row readers below: keep them in step.
constexpr std::string_view kJobColumns =
    "id, created_at, started_at, finished_at, status, scene_given, scene_resolved, seed, "
    "realizations, taps, grains, error, steps, particle_steps, wall_seconds";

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
  return row;
}

constexpr std::string_view kTapColumns =
    "realization, tap, phi, slab_lo, slab_hi, pulse_steps, settle_steps, settle_time, "
    "kinetic_energy, rotational_energy, max_overlap, wall_seconds";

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
  return r;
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
      "taps, grains) VALUES (?1, 'queued', ?2, ?3, ?4, ?5, ?6, ?7)");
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
                                    "?12, ?13)"}));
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
  user_version_ = db_.prepare("PRAGMA user_version");
  journal_mode_ = db_.prepare("PRAGMA journal_mode");
}

Store::~Store() = default;
Store::Store(Store&& other) noexcept = default;
Store& Store::operator=(Store&& other) noexcept = default;

// Called when an UPDATE of a job changed nothing: says why, inside the same transaction.
void Store::require_job_for_update(std::int64_t job, std::string_view doing,
                                   std::string_view expected_status) {
  StatementReset reset(select_status_);
  select_status_.bind(1, job);
  if (!select_status_.step()) throw StoreError(std::string(doing) + ": no " + job_name(job));
  throw StoreError(std::string(doing) + ": " + job_name(job) + " is '" +
                   select_status_.column_text(0) + "', must be " + std::string(expected_status));
}

std::int64_t Store::create_job(const NewJob& job) {
  if (job.realizations < 0 || job.taps < 0 || job.grains < 0)
    throw StoreError("create_job: realizations, taps and grains must be >= 0");
  Transaction tx(db_);
  insert_job_.bind(1, unix_now())
      .bind(2, job.scene_given)
      .bind(3, job.scene_resolved)
      .bind(4, std::to_string(job.seed))
      .bind(5, job.realizations)
      .bind(6, job.taps)
      .bind(7, job.grains)
      .run();
  const std::int64_t id = db_.last_insert_rowid();
  tx.commit();
  return id;
}

void Store::mark_running(std::int64_t job) {
  Transaction tx(db_);
  mark_running_.bind(1, job).bind(2, unix_now()).run();
  if (db_.changes() == 0) require_job_for_update(job, "mark_running", "'queued'");
  tx.commit();
}

void Store::finish_job(std::int64_t job, std::string_view status,
                       const std::optional<std::string>& error) {
  if (status != "done" && status != "failed" && status != "cancelled")
    throw StoreError("finish_job: status '" + std::string(status) +
                     "' is not one of done, failed, cancelled");
  Transaction tx(db_);
  finish_job_.bind(1, job).bind(2, status).bind(3, unix_now()).bind(4, error).run();
  if (db_.changes() == 0)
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

void Store::append_tap(std::int64_t job, const engine::TapRecord& rec,
                       std::span<const engine::Vec3> positions) {
  // Everything is checked before the transaction starts: a rejected call holds no lock.
  require_finite(rec);
  require_finite(positions, "append_tap", "positions");
  if (rec.realization < 0 || rec.tap < 0)
    throw StoreError("append_tap: realization and tap must be >= 0");
  const std::vector<std::byte> data = encode_points(positions);
  const std::string which = job_name(job) + " realization " + std::to_string(rec.realization) +
                            " tap " + std::to_string(rec.tap);

  Transaction tx(db_);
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
        .run();
  } catch (const StoreError& e) {
    if (e.code() == SQLITE_CONSTRAINT_PRIMARYKEY)
      throw StoreError("append_tap: " + which + " is already recorded", e.code());
    if (e.code() == SQLITE_CONSTRAINT_FOREIGNKEY)
      throw StoreError("append_tap: no " + job_name(job), e.code());
    throw;
  }
  try {
    insert_positions_.bind(1, job).bind(2, rec.realization).bind(3, rec.tap).bind(4, data).run();
  } catch (const StoreError& e) {
    throw StoreError("append_tap: positions of " + which + ": " + e.what(), e.code());
  }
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

int Store::schema_version() const {
  StatementReset reset(user_version_);
  if (!user_version_.step()) throw StoreError("PRAGMA user_version returned no row");
  return static_cast<int>(user_version_.column_int64(0));
}

std::string Store::journal_mode() const {
  StatementReset reset(journal_mode_);
  if (!journal_mode_.step()) throw StoreError("PRAGMA journal_mode returned no row");
  return journal_mode_.column_text(0);
}

}  // namespace taplab::store
