// Shared by the server tests: the backends a test runs on, temporary directories, tiny scenes,
// an in-process service on an ephemeral loopback port, child processes of the real `taplab`
// binary (fork/exec, always killed in the destructor), and HTTP polling with deadlines. Every wait
// here is bounded in time and in the number of rounds; nothing asserts on how long anything took.
#pragma once

#include "tests/common/temp_dir.hpp"
#include "tests/store/helpers.hpp"  // the backends: BackendTest, TAPLAB_ON_EVERY_BACKEND

#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <sys/wait.h>
#include <unistd.h>

#include <bit>
#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <system_error>
#include <thread>
#include <vector>

#include <httplib.h>
#include <nlohmann/json.hpp>

#include "server/http/service.hpp"
#include "store/codec.hpp"
#include "store/store.hpp"

namespace taplab::server::test {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

// ---- The backends
//
// A test of the service holds for every store (`ServeOptions::db` and `taplab serve --store` take
// any location store::open_store opens): it is a TEST_P of a suite whose fixture derives from
// ServiceTest, instantiated with TAPLAB_ON_EVERY_BACKEND(Suite), as the store's own tests are
// (tests/store/helpers.hpp). It runs once per backend, named Suite.Test/Sqlite and
// Suite.Test/Postgresql. fresh_location() is a new, empty store of the test's backend (an SQLite
// file in a temporary directory, or a database of its own on the test server), kept until the
// test ends: the service is given it, and the test reads it only through
// store::open_store(location). A test of SQLite itself (its files, its WAL) stays a plain TEST,
// on a file, and says so.

using store::test::Backend;
using ServiceTest = store::test::BackendTest;

// ---- Temporary files

using taplab::test::TempDir;  // tests/common/temp_dir.hpp

inline std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

inline void write_text(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
  if (!out) throw std::runtime_error("cannot write " + path);
}

// ---- Scenes

// 40 grains on a 4 cm base: the preparation takes about half a second, a tap well under one. The
// measuring slab is thinned (0.5 d off each end) so that so thin a pack still has a bulk Phi.
// `velocity` 5 cm/s with a 0.01 s pulse lifts the pack, so Phi changes from tap to tap. The rest
// criterion is the paper's energy bound, not the default: these tests exercise the service, and
// the energy bound ends a tap several times sooner (the criteria are tested in tests/engine).
inline json tiny_scene(int taps, int realizations = 1, std::uint64_t seed = 1,
                       double velocity = 5.0, double pulse = 0.01) {
  return json{{"seed", seed},
              {"realizations", realizations},
              {"grains", {{"count", 40}}},
              {"box", {{"side", 4.0}}},
              {"fluid", {{"gamma", 100.0}}},
              {"measure", {{"slab_bottom", 0.5}, {"slab_top", 0.5}}},
              {"protocol",
               {{"taps", taps}, {"pulse_duration", pulse}, {"fluid_velocity", velocity},
                {"rest_criterion", "energy"}}}};
}

// ---- Polling

// Calls pred() until it returns true, at most `seconds` of wall time and at most
// seconds / poll + 1 rounds. Returns whether it did.
inline bool wait_until(const std::function<bool()>& pred, double seconds,
                       std::chrono::milliseconds poll = std::chrono::milliseconds(20)) {
  const auto deadline = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                           std::chrono::duration<double>(seconds));
  const long rounds = static_cast<long>(seconds * 1000.0 / static_cast<double>(poll.count())) + 1;
  for (long k = 0; k <= rounds; ++k) {
    if (pred()) return true;
    if (Clock::now() >= deadline) return false;
    std::this_thread::sleep_for(poll);
  }
  return pred();
}

// ---- HTTP

inline std::unique_ptr<httplib::Client> client(int port, int read_timeout_s = 30) {
  auto cli = std::make_unique<httplib::Client>("127.0.0.1", port);
  cli->set_connection_timeout(5);
  cli->set_read_timeout(read_timeout_s);
  cli->set_write_timeout(30);
  return cli;
}

