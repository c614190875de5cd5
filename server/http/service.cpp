#include "server/http/service.hpp"

#include <csignal>
#include <pthread.h>
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sched.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <charconv>
#include <chrono>
#include <cmath>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <thread>

#include <httplib.h>
#include <nlohmann/json.hpp>

#include "api/scene_json.hpp"
#include "server/jobs/cost.hpp"
#include "server/http/support.hpp"
#include "server/log.hpp"
#include "server/status_error.hpp"
#include "store/sqlite/sqlite_store.hpp"
#include "store/store.hpp"

namespace taplab::server {

using namespace http;

namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

thread_local Clock::time_point request_started;

}  // namespace

Service::Service(ServeOptions options) : opt_(std::move(options)) {
  cpu_set_t allowed;
  CPU_ZERO(&allowed);
  cores_ = sched_getaffinity(0, sizeof allowed, &allowed) == 0
               ? CPU_COUNT(&allowed)
               : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  WorkerOptions wo;
  wo.db = opt_.db;
  wo.workers = opt_.workers;
  wo.threads_per_worker = opt_.threads_per_worker;
  wo.checkpoint_every = opt_.checkpoint_every;
  wo.lease_seconds = opt_.lease_seconds;
  wo.before_tap_for_tests = opt_.before_tap_for_tests;
  if (opt_.wal_checkpoint_seconds > 0) wo.wal_autocheckpoint = kDaemonWalAutocheckpointPages;
  host_prefix_ = host_worker_prefix();
  wo.id_prefix = process_worker_prefix();
  workers_ = std::make_unique<WorkerPool>(wo, metrics_);
  http_ = std::make_unique<httplib::Server>();
  routes();
}

Service::~Service() { stop(); }

int Service::start() {
  // Creates and migrates the store before anyone else opens it.
  const std::unique_ptr<store::Store> opened = store::open_store(opt_.db);
  store::Store& db = *opened;
  // A daemon or worker that died on this host left its tasks leased to workers that no longer
  // exist: give them back before our workers start.
  if (const int released = release_tasks_of_dead_processes(db, host_prefix_); released > 0)
    log_line("resuming " + std::to_string(released) + " task(s) left by a daemon that stopped");

  // Predictions need this machine's throughput: its taps in the store, or a short engine run now.
  if (db.recent_tap_costs(host_prefix_, std::nullopt, 1, opt_.threads_per_worker).empty()) {
    std::lock_guard lock(calibration_mu_);
    calibration_ = calibrate_throughput(opt_.threads_per_worker);
    char rate[32];
    std::snprintf(rate, sizeof rate, "%.3g", calibration_->particle_steps_per_second);
    const int t = opt_.threads_per_worker;
    log_line(std::string("no taps of this host") + (t > 1 ? " by " + std::to_string(t) + " threads" : "") +
             " in the store yet: calibrated the engine at " + rate + " particle-steps/s for cost predictions");
  }

  // Every thread of a realization's team must run at every step (two barriers a step): with
  // more threads than cores, teams wait for members the kernel has descheduled. Measured: two
  // 2-thread runs of the 1600-grain bed side by side on 2 cores took 2.2x as long as two
  // 1-thread runs side by side.
  const int threads = opt_.workers * opt_.threads_per_worker;
  if (opt_.threads_per_worker > 1 && threads > cores_)
    log_line("warning: " + std::to_string(opt_.workers) + " worker(s) x " + std::to_string(opt_.threads_per_worker) +
             " threads = " + std::to_string(threads) + " threads on " + std::to_string(cores_) +
             " core(s): the threads of a realization will wait for each other; give each thread a core");

  reload_auth();  // the token file, if any: a broken one stops the start
  if (!is_loopback(opt_.bind) && !opt_.insecure_bind && opt_.auth_file.empty())
    throw std::runtime_error("refusing to listen on " + opt_.bind +
                             ": without --auth the daemon has no authentication, so anyone who can reach the port "
                             "could submit and cancel any job. Give --auth tokens.json, or listen on 127.0.0.1 "
                             "(the default) behind a proxy that authenticates, or pass --insecure-bind on a "
                             "network you trust");
  if (opt_.port == 0) port_ = http_->bind_to_any_port(opt_.bind);
  else port_ = http_->bind_to_port(opt_.bind, opt_.port) ? opt_.port : -1;
  if (port_ < 0) throw std::runtime_error("cannot bind " + opt_.bind + ":" + std::to_string(opt_.port));
  if (opt_.wal_checkpoint_seconds > 0 && !store::is_postgres_location(opt_.db)) {
    set_reader_wal_pages(kDaemonWalAutocheckpointPages);
    wal_thread_ = std::thread([this] { checkpoint_wal_loop(); });
  }
  workers_->start();
  log_line("taplab serving " + opt_.db + " on http://" + opt_.bind + ":" + std::to_string(port_) +
           " with " + std::to_string(opt_.workers) + " worker(s)");
  return port_;
}

