// The real `taplab serve` as a child process: a clean stop on SIGTERM, and a SIGKILL in the
// middle of a job after which a new daemon on the same store finishes it with the very bits an
// uninterrupted run gives; on every backend (`serve --store`: an SQLite file, a PostgreSQL
// database).
#include <ctime>

#include "tests/http/helpers.hpp"

namespace taplab::server::test {
namespace {

double unix_now() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// Every realization has taps 0..taps recorded exactly once (taps() is ordered).
void expect_every_tap_once(const std::vector<engine::TapRecord>& recs, int reals, int taps) {
  ASSERT_EQ(recs.size(), static_cast<std::size_t>(reals * (taps + 1)));
  for (int r = 0; r < reals; ++r)
    for (int n = 0; n <= taps; ++n) {
      const auto& rec = recs[r * (taps + 1) + n];
      EXPECT_EQ(rec.realization, r);
      EXPECT_EQ(rec.tap, n);
    }
}

bool exited_with(const std::optional<int>& status, int code) {
  return status && WIFEXITED(*status) && WEXITSTATUS(*status) == code;
}

// The daemon's tests run on every backend (tests/http/helpers.hpp).
class DaemonProcess : public ServiceTest {};
TAPLAB_ON_EVERY_BACKEND(DaemonProcess);

TEST_P(DaemonProcess, SigtermStopsCleanlyAndTheNextDaemonFinishesTheJob) {
  TempDir dir;  // the logs
  const std::string db = fresh_location();
  const int taps = 40;
  // No periodic checkpoint: the one the stop writes is what the next daemon resumes from.
  const std::vector<std::string> flags{"--workers", "1", "--checkpoint-every", "1000"};
  Daemon first = start_daemon(db, dir.file("first.log"), flags);
  ASSERT_TRUE(first.child);
  const std::int64_t id = submit(first.port, tiny_scene(taps));
  ASSERT_GT(id, 0);
  ASSERT_TRUE(wait_until([&] { return taps_recorded(db, id, 0) >= 4; }, 60));

  first.child->signal(SIGTERM);
  const auto status = first.child->wait_exit(60);
  ASSERT_TRUE(status) << "the daemon did not exit after SIGTERM";
  EXPECT_TRUE(exited_with(status, 0)) << "wait status " << *status << "\n" << first.child->log();
  EXPECT_NE(first.child->log().find("received SIGTERM"), std::string::npos);

  {
    const auto opened = store::open_store(db);
    store::Store& st = *opened;
    EXPECT_EQ(st.job(id)->status, "running");
    const auto tasks = st.tasks(id);
    ASSERT_EQ(tasks.size(), 1u);
    EXPECT_EQ(tasks[0].status, "running");
    ASSERT_TRUE(tasks[0].lease_until);
    EXPECT_LT(*tasks[0].lease_until, unix_now()) << "the stopping daemon must release its task";
    const int recorded = static_cast<int>(st.taps(id).size());
    EXPECT_EQ(tasks[0].taps_done, recorded - 1);
    EXPECT_LT(recorded, taps + 1) << "the job should have been stopped part-way";
    // The state after the last recorded tap was checkpointed on the way out.
    int ck_tap = -1;
    ASSERT_TRUE(st.checkpoint(id, 0, &ck_tap));
    EXPECT_EQ(ck_tap, tasks[0].taps_done);

    // Claimable now, without waiting for a lease to run out: claim it and give it back.
    const auto claim = st.claim_task("probe/0", 30.0);
    ASSERT_TRUE(claim);
    EXPECT_EQ(claim->job, id);
    EXPECT_EQ(claim->realization, 0);
    ASSERT_TRUE(claim->checkpoint_tap);
    EXPECT_EQ(*claim->checkpoint_tap, ck_tap);
    EXPECT_EQ(static_cast<int>(st.taps(id).size()), recorded);  // nothing after it to drop
    EXPECT_EQ(st.release_tasks_of("probe/"), 1);
  }

  Daemon second = start_daemon(db, dir.file("second.log"), flags);
  ASSERT_TRUE(second.child);
  EXPECT_EQ(wait_ended(second.port, id, 120), "done") << second.child->log();
  expect_every_tap_once(store_taps(db, id), 1, taps);
  EXPECT_NE(second.child->log().find("resumed from the checkpoint"), std::string::npos)
      << second.child->log();
  second.child->signal(SIGTERM);
  EXPECT_TRUE(exited_with(second.child->wait_exit(30), 0));
}

TEST_P(DaemonProcess, KilledMidJobResumesFromCheckpointsWithTheSameBits) {
  TempDir dir;
  const int taps = 12, reals = 2, every = 3;
  const json scene = tiny_scene(taps, reals, 3);
  const std::string scene_path = dir.file("scene.json");
  write_text(scene_path, scene.dump());

  // The reference: the same scene, never interrupted (`taplab run`, same binary, on an SQLite file
  // of its own, whichever backend the daemon's store is).
  const std::string ref_db = dir.file("reference.db");
  {
    Child run({taplab_binary(), "run", scene_path, "--db", ref_db, "--threads", "2"},
              dir.file("reference.log"));
    const auto st = run.wait_exit(120);
    ASSERT_TRUE(exited_with(st, 0)) << run.log();
  }

  const std::string db = fresh_location();
  const std::vector<std::string> flags{"--workers", "2", "--checkpoint-every",
                                       std::to_string(every)};
  Daemon first = start_daemon(db, dir.file("first.log"), flags);
  ASSERT_TRUE(first.child);
  const std::int64_t id = submit(first.port, scene);
  ASSERT_GT(id, 0);
  // Wait until some realization is past its checkpoint at tap 3 (or 6): 4 (or 7) taps recorded,
  // so that, even if one more tap lands before the kill, it is mid-way to the next checkpoint.
  bool past = false, over = false;
  ASSERT_TRUE(wait_until(
      [&] {
        const auto opened = store::open_store(db);
        store::Store& st = *opened;
        over = st.job(id)->status != "running" && st.job(id)->status != "queued";
        for (const auto& t : st.tasks(id))
          if (t.status == "running" && t.taps_done >= 4 && t.taps_done % every == 1) past = true;
        return past || over;
      },
      90, std::chrono::milliseconds(5)));
  first.child->kill_now();
  ASSERT_TRUE(past) << "the job ended before the kill; log:\n" << first.child->log();

  int beyond = 0;  // realizations with records after their checkpoint: the resume drops them
  {
    const auto opened = store::open_store(db);
    store::Store& st = *opened;
    ASSERT_EQ(st.job(id)->status, "running");
    for (int r = 0; r < reals; ++r) {
      int ck = -1;
      const bool has = st.checkpoint(id, r, &ck).has_value();
      const auto recs = st.taps(id, r);
      if (has && !recs.empty() && recs.back().tap > ck) ++beyond;
      if (has) {
        EXPECT_EQ(ck % every, 0) << "checkpoints only every " << every << " taps";
      }
    }
  }
  if (beyond == 0)
    GTEST_LOG_(INFO) << "the kill fell on a checkpoint boundary; the resume recomputes nothing";

  Daemon second = start_daemon(db, dir.file("second.log"), flags);
  ASSERT_TRUE(second.child);
  EXPECT_EQ(wait_ended(second.port, id, 120), "done") << second.child->log();
  const std::string log = second.child->log();
  EXPECT_NE(log.find("left by a daemon that stopped"), std::string::npos) << log;
  EXPECT_NE(log.find("resumed from the checkpoint after tap"), std::string::npos) << log;
  second.child->signal(SIGTERM);
  EXPECT_TRUE(exited_with(second.child->wait_exit(30), 0));

  const auto opened_a = store::open_store(db), opened_b = store::open_store(ref_db);
  store::Store &a = *opened_a, &b = *opened_b;
  const auto got = a.taps(id), want = b.taps(1);
  expect_every_tap_once(got, reals, taps);
  expect_every_tap_once(want, reals, taps);
  ASSERT_EQ(got.size(), want.size());
  for (std::size_t k = 0; k < got.size(); ++k) {
    SCOPED_TRACE("realization " + std::to_string(got[k].realization) + " tap " +
                 std::to_string(got[k].tap));
    EXPECT_TRUE(same_bits(got[k].phi, want[k].phi)) << got[k].phi << " vs " << want[k].phi;
    EXPECT_TRUE(same_bits(got[k].slab_lo, want[k].slab_lo));
    EXPECT_TRUE(same_bits(got[k].slab_hi, want[k].slab_hi));
    EXPECT_TRUE(same_bits(got[k].kinetic_energy, want[k].kinetic_energy));
    EXPECT_TRUE(same_bits(got[k].rotational_energy, want[k].rotational_energy));
    EXPECT_EQ(got[k].pulse_steps, want[k].pulse_steps);
    EXPECT_EQ(got[k].settle_steps, want[k].settle_steps);
    const auto pa = a.positions(id, got[k].realization, got[k].tap);
    const auto pb = b.positions(1, want[k].realization, want[k].tap);
    ASSERT_TRUE(pa && pb);
    EXPECT_TRUE(same_points(*pa, *pb));
  }
  for (int r = 0; r < reals; ++r) {
    SCOPED_TRACE("realization " + std::to_string(r));
    const auto last_a = a.positions(id, r, taps), last_b = b.positions(1, r, taps);
    ASSERT_TRUE(last_a && last_b);
    EXPECT_EQ(last_a->size(), 40u);
    EXPECT_TRUE(same_points(*last_a, *last_b)) << "final positions differ";
    const auto fa = a.floor(id, r), fb = b.floor(1, r);
    ASSERT_TRUE(fa && fb);
    EXPECT_TRUE(same_points(*fa, *fb));
  }
  EXPECT_EQ(a.job(id)->status, "done");
}

// A daemon killed again and again while its tasks move on between kills: each kill leaves the
// tasks to be claimed once more, and the job still finishes, every tap once (a task used to be
// failed after five claims, "its workers died", whatever it had recorded in between).
TEST_P(DaemonProcess, KilledSixTimesWhileItsTasksMoveOnTheJobStillFinishes) {
  TempDir dir;  // the logs
  const int taps = 40, reals = 2;
  const std::string db = fresh_location();
  const std::vector<std::string> flags{"--workers", "2", "--checkpoint-every", "1"};
  Daemon daemon = start_daemon(db, dir.file("daemon-0.log"), flags);
  ASSERT_TRUE(daemon.child);
  const std::int64_t id = submit(daemon.port, tiny_scene(taps, reals, 5));
  ASSERT_GT(id, 0);
  std::vector<int> before(reals, 0);
  for (int kill = 1; kill <= 6; ++kill) {
    // Every realization records at least one tap beyond what it had at the last kill.
    bool ended = false;
    ASSERT_TRUE(wait_until(
        [&] {
          const std::string status = store::open_store(db)->job(id)->status;
          ended = status != "queued" && status != "running";
          for (int r = 0; r < reals; ++r)
            if (taps_recorded(db, id, r) <= before[r]) return ended;
          return true;
        },
        120, std::chrono::milliseconds(5)));
    ASSERT_FALSE(ended) << "the job ended before kill " << kill << ":\n" << daemon.child->log();
    daemon.child->kill_now();
    for (int r = 0; r < reals; ++r) before[r] = taps_recorded(db, id, r);
    daemon = start_daemon(db, dir.file("daemon-" + std::to_string(kill) + ".log"), flags);
    ASSERT_TRUE(daemon.child);
  }
  EXPECT_EQ(wait_ended(daemon.port, id, 180), "done") << daemon.child->log();
  daemon.child->signal(SIGTERM);
  EXPECT_TRUE(exited_with(daemon.child->wait_exit(30), 0));
  const auto opened = store::open_store(db);
  store::Store& st = *opened;
  expect_every_tap_once(st.taps(id), reals, taps);
  for (const auto& t : st.tasks(id)) {
    EXPECT_EQ(t.status, "done");
    EXPECT_GE(t.attempts, 7) << "each kill leaves the task to be claimed again";
  }
}

// `taplab run` counts each tap's own steps in the job's cost (the record and its steps used to be
// two arguments of one call, evaluated in no set order: each tap was charged the previous one's).
// The run command and the engine are what these check, not the store: they stay on an SQLite file.
TEST(RunCommand, CostCountsEveryTapsOwnSteps) {
  TempDir dir;
  const std::string scene_path = dir.file("scene.json");
  write_text(scene_path, tiny_scene(3, 1, 5).dump());
  const std::string db_path = dir.file("run.db");
  Child run({taplab_binary(), "run", scene_path, "--db", db_path}, dir.file("run.log"));
  ASSERT_TRUE(exited_with(run.wait_exit(120), 0)) << run.log();
  const auto opened = store::open_store(db_path);
  store::Store& db = *opened;
  const auto job = db.job(1);
  ASSERT_TRUE(job);
  std::int64_t steps = 0;
  for (const auto& rec : db.taps(1)) steps += rec.pulse_steps + rec.settle_steps;
  EXPECT_GT(steps, 0);
  EXPECT_EQ(job->steps, steps);
}

// `taplab run --threads 2` on one realization: both threads step it (the records say 2), with the
// very bits of one thread; with two realizations, one thread each.
TEST(RunCommand, SpareThreadsShareARealizationsSteps) {
  TempDir dir;
  auto run = [&](int realizations, int threads) {
    const std::string scene_path = dir.file("scene" + std::to_string(realizations) + ".json");
    write_text(scene_path, tiny_scene(2, realizations, 3).dump());
    const std::string db_path =
        dir.file("run-" + std::to_string(realizations) + "-" + std::to_string(threads) + ".db");
    Child child({taplab_binary(), "run", scene_path, "--db", db_path, "--threads", std::to_string(threads)},
                dir.file("run.log"));
    EXPECT_TRUE(exited_with(child.wait_exit(120), 0)) << child.log();
    return store::open_store(db_path)->taps(1);
  };
  const auto one = run(1, 1), shared = run(1, 2), side_by_side = run(2, 2);
  ASSERT_EQ(one.size(), 3u);
  ASSERT_EQ(shared.size(), one.size());
  for (std::size_t k = 0; k < one.size(); ++k) {
    EXPECT_EQ(one[k].threads, 1);
    EXPECT_EQ(shared[k].threads, 2);
    EXPECT_EQ(shared[k].phi, one[k].phi) << "tap " << one[k].tap;
    EXPECT_EQ(shared[k].settle_steps, one[k].settle_steps);
  }
  ASSERT_EQ(side_by_side.size(), 6u);
  for (const auto& rec : side_by_side) EXPECT_EQ(rec.threads, 1);
}

}  // namespace
}  // namespace taplab::server::test
