#include <memory>

#include "store/sqlite/sqlite_store.hpp"
#include "store/store.hpp"

namespace taplab::store {

std::unique_ptr<Store> open_store(const std::string& location, const OpenOptions& options) {
  auto store = std::make_unique<SqliteStore>(location);
  if (options.wal_autocheckpoint >= 0) store->set_wal_autocheckpoint(options.wal_autocheckpoint);
  return store;
}

}  // namespace taplab::store