// serving_ is true from just before listening until listen_after_bind() returns. run() and stop()
// each write their own flag before reading the other's (sequentially consistent atomics), so at
// least one sees the other: a stop() that came first makes run() return at once instead of
// listening for ever (stop() skips http_->stop() while serving_ is false: a SIGTERM during
// start-up, or a test stopping a service right after starting its thread).
void Service::run() {
  serving_ = true;
  if (!stopping_) http_->listen_after_bind();
  serving_ = false;
}

bool Service::running() const { return http_->is_running(); }

void Service::stop() {
  if (stopping_.exchange(true)) return;
  log_line("stopping: no new requests; running taps finish and checkpoint");
  // cpp-httplib 0.11 ignores stop() until the server is running.
  // The wait also ends when run() returns without having run the server (it saw stopping_, or
  // listening failed), instead of spinning for ever.
  if (serving_) {
    while (serving_ && !http_->is_running())
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    http_->stop();
  }
  workers_->stop();
  if (wal_thread_.joinable()) {
    {
      std::lock_guard lock(wal_mu_);
      wal_stop_ = true;
    }
    wal_cv_.notify_all();
    wal_thread_.join();  // after a last checkpoint of what the workers wrote as they stopped
  }
  log_line("stopped");
}

// Every wal_checkpoint_seconds, a PASSIVE checkpoint through a connection of its own: the copy of
// the log into the database file and its fsyncs happen here, not in a worker's commit. An error
// is logged once until the next success (a full disk, say) and the thread goes on trying.
void Service::checkpoint_wal_loop() {
  std::unique_ptr<store::SqliteStore> db;
  std::string last_error;
  store::SqliteStore::WalCheckpoint seen;  // the log as the last checkpoint left it
  const auto period = std::chrono::duration<double>(opt_.wal_checkpoint_seconds);
  for (bool last = false; !last;) {
    {
      std::unique_lock lock(wal_mu_);
      wal_cv_.wait_for(lock, period, [&] { return wal_stop_; });
      last = wal_stop_;
    }
    try {
      if (!db) db = std::make_unique<store::SqliteStore>(opt_.db);
      const auto t0 = Clock::now();
      const store::SqliteStore::WalCheckpoint c = db->checkpoint_wal();
      // Counted when it found something to do: a log that grew or started again since the last
      // one (an idle daemon's checkpoints find everything copied already and cost nothing).
      if (!c.busy && c.log_frames > 0 &&
          (c.log_frames != seen.log_frames || c.checkpointed != seen.checkpointed)) {
        metrics_.wal_checkpointed(std::chrono::duration<double>(Clock::now() - t0).count(), c.log_frames);
        seen = c;
      }
      last_error.clear();
    } catch (const std::exception& e) {
      if (last_error != e.what()) log_line(std::string("WAL checkpoint: ") + e.what());
      last_error = e.what();
      db.reset();
    }
  }
}

Throughput Service::throughput(store::Store& st, int grains) {
  if (auto measured = measured_throughput(st, host_prefix_, grains, opt_.threads_per_worker)) return *measured;
  std::lock_guard lock(calibration_mu_);
  if (!calibration_) calibration_ = calibrate_throughput(opt_.threads_per_worker);
  return *calibration_;
}

