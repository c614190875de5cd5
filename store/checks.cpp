#include "store/checks.hpp"

#include <charconv>
#include <chrono>
#include <cmath>
#include <limits>
#include <utility>

namespace taplab::store::detail {

double unix_now() {
  using namespace std::chrono;
  return duration<double>(system_clock::now().time_since_epoch()).count();
}

bool is_status(std::string_view s) {
  return s == "queued" || s == "running" || s == "done" || s == "failed" || s == "cancelled";
}

bool is_end_status(std::string_view s) { return s == "done" || s == "failed" || s == "cancelled"; }

std::string task_name(std::int64_t job, int realization) {
  return "job " + std::to_string(job) + " realization " + std::to_string(realization);
}


std::string job_name(std::int64_t job) { return "job " + std::to_string(job); }

int to_int(std::int64_t value, std::string_view what) {
  if (value < std::numeric_limits<int>::min() || value > std::numeric_limits<int>::max())
    throw StoreError("stored " + std::string(what) + " " + std::to_string(value) +
                     " does not fit an int");
  return static_cast<int>(value);
}

std::uint64_t parse_seed(const std::string& text, std::int64_t job) {
  std::uint64_t seed = 0;
  const char* end = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data(), end, seed);
  if (text.empty() || ec != std::errc{} || ptr != end)
    throw StoreError(job_name(job) + ": stored seed '" + text + "' is not a uint64");
  return seed;
}

void require_finite(double value, std::string_view doing, std::string_view field) {
  if (!std::isfinite(value))
    throw StoreError(std::string(doing) + ": " + std::string(field) + " is not finite (" +
                     std::to_string(value) + ")");
}

void require_finite(std::span<const engine::Vec3> points, std::string_view doing,
                    std::string_view name) {
  for (std::size_t i = 0; i < points.size(); ++i) {
    const engine::Vec3& p = points[i];
    const std::pair<char, double> components[] = {{'x', p.x}, {'y', p.y}, {'z', p.z}};
    for (const auto& [axis, value] : components)
      if (!std::isfinite(value))
        require_finite(value, doing,
                       std::string(name) + "[" + std::to_string(i) + "]." + std::string(1, axis));
  }
}

void require_finite(const engine::TapRecord& r, std::string_view doing) {
  const std::pair<std::string_view, double> fields[] = {
      {"phi", r.phi},
      {"slab_lo", r.slab_lo},
      {"slab_hi", r.slab_hi},
      {"settle_time", r.settle_time},
      {"kinetic_energy", r.kinetic_energy},
      {"rotational_energy", r.rotational_energy},
      {"max_overlap", r.max_overlap},
      {"wall_seconds", r.wall_seconds},
  };
  for (const auto& [field, value] : fields) require_finite(value, doing, field);
}

// Per-grain values: NaN means "undefined for this grain" and is kept; an infinity is an error.
void require_no_infinity(std::span<const double> values, std::string_view doing,
                         std::string_view name) {
  for (std::size_t i = 0; i < values.size(); ++i)
    if (std::isinf(values[i]))
      throw StoreError(std::string(doing) + ": per-grain value " + std::to_string(i) +
                       " of observable '" + std::string(name) + "' is " +
                       (values[i] > 0 ? "+inf" : "-inf") +
                       " (only finite values and NaN, for undefined, are stored)");
}

void require_observable_key(int realization, int tap, std::string_view name,
                            std::string_view doing) {
  if (realization < 0 || tap < 0)
    throw StoreError(std::string(doing) + ": realization and tap must be >= 0");
  if (name.empty()) throw StoreError(std::string(doing) + ": an observable needs a name");
}

void require_lease(double lease_seconds, std::string_view doing) {
  require_finite(lease_seconds, doing, "lease_seconds");
  if (lease_seconds <= 0) throw StoreError(std::string(doing) + ": lease_seconds must be > 0");
}

void require_worker(std::string_view worker, std::string_view doing) {
  if (worker.empty()) throw StoreError(std::string(doing) + ": worker must not be empty");
}

void require_tap(const engine::TapRecord& rec, std::span<const engine::Vec3> positions,
                 std::span<const ObservableInput> observables, std::string_view doing) {
  require_finite(rec, doing);
  require_finite(positions, doing, "positions");
  if (rec.realization < 0 || rec.tap < 0)
    throw StoreError(std::string(doing) + ": realization and tap must be >= 0");
  for (const ObservableInput& o : observables) {
    require_observable_key(rec.realization, rec.tap, o.name, doing);
    require_no_infinity(o.per_grain, doing, o.name);
  }
}

void throw_not_held(std::int64_t job, int realization, std::string_view worker,
                    std::string_view doing, const std::optional<TaskHolder>& task) {
  std::string what = std::string(doing) + ": ";
  if (!task) throw StoreError(what + "no task for " + task_name(job, realization));
  what += task_name(job, realization);
  if (task->status != "running")
    throw LeaseLost(what + " is '" + task->status + "': worker '" + std::string(worker) +
                    "' no longer holds it");
  throw LeaseLost(what + " is held by " +
                  (task->worker ? "worker '" + *task->worker + "'" : std::string("a single-process run")) +
                  ", not by '" + std::string(worker) + "' (its lease was lost)");
}

void require_sweep(const NewSweep& sweep) {
  if (sweep.jobs.empty()) throw StoreError("create_sweep: a sweep needs at least one job");
  if (sweep.jobs.size() != sweep.points.size())
    throw StoreError("create_sweep: " + std::to_string(sweep.jobs.size()) + " jobs but " +
                     std::to_string(sweep.points.size()) + " points");
}

std::string failed_job_error(int realization, const std::optional<std::string>& reason) {
  return "realization " + std::to_string(realization) + ": " + reason.value_or("failed, no reason given");
}

std::string cancelled_by_failure(int realization) {
  return "cancelled: realization " + std::to_string(realization) + " failed";
}

std::optional<std::pair<std::string, std::optional<std::string>>> end_of_tasks(
    std::int64_t total, std::int64_t unfinished, std::int64_t done) {
  if (total == 0 || unfinished > 0) return std::nullopt;
  if (done == total) return std::pair<std::string, std::optional<std::string>>{"done", std::nullopt};
  return std::pair<std::string, std::optional<std::string>>{"cancelled", "cancelled on request"};
}

}  // namespace taplab::store::detail
