// The command line explains itself: --version (the version /v1/health and /metrics report too)
// and `taplab COMMAND --help` for every command.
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
                                "sweep", "status", "cancel"}) {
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

}  // namespace
}  // namespace taplab::server::test
