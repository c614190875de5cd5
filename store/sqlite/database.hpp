// Thin RAII wrappers over SQLite's C API: one connection, one prepared statement, a reset guard,
// a write transaction. The SQLite store is built on them; tests use them to reach past the store
// (to construct a damaged or future database). Other layers use the store's interfaces.
//
// sqlite3.h stays out of this header: the handles are forward-declared.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "store/records.hpp"

struct sqlite3;
struct sqlite3_stmt;

namespace taplab::store {

class Statement;

// Owns one connection. Opens (creating the file if needed) with extended result codes on and
// nothing else configured: the pragmas are the SQLite store's choice.
class Database {
 public:
  explicit Database(const std::string& path);
  ~Database();
  Database(Database&& other) noexcept;
  Database& operator=(Database&& other) noexcept;
  Database(const Database&) = delete;
  Database& operator=(const Database&) = delete;

  // Runs one or more ;-separated statements that return nothing needed (DDL, pragmas).
  void exec(std::string_view sql);
  Statement prepare(std::string_view sql);

  std::int64_t last_insert_rowid() const;
  std::int64_t changes() const;        // rows changed by the last INSERT/UPDATE/DELETE
  bool in_transaction() const;
  std::string filename() const;        // "" for :memory: and temporary databases
  sqlite3* handle() const { return db_; }

 private:
  sqlite3* db_ = nullptr;
};

// One prepared statement; bind parameters by their 1-based index. Meant to be prepared once and
// reused: after use call reset() (or hold a StatementReset), so a cached SELECT never keeps a
// read snapshot open.
class Statement {
 public:
  Statement() = default;  // empty; assign a prepared one before use
  Statement(sqlite3* db, std::string_view sql);
  ~Statement();
  Statement(Statement&& other) noexcept;
  Statement& operator=(Statement&& other) noexcept;
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  Statement& bind(int index, std::int64_t value);
  Statement& bind(int index, int value);
  Statement& bind(int index, double value);
  Statement& bind(int index, std::string_view text);
  Statement& bind(int index, std::span<const std::byte> blob);
  Statement& bind(int index, std::nullptr_t);
  template <class T>
  Statement& bind(int index, const std::optional<T>& value) {
    return value ? bind(index, *value) : bind(index, nullptr);
  }

  // Advances: true when a row is ready to read, false when the statement is done.
  bool step();
  // Executes a statement that returns no row, then resets it (also when it fails).
  void run();
  // Rewinds and clears every binding. Safe to call at any time, any number of times.
  void reset() noexcept;

  bool column_is_null(int column) const;
  std::int64_t column_int64(int column) const;
  double column_double(int column) const;
  std::optional<double> column_optional_double(int column) const;
  std::string column_text(int column) const;
  std::optional<std::string> column_optional_text(int column) const;
  std::vector<std::byte> column_blob(int column) const;

  std::string sql() const;

 private:
  [[noreturn]] void fail(int rc, std::string_view doing) const;
  void check_bind(int rc, int index) const;

  sqlite3_stmt* stmt_ = nullptr;
};

// Resets a statement when the scope ends, whatever way it ends.
class StatementReset {
 public:
  explicit StatementReset(Statement& s) noexcept : s_(s) {}
  ~StatementReset() { s_.reset(); }
  StatementReset(const StatementReset&) = delete;
  StatementReset& operator=(const StatementReset&) = delete;

 private:
  Statement& s_;
};

// BEGIN IMMEDIATE: takes the write lock up front (waiting up to the busy timeout), so a
// transaction never fails half-way for want of the lock. Rolls back unless commit() was called.
class Transaction {
 public:
  explicit Transaction(Database& db);
  ~Transaction();
  Transaction(const Transaction&) = delete;
  Transaction& operator=(const Transaction&) = delete;

  void commit();

 private:
  Database& db_;
  bool committed_ = false;
};

}  // namespace taplab::store