struct Reply {
  int status = 0;  // 0: the request did not complete (transport error)
  std::string body;
  httplib::Headers headers;
  json doc;  // the body parsed, when it is JSON
  bool ok() const { return status != 0; }
  std::string header(const std::string& name) const {
    const auto it = headers.find(name);
    return it == headers.end() ? "" : it->second;
  }
};

inline Reply to_reply(const httplib::Result& res) {
  Reply r;
  if (!res) return r;
  r.status = res->status;
  r.body = res->body;
  r.headers = res->headers;
  r.doc = json::parse(r.body, nullptr, /*allow_exceptions=*/false);
  return r;
}

inline Reply http_get(int port, const std::string& path) {
  auto cli = client(port);
  return to_reply(cli->Get(path));
}
inline Reply http_post(int port, const std::string& path, const std::string& body,
                       const std::string& type = "application/json") {
  auto cli = client(port);
  return to_reply(cli->Post(path, body, type));
}
inline Reply http_delete(int port, const std::string& path) {
  auto cli = client(port);
  return to_reply(cli->Delete(path));
}

// Any method on a path, through the client library (which sends a body, with its length, only
// when one is given).
inline Reply http_request(int port, const std::string& method, const std::string& path,
                          const std::string& body = {}) {
  auto cli = client(port);
  httplib::Request rq;
  rq.method = method;
  rq.path = path;
  if (!body.empty()) {
    rq.body = body;
    rq.set_header("Content-Type", "application/json");
  }
  return to_reply(cli->send(rq));
}

// Bytes written to the service as they are, and everything it answers until it closes (or 10 s):
// for requests the client library would not send.
inline std::string raw_exchange(int port, const std::string& bytes) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) throw std::runtime_error("socket failed");
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = htons(static_cast<std::uint16_t>(port));
  timeval tv{10, 0};
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  std::string out;
  if (connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0 &&
      send(fd, bytes.data(), bytes.size(), MSG_NOSIGNAL) == static_cast<ssize_t>(bytes.size())) {
    char buf[4096];
    for (ssize_t n; (n = recv(fd, buf, sizeof buf, 0)) > 0;) out.append(buf, static_cast<std::size_t>(n));
  }
  close(fd);
  return out;
}

// Submits a scene; fails the test unless it is accepted. Returns the job id.
inline std::int64_t submit(int port, const json& scene) {
  const Reply r = http_post(port, "/v1/jobs", scene.dump());
  EXPECT_EQ(r.status, 201) << r.body;
  if (r.status != 201) return 0;
  return r.doc.at("id").get<std::int64_t>();
}

inline bool ended(const std::string& status) {
  return status == "done" || status == "failed" || status == "cancelled";
}

// GETs the job until its status satisfies `want` (bounded); returns the last status seen.
inline std::string wait_job(int port, std::int64_t id, const std::function<bool(const json&)>& want,
                            double seconds) {
  std::string last;
  wait_until(
      [&] {
        const Reply r = http_get(port, "/v1/jobs/" + std::to_string(id));
        if (r.status != 200) return false;
        last = r.doc.value("status", "");
        return want(r.doc);
      },
      seconds, std::chrono::milliseconds(50));
  return last;
}

inline std::string wait_ended(int port, std::int64_t id, double seconds) {
  return wait_job(port, id, [](const json& j) { return ended(j.value("status", "")); }, seconds);
}

// One Server-Sent Event.
struct SseEvent {
  std::string event;
  json data;
};

