// taplab_accuracy: what accuracy costs in time. Varies one numerical knob at a time on the same
// scene and seeds, runs the preparation and a few taps of every setting, and reports, per setting,
// Phi after the last tap (mean and standard error over the seeds), its deviation from the finest
// setting of the same knob, the largest overlap, and the steps and wall time per tap.
//
//   taplab_accuracy [--grains N] [--side L] [--taps T] [--seeds S] [--jobs J] [--svg FILE]
//                   [--knobs dt,kn,rest,lf,skin] [--strict]
//
// Defaults: 150 grains on a 4 cm base (the paper's grains, contact law and fluid), 4 taps, 3 seeds,
// 2 jobs (realizations run side by side, each on one thread); the base's rest criterion is the
// energy bound (the paper's; the built-in default is "jammed", see bench_settling.cpp), --strict
// makes it the strict criterion. The knobs and settings:
//   dt    dt / t_c = 1/10, 1/25, 1/50 (default), 1/100, 1/200           finest: 1/200
//   kn    k_n = 2e4, 2e5 (default), 2e6 m g / d (dt stays t_c / 50)      finest: 2e6
//   rest  the base's criterion with KE < 1e-3 .. 1e-7 m g d (default 1e-5), and the other
//         criterion (strict, or the energy bound alone)                  finest: 1e-7
//   lf    Phi_l exact (default) or from centres; exact refreshed every 10, 100, 1000 steps, or as
//         soon as a grain has moved 1e-4, 1e-3 (default), 1e-2 d
//                                                                        finest: exact, every 10
//   skin  0.05, 0.1 (default), 0.3 d: no physics; a listed pair that does not touch adds an exact
//         0 to the sums, so not a bit changes either: a check, and its cost   reference: 0.05
// Every seed's pack is prepared once with the default scene; every setting then taps that same
// pack, and deviations are paired by seed. The default scene is run once and shared by the knobs. Wall times are per tap of one
// realization on one thread (the preparation excluded); with J > 1 jobs they run side by side.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <iostream>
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
#include "server/figures/svg.hpp"

namespace eng = taplab::engine;
namespace svg = taplab::server::svg;

