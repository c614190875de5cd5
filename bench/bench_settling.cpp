// taplab_settling: where a tap's steps go. Prepares a few beds (the dry pour of the scene, settled
// by the strict criterion, once per seed: every criterion then taps *the same* packs), taps each
// bed with each rest criterion and reports per tap
//   - the pulse steps, the steps until the bulk stopped sinking (TapRecord::sink_steps) and the
//     tail after that until rest;
//   - the physical floor: the pulse plus the time the lifted pack needs to sink back,
//     (V - V*) tau_0 / V*, with V* = m g / <A> of the pack the tap starts from;
//   - the grains still moving when the bulk stopped sinking (speed above rest_speed, or
//     |contact + gravity force| above rest_force) and how many contacts each has; the same for
//     the last sample of the tail before rest (sampled every 2000 steps);
//   - Phi_l refreshes and their share of the tap's wall time, the wall time, the rattlers excused;
// and per criterion the medians, the worst tap, taps per core-hour and Phi after the last tap
// against the strict criterion's, paired by bed (mean and standard error over the beds).
//
//   taplab_settling [--grains N] [--side L] [--velocity V] [--taps T] [--seeds S] [--first-seed F]
//                   [--jobs J]
//                   [--criteria strict,jammed,jammedK,energy] [--max-settle SECONDS] [--beds DIR]
//
// Defaults: the paper's scene (1600 grains, L = 10 cm, V = 0.2 cm/s, tau_0 = 0.03 s), 10 taps, 3
// seeds (1, 2, 3; --first-seed F: F .. F + S - 1), 2 jobs, the strict and jammed criteria, max_settle_time 60 s. --beds DIR keeps the
// prepared beds as checkpoints (DIR/bed-N<grains>-L<side>-s<seed>.ckpt) and reuses them, so that
// runs at other V tap the same packs. Every realization runs on one thread; J run side by side.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <iterator>
#include <map>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "bench/bench_util.hpp"
#include "engine/checkpoint.hpp"
#include "engine/protocol.hpp"
#include "engine/scene.hpp"
#include "engine/simulation.hpp"

namespace eng = taplab::engine;

