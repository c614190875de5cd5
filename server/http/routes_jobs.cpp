// The routes of the job queue: submit, list, show, cancel a job, its tap records, and its live
// progress as server-sent events.
#include <algorithm>
#include <chrono>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "api/scene_json.hpp"
#include "server/http/service.hpp"
#include "server/http/support.hpp"
#include "server/jobs/stored_pack.hpp"
#include "server/log.hpp"
#include "server/utf8.hpp"

namespace taplab::server {

using namespace http;
using nlohmann::json;

// POST /v1/jobs
void Service::post_job(const httplib::Request& rq, httplib::Response& rs) {
  // Syntax first (400), then the scene (422). The scene is read by api::parse_scene, as
  // `taplab validate` reads it, so that duplicate keys and numbers beyond a double (1e999) are
  // reported as invalid fields: json::parse + scene_from_json accepted the first silently and
  // let the second escape as a 500.
  check_json_body(rq.body);
  const engine::Scene scene = api::parse_scene(rq.body);  // api::SceneErrors: 422
  store::Store& st = reader(opt_.db);
  check_stored_pack(scene, st);  // initial.from: 422 naming the field
  const std::string full = std::to_string(opt_.max_queued_jobs) + " jobs are already queued";
  // A first look spares the prediction when the queue is plainly full; the insert below
  // counts again inside its transaction, which is what keeps the limit.
  if (st.count_jobs(std::string_view("queued")) >= opt_.max_queued_jobs)
    throw StatusError(503, "queue full", full);
  const auto user = requester(rq);
  require_within_limits(user, st, 1, grain_taps(scene));  // 429, before the prediction's work
  // The cost is predicted now, before any worker runs the job, from what the store holds.
  const json prediction =
      predict_cost(scene, st, throughput(st, scene.grains.count), opt_.workers, now_unix());
  store::Store::Created as_created;
  const store::NewJob row =
      new_job(rq.body, scene, prediction, user ? std::optional<std::string>(user->user) : std::nullopt);
  const std::optional<std::int64_t> created_id = st.create_job_if_room(row, opt_.max_queued_jobs, &as_created);
  if (!created_id) throw StatusError(503, "queue full", full);
  const std::int64_t id = *created_id;
  log_line("job " + std::to_string(id) + ": queued (" + std::to_string(scene.grains.count) +
           " grains, " + std::to_string(scene.realizations) + " realization(s), " +
           std::to_string(row.taps) + " taps)");
  // The answer shows the job as created (queued), read in the transaction that created it: a
  // worker polling the queue may claim it right after the commit, and a read after it could
  // already say "running".
  const std::vector<engine::TapRecord> none;
  const json created = job_view(as_created.job, as_created.tasks, &none);
  workers_->notify();
  rs.set_header("Location", "/v1/jobs/" + std::to_string(id));
  reply(rs, 201, created);
}

// GET /v1/jobs
void Service::list_jobs(const httplib::Request& rq, httplib::Response& rs) {
  std::optional<std::string> status;
  if (rq.has_param("status")) {
    status = rq.get_param_value("status");
    static const std::set<std::string> known{"queued", "running", "done", "failed", "cancelled"};
    if (!known.count(*status))
      throw StatusError(400, "bad parameter",
                         "status must be one of queued, running, done, failed, cancelled");
  }
  const int limit = int_param(rq, "limit").value_or(50);
  const int offset = int_param(rq, "offset").value_or(0);
  if (limit < 1 || limit > 1000 || offset < 0)
    throw StatusError(400, "bad parameter", "limit must be in [1, 1000], offset >= 0");
  std::optional<std::string> owner;
  if (rq.has_param("owner")) owner = rq.get_param_value("owner");
  store::Store& st = reader(opt_.db);
  const std::optional<std::string_view> filter =
      status ? std::optional<std::string_view>(*status) : std::nullopt;
  const std::optional<std::string_view> of = owner ? std::optional<std::string_view>(*owner) : std::nullopt;
  json jobs = json::array();
  for (const auto& j : st.jobs(filter, limit, offset, of)) {
    json v = job_view(j, st.tasks(j.id));
    v.erase("scene");
    jobs.push_back(v);
  }
  reply(rs, 200, {{"jobs", jobs}, {"total", st.count_jobs(filter, of)}, {"limit", limit},
                  {"offset", offset}});
}

// GET /v1/jobs/{id}
void Service::get_job(const httplib::Request& rq, httplib::Response& rs) {
  store::Store& st = reader(opt_.db);
  const store::JobRow job = require_job(rq, st);
  const auto taps = st.taps(job.id);
  reply(rs, 200, job_view(job, st.tasks(job.id), &taps));
}

// DELETE /v1/jobs/{id}
void Service::cancel_job(const httplib::Request& rq, httplib::Response& rs) {
  store::Store& st = reader(opt_.db);
  const store::JobRow job = require_job(rq, st);
  const std::int64_t id = job.id;
  require_owner(rq, job.owner, "job " + std::to_string(id));
  if (!st.request_cancel(id))
    throw StatusError(409, "job already ended", "job " + std::to_string(id) + " is " + st.job(id)->status);
  workers_->cancel(id);
  log_line("job " + std::to_string(id) + ": cancellation requested");
  const auto taps = st.taps(id);
  reply(rs, 202, job_view(*st.job(id), st.tasks(id), &taps));
}

// GET /v1/jobs/{id}/taps
void Service::get_taps(const httplib::Request& rq, httplib::Response& rs) {
  store::Store& st = reader(opt_.db);
  const store::JobRow job = require_job(rq, st);
  const std::int64_t id = job.id;
  const auto from = int_param(rq, "from"), to = int_param(rq, "to");
  const auto realization = int_param(rq, "realization");
  json taps = json::array();
  for (const auto& t : st.taps(id, realization, from, to)) taps.push_back(tap_view(t));
  reply(rs, 200, {{"job", id}, {"taps", taps}});
}

// GET /v1/jobs/{id}/events: server-sent events, one per recorded tap and one per change of the
// job's status, until the job ends.
void Service::job_events(const httplib::Request& rq, httplib::Response& rs) {
  const std::int64_t id = require_job(rq, reader(opt_.db)).id;
  struct Cursor {
    std::map<int, int> next_tap;  // per realization: the next tap to announce
    std::string status;
    bool finished = false;
  };
  auto cursor = std::make_shared<Cursor>();
  const int most = std::max(1, opt_.http_threads - kReservedHttpThreads);
  if (event_streams_.fetch_add(1) >= most) {
    event_streams_.fetch_sub(1);
    throw StatusError(503, "too many event streams",
                       std::to_string(most) + " event streams are open, the most this daemon serves at once (each " +
                           "holds one of its " + std::to_string(opt_.http_threads) +
                           " HTTP threads; the others are kept for the rest of the API)");
  }
  rs.set_header("Cache-Control", "no-cache");
  rs.set_chunked_content_provider(
      "text/event-stream", [this, id, cursor](std::size_t, httplib::DataSink& sink) {
        if (cursor->finished) {
          sink.done();
          return true;
        }
        store::Store& st = reader(opt_.db);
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
}

}  // namespace taplab::server
