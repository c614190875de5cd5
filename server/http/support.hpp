// What the routes share: the store connection of the HTTP thread, the JSON replies, the views
// of a job and a tap, and the query parameters read strictly (a malformed one is the client's
// mistake: std::invalid_argument, answered 400; a missing job is StatusError 404). Internal to
// server/http/.
#pragma once

#include <cstdint>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <httplib.h>
#include <nlohmann/json.hpp>

#include "api/scene_json.hpp"
#include "api/sweep.hpp"
#include "engine/records.hpp"
#include "server/figures/compare.hpp"
#include "server/status_error.hpp"
#include "store/store.hpp"

namespace taplab::server::http {

// The store through this HTTP thread's own connection (one connection per thread), opened on
// first use with the WAL bound set_reader_wal_pages gave (-1: SQLite's default).
store::Store& reader(const std::string& path);
void set_reader_wal_pages(int pages);

void reply(httplib::Response& rs, int code, const nlohmann::json& body);
void error_reply(httplib::Response& rs, int code, const std::string& error,
                 const std::string& detail, const std::string& field = "");

std::string iso_time(std::optional<double> unix_seconds);  // "" for none
double now_unix();

// A job as the API shows it. `taps` (the job's tap records), when given, adds the measured cost
// and the accuracy indicators (the single-job views); the list leaves them out.
// The store's row for a scene about to be queued: the text as given, the resolved scene, its
// predicted cost and owner.
store::NewJob new_job(const std::string& given, const engine::Scene& scene, const nlohmann::json& prediction,
                      std::optional<std::string> owner);
// Grains x taps x realizations: a job's size, as the per-user limit counts it.
double grain_taps(const engine::Scene& scene);

// Its progress alone (job_view's "progress"): records done and expected, and per realization.
nlohmann::json job_progress(const store::JobRow& job, const std::vector<store::TaskRow>& tasks);
nlohmann::json job_view(const store::JobRow& job, const std::vector<store::TaskRow>& tasks,
                        const std::vector<engine::TapRecord>* taps = nullptr);
nlohmann::json tap_view(const engine::TapRecord& t);

// The 422 body of an invalid scene: every problem's field and detail, the first one's on top.
nlohmann::json scene_errors_body(const api::SceneErrors& e);
// The 422 body of an invalid sweep: the same, each problem with its child, point and axis.
nlohmann::json sweep_errors_body(const api::SweepErrors& e);

// A request body that must be a JSON document: 400 (StatusError) for one that is not UTF-8 or
// not JSON, naming the byte or the parser's message. Returns the text's document.
nlohmann::json parse_json_body(const std::string& body);
// The checks of parse_json_body without keeping the document (a scene is read from the text).
void check_json_body(const std::string& body);

// ?from=, ?to=, ?c=: the compaction fit's taps and fixed exponent, for each job compared.
CompareFitOptions fit_options_param(const httplib::Request& rq);

// The {id} of a /v1/jobs/{id} or /v1/sweeps/{id} route. Digits too many for an int64 name
// nothing: nullopt, answered 404 (not a std::out_of_range, which would be answered 500).
std::optional<std::int64_t> route_id(const httplib::Request& rq);

// The job a /v1/jobs/{id}... route names; StatusError 404 "no such job" when there is none.
store::JobRow require_job(const httplib::Request& rq, store::JobStore& st);

// Metrics group requests by route, not by job id: "/v1/jobs/{id}/phi".
std::string route_of(const std::string& path);

// A query parameter that must be a whole number (32-bit); nullopt when absent.
std::optional<int> int_param(const httplib::Request& rq, const char* name);
// ?c=: the fixed exponent of the compaction fit, a positive number.
std::optional<double> exponent_param(const httplib::Request& rq);
// A waiting time (t_w, n0): a tap in [0, protocol.taps).
std::optional<int> waiting_param(const httplib::Request& rq, const char* name,
                                 const store::JobRow& job);
// "1,10,100": taps >= 0.
std::set<int> tap_list_param(const httplib::Request& rq, const char* name);

// Runs f; a std::invalid_argument it throws becomes StatusError(status, error): for a call whose
// refusal means something more specific than a bad parameter (a plot that does not exist: 404,
// positions not recorded yet: 409).
template <class F>
auto or_status(int status, const char* error, F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const std::invalid_argument& e) {
    throw StatusError(status, error, e.what());
  }
}

}  // namespace taplab::server::http
