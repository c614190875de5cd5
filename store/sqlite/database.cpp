#include "store/sqlite/database.hpp"

#include <sqlite3.h>

#include <cassert>
#include <limits>
#include <utility>

namespace taplab::store {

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

}  // namespace taplab::store