namespace {

using taplab::bench::Clock;
using taplab::bench::seconds_since;

// Grains above the strict bounds (speed or force), by their number of contacts: 0, 1, 2, 3, 4+.
struct Held {
  int count = -1;  // -1: not sampled
  int by_contacts[5] = {0, 0, 0, 0, 0};
  std::string text() const {
    if (count < 0) return "-";
    std::ostringstream o;
    o << count << " (" << by_contacts[0] << "/" << by_contacts[1] << "/" << by_contacts[2] << "/"
      << by_contacts[3] << "/" << by_contacts[4] << ")";
    return o.str();
  }
};

Held held_grains(const eng::Simulation& sim, const eng::Scene& scene) {
  const eng::Model& md = sim.model();
  const double vb = scene.protocol.rest_speed * std::sqrt(md.g_unit * md.diameter);
  const double fb = scene.protocol.rest_force * md.mass * md.g_unit;
  const eng::State& st = sim.state();
  const std::vector<int> contacts = sim.contact_counts();
  Held h;
  h.count = 0;
  for (int i = 0; i < st.n_mobile; ++i)
    if (norm2(st.v[i]) >= vb * vb || norm2(st.f[i]) >= fb * fb) {
      ++h.count;
      ++h.by_contacts[std::min(4, contacts[static_cast<std::size_t>(i)])];
    }
  return h;
}

struct TapRow {
  int tap = 0;
  double phi = 0;
  std::int64_t pulse = 0, sink = 0, tail = 0, floor = 0;
  double v_star = 0;
  Held at_sink, last;
  std::int64_t refreshes = 0;
  double refresh_seconds = 0, wall = 0;
  int rattlers = 0;
  // Sleeping: the mean grains asleep per settle step, and the grain-steps the passes skipped.
  double sleeping = 0;
  std::int64_t skipped = 0;
  std::int64_t steps() const { return pulse + sink + tail; }
  // The tap's work in steps of the whole pack: the steps less the skipped grain-steps.
  double work(int grains) const {
    return static_cast<double>(steps()) - static_cast<double>(skipped) / grains;
  }
};

struct Task {
  int seed = 0;
  std::string criterion;
  eng::Scene scene;
  std::vector<TapRow> rows;
  std::string error;
};

// "strict", "energy", "jammed" (the scene's default rattler contacts) or "jammedK" (grains with
// fewer than K contacts are rattlers), each optionally followed by "+sleep" (sleeping grains with
// sleep_speed 3e-4 and the scene's other sleep knobs) or "+sleepS" (sleep_speed S), and for jammed
// by "+rattlerS" (rest_rattler_speed S, in sqrt(g d)), in any order.
void apply_criterion(const std::string& spec, eng::ProtocolSpec& p) {
  std::string name = spec.substr(0, spec.find('+'));
  for (auto plus = spec.find('+'); plus != std::string::npos;) {
    const auto next = spec.find('+', plus + 1);
    const std::string option = spec.substr(plus + 1, next == std::string::npos ? std::string::npos : next - plus - 1);
    plus = next;
    if (option.rfind("sleep", 0) == 0) {
      p.sleep_speed = option.size() == 5 ? 3e-4 : std::stod(option.substr(5));
      if (!(p.sleep_speed > 0)) throw std::invalid_argument("'" + spec + "': the sleep speed must be > 0");
    } else if (option.rfind("rattler", 0) == 0 && option.size() > 7) {
      p.rest_rattler_speed = std::stod(option.substr(7));
      if (!(p.rest_rattler_speed > p.rest_speed))
        throw std::invalid_argument("'" + spec + "': the rattler speed must be > rest_speed");
    } else {
      throw std::invalid_argument("'" + spec + "': unknown option '+" + option + "' (+sleep, +sleepS, +rattlerS)");
    }
  }
  if (name == "strict") p.rest_criterion = eng::RestCriterion::strict;
  else if (name == "energy") p.rest_criterion = eng::RestCriterion::energy;
  else if (name.rfind("jammed", 0) == 0) {
    p.rest_criterion = eng::RestCriterion::jammed;
    if (name.size() > 6) p.rest_rattler_contacts = std::stoi(name.substr(6));
  } else {
    throw std::invalid_argument("unknown criterion '" + name + "' (strict, energy, jammed, jammedK)");
  }
}

void run_task(Task& t, const eng::Checkpoint& bed, std::mutex& print) {
  try {
    eng::Realization real(t.scene, bed);
    eng::Simulation& sim = real.simulation();
    const eng::Model& md = sim.model();
    const double V = t.scene.protocol.fluid_velocity, tau0 = t.scene.protocol.pulse_duration;
    for (int n = 1; n <= t.scene.protocol.taps; ++n) {
      TapRow row;
      row.tap = n;
      const double a = sim.mean_drag_coefficient();
      row.v_star = a > 0 ? md.mass * md.g_unit / a : 0;
      const std::int64_t pulse = std::llround(tau0 / md.dt);
      const double sink_time = row.v_star > 0 && V > row.v_star ? (V - row.v_star) * tau0 / row.v_star : 0;
      row.floor = pulse + static_cast<std::int64_t>(std::llround(sink_time / md.dt));
      std::int64_t next_sample = 0;
      real.set_settle_watch([&](std::int64_t steps, bool, bool sunk, bool rest) {
        if (!sunk || rest) return;
        if (row.at_sink.count < 0) {
          row.at_sink = held_grains(sim, t.scene);
          next_sample = steps + 2000;
        } else if (steps >= next_sample) {
          row.last = held_grains(sim, t.scene);
          next_sample = steps + 2000;
        }
      });
      const std::int64_t skipped0 = sim.skipped_grain_steps();
      const std::int64_t r0 = sim.local_fraction_refreshes();
      const double rs0 = sim.local_fraction_seconds();
      const auto t0 = Clock::now();
      const eng::TapRecord rec = real.tap(n);
      row.wall = seconds_since(t0);
      row.refreshes = sim.local_fraction_refreshes() - r0;
      row.refresh_seconds = sim.local_fraction_seconds() - rs0;
      row.phi = rec.phi;
      row.pulse = rec.pulse_steps;
      row.sink = rec.sink_steps;
      row.tail = rec.settle_steps - rec.sink_steps;
      row.rattlers = rec.rattlers;
      row.sleeping = rec.sleeping;
      row.skipped = sim.skipped_grain_steps() - skipped0;
      t.rows.push_back(row);
      std::lock_guard lock(print);
      std::printf("  %-4d %-13s %-4d %-10.8f %-7lld %-8lld %-9lld %-9lld %-7lld %-6.2f %-8.4f %-22s %-22s %-5lld %-6.3f %-8.2f %-8d %-8.1f %.3f\n",
                  t.seed, t.criterion.c_str(), n, row.phi, static_cast<long long>(row.pulse),
                  static_cast<long long>(row.sink), static_cast<long long>(row.tail),
                  static_cast<long long>(row.steps()), static_cast<long long>(row.floor),
                  static_cast<double>(row.steps()) / static_cast<double>(row.floor), row.v_star,
                  row.at_sink.text().c_str(), row.last.text().c_str(),
                  static_cast<long long>(row.refreshes),
                  row.wall > 0 ? row.refresh_seconds / row.wall : 0.0, row.wall, row.rattlers,
                  row.sleeping, row.work(t.scene.grains.count) / static_cast<double>(row.steps()));
      std::fflush(stdout);
    }
  } catch (const std::exception& e) {
    t.error = e.what();
    std::lock_guard lock(print);
    std::printf("  %-4d %-13s FAILED: %s\n", t.seed, t.criterion.c_str(), e.what());
    std::fflush(stdout);
  }
}

using taplab::bench::median;
using taplab::bench::Stats;
using taplab::bench::stats;

int usage() {
  std::cerr << "usage: taplab_settling [--grains N] [--side L] [--velocity V] [--taps T] [--seeds S]\n"
               "                       [--first-seed F] [--jobs J] [--criteria strict,jammed,jammedK,energy] [--max-settle S]\n"
               "                       [--beds DIR]\n";
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    int grains = 1600, taps = 10, seeds = 3, first_seed = 1, jobs = 2;
    double side = 10.0, velocity = 0.2, max_settle = 60.0;
    std::string beds_dir;
    std::vector<std::string> criteria = {"strict", "jammed"};
    const std::vector<std::string> args(argv + 1, argv + argc);
    for (std::size_t k = 0; k < args.size(); ++k) {
      const bool has = k + 1 < args.size();
      if (args[k] == "--grains" && has) grains = std::stoi(args[++k]);
      else if (args[k] == "--side" && has) side = std::stod(args[++k]);
      else if (args[k] == "--velocity" && has) velocity = std::stod(args[++k]);
      else if (args[k] == "--taps" && has) taps = std::stoi(args[++k]);
      else if (args[k] == "--seeds" && has) seeds = std::stoi(args[++k]);
      else if (args[k] == "--first-seed" && has) first_seed = std::stoi(args[++k]);
      else if (args[k] == "--jobs" && has) jobs = std::stoi(args[++k]);
      else if (args[k] == "--max-settle" && has) max_settle = std::stod(args[++k]);
      else if (args[k] == "--beds" && has) beds_dir = args[++k];
      else if (args[k] == "--criteria" && has) {
        criteria.clear();
        std::stringstream ss(args[++k]);
        for (std::string item; std::getline(ss, item, ',');) criteria.push_back(item);
      } else return usage();
    }
    if (grains < 10 || taps < 1 || seeds < 1 || first_seed < 1 || jobs < 1 || !(side > 0) || criteria.empty())
      return usage();

    eng::Scene base;  // the paper's scene (the built-in defaults), strict preparation
    base.grains.count = grains;
    base.box.side = side;
    base.protocol.taps = taps;
    base.protocol.fluid_velocity = velocity;
    base.protocol.max_settle_time = max_settle;
    base.protocol.prepare_max_time = std::max(base.protocol.prepare_max_time, max_settle);
    base.protocol.rest_criterion = eng::RestCriterion::strict;
    for (const auto& c : criteria) {
      eng::ProtocolSpec p;
      apply_criterion(c, p);
    }
    const eng::Model md = eng::derive_model(base);

    std::printf("# %d grains, L = %g cm, V = %g cm/s, tau_0 = %g s, dt = %.4g s, %d taps, %d beds, criteria",
                grains, side, velocity, base.protocol.pulse_duration, md.dt, taps, seeds);
    for (const auto& c : criteria) std::printf(" %s", c.c_str());
    std::printf("\n# beds: the dry pour of the scene settled by the strict criterion, one per seed; "
                "every criterion taps the same beds\n");
    std::fflush(stdout);

    std::mutex print;
    const auto t_start = Clock::now();
    std::vector<eng::Checkpoint> beds(static_cast<std::size_t>(seeds));
    std::vector<double> phi0(static_cast<std::size_t>(seeds));
    std::vector<std::string> prep_lines(static_cast<std::size_t>(seeds));
    {
      std::atomic<int> next{0};
      std::string failure;
      auto prep = [&] {
        for (int q; (q = next.fetch_add(1)) < seeds;) {
          const std::string file = beds_dir.empty() ? std::string() :
              beds_dir + "/bed-N" + std::to_string(grains) + "-L" + std::to_string(side) + "-s" +
              std::to_string(first_seed + q) + ".ckpt";
          try {
            if (!file.empty() && std::filesystem::exists(file)) {
              std::ifstream in(file, std::ios::binary);
              std::vector<char> raw((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
              std::vector<std::byte> bytes(raw.size());
              std::transform(raw.begin(), raw.end(), bytes.begin(), [](char c) { return std::byte(c); });
              beds[q] = eng::decode_checkpoint(bytes);
              eng::Scene sc = base;
              sc.seed = static_cast<std::uint64_t>(first_seed + q);
              eng::Realization real(sc, beds[q]);
              phi0[q] = real.simulation().bulk_phi().phi;
              std::lock_guard lock(print);
              prep_lines[q] = "loaded " + std::filesystem::path(file).filename().string();
              continue;
            }
            eng::Scene sc = base;
            sc.seed = static_cast<std::uint64_t>(first_seed + q);
            eng::Realization real(sc, 0);
            const auto t0 = Clock::now();
            const eng::TapRecord rec = real.prepare();
            const double wall = seconds_since(t0);
            phi0[q] = rec.phi;
            beds[q] = eng::make_checkpoint(real, 0);
            if (!file.empty()) {
              std::filesystem::create_directories(beds_dir);
              const auto bytes = eng::encode_checkpoint(beds[q]);
              std::ofstream out(file, std::ios::binary);
              out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
            }
            char line[256];
            std::snprintf(line, sizeof line, "poured: %lld settle steps (%lld after the bulk stopped sinking), %.1f s wall",
                          static_cast<long long>(rec.settle_steps),
                          static_cast<long long>(rec.settle_steps - rec.sink_steps), wall);
            std::lock_guard lock(print);
            prep_lines[q] = line;
          } catch (const std::exception& e) {
            std::lock_guard lock(print);
            if (failure.empty()) failure = "seed " + std::to_string(first_seed + q) + ": " + e.what();
          }
        }
      };
      std::vector<std::thread> pool;
      for (int j = 0; j < jobs; ++j) pool.emplace_back(prep);
      for (auto& t : pool) t.join();
      if (!failure.empty()) throw std::runtime_error("the preparation failed, " + failure);
    }
    for (int q = 0; q < seeds; ++q)
      std::printf("# bed %d: phi %.6f; %s\n", first_seed + q, phi0[q], prep_lines[q].c_str());
    std::printf("# per tap: steps = pulse + sink (until the bulk stopped sinking) + tail (until rest); "
                "floor = pulse + (V - V*) tau_0 / V* / dt; held = grains above the strict speed or "
                "force bound, by contacts (0/1/2/3/4+), when the bulk stopped sinking and at the last "
                "sample of the tail; lf = Phi_l refreshes and their share of the wall time; "
                "rattlers = excused at rest (jammed); asleep = mean sleeping grains per settle step; "
                "work = the share of the steps' grain work done (the rest was skipped asleep)\n");
    std::printf("  %-4s %-13s %-4s %-10s %-7s %-8s %-9s %-9s %-7s %-6s %-8s %-22s %-22s %-5s %-6s %-8s %-8s %-8s %s\n", "bed",
                "crit", "tap", "phi", "pulse", "sink", "tail", "steps", "floor", "x", "V*",
                "held at sink", "held last", "lf", "lf_wall", "wall_s", "rattlers", "asleep", "work");
    std::fflush(stdout);

    std::vector<Task> tasks;
    for (int q = 0; q < seeds; ++q)
      for (const auto& c : criteria) {
        Task t;
        t.seed = first_seed + q;
        t.criterion = c;
        t.scene = base;
        t.scene.seed = static_cast<std::uint64_t>(first_seed + q);
        apply_criterion(c, t.scene.protocol);
        tasks.push_back(std::move(t));
      }
    {
      std::atomic<std::size_t> next{0};
      auto worker = [&] {
        for (std::size_t k; (k = next.fetch_add(1)) < tasks.size();)
          run_task(tasks[k], beds[static_cast<std::size_t>(tasks[k].seed - first_seed)], print);
      };
      std::vector<std::thread> pool;
      for (int j = 0; j < jobs; ++j) pool.emplace_back(worker);
      for (auto& t : pool) t.join();
    }

    std::printf("\nSummary (taps 1..%d of every bed; wall times: one thread, %d realizations side by side)\n",
                taps, jobs);
    std::printf("  %-13s %-10s %-10s %-8s %-10s %-10s %-10s %-10s %-10s %-9s %-9s %-19s %-34s %s\n", "crit", "median",
                "max/median", "floor", "median x", "tap 1", "later", "work", "wall/tap", "lf share", "taps/core-h",
                "compaction", "phi(T) - strict (paired by bed)", "every tap - strict (paired), largest");
    std::map<std::string, std::vector<double>> final_phi;
    std::map<std::pair<int, int>, double> strict_phi;  // (bed, tap) -> phi under strict
    for (const Task& t : tasks)
      if (t.criterion == "strict")
        for (const TapRow& r : t.rows) strict_phi[{t.seed, r.tap}] = r.phi;
    for (const auto& c : criteria) {
      std::vector<double> steps, ratios, floors, first, later, fin(static_cast<std::size_t>(seeds), NAN), comp;
      std::vector<double> work, per_tap;
      double wall = 0, lf = 0, largest = 0;
      int n = 0, failed = 0;
      for (const Task& t : tasks) {
        if (t.criterion != c) continue;
        if (!t.error.empty()) ++failed;
        for (const TapRow& r : t.rows) {
          steps.push_back(static_cast<double>(r.steps()));
          floors.push_back(static_cast<double>(r.floor));
          ratios.push_back(static_cast<double>(r.steps()) / static_cast<double>(r.floor));
          (r.tap == 1 ? first : later).push_back(static_cast<double>(r.steps()));
          work.push_back(r.work(t.scene.grains.count));
          if (const auto it = strict_phi.find({t.seed, r.tap}); it != strict_phi.end() && c != "strict") {
            per_tap.push_back(r.phi - it->second);
            largest = std::max(largest, std::abs(r.phi - it->second));
          }
          wall += r.wall;
          lf += r.refresh_seconds;
          ++n;
        }
        if (t.error.empty() && !t.rows.empty()) {
          fin[static_cast<std::size_t>(t.seed - first_seed)] = t.rows.back().phi;
          comp.push_back(t.rows.back().phi - phi0[static_cast<std::size_t>(t.seed - first_seed)]);
        }
      }
      final_phi[c] = fin;
      const double med = median(steps);
      std::vector<double> dev;
      if (final_phi.count("strict"))
        for (int q = 0; q < seeds; ++q)
          if (!std::isnan(fin[q]) && !std::isnan(final_phi["strict"][q]))
            dev.push_back(fin[q] - final_phi["strict"][q]);
      const Stats d = stats(dev), cs = stats(comp), pt = stats(per_tap);
      char devs[96], comps[64], firsts[32], taps_dev[96];
      std::snprintf(devs, sizeof devs, "%+.2e +- %.1e (%d beds)", d.mean, d.se, d.n);
      std::snprintf(taps_dev, sizeof taps_dev, "%+.2e +- %.1e (%d taps), %.1e", pt.mean, pt.se, pt.n, largest);
      std::snprintf(comps, sizeof comps, "%+.2e +- %.1e", cs.mean, cs.se);
      std::snprintf(firsts, sizeof firsts, "%.0f", median(first));
      std::printf("  %-13s %-10.0f %-10.2f %-8.0f %-10.2f %-10s %-10.0f %-10.0f %-10.3f %-9.3f %-11.0f %-19s %-34s %s%s\n",
                  c.c_str(), med, steps.empty() ? NAN : *std::max_element(steps.begin(), steps.end()) / med,
                  median(floors), median(ratios), firsts, median(later), median(work), n ? wall / n : NAN,
                  wall > 0 ? lf / wall : NAN, n ? 3600.0 / (wall / n) : NAN, comps,
                  c == "strict" ? "(reference)" : devs, c == "strict" ? "" : taps_dev,
                  failed ? "  SOME BEDS FAILED" : "");
    }
    std::printf("  (median, floor, later: steps per tap, medians; tap 1: median over the beds of the "
                "first tap after the pour; work: median steps of the whole pack's work per tap (sleeping "
                "grains skipped); compaction: phi(T) - phi(0), mean +- s.e. over the beds)\n");
    std::printf("# total wall %.0f s\n", seconds_since(t_start));
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "taplab_settling: " << e.what() << '\n';
    return 1;
  }
}
