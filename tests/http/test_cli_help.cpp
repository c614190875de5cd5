// The command line explains itself: --version (the version /v1/health and /metrics report too),
// `taplab COMMAND --help` for every command, a daemon it cannot reach named with what to do about
// it, a followed job's place in the queue and time left, and `taplab status` as a table.
#include "tests/http/helpers.hpp"

namespace taplab::server::test {
namespace {

struct Output {
  int exit = -1;
  std::string text;
};

Output run_cli(const TempDir& dir, const std::vector<std::string>& args) {
  std::vector<std::string> argv{taplab_binary()};
  argv.insert(argv.end(), args.begin(), args.end());
  const std::string log = dir.file("cli.log");
  std::filesystem::remove(log);
  Child c(argv, log);
  const auto status = c.wait_exit(30);
  Output o;
  if (status && WIFEXITED(*status)) o.exit = WEXITSTATUS(*status);
  o.text = read_text(log);
  return o;
}

TEST(CommandLine, VersionAndEveryCommandsHelp) {
  TempDir dir;
  const Output v = run_cli(dir, {"--version"});
  EXPECT_EQ(v.exit, 0);
  EXPECT_EQ(v.text, std::string("taplab ") + TAPLAB_VERSION + "\n");
  for (const std::string cmd : {"run", "validate", "analyze", "serve", "worker", "health", "token", "submit",
                                "watch", "sweep", "status", "cancel"}) {
    const Output h = run_cli(dir, {cmd, "--help"});
    EXPECT_EQ(h.exit, 0) << cmd << ": " << h.text;
    EXPECT_NE(h.text.find("  taplab " + cmd), std::string::npos) << cmd << ": " << h.text;
    EXPECT_EQ(h.text.find("unknown option"), std::string::npos) << cmd << ": " << h.text;
  }
  const Output unknown = run_cli(dir, {"frobnicate", "--help"});
  EXPECT_EQ(unknown.exit, 2);
  EXPECT_NE(unknown.text.find("no command frobnicate"), std::string::npos) << unknown.text;
}

TEST(CommandLine, TheDaemonReportsTheSameVersion) {
  TempDir dir;
  Daemon d = start_daemon(dir.file("lab.db"), dir.file("daemon.log"), {"--workers", "0"});
  ASSERT_TRUE(d.child);
  const json health = json::parse(http_get(d.port, "/v1/health").body);
  EXPECT_EQ(health.value("version", ""), TAPLAB_VERSION);
  EXPECT_EQ(health.value("store", ""), "sqlite");
  EXPECT_NE(http_get(d.port, "/metrics").body.find(std::string("taplab_build_info{version=\"") + TAPLAB_VERSION + "\"} 1"),
            std::string::npos);
}

std::string url_of(int port) { return "http://127.0.0.1:" + std::to_string(port); }

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  return lines;
}

TEST(CommandLine, AnUnreachableDaemonIsNamedWithItsUrlAndAHint) {
  TempDir dir;
  const std::string server = url_of(free_port());  // nothing listens there
  const std::vector<std::vector<std::string>> calls{{"status"}, {"status", "3"}, {"watch", "3"}, {"cancel", "3"},
                                                    {"health"}};
  for (auto args : calls) {
    args.insert(args.end(), {"--server", server});
    const Output o = run_cli(dir, args);
    EXPECT_EQ(o.exit, 1) << args[0] << ": " << o.text;
    EXPECT_NE(o.text.find("cannot reach the taplab service at " + server + "/v1/"), std::string::npos) << o.text;
    EXPECT_NE(o.text.find("Connection error (could not connect: nothing is listening there"), std::string::npos)
        << o.text;
    EXPECT_NE(o.text.find("hint: start one with `taplab serve`"), std::string::npos) << o.text;
    EXPECT_NE(o.text.find("--server URL or TAPLAB_SERVER"), std::string::npos) << o.text;
  }
  // The URL tried is the one TAPLAB_SERVER gives when --server is absent.
  ::setenv("TAPLAB_SERVER", server.c_str(), 1);
  const Output from_env = run_cli(dir, {"status"});
  ::unsetenv("TAPLAB_SERVER");
  EXPECT_EQ(from_env.exit, 1);
  EXPECT_NE(from_env.text.find("at " + server + "/v1/jobs?limit=100: "), std::string::npos) << from_env.text;
}

TEST(CommandLine, AFollowedJobInTheQueueSaysItsPosition) {
  TempDir dir;
  Daemon d = start_daemon(dir.file("lab.db"), dir.file("daemon.log"), {"--workers", "0"});  // nothing leaves the queue
  ASSERT_TRUE(d.child);
  const std::int64_t first = submit(d.port, tiny_scene(2));
  const std::int64_t second = submit(d.port, tiny_scene(2));
  const std::string scene = dir.file("scene.json");
  write_text(scene, tiny_scene(2).dump());
  Child third({taplab_binary(), "submit", scene, "--server", url_of(d.port), "--follow"}, dir.file("third.log"));
  EXPECT_TRUE(wait_until([&] { return third.log().find("queued: position 3 of 3 in the queue (2 ahead)") !=
                                      std::string::npos; }, 20.0))
      << third.log();
  Child watch_second({taplab_binary(), "watch", std::to_string(second), "--server", url_of(d.port)},
                     dir.file("second.log"));
  EXPECT_TRUE(wait_until([&] { return watch_second.log().find("job " + std::to_string(second) +
                                                              " queued: position 2 of 3 in the queue (1 ahead)") !=
                                      std::string::npos; }, 20.0))
      << watch_second.log();
  // The oldest leaves the queue: the others move up, and say so.
  EXPECT_EQ(http_delete(d.port, "/v1/jobs/" + std::to_string(first)).status, 202);
  EXPECT_TRUE(wait_until([&] { return third.log().find("queued: position 2 of 2 in the queue (1 ahead)") !=
                                      std::string::npos; }, 20.0))
      << third.log();
}

TEST(CommandLine, AFollowedRunningJobShowsItsEta) {
  TempDir dir;
  Daemon d = start_daemon(dir.file("lab.db"), dir.file("daemon.log"), {"--workers", "1"});
  ASSERT_TRUE(d.child);
  const std::string scene = dir.file("scene.json");
  write_text(scene, tiny_scene(8).dump());
  Child follow({taplab_binary(), "submit", scene, "--server", url_of(d.port), "--follow"}, dir.file("follow.log"));
  const auto status = follow.wait_exit(180);
  ASSERT_TRUE(status.has_value()) << follow.log();
  EXPECT_TRUE(WIFEXITED(*status) && WEXITSTATUS(*status) == 0) << follow.log();
  const std::string log = follow.log();
  // Before any record: the prediction; after three records seen: the measured rate; the last
  // record has nothing left to wait for.
  EXPECT_NE(log.find(" running: ETA "), std::string::npos) << log;
  int predicted = 0, measured = 0, taps = 0;
  for (const std::string& l : lines_of(log)) {
    if (l.find(" tap ") == std::string::npos || l.find("phi = ") == std::string::npos) continue;
    ++taps;
    predicted += l.find("  ETA ") != std::string::npos && l.find("(predicted)") != std::string::npos;
    measured += l.find("  ETA ") != std::string::npos && l.find("(measured)") != std::string::npos;
    if (l.find("100%") != std::string::npos) {
      EXPECT_EQ(l.find("ETA"), std::string::npos) << l;
    }
  }
  EXPECT_EQ(taps, 9) << log;  // tap 0 and 8 taps
  EXPECT_GE(predicted, 1) << log;
  EXPECT_GE(measured, 1) << log;
  EXPECT_EQ(predicted + measured, taps - 1) << log;
}

TEST(CommandLine, StatusIsAnAlignedTableUnlessJsonIsAsked) {
  TempDir dir;
  Daemon d = start_daemon(dir.file("lab.db"), dir.file("daemon.log"), {"--workers", "0"});
  ASSERT_TRUE(d.child);
  const std::int64_t small = submit(d.port, tiny_scene(3));
  const std::int64_t pair = submit(d.port, tiny_scene(12, 2));
  const Output table = run_cli(dir, {"status", "--server", url_of(d.port)});
  ASSERT_EQ(table.exit, 0) << table.text;
  const std::vector<std::string> lines = lines_of(table.text);
  ASSERT_EQ(lines.size(), 3u) << table.text;  // the header, then newest first
  const std::string& header = lines[0];
  std::map<std::string, std::size_t> column;
  ASSERT_EQ(header.rfind(" ETA"), header.size() - 4) << header;  // the last column
  for (const std::string name : {"STATE", "TAPS", "OWNER", "CREATED", "ETA"}) {
    ASSERT_NE(header.find(" " + name), std::string::npos) << header;
    column[name] = header.find(" " + name) + 1;
  }
  ASSERT_EQ(header.find("ID"), header.find_first_not_of(' ')) << header;
  // Every cell starts under its heading (the id is right-aligned under ID).
  const std::vector<std::pair<std::int64_t, std::string>> rows{{pair, "0/24"}, {small, "0/3"}};
  for (std::size_t r = 0; r < rows.size(); ++r) {
    const std::string& row = lines[r + 1];
    EXPECT_EQ(std::stoll(row.substr(0, header.find("ID") + 2)), rows[r].first) << header << "\n" << row;
    EXPECT_EQ(row.substr(column["STATE"], 7), "queued ") << header << "\n" << row;
    EXPECT_EQ(row.substr(column["TAPS"], rows[r].second.size() + 1), rows[r].second + " ") << header << "\n" << row;
    EXPECT_EQ(row.substr(column["OWNER"], 2), "- ") << header << "\n" << row;
    EXPECT_EQ(row.substr(column["CREATED"], 2), "20") << header << "\n" << row;
    EXPECT_EQ(row[column["CREATED"] - 1], ' ') << row;
    EXPECT_EQ(row.substr(column["ETA"], 1), "~") << header << "\n" << row;  // the prediction, once started
  }
  // --json: the service's list, for scripts.
  const Output list = run_cli(dir, {"status", "--json", "--server", url_of(d.port)});
  ASSERT_EQ(list.exit, 0) << list.text;
  const json doc = json::parse(list.text, nullptr, false);
  ASSERT_FALSE(doc.is_discarded()) << list.text;
  EXPECT_EQ(doc["jobs"].size(), 2u);
  EXPECT_EQ(doc["total"], 2);
  // One job: its row and a line per realization.
  const Output one = run_cli(dir, {"status", std::to_string(pair), "--server", url_of(d.port)});
  ASSERT_EQ(one.exit, 0) << one.text;
  EXPECT_EQ(lines_of(one.text).size(), 4u) << one.text;
  EXPECT_NE(one.text.find("realization 1: queued, 0/12 taps, 0 attempt(s)"), std::string::npos) << one.text;
}

}  // namespace
}  // namespace taplab::server::test
