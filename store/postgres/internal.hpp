// Internal to store/postgres/: the connection, the conversions between C++ values and libpqxx's
// text parameters and fields, the row readers, and PgStore's transaction wrappers.
#pragma once

#include <pqxx/pqxx>

#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "engine/records.hpp"
#include "store/columns.hpp"
#include "store/postgres/pg_store.hpp"
#include "store/records.hpp"

namespace taplab::store::postgres {

struct Connection {
  explicit Connection(const std::string& url) : conn(url) {}
  pqxx::connection conn;
};

// The URL without its password, for messages.
std::string redacted(const std::string& url);

// ---- Parameters. libpqxx 6 sends every parameter as text (or bytea as binary): a double goes as
// ---- its shortest round-trip decimal, which PostgreSQL's float8 input reads back bit for bit.
std::string f8(double v);
// Text of an optional value; null stays null. Pass on with opt() while the string lives.
std::optional<std::string> text(std::optional<std::int64_t> v);
std::optional<std::string> text(std::optional<int> v);
std::optional<std::string> text(std::optional<double> v);
std::optional<std::string> text(std::optional<std::string_view> v);
inline const char* opt(const std::optional<std::string>& s) { return s ? s->c_str() : nullptr; }
pqxx::binarystring bytes(std::span<const std::byte> data);

// ---- Fields. A double is parsed with from_chars (exact, subnormals included).
double f8(const pqxx::field& f);
std::optional<double> opt_f8(const pqxx::field& f);
std::int64_t i64(const pqxx::field& f);
int i32(const pqxx::field& f, std::string_view what);
std::string str(const pqxx::field& f);
std::optional<std::string> opt_str(const pqxx::field& f);
bool boolean(const pqxx::field& f);
std::vector<std::byte> blob(const pqxx::field& f);

JobRow read_job(const pqxx::row& r);
engine::TapRecord read_tap(const pqxx::row& r);
TaskRow read_task(const pqxx::row& r);

// The SQLSTATE of a libpqxx error as a StoreError code: nonzero, distinct per state.
int state_code(const std::string& sqlstate);
inline constexpr const char* kUniqueViolation = "23505";
inline constexpr const char* kForeignKeyViolation = "23503";
inline constexpr const char* kCheckViolation = "23514";
inline constexpr const char* kInvalidText = "22P02";  // e.g. JSON that does not parse
// A code for failures with no SQLSTATE (a lost connection): nonzero, so a worker retries.
inline constexpr int kConnectionCode = 1;

// Every libpqxx failure as a StoreError "<doing>: <what>".
[[noreturn]] void rethrow_as_store_error(std::string_view doing);

}  // namespace taplab::store::postgres

namespace taplab::store {

template <class F>
auto PgStore::write(std::string_view doing, F&& f) {
  constexpr int kRetries = 8;
  for (int attempt = 0;; ++attempt) {
    try {
      pqxx::work tx(c_->conn);
      if constexpr (std::is_void_v<decltype(f(tx))>) {
        f(tx);
        tx.commit();
        return;
      } else {
        auto result = f(tx);
        tx.commit();
        return result;
      }
    } catch (const StoreError&) {
      throw;
    } catch (const pqxx::deadlock_detected&) {
      if (attempt >= kRetries) postgres::rethrow_as_store_error(doing);
    } catch (const pqxx::serialization_failure&) {
      if (attempt >= kRetries) postgres::rethrow_as_store_error(doing);
    } catch (...) {
      postgres::rethrow_as_store_error(doing);
    }
  }
}

template <class F>
auto PgStore::read(std::string_view doing, F&& f) const {
  try {
    pqxx::read_transaction tx(c_->conn);
    return f(tx);
  } catch (const StoreError&) {
    throw;
  } catch (...) {
    postgres::rethrow_as_store_error(doing);
  }
}

}  // namespace taplab::store