void Service::routes() {
  httplib::Server& svr = *http_;

  route_methods_.clear();
  using Handler = void (Service::*)(const httplib::Request&, httplib::Response&);
  auto route = [this, &svr](const char* method, const std::string& pattern, Handler handler) {
    route_methods_.emplace_back(method, std::regex(pattern));
    auto bound = [this, handler](const httplib::Request& rq, httplib::Response& rs) {
      (this->*handler)(rq, rs);
    };
    const std::string m = method;
    if (m == "GET") svr.Get(pattern, bound);
    else if (m == "POST") svr.Post(pattern, bound);
    else svr.Delete(pattern, bound);
  };
  svr.new_task_queue = [n = opt_.http_threads] { return new httplib::ThreadPool(n); };
  svr.set_payload_max_length(opt_.max_body_bytes);
  // cpp-httplib writes a response's headers and body in separate send() calls. With Nagle's
  // algorithm on, a keep-alive client's delayed ACK held every body back ~40 ms (measured: GET
  // /phi took a median 42 ms over a kept-alive connection, 1-4 ms over fresh ones).
  svr.set_tcp_nodelay(true);
  svr.set_pre_routing_handler([this](const httplib::Request& rq, httplib::Response& rs) {
    request_started = Clock::now();
    // Tokens: every request but the health check names one (GET and HEAD need none under
    // --public-read), answered 401 before anything else reads the request.
    const std::shared_ptr<const TokenFile> tokens = this->tokens();
    const bool reading = rq.method == "GET" || rq.method == "HEAD";
    if (tokens && rq.path != "/v1/health" && !(opt_.public_read && reading)) {
      const std::string header = rq.get_header_value("Authorization");  // the token views it
      const auto token = bearer_token(header);
      if (!token || !tokens->authenticate(*token)) {
        rs.set_header("WWW-Authenticate", "Bearer realm=\"taplab\"");
        error_reply(rs, 401, "unauthorized",
                    token ? "the token is not one of this daemon's (ask its admin for one: taplab token add)"
                          : "this daemon needs a token: send 'Authorization: Bearer <token>' (the CLI reads "
                            "TAPLAB_TOKEN)");
        return httplib::Server::HandlerResponse::Handled;
      }
    }
    // A body whose length the request does not say: the HTTP library would read until the client
    // closes (or its 5 s read timeout) before any handler saw it. Answered before it reads.
    if ((rq.method == "POST" || rq.method == "PUT" || rq.method == "PATCH") && !rq.has_header("Content-Length") &&
        !rq.has_header("Transfer-Encoding")) {
      error_reply(rs, 411, "length required",
                  rq.method + " " + rq.path + " has no Content-Length: send the body with it (curl "
                  "-H 'Content-Type: application/json' --data-binary @scene.json sets it)");
      return httplib::Server::HandlerResponse::Handled;
    }
    return httplib::Server::HandlerResponse::Unhandled;
  });
  svr.set_logger([this](const httplib::Request& rq, const httplib::Response& rs) {
    // A request the HTTP library refused before routing (a malformed one) has no start time.
    char took[32] = "- ms";
    if (request_started != Clock::time_point{})
      std::snprintf(took, sizeof took, "%.1f ms",
                    std::chrono::duration<double, std::milli>(Clock::now() - request_started).count());
    request_started = {};
    char line[512];
    std::snprintf(line, sizeof line, "%s %s %d %s", rq.method.c_str(), rq.path.c_str(), rs.status, took);
    log_line(line);
    // A path no route matched is counted as "unmatched": one label per path a scanner tries
    // would grow the metrics without bound.
    const bool unmatched = rs.status == 404 && rq.matches.empty();
    metrics_.http_request(unmatched ? "unmatched" : route_of(rq.path), rs.status);
  });
  svr.set_error_handler([this](const httplib::Request& rq, httplib::Response& rs) {
    if (!rs.body.empty()) return;
    // A form-encoded body (curl -d's default) meets the HTTP library's own limit for forms,
    // 8 KB, long before the scene limit: say how to send it instead.
    if (rs.status == 413 && rq.get_header_value("Content-Type").rfind("application/x-www-form-urlencoded", 0) == 0)
      error_reply(rs, 413, "body too large",
                  "a form-encoded body is limited to " + std::to_string(CPPHTTPLIB_FORM_URL_ENCODED_PAYLOAD_MAX_LENGTH) +
                      " bytes by the HTTP library: send the scene as JSON (curl -H 'Content-Type: "
                      "application/json' --data-binary @scene.json)");
    else if (rs.status == 413)
      error_reply(rs, 413, "body too large",
                  "the scene exceeds the limit of " + std::to_string(opt_.max_body_bytes) + " bytes");
    else if (rs.status == 404 && rq.matches.empty()) {
      // A route's path under a method it does not have (DELETE /v1/jobs): 405 with its methods.
      std::string allow;
      for (const auto& [method, pattern] : route_methods_)
        if (std::regex_match(rq.path, pattern)) {
          const std::string with = method == "GET" ? "GET, HEAD" : method;
          if (allow.find(with) == std::string::npos) allow += (allow.empty() ? "" : ", ") + with;
        }
      if (allow.empty()) return error_reply(rs, 404, "not found", rq.method + " " + rq.path);
      rs.set_header("Allow", allow);
      if (rq.method == "OPTIONS") {
        rs.status = 204;  // which methods the path has: the Allow header is the answer
        return;
      }
      error_reply(rs, 405, "method not allowed", rq.method + " " + rq.path + ": allowed " + allow);
    }
    else if (rs.status == 400) {
      // The HTTP library refused the request before any route saw it.
      static const std::set<std::string> methods{"GET", "HEAD", "POST", "PUT", "DELETE", "OPTIONS", "PATCH"};
      std::string detail;
      if (!methods.count(rq.method))
        detail = "unknown method '" + rq.method.substr(0, 32) + "'";
      else
        detail = "the request could not be read (its request line, headers or body are malformed)";
      error_reply(rs, 400, "bad request", detail);
    }
    else if (rs.status == 404) error_reply(rs, 404, "not found", rq.method + " " + rq.path);
    else error_reply(rs, rs.status, "error", "HTTP " + std::to_string(rs.status));
  });
  // Every error a route throws is answered here, in one place: StatusError with its status, an
  // invalid scene 422 with every problem's field, a malformed parameter 400, anything else 500.
  svr.set_exception_handler([](const httplib::Request&, httplib::Response& rs, std::exception_ptr ep) {
    try {
      std::rethrow_exception(ep);
    } catch (const StatusError& e) {
      error_reply(rs, e.status(), e.error(), e.what());
    } catch (const api::SceneErrors& e) {
      reply(rs, 422, scene_errors_body(e));
    } catch (const api::SweepErrors& e) {
      reply(rs, 422, sweep_errors_body(e));
    } catch (const std::invalid_argument& e) {
      error_reply(rs, 400, "bad parameter", e.what());
    } catch (const store::StoreError& e) {
      // The backend failing (a full disk, an I/O error, a lost database server) is the store's
      // condition, not the request's: 503, to be retried. A refusal of the store's own (code 0)
      // is a request this daemon should not have made.
      if (e.code() != 0) error_reply(rs, 503, "store unavailable", e.what());
      else error_reply(rs, 500, "internal error", e.what());
    } catch (const std::exception& e) {
      error_reply(rs, 500, "internal error", e.what());
    } catch (...) {
      error_reply(rs, 500, "internal error", "unknown");
    }
  });

  route("POST", "/v1/jobs", &Service::post_job);
  route("GET", "/v1/jobs", &Service::list_jobs);
  route("GET", R"(/v1/jobs/(\d+))", &Service::get_job);
  route("DELETE", R"(/v1/jobs/(\d+))", &Service::cancel_job);
  route("GET", R"(/v1/jobs/(\d+)/taps)", &Service::get_taps);
  route("GET", R"(/v1/jobs/(\d+)/events)", &Service::job_events);
  route("GET", R"(/v1/jobs/(\d+)/phi)", &Service::get_phi);
  route("GET", R"(/v1/jobs/(\d+)/fit)", &Service::get_fit);
  route("GET", R"(/v1/jobs/(\d+)/plots/phi\.svg)", &Service::phi_svg);
  route("GET", R"(/v1/jobs/(\d+)/observables)", &Service::list_observables);
  route("GET", R"(/v1/jobs/(\d+)/observables/([a-z_0-9]+)\.csv)", &Service::observable_csv);
  route("GET", R"(/v1/jobs/(\d+)/observables/([a-z_0-9]+))", &Service::get_observable);
  route("GET", R"(/v1/jobs/(\d+)/plots/([a-z_0-9]+)\.svg)", &Service::observable_svg);
  route("GET", R"(/v1/jobs/(\d+)/positions)", &Service::get_positions);
  route("GET", "/v1/compare", &Service::get_compare);
  route("GET", "/v1/compare/phi.svg", &Service::compare_phi_plot);
  route("GET", "/v1/compare/tau.svg", &Service::compare_tau_plot);
  route("POST", "/v1/sweeps", &Service::post_sweep);
  route("GET", "/v1/sweeps", &Service::list_sweeps);
  route("GET", R"(/v1/sweeps/(\d+))", &Service::get_sweep);
  route("DELETE", R"(/v1/sweeps/(\d+))", &Service::cancel_sweep);
  route("GET", R"(/v1/sweeps/(\d+)/summary)", &Service::get_sweep_summary);
  route("GET", R"(/v1/sweeps/(\d+)/plots/([a-z_0-9]+)\.svg)", &Service::sweep_plot_svg);
  route("GET", "/", &Service::index_page);
  route("GET", "/v1/health", &Service::health);
  route("GET", "/metrics", &Service::metrics_text);
  route("GET", "/v1/effects", &Service::effects);
  route("GET", "/v1/openapi.yaml", &Service::openapi);
  route("GET", "/v1/scene.schema.json", &Service::scene_schema);
}

