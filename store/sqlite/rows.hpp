// The SQLite store's rows as C++ values: the readers that take a stepped statement apart in the
// order of the column lists (store/columns.hpp). Keep each list and its reader in step.
#pragma once

#include <initializer_list>
#include <string>
#include <string_view>

#include "engine/records.hpp"
#include "store/columns.hpp"
#include "store/records.hpp"
#include "store/sqlite/database.hpp"

namespace taplab::store::sqlite {

JobRow read_job(const Statement& s);

engine::TapRecord read_tap(const Statement& s);

TaskRow read_task(const Statement& s);

std::string concat(std::initializer_list<std::string_view> parts);

}  // namespace taplab::store::sqlite
