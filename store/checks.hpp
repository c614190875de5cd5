// What every backend checks before it writes, and how it names what it refuses: the same
// arguments are refused with the same words whichever store a daemon runs on.
#pragma once

#include <cstdint>
#include <optional>
#include <utility>
#include <span>
#include <string>
#include <string_view>

#include "engine/records.hpp"
#include "engine/vec3.hpp"
#include "store/records.hpp"

namespace taplab::store::detail {

double unix_now();  // [s] the system clock, Unix time

bool is_status(std::string_view s);      // one of the five job and task statuses
bool is_end_status(std::string_view s);  // done, failed or cancelled

std::string task_name(std::int64_t job, int realization);  // "job 3 realization 1"
std::string job_name(std::int64_t job);                    // "job 3"

// A stored integer as an int; StoreError naming `what` when it does not fit.
int to_int(std::int64_t value, std::string_view what);
// A seed stored as decimal text (a uint64 does not fit a signed 64-bit column).
std::uint64_t parse_seed(const std::string& text, std::int64_t job);

// Each throws StoreError "<doing>: <field> is not finite (...)": nothing non-finite is stored.
void require_finite(double value, std::string_view doing, std::string_view field);
void require_finite(std::span<const engine::Vec3> points, std::string_view doing,
                    std::string_view name);
void require_finite(const engine::TapRecord& r, std::string_view doing);
// Per-grain values: NaN means "undefined for this grain" and is kept; an infinity is an error.
void require_no_infinity(std::span<const double> values, std::string_view doing,
                         std::string_view name);
void require_observable_key(int realization, int tap, std::string_view name,
                            std::string_view doing);
void require_lease(double lease_seconds, std::string_view doing);
// What append_tap and append_task_tap check before they write (before their transaction, so a
// rejected call holds no lock): a finite record and positions, a realization and tap >= 0, and
// each observable's key and per-grain values.
void require_tap(const engine::TapRecord& rec, std::span<const engine::Vec3> positions,
                 std::span<const ObservableInput> observables, std::string_view doing);
// Why a worker's write to a task found no task it holds (renew_lease, append_task_tap, ...): the
// task's status and holder as the backend read them (nullopt: no such task). StoreError for no
// task, LeaseLost otherwise.
struct TaskHolder {
  std::string status;
  std::optional<std::string> worker;
};
[[noreturn]] void throw_not_held(std::int64_t job, int realization, std::string_view worker,
                                 std::string_view doing, const std::optional<TaskHolder>& task);
// What create_sweep_if_room checks: at least one child, one point per child.
void require_sweep(const NewSweep& sweep);

// How a job ends once its tasks say so (derive_job, in every backend). A failed task: the job's
// error and the error its other unfinished tasks are cancelled with.
std::string failed_job_error(int realization, const std::optional<std::string>& reason);
std::string cancelled_by_failure(int realization);
// No task failed: the job's end (status, error) once every task has ended; nullopt while one is
// queued or running, or for a job without tasks.
std::optional<std::pair<std::string, std::optional<std::string>>> end_of_tasks(
    std::int64_t total, std::int64_t unfinished, std::int64_t done);
void require_worker(std::string_view worker, std::string_view doing);

}  // namespace taplab::store::detail
