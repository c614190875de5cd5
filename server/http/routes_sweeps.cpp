// The routes of sweeps: one request expanded into child jobs (the product of its axes), shown,
// cancelled, summarised (the compaction fits and the power laws across V) and plotted together.
#include <algorithm>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "api/sweep.hpp"
#include "server/figures/sweep.hpp"
#include "server/http/service.hpp"
#include "server/http/support.hpp"
#include "server/jobs/stored_pack.hpp"
#include "server/log.hpp"

namespace taplab::server {

using namespace http;
using nlohmann::json;

namespace {

// The sum of the children's predictions: core time (every realization of every child), and the
// elapsed time if the daemon's workers take the children's realizations one after another.
json sum_predictions(const std::vector<json>& predictions, int workers) {
  double wall = 0, particle_steps = 0;
  bool known = true;
  for (const auto& p : predictions) {
    if (!p.value("wall_seconds", json(nullptr)).is_number()) known = false;
    else wall += p["wall_seconds"].get<double>();
    if (p.value("particle_steps", json(nullptr)).is_number()) particle_steps += p["particle_steps"].get<double>();
  }
  const int w = std::max(1, workers);
  return {{"children", predictions.size()},
          {"wall_seconds", known ? json(wall) : json(nullptr)},
          {"core_hours", known ? json(wall / 3600.0) : json(nullptr)},
          {"particle_steps", particle_steps},
          {"workers", w},
          {"elapsed_seconds", known ? json(wall / w) : json(nullptr)},
          {"detail", "the sum of the children's predictions (each as GET /v1/jobs/{id} shows it); elapsed: the "
                     "core time spread over this daemon's workers, waiting in the queue not included"}};
}

json sweep_view(const store::SweepRow& s, store::Store& st, bool with_jobs) {
  std::vector<store::JobRow> children;
  json jobs = json::array();
  std::map<std::string, int> by_status{{"queued", 0}, {"running", 0}, {"done", 0}, {"failed", 0}, {"cancelled", 0}};
  long long done = 0, total = 0;
  for (std::size_t k = 0; k < s.jobs.size(); ++k) {
    const auto job = st.job(s.jobs[k]);
    if (!job) continue;
    children.push_back(*job);
    ++by_status[job->status];
    json progress = job_progress(*job, st.tasks(job->id));
    done += progress["records_done"].get<long long>();
    total += progress["records_total"].get<long long>();
    if (with_jobs) {
      progress.erase("realizations");
      jobs.push_back({{"child", k},
                      {"job", job->id},
                      {"point", json::parse(s.points[k])},
                      {"status", job->status},
                      {"progress", progress},
                      {"error", job->error ? json(*job->error) : json(nullptr)}});
    }
  }
  const json prediction = s.prediction ? json::parse(*s.prediction, nullptr, false) : json(nullptr);
  json out{{"id", s.id},
           {"status", sweep_status(children)},
           {"created", iso_time(s.created_at)},
           {"owner", s.owner ? json(*s.owner) : json(nullptr)},
           {"axes", json::parse(s.axes)},
           {"children", s.jobs.size()},
           {"jobs_by_status", by_status},
           {"progress", {{"records_done", done}, {"records_total", total},
                         {"fraction", total > 0 ? static_cast<double>(done) / static_cast<double>(total) : 0.0}}},
           {"prediction", prediction.is_discarded() ? json(nullptr) : prediction}};
  if (with_jobs) {
    out["jobs"] = jobs;
    const json body = json::parse(s.body, nullptr, false);
    out["scene"] = body.is_object() && body.contains("scene") ? body["scene"] : json(nullptr);
  }
  return out;
}

store::SweepRow require_sweep(const httplib::Request& rq, store::JobStore& st) {
  const auto id = route_id(rq);
  auto s = id ? st.sweep(*id) : std::nullopt;
  if (!s) throw StatusError(404, "no such sweep", "sweep " + std::string(rq.matches[1]));
  return *s;
}

}  // namespace

// POST /v1/sweeps
void Service::post_sweep(const httplib::Request& rq, httplib::Response& rs) {
  const json body = parse_json_body(rq.body);  // 400 for a body that is not JSON
  api::Sweep sweep = api::parse_sweep(body);  // api::SweepErrors: 422
  store::Store& st = reader(opt_.db);
  // What the scenes cannot say alone: a stored pack to start from (initial.from).
  // Children that differ only in what the check does not read share its answer: a sweep over V
  // from one preparation reads the packs once, not once per child.
  std::vector<api::SweepError> problems;
  std::map<std::string, std::vector<api::FieldError>> checked;
  for (std::size_t k = 0; k < sweep.children.size(); ++k) {
    const engine::Scene& sc = sweep.children[k].scene;
    if (!sc.initial || !sc.initial->from) continue;
    const std::string key = json::array({sc.initial->from->job, sc.initial->from->tap, sc.realizations,
                                         sc.grains.count, sc.grains.diameter, sc.box.side, sc.box.max_height,
                                         static_cast<int>(sc.floor.type)})
                                .dump();
    auto it = checked.find(key);
    if (it == checked.end()) {
      std::vector<api::FieldError> errors;
      try {
        check_stored_pack(sc, st);
      } catch (const api::SceneErrors& e) {
        errors = e.errors;
      }
      it = checked.emplace(key, std::move(errors)).first;
    }
    for (const auto& fe : it->second) problems.push_back(api::child_error(sweep, k, fe));
  }
  if (!problems.empty()) throw api::sweep_errors(std::move(problems));
  const std::int64_t n = static_cast<std::int64_t>(sweep.children.size());
  const std::string full = "a sweep of " + std::to_string(n) + " jobs would take the queue above its " +
                           std::to_string(opt_.max_queued_jobs) + " queued jobs";
  if (st.count_jobs(std::string_view("queued")) + n > opt_.max_queued_jobs) throw StatusError(503, "queue full", full);

  store::NewSweep row;
  const auto user = requester(rq);
  double largest = 0;
  for (const auto& child : sweep.children) largest = std::max(largest, grain_taps(child.scene));
  require_within_limits(user, st, n, largest);
  if (user) row.owner = user->user;
  row.body = body.dump();
  row.axes = body.at("axes").dump();
  std::map<int, Throughput> rates;  // by grain count
  std::vector<json> predictions;
  const double now = now_unix();
  for (const auto& child : sweep.children) {
    const engine::Scene& scene = child.scene;
    auto rate = rates.find(scene.grains.count);
    if (rate == rates.end()) rate = rates.emplace(scene.grains.count, throughput(st, scene.grains.count)).first;
    const json prediction = predict_cost(scene, st, rate->second, opt_.workers, now);
    predictions.push_back(prediction);
    row.jobs.push_back(new_job(child.given.dump(), scene, prediction, row.owner));
    row.points.push_back(child.point.dump());
  }
  row.prediction = sum_predictions(predictions, opt_.workers).dump();
  const std::optional<std::int64_t> id = st.create_sweep_if_room(row, opt_.max_queued_jobs);
  if (!id) throw StatusError(503, "queue full", full);
  log_line("sweep " + std::to_string(*id) + ": queued, " + std::to_string(n) + " jobs");
  workers_->notify();
  rs.set_header("Location", "/v1/sweeps/" + std::to_string(*id));
  reply(rs, 201, sweep_view(*st.sweep(*id), st, true));
}

// GET /v1/sweeps
void Service::list_sweeps(const httplib::Request& rq, httplib::Response& rs) {
  const int limit = int_param(rq, "limit").value_or(50);
  const int offset = int_param(rq, "offset").value_or(0);
  if (limit < 1 || limit > 1000 || offset < 0)
    throw StatusError(400, "bad parameter", "limit must be in [1, 1000], offset >= 0");
  store::Store& st = reader(opt_.db);
  json list = json::array();
  for (const auto& s : st.sweeps(limit, offset)) list.push_back(sweep_view(s, st, false));
  reply(rs, 200, {{"sweeps", list}, {"total", st.count_sweeps()}, {"limit", limit}, {"offset", offset}});
}

// GET /v1/sweeps/{id}
void Service::get_sweep(const httplib::Request& rq, httplib::Response& rs) {
  store::Store& st = reader(opt_.db);
  reply(rs, 200, sweep_view(require_sweep(rq, st), st, true));
}

// DELETE /v1/sweeps/{id}: cancels every child that has not ended.
void Service::cancel_sweep(const httplib::Request& rq, httplib::Response& rs) {
  store::Store& st = reader(opt_.db);
  const store::SweepRow s = require_sweep(rq, st);
  require_owner(rq, s.owner, "sweep " + std::to_string(s.id));
  int requested = 0;
  for (const std::int64_t job : s.jobs)
    if (st.request_cancel(job)) {
      workers_->cancel(job);
      ++requested;
    }
  if (requested == 0)
    throw StatusError(409, "sweep already ended", "every job of sweep " + std::to_string(s.id) + " has ended");
  log_line("sweep " + std::to_string(s.id) + ": cancellation requested for " + std::to_string(requested) + " jobs");
  reply(rs, 202, sweep_view(s, st, true));
}

// GET /v1/sweeps/{id}/summary
void Service::get_sweep_summary(const httplib::Request& rq, httplib::Response& rs) {
  store::Store& st = reader(opt_.db);
  const store::SweepRow s = require_sweep(rq, st);
  reply(rs, 200, sweep_summary(st, s, fit_options_param(rq)));
}

// GET /v1/sweeps/{id}/plots/{name}.svg
void Service::sweep_plot_svg(const httplib::Request& rq, httplib::Response& rs) {
  store::Store& st = reader(opt_.db);
  const store::SweepRow s = require_sweep(rq, st);
  rs.set_content(sweep_plot(st, s, rq.matches[2]), "image/svg+xml");
}

}  // namespace taplab::server
