#include <memory>
#include <string_view>

#include "store/postgres/pg_store.hpp"
#include "store/sqlite/sqlite_store.hpp"
#include "store/store.hpp"

namespace taplab::store {

bool is_postgres_location(std::string_view location) {
  return location.rfind("postgresql://", 0) == 0 || location.rfind("postgres://", 0) == 0;
}

std::unique_ptr<Store> open_store(const std::string& location, const OpenOptions& options) {
  if (is_postgres_location(location)) return std::make_unique<PgStore>(location);
  auto store = std::make_unique<SqliteStore>(location);
  if (options.wal_autocheckpoint >= 0) store->set_wal_autocheckpoint(options.wal_autocheckpoint);
  return store;
}

}  // namespace taplab::store