namespace {

struct Setting {
  std::string knob;    // "dt", "kn", ...
  std::string label;   // "dt = t_c/50"
  std::string key;     // identifies the scene: settings with equal keys share their runs
  bool is_default = false;
  bool finest = false;
  std::function<void(eng::Scene&)> apply;
};

std::string fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

std::vector<Setting> settings_for(const std::vector<std::string>& knobs, const eng::Scene& base) {
  std::vector<Setting> out;
  const double mgd = base.grains.mass * base.gravity.acceleration / base.grains.diameter;
  auto want = [&](const std::string& k) {
    return std::find(knobs.begin(), knobs.end(), k) != knobs.end();
  };
  const std::string def = "default";
  if (want("dt"))
    for (int inv : {10, 25, 50, 100, 200}) {
      const bool d = inv == 50;
      out.push_back({"dt", "dt = t_c/" + std::to_string(inv), d ? def : "dt" + std::to_string(inv),
                     d, inv == 200, [inv](eng::Scene& s) { s.integrator.dt_fraction = 1.0 / inv; }});
    }
  if (want("kn"))
    for (double k : {2e4, 2e5, 2e6}) {
      const bool d = k == 2e5;
      out.push_back({"kn", "k_n = " + fmt("%.0e", k) + " m g/d", d ? def : "kn" + fmt("%.0e", k),
                     d, k == 2e6,
                     [k, mgd](eng::Scene& s) { s.contact.normal_stiffness = k * mgd; }});
    }
  if (want("rest")) {
    // The energy bound, alone (the paper's reading) or within the strict criterion (also the
    // largest speed and unbalanced force), whichever the base scene uses.
    const eng::RestCriterion crit = base.protocol.rest_criterion;
    const std::string name = crit == eng::RestCriterion::strict ? "strict, KE < " : "KE < ";
    for (double e : {1e-3, 1e-4, 1e-5, 1e-6, 1e-7}) {
      const bool d = e == 1e-5;
      out.push_back({"rest", name + fmt("%.0e", e) + " m g d", d ? def : "rest" + fmt("%.0e", e),
                     d, e == 1e-7, [e, crit](eng::Scene& s) {
                       s.protocol.rest_criterion = crit;
                       s.protocol.rest_energy = e;
                     }});
    }
    if (crit == eng::RestCriterion::strict)
      out.push_back({"rest", "energy only, KE < 1e-5 (paper)", "energy", false, false,
                     [](eng::Scene& s) { s.protocol.rest_criterion = eng::RestCriterion::energy; }});
    else
      out.push_back({"rest", "strict (KE < 1e-5, speed, force)", "strict", false, false,
                     [](eng::Scene& s) { s.protocol.rest_criterion = eng::RestCriterion::strict; }});
  }
  if (want("lf")) {
    // On a fixed schedule (refresh_distance 0: every N steps) ...
    for (int every : {10, 100, 1000}) {
      out.push_back({"lf", "Phi_l exact, every " + std::to_string(every) + " steps",
                     "lf" + std::to_string(every), false, every == 10, [every](eng::Scene& s) {
                       s.fluid.local_fraction = eng::LocalFraction::exact;
                       s.fluid.refresh_steps = every;
                       s.fluid.refresh_distance = 0.0;
                     }});
    }
    // ... or by motion: as soon as a grain has moved this far since the last time (and after
    // the default's 10^4 steps at the latest).
    const double moved_default = eng::FluidSpec{}.refresh_distance;
    for (double moved : {1e-4, 1e-3, 1e-2}) {
      const bool d = moved == moved_default;
      out.push_back({"lf", "Phi_l exact, a grain moved " + fmt("%.0e", moved) + " d",
                     d ? def : "lfd" + fmt("%.0e", moved), d, false, [moved](eng::Scene& s) {
                       s.fluid.local_fraction = eng::LocalFraction::exact;
                       s.fluid.refresh_distance = moved;
                     }});
    }
    out.push_back({"lf", "Phi_l from centres, default refresh", "centres", false, false,
                   [](eng::Scene& s) { s.fluid.local_fraction = eng::LocalFraction::centres; }});
  }
  if (want("skin"))
    for (double sk : {0.05, 0.1, 0.3}) {
      const bool d = sk == 0.1;
      out.push_back({"skin", "skin = " + fmt("%.2g", sk) + " d", d ? def : "skin" + fmt("%.2g", sk),
                     d, sk == 0.05, [sk](eng::Scene& s) { s.integrator.skin = sk; }});
    }
  return out;
}

struct RunResult {
  double phi = 0;           // after the last tap
  double max_overlap = 0;   // / d, over the preparation and all taps
  double tap_wall = 0;      // [s] summed over the taps
  double tap_steps = 0;     // summed over the taps
  std::string error;        // non-empty: the run failed (what the engine said)
};

// The taps of one setting from a prepared pack (the checkpoint of the default scene's preparation
// for this seed): every setting starts from the same grains, so the differences between settings
// are the settings' own, not those of different random packs.
RunResult run_one(const eng::Scene& scene, const eng::Checkpoint& prepared) {
  RunResult r;
  try {
    eng::Realization real(scene, prepared);
    for (int n = 1; n <= scene.protocol.taps; ++n) {
      const auto t0 = std::chrono::steady_clock::now();
      const eng::TapRecord rec = real.tap(n);
      r.tap_wall += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      r.tap_steps += static_cast<double>(rec.pulse_steps + rec.settle_steps);
      r.max_overlap = std::max(r.max_overlap, rec.max_overlap);
      r.phi = rec.phi;
    }
  } catch (const std::exception& e) {
    r.error = e.what();
  }
  return r;
}

using taplab::bench::Stats;
using taplab::bench::stats;

int usage() {
  std::cerr << "usage: taplab_accuracy [--grains N] [--side L] [--taps T] [--seeds S] [--jobs J]\n"
               "                       [--svg FILE] [--knobs dt,kn,rest,lf,skin] [--strict]\n";
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    int grains = 150, taps = 4, seeds = 3, jobs = 2;
    double side = 4.0;
    bool strict = false;
    std::string svg_file;
    std::vector<std::string> knobs = {"dt", "kn", "rest", "lf", "skin"};
    const std::vector<std::string> args(argv + 1, argv + argc);
    for (std::size_t k = 0; k < args.size(); ++k) {
      const bool has = k + 1 < args.size();
      if (args[k] == "--grains" && has) grains = std::stoi(args[++k]);
      else if (args[k] == "--side" && has) side = std::stod(args[++k]);
      else if (args[k] == "--taps" && has) taps = std::stoi(args[++k]);
      else if (args[k] == "--seeds" && has) seeds = std::stoi(args[++k]);
      else if (args[k] == "--jobs" && has) jobs = std::stoi(args[++k]);
      else if (args[k] == "--svg" && has) svg_file = args[++k];
      else if (args[k] == "--strict") strict = true;
      else if (args[k] == "--knobs" && has) {
        knobs.clear();
        std::stringstream ss(args[++k]);
        for (std::string item; std::getline(ss, item, ',');) knobs.push_back(item);
      } else return usage();
    }
    if (grains < 10 || taps < 1 || seeds < 1 || jobs < 1 || !(side > 0)) return usage();

    eng::Scene base;
    base.grains.count = grains;
    base.box.side = side;
    base.protocol.taps = taps;
    // The base criterion is named, not the built-in default (jammed since 2026-12-21), so that the
    // committed sweeps reproduce: the energy bound, or strict.
    base.protocol.rest_criterion = strict ? eng::RestCriterion::strict : eng::RestCriterion::energy;
    const std::vector<Setting> settings = settings_for(knobs, base);
    if (settings.empty()) return usage();

    // Distinct scenes x seeds, run by `jobs` threads.
    std::map<std::string, const Setting*> scenes;
    for (const auto& s : settings) scenes.emplace(s.key, &s);
    struct Task {
      std::string key;
      int seed;
      eng::Scene scene;
      RunResult result;
    };
    std::vector<Task> tasks;
    for (const auto& [key, s] : scenes)
      for (int seed = 1; seed <= seeds; ++seed) {
        eng::Scene sc = base;
        sc.seed = static_cast<std::uint64_t>(seed);
        s->apply(sc);
        tasks.push_back({key, seed, sc, {}});
      }
    std::mutex print;
    const auto t_start = std::chrono::steady_clock::now();
    // The preparation of every seed, with the default scene, once.
    std::vector<eng::Checkpoint> prepared(static_cast<std::size_t>(seeds));
    std::vector<double> phi0(static_cast<std::size_t>(seeds));
    std::string prep_error;
    {
      std::atomic<int> next_seed{0};
      auto prep = [&] {
        for (int q; (q = next_seed.fetch_add(1)) < seeds;) {
          eng::Scene sc = base;
          sc.seed = static_cast<std::uint64_t>(q + 1);
          try {
            eng::Realization real(sc, 0);
            phi0[q] = real.prepare().phi;
            prepared[q] = eng::make_checkpoint(real, 0);
          } catch (const std::exception& e) {
            std::lock_guard lock(print);
            if (prep_error.empty()) prep_error = "seed " + std::to_string(q + 1) + ": " + e.what();
            continue;
          }
          std::lock_guard lock(print);
          std::fprintf(stderr, "  prepared seed %d: phi %.6f\n", q + 1, phi0[q]);
        }
      };
      std::vector<std::thread> pool;
      for (int j = 0; j < jobs; ++j) pool.emplace_back(prep);
      for (auto& t : pool) t.join();
    }
    if (!prep_error.empty())
      throw std::runtime_error("the preparation of the default scene failed, " + prep_error);
    std::atomic<std::size_t> next{0};
    auto worker = [&] {
      for (std::size_t k; (k = next.fetch_add(1)) < tasks.size();) {
        tasks[k].result = run_one(tasks[k].scene, prepared[tasks[k].seed - 1]);
        std::lock_guard lock(print);
        const auto& r = tasks[k].result;
        std::fprintf(stderr, "  [%zu/%zu] %-10s seed %d: phi %.6f, %.3g s per tap%s%s\n", k + 1,
                     tasks.size(), tasks[k].key.c_str(), tasks[k].seed, r.phi, r.tap_wall / taps,
                     r.error.empty() ? "" : "  FAILED: ", r.error.c_str());
      }
    };
    std::vector<std::thread> pool;
    for (int j = 0; j < jobs; ++j) pool.emplace_back(worker);
    for (auto& t : pool) t.join();
    const double total =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();

    struct Row {
      const Setting* s;
      Stats phi;
      double max_overlap = 0, wall_per_tap = 0, steps_per_tap = 0;
      int failed = 0;
      std::vector<double> phis;       // per seed; NaN for a failed run
    };
    std::vector<Row> rows;
    for (const auto& s : settings) {
      Row row{&s, {}, 0, 0, 0, 0, std::vector<double>(static_cast<std::size_t>(seeds), NAN)};
      double wall = 0, steps = 0;
      int ok = 0;
      std::vector<double> good;
      for (const auto& t : tasks) {
        if (t.key != s.key) continue;
        if (!t.result.error.empty()) { ++row.failed; continue; }
        row.phis[t.seed - 1] = t.result.phi;
        good.push_back(t.result.phi);
        row.max_overlap = std::max(row.max_overlap, t.result.max_overlap);
        wall += t.result.tap_wall;
        steps += t.result.tap_steps;
        ++ok;
      }
      row.phi = stats(good);
      if (ok > 0) {
        row.wall_per_tap = wall / (ok * taps);
        row.steps_per_tap = steps / (ok * taps);
      }
      rows.push_back(row);
    }
    Stats compaction;
    {
      std::vector<double> d;
      for (const Row& row : rows)
        if (row.s->is_default)
          for (int q = 0; q < seeds; ++q)
            if (!std::isnan(row.phis[q])) d.push_back(row.phis[q] - phi0[q]);
      compaction = stats(d);
    }

    std::printf("taplab accuracy/cost sweep: %d grains, L = %g cm, %d taps, %d seeds (Phi after tap %d),"
                " %d jobs, %.0f s wall in all; base rest criterion: %s\n",
                grains, side, taps, seeds, taps, jobs, total, strict ? "strict" : "energy (default)");
    std::printf("  every setting taps the same prepared packs (the default scene's preparation, one per"
                " seed): mean Phi after preparation %.6f;\n  the default's compaction in %d taps"
                " %+.2e +- %.1e\n",
                stats(phi0).mean, taps, compaction.mean, compaction.se);
    std::printf("  dev = Phi - Phi of the knob's finest setting, paired by seed (mean +- standard"
                " error); wall and steps per tap of one realization on one thread\n\n");
    std::printf("  %-5s %-36s %-22s %-24s %-11s %-11s %-9s\n", "knob", "setting", "Phi (mean +- se)",
                "dev from finest", "max ovl/d", "steps/tap", "wall/tap");
    std::map<std::string, std::vector<svg::Series>> by_knob;
    svg::Plot plot;
    plot.title = "|Phi - Phi(finest)| after " + std::to_string(taps) + " taps vs wall time per tap";
    plot.x = {"wall time per tap", "s", true, std::nullopt};
    plot.y = {"|Phi - Phi(finest setting)|", "", true, std::nullopt};
    std::map<std::string, int> series_of;
    for (const Row& row : rows) {
      const Row* finest = nullptr;
      for (const Row& f : rows)
        if (f.s->knob == row.s->knob && f.s->finest) finest = &f;
      std::string dev = "-";
      double dev_v = 0, dev_e = 0;
      if (finest && finest != &row) {
        // Paired over the seeds: the same prepared pack under both settings.
        std::vector<double> diff;
        for (int q = 0; q < seeds; ++q)
          if (!std::isnan(row.phis[q]) && !std::isnan(finest->phis[q]))
            diff.push_back(row.phis[q] - finest->phis[q]);
        if (!diff.empty()) {
          const Stats d = stats(diff);
          dev_v = d.mean;
          dev_e = d.se;
          dev = fmt("%+.2e", dev_v) + " +- " + fmt("%.1e", dev_e);
        }
      } else if (finest == &row) {
        dev = "(finest)";
      }
      std::string phi = row.failed == seeds ? "failed"
                                         : fmt("%.6f", row.phi.mean) + " +- " + fmt("%.6f", row.phi.se);
      std::string label = row.s->label + (row.s->is_default ? " *" : "");
      std::printf("  %-5s %-36s %-22s %-24s %-11.2e %-11.0f %-9.3g%s\n", row.s->knob.c_str(),
                  label.c_str(), phi.c_str(), dev.c_str(), row.max_overlap, row.steps_per_tap,
                  row.wall_per_tap,
                  row.failed ? (" (" + std::to_string(row.failed) + " failed)").c_str() : "");
      if (finest && finest != &row && dev != "-") {
        if (!series_of.count(row.s->knob)) {
          series_of[row.s->knob] = static_cast<int>(plot.series.size());
          svg::Series s;
          s.label = row.s->knob;
          s.style = svg::Series::points;
          plot.series.push_back(s);
        }
        svg::Series& s = plot.series[series_of[row.s->knob]];
        s.x.push_back(row.wall_per_tap);
        s.y.push_back(std::abs(dev_v));
        s.y_err.push_back(dev_e);
      }
    }
    std::printf("\n  * the default setting (one run, shared by every knob)\n");
    if (!svg_file.empty()) {
      plot.notes.push_back(std::to_string(grains) + " grains, L = " + fmt("%g", side) + " cm, " +
                           std::to_string(seeds) + " seeds; error bars: standard errors of the paired differences. "
                           "The finest setting of each knob is the reference and is not drawn.");
      plot.notes.push_back("skin changes no physics; a listed pair that does not touch adds an exact 0, so"
                           " the skin changes no bit either (its deviations are 0, not drawn).");
      std::ofstream out(svg_file);
      out << svg::render(plot);
      if (!out) throw std::runtime_error("cannot write " + svg_file);
    }
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "taplab_accuracy: " << e.what() << '\n';
    return 1;
  }
}
