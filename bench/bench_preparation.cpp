// taplab_preparation: the pack each preparation builds, and what it costs. For every seed and
// every setting (a preparation and the volume fraction of its loose random column), the tap
// protocol's preparation of the paper's scene at --grains / --side: Φ of the bulk slab (tap 0's
// record, PHYSICS.md §4), the time simulated, the steps and the wall time; then per setting the
// mean and standard error over the seeds. One line per preparation as it ends (the output is the
// results file), one realization per thread, J side by side.
//
//   taplab_preparation [--grains N] [--side L] [--seeds S] [--first-seed F] [--jobs J]
//                      [--settings dry_pour:0.25,sediment:0.25,sediment:0.4]
//                      [--max-time SECONDS] [--sleep SPEED]
//
// Defaults: 400 grains on L = 5 cm (the paper's height), 3 seeds from 1, 2 jobs, the settings
// above, prepare_max_time 200 s, sleep_speed 3e-4 (scenes/paper.json's).
#include <atomic>
#include <cstdio>
#include <iostream>
#include <map>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "bench/bench_util.hpp"
#include "engine/protocol.hpp"
#include "engine/scene.hpp"

namespace eng = taplab::engine;

namespace {

struct Setting {
  eng::Preparation preparation;
  double fraction;
  std::string name() const {
    std::ostringstream o;
    o << (preparation == eng::Preparation::sediment ? "sediment" : "dry_pour") << ':' << fraction;
    return o.str();
  }
};

std::vector<Setting> parse_settings(const std::string& list) {
  std::vector<Setting> out;
  std::stringstream ss(list);
  for (std::string item; std::getline(ss, item, ',');) {
    const std::size_t colon = item.find(':');
    if (colon == std::string::npos) throw std::invalid_argument("a setting is NAME:FRACTION: " + item);
    const std::string name = item.substr(0, colon);
    if (name != "dry_pour" && name != "sediment")
      throw std::invalid_argument("preparation must be dry_pour or sediment: " + name);
    out.push_back({name == "sediment" ? eng::Preparation::sediment : eng::Preparation::dry_pour,
                   std::stod(item.substr(colon + 1))});
  }
  return out;
}

struct Run {
  std::size_t setting;
  int seed;
};

}  // namespace

int main(int argc, char** argv) {
  int grains = 400, seeds = 3, first_seed = 1, jobs = 2;
  double side = 5.0, max_time = 200.0, sleep = 3e-4;
  std::string settings_text = "dry_pour:0.25,sediment:0.25,sediment:0.4";
  try {
    const std::vector<std::string> args(argv + 1, argv + argc);
    for (std::size_t k = 0; k < args.size(); ++k) {
      const bool has = k + 1 < args.size();
      if (args[k] == "--grains" && has) grains = std::stoi(args[++k]);
      else if (args[k] == "--side" && has) side = std::stod(args[++k]);
      else if (args[k] == "--seeds" && has) seeds = std::stoi(args[++k]);
      else if (args[k] == "--first-seed" && has) first_seed = std::stoi(args[++k]);
      else if (args[k] == "--jobs" && has) jobs = std::stoi(args[++k]);
      else if (args[k] == "--settings" && has) settings_text = args[++k];
      else if (args[k] == "--max-time" && has) max_time = std::stod(args[++k]);
      else if (args[k] == "--sleep" && has) sleep = std::stod(args[++k]);
      else throw std::invalid_argument("unknown argument " + args[k]);
    }
    const std::vector<Setting> settings = parse_settings(settings_text);
    std::vector<Run> runs;
    for (std::size_t s = 0; s < settings.size(); ++s)
      for (int seed = first_seed; seed < first_seed + seeds; ++seed) runs.push_back({s, seed});

    std::printf("taplab_preparation: %d grains, L = %g cm, seeds %d..%d, %d jobs, sleep_speed %g, "
                "prepare_max_time %g s\n",
                grains, side, first_seed, first_seed + seeds - 1, jobs, sleep, max_time);
    std::printf("%-16s %5s %11s %10s %11s %9s %10s\n", "setting", "seed", "phi", "time_s",
                "steps", "wall_s", "overlap_d");
    std::fflush(stdout);
    std::mutex mu;
    std::map<std::size_t, std::vector<double>> phi, sim_time, wall;
    std::atomic<std::size_t> next{0};
    auto worker = [&] {
      for (;;) {
        const std::size_t k = next.fetch_add(1);
        if (k >= runs.size()) return;
        const Run& r = runs[k];
        eng::Scene sc;
        sc.seed = static_cast<std::uint64_t>(r.seed);
        sc.grains.count = grains;
        sc.box.side = side;
        sc.protocol.preparation = settings[r.setting].preparation;
        sc.protocol.prepare_fraction = settings[r.setting].fraction;
        sc.protocol.prepare_max_time = max_time;
        sc.protocol.sleep_speed = sleep;
        const auto t0 = taplab::bench::Clock::now();
        std::string line;
        try {
          eng::Realization real(sc, 0);
          const eng::TapRecord rec = real.prepare();
          const double w = taplab::bench::seconds_since(t0);
          char buf[256];
          std::snprintf(buf, sizeof buf, "%-16s %5d %11.8f %10.4f %11lld %9.1f %10.2e\n",
                        settings[r.setting].name().c_str(), r.seed, rec.phi, rec.settle_time,
                        static_cast<long long>(rec.settle_steps), w, rec.max_overlap);
          line = buf;
          std::lock_guard lock(mu);
          phi[r.setting].push_back(rec.phi);
          sim_time[r.setting].push_back(rec.settle_time);
          wall[r.setting].push_back(w);
        } catch (const std::exception& e) {
          line = settings[r.setting].name() + " seed " + std::to_string(r.seed) + ": " + e.what() + "\n";
        }
        std::lock_guard lock(mu);
        std::fputs(line.c_str(), stdout);
        std::fflush(stdout);
      }
    };
    std::vector<std::thread> pool;
    for (int j = 1; j < jobs; ++j) pool.emplace_back(worker);
    worker();
    for (auto& t : pool) t.join();

    std::printf("\nper setting: mean +- standard error over the seeds that came to rest\n");
    std::printf("%-16s %3s %22s %18s %14s\n", "setting", "n", "phi", "time_s", "wall_s");
    for (std::size_t s = 0; s < settings.size(); ++s) {
      const auto p = taplab::bench::stats(phi[s]), t = taplab::bench::stats(sim_time[s]),
                 w = taplab::bench::stats(wall[s]);
      std::printf("%-16s %3d %11.6f +- %8.6f %8.3f +- %6.3f %7.1f +- %5.1f\n",
                  settings[s].name().c_str(), p.n, p.mean, p.se, t.mean, t.se, w.mean, w.se);
    }
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "taplab_preparation: " << e.what() << '\n';
    return 2;
  }
}
