// Small helpers shared by the bench programs: wall-clock intervals and medians.
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <vector>

namespace taplab::bench {

using Clock = std::chrono::steady_clock;

inline double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// The median of the values (NaN for none).
inline double median(std::vector<double> v) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

}  // namespace taplab::bench
