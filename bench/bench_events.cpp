// taplab_bench_events: how late the live progress (GET /v1/jobs/{id}/events) reports a tap that a
// worker in another process wrote to the store.
//
//   taplab_bench_events --store LOCATION --server URL --job ID
//
// The job must be queued or running on a daemon at URL whose store is LOCATION, with its taps run
// by a worker elsewhere (e.g. `taplab serve --workers 0` and `taplab worker`). One thread follows
// the event stream and notes when each tap's event arrives; another reads the store every 2 ms on
// its own connection and notes when each tap's row is first visible there. The latency of a tap is
// arrival minus first visibility (the commit is at most 2 ms plus one read before it). Prints the
// median, 95th percentile and largest latency over the job's taps.
#include <httplib.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "bench/bench_util.hpp"
#include "store/store.hpp"

using taplab::bench::Clock;
using taplab::bench::median;

namespace {

std::string arg(int argc, char** argv, const std::string& name) {
  for (int k = 1; k + 1 < argc; ++k)
    if (argv[k] == name) return argv[k + 1];
  return {};
}

}  // namespace

int main(int argc, char** argv) {
  const std::string location = arg(argc, argv, "--store"), server = arg(argc, argv, "--server");
  const std::int64_t job = std::atoll(arg(argc, argv, "--job").c_str());
  if (location.empty() || server.empty() || job <= 0) {
    std::fprintf(stderr, "usage: taplab_bench_events --store LOCATION --server URL --job ID\n");
    return 2;
  }
  using Key = std::pair<int, int>;  // realization, tap
  std::mutex mu;
  std::map<Key, Clock::time_point> seen, arrived;
  std::atomic<bool> done{false};

  std::thread poller([&] {
    auto st = taplab::store::open_store(location);
    while (!done) {
      const auto recs = st->taps(job);
      const auto now = Clock::now();
      {
        std::lock_guard lock(mu);
        for (const auto& r : recs) seen.emplace(Key{r.realization, r.tap}, now);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
  });

  httplib::Client cli(server);
  if (const char* token = std::getenv("TAPLAB_TOKEN"); token && *token) cli.set_bearer_token_auth(token);
  cli.set_read_timeout(3600);
  std::string buffer;
  const auto res = cli.Get(("/v1/jobs/" + std::to_string(job) + "/events").c_str(),
                           [&](const char* data, std::size_t n) {
                             const auto now = Clock::now();
                             buffer.append(data, n);
                             std::size_t end;
                             while ((end = buffer.find("\n\n")) != std::string::npos) {
                               const std::string ev = buffer.substr(0, end);
                               buffer.erase(0, end + 2);
                               if (ev.rfind("event: tap", 0) != 0) continue;
                               const auto body = nlohmann::json::parse(ev.substr(ev.find("data: ") + 6));
                               std::lock_guard lock(mu);
                               arrived.emplace(Key{body["realization"].get<int>(), body["tap"].get<int>()}, now);
                             }
                             return true;
                           });
  done = true;
  poller.join();
  if (!res || res->status != 200) {
    std::fprintf(stderr, "the event stream failed\n");
    return 1;
  }
  std::vector<double> ms;
  for (const auto& [key, t] : arrived) {
    const auto s = seen.find(key);
    if (s == seen.end()) continue;
    ms.push_back(std::chrono::duration<double, std::milli>(t - s->second).count());
  }
  if (ms.empty()) {
    std::fprintf(stderr, "no tap events\n");
    return 1;
  }
  std::sort(ms.begin(), ms.end());
  std::printf("  event latency over %zu taps: median %.0f ms, p95 %.0f ms, max %.0f ms "
              "(from the tap's row first visible in the store to its event)\n",
              ms.size(), median(ms), ms[std::min(ms.size() - 1, ms.size() * 95 / 100)], ms.back());
  return 0;
}