// ---------------------------------------------------------------------------------------------

void Service::reload_auth() {
  if (opt_.auth_file.empty()) return;
  auto tokens = std::make_shared<const TokenFile>(TokenFile::load(opt_.auth_file));  // throws: kept
  std::lock_guard lock(auth_mu_);
  tokens_ = std::move(tokens);
}

std::shared_ptr<const TokenFile> Service::tokens() const {
  std::lock_guard lock(auth_mu_);
  return tokens_;
}

std::optional<AuthUser> Service::requester(const httplib::Request& rq) const {
  const std::shared_ptr<const TokenFile> tokens = this->tokens();
  if (!tokens) return std::nullopt;
  const std::string header = rq.get_header_value("Authorization");  // the token views it
  const auto token = bearer_token(header);
  return token ? tokens->authenticate(*token) : std::nullopt;
}

void Service::require_owner(const httplib::Request& rq, const std::optional<std::string>& owner,
                            const std::string& what) const {
  if (!tokens()) return;
  const auto user = requester(rq);
  if (user && (user->admin || (owner && *owner == user->user))) return;
  throw StatusError(403, "forbidden",
                    what + (owner ? " belongs to " + *owner : " has no owner (submitted without a token)") +
                        ": only its owner or an admin may cancel it");
}

void Service::require_within_limits(const std::optional<AuthUser>& user, store::JobStore& st,
                                    std::int64_t jobs, double largest) const {
  if (!user || user->admin) return;
  if (opt_.user_max_grain_taps > 0 && largest > opt_.user_max_grain_taps) {
    char text[160];
    std::snprintf(text, sizeof text, "%.6g grains x taps x realizations, above the %.6g one user's job may have",
                  largest, opt_.user_max_grain_taps);
    throw StatusError(429, "over the user's limit", "the job is " + std::string(text) + " (--user-max-grain-taps)");
  }
  if (opt_.user_max_queued > 0) {
    const std::int64_t queued = st.count_jobs(std::string_view("queued"), std::string_view(user->user));
    if (queued + jobs > opt_.user_max_queued)
      throw StatusError(429, "over the user's limit",
                        user->user + " has " + std::to_string(queued) + " job(s) queued; " + std::to_string(jobs) +
                            " more would pass the " + std::to_string(opt_.user_max_queued) +
                            " one user may have queued (--user-max-queued)");
  }
}

