// taplab_bench_store: what storing a tap costs next to the tap itself, on the 1600-grain bed.
//
//   taplab_bench_store [--taps N] [--measured-taps K] [--strict-tap] [--db FILE]
//
// 1. The tap: the default scene (`{}`, the paper's: 1600 grains, L = 10 cm, rough floor, drag
//    with the exact local fraction, energy rest criterion), realization 0 of seed 1, is prepared
//    (the dry pour) and tapped K times (default 3); the wall time of each tap is the engine's own
//    TapRecord::wall_seconds (pulse plus settling to rest). --strict-tap also taps once with the
//    stricter rest criterion of scenes/paper.json from the same prepared bed.
// 2. The store: what a worker does after a tap (server/jobs/worker_pool.cpp, WorkerPool::run_task's
//    `record`), with the real store on a file (WAL, synchronous=NORMAL, as the daemon opens it):
//    copy the mobile positions, encode a checkpoint when due (every 5 taps, the daemon's default),
//    then Store::append_task_tap (record + positions + observables + checkpoint, one transaction)
//    and Store::add_cost. Computing the observables is not storage and is done once, before; their
//    storing is timed. The positions are those of the tapped bed (the same bytes every tap: the
//    cost does not depend on their values). Two jobs of N taps each (default 200):
//      default   the default scene's taps: record + positions, a checkpoint every 5 taps
//      observed  the same with every per-tap observable at its default schedule (voronoi, forces,
//                heterogeneity, correlations every 10 taps, gr every 50, displacements every tap)
//    For each: the median cost of a tap by kind, the mean over all N taps (what a realization pays
//    per tap, checkpoints and observables amortised), the largest, and the mean as a fraction of
//    the median measured tap.
// 3. Both jobs are stored twice, in fresh files: as the daemon does it (the writer's connection
//    checkpoints the WAL only past kDaemonWalAutocheckpointPages, and a thread with a connection of
//    its own runs PASSIVE WAL checkpoints all along, as often as it can: more often than the
//    daemon's once a second, so its I/O meets the writer's commits at least as often), and with
//    SQLite's default (the commit that takes the log past 1000 pages copies it, fsyncs included).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <atomic>
#include <map>
#include <thread>
#include <stdexcept>
#include <string>
#include <vector>

#include "bench/bench_util.hpp"
#include "api/scene_json.hpp"
#include "engine/checkpoint.hpp"
#include "engine/protocol.hpp"
#include "engine/scene.hpp"
#include "server/jobs/observe.hpp"
#include "server/jobs/worker_pool.hpp"
#include "store/codec.hpp"
#include "store/sqlite/sqlite_store.hpp"

namespace eng = taplab::engine;
namespace store = taplab::store;
namespace server = taplab::server;
using eng::Vec3;

