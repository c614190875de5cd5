#include "server/jobs/run_job.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <mutex>
#include <sstream>
#include <thread>

#include <unistd.h>

#include <nlohmann/json.hpp>

#include "api/scene_json.hpp"
#include "engine/protocol.hpp"
#include "engine/xyz.hpp"
#include "server/jobs/cost.hpp"
#include "server/jobs/stored_pack.hpp"
#include "server/jobs/tap_runner.hpp"
#include "store/store.hpp"

namespace taplab::server {

namespace {

using Clock = std::chrono::steady_clock;
using nlohmann::json;

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string format_duration(double s) {
  char buf[32];
  if (s < 120) std::snprintf(buf, sizeof buf, "%.1f s", s);
  else if (s < 7200) std::snprintf(buf, sizeof buf, "%.1f min", s / 60);
  else std::snprintf(buf, sizeof buf, "%.1f h", s / 3600);
  return buf;
}

void print_errors(const api::SceneErrors& e, const std::string& path) {
  for (const auto& fe : e.errors)
    std::cerr << path << ": " << (fe.pointer.empty() ? "/" : fe.pointer) << ": " << fe.message
              << '\n';
}

void print_plan(std::int64_t job, const std::string& db, const engine::Scene& scene,
                const engine::Model& md, int taps, const json& prediction) {
  std::cerr << "job " << job << " in " << db << ": " << scene.grains.count << " grains, "
            << scene.realizations << " realization(s), " << taps << " tap(s); dt = " << md.dt
            << " s (t_c / " << 1.0 / scene.integrator.dt_fraction << "), e against the floor "
            << md.restitution_frozen << '\n';
  if (prediction["wall_seconds_per_tap"].is_number())
    std::cerr << "job " << job << ": predicted " << prediction["steps_per_tap"].get<std::int64_t>()
              << " steps and " << format_duration(prediction["wall_seconds_per_tap"].get<double>())
              << " per tap, " << format_duration(prediction["elapsed_seconds"].get<double>())
              << " in all (settling: " << prediction["settle_basis"]["kind"].get<std::string>()
              << ", throughput: " << prediction["throughput_basis"]["kind"].get<std::string>()
              << ")\n";
}

// One progress line per record, the observables that threw, and a warning for large overlaps.
void print_tap(std::int64_t job, int r, int taps, const TapResult& t, double eta) {
  const engine::TapRecord& rec = t.record;
  char line[320];
  std::snprintf(line, sizeof line,
                "[job %lld r%d] %s %d/%d  phi=%.5f  settle %.4f s (%lld steps)  "
                "overlap %.2e d  wall %.2f s  ETA %s\n",
                static_cast<long long>(job), r, rec.tap == 0 ? "prepared" : "tap", rec.tap, taps,
                rec.phi, rec.settle_time, static_cast<long long>(rec.settle_steps),
                rec.max_overlap, rec.wall_seconds, format_duration(eta).c_str());
  std::cerr << line;
  for (const std::string& e : t.observable_errors)
    std::cerr << "[job " << job << " r" << r << "] tap " << rec.tap << ": " << e << '\n';
  // Linear contacts are only meaningful for small overlaps (PHYSICS.md §2).
  if (rec.max_overlap > 0.02)
    std::cerr << "[job " << job << " r" << r << "] warning: largest overlap " << rec.max_overlap
              << " d exceeds 2% of d; raise contact.normal_stiffness or lower the impact speeds\n";
}

// What taplab run prints on stdout when the job is done.
json summary_json(std::int64_t job, const std::string& db,
                  const std::vector<std::vector<double>>& phis, const engine::Realization* first,
                  std::int64_t total_steps, std::int64_t total_particle_steps, double wall) {
  json summary;
  summary["job"] = job;
  summary["status"] = "done";
  summary["db"] = db;
  json reals = json::array();
  for (int r = 0; r < static_cast<int>(phis.size()); ++r) reals.push_back({{"realization", r}, {"phi", phis[r]}});
  summary["realizations"] = reals;
  if (first) {
    const auto phi = first->simulation().bulk_phi();
    summary["slab"] = {phi.slab_lo, phi.slab_hi};
  }
  summary["cost"] = {{"steps", total_steps},
                     {"particle_steps", total_particle_steps},
                     {"wall_seconds", wall},
                     {"particle_steps_per_second", wall > 0 ? total_particle_steps / wall : 0.0}};
  return summary;
}

}  // namespace

int validate_command(const std::string& scene_path) {
  try {
    const engine::Scene scene = api::parse_scene(read_file(scene_path));
    const engine::Model md = engine::derive_model(scene);
    std::cerr << scene_path << ": valid (" << scene.grains.count << " grains, dt = " << md.dt
              << " s = t_c * " << scene.integrator.dt_fraction << ")\n";
    return 0;
  } catch (const api::SceneErrors& e) {
    print_errors(e, scene_path);
    std::cerr << scene_path << ": " << e.errors.size() << " problem"
              << (e.errors.size() == 1 ? "" : "s") << '\n';
    return 2;
  } catch (const std::exception& e) {
    std::cerr << scene_path << ": " << e.what() << '\n';
    return 2;
  }
}

int run_command(const std::string& scene_path, const RunOptions& opt) {
  std::string text;
  engine::Scene scene;
  try {
    text = read_file(scene_path);
    scene = api::parse_scene(text);
  } catch (const api::SceneErrors& e) {
    print_errors(e, scene_path);
    return 2;
  } catch (const std::exception& e) {
    std::cerr << scene_path << ": " << e.what() << '\n';
    return 2;
  }

  const bool tap_protocol = scene.protocol.type == engine::ProtocolType::tap;
  const int taps = tap_protocol ? scene.protocol.taps : 1;
  const engine::Model md = engine::derive_model(scene);

  const std::unique_ptr<store::Store> opened = store::open_store(opt.db);
  store::Store& db = *opened;
  try {
    check_stored_pack(scene, db);  // initial.from: a job of this store
  } catch (const api::SceneErrors& e) {
    print_errors(e, scene_path);
    return 2;
  }
  // The cost predicted before the run, as the daemon predicts it (server/jobs/cost.hpp).
  char host[256] = "host";
  gethostname(host, sizeof host - 1);
  // Realizations run side by side, one per worker, as many workers as there are threads (at
  // most one per realization); threads left over share the steps of the workers' realizations
  // (Simulation::set_threads: the same bits for any count), worker k taking
  // threads_of(k) of them. One realization with --threads 2: both threads step it.
  const int total_threads = std::max(1, opt.threads);
  const int threads = std::clamp(total_threads, 1, std::max(1, scene.realizations));
  auto threads_of = [&](int worker) {
    return total_threads / threads + (worker < total_threads % threads ? 1 : 0);
  };
  std::optional<Throughput> measured =
      measured_throughput(db, std::string(host) + "/", scene.grains.count, threads_of(0));
  const Throughput rate = measured ? *measured : calibrate_throughput(threads_of(0));
  const json prediction = predict_cost(scene, db, rate, threads,
                                       std::chrono::duration<double>(
                                           std::chrono::system_clock::now().time_since_epoch())
                                           .count());
  // --dump-every: realization 0's frames are written as its taps come (under mu, below); a file
  // that cannot be written stops the run before it starts.
  std::ofstream trajectory;
  if (opt.dump && opt.dump_every > 0) {
    trajectory.open(*opt.dump);
    if (!trajectory) {
      std::cerr << "cannot write " << *opt.dump << '\n';
      return 1;
    }
  }
  const std::int64_t job = db.create_job({text, api::scene_to_json(scene).dump(), scene.seed,
                                          scene.realizations, taps, scene.grains.count,
                                          prediction.dump(), std::nullopt});
  db.mark_running(job);
  print_plan(job, opt.db, scene, md, taps, prediction);

  std::mutex mu;  // guards db, stderr and the shared tallies below
  std::atomic<int> next_realization{0};
  std::atomic<bool> failed{false};
  std::string failure;
  std::vector<std::vector<double>> phis(scene.realizations);
  std::int64_t total_steps = 0, total_particle_steps = 0;
  // The time left: the records still to come, preparations and taps apart (a sediment's
  // preparation takes as long as hundreds of its taps), at the mean wall time of each kind so
  // far (before the first tap, the predicted time per tap), shared by the workers.
  struct Kind {
    int done = 0, total = 0;
    double wall = 0;
  } preparations, tap_records;
  preparations.total = tap_protocol ? scene.realizations : 0;
  tap_records.total = scene.realizations * taps;
  auto time_left = [&] {
    const double prep = preparations.done ? preparations.wall / preparations.done : 0.0;
    // Before the first tap, the prediction's time per tap (the preparation says nothing of it).
    const double predicted = prediction["wall_seconds_per_tap"].is_number()
                                 ? prediction["wall_seconds_per_tap"].get<double>()
                                 : prep;
    const double tap = tap_records.done ? tap_records.wall / tap_records.done : predicted;
    return ((preparations.total - preparations.done) * prep +
            (tap_records.total - tap_records.done) * tap) / threads;
  };
  const auto t_start = Clock::now();
  std::unique_ptr<engine::Realization> first;  // kept for --dump
  auto dump_comment = [&](int tap) {
    return "taplab job " + std::to_string(job) + " realization 0" +
           (tap >= 0 ? " tap " + std::to_string(tap) : std::string());
  };

  auto worker = [&](int k) {
    for (;;) {
      const int r = next_realization.fetch_add(1);
      if (r >= scene.realizations || failed) return;
      try {
        std::unique_ptr<engine::Realization> real;
        {
          std::lock_guard lock(mu);
          real = std::make_unique<engine::Realization>(with_stored_pack(scene, db, r), r);
        }
        real->simulation().set_threads(threads_of(k));
        real->set_cancel_check([&] { return failed.load(); });
        {
          std::lock_guard lock(mu);
          db.put_floor(job, r, real->floor());
        }
        TapRunner runner(scene, *real);
        while (!runner.done()) {
          const TapResult t = runner.next();  // computed outside the lock
          const engine::TapRecord& rec = t.record;
          std::lock_guard lock(mu);
          db.append_tap(job, rec, t.mobile, t.observables);
          db.add_cost(job, t.steps, t.steps * scene.grains.count, rec.wall_seconds);
          total_steps += t.steps;
          total_particle_steps += t.steps * scene.grains.count;
          phis[r].push_back(rec.phi);
          Kind& kind = tap_protocol && rec.tap == 0 ? preparations : tap_records;
          ++kind.done;
          kind.wall += rec.wall_seconds;
          print_tap(job, r, taps, t, time_left());
          if (r == 0 && trajectory.is_open() && (rec.tap % opt.dump_every == 0 || runner.done())) {
            engine::write_extended_xyz(trajectory, real->simulation(), dump_comment(rec.tap));
            trajectory.flush();
            if (!trajectory) throw std::runtime_error("cannot write " + *opt.dump);
          }
          if (tap_protocol && rec.tap == 0 && r == 0) {
            const double a = real->simulation().mean_drag_coefficient();
            if (a > 0)
              std::cerr << "[job " << job << " r0] lift threshold V* = m g / <A> = "
                        << md.mass * md.g_unit / a << " cm/s (pulse V = "
                        << scene.protocol.fluid_velocity << " cm/s)\n";
          }
          std::cerr << std::flush;
        }
        if (r == 0) {
          std::lock_guard lock(mu);
          first = std::move(real);
        }
      } catch (const engine::Cancelled&) {
        return;
      } catch (const std::exception& e) {
        std::lock_guard lock(mu);
        if (!failed.exchange(true))
          failure = "realization " + std::to_string(r) + ": " + e.what();
        return;
      }
    }
  };

  std::vector<std::thread> pool;
  for (int k = 1; k < threads; ++k) pool.emplace_back(worker, k);
  worker(0);
  for (auto& t : pool) t.join();

  const double wall = std::chrono::duration<double>(Clock::now() - t_start).count();
  if (failed) {
    db.finish_job(job, "failed", failure);
    std::cerr << "job " << job << " failed: " << failure << '\n';
    json out{{"job", job}, {"status", "failed"}, {"error", failure}};
    std::cout << out.dump(2) << std::endl;
    return 1;
  }
  db.finish_job(job, "done", std::nullopt);

  if (opt.dump && first && !trajectory.is_open()) {
    std::ofstream out(*opt.dump);
    engine::write_extended_xyz(out, first->simulation(), dump_comment(-1));
    if (!out) std::cerr << "cannot write " << *opt.dump << '\n';
  }

  const json summary =
      summary_json(job, opt.db, phis, first.get(), total_steps, total_particle_steps, wall);
  std::cout << summary.dump(2) << std::endl;
  std::cerr << "job " << job << " done in " << format_duration(wall) << " ("
            << total_particle_steps / std::max(wall, 1e-9) << " particle-steps/s)\n";
  return 0;
}

}  // namespace taplab::server
