#include "server/http/support.hpp"

#include <atomic>
#include <charconv>
#include <chrono>
#include <cmath>
#include <regex>
#include <sstream>

#include "api/scene_json.hpp"
#include "server/jobs/cost.hpp"
#include "server/log.hpp"
#include "server/utf8.hpp"

namespace taplab::server::http {

using nlohmann::json;

namespace {
// The readers' connections take their WAL bound from here when they open: -1 (SQLite's default)
// until a daemon with a checkpoint thread starts, then kDaemonWalAutocheckpointPages.
std::atomic<int> g_reader_wal_pages{-1};
}  // namespace

void set_reader_wal_pages(int pages) { g_reader_wal_pages = pages; }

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
                 const std::string& detail, const std::string& field) {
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


store::NewJob new_job(const std::string& given, const engine::Scene& scene, const json& prediction,
                      std::optional<std::string> owner) {
  const int taps = scene.protocol.type == engine::ProtocolType::tap ? scene.protocol.taps : 1;
  return {given, api::scene_to_json(scene).dump(), scene.seed, scene.realizations, taps,
          scene.grains.count, prediction.dump(), std::move(owner)};
}

double grain_taps(const engine::Scene& scene) {
  const int taps = scene.protocol.type == engine::ProtocolType::tap ? scene.protocol.taps : 1;
  return static_cast<double>(scene.grains.count) * taps * static_cast<double>(scene.realizations);
}

json job_progress(const store::JobRow& job, const std::vector<store::TaskRow>& tasks) {
  // Records expected per realization: tap 0 (the prepared pack) and taps 1..T for the tap
  // protocol; one record for a plain run. The scene is read once, not once per task.
  const bool tap = tap_protocol(job);
  const int per = tap ? job.taps + 1 : 1;
  json reals = json::array();
  int done = 0;
  for (const auto& t : tasks) {
    const int recorded = tap ? t.taps_done + 1 : (t.taps_done >= 1 ? 1 : 0);
    done += std::max(0, recorded);
    json r{{"realization", t.realization}, {"status", t.status},
           {"taps_done", std::max(0, tap ? t.taps_done : recorded)},
           {"taps_total", tap ? job.taps : 1}, {"attempts", t.attempts}};
    if (t.error) r["error"] = *t.error;
    reals.push_back(r);
  }
  const int total = per * job.realizations;
  return {{"records_done", done}, {"records_total", total},
          {"fraction", total > 0 ? static_cast<double>(done) / total : 0.0}, {"realizations", reals}};
}

// `taps` (the job's tap records), when given, adds the measured cost and the accuracy indicators
// (the single-job views); the list leaves them out.
json job_view(const store::JobRow& job, const std::vector<store::TaskRow>& tasks,
              const std::vector<engine::TapRecord>* taps) {
  const json progress = job_progress(job, tasks);
  const int done = progress["records_done"], total = progress["records_total"];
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
           {"progress", progress},
           {"timings", timings},
           {"cost", {{"steps", job.steps}, {"particle_steps", job.particle_steps},
                     {"wall_seconds", job.wall_seconds}}},
           {"error", job.error ? json(*job.error) : json(nullptr)},
           {"owner", job.owner ? json(*job.owner) : json(nullptr)}};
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
// answers with 400 (std::stol's own std::out_of_range would reach it as a 500).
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

std::optional<std::int64_t> route_id(const httplib::Request& rq) {
  const std::string v = rq.matches[1];
  std::int64_t id = 0;
  const auto [end, ec] = std::from_chars(v.data(), v.data() + v.size(), id);
  if (ec != std::errc() || end != v.data() + v.size()) return std::nullopt;
  return id;
}

// The job a /v1/jobs/{id}... route names, read through `st`; StatusError 404 when there is none.
store::JobRow require_job(const httplib::Request& rq, store::JobStore& st) {
  const auto id = route_id(rq);
  std::optional<store::JobRow> job = id ? st.job(*id) : std::nullopt;
  if (!job) throw StatusError(404, "no such job", "job " + std::string(rq.matches[1]));
  return *job;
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
json scene_errors_body(const api::SceneErrors& e) {
  json problems = json::array();
  for (const auto& fe : e.errors)
    problems.push_back({{"error", "invalid field"}, {"field", fe.pointer}, {"detail", fe.message}});
  json body{{"error", "invalid scene"}, {"errors", problems}};
  if (!e.errors.empty()) {
    body["field"] = e.errors.front().pointer;
    body["detail"] = e.errors.front().message;
  }
  return body;
}

json sweep_errors_body(const api::SweepErrors& e) {
  json problems = json::array();
  for (const auto& x : e.errors)
    problems.push_back({{"error", "invalid field"},
                        {"field", x.field},
                        {"detail", x.message},
                        {"axis", x.axis ? json(*x.axis) : json(nullptr)},
                        {"child", x.child ? json(*x.child) : json(nullptr)},
                        {"point", x.point}});
  json body{{"error", "invalid sweep"}, {"errors", problems}, {"unlisted_errors", e.unlisted}};
  if (!e.errors.empty()) {
    const auto& first = e.errors.front();
    body["field"] = first.field;
    body["detail"] = (first.child ? "child " + std::to_string(*first.child) + ": " : std::string()) + first.message;
  }
  return body;
}

void check_json_body(const std::string& body) {
  if (const std::size_t bad = utf8::first_malformed(body); bad != body.size())
    throw StatusError(400, "body is not UTF-8",
                      "byte " + std::to_string(bad) + " is not part of a well-formed UTF-8 sequence "
                      "(RFC 8259: JSON text is UTF-8)");
  if (!json::accept(body)) {
    std::string detail = "the body is not a JSON document";
    try {
      const json unused = json::parse(body);  // throws: its message is the detail
    } catch (const json::exception& e) {
      detail = e.what();
    }
    throw StatusError(400, "body is not JSON", detail);
  }
}

json parse_json_body(const std::string& body) {
  check_json_body(body);
  return json::parse(body);
}

CompareFitOptions fit_options_param(const httplib::Request& rq) {
  CompareFitOptions o;
  o.from = int_param(rq, "from").value_or(0);
  o.to = int_param(rq, "to");
  o.c = exponent_param(rq);
  return o;
}

std::set<int> tap_list_param(const httplib::Request& rq, const char* name) {
  std::set<int> taps;
  std::stringstream list(rq.get_param_value(name));
  for (std::string item; std::getline(list, item, ',');) {
    int n = -1;
    const auto [end, ec] = std::from_chars(item.data(), item.data() + item.size(), n);
    if (item.empty() || ec != std::errc() || end != item.data() + item.size() || n < 0)
      throw std::invalid_argument(std::string(name) + " must be a comma-separated list of taps");
    taps.insert(n);
  }
  return taps;
}

}  // namespace taplab::server::http
