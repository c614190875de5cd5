// The worker pool behind the service: concurrent clients, cancellation of queued and running
// jobs, results that do not depend on which worker ran a realization, and faults retried from
// the checkpoint a bounded number of times; on every backend (tests/http/helpers.hpp).
#include <atomic>
#include <functional>
#include <mutex>

#include "api/scene_json.hpp"

#include "tests/http/helpers.hpp"

namespace taplab::server::test {
namespace {

class Workers : public ServiceTest {};
TAPLAB_ON_EVERY_BACKEND(Workers);

TEST_P(Workers, ConcurrentClientsSubmitAndReadWhileTwoWorkersRun) {
  LiveService svc(serve_options(2), fresh_location());
  const int port = svc.port();
  constexpr int kClients = 4, kJobsPerClient = 2, kTaps = 2;
  std::mutex mu;
  std::map<int, int> codes;  // status code -> count, every request of every client
  std::vector<std::int64_t> jobs;
  std::vector<std::string> final_status;
  std::atomic<int> transport_errors{0};

  auto count = [&](const Reply& r) {
    std::lock_guard lock(mu);
    ++codes[r.status];
    if (!r.ok()) ++transport_errors;
  };
  auto client_thread = [&](int c) {
    for (int k = 0; k < kJobsPerClient; ++k) {
      const Reply posted =
          http_post(port, "/v1/jobs", tiny_scene(kTaps, 1, 100 + 10 * c + k).dump());
      count(posted);
      if (posted.status != 201) continue;
      const std::int64_t id = posted.doc.at("id");
      const std::string base = "/v1/jobs/" + std::to_string(id);
      std::string status;
      // Read the job, its Phi and its taps until it ends (bounded in rounds and time).
      wait_until(
          [&] {
            const Reply job = http_get(port, base);
            count(job);
            count(http_get(port, base + "/phi"));
            count(http_get(port, base + "/taps?from=0"));
            count(http_get(port, "/v1/jobs?limit=5"));
            status = job.doc.value("status", "");
            return ended(status);
          },
          120, std::chrono::milliseconds(30));
      std::lock_guard lock(mu);
      jobs.push_back(id);
      final_status.push_back(status);
    }
  };
  std::vector<std::thread> threads;
  for (int c = 0; c < kClients; ++c) threads.emplace_back(client_thread, c);
  for (auto& t : threads) t.join();

  EXPECT_EQ(transport_errors.load(), 0);
  for (const auto& [code, n] : codes) EXPECT_LT(code, 500) << n << " answers with code " << code;
  EXPECT_EQ(codes[201], kClients * kJobsPerClient);
  ASSERT_EQ(jobs.size(), static_cast<std::size_t>(kClients * kJobsPerClient));
  for (std::size_t k = 0; k < jobs.size(); ++k) {
    EXPECT_EQ(final_status[k], "done") << "job " << jobs[k];
    // Every tap recorded exactly once.
    const auto recs = store_taps(svc.db(), jobs[k]);
    ASSERT_EQ(recs.size(), static_cast<std::size_t>(kTaps + 1)) << "job " << jobs[k];
    for (int n = 0; n <= kTaps; ++n) EXPECT_EQ(recs[n].tap, n);
  }
  // Both workers took part.
  std::set<std::string> workers;
  const auto opened = store::open_store(svc.db());
  store::Store& st = *opened;
  for (const auto id : jobs)
    for (const auto& t : st.tasks(id))
      if (t.worker) workers.insert(*t.worker);
  EXPECT_EQ(workers.size(), 2u);
}

TEST_P(Workers, CancellingAQueuedJobEndsItBeforeItStarts) {
  LiveService svc(serve_options(1), fresh_location());
  const int port = svc.port();
  const std::int64_t busy = submit(port, tiny_scene(300));
  ASSERT_EQ(wait_job(port, busy, [](const json& j) { return j["status"] == "running"; }, 30),
            "running");
  const std::int64_t queued = submit(port, tiny_scene(3, 2));
  const std::string path = "/v1/jobs/" + std::to_string(queued);
  ASSERT_EQ(http_get(port, path).doc.at("status"), "queued");

  const Reply del = http_delete(port, path);
  ASSERT_EQ(del.status, 202) << del.body;
  EXPECT_EQ(del.doc.at("status"), "cancelled");  // nothing ran: cancelled at once
  const Reply got = http_get(port, path);
  EXPECT_EQ(got.doc.at("status"), "cancelled");
  EXPECT_TRUE(got.doc["timings"]["started"].is_null());
  for (const auto& r : got.doc["progress"]["realizations"]) {
    EXPECT_EQ(r.at("status"), "cancelled");
    EXPECT_EQ(r.at("attempts"), 0);
  }
  // Cancelling again: it has ended.
  const Reply again = http_delete(port, path);
  EXPECT_EQ(again.status, 409) << again.body;
  EXPECT_EQ(again.doc.value("error", ""), "job already ended");

  // Free the worker; the cancelled job must never be claimed.
  EXPECT_EQ(http_delete(port, "/v1/jobs/" + std::to_string(busy)).status, 202);
  EXPECT_EQ(wait_ended(port, busy, 30), "cancelled");
  const std::int64_t after = submit(port, tiny_scene(1));
  EXPECT_EQ(wait_ended(port, after, 60), "done");  // the worker is idle again and takes new work
  svc.shutdown();
  const auto opened = store::open_store(svc.db());
  store::Store& st = *opened;
  EXPECT_TRUE(st.taps(queued).empty());
  EXPECT_FALSE(st.floor(queued, 0));
  for (const auto& t : st.tasks(queued)) {
    EXPECT_EQ(t.status, "cancelled");
    EXPECT_EQ(t.attempts, 0);
    EXPECT_FALSE(t.worker);
  }
  EXPECT_EQ(st.job(queued)->status, "cancelled");
}

TEST_P(Workers, CancellingARunningJobStopsItWithinOneTap) {
  LiveService svc(serve_options(2), fresh_location());
  const int port = svc.port();
  const int reals = 2;
  const std::int64_t id = submit(port, tiny_scene(300, reals, 41));
  const std::string path = "/v1/jobs/" + std::to_string(id);
  // Both realizations under way, a few taps in.
  ASSERT_TRUE(wait_until(
      [&] {
        for (int r = 0; r < reals; ++r)
          if (taps_recorded(svc.db(), id, r) < 3) return false;
        return true;
      },
      60));
  std::vector<int> before(reals);
  for (int r = 0; r < reals; ++r) before[r] = taps_recorded(svc.db(), id, r);
  const Reply del = http_delete(port, path);
  ASSERT_EQ(del.status, 202) << del.body;
  EXPECT_EQ(wait_ended(port, id, 30), "cancelled");
  std::vector<int> after(reals);
  for (int r = 0; r < reals; ++r) {
    after[r] = taps_recorded(svc.db(), id, r);
    // The tap in flight may still be recorded, nothing after it.
    EXPECT_LE(after[r] - before[r], 1) << "realization " << r;
    EXPECT_LT(after[r], 301);
  }
  EXPECT_EQ(http_delete(port, path).status, 409);
  const Reply got = http_get(port, path);
  EXPECT_EQ(got.doc.at("status"), "cancelled");
  EXPECT_FALSE(got.doc.at("error").is_null());
  for (const auto& r : got.doc["progress"]["realizations"]) EXPECT_EQ(r.at("status"), "cancelled");
  // Once the workers are gone, nothing more was written for it.
  svc.shutdown();
  for (int r = 0; r < reals; ++r) EXPECT_EQ(taps_recorded(svc.db(), id, r), after[r]);
  const auto opened = store::open_store(svc.db());
  store::Store& st = *opened;
  EXPECT_FALSE(st.checkpoint(id, 0));  // an ended job keeps no checkpoint
}

// A stop during the preparation: the preparation finishes and is recorded (tap 0 is always
// checkpointed), then the worker returns its task at once instead of running tap 1 first.
TEST_P(Workers, StopDuringThePreparationReleasesTheTaskAfterTapZero) {
  json scene = tiny_scene(5);
  scene["grains"]["count"] = 80;  // a preparation of about a second and a half
  const std::string db = fresh_location();
  std::int64_t id = 0;
  {
    LiveService svc(serve_options(1), db);
    id = submit(svc.port(), scene);
    // Stop as soon as the worker has claimed the task, far inside the preparation.
    ASSERT_TRUE(wait_until(
        [&] {
          const auto tasks = store::open_store(db)->tasks(id);
          return !tasks.empty() && tasks[0].status == "running" && tasks[0].worker;
        },
        30, std::chrono::milliseconds(2)));
    EXPECT_EQ(taps_recorded(db, id, 0), 0);
    svc.shutdown();
    const auto opened = store::open_store(db);
    store::Store& st = *opened;
    const auto recs = st.taps(id);
    ASSERT_EQ(recs.size(), 1u) << "only the prepared pack should be recorded";
    EXPECT_EQ(recs[0].tap, 0);
    int ck = -1;
    ASSERT_TRUE(st.checkpoint(id, 0, &ck));
    EXPECT_EQ(ck, 0);
    const auto tasks = st.tasks(id);
    EXPECT_EQ(tasks[0].status, "running");
    ASSERT_TRUE(tasks[0].lease_until);
    EXPECT_EQ(*tasks[0].lease_until, 0.0);  // released: claimable at once
  }
  // A new service on the same store takes it up from tap 0's checkpoint and finishes it.
  LiveService again(serve_options(1), db);
  EXPECT_EQ(wait_ended(again.port(), id, 60), "done");
  EXPECT_EQ(taps_recorded(db, id, 0), 6);
}

// At start, a daemon takes back the tasks of daemons that died on this host: one whose process is
// gone or a zombie, and one that had this very pid (a container's daemon has the same pid on every
// start); a live one keeps its tasks. Leases of an hour make any other way of getting them back
// too slow for the bounded waits below.
TEST_P(Workers, StartTakesBackTasksOfDeadDaemonsOnThisHostOnly) {
  const std::string db = fresh_location();
  char host[256] = "host";
  gethostname(host, sizeof host - 1);
  const std::string prefix = std::string(host) + "/";

  // A zombie: exited, never reaped (until the end of the test).
  const pid_t zombie = fork();
  ASSERT_GE(zombie, 0);
  if (zombie == 0) _exit(0);
  ASSERT_TRUE(wait_until(
      [&] {
        const std::string st = read_text("/proc/" + std::to_string(zombie) + "/stat");
        const auto close = st.rfind(')');
        return close != std::string::npos && close + 2 < st.size() && st[close + 2] == 'Z';
      },
      10));

  const engine::Scene scene = api::parse_scene(tiny_scene(1).dump());
  const std::string resolved = api::scene_to_json(scene).dump();
  std::int64_t same_pid = 0, dead = 0, live = 0;
  {
    const auto opened = store::open_store(db);
    store::Store& st = *opened;
    for (std::int64_t* id : {&same_pid, &dead, &live})
      *id = st.create_job({tiny_scene(1).dump(), resolved, scene.seed, 1, 1, 40, std::nullopt, std::nullopt});
    ASSERT_EQ(st.claim_task(prefix + std::to_string(getpid()) + "/0", 3600)->job, same_pid);
    ASSERT_EQ(st.claim_task(prefix + std::to_string(zombie) + "/0", 3600)->job, dead);
    ASSERT_EQ(st.claim_task(prefix + "1/0", 3600)->job, live);  // pid 1 is alive
  }
  {
    LiveService svc(serve_options(1), db);
    EXPECT_EQ(wait_ended(svc.port(), same_pid, 60), "done");
    EXPECT_EQ(wait_ended(svc.port(), dead, 60), "done");
    const Reply r = http_get(svc.port(), "/v1/jobs/" + std::to_string(live));
    EXPECT_EQ(r.doc.value("status", ""), "running");
    EXPECT_EQ(r.doc["progress"]["realizations"][0].value("attempts", 0), 1);
  }
  const auto opened = store::open_store(db);
  store::Store& st = *opened;
  EXPECT_EQ(st.tasks(live)[0].worker.value_or(""), prefix + "1/0");
  EXPECT_EQ(static_cast<int>(st.taps(same_pid).size()), 2);
  int status = 0;
  waitpid(zombie, &status, 0);
}

// stop() before run(): run() must return at once instead of listening for ever.
TEST_P(Workers, StopBeforeRunLetsRunReturn) {
  ServeOptions opt = serve_options(1);
  opt.db = fresh_location();
  opt.port = 0;
  auto svc = std::make_unique<Service>(opt);
  ASSERT_GT(svc->start(), 0);
  svc->stop();
  std::atomic<bool> returned{false};
  std::thread runner([&] {
    svc->run();
    returned = true;
  });
  const bool ok = wait_until([&] { return returned.load(); }, 10);
  EXPECT_TRUE(ok) << "run() kept listening after stop()";
  if (ok) {
    runner.join();
  } else {  // leave the stuck server be rather than hang the suite
    runner.detach();
    (void)svc.release();
  }
}

// The same scene on a 1-worker and on a 2-worker service: every record and every position of
// every tap, bit for bit.
TEST_P(Workers, ResultsDoNotDependOnWhichWorkerRanThem) {
  const int taps = 6, reals = 2;
  const json scene = tiny_scene(taps, reals, 7);
  auto run = [&](int workers, const std::string& db) {
    LiveService svc(serve_options(workers), db);
    const std::int64_t id = submit(svc.port(), scene);
    EXPECT_EQ(wait_ended(svc.port(), id, 120), "done");
    return id;
  };
  const std::string db1 = fresh_location(), db2 = fresh_location();
  const std::int64_t id1 = run(1, db1);
  const std::int64_t id2 = run(2, db2);

  const auto opened_a = store::open_store(db1), opened_b = store::open_store(db2);
  store::Store &a = *opened_a, &b = *opened_b;
  const auto ta = a.taps(id1), tb = b.taps(id2);
  ASSERT_EQ(ta.size(), static_cast<std::size_t>(reals * (taps + 1)));
  ASSERT_EQ(tb.size(), ta.size());
  for (std::size_t k = 0; k < ta.size(); ++k) {
    SCOPED_TRACE("realization " + std::to_string(ta[k].realization) + " tap " +
                 std::to_string(ta[k].tap));
    EXPECT_EQ(ta[k].realization, tb[k].realization);
    EXPECT_EQ(ta[k].tap, tb[k].tap);
    EXPECT_TRUE(same_bits(ta[k].phi, tb[k].phi)) << ta[k].phi << " vs " << tb[k].phi;
    EXPECT_TRUE(same_bits(ta[k].slab_hi, tb[k].slab_hi));
    EXPECT_TRUE(same_bits(ta[k].kinetic_energy, tb[k].kinetic_energy));
    EXPECT_TRUE(same_bits(ta[k].max_overlap, tb[k].max_overlap));
    EXPECT_EQ(ta[k].settle_steps, tb[k].settle_steps);
    const auto pa = a.positions(id1, ta[k].realization, ta[k].tap);
    const auto pb = b.positions(id2, tb[k].realization, tb[k].tap);
    ASSERT_TRUE(pa && pb);
    EXPECT_EQ(pa->size(), 40u);
    EXPECT_TRUE(same_points(*pa, *pb));
  }
  for (int r = 0; r < reals; ++r) {
    const auto fa = a.floor(id1, r), fb = b.floor(id2, r);
    ASSERT_TRUE(fa && fb);
    EXPECT_TRUE(same_points(*fa, *fb));
  }
  // The realizations differ from each other (so the comparison above is not vacuous).
  EXPECT_FALSE(same_bits(ta[taps].phi, ta[2 * taps + 1].phi));
}

// A worker that throws (a fault injected before a tap) gives its task back, and the next claim
// retries it from the checkpoint: a fault that passes leaves the same bits as a run without one;
// a fault that comes back at the same tap fails the task after 5 claims that got no further,
// with the fault as the reason.
TEST_P(Workers, AFaultyTapIsRetriedFromItsCheckpointABoundedNumberOfTimes) {
  const int taps = 6;
  const json scene = tiny_scene(taps, 1, 9);
  auto run = [&](const std::string& db, std::function<void(std::int64_t, int, int)> fault) {
    ServeOptions opt = serve_options(1, 1000, 64u << 20, /*checkpoint_every=*/1);
    opt.before_tap_for_tests = std::move(fault);
    LiveService svc(opt, db);
    const std::int64_t id = submit(svc.port(), scene);
    const std::string status = wait_ended(svc.port(), id, 120);
    return std::make_pair(id, status);
  };
  const std::string clean_db = fresh_location(), passing_db = fresh_location(),
                    stuck_db = fresh_location(), refused_db = fresh_location(), io_db = fresh_location();
  const auto [clean, clean_status] = run(clean_db, nullptr);
  ASSERT_EQ(clean_status, "done");

  std::atomic<int> thrown{0};
  const auto [passing, passing_status] = run(passing_db, [&](std::int64_t, int, int tap) {
    if (tap == 4 && thrown.fetch_add(1) < 2) throw std::runtime_error("injected fault at tap 4");
  });
  EXPECT_EQ(passing_status, "done");
  EXPECT_EQ(thrown.load(), 3);  // twice thrown, then the tap ran
  const auto opened_a = store::open_store(clean_db), opened_b = store::open_store(passing_db);
  store::Store &a = *opened_a, &b = *opened_b;
  const auto ta = a.taps(clean), tb = b.taps(passing);
  ASSERT_EQ(tb.size(), static_cast<std::size_t>(taps + 1));  // every tap once
  ASSERT_EQ(ta.size(), tb.size());
  for (std::size_t k = 0; k < ta.size(); ++k) {
    EXPECT_EQ(tb[k].tap, static_cast<int>(k));
    EXPECT_TRUE(same_bits(ta[k].phi, tb[k].phi)) << "tap " << k;
    EXPECT_TRUE(same_points(*a.positions(clean, 0, tb[k].tap), *b.positions(passing, 0, tb[k].tap)));
  }
  EXPECT_EQ(b.tasks(passing).at(0).attempts, 3);

  const auto [stuck, stuck_status] = run(stuck_db, [](std::int64_t, int, int tap) {
    if (tap == 4) throw std::runtime_error("injected fault at tap 4");
  });
  EXPECT_EQ(stuck_status, "failed");
  const auto opened_c = store::open_store(stuck_db);
  store::Store& c = *opened_c;
  const auto job = c.job(stuck);
  ASSERT_TRUE(job && job->error);
  EXPECT_NE(job->error->find("claimed 5 times in a row without getting further than before"),
            std::string::npos) << *job->error;
  EXPECT_NE(job->error->find("injected fault at tap 4"), std::string::npos) << *job->error;
  EXPECT_EQ(c.taps(stuck).size(), 4u);  // taps 0-3: what was done stays

  // The store refusing a call (code 0: the same results would be refused again) fails the task
  // at once; the backend failing (an SQLite code) is retried like any other fault.
  const auto [refused, refused_status] = run(refused_db, [](std::int64_t, int, int tap) {
    if (tap == 2) throw store::StoreError("append_tap: phi is not finite");
  });
  EXPECT_EQ(refused_status, "failed");
  const auto opened_d = store::open_store(refused_db);
  store::Store& d = *opened_d;
  ASSERT_TRUE(d.job(refused)->error);
  EXPECT_NE(d.job(refused)->error->find("the store refused this realization's results: append_tap: phi is not finite"),
            std::string::npos) << *d.job(refused)->error;
  EXPECT_EQ(d.tasks(refused).at(0).attempts, 1);
  std::atomic<int> busy{0};
  const auto [io, io_status] = run(io_db, [&](std::int64_t, int, int tap) {
    if (tap == 2 && busy.fetch_add(1) == 0) throw store::StoreError("disk I/O error", 10 /* SQLITE_IOERR */);
  });
  EXPECT_EQ(io_status, "done");
  const auto opened_e = store::open_store(io_db);
  store::Store& e = *opened_e;
  EXPECT_EQ(e.tasks(io).at(0).attempts, 2);
  EXPECT_EQ(e.taps(io).size(), static_cast<std::size_t>(taps + 1));
}

}  // namespace
}  // namespace taplab::server::test
