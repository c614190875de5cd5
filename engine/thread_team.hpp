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

  // [begin, end) of member `member` when `count` items are split in contiguous, nearly equal parts.
  static std::pair<int, int> share(int count, int member, int members) {
    const long long c = count;
    return {static_cast<int>(c * member / members), static_cast<int>(c * (member + 1) / members)};
  }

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