namespace {

using taplab::bench::Clock;
using taplab::bench::median;
using taplab::bench::seconds_since;

constexpr int kCheckpointEvery = 5;     // WorkerOptions::checkpoint_every
constexpr double kLeaseSeconds = 30.0;  // WorkerOptions::lease_seconds

// Every per-tap observable at its default schedule (engine/scene.hpp).
eng::ObserveSpec all_observables() {
  eng::ObserveSpec o;
  o.voronoi.emplace();
  o.gr.emplace();
  o.forces.emplace();
  o.displacements.emplace();
  o.heterogeneity.emplace();
  o.correlations.emplace();
  return o;
}

struct TapCost {
  int tap = 0;
  bool checkpoint = false;
  std::size_t observables = 0;
  std::size_t position_bytes = 0, checkpoint_bytes = 0, observable_bytes = 0;
  double seconds = 0;       // everything below
  double positions = 0;     // Realization::mobile_positions()
  double encode = 0;        // make_checkpoint + encode_checkpoint
  double append = 0;        // Store::append_task_tap
  double add_cost = 0;      // Store::add_cost
};

struct JobResult {
  std::string name;
  std::vector<TapCost> taps;
};

// One job of `taps` taps stored as a worker stores them. `observed` gives, per tap, the
// observables to store with it (already computed).
JobResult store_job(store::Store& db, const std::string& name, const eng::Scene& scene,
                    eng::Realization& real, const eng::TapRecord& tapped, int taps,
                    const std::function<std::vector<store::ObservableInput>(int)>& observed) {
  store::NewJob nj;
  nj.scene_given = "{}";
  nj.scene_resolved = taplab::api::scene_to_json(scene).dump();
  nj.seed = scene.seed;
  nj.realizations = 1;
  nj.taps = taps;
  nj.grains = scene.grains.count;
  const std::int64_t job = db.create_job(nj);
  const std::string worker = "bench/" + name + "/0";
  const auto claim = db.claim_task(worker, kLeaseSeconds);
  if (!claim || claim->job != job) throw std::runtime_error("could not claim the bench job");
  db.put_floor(job, 0, real.floor());

  JobResult out;
  out.name = name;
  const std::int64_t steps = tapped.pulse_steps + tapped.settle_steps;
  for (int n = 1; n <= taps; ++n) {
    eng::TapRecord rec = tapped;
    rec.realization = 0;
    rec.tap = n;
    const bool last = n == taps;
    TapCost c;
    c.tap = n;
    c.checkpoint = !last && n % kCheckpointEvery == 0;
    const std::vector<store::ObservableInput> obs = observed(n);
    c.observables = obs.size();
    for (const auto& o : obs) c.observable_bytes += o.json.size() + 8 * o.per_grain.size();

    const auto t0 = Clock::now();
    const std::vector<Vec3> mobile = real.mobile_positions();
    const auto t1 = Clock::now();
    std::vector<std::byte> ck;
    if (c.checkpoint) ck = eng::encode_checkpoint(eng::make_checkpoint(real, n));
    const auto t2 = Clock::now();
    db.append_task_tap(job, rec, mobile, worker, kLeaseSeconds, ck, obs);
    const auto t3 = Clock::now();
    db.add_cost(job, steps, steps * scene.grains.count, rec.wall_seconds);
    const auto t4 = Clock::now();
    auto dt = [](Clock::time_point a, Clock::time_point b) {
      return std::chrono::duration<double>(b - a).count();
    };
    c.positions = dt(t0, t1);
    c.encode = dt(t1, t2);
    c.append = dt(t2, t3);
    c.add_cost = dt(t3, t4);
    c.seconds = dt(t0, t4);
    c.checkpoint_bytes = ck.size();
    c.position_bytes = 24 * mobile.size();
    out.taps.push_back(c);
  }
  db.finish_task(job, 0, worker, "done", std::nullopt);
  return out;
}

struct TapTime {
  std::string name;
  double seconds;
};

void report(const JobResult& r, const std::vector<TapTime>& tap_times) {
  std::map<std::string, std::vector<const TapCost*>> kinds;
  for (const auto& c : r.taps) {
    std::string kind = c.checkpoint ? "checkpoint" : "record";
    if (c.observables) kind += " + " + std::to_string(c.observables) + " observables";
    kinds[kind].push_back(&c);
  }
  std::printf("  job '%s': %zu taps\n", r.name.c_str(), r.taps.size());
  std::printf("    %-30s %5s %10s %10s %10s | mean of: %9s %9s %9s %9s %10s\n", "kind of tap",
              "taps", "median ms", "mean ms", "max ms", "positions", "encode", "append",
              "add_cost", "bytes");
  for (const auto& [kind, list] : kinds) {
    std::vector<double> s;
    double worst = 0, pos = 0, enc = 0, app = 0, add = 0;
    std::size_t bytes = 0;
    for (const TapCost* c : list) {
      s.push_back(c->seconds);
      pos += c->positions;
      enc += c->encode;
      app += c->append;
      add += c->add_cost;
      worst = std::max(worst, c->seconds);
      bytes = std::max(bytes, c->position_bytes + c->checkpoint_bytes + c->observable_bytes);
    }
    const double m = 1e3 / list.size();
    std::printf("    %-30s %5zu %10.3f %10.3f %10.3f | %17.3f %9.3f %9.3f %9.3f %10zu\n",
                kind.c_str(), list.size(), 1e3 * median(s), m * (pos + enc + app + add),
                1e3 * worst, m * pos, m * enc, m * app, m * add, bytes);
  }
  double sum = 0, worst = 0;
  for (const auto& c : r.taps) {
    sum += c.seconds;
    worst = std::max(worst, c.seconds);
  }
  const double mean = sum / r.taps.size();
  for (const auto& t : tap_times)
    std::printf("    against the %s tap (%.3f s): mean per tap %.3f ms = %.4f %%, largest %.3f ms = "
                "%.4f %%  (goal: mean < 1 %%, %s)\n",
                t.name.c_str(), t.seconds, 1e3 * mean, 100 * mean / t.seconds, 1e3 * worst,
                100 * worst / t.seconds, mean / t.seconds < 0.01 ? "met" : "NOT met");
}

int usage() {
  std::fprintf(stderr,
               "usage: taplab_bench_store [--taps N] [--measured-taps K] [--strict-tap] "
               "[--db FILE]\n");
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  int taps = 200, measured = 3;
  bool strict_tap = false;
  std::string db_path = "bench-store.db";
  for (int k = 1; k < argc; ++k) {
    const std::string a = argv[k];
    if (a == "--taps" && k + 1 < argc) taps = std::atoi(argv[++k]);
    else if (a == "--measured-taps" && k + 1 < argc) measured = std::atoi(argv[++k]);
    else if (a == "--strict-tap") strict_tap = true;
    else if (a == "--db" && k + 1 < argc) db_path = argv[++k];
    else return usage();
  }
  if (taps < kCheckpointEvery || measured < 1) return usage();
  try {
    // ---- 1. the tap
    eng::Scene scene;  // `{}`: the paper's scene with every default
    std::printf("The tap: the default scene (1600 grains, L = %g cm, rest: energy < %g m g d per "
                "grain), seed %llu, realization 0\n",
                scene.box.side, scene.protocol.rest_energy,
                static_cast<unsigned long long>(scene.seed));
    eng::Realization real(scene, 0);
    const eng::TapRecord prepared = real.prepare();
    std::printf("  prepared (dry pour): %.1f s wall, phi %.4f\n", prepared.wall_seconds,
                prepared.phi);
    std::fflush(stdout);
    std::vector<Vec3> before_last, after_last = real.mobile_positions();  // around the last tap
    const eng::Simulation& sim = real.simulation();
    std::vector<double> walls;
    eng::TapRecord last;
    for (int n = 1; n <= measured; ++n) {
      last = real.tap(n);
      walls.push_back(last.wall_seconds);
      std::printf("  tap %d: %.3f s wall, %lld pulse + %lld settle steps, phi %.4f\n", n,
                  last.wall_seconds, static_cast<long long>(last.pulse_steps),
                  static_cast<long long>(last.settle_steps), last.phi);
      std::fflush(stdout);
      before_last = after_last;
      after_last = real.mobile_positions();
    }
    const double tap_seconds = median(walls);
    std::printf("  median tap wall time: %.3f s\n", tap_seconds);
    std::vector<TapTime> tap_times{{"default-scene (median)", tap_seconds}};
    if (strict_tap) {
      // scenes/paper.json: the strict rest criterion, from a bed prepared the same way.
      eng::Scene paper = scene;
      paper.protocol.rest_criterion = eng::RestCriterion::strict;
      eng::Realization strict_real(paper, 0);
      strict_real.prepare();
      // A tap that does not come to rest within the scene's max_settle_time fails (as a job's
      // would); the store's costs are measured all the same, against the default-scene tap.
      const auto t0 = Clock::now();
      try {
        const eng::TapRecord t = strict_real.tap(1);
        std::printf("  strict rest (scenes/paper.json), tap 1: %.3f s wall, %lld pulse + %lld settle "
                    "steps, phi %.4f\n",
                    t.wall_seconds, static_cast<long long>(t.pulse_steps),
                    static_cast<long long>(t.settle_steps), t.phi);
        tap_times.push_back({"strict-rest", t.wall_seconds});
      } catch (const eng::SimulationError& e) {
        std::printf("  strict rest (scenes/paper.json), tap 1: FAILED after %.1f s wall: %s\n",
                    seconds_since(t0), e.what());
      }
    }
    std::printf("\n");

    // ---- 2. the store, 3. in both ways of checkpointing the WAL
    namespace fs = std::filesystem;
    for (const bool daemon_way : {true, false}) {
      for (const char* suffix : {"", "-wal", "-shm"}) fs::remove(db_path + suffix);
      store::SqliteStore db(db_path);
      std::printf("The store: %s (journal %s, schema %d), %d taps per job, checkpoint every %d taps\n",
                  db_path.c_str(), db.journal_mode().c_str(), db.schema_version(), taps,
                  kCheckpointEvery);
      std::atomic<bool> stored{false};
      int wal_checkpoints = 0;
      double wal_seconds = 0;
      std::thread wal_thread;
      struct Joiner {  // an exception below must not leave the thread running (std::terminate)
        std::atomic<bool>& stop;
        std::thread& t;
        ~Joiner() {
          stop = true;
          if (t.joinable()) t.join();
        }
      } joiner{stored, wal_thread};
      if (daemon_way) {
        db.set_wal_autocheckpoint(server::kDaemonWalAutocheckpointPages);
        std::printf("  WAL: as the daemon (the writer checkpoints only past %d pages; a thread of its "
                    "own checkpoints all along)\n",
                    server::kDaemonWalAutocheckpointPages);
        wal_thread = std::thread([&] {
          store::SqliteStore ck(db_path);
          for (;;) {
            const bool last = stored.load();
            const auto t0 = Clock::now();
            const store::SqliteStore::WalCheckpoint c = ck.checkpoint_wal();
            if (!c.busy && c.log_frames > 0) {
              ++wal_checkpoints;
              wal_seconds += seconds_since(t0);
            }
            if (last) break;
            std::this_thread::sleep_for(std::chrono::milliseconds(2));
          }
        });
      } else {
        std::printf("  WAL: SQLite's default (the commit past 1000 pages checkpoints)\n");
      }

      eng::Scene observed_scene = scene;
      observed_scene.observe = all_observables();
      // The observables of a tap depend on its number only through which are due: compute each
      // set once, on the resting bed (positions after the last two measured taps).
      std::map<std::vector<std::string>, std::vector<store::ObservableInput>> computed;
      double compute_seconds = 0;
      auto observables_for = [&](int n) -> std::vector<store::ObservableInput> {
        const std::vector<std::string> due = server::observables_due(observed_scene, n);
        auto it = computed.find(due);
        if (it == computed.end()) {
          const auto t0 = Clock::now();
          const server::TapObservables obs = server::compute_observables(
              observed_scene, n, sim.state().x, sim.state().n_mobile, before_last, sim.model(),
              {});
          compute_seconds += seconds_since(t0);
          it = computed.emplace(due, server::to_store(obs)).first;
        }
        return it->second;
      };

      const JobResult plain = store_job(db, "default", scene, real, last, taps,
                                        [](int) { return std::vector<store::ObservableInput>{}; });
      const JobResult observed =
          store_job(db, "observed", observed_scene, real, last, taps, observables_for);
      stored = true;
      if (wal_thread.joinable()) {
        wal_thread.join();
        std::printf("  (the checkpoint thread: %d WAL checkpoints, %.3f s in all)\n", wal_checkpoints,
                    wal_seconds);
      }
      std::printf("  (computing the observables, not counted: %.3f s for %zu distinct sets)\n",
                  compute_seconds, computed.size());
      std::printf("  file size after both jobs: %.1f MB (+ WAL %.1f MB)\n\n",
                  fs::file_size(db_path) / 1e6,
                  fs::exists(db_path + "-wal") ? fs::file_size(db_path + "-wal") / 1e6 : 0.0);
      std::printf("Cost of storing a tap (ms; positions = copying them out of the engine, encode = "
                  "the checkpoint,\nappend = Store::append_task_tap, one transaction; bytes = "
                  "positions + checkpoint + observables)\n");
      report(plain, tap_times);
      report(observed, tap_times);
      std::printf("\n");
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "taplab_bench_store: %s\n", e.what());
    return 1;
  }
  return 0;
}
