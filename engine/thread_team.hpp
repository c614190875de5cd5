// A fixed team of threads that runs one function on every member and meets at barriers inside it
// (the engine's step loop: integrate own grains | barrier | own pairs | barrier | own grains).
// Work is split by index ranges only, and every sum is formed by one thread in a fixed order, so
// results do not depend on how many threads there are.
#pragma once

#include <atomic>
#include <cstdint>
#include <exception>
#include <functional>
#include <memory>
#include <span>
#include <thread>
#include <vector>

namespace taplab::engine {

class ThreadTeam {
 public:
  // size >= 1 threads in all: the caller of run() is member 0, size - 1 threads are started here.
  explicit ThreadTeam(int size);
  ~ThreadTeam();
  ThreadTeam(const ThreadTeam&) = delete;
  ThreadTeam& operator=(const ThreadTeam&) = delete;

  int size() const { return size_; }

  // Runs body(member) on every member and returns when all have returned. Not reentrant. An
  // exception thrown by a member is rethrown here (the first one; the body must still reach every
  // barrier the others wait at, so bodies should not throw between barriers).
  void run(const std::function<void(int)>& body);

  // Inside run(): waits until every member has arrived. Everything written before the barrier by
  // any member is visible to every member after it.
  void barrier();

  // Cutting items 0 .. n-1 into one contiguous range per member by an estimate of their work:
  // prefix[i] is the estimated work of items [0, i) (n + 1 entries, non-decreasing).
  // The cuts (weight.size() + 1 entries, cut[0] = 0, last = n) that give member m about the
  // fraction weight[m] of the work; inner cuts are rounded to multiples of `align` items.
  static void cut_by_weight(std::span<const double> prefix, std::span<const double> weight,
                            int align, std::vector<int>& cut);
  // Moves the weights towards equal times: busy[m] is member m's busy time over a stretch of
  // work done with `cut`; a member's speed is its estimated work over that time, and each
  // weight moves half-way towards its speed's share of the sum, by at most `max_step` (so that
  // a core stalled by the host for a moment moves the cuts little), and stays above
  // 0.1 / members. Leaves the weights as they are if a member measured no work or no time.
  // Deterministic: the same arguments give the same weights on every thread.
  static void rebalance(std::span<const double> prefix, std::span<const int> cut,
                        std::span<const double> busy, double max_step, std::vector<double>& weight);

 private:
  void worker(int member);

  int size_;
  std::vector<std::thread> threads_;
  // The barrier: arrivals counted in count_, each completed round bumps round_.
  std::atomic<int> count_{0};
  std::atomic<std::uint32_t> round_{0};
  const std::function<void(int)>* body_ = nullptr;
  std::atomic<std::uint64_t> generation_{0};
  std::atomic<int> running_{0};
  std::atomic<bool> quit_{false};
  std::exception_ptr error_;
  std::atomic<bool> failed_{false};
};

}  // namespace taplab::engine
