// What every backend checks before it writes, and how it names what it refuses: the same
// arguments are refused with the same words whichever store a daemon runs on.
#pragma once

#include <cstdint>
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
void require_worker(std::string_view worker, std::string_view doing);

}  // namespace taplab::store::detail
