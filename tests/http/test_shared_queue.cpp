// The lab-wide queue: one daemon with no workers of its own on a PostgreSQL store, three
// `taplab worker` processes; one worker SIGKILLed mid-tap, another SIGSTOPped past its lease.
// Every job ends done with every tap exactly once and the very bits of a single-process run.
#include <csignal>
#include <set>

#include "tests/common/postgres.hpp"
#include "tests/http/helpers.hpp"
#include "store/store.hpp"

namespace taplab::server::test {
namespace {

// The task a worker process holds (worker names are "host/pid/k"), if any, with its progress.
struct Held {
  std::int64_t job = 0;
  int realization = -1;
  int taps_done = -1;
  std::string worker;
};

std::optional<Held> held_by(store::Store& st, const std::vector<std::int64_t>& jobs, pid_t pid) {
  const std::string mark = "/" + std::to_string(pid) + "/";
  for (const std::int64_t id : jobs)
    for (const auto& t : st.tasks(id))
      if (t.status == "running" && t.worker && t.worker->find(mark) != std::string::npos)
        return Held{id, t.realization, t.taps_done, *t.worker};
  return std::nullopt;
}

void expect_same_run(store::JobStore& got_store, std::int64_t got_job, store::JobStore& want_store,
                     std::int64_t want_job, int reals, int taps) {
  const auto got = got_store.taps(got_job), want = want_store.taps(want_job);
  ASSERT_EQ(got.size(), static_cast<std::size_t>(reals * (taps + 1))) << "job " << got_job;
  ASSERT_EQ(want.size(), got.size());
  for (std::size_t k = 0; k < got.size(); ++k) {
    SCOPED_TRACE("job " + std::to_string(got_job) + " realization " +
                 std::to_string(got[k].realization) + " tap " + std::to_string(got[k].tap));
    // Ordered by realization then tap, one row per (realization, tap): each tap exactly once.
    EXPECT_EQ(got[k].realization, static_cast<int>(k) / (taps + 1));
    EXPECT_EQ(got[k].tap, static_cast<int>(k) % (taps + 1));
    EXPECT_TRUE(same_bits(got[k].phi, want[k].phi)) << got[k].phi << " vs " << want[k].phi;
    EXPECT_TRUE(same_bits(got[k].kinetic_energy, want[k].kinetic_energy));
    EXPECT_TRUE(same_bits(got[k].max_overlap, want[k].max_overlap));
    EXPECT_EQ(got[k].pulse_steps, want[k].pulse_steps);
    EXPECT_EQ(got[k].settle_steps, want[k].settle_steps);
    const auto a = got_store.positions(got_job, got[k].realization, got[k].tap);
    const auto b = want_store.positions(want_job, want[k].realization, want[k].tap);
    ASSERT_TRUE(a && b);
    EXPECT_TRUE(same_points(*a, *b));
  }
}

TEST(SharedQueue, ThreeWorkersOneKilledOneStoppedPastItsLeaseFinishEveryTapOnceWithTheSameBits) {
  if (taplab::test::postgres_skipped()) GTEST_SKIP() << taplab::test::kPostgresSkipReason;
  TempDir dir;
  taplab::test::TestDatabase pg;
  const std::string url = pg.url();
  const int taps = 12, reals = 2, jobs_n = 3;
  const std::string lease = "3", every = "3";

  // The references: each scene run alone, uninterrupted, by `taplab run` on its own SQLite file.
  std::vector<json> scenes;
  std::vector<std::unique_ptr<Child>> refs;
  for (int j = 0; j < jobs_n; ++j) {
    scenes.push_back(tiny_scene(taps, reals, 21 + j));
    const std::string path = dir.file("scene" + std::to_string(j) + ".json");
    write_text(path, scenes.back().dump());
    refs.push_back(std::make_unique<Child>(
        std::vector<std::string>{taplab_binary(), "run", path, "--db",
                                 dir.file("ref" + std::to_string(j) + ".db")},
        dir.file("ref" + std::to_string(j) + ".log")));
  }

  Daemon daemon = start_daemon(url, dir.file("daemon.log"), {"--workers", "0"});
  ASSERT_TRUE(daemon.child);
  std::vector<std::int64_t> ids;
  for (const json& s : scenes) ids.push_back(submit(daemon.port, s));
  for (const auto id : ids) ASSERT_GT(id, 0);

  std::vector<std::unique_ptr<Child>> workers;
  for (int w = 0; w < 3; ++w)
    workers.push_back(std::make_unique<Child>(
        std::vector<std::string>{taplab_binary(), "worker", "--store", url, "--lease", lease,
                                 "--checkpoint-every", every},
        dir.file("worker" + std::to_string(w) + ".log")));

  const auto st = store::open_store(url);
  // Worker 0 is SIGKILLed in the middle of a task, a few taps in.
  std::optional<Held> killed;
  ASSERT_TRUE(wait_until(
      [&] {
        killed = held_by(*st, ids, workers[0]->pid());
        return killed && killed->taps_done >= 2;
      },
      120, std::chrono::milliseconds(20)))
      << workers[0]->log();
  workers[0]->kill_now();

  // Worker 1 is stopped (SIGSTOP) holding a task and stays stopped until another worker has
  // taken that task over, its lease having run out.
  std::optional<Held> stopped;
  ASSERT_TRUE(wait_until(
      [&] {
        stopped = held_by(*st, ids, workers[1]->pid());
        return stopped && stopped->taps_done >= 1;
      },
      120, std::chrono::milliseconds(20)))
      << workers[1]->log();
  workers[1]->signal(SIGSTOP);
  const bool taken_over = wait_until(
      [&] {
        for (const auto& t : st->tasks(stopped->job))
          if (t.realization == stopped->realization)
            return t.status != "running" || (t.worker && *t.worker != stopped->worker);
        return false;
      },
      120, std::chrono::milliseconds(50));
  workers[1]->signal(SIGCONT);
  EXPECT_TRUE(taken_over) << "the stopped worker's task was never claimed again";

  for (const auto id : ids) EXPECT_EQ(wait_ended(daemon.port, id, 300), "done") << daemon.child->log();

  // Every task was claimed again after the kill or the stop: at least one resume from a
  // checkpoint, and the stopped worker, when it woke, found its lease lost and wrote nothing more.
  std::string logs;
  for (auto& w : workers) logs += w->log();
  EXPECT_NE(logs.find("lost its lease"), std::string::npos) << workers[1]->log();
  int attempts = 0;
  for (const auto id : ids)
    for (const auto& t : st->tasks(id)) attempts += t.attempts;
  EXPECT_GE(attempts, jobs_n * reals + 2) << "the killed and the stopped tasks were claimed again";

  for (int w = 1; w < 3; ++w) {
    workers[w]->signal(SIGTERM);
    const auto status = workers[w]->wait_exit(60);
    EXPECT_TRUE(status && WIFEXITED(*status) && WEXITSTATUS(*status) == 0) << workers[w]->log();
  }
  daemon.child->signal(SIGTERM);
  EXPECT_TRUE(daemon.child->wait_exit(60).has_value());

  for (int j = 0; j < jobs_n; ++j) {
    const auto status = refs[j]->wait_exit(300);
    ASSERT_TRUE(status && WIFEXITED(*status) && WEXITSTATUS(*status) == 0) << refs[j]->log();
    const auto ref = store::open_store(dir.file("ref" + std::to_string(j) + ".db"));
    expect_same_run(*st, ids[j], *ref, 1, reals, taps);
  }
}

}  // namespace
}  // namespace taplab::server::test
