#include "server/http/service.hpp"

#include <csignal>
#include <pthread.h>
#include <sched.h>
#include <unistd.h>

#include <cerrno>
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
#include "engine/effects.hpp"
#include "server/figures/compare.hpp"
#include "server/jobs/cost.hpp"
#include "server/http/embedded.hpp"
#include "server/log.hpp"
#include "server/jobs/observe.hpp"
#include "server/figures/results.hpp"
#include "server/utf8.hpp"
#include "store/sqlite/sqlite_store.hpp"
#include "store/store.hpp"

namespace taplab::server {

namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

// The readers' connections take their WAL bound from here when they open: -1 (SQLite's default)
// until a daemon with a checkpoint thread starts, then kDaemonWalAutocheckpointPages.
std::atomic<int> g_reader_wal_pages{-1};

// Each HTTP thread reads through its own connection (a Store is used by one thread at a time).
store::Store& reader(const std::string& path) {
  thread_local std::unique_ptr<store::Store> db;
  thread_local std::string db_path;
  if (!db || db_path != path) {
    db = store::open_store(path, {.wal_autocheckpoint = g_reader_wal_pages.load()});
    db_path = path;
  }
  return *db;
}

void reply(httplib::Response& rs, int code, const json& body) {
  rs.status = code;
  // A string that is not UTF-8 (echoed from a request, or stored before bodies were checked)
  // comes out with U+FFFD in its place: never a 500 from the reply itself.
  rs.set_content(body.dump(2, ' ', false, json::error_handler_t::replace) + "\n", "application/json");
}

void error_reply(httplib::Response& rs, int code, const std::string& error,
                 const std::string& detail, const std::string& field = "") {
  json body{{"error", error}, {"detail", detail}};
  if (!field.empty()) body["field"] = field;
  reply(rs, code, body);
}

std::string iso_time(std::optional<double> unix_seconds) {
  return unix_seconds ? server::iso_time(*unix_seconds) : std::string();
}

json nullable_time(std::optional<double> t) { return t ? json(iso_time(t)) : json(nullptr); }

double now_unix() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

bool tap_protocol(const store::JobRow& job) {
  try {
    return json::parse(job.scene_resolved).at("protocol").at("type") == "tap";
  } catch (...) {
    return true;
  }
}

// Records expected per realization: tap 0 (the prepared pack) and taps 1..T for the tap
// protocol; one record for a plain run.
int records_per_realization(const store::JobRow& job) {
  return tap_protocol(job) ? job.taps + 1 : 1;
}

// `taps` (the job's tap records), when given, adds the measured cost and the accuracy indicators
// (the single-job views); the list leaves them out.
json job_view(const store::JobRow& job, const std::vector<store::TaskRow>& tasks,
              const std::vector<engine::TapRecord>* taps = nullptr) {
  const int per = records_per_realization(job);
  json reals = json::array();
  int done = 0;
  for (const auto& t : tasks) {
    const int recorded = tap_protocol(job) ? t.taps_done + 1 : (t.taps_done >= 1 ? 1 : 0);
    done += std::max(0, recorded);
    json r{{"realization", t.realization}, {"status", t.status},
           {"taps_done", std::max(0, tap_protocol(job) ? t.taps_done : recorded)},
           {"taps_total", tap_protocol(job) ? job.taps : 1}, {"attempts", t.attempts}};
    if (t.error) r["error"] = *t.error;
    reals.push_back(r);
  }
  const int total = per * job.realizations;
  json timings;
  timings["created"] = iso_time(job.created_at);
  timings["started"] = nullable_time(job.started_at);
  timings["finished"] = nullable_time(job.finished_at);
  double elapsed = 0;
  if (job.started_at) elapsed = (job.finished_at ? *job.finished_at : now_unix()) - *job.started_at;
  timings["elapsed_seconds"] = elapsed;
  timings["eta_seconds"] = (job.status == "running" && done > 0 && done < total)
                               ? json(elapsed / done * (total - done))
                               : json(nullptr);
  timings["particle_steps_per_second"] =
      job.wall_seconds > 0 ? json(job.particle_steps / job.wall_seconds) : json(nullptr);
  json out{{"id", job.id},
           {"status", job.status},
           {"seed", std::to_string(job.seed)},
           {"grains", job.grains},
           {"realizations", job.realizations},
           {"taps", job.taps},
           {"progress", {{"records_done", done}, {"records_total", total},
                         {"fraction", total > 0 ? static_cast<double>(done) / total : 0.0},
                         {"realizations", reals}}},
           {"timings", timings},
           {"cost", {{"steps", job.steps}, {"particle_steps", job.particle_steps},
                     {"wall_seconds", job.wall_seconds}}},
           {"error", job.error ? json(*job.error) : json(nullptr)}};
  const json predicted = job.prediction ? json::parse(*job.prediction, nullptr, false) : json(nullptr);
  out["cost"]["predicted"] = predicted.is_discarded() ? json(nullptr) : predicted;
  if (taps) {
    out["cost"]["measured"] = measured_cost(job, *taps, out["cost"]["predicted"]);
    try {
      out["accuracy"] = accuracy_json(api::parse_scene(job.scene_resolved), *taps);
    } catch (const std::exception& e) {
      out["accuracy"] = {{"error", e.what()}};
    }
  }
  try {
    out["scene"] = json::parse(job.scene_resolved);
  } catch (...) {
    out["scene"] = nullptr;
  }
  return out;
}

json tap_view(const engine::TapRecord& t) {
  return {{"realization", t.realization}, {"tap", t.tap},          {"phi", t.phi},
          {"slab", {t.slab_lo, t.slab_hi}}, {"pulse_steps", t.pulse_steps},
          {"settle_steps", t.settle_steps}, {"settle_time", t.settle_time},
          {"kinetic_energy", t.kinetic_energy}, {"rotational_energy", t.rotational_energy},
          {"max_overlap", t.max_overlap},   {"wall_seconds", t.wall_seconds},
          {"threads", t.threads > 0 ? json(t.threads) : json(nullptr)},
          {"sink_steps", t.sink_steps >= 0 ? json(t.sink_steps) : json(nullptr)},
          {"rattlers", t.rattlers},
          {"sleeping", t.sleeping}, {"sleeping_at_rest", t.sleeping_at_rest}};
}

// A query parameter that must be a whole number; anything else (text, an empty value, a number
// beyond 32 bits) is the client's mistake: std::invalid_argument, which the exception handler
// answers with 400. (std::stol's own std::out_of_range used to reach the handler as a 500.)
std::optional<int> int_param(const httplib::Request& rq, const char* name) {
  if (!rq.has_param(name)) return std::nullopt;
  const std::string v = rq.get_param_value(name);
  int n = 0;
  const auto [end, ec] = std::from_chars(v.data(), v.data() + v.size(), n);
  if (v.empty() || ec != std::errc() || end != v.data() + v.size())
    throw std::invalid_argument(std::string(name) + " must be a whole number (32-bit), got '" + v +
                                "'");
  return n;
}

// The {id} of a job route. Digits too many for an int64 name no job: nullopt, answered 404
// (std::stoll threw std::out_of_range, answered 500).
std::optional<std::int64_t> job_id(const httplib::Request& rq) {
  const std::string v = rq.matches[1];
  std::int64_t id = 0;
  const auto [end, ec] = std::from_chars(v.data(), v.data() + v.size(), id);
  if (ec != std::errc() || end != v.data() + v.size()) return std::nullopt;
  return id;
}

void no_such_job(httplib::Response& rs, const httplib::Request& rq) {
  error_reply(rs, 404, "no such job", "job " + std::string(rq.matches[1]));
}

// The job a /v1/jobs/{id}... route names, read through `st`; answers 404 and returns nullopt when
// there is none.
std::optional<store::JobRow> find_job(const httplib::Request& rq, httplib::Response& rs,
                                      store::Store& st) {
  const auto id = job_id(rq);
  std::optional<store::JobRow> job = id ? st.job(*id) : std::nullopt;
  if (!job) no_such_job(rs, rq);
  return job;
}

// Metrics group requests by route, not by job id.
std::string route_of(const std::string& path) {
  static const std::regex digits("/[0-9]+");
  return std::regex_replace(path, digits, "/{id}");
}

// ?c=: the fixed exponent of the compaction fit, a positive number.
std::optional<double> exponent_param(const httplib::Request& rq) {
  if (!rq.has_param("c")) return std::nullopt;
  const std::string v = rq.get_param_value("c");
  std::size_t used = 0;
  double x = 0;
  try {
    x = std::stod(v, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used == 0 || used != v.size() || !(x > 0) || !std::isfinite(x))
    throw std::invalid_argument("c must be a positive number, got '" + v + "'");
  return x;
}

// A waiting time (t_w, n0) given as a query parameter: a tap in [0, protocol.taps).
std::optional<int> waiting_param(const httplib::Request& rq, const char* name,
                                 const store::JobRow& job) {
  const auto v = int_param(rq, name);
  if (v && (*v < 0 || *v >= job.taps))
    throw std::invalid_argument(std::string(name) + " must be a tap in [0, " +
                                std::to_string(job.taps) + "), got " + std::to_string(*v));
  return v;
}

thread_local Clock::time_point request_started;

// Whether a process with this pid may still be running a daemon. kill(pid, 0) alone took EPERM (a
// live process of another user) for dead, and a zombie (exited, not yet reaped by its parent) for
// alive.
bool process_alive(pid_t pid) {
  if (kill(pid, 0) != 0) return errno == EPERM;
  std::ifstream stat("/proc/" + std::to_string(pid) + "/stat");
  std::string line;
  if (!std::getline(stat, line)) return true;  // no /proc: trust kill()
  const auto close = line.rfind(')');          // "pid (comm) S ...": comm may hold spaces
  if (close == std::string::npos || close + 2 >= line.size()) return true;
  const char state = line[close + 2];
  return state != 'Z' && state != 'X';
}

}  // namespace

Service::Service(ServeOptions options) : opt_(std::move(options)) {
  cpu_set_t allowed;
  CPU_ZERO(&allowed);
  cores_ = sched_getaffinity(0, sizeof allowed, &allowed) == 0
               ? CPU_COUNT(&allowed)
               : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  char host[256] = "host";
  gethostname(host, sizeof host - 1);
  WorkerOptions wo;
  wo.db = opt_.db;
  wo.workers = opt_.workers;
  wo.threads_per_worker = opt_.threads_per_worker;
  wo.checkpoint_every = opt_.checkpoint_every;
  wo.lease_seconds = opt_.lease_seconds;
  if (opt_.wal_checkpoint_seconds > 0) wo.wal_autocheckpoint = kDaemonWalAutocheckpointPages;
  wo.id_prefix = std::string(host) + "/" + std::to_string(getpid()) + "/";
  host_prefix_ = std::string(host) + "/";
  workers_ = std::make_unique<WorkerPool>(wo, metrics_);
  http_ = std::make_unique<httplib::Server>();
  routes();
}

Service::~Service() { stop(); }

int Service::start() {
  // Creates and migrates the store before anyone else opens it.
  const std::unique_ptr<store::Store> opened = store::open_store(opt_.db);
  store::Store& db = *opened;
  // A daemon that died on this host left its tasks leased to workers that no longer exist.
  // Before our workers start, no task can be held by this process: one marked with our own pid
  // belongs to an earlier daemon that had the same pid (a container's daemon is pid 1 on every
  // start). Each dead daemon's prefix is released once: releasing it once per task, as before,
  // counted its tasks several times over in the log line.
  char host[256] = "host";
  gethostname(host, sizeof host - 1);
  const std::string prefix = std::string(host) + "/";
  std::set<pid_t> gone;
  for (const auto& job : db.jobs(std::string_view("running"), 100000, 0))
    for (const auto& t : db.tasks(job.id)) {
      if (t.status != "running" || !t.worker || t.worker->rfind(prefix, 0) != 0) continue;
      const std::string rest = t.worker->substr(prefix.size());
      const pid_t pid = static_cast<pid_t>(std::atol(rest.c_str()));
      if (pid > 0 && (pid == getpid() || !process_alive(pid))) gone.insert(pid);
    }
  int released = 0;
  for (const pid_t pid : gone) released += db.release_tasks_of(prefix + std::to_string(pid) + "/");
  if (released > 0)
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

  if (opt_.port == 0) port_ = http_->bind_to_any_port(opt_.bind);
  else port_ = http_->bind_to_port(opt_.bind, opt_.port) ? opt_.port : -1;
  if (port_ < 0) throw std::runtime_error("cannot bind " + opt_.bind + ":" + std::to_string(opt_.port));
  if (opt_.wal_checkpoint_seconds > 0) {
    g_reader_wal_pages = kDaemonWalAutocheckpointPages;
    wal_thread_ = std::thread([this] { checkpoint_wal_loop(); });
  }
  workers_->start();
  log_line("taplab serving " + opt_.db + " on http://" + opt_.bind + ":" + std::to_string(port_) +
           " with " + std::to_string(opt_.workers) + " worker(s)");
  return port_;
}

// serving_ is true from just before listening until listen_after_bind() returns. run() and stop()
// each write their own flag before reading the other's (sequentially consistent atomics), so at
// least one sees the other: a stop() that came first makes run() return at once (it used to
// listen for ever: stop() had skipped http_->stop() because serving_ was still false, which a
// SIGTERM during start-up, or a test stopping a service right after starting its thread, hit).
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
  const std::string db = opt_.db;

