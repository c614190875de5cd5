// The HTTP routes (server/http/) on any request: an in-process taplab::server::Service (port 0,
// no workers, an SQLite store in a temporary directory that holds one finished job with taps and
// every observable, run by `taplab run`'s own code at start-up) is sent the input as raw bytes
// over a loopback socket -- request line, path, query, headers and body as the fuzzer writes
// them -- and every answer on the connection is read. A clean refusal is any 1xx-4xx answer, or
// 503 (the queue or the event streams are full). A finding: a crash or sanitizer report in the
// daemon, a 5xx other than 503, or no complete answer within kAnswerSeconds (a hang).
#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <string_view>
#include <thread>

#include "fuzz/finding.hpp"
#include "server/http/service.hpp"
#include "server/jobs/run_job.hpp"

using namespace taplab;
using fuzz::finding;

namespace {

constexpr double kAnswerSeconds = 20.0;

// A small job that finishes in a second: two realizations, three taps, every observable.
constexpr std::string_view kFinishedJob = R"({"seed": 1, "realizations": 2, "grains": {"count": 8},
 "box": {"side": 3.0},
 "protocol": {"type": "tap", "taps": 3, "pulse_duration": 0.01, "fluid_velocity": 2.0,
              "rest_criterion": "energy"},
 "observe": {"voronoi": {"taps": "all"}, "gr": {"taps": "all", "r_max": 1.5, "bins": 10},
             "forces": {"taps": "all"}, "displacements": {"taps": "all"},
             "heterogeneity": {"taps": "all", "cutoff": 1.2}, "correlations": {"taps": "all"},
             "msd": {"waiting_taps": 1}, "trajectories": {"grains": [0, 3]}}})";

struct Daemon {
  std::filesystem::path dir;
  std::unique_ptr<server::Service> service;
  std::thread thread;
  int port = 0;
};

Daemon* daemon_ = nullptr;

void start_daemon() {
  auto* d = new Daemon;
  char tmpl[] = "/tmp/taplab-fuzz-http-XXXXXX";
  if (!mkdtemp(tmpl)) finding("mkdtemp failed");
  d->dir = tmpl;
  const std::string db = (d->dir / "fuzz.db").string();
  const std::string scene = (d->dir / "finished.json").string();
  std::ofstream(scene) << kFinishedJob;
  server::RunOptions run;
  run.db = db;
  if (const int rc = server::run_command(scene, run); rc != 0)
    finding("the finished job for the store did not run: exit code " + std::to_string(rc));
  server::ServeOptions o;
  o.db = db;
  o.port = 0;
  o.workers = 0;
  o.max_queued_jobs = 50;
  d->service = std::make_unique<server::Service>(o);
  d->port = d->service->start();
  d->thread = std::thread([d] { d->service->run(); });
  daemon_ = d;
  // libFuzzer ends the process with exit(): the daemon is never stopped, its directory removed.
  std::atexit([] { std::error_code ignored; std::filesystem::remove_all(daemon_->dir, ignored); });
}

// libFuzzer's -timeout alarm (SIGALRM, every few seconds) interrupts poll and recv: EINTR is not
// the end of the wait.
bool wait_readable(int fd, std::chrono::steady_clock::time_point deadline) {
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) return false;
    pollfd p{fd, POLLIN, 0};
    const int n = poll(&p, 1, static_cast<int>(left.count()));
    if (n > 0) return true;
    if (n == 0 || errno != EINTR) return false;
  }
}

// Every answer in `in`: its status checked, framed by Content-Length. Stops at an answer whose
// length it cannot tell (chunked: an event stream, which stays open while its job runs).
void check_answers(std::string_view in, std::string_view request) {
  while (!in.empty()) {
    if (in.substr(0, 9) != "HTTP/1.1 " || in.size() < 12)
      finding("not an HTTP answer: '" + std::string(in.substr(0, 80)) + "'");
    const int status = std::atoi(std::string(in.substr(9, 3)).c_str());
    if (status >= 500 && status != 503)
      finding("HTTP " + std::to_string(status) + " for the request:\n" +
              std::string(request.substr(0, 2000)) + "\n---- answer:\n" +
              std::string(in.substr(0, 2000)));
    const std::size_t end = in.find("\r\n\r\n");
    if (end == std::string_view::npos) return;
    const std::string head(in.substr(0, end));
    std::string lower;
    for (char c : head) lower += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    const std::size_t cl = lower.find("\r\ncontent-length:");
    if (cl == std::string::npos) return;
    const std::size_t length = std::strtoull(head.c_str() + cl + 17, nullptr, 10);
    in.remove_prefix(std::min(in.size(), end + 4 + length));
  }
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  std::signal(SIGPIPE, SIG_IGN);
  start_daemon();
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view request(reinterpret_cast<const char*>(data), size);
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) finding("socket() failed");
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<std::uint16_t>(daemon_->port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) finding("cannot connect to the daemon");
  for (std::size_t sent = 0; sent < size;) {
    const ssize_t n = send(fd, data + sent, size - sent, MSG_NOSIGNAL);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;  // the daemon closed the connection (a refusal mid-request)
    sent += static_cast<std::size_t>(n);
  }
  shutdown(fd, SHUT_WR);  // the request ends here: the daemon reads no further
  std::string in;
  const auto deadline = std::chrono::steady_clock::now() +
                        std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                            std::chrono::duration<double>(kAnswerSeconds));
  bool eof = false, stream = false;
  char buf[65536];
  while (!eof && !stream) {
    if (!wait_readable(fd, deadline)) break;
    const ssize_t n = recv(fd, buf, sizeof buf, 0);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) eof = true;
    else in.append(buf, static_cast<std::size_t>(n));
    // An event stream answers 200 at once and stays open: read up to its first event, then go.
    stream = in.find("text/event-stream") != std::string::npos && in.find("\r\n\r\n") != std::string::npos;
  }
  close(fd);
  if (!eof && !stream) {
    // Where the daemon's threads are, for the report (gdb, when it is installed).
    const std::string gdb = "command -v gdb >/dev/null && gdb -p " + std::to_string(getpid()) +
                            " -batch -ex 'thread apply all bt' 1>&2 2>/dev/null";
    if (std::system(gdb.c_str()) != 0) std::fprintf(stderr, "(no gdb: no thread stacks)\n");
    finding("no complete answer within " + std::to_string(kAnswerSeconds) + " s for the request:\n" +
            std::string(request.substr(0, 2000)) + "\n---- answered so far:\n" + in.substr(0, 2000));
  }
  check_answers(in, request);
  return 0;
}
