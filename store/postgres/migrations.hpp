// The PostgreSQL schema's versions (store/postgres/migrations.cpp). Internal to store/postgres/.
#pragma once

#include <string>

#include <pqxx/connection>
#include <pqxx/transaction_base>

namespace taplab::store::postgres {

int newest_version();
// The version recorded in the database (0 for an empty one).
int read_version(pqxx::transaction_base& tx);
// Takes the database to newest_version(), all in one transaction under an advisory lock.
// Refuses a newer version. `where` names the database in messages.
void migrate(pqxx::connection& conn, const std::string& where);

}  // namespace taplab::store::postgres