  route_methods_.clear();
  auto route = [this, &svr](const char* method, const std::string& pattern, httplib::Server::Handler handler) {
    route_methods_.emplace_back(method, std::regex(pattern));
    const std::string m = method;
    if (m == "GET") svr.Get(pattern, std::move(handler));
    else if (m == "POST") svr.Post(pattern, std::move(handler));
    else svr.Delete(pattern, std::move(handler));
  };
  svr.new_task_queue = [n = opt_.http_threads] { return new httplib::ThreadPool(n); };
  svr.set_payload_max_length(opt_.max_body_bytes);
  // cpp-httplib writes a response's headers and body in separate send() calls. With Nagle's
  // algorithm on, a keep-alive client's delayed ACK held every body back ~40 ms (measured: GET
  // /phi took a median 42 ms over a kept-alive connection, 1-4 ms over fresh ones).
  svr.set_tcp_nodelay(true);
  svr.set_pre_routing_handler([](const httplib::Request& rq, httplib::Response& rs) {
    request_started = Clock::now();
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
  svr.set_exception_handler([](const httplib::Request&, httplib::Response& rs, std::exception_ptr ep) {
    try {
      std::rethrow_exception(ep);
    } catch (const std::invalid_argument& e) {
      error_reply(rs, 400, "bad parameter", e.what());
    } catch (const std::exception& e) {
      error_reply(rs, 500, "internal error", e.what());
    } catch (...) {
      error_reply(rs, 500, "internal error", "unknown");
    }
  });

  route("POST", "/v1/jobs", [this, db](const httplib::Request& rq, httplib::Response& rs) {
    // Syntax first (400), then the scene (422). The scene is read by api::parse_scene, as
    // `taplab validate` reads it, so that duplicate keys and numbers beyond a double (1e999) are
    // reported as invalid fields: json::parse + scene_from_json accepted the first silently and
    // let the second escape as a 500.
    if (const std::size_t bad = utf8::first_malformed(rq.body); bad != rq.body.size())
      return error_reply(rs, 400, "body is not UTF-8",
                         "byte " + std::to_string(bad) + " is not part of a well-formed UTF-8 sequence "
                         "(RFC 8259: JSON text is UTF-8)");
    if (!json::accept(rq.body)) {
      std::string detail = "the body is not a JSON document";
      try {
        const json unused = json::parse(rq.body);  // throws: its message is the detail
      } catch (const json::exception& e) {
        detail = e.what();
      }
      return error_reply(rs, 400, "body is not JSON", detail);
    }
    engine::Scene scene;
    try {
      scene = api::parse_scene(rq.body);
    } catch (const api::SceneErrors& e) {
      json problems = json::array();
      for (const auto& fe : e.errors)
        problems.push_back({{"error", "invalid field"}, {"field", fe.pointer}, {"detail", fe.message}});
      json body{{"error", "invalid scene"}, {"errors", problems}};
      if (!e.errors.empty()) {
        body["field"] = e.errors.front().pointer;
        body["detail"] = e.errors.front().message;
      }
      return reply(rs, 422, body);
    }
    store::Store& st = reader(db);
    const std::string full = std::to_string(opt_.max_queued_jobs) + " jobs are already queued";
    // A first look spares the prediction when the queue is plainly full; the insert below
    // counts again inside its transaction, which is what keeps the limit.
    if (st.count_jobs(std::string_view("queued")) >= opt_.max_queued_jobs)
      return error_reply(rs, 503, "queue full", full);
    const int taps = scene.protocol.type == engine::ProtocolType::tap ? scene.protocol.taps : 1;
    // The cost is predicted now, before any worker runs the job, from what the store holds.
    const json prediction =
        predict_cost(scene, st, throughput(st, scene.grains.count), opt_.workers, now_unix());
    store::Store::Created as_created;
    const std::optional<std::int64_t> created_id =
        st.create_job_if_room({rq.body, api::scene_to_json(scene).dump(), scene.seed, scene.realizations, taps,
                               scene.grains.count, prediction.dump()},
                              opt_.max_queued_jobs, &as_created);
    if (!created_id) return error_reply(rs, 503, "queue full", full);
    const std::int64_t id = *created_id;
    log_line("job " + std::to_string(id) + ": queued (" + std::to_string(scene.grains.count) +
             " grains, " + std::to_string(scene.realizations) + " realization(s), " +
             std::to_string(taps) + " taps)");
    // The answer shows the job as created (queued), read in the transaction that created it: a
    // worker polling the queue could claim it right after the commit, and a 201 read then said
    // "running" (seen in the test suite).
    const std::vector<engine::TapRecord> none;
    const json created = job_view(as_created.job, as_created.tasks, &none);
    workers_->notify();
    rs.set_header("Location", "/v1/jobs/" + std::to_string(id));
    reply(rs, 201, created);
  });

  route("GET", "/v1/jobs", [db](const httplib::Request& rq, httplib::Response& rs) {
    std::optional<std::string> status;
    if (rq.has_param("status")) {
      status = rq.get_param_value("status");
      static const std::set<std::string> known{"queued", "running", "done", "failed", "cancelled"};
      if (!known.count(*status))
        return error_reply(rs, 400, "bad parameter",
                           "status must be one of queued, running, done, failed, cancelled");
    }
    const int limit = int_param(rq, "limit").value_or(50);
    const int offset = int_param(rq, "offset").value_or(0);
    if (limit < 1 || limit > 1000 || offset < 0)
      return error_reply(rs, 400, "bad parameter", "limit must be in [1, 1000], offset >= 0");
    store::Store& st = reader(db);
    const std::optional<std::string_view> filter =
        status ? std::optional<std::string_view>(*status) : std::nullopt;
    json jobs = json::array();
    for (const auto& j : st.jobs(filter, limit, offset)) {
      json v = job_view(j, st.tasks(j.id));
      v.erase("scene");
      jobs.push_back(v);
    }
    reply(rs, 200, {{"jobs", jobs}, {"total", st.count_jobs(filter)}, {"limit", limit},
                    {"offset", offset}});
  });

  route("GET", R"(/v1/jobs/(\d+))", [db](const httplib::Request& rq, httplib::Response& rs) {
    store::Store& st = reader(db);
    const auto job = find_job(rq, rs, st);
    if (!job) return;
    const auto taps = st.taps(job->id);
    reply(rs, 200, job_view(*job, st.tasks(job->id), &taps));
  });

  route("DELETE", R"(/v1/jobs/(\d+))", [this, db](const httplib::Request& rq, httplib::Response& rs) {
    store::Store& st = reader(db);
    const auto job = find_job(rq, rs, st);
    if (!job) return;
    const std::int64_t id = job->id;
    if (!st.request_cancel(id))
      return error_reply(rs, 409, "job already ended", "job " + std::to_string(id) + " is " + st.job(id)->status);
    workers_->cancel(id);
    log_line("job " + std::to_string(id) + ": cancellation requested");
    const auto taps = st.taps(id);
    reply(rs, 202, job_view(*st.job(id), st.tasks(id), &taps));
  });

  route("GET", R"(/v1/jobs/(\d+)/phi)", [db](const httplib::Request& rq, httplib::Response& rs) {
    store::Store& st = reader(db);
    const auto job = find_job(rq, rs, st);
    if (!job) return;
    reply(rs, 200, phi_json(*job, st.taps(job->id)));
  });

  // The compaction fit; ?from=&to= select the taps (default: all), ?c= fixes the exponent.
  auto fit_of = [](const httplib::Request& rq, const PhiMean& m) {
    const int last = m.tap.empty() ? 0 : m.tap.back();
    const int from = int_param(rq, "from").value_or(0);
    const int to = int_param(rq, "to").value_or(last);
    const std::optional<double> c = exponent_param(rq);
    if (from < 0 || to < from) throw std::invalid_argument("need 0 <= from <= to");
    return fit_phi(m, from, to, c);
  };

  // Several finished jobs side by side (the paper's Figs. 2-5): ?jobs=1,2,3 and the fit's
  // from, to and c for every job. Errors name the job (CompareError carries the status).
  struct Comparison {
    CompareFitOptions options;
    std::vector<ComparedJob> jobs;
  };
  auto comparison = [db](const httplib::Request& rq) {
    if (!rq.has_param("jobs"))
      throw CompareError(400, "bad parameter",
                         "jobs is required: a comma-separated list of job ids, e.g. jobs=1,2,3");
    Comparison c;
    c.options.from = int_param(rq, "from").value_or(0);
    c.options.to = int_param(rq, "to");
    c.options.c = exponent_param(rq);
    c.jobs = load_comparison(reader(db), parse_job_list(rq.get_param_value("jobs")), c.options);
    return c;
  };
  route("GET", "/v1/compare", [comparison](const httplib::Request& rq, httplib::Response& rs) {
    try {
      const Comparison c = comparison(rq);
      require_converged(c.jobs);
      reply(rs, 200, compare_json(c.jobs, c.options));
    } catch (const CompareError& e) {
      error_reply(rs, e.status(), e.error(), e.what());
    }
  });
  route("GET", "/v1/compare/phi.svg", [comparison](const httplib::Request& rq, httplib::Response& rs) {
    try {
      rs.set_content(compare_phi_svg(comparison(rq).jobs), "image/svg+xml");
    } catch (const CompareError& e) {
      error_reply(rs, e.status(), e.error(), e.what());
    }
  });
  route("GET", "/v1/compare/tau.svg", [comparison](const httplib::Request& rq, httplib::Response& rs) {
    try {
      const std::string view = rq.has_param("view") ? rq.get_param_value("view") : "";
      rs.set_content(compare_tau_svg(comparison(rq).jobs, view), "image/svg+xml");
    } catch (const CompareError& e) {
      error_reply(rs, e.status(), e.error(), e.what());
    }
  });

  route("GET", R"(/v1/jobs/(\d+)/fit)", [db, fit_of](const httplib::Request& rq, httplib::Response& rs) {
    store::Store& st = reader(db);
    const auto job = find_job(rq, rs, st);
    if (!job) return;
    reply(rs, 200, fit_json(job->id, fit_of(rq, phi_mean(st.taps(job->id)))));
  });

  route("GET", R"(/v1/jobs/(\d+)/plots/phi\.svg)", [db, fit_of](const httplib::Request& rq,
                                                            httplib::Response& rs) {
    store::Store& st = reader(db);
    const auto job = find_job(rq, rs, st);
    if (!job) return;
    const PhiMean m = phi_mean(st.taps(job->id));
    std::optional<PhiFit> fit;
    if (m.tap.size() >= 5) fit = fit_of(rq, m);
    rs.set_content(phi_plot_svg(*job, m, fit), "image/svg+xml");
  });

  // Observables: what is stored, one observable pooled over realizations (or one realization),
  // and per-grain values as CSV. msd and trajectories are computed from the stored positions.
  route("GET", R"(/v1/jobs/(\d+)/observables)", [db](const httplib::Request& rq, httplib::Response& rs) {
    store::Store& st = reader(db);
    const auto job = find_job(rq, rs, st);
    if (!job) return;
    std::map<std::string, std::pair<std::set<int>, std::set<int>>> index;
    std::set<std::string> per_grain;
    for (const auto& k : st.observable_index(job->id)) {
      index[k.name].first.insert(k.tap);
      index[k.name].second.insert(k.realization);
      if (k.per_grain) per_grain.insert(k.name);
    }
    json out = json::object();
    for (const auto& [name, tr] : index)
      out[name] = {{"taps", tr.first}, {"realizations", tr.second},
                   {"per_grain", per_grain.count(name) > 0}};
    const json scene = json::parse(job->scene_resolved);
    for (const char* name : {"msd", "trajectories"})
      if (scene.contains("observe") && scene["observe"].contains(name))
        out[name] = {{"from_positions", true}};
    reply(rs, 200, {{"job", job->id}, {"observables", out}});
  });

  route("GET", R"(/v1/jobs/(\d+)/observables/([a-z_0-9]+)\.csv)", [db](const httplib::Request& rq,
                                                                 httplib::Response& rs) {
    store::Store& st = reader(db);
    const auto job = find_job(rq, rs, st);
    if (!job) return;
    const std::string name = rq.matches[2];
    const auto tap = int_param(rq, "tap");
    if (!tap) return error_reply(rs, 400, "bad parameter", "tap is required");
    const int realization = int_param(rq, "realization").value_or(0);
    const auto values = st.observable_grains(job->id, realization, *tap, name);
    const auto pos = st.positions(job->id, realization, *tap);
    if (!values || !pos)
      return error_reply(rs, 404, "no per-grain values",
                         name + " at tap " + std::to_string(*tap) + " of realization " +
                             std::to_string(realization));
    std::string csv = "grain,x,y,z," + name + "\n";
    char line[200];
    for (std::size_t i = 0; i < values->size() && i < pos->size(); ++i) {
      const auto& p = (*pos)[i];
      const double v = (*values)[i];
      if (std::isnan(v))
        std::snprintf(line, sizeof line, "%zu,%.17g,%.17g,%.17g,\n", i, p.x, p.y, p.z);
      else
        std::snprintf(line, sizeof line, "%zu,%.17g,%.17g,%.17g,%.17g\n", i, p.x, p.y, p.z, v);
      csv += line;
    }
    rs.set_content(csv, "text/csv");
  });

  route("GET", R"(/v1/jobs/(\d+)/observables/([a-z_0-9]+))", [db](const httplib::Request& rq,
                                                            httplib::Response& rs) {
    store::Store& st = reader(db);
    const auto job = find_job(rq, rs, st);
    if (!job) return;
    const std::string name = rq.matches[2];
    const engine::Scene scene = api::parse_scene(job->scene_resolved);
    const auto realization = int_param(rq, "realization");
    if (name == "msd" || name == "trajectories") {
      const auto t_w = name == "msd" ? waiting_param(rq, "t_w", *job) : std::nullopt;
      if (name == "msd" && !scene.observe.msd && !t_w)
        return error_reply(rs, 404, "no results",
                           "the scene has no msd: give t_w=N to compute it from the stored positions");
      if (name == "trajectories" && !scene.observe.trajectories)
        return error_reply(rs, 404, "no results", "the scene has no trajectories");
      std::vector<json> results;
      try {
        results = from_stored_positions(st, job->id, scene, name, realization, t_w);
      } catch (const std::invalid_argument& e) {
        return error_reply(rs, 409, "not available yet", e.what());
      }
      if (results.empty()) return error_reply(rs, 404, "no results", name);
      if (name == "trajectories") return reply(rs, 200, {{"job", job->id}, {"trajectories", results}});
      return reply(rs, 200, pool_realizations(name, results));
    }
    const auto tap = int_param(rq, "tap");
    if (!tap) return error_reply(rs, 400, "bad parameter", "tap is required");
    std::vector<json> results;
    for (const auto& row : st.observables(job->id, realization, name, *tap))
      results.push_back(json::parse(row.json));
    if (results.empty())
      return error_reply(rs, 404, "no results",
                         name + " at tap " + std::to_string(*tap) + " (see /v1/jobs/" +
                             std::to_string(job->id) + "/observables)");
    if (realization) return reply(rs, 200, results.front());
    try {
      json pooled = pool_realizations(name, results);
      pooled["realizations_expected"] = job->realizations;
      reply(rs, 200, pooled);
    } catch (const std::invalid_argument& e) {
      error_reply(rs, 422, "cannot pool", e.what());
    }
  });

  // The figure of one observable: ?taps=1,10,100 overlays taps (pooled over the realizations),
  // ?view= picks a panel (voronoi: collapse; displacements: h, cos). msd needs no taps.
  route("GET", R"(/v1/jobs/(\d+)/plots/([a-z_0-9]+)\.svg)", [db](const httplib::Request& rq,
                                                           httplib::Response& rs) {
    store::Store& st = reader(db);
    const auto job = find_job(rq, rs, st);
    if (!job) return;
    const std::string name = rq.matches[2];
    const std::string view = rq.has_param("view") ? rq.get_param_value("view") : "";
    const engine::Scene scene = api::parse_scene(job->scene_resolved);
    std::vector<std::pair<int, json>> by_tap;
    if (name == "trajectories") {
      // One realization's chosen grains, from the stored positions.
      if (!scene.observe.trajectories)
        return error_reply(rs, 404, "no results", "the scene has no trajectories");
      const int realization = int_param(rq, "realization").value_or(0);
      std::vector<json> results;
      try {
        results = from_stored_positions(st, job->id, scene, name, realization);
      } catch (const std::invalid_argument& e) {
        return error_reply(rs, 409, "not available yet", e.what());
      }
      if (results.empty())
        return error_reply(rs, 404, "no results", "job " + std::to_string(job->id) +
                                                      " has no realization " + std::to_string(realization));
      try {
        rs.set_content(trajectories_plot_svg(job->id, view, results.front(), scene.grains.diameter),
                       "image/svg+xml");
      } catch (const std::invalid_argument& e) {
        error_reply(rs, 404, "no such plot", e.what());
      }
      return;
    }
    if (name == "heterogeneity" && view == "fast") {
      try {
        rs.set_content(stored_fast_grains_svg(st, *job, scene, int_param(rq, "realization").value_or(0),
                                              int_param(rq, "tap")),
                       "image/svg+xml");
      } catch (const std::invalid_argument& e) {
        error_reply(rs, 404, "no results", e.what());
      }
      return;
    }
    if (name == "displacements" && view == "kurtosis") {
      // The total displacement since n0 (the paper's n0 = 100, its compaction time), from the
      // stored positions as the msd; n0 defaults to the scene's msd waiting time.
      std::optional<int> n0 = waiting_param(rq, "n0", *job);
      if (!n0 && scene.observe.msd) n0 = scene.observe.msd->waiting_taps;
      if (!n0)
        return error_reply(rs, 400, "bad parameter",
                           "n0 is required: the scene has no msd waiting time to default to");
      std::vector<json> results;
      try {
        results = from_stored_positions(st, job->id, scene, "msd", std::nullopt, n0);
      } catch (const std::invalid_argument& e) {
        return error_reply(rs, 409, "not available yet", e.what());
      }
      if (results.empty()) return error_reply(rs, 404, "no results", "the job has no realizations");
      rs.set_content(kurtosis_plot_svg(job->id, pool_realizations("msd", results)), "image/svg+xml");
      return;
    }
    if (name == "msd") {
      const auto t_w = waiting_param(rq, "t_w", *job);
      if (!scene.observe.msd && !t_w)
        return error_reply(rs, 404, "no results",
                           "the scene has no msd: give t_w=N to compute it from the stored positions");
      std::vector<json> results;
      try {
        results = from_stored_positions(st, job->id, scene, name, std::nullopt, t_w);
      } catch (const std::invalid_argument& e) {
        return error_reply(rs, 409, "not available yet", e.what());
      }
      by_tap.emplace_back(0, pool_realizations(name, results));
    } else {
      std::set<int> taps;
      if (rq.has_param("taps")) {
        std::stringstream list(rq.get_param_value("taps"));
        for (std::string item; std::getline(list, item, ',');) {
          std::size_t used = 0;
          int n = -1;
          try {
            n = std::stoi(item, &used);
          } catch (const std::exception&) {
            used = 0;
          }
          if (used == 0 || used != item.size() || n < 0)
            return error_reply(rs, 400, "bad parameter", "taps must be a comma-separated list of taps");
          taps.insert(n);
        }
      } else {
        for (const auto& k : st.observable_index(job->id))
          if (k.name == name) taps.insert(k.tap);
        // Four taps spread over the run, as the paper overlays them; a figure against the tap
        // takes them all.
        const bool against_tap = (name == "heterogeneity" && view == "taps") ||
                                 (name == "displacements" && view == "alpha2");
        if (taps.size() > 4 && !against_tap) {
          const std::vector<int> all(taps.begin(), taps.end());
          taps = {all.front(), all[all.size() / 3], all[2 * all.size() / 3], all.back()};
        }
      }
      for (int n : taps) {
        std::vector<json> results;
        for (const auto& row : st.observables(job->id, std::nullopt, name, n))
          results.push_back(json::parse(row.json));
        if (!results.empty()) by_tap.emplace_back(n, pool_realizations(name, results));
      }
      if (by_tap.empty())
        return error_reply(rs, 404, "no results", name + " has no stored results at those taps");
    }
    try {
      rs.set_content(observable_plot_svg(job->id, name, view, by_tap), "image/svg+xml");
    } catch (const std::invalid_argument& e) {
      error_reply(rs, 404, "no such plot", e.what());
    }
  });

  route("GET", "/", [db](const httplib::Request&, httplib::Response& rs) {
    store::Store& st = reader(db);
    const auto jobs = st.jobs(std::nullopt, 50, 0);
    std::vector<std::vector<store::TaskRow>> tasks;
    for (const auto& j : jobs) tasks.push_back(st.tasks(j.id));
    rs.set_content(index_html(jobs, tasks), "text/html; charset=utf-8");
  });

  route("GET", R"(/v1/jobs/(\d+)/taps)", [db](const httplib::Request& rq, httplib::Response& rs) {
    store::Store& st = reader(db);
    const auto job = find_job(rq, rs, st);
    if (!job) return;
    const std::int64_t id = job->id;
    const auto from = int_param(rq, "from"), to = int_param(rq, "to");
    const auto realization = int_param(rq, "realization");
    json taps = json::array();
    for (const auto& t : st.taps(id, realization, from, to)) taps.push_back(tap_view(t));
    reply(rs, 200, {{"job", id}, {"taps", taps}});
  });

  route("GET", R"(/v1/jobs/(\d+)/events)", [this, db](const httplib::Request& rq, httplib::Response& rs) {
    const auto job = find_job(rq, rs, reader(db));
    if (!job) return;
    const std::int64_t id = job->id;
    struct Cursor {
      std::map<int, int> next_tap;  // per realization: the next tap to announce
      std::string status;
      bool finished = false;
    };
    auto cursor = std::make_shared<Cursor>();
    const int most = std::max(1, opt_.http_threads - kReservedHttpThreads);
    if (event_streams_.fetch_add(1) >= most) {
      event_streams_.fetch_sub(1);
      return error_reply(rs, 503, "too many event streams",
                         std::to_string(most) + " event streams are open, the most this daemon serves at once (each " +
                             "holds one of its " + std::to_string(opt_.http_threads) +
                             " HTTP threads; the others are kept for the rest of the API)");
    }
    rs.set_header("Cache-Control", "no-cache");
    rs.set_chunked_content_provider(
        "text/event-stream", [this, db, id, cursor](std::size_t, httplib::DataSink& sink) {
          if (cursor->finished) {
            sink.done();
            return true;
          }
          store::Store& st = reader(db);
          const auto job = st.job(id);
          if (!job) { sink.done(); return true; }
          std::string out;
          for (const auto& t : st.tasks(id)) {
            int& next = cursor->next_tap[t.realization];
            if (t.taps_done < next) continue;
            for (const auto& rec : st.taps(id, t.realization, next, t.taps_done)) {
              json ev = tap_view(rec);
              ev["job"] = id;
              out += "event: tap\ndata: " + ev.dump() + "\n\n";
              next = rec.tap + 1;
            }
          }
          if (job->status != cursor->status) {
            cursor->status = job->status;
            json ev{{"job", id}, {"status", job->status}};
            if (job->error) ev["error"] = *job->error;
            out += "event: status\ndata: " + ev.dump() + "\n\n";
          }
          if (!out.empty() && !sink.write(out.data(), out.size())) return false;
          const bool ended = job->status == "done" || job->status == "failed" ||
                             job->status == "cancelled";
          if (ended || stopping_) {
            cursor->finished = true;
            sink.done();
            return true;
          }
          if (out.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(200));
          return sink.is_writable();
        },
        // Called when the response is destroyed: the stream ended, failed, or never started.
        [this](bool) { event_streams_.fetch_sub(1); });
  });

  route("GET", "/v1/health", [this, db](const httplib::Request&, httplib::Response& rs) {
    const auto counts = reader(db).counts();
    reply(rs, 200, {{"status", stopping_ ? "stopping" : "ok"},
                    {"workers", opt_.workers},
                    {"threads_per_worker", opt_.threads_per_worker},
                    {"cores", cores_},
                    {"queued_tasks", counts.queued_tasks},
                    {"running_tasks", counts.running_tasks}});
  });

  route("GET", "/metrics", [this, db](const httplib::Request&, httplib::Response& rs) {
    const auto counts = reader(db).counts();
    std::string text = metrics_.render();
    text += "# HELP taplab_queue_depth Tasks (realizations) waiting for a worker.\n"
            "# TYPE taplab_queue_depth gauge\n"
            "taplab_queue_depth " + std::to_string(counts.queued_tasks) + "\n"
            "# HELP taplab_tasks_running Tasks being simulated.\n"
            "# TYPE taplab_tasks_running gauge\n"
            "taplab_tasks_running " + std::to_string(counts.running_tasks) + "\n"
            "# HELP taplab_event_streams Open /v1/jobs/{id}/events streams.\n"
            "# TYPE taplab_event_streams gauge\n"
            "taplab_event_streams " + std::to_string(event_streams_.load()) + "\n"
            "# HELP taplab_jobs Jobs in the store by status.\n"
            "# TYPE taplab_jobs gauge\n";
    for (const char* s : {"queued", "running", "done", "failed", "cancelled"}) {
      const auto it = counts.jobs_by_status.find(s);
      text += std::string("taplab_jobs{status=\"") + s + "\"} " +
              std::to_string(it == counts.jobs_by_status.end() ? 0 : it->second) + "\n";
    }
    text += "# HELP taplab_taps_recorded Tap records in the store.\n"
            "# TYPE taplab_taps_recorded gauge\n"
            "taplab_taps_recorded " + std::to_string(counts.taps_recorded) + "\n";
    rs.set_content(text, "text/plain; version=0.0.4");
  });

  route("GET", "/v1/effects", [](const httplib::Request&, httplib::Response& rs) {
    json effects = json::array();
    for (const auto& e : engine::effect_registry()) {
      json params = json::array();
      for (const auto& p : e.params)
        params.push_back({{"field", p.pointer}, {"unit", p.unit},
                          {"default", json::parse(p.default_text)}, {"meaning", p.meaning}});
      effects.push_back({{"name", e.name},
                         {"summary", e.summary},
                         {"requires", e.requires_effect ? json(e.requires_effect) : json(nullptr)},
                         {"parameters", params}});
    }
    reply(rs, 200, {{"effects", effects}});
  });

  route("GET", "/v1/openapi.yaml", [](const httplib::Request&, httplib::Response& rs) {
    rs.set_content(std::string(embedded::kOpenApiYaml), "application/yaml");
  });
  route("GET", "/v1/scene.schema.json", [](const httplib::Request&, httplib::Response& rs) {
    rs.set_content(std::string(embedded::kSceneSchemaJson), "application/schema+json");
  });
}

// ---------------------------------------------------------------------------------------------

int serve_command(const ServeOptions& options) {
  // Signals go to one thread that waits for them; the others never see them.
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGTERM);
  sigaddset(&set, SIGINT);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
  signal(SIGPIPE, SIG_IGN);

  Service service(options);
  try {
    service.start();
  } catch (const std::exception& e) {
    log_line(std::string("cannot start: ") + e.what());
    return 1;
  }
  std::thread waiter([&] {
    int sig = 0;
    sigwait(&set, &sig);
    log_line(std::string("received ") + (sig == SIGTERM ? "SIGTERM" : "SIGINT"));
    service.stop();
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
