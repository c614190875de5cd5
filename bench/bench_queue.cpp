// taplab_bench_queue: what the task queue costs per claimed task, on any store.
//
//   taplab_bench_queue --store LOCATION [--tasks N] [--taps K] [--grains G] [--clients C]
//
// Creates N jobs of one realization each, then C client threads (each with its own connection,
// as C workers would have) drain the queue doing exactly what a worker does around the engine:
// claim_task, K x append_task_tap (a record and the positions of G grains, a checkpoint on the
// first: 1/3 of the positions' bytes), renew_lease once, finish_task. Nothing is simulated, so
// the wall time is the queue's and the store's alone. Prints, per operation, the median and the
// 95th percentile latency, and the whole round per task (claim + finish, the overhead a task pays
// beyond its taps) -- the numbers bench/run_shared_queue.sh sets against a tap's wall time.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "bench/bench_util.hpp"
#include "store/store.hpp"

namespace store = taplab::store;
using taplab::bench::Clock;
using taplab::bench::median;
using taplab::bench::seconds_since;

namespace {

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<std::size_t>(p * static_cast<double>(v.size())))];
}

int arg_int(int argc, char** argv, const std::string& name, int fallback) {
  for (int k = 1; k + 1 < argc; ++k)
    if (argv[k] == name) return std::atoi(argv[k + 1]);
  return fallback;
}

std::string arg_str(int argc, char** argv, const std::string& name) {
  for (int k = 1; k + 1 < argc; ++k)
    if (argv[k] == name) return argv[k + 1];
  return {};
}

}  // namespace

int main(int argc, char** argv) {
  const std::string location = arg_str(argc, argv, "--store");
  if (location.empty()) {
    std::fprintf(stderr, "usage: taplab_bench_queue --store LOCATION [--tasks N] [--taps K] "
                         "[--grains G] [--clients C]\n");
    return 2;
  }
  const int tasks = arg_int(argc, argv, "--tasks", 200);
  const int taps = arg_int(argc, argv, "--taps", 3);
  const int grains = arg_int(argc, argv, "--grains", 1600);
  const int clients = arg_int(argc, argv, "--clients", 1);

  {
    auto st = store::open_store(location);
    for (int k = 0; k < tasks; ++k)
      st->create_job(store::NewJob{.scene_given = "{}",
                                   .scene_resolved = "{}",
                                   .seed = static_cast<std::uint64_t>(k),
                                   .realizations = 1,
                                   .taps = taps,
                                   .grains = grains,
                                   .prediction = std::nullopt,
                                   .owner = std::nullopt});
  }

  std::mutex mu;
  std::map<std::string, std::vector<double>> ms;  // operation -> latencies [ms]
  const auto t0 = Clock::now();
  std::vector<std::thread> threads;
  for (int c = 0; c < clients; ++c)
    threads.emplace_back([&, c] {
      auto st = store::open_store(location);
      const std::string worker = "bench/" + std::to_string(c) + "/0";
      std::vector<taplab::engine::Vec3> positions(grains);
      for (int i = 0; i < grains; ++i) positions[i] = {i * 0.5, i * 0.25, 1.0 + i * 1e-3};
      const std::vector<std::byte> checkpoint(static_cast<std::size_t>(grains) * 8, std::byte{1});
      std::map<std::string, std::vector<double>> mine;
      for (;;) {
        auto t = Clock::now();
        const auto claim = st->claim_task(worker, 30.0);
        const double claim_ms = 1e3 * seconds_since(t);
        if (!claim) break;
        mine["claim_task"].push_back(claim_ms);
        for (int n = 0; n <= taps; ++n) {
          taplab::engine::TapRecord rec;
          rec.realization = claim->realization;
          rec.tap = n;
          rec.phi = 0.6;
          rec.threads = 1;
          t = Clock::now();
          st->append_task_tap(claim->job, rec, positions, worker, 30.0,
                              n == 0 ? std::span<const std::byte>(checkpoint)
                                     : std::span<const std::byte>());
          mine[n == 0 ? "append_task_tap (with checkpoint)" : "append_task_tap"].push_back(
              1e3 * seconds_since(t));
        }
        t = Clock::now();
        st->renew_lease(claim->job, claim->realization, worker, 30.0);
        mine["renew_lease"].push_back(1e3 * seconds_since(t));
        t = Clock::now();
        st->finish_task(claim->job, claim->realization, worker, "done", std::nullopt);
        const double finish_ms = 1e3 * seconds_since(t);
        mine["finish_task"].push_back(finish_ms);
        mine["claim + finish (per task)"].push_back(claim_ms + finish_ms);
      }
      std::lock_guard lock(mu);
      for (auto& [k, v] : mine) ms[k].insert(ms[k].end(), v.begin(), v.end());
    });
  for (auto& t : threads) t.join();
  const double wall = seconds_since(t0);

  std::printf("  %-36s %8s %9s %9s\n", "operation", "count", "median", "p95");
  for (const auto& [k, v] : ms)
    std::printf("  %-36s %8zu %7.3f ms %7.3f ms\n", k.c_str(), v.size(), median(v),
                percentile(v, 0.95));
  std::printf("  drained %d tasks of %d taps with %d client(s) in %.2f s: %.1f tasks/s\n", tasks,
              taps + 1, clients, wall, tasks / wall);
  auto st = store::open_store(location);
  const auto counts = st->counts();
  if (counts.jobs_by_status.at("done") != tasks) {
    std::fprintf(stderr, "expected %d done jobs, found %lld\n", tasks,
                 static_cast<long long>(counts.jobs_by_status.at("done")));
    return 1;
  }
  return 0;
}
