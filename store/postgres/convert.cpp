// Conversions between C++ values and libpqxx's parameters and fields; the row readers; errors.
#include <charconv>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <system_error>

#include "store/checks.hpp"
#include "store/postgres/internal.hpp"

namespace taplab::store::postgres {

using detail::parse_seed;
using detail::to_int;

std::string redacted(const std::string& url) {
  // postgresql://user:password@host/db -> postgresql://user:***@host/db
  const std::size_t scheme = url.find("://");
  if (scheme == std::string::npos) return url;
  const std::size_t at = url.find('@', scheme + 3);
  if (at == std::string::npos) return url;
  const std::size_t colon = url.find(':', scheme + 3);
  if (colon == std::string::npos || colon > at) return url;
  return url.substr(0, colon + 1) + "***" + url.substr(at);
}

std::string f8(double v) {
  char buf[32];
  const auto [end, ec] = std::to_chars(buf, buf + sizeof buf, v);
  if (ec != std::errc{}) throw StoreError("cannot format a double");
  return std::string(buf, end);
}

std::optional<std::string> text(std::optional<std::int64_t> v) {
  return v ? std::optional<std::string>(std::to_string(*v)) : std::nullopt;
}
std::optional<std::string> text(std::optional<int> v) {
  return v ? std::optional<std::string>(std::to_string(*v)) : std::nullopt;
}
std::optional<std::string> text(std::optional<double> v) {
  return v ? std::optional<std::string>(f8(*v)) : std::nullopt;
}
std::optional<std::string> text(std::optional<std::string_view> v) {
  return v ? std::optional<std::string>(std::string(*v)) : std::nullopt;
}

pqxx::binarystring bytes(std::span<const std::byte> data) {
  // A zero-length bytea is still a value, not null.
  static const std::byte none{};
  return pqxx::binarystring(data.empty() ? &none : data.data(), data.size());
}

double f8(const pqxx::field& f) {
  if (f.is_null()) throw StoreError(std::string("column ") + f.name() + " is null");
  const char* s = f.c_str();
  const char* end = s + std::strlen(s);
  double v = 0;
  const auto [ptr, ec] = std::from_chars(s, end, v);
  // from_chars reports ERANGE for subnormals although it parsed them exactly: keep those.
  if (ptr != end || (ec != std::errc{} && !(ec == std::errc::result_out_of_range && std::isfinite(v))))
    throw StoreError(std::string("column ") + f.name() + ": '" + s + "' is not a double");
  return v;
}

std::optional<double> opt_f8(const pqxx::field& f) {
  if (f.is_null()) return std::nullopt;
  return f8(f);
}

std::int64_t i64(const pqxx::field& f) {
  if (f.is_null()) throw StoreError(std::string("column ") + f.name() + " is null");
  const char* s = f.c_str();
  const char* end = s + std::strlen(s);
  std::int64_t v = 0;
  const auto [ptr, ec] = std::from_chars(s, end, v);
  if (ec != std::errc{} || ptr != end)
    throw StoreError(std::string("column ") + f.name() + ": '" + s + "' is not an integer");
  return v;
}

int i32(const pqxx::field& f, std::string_view what) { return to_int(i64(f), what); }

std::string str(const pqxx::field& f) {
  if (f.is_null()) throw StoreError(std::string("column ") + f.name() + " is null");
  return std::string(f.c_str(), f.size());
}

std::optional<std::string> opt_str(const pqxx::field& f) {
  if (f.is_null()) return std::nullopt;
  return std::string(f.c_str(), f.size());
}

bool boolean(const pqxx::field& f) { return str(f) == "t"; }

std::vector<std::byte> blob(const pqxx::field& f) {
  const pqxx::binarystring b(f);
  const auto* p = reinterpret_cast<const std::byte*>(b.data());
  return std::vector<std::byte>(p, p + b.size());
}

JobRow read_job(const pqxx::row& r) {
  JobRow row;
  row.id = i64(r[0]);
  row.created_at = f8(r[1]);
  row.started_at = opt_f8(r[2]);
  row.finished_at = opt_f8(r[3]);
  row.status = str(r[4]);
  row.scene_given = str(r[5]);
  row.scene_resolved = str(r[6]);
  row.seed = parse_seed(str(r[7]), row.id);
  row.realizations = i32(r[8], "realizations");
  row.taps = i32(r[9], "taps");
  row.grains = i32(r[10], "grains");
  row.error = opt_str(r[11]);
  row.steps = i64(r[12]);
  row.particle_steps = i64(r[13]);
  row.wall_seconds = f8(r[14]);
  row.prediction = opt_str(r[15]);
  row.owner = opt_str(r[16]);
  return row;
}

engine::TapRecord read_tap(const pqxx::row& r) {
  engine::TapRecord t;
  t.realization = i32(r[0], "realization");
  t.tap = i32(r[1], "tap");
  t.phi = f8(r[2]);
  t.slab_lo = f8(r[3]);
  t.slab_hi = f8(r[4]);
  t.pulse_steps = i64(r[5]);
  t.settle_steps = i64(r[6]);
  t.settle_time = f8(r[7]);
  t.kinetic_energy = f8(r[8]);
  t.rotational_energy = f8(r[9]);
  t.max_overlap = f8(r[10]);
  t.wall_seconds = f8(r[11]);
  t.threads = r[12].is_null() ? 0 : i32(r[12], "threads");
  t.sink_steps = r[13].is_null() ? -1 : i64(r[13]);
  t.rattlers = r[14].is_null() ? 0 : i32(r[14], "rattlers");
  t.sleeping = r[15].is_null() ? 0.0 : f8(r[15]);
  t.sleeping_at_rest = r[16].is_null() ? 0 : i32(r[16], "sleeping_at_rest");
  return t;
}

TaskRow read_task(const pqxx::row& r) {
  TaskRow row;
  row.job = i64(r[0]);
  row.realization = i32(r[1], "realization");
  row.status = str(r[2]);
  row.worker = opt_str(r[3]);
  row.lease_until = opt_f8(r[4]);
  row.taps_done = i32(r[5], "taps_done");
  row.attempts = i32(r[6], "attempts");
  row.error = opt_str(r[7]);
  row.started_at = opt_f8(r[8]);
  row.finished_at = opt_f8(r[9]);
  row.stalled = i32(r[10], "stalled");
  return row;
}

int state_code(const std::string& sqlstate) {
  // Five characters of [0-9A-Z]: base 36 fits an int; +1 keeps it nonzero.
  int code = 0;
  for (char ch : sqlstate) {
    const int d = ch >= '0' && ch <= '9' ? ch - '0' : ch >= 'A' && ch <= 'Z' ? ch - 'A' + 10 : 0;
    code = code * 36 + d;
  }
  return code + 1;
}

void rethrow_as_store_error(std::string_view doing) {
  const std::string what = std::string(doing) + ": ";
  try {
    throw;
  } catch (const StoreError&) {
    throw;
  } catch (const pqxx::sql_error& e) {
    std::string msg = e.what();
    while (!msg.empty() && (msg.back() == '\n' || msg.back() == ' ')) msg.pop_back();
    throw StoreError(what + msg, state_code(e.sqlstate()));
  } catch (const pqxx::broken_connection& e) {
    throw StoreError(what + "lost the connection to PostgreSQL: " + e.what(), kConnectionCode);
  } catch (const pqxx::failure& e) {
    throw StoreError(what + e.what(), kConnectionCode);
  } catch (const std::exception& e) {
    throw StoreError(what + e.what(), kConnectionCode);
  }
}

}  // namespace taplab::store::postgres