bool is_loopback(const std::string& address) {
  if (address == "localhost" || address == "::1" || address == "[::1]") return true;
  in_addr a{};
  return inet_pton(AF_INET, address.c_str(), &a) == 1 && (ntohl(a.s_addr) >> 24) == 127;
}

int serve_command(const ServeOptions& options) {
  // Signals go to one thread that waits for them; the others never see them.
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGTERM);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGHUP);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
  signal(SIGPIPE, SIG_IGN);
  // A file-size limit (RLIMIT_FSIZE) then fails the store's writes with an I/O error, as a full
  // disk does, instead of killing the daemon.
  signal(SIGXFSZ, SIG_IGN);

  Service service(options);
  try {
    service.start();
  } catch (const std::exception& e) {
    log_line(std::string("cannot start: ") + e.what());
    return 1;
  }
  std::thread waiter([&] {
    for (;;) {
      int sig = 0;
      sigwait(&set, &sig);
      if (sig == SIGHUP) {
        try {
          service.reload_auth();
          log_line("received SIGHUP: the token file re-read");
        } catch (const std::exception& e) {
          log_line(std::string("received SIGHUP: the token file was not re-read, the old tokens stay: ") + e.what());
        }
        continue;
      }
      log_line(std::string("received ") + (sig == SIGTERM ? "SIGTERM" : "SIGINT"));
      service.stop();
      return;
    }
  });
  service.run();
  service.stop();
  if (waiter.joinable()) {
    pthread_kill(waiter.native_handle(), SIGTERM);  // wakes the waiter if no signal came
    waiter.join();
  }
  return 0;
}

}  // namespace taplab::server
