// Faults of the embedded store under the real daemon: a disk that fills (the daemon's file-size
// limit lowered under it, which fails its writes as a full disk does) and a write-ahead log deleted
// between two runs. Nothing already stored is lost, the daemon stays up and answers, and the work
// resumes with the same bits once the fault is gone. SQLite's own files: SQLite only.
#include <sys/resource.h>

#include "store/store.hpp"
#include "tests/http/helpers.hpp"

namespace taplab::server::test {
namespace {

bool exited_ok(const std::optional<int>& status) {
  return status && WIFEXITED(*status) && WEXITSTATUS(*status) == 0;
}

// The reference: the scene run alone, uninterrupted, by `taplab run` on its own file.
std::string reference_run(const TempDir& dir, const json& scene, const std::string& name) {
  const std::string scene_path = dir.file(name + ".json"), db = dir.file(name + ".db");
  write_text(scene_path, scene.dump());
  Child run({taplab_binary(), "run", scene_path, "--db", db}, dir.file(name + ".log"));
  EXPECT_TRUE(exited_ok(run.wait_exit(180))) << run.log();
  return db;
}

void expect_same_bits(const std::string& got_db, std::int64_t got_job, const std::string& want_db,
                      int taps) {
  const auto got = store::open_store(got_db), want = store::open_store(want_db);
  const auto a = got->taps(got_job), b = want->taps(1);
  ASSERT_EQ(a.size(), static_cast<std::size_t>(taps + 1)) << "every tap exactly once";
  ASSERT_EQ(b.size(), a.size());
  for (std::size_t k = 0; k < a.size(); ++k) {
    SCOPED_TRACE("tap " + std::to_string(a[k].tap));
    EXPECT_EQ(a[k].tap, static_cast<int>(k));
    EXPECT_TRUE(same_bits(a[k].phi, b[k].phi)) << a[k].phi << " vs " << b[k].phi;
    EXPECT_TRUE(same_bits(a[k].kinetic_energy, b[k].kinetic_energy));
    EXPECT_EQ(a[k].settle_steps, b[k].settle_steps);
    const auto pa = got->positions(got_job, 0, a[k].tap), pb = want->positions(1, 0, b[k].tap);
    ASSERT_TRUE(pa && pb);
    EXPECT_TRUE(same_points(*pa, *pb));
  }
}

// PRAGMA integrity_check by the sqlite3 shell (scripts/setup.sh installs it).
std::string integrity_check(const std::string& db) {
  std::string out;
  if (FILE* p = popen(("sqlite3 '" + db + "' 'PRAGMA integrity_check'").c_str(), "r")) {
    char buf[256];
    while (fgets(buf, sizeof buf, p)) out += buf;
    pclose(p);
  }
  while (!out.empty() && out.back() == '\n') out.pop_back();
  return out;
}

bool set_file_size_limit(pid_t pid, rlim_t bytes) {
  rlimit now{};
  if (prlimit(pid, RLIMIT_FSIZE, nullptr, &now) != 0) return false;
  rlimit want = now;
  want.rlim_cur = bytes;  // the soft limit only: it can be raised again without privileges
  return prlimit(pid, RLIMIT_FSIZE, &want, nullptr) == 0;
}

TEST(StoreFaults, AFullDiskHoldsTheTapsNotTheDaemonAndTheJobResumesWithTheSameBits) {
  TempDir dir;
  const int taps = 16;
  const json scene = tiny_scene(taps, 1, 7);
  const std::string ref = reference_run(dir, scene, "reference");

  const std::string db = dir.file("lab.db");
  Daemon d = start_daemon(db, dir.file("daemon.log"),
                          {"--workers", "1", "--checkpoint-every", "2", "--lease", "3"});
  ASSERT_TRUE(d.child);
  const std::int64_t first = submit(d.port, tiny_scene(3, 1, 5));
  ASSERT_EQ(wait_ended(d.port, first, 120), "done");
  const Reply phi_before = http_get(d.port, "/v1/jobs/" + std::to_string(first) + "/phi");
  ASSERT_EQ(phi_before.status, 200);

  const std::int64_t job = submit(d.port, scene);
  ASSERT_TRUE(wait_until([&] { return taps_recorded(db, job, 0) >= 4; }, 120)) << d.child->log();
  // The disk fills: from now on every write of the daemon past 4 KB into a file fails.
  ASSERT_TRUE(set_file_size_limit(d.child->pid(), 4096));
  std::this_thread::sleep_for(std::chrono::seconds(2));
  const int held = taps_recorded(db, job, 0);
  std::this_thread::sleep_for(std::chrono::seconds(3));
  EXPECT_EQ(taps_recorded(db, job, 0), held) << "taps were stored while nothing could be written";

  // The daemon stays up and answers: reads as before, a submission refused with 503.
  EXPECT_TRUE(d.child->alive());
  EXPECT_EQ(http_get(d.port, "/v1/health").status, 200);
  const Reply phi_full = http_get(d.port, "/v1/jobs/" + std::to_string(first) + "/phi");
  EXPECT_EQ(phi_full.status, 200);
  EXPECT_EQ(phi_full.body, phi_before.body);
  const Reply refused = http_post(d.port, "/v1/jobs", tiny_scene(3, 1, 9).dump());
  EXPECT_EQ(refused.status, 503) << refused.body;
  EXPECT_NE(refused.body.find("store unavailable"), std::string::npos) << refused.body;

  // Space returns: the job resumes from its checkpoint and ends with the uninterrupted run's bits.
  ASSERT_TRUE(set_file_size_limit(d.child->pid(), RLIM_INFINITY));
  EXPECT_EQ(wait_ended(d.port, job, 180), "done") << d.child->log();
  EXPECT_EQ(http_get(d.port, "/v1/jobs/" + std::to_string(first) + "/phi").body, phi_before.body);
  const std::int64_t after = submit(d.port, tiny_scene(2, 1, 11));
  EXPECT_GT(after, 0);
  EXPECT_EQ(wait_ended(d.port, after, 120), "done");
  d.child->signal(SIGTERM);
  EXPECT_TRUE(exited_ok(d.child->wait_exit(60))) << d.child->log();
  expect_same_bits(db, job, ref, taps);
  EXPECT_EQ(integrity_check(db), "ok");
}

TEST(StoreFaults, AWriteAheadLogDeletedAfterACrashLosesOnlyWhatItHeldAndTheJobEndsWithTheSameBits) {
  TempDir dir;
  const int taps = 24;
  const json scene = tiny_scene(taps, 1, 13);
  const std::string ref = reference_run(dir, scene, "reference");

  const std::string db = dir.file("lab.db");
  const std::vector<std::string> flags{"--workers", "1", "--checkpoint-every", "3"};
  // A first daemon runs a few taps and stops cleanly: its log is copied into the database file
  // and removed, so the job and those taps are in the file itself.
  Daemon d = start_daemon(db, dir.file("first.log"), flags);
  ASSERT_TRUE(d.child);
  const std::int64_t job = submit(d.port, scene);
  ASSERT_TRUE(wait_until([&] { return taps_recorded(db, job, 0) >= 4; }, 120)) << d.child->log();
  d.child->signal(SIGTERM);
  ASSERT_TRUE(exited_ok(d.child->wait_exit(60))) << d.child->log();
  // A second one goes on and is killed; its log, with whatever it had not yet copied into the
  // file, is deleted.
  Daemon second = start_daemon(db, dir.file("second.log"), flags);
  ASSERT_TRUE(second.child);
  ASSERT_TRUE(wait_until([&] { return taps_recorded(db, job, 0) >= 12; }, 120)) << second.child->log();
  second.child->kill_now();
  std::error_code ec;
  std::filesystem::remove(db + "-wal", ec);
  std::filesystem::remove(db + "-shm", ec);
  {
    const auto st = store::open_store(db);
    ASSERT_TRUE(st->job(job).has_value()) << "the job was in the database file";
  }

  Daemon third = start_daemon(db, dir.file("third.log"), flags);
  ASSERT_TRUE(third.child);
  EXPECT_EQ(wait_ended(third.port, job, 180), "done") << third.child->log();
  third.child->signal(SIGTERM);
  EXPECT_TRUE(exited_ok(third.child->wait_exit(60))) << third.child->log();
  expect_same_bits(db, job, ref, taps);
  EXPECT_EQ(integrity_check(db), "ok");
}

}  // namespace
}  // namespace taplab::server::test
