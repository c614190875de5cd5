#include "engine/thread_team.hpp"

#include <algorithm>
#include <cassert>
#include <chrono>

namespace taplab::engine {

namespace {

// Waits until done(): spins for up to ~50 us (a step of a mid-sized pack), then yields the core
// for up to ~2 ms (a loaded machine: let the member we wait for run), then sleeps on the futex.
// A team dispatches every few steps and meets at barriers within a step, so the first two phases
// are where the wait ends almost always.
template <class Atomic, class Value>
void wait_while_equal(const Atomic& a, Value old) {
  using Clock = std::chrono::steady_clock;
  if (a.load(std::memory_order_acquire) != old) return;
  const auto t0 = Clock::now();
  for (int k = 1;; ++k) {
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#endif
    if (a.load(std::memory_order_acquire) != old) return;
    if ((k & 63) == 0 && Clock::now() - t0 > std::chrono::microseconds(50)) break;
  }
  for (int k = 1;; ++k) {
    std::this_thread::yield();
    if (a.load(std::memory_order_acquire) != old) return;
    if ((k & 15) == 0 && Clock::now() - t0 > std::chrono::milliseconds(2)) break;
  }
  while (a.load(std::memory_order_acquire) == old) a.wait(old, std::memory_order_acquire);
}

}  // namespace

ThreadTeam::ThreadTeam(int size) : size_(size < 1 ? 1 : size) {
  threads_.reserve(static_cast<std::size_t>(size_ - 1));
  for (int m = 1; m < size_; ++m) threads_.emplace_back([this, m] { worker(m); });
}

ThreadTeam::~ThreadTeam() {
  quit_.store(true, std::memory_order_release);
  generation_.fetch_add(1, std::memory_order_acq_rel);
  generation_.notify_all();
  for (auto& t : threads_) t.join();
}

void ThreadTeam::worker(int member) {
  std::uint64_t seen = 0;
  for (;;) {
    wait_while_equal(generation_, seen);
    seen = generation_.load(std::memory_order_acquire);
    if (quit_.load(std::memory_order_acquire)) return;
    try {
      (*body_)(member);
    } catch (...) {
      if (!failed_.exchange(true)) error_ = std::current_exception();
    }
    if (running_.fetch_sub(1, std::memory_order_acq_rel) == 1) running_.notify_all();
  }
}

void ThreadTeam::run(const std::function<void(int)>& body) {
  if (size_ == 1) {
    body(0);
    return;
  }
  body_ = &body;
  failed_.store(false);
  error_ = nullptr;
  running_.store(size_ - 1, std::memory_order_release);
  generation_.fetch_add(1, std::memory_order_acq_rel);
  generation_.notify_all();
  std::exception_ptr mine;
  try {
    body(0);
  } catch (...) {
    mine = std::current_exception();
  }
  for (int left = running_.load(std::memory_order_acquire); left != 0;
       left = running_.load(std::memory_order_acquire))
    wait_while_equal(running_, left);
  body_ = nullptr;
  if (mine) std::rethrow_exception(mine);
  if (failed_.load()) std::rethrow_exception(error_);
}

void ThreadTeam::barrier() {
  if (size_ == 1) return;
  const std::uint32_t round = round_.load(std::memory_order_acquire);
  if (count_.fetch_add(1, std::memory_order_acq_rel) == size_ - 1) {
    // The last to arrive opens the next round. count_ is reset before round_ moves, so no member
    // can arrive at the next barrier before the count is ready for it.
    count_.store(0, std::memory_order_relaxed);
    round_.fetch_add(1, std::memory_order_acq_rel);
    round_.notify_all();
    return;
  }
  wait_while_equal(round_, round);
}

void ThreadTeam::cut_by_weight(std::span<const double> prefix, std::span<const double> weight,
                               int align, std::vector<int>& cut) {
  const int n = static_cast<int>(prefix.size()) - 1;
  const std::size_t members = weight.size();
  const int a = std::max(1, align);
  cut.assign(members + 1, n);
  cut[0] = 0;
  double acc = 0;
  for (std::size_t q = 1; q < members; ++q) {
    acc += weight[q - 1];
    const double target = prefix.back() * acc;
    const auto i = static_cast<int>(std::lower_bound(prefix.begin(), prefix.end(), target) - prefix.begin());
    cut[q] = std::clamp((i + a / 2) / a * a, cut[q - 1], n);
  }
}

void ThreadTeam::rebalance(std::span<const double> prefix, std::span<const int> cut,
                           std::span<const double> busy, double max_step, std::vector<double>& weight) {
  const std::size_t members = weight.size();
  auto work = [&](std::size_t q) {
    return prefix[static_cast<std::size_t>(cut[q + 1])] - prefix[static_cast<std::size_t>(cut[q])];
  };
  double speeds = 0;
  for (std::size_t q = 0; q < members; ++q) {
    if (!(work(q) > 0) || !(busy[q] > 0)) return;
    speeds += work(q) / busy[q];
  }
  const double lowest = 0.1 / static_cast<double>(members);
  double sum = 0;
  for (std::size_t q = 0; q < members; ++q) {
    const double target = work(q) / busy[q] / speeds;
    weight[q] = std::max(lowest, weight[q] + std::clamp(0.5 * (target - weight[q]), -max_step, max_step));
    sum += weight[q];
  }
  for (double& w : weight) w /= sum;
}

}  // namespace taplab::engine
