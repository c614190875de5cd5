// The SQLite store's schema: versioned by PRAGMA user_version, one script per version.
#pragma once

#include <string>

#include "store/sqlite/database.hpp"

namespace taplab::store {

inline constexpr int kSchemaVersion = 10;  // the newest schema this build knows

namespace sqlite {

int read_user_version(Database& db);
// Throws StoreError for a database written by a newer build (or a negative version): path names
// the file in the message.
void check_version_known(int version, const std::string& path);
// Runs the scripts from the database's version to kSchemaVersion, each in its own write
// transaction; safe when several processes open a new file at once (each re-reads the version
// under the lock).
void migrate(Database& db, const std::string& path);

}  // namespace sqlite
}  // namespace taplab::store