// Reads /v1/jobs/{id}/events until the server ends the stream (or `seconds` pass, in which case
// *finished stays false). Returns the events in order.
inline std::vector<SseEvent> read_events(int port, std::int64_t id, double seconds,
                                         bool* finished, int* status = nullptr) {
  std::vector<SseEvent> events;
  std::string buffer;
  const auto deadline = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                           std::chrono::duration<double>(seconds));
  bool timed_out = false;
  auto cli = client(port, static_cast<int>(seconds) + 1);
  auto res = cli->Get("/v1/jobs/" + std::to_string(id) + "/events",
                      [&](const char* data, std::size_t n) {
                        buffer.append(data, n);
                        for (std::size_t end; (end = buffer.find("\n\n")) != std::string::npos;) {
                          SseEvent ev{"message", nullptr};
                          std::string payload;
                          std::istringstream lines(buffer.substr(0, end));
                          for (std::string l; std::getline(lines, l);) {
                            if (l.rfind("event: ", 0) == 0) ev.event = l.substr(7);
                            else if (l.rfind("data: ", 0) == 0) payload += l.substr(6);
                          }
                          buffer.erase(0, end + 2);
                          ev.data = json::parse(payload, nullptr, false);
                          events.push_back(std::move(ev));
                        }
                        if (Clock::now() > deadline) {
                          timed_out = true;
                          return false;
                        }
                        return true;
                      });
  if (status) *status = res ? res->status : 0;
  *finished = res && !timed_out && buffer.empty();
  return events;
}

// Prometheus text: "name{labels} value" -> value (comments skipped).
inline std::map<std::string, double> parse_metrics(const std::string& text) {
  std::map<std::string, double> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) {
    if (line.empty() || line[0] == '#') continue;
    const auto space = line.rfind(' ');
    if (space == std::string::npos) continue;
    out[line.substr(0, space)] = std::stod(line.substr(space + 1));
  }
  return out;
}

// ---- An in-process service on an ephemeral loopback port, run() on its own thread.

// The service's store is `location` (any location store::open_store opens); dir() is a
// temporary directory of its own, for the files a test writes beside it (logs, scenes).
class LiveService {
 public:
  LiveService(ServeOptions opt, const std::string& location) : dir_() {
    opt.db = location;
    opt.bind = "127.0.0.1";
    opt.port = 0;
    opt_ = opt;
    service_ = std::make_unique<Service>(opt_);
    port_ = service_->start();
    thread_ = std::thread([this] { service_->run(); });
    // cpp-httplib 0.11 has no wait_until_ready(): poll is_running() (bounded).
    if (!wait_until([this] { return service_->running(); }, 10.0, std::chrono::milliseconds(2)))
      ADD_FAILURE() << "the service did not start listening";
  }
  ~LiveService() { shutdown(); }
  LiveService(const LiveService&) = delete;
  LiveService& operator=(const LiveService&) = delete;

  // Stops the HTTP server and the workers (running taps finish and checkpoint).
  void shutdown() {
    if (!service_) return;
    service_->stop();
    if (thread_.joinable()) thread_.join();
    service_.reset();
  }

  int port() const { return port_; }
  const std::string& db() const { return opt_.db; }  // the store's location
  const TempDir& dir() const { return dir_; }

 private:
  TempDir dir_;
  ServeOptions opt_;
  std::unique_ptr<Service> service_;
  std::thread thread_;
  int port_ = 0;
};

inline ServeOptions serve_options(int workers, int max_queued = 1000,
                                  std::size_t max_body = 64u << 20, int checkpoint_every = 5) {
  ServeOptions o;
  o.workers = workers;
  o.max_queued_jobs = max_queued;
  o.max_body_bytes = max_body;
  o.checkpoint_every = checkpoint_every;
  o.http_threads = 16;
  return o;
}

// ---- Child processes

// A loopback port nobody listens on right now: bind port 0, read it back, close. Another process
// could take it before the child binds; start_daemon() retries with a new port when that happens.
inline int free_port() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) throw std::runtime_error("socket failed");
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  socklen_t len = sizeof addr;
  if (bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 ||
      getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) != 0) {
    close(fd);
    throw std::runtime_error("cannot bind an ephemeral loopback port");
  }
  const int port = ntohs(addr.sin_port);
  close(fd);
  return port;
}

