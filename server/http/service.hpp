// `taplab serve`: the HTTP daemon. Routes are thin: they validate, read or write the store, and
// answer JSON; simulations run only in the worker pool. Each route is one named handler below
// (routes_jobs.cpp, routes_results.cpp, routes_service.cpp); a handler throws what it refuses
// (StatusError, api::SceneErrors, std::invalid_argument) and routes() answers it in one place.
#pragma once

#include <atomic>
#include <condition_variable>
#include <functional>
#include <cstddef>
#include <memory>
#include <mutex>
#include <optional>
#include <regex>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "server/http/auth.hpp"
#include "server/jobs/cost.hpp"
#include "server/http/metrics.hpp"
#include "server/jobs/worker_pool.hpp"

namespace httplib {
class Server;
struct Request;
struct Response;
}

namespace taplab::server {

struct ServeOptions {
  std::string db = "taplab.db";
  std::string bind = "127.0.0.1";
  // Without `auth_file` the daemon has no authentication: it refuses an address other than
  // loopback unless this says the network is trusted (anyone who reaches the port may submit and
  // cancel any job).
  bool insecure_bind = false;
  // Tokens and owners (server/http/auth.hpp): every request but GET /v1/health needs a bearer
  // token of this file, each job records its owner, and only the owner or an admin cancels it.
  // Re-read by reload_auth() (SIGHUP).
  std::string auth_file;
  bool public_read = false;  // with auth_file: GET and HEAD need no token
  // Per-user limits with auth_file (admins are exempt; 0: none): jobs one user may have queued,
  // and the size of one job, grains x taps x realizations. Answered 429.
  int user_max_queued = 0;
  double user_max_grain_taps = 0;
  int port = 8080;                       // 0: an ephemeral port (tests)
  int workers = 1;
  int threads_per_worker = 1;
  int checkpoint_every = 5;
  double lease_seconds = 30.0;
  std::size_t max_body_bytes = 64u << 20;
  int max_queued_jobs = 1000;
  int http_threads = 16;                 // event streams hold one each (all but kReservedHttpThreads)
  // The store's WAL is checkpointed by a thread of the daemon this often [s] (a PASSIVE
  // checkpoint: workers and readers go on meanwhile), instead of inside whichever commit takes
  // the log past 1000 pages (15-35 ms of a worker's tap, measured); 0: SQLite's own way.
  double wal_checkpoint_seconds = 1.0;
  std::function<void(std::int64_t, int, int)> before_tap_for_tests;  // WorkerOptions'
};

class Service {
 public:
  explicit Service(ServeOptions options);
  ~Service();

  // Binds the socket and starts the workers; returns the port. Requests are served by run().
  int start();
  void run();   // blocks until stop()
  void stop();  // stops accepting, lets running taps reach a checkpoint, stops the workers
  bool running() const;
  // Re-reads the token file; on an error keeps the tokens it had and throws (the message names
  // the entry). Does nothing without auth_file.
  void reload_auth();

 private:
  void routes();  // the route table and the error answers
  // Who sent the request: its token's user; nullopt without auth (or a GET under public_read
  // without a token).
  std::optional<AuthUser> requester(const httplib::Request& rq) const;
  std::shared_ptr<const TokenFile> tokens() const;  // the current token file (null without auth)
  // Throws StatusError 403 unless `user` may cancel what `owner` owns (its owner or an admin);
  // nothing without auth.
  void require_owner(const httplib::Request& rq, const std::optional<std::string>& owner,
                     const std::string& what) const;
  // Throws StatusError 429 when `user` (not an admin) would pass a per-user limit by queueing
  // `jobs` more jobs, the largest of `largest` grains x taps x realizations.
  void require_within_limits(const std::optional<AuthUser>& user, store::JobStore& st, std::int64_t jobs,
                             double largest) const;

