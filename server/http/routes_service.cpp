// The routes about the service itself: the HTML page, health, Prometheus metrics, the effects
// the engine offers, and the API's own description (OpenAPI, the scene's JSON Schema).
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/effects.hpp"
#include "server/figures/results.hpp"
#include "server/http/embedded.hpp"
#include "server/http/service.hpp"
#include "server/http/support.hpp"

namespace taplab::server {

using namespace http;
using nlohmann::json;

// GET /: the HTML page of the jobs, 50 a page, newest first; ?page=N (from 1) the older ones.
void Service::index_page(const httplib::Request& rq, httplib::Response& rs) {
  store::Store& st = reader(opt_.db);
  JobsPage page;
  page.number = int_param(rq, "page").value_or(1);
  if (page.number < 1) throw std::invalid_argument("page must be 1 or more");
  page.total = st.count_jobs(std::nullopt);
  const std::int64_t offset = static_cast<std::int64_t>(page.number - 1) * page.per_page;
  if (offset > std::numeric_limits<int>::max()) throw std::invalid_argument("page is too large");
  const auto jobs = st.jobs(std::nullopt, page.per_page, static_cast<int>(offset));
  std::vector<std::vector<store::TaskRow>> tasks;
  for (const auto& j : jobs) tasks.push_back(st.tasks(j.id));
  rs.set_content(index_html(jobs, tasks, page), "text/html; charset=utf-8");
}

// GET /v1/health
void Service::health(const httplib::Request&, httplib::Response& rs) {
  const auto counts = reader(opt_.db).counts();
  reply(rs, 200, {{"status", stopping_ ? "stopping" : "ok"},
                  {"version", TAPLAB_VERSION},
                  {"store", store::is_postgres_location(opt_.db) ? "postgresql" : "sqlite"},
                  {"workers", opt_.workers},
                  {"threads_per_worker", opt_.threads_per_worker},
                  {"cores", cores_},
                  {"queued_tasks", counts.queued_tasks},
                  {"running_tasks", counts.running_tasks}});
}

// GET /metrics
void Service::metrics_text(const httplib::Request&, httplib::Response& rs) {
  const auto counts = reader(opt_.db).counts();
  std::string text = metrics_.render();
  text += "# HELP taplab_build_info The daemon's version (the value is always 1).\n"
          "# TYPE taplab_build_info gauge\n"
          "taplab_build_info{version=\"" TAPLAB_VERSION "\"} 1\n";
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
}

// GET /v1/effects
void Service::effects(const httplib::Request&, httplib::Response& rs) {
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
}

// GET /v1/openapi.yaml
void Service::openapi(const httplib::Request&, httplib::Response& rs) {
  rs.set_content(std::string(embedded::kOpenApiYaml), "application/yaml");
}

// GET /v1/scene.schema.json
void Service::scene_schema(const httplib::Request&, httplib::Response& rs) {
  rs.set_content(std::string(embedded::kSceneSchemaJson), "application/schema+json");
}

}  // namespace taplab::server
