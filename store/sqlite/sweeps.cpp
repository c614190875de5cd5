// The SQLite store's sweeps: a request and the child jobs it was expanded into (schema 9).
#include "store/checks.hpp"
#include "store/sqlite/sqlite_store.hpp"
#include "store/sqlite/statements.hpp"

namespace taplab::store {

std::optional<std::int64_t> SqliteStore::create_sweep_if_room(const NewSweep& sweep,
                                                              std::int64_t max_queued) {
  detail::require_sweep(sweep);
  Transaction tx(db_);
  if (count_jobs(std::string_view("queued")) + static_cast<std::int64_t>(sweep.jobs.size()) > max_queued)
    return std::nullopt;
  j_->insert_sweep.bind(1, now())
      .bind(2, sweep.body)
      .bind(3, sweep.axes)
      .bind(4, sweep.prediction)
      .bind(5, sweep.owner)
      .run();
  const std::int64_t id = db_.last_insert_rowid();
  for (std::size_t k = 0; k < sweep.jobs.size(); ++k) {
    const std::int64_t job = insert_job(sweep.jobs[k]);
    j_->insert_sweep_job.bind(1, id)
        .bind(2, static_cast<std::int64_t>(k))
        .bind(3, job)
        .bind(4, sweep.points[k])
        .run();
  }
  tx.commit();  // on any throw above, tx's destructor rolls back the sweep and every child
  return id;
}

namespace {

SweepRow read_sweep_head(const Statement& s) {
  SweepRow row;
  row.id = s.column_int64(0);
  row.created_at = s.column_double(1);
  row.body = s.column_text(2);
  row.axes = s.column_text(3);
  row.prediction = s.column_optional_text(4);
  return row;
}

}  // namespace

std::optional<SweepRow> SqliteStore::sweep(std::int64_t id) const {
  // One statement: the sweep and its children as of one snapshot.
  StatementReset reset(j_->select_sweep);
  j_->select_sweep.bind(1, id);
  if (!j_->select_sweep.step()) return std::nullopt;
  SweepRow row = read_sweep_head(j_->select_sweep);
  row.owner = j_->select_sweep.column_optional_text(7);
  do {
    if (j_->select_sweep.column_is_null(5)) break;
    row.jobs.push_back(j_->select_sweep.column_int64(5));
    row.points.push_back(j_->select_sweep.column_text(6));
  } while (j_->select_sweep.step());
  return row;
}

std::vector<SweepRow> SqliteStore::sweeps(int limit, int offset) const {
  if (limit < 0 || offset < 0) throw StoreError("sweeps: limit and offset must be >= 0");
  std::vector<std::int64_t> ids;
  {
    StatementReset reset(j_->select_sweeps);
    j_->select_sweeps.bind(1, limit).bind(2, offset);
    while (j_->select_sweeps.step()) ids.push_back(j_->select_sweeps.column_int64(0));
  }
  std::vector<SweepRow> out;
  for (const std::int64_t id : ids)
    if (auto row = sweep(id)) out.push_back(std::move(*row));
  return out;
}

std::int64_t SqliteStore::count_sweeps() const {
  StatementReset reset(j_->count_sweeps);
  if (!j_->count_sweeps.step()) throw StoreError("count_sweeps returned no row");
  return j_->count_sweeps.column_int64(0);
}

}  // namespace taplab::store