  // routes_jobs.cpp
  void post_job(const httplib::Request& rq, httplib::Response& rs);
  void list_jobs(const httplib::Request& rq, httplib::Response& rs);
  void get_job(const httplib::Request& rq, httplib::Response& rs);
  void cancel_job(const httplib::Request& rq, httplib::Response& rs);
  void get_taps(const httplib::Request& rq, httplib::Response& rs);
  void job_events(const httplib::Request& rq, httplib::Response& rs);
  // routes_results.cpp
  void get_phi(const httplib::Request& rq, httplib::Response& rs);
  void get_fit(const httplib::Request& rq, httplib::Response& rs);
  void phi_svg(const httplib::Request& rq, httplib::Response& rs);
  void list_observables(const httplib::Request& rq, httplib::Response& rs);
  void observable_csv(const httplib::Request& rq, httplib::Response& rs);
  void get_observable(const httplib::Request& rq, httplib::Response& rs);
  void observable_svg(const httplib::Request& rq, httplib::Response& rs);
  void get_positions(const httplib::Request& rq, httplib::Response& rs);
  void get_compare(const httplib::Request& rq, httplib::Response& rs);
  void compare_phi_plot(const httplib::Request& rq, httplib::Response& rs);
  void compare_tau_plot(const httplib::Request& rq, httplib::Response& rs);
  // routes_sweeps.cpp
  void post_sweep(const httplib::Request& rq, httplib::Response& rs);
  void list_sweeps(const httplib::Request& rq, httplib::Response& rs);
  void get_sweep(const httplib::Request& rq, httplib::Response& rs);
  void cancel_sweep(const httplib::Request& rq, httplib::Response& rs);
  void get_sweep_summary(const httplib::Request& rq, httplib::Response& rs);
  void sweep_plot_svg(const httplib::Request& rq, httplib::Response& rs);
  // routes_service.cpp
  void index_page(const httplib::Request& rq, httplib::Response& rs);
  void health(const httplib::Request& rq, httplib::Response& rs);
  void metrics_text(const httplib::Request& rq, httplib::Response& rs);
  void effects(const httplib::Request& rq, httplib::Response& rs);
  void openapi(const httplib::Request& rq, httplib::Response& rs);
  void scene_schema(const httplib::Request& rq, httplib::Response& rs);
  void checkpoint_wal_loop();  // the WAL checkpoint thread
  // This machine's throughput for a prediction: its recent taps in the store, else the engine
  // calibration made at start (or now, if start found taps that have since gone).
  Throughput throughput(store::Store& st, int grains);

  ServeOptions opt_;
  mutable std::mutex auth_mu_;
  std::shared_ptr<const TokenFile> tokens_;  // under auth_mu_; null without auth_file
  std::string host_prefix_;  // "host/": the workers of every daemon on this machine
  std::mutex calibration_mu_;
  std::optional<Throughput> calibration_;
  Metrics metrics_;
  std::unique_ptr<WorkerPool> workers_;
  std::unique_ptr<httplib::Server> http_;
  // Every route as registered (method, path pattern): a path that matches a pattern under another
  // method is answered 405 with the methods it has, not 404.
  std::vector<std::pair<std::string, std::regex>> route_methods_;
  std::atomic<bool> stopping_{false};
  // Open /events streams: each holds an HTTP thread for as long as it is open, so at most
  // http_threads - kReservedHttpThreads may be (at least 1): the rest of the API keeps answering.
  static constexpr int kReservedHttpThreads = 4;
  std::atomic<int> event_streams_{0};
  int cores_ = 1;  // CPUs this process may run on (its affinity mask), read at construction
  std::atomic<bool> serving_{false};
  int port_ = 0;
  std::thread wal_thread_;
  std::mutex wal_mu_;
  std::condition_variable wal_cv_;
  bool wal_stop_ = false;  // under wal_mu_
};

// 127.0.0.0/8, ::1 or "localhost": an address only this host reaches.
bool is_loopback(const std::string& address);

// `taplab serve ...` with signal handling (SIGTERM, SIGINT: clean stop). Returns the exit code.
int serve_command(const ServeOptions& options);

}  // namespace taplab::server