// A child process (fork + execv), stdout and stderr appended to a log file. The destructor
// SIGKILLs it if it still runs and always reaps it.
class Child {
 public:
  Child(const std::vector<std::string>& argv, const std::string& log_path) : log_(log_path) {
    // Everything the child needs is prepared before fork: after it, only async-signal-safe calls.
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    const int fd = open(log_path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
    if (fd < 0) throw std::runtime_error("cannot open " + log_path);
    pid_ = fork();
    if (pid_ < 0) {
      close(fd);
      throw std::runtime_error("fork failed");
    }
    if (pid_ == 0) {
      dup2(fd, 1);
      dup2(fd, 2);
      // The test runner's blocked signals must not leak into the daemon.
      sigset_t none;
      sigemptyset(&none);
      sigprocmask(SIG_SETMASK, &none, nullptr);
      execv(args[0], args.data());
      _exit(127);
    }
    close(fd);
  }
  ~Child() {
    if (pid_ > 0 && !exit_status_) {
      ::kill(pid_, SIGKILL);
      int st = 0;
      waitpid(pid_, &st, 0);
    }
  }
  Child(const Child&) = delete;
  Child& operator=(const Child&) = delete;

  pid_t pid() const { return pid_; }
  void signal(int sig) const {
    if (pid_ > 0 && !exit_status_) ::kill(pid_, sig);
  }
  // True while it has not exited (reaps it if it has).
  bool alive() {
    if (exit_status_) return false;
    int st = 0;
    const pid_t r = waitpid(pid_, &st, WNOHANG);
    if (r == pid_) {
      exit_status_ = st;
      return false;
    }
    return true;
  }
  // Waits up to `seconds` for it to exit; returns the raw wait status, or nullopt if it still runs.
  std::optional<int> wait_exit(double seconds) {
    wait_until([this] { return !alive(); }, seconds, std::chrono::milliseconds(10));
    return exit_status_;
  }
  // SIGKILL and reap.
  void kill_now() {
    signal(SIGKILL);
    if (!exit_status_) {
      int st = 0;
      waitpid(pid_, &st, 0);
      exit_status_ = st;
    }
  }
  std::string log() const { return read_text(log_); }

 private:
  pid_t pid_ = -1;
  std::optional<int> exit_status_;
  std::string log_;
};

inline std::string taplab_binary() { return TAPLAB_BINARY; }

// `taplab serve --store LOCATION` on a free loopback port, ready when /v1/health answers 200.
// Retries with another port if the child exits at start (its port was taken meanwhile).
struct Daemon {
  std::unique_ptr<Child> child;
  int port = 0;
};

inline Daemon start_daemon(const std::string& location, const std::string& log_path,
                           const std::vector<std::string>& extra = {}) {
  for (int attempt = 0; attempt < 5; ++attempt) {
    Daemon d;
    d.port = free_port();
    std::vector<std::string> argv{taplab_binary(), "serve",     "--store", location,
                                  "--bind",        "127.0.0.1", "--port",  std::to_string(d.port)};
    argv.insert(argv.end(), extra.begin(), extra.end());
    d.child = std::make_unique<Child>(argv, log_path);
    const bool up = wait_until(
        [&] {
          if (!d.child->alive()) return true;
          return http_get(d.port, "/v1/health").status == 200;
        },
        15.0, std::chrono::milliseconds(25));
    if (up && d.child->alive()) return d;
  }
  ADD_FAILURE() << "taplab serve did not start; log:\n" << read_text(log_path);
  return {};
}

// ---- Store reads, through a connection of their own to the store at `location`

inline std::vector<engine::TapRecord> store_taps(const std::string& location, std::int64_t job,
                                                 std::optional<int> realization = {}) {
  return store::open_store(location)->taps(job, realization);
}

inline int taps_recorded(const std::string& location, std::int64_t job, int realization) {
  return static_cast<int>(store_taps(location, job, realization).size());
}

inline bool same_bits(double a, double b) {
  return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b);
}

inline bool same_points(const std::vector<engine::Vec3>& a, const std::vector<engine::Vec3>& b) {
  if (a.size() != b.size()) return false;
  for (std::size_t k = 0; k < a.size(); ++k)
    if (!same_bits(a[k].x, b[k].x) || !same_bits(a[k].y, b[k].y) || !same_bits(a[k].z, b[k].z))
      return false;
  return true;
}

}  // namespace taplab::server::test
