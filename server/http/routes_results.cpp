// The routes of a job's results: Φ(n) and its fit, the observables (stored, or computed from
// the stored positions) as JSON, CSV and figures, and the comparison of several jobs.
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "api/formats/positions.hpp"
#include "api/scene_json.hpp"
#include "server/figures/compare.hpp"
#include "server/figures/results.hpp"
#include "server/http/service.hpp"
#include "server/http/support.hpp"
#include "server/jobs/observe.hpp"

namespace taplab::server {

using namespace http;
using nlohmann::json;

namespace {

// The compaction fit; ?from=&to= select the taps (default: all), ?c= fixes the exponent.
PhiFit fit_of(const httplib::Request& rq, const PhiMean& m) {
  const int last = m.tap.empty() ? 0 : m.tap.back();
  const int from = int_param(rq, "from").value_or(0);
  const int to = int_param(rq, "to").value_or(last);
  const std::optional<double> c = exponent_param(rq);
  if (from < 0 || to < from) throw std::invalid_argument("need 0 <= from <= to");
  return fit_phi(m, from, to, c);
}

// ?jobs=1,2,3 and the fit's from, to and c for every job. Errors name the job (CompareError).
struct Comparison {
  CompareFitOptions options;
  std::vector<ComparedJob> jobs;
};
Comparison comparison(const std::string& db, const httplib::Request& rq) {
  if (!rq.has_param("jobs"))
    throw CompareError(400, "bad parameter",
                       "jobs is required: a comma-separated list of job ids, e.g. jobs=1,2,3");
  Comparison c;
  c.options = fit_options_param(rq);
  c.jobs = load_comparison(reader(db), parse_job_list(rq.get_param_value("jobs")), c.options);
  return c;
}

// msd and trajectories from the stored positions; 409 while the positions they need are not
// recorded yet.
std::vector<json> stored(store::JobStore& st, std::int64_t job, const engine::Scene& scene,
                         const std::string& name, std::optional<int> realization,
                         std::optional<int> waiting = std::nullopt) {
  return or_status(409, "not available yet", [&] {
    return from_stored_positions(st, job, scene, name, realization, waiting);
  });
}

// One realization's chosen grains, from the stored positions.
std::string trajectories_svg(store::JobStore& st, const store::JobRow& job,
                             const engine::Scene& scene, const std::string& view,
                             int realization) {
  if (!scene.observe.trajectories)
    throw StatusError(404, "no results", "the scene has no trajectories");
  const std::vector<json> results = stored(st, job.id, scene, "trajectories", realization);
  if (results.empty())
    throw StatusError(404, "no results", "job " + std::to_string(job.id) +
                                             " has no realization " + std::to_string(realization));
  return or_status(404, "no such plot", [&] {
    return trajectories_plot_svg(job.id, view, results.front(), scene.grains.diameter);
  });
}

// The total displacement since n0 (the paper's n0 = 100, its compaction time), from the stored
// positions as the msd; n0 defaults to the scene's msd waiting time.
std::string kurtosis_svg(store::JobStore& st, const store::JobRow& job,
                         const engine::Scene& scene, std::optional<int> n0) {
  if (!n0 && scene.observe.msd) n0 = scene.observe.msd->waiting_taps;
  if (!n0)
    throw StatusError(400, "bad parameter",
                      "n0 is required: the scene has no msd waiting time to default to");
  const std::vector<json> results = stored(st, job.id, scene, "msd", std::nullopt, n0);
  if (results.empty()) throw StatusError(404, "no results", "the job has no realizations");
  return kurtosis_plot_svg(job.id, pool_realizations("msd", results));
}

std::vector<std::pair<int, json>> msd_by_tap(store::JobStore& st, const store::JobRow& job,
                                             const engine::Scene& scene, std::optional<int> t_w) {
  if (!scene.observe.msd && !t_w)
    throw StatusError(404, "no results",
                      "the scene has no msd: give t_w=N to compute it from the stored positions");
  return {{0, pool_realizations("msd", stored(st, job.id, scene, "msd", std::nullopt, t_w))}};
}

// A stored observable pooled over the realizations at each tap of ?taps=, or at four taps spread
// over the run, as the paper overlays them (a figure against the tap takes them all).
std::vector<std::pair<int, json>> pooled_by_tap(store::JobStore& st, std::int64_t job,
                                                const std::string& name, const std::string& view,
                                                const httplib::Request& rq) {
  std::set<int> taps;
  if (rq.has_param("taps")) {
    taps = tap_list_param(rq, "taps");
  } else {
    for (const auto& k : st.observable_index(job))
      if (k.name == name) taps.insert(k.tap);
    const bool against_tap = (name == "heterogeneity" && view == "taps") ||
                             (name == "displacements" && view == "alpha2");
    if (taps.size() > 4 && !against_tap) {
      const std::vector<int> all(taps.begin(), taps.end());
      taps = {all.front(), all[all.size() / 3], all[2 * all.size() / 3], all.back()};
    }
  }
  std::vector<std::pair<int, json>> by_tap;
  for (int n : taps) {
    std::vector<json> results;
    for (const auto& row : st.observables(job, std::nullopt, name, n))
      results.push_back(json::parse(row.json));
    if (!results.empty()) by_tap.emplace_back(n, pool_realizations(name, results));
  }
  if (by_tap.empty())
    throw StatusError(404, "no results", name + " has no stored results at those taps");
  return by_tap;
}

// What GET /v1/jobs/{id}/positions was asked for: ?format= (xyz, lammps, csv; default xyz),
// ?realization= (default 0), and ?tap=N or ?taps=all. Each bad value is a 400 naming its parameter.
struct PositionsQuery {
  std::string format = "xyz";
  int realization = 0;
  std::optional<int> tap;  // nullopt: taps=all
};
PositionsQuery positions_query(const httplib::Request& rq, const store::JobRow& job) {
  PositionsQuery q;
  if (rq.has_param("format")) q.format = rq.get_param_value("format");
  if (q.format != "xyz" && q.format != "lammps" && q.format != "csv")
    throw std::invalid_argument("format must be one of xyz, lammps, csv, got '" + q.format + "'");
  q.realization = int_param(rq, "realization").value_or(0);
  if (q.realization < 0 || q.realization >= job.realizations)
    throw std::invalid_argument("realization must be in [0, " + std::to_string(job.realizations) +
                                "), got " + std::to_string(q.realization));
  q.tap = int_param(rq, "tap");
  if (rq.has_param("taps")) {
    if (rq.get_param_value("taps") != "all")
      throw std::invalid_argument("taps must be 'all' (every stored tap), got '" +
                                  rq.get_param_value("taps") + "'; one tap is tap=N");
    if (q.tap) throw std::invalid_argument("tap and taps=all are exclusive: give one");
  } else if (!q.tap) {
    throw std::invalid_argument("tap is required (or taps=all): tap=N, N in [0, " +
                                std::to_string(job.taps) + "]");
  }
  if (q.tap && (*q.tap < 0 || *q.tap > job.taps))
    throw std::invalid_argument("tap must be in [0, " + std::to_string(job.taps) + "], got " +
                                std::to_string(*q.tap));
  return q;
}

// One frame in the asked format; a CSV's header is written once, before the first.
std::string positions_text(const std::string& format, const api::formats::PositionsFrame& f,
                           bool with_tap) {
  if (format == "lammps") return api::formats::lammps_dump_frame(f);
  if (format == "csv") return api::formats::positions_csv_rows(f, with_tap);
  return api::formats::extxyz_frame(f);
}

}  // namespace

// GET /v1/jobs/{id}/positions: the unwrapped positions of every mobile grain after one tap of
// one realization as stored, or every stored tap of it (taps=all) as a trajectory, streamed a
// frame at a time (each frame read from the store as it is sent).
void Service::get_positions(const httplib::Request& rq, httplib::Response& rs) {
  store::Store& st = reader(opt_.db);
  const store::JobRow job = require_job(rq, st);
  const PositionsQuery q = positions_query(rq, job);
  const engine::Scene scene = api::parse_scene(job.scene_resolved);
  api::formats::PositionsFrame frame{{}, scene.box.side, 0.5 * scene.grains.diameter, job.id,
                                     q.realization, 0};
  const std::string type = q.format == "csv" ? "text/csv" : "text/plain";
  const std::string name = "job-" + std::to_string(job.id) + "-r" + std::to_string(q.realization) +
                           (q.tap ? "-tap" + std::to_string(*q.tap) : std::string()) +
                           (q.format == "xyz" ? ".xyz" : q.format == "lammps" ? ".dump" : ".csv");
  const std::string which = "realization " + std::to_string(q.realization) + " of job " +
                            std::to_string(job.id);
  rs.set_header("Content-Disposition", "attachment; filename=\"" + name + "\"");
  if (q.tap) {
    const auto positions = st.positions(job.id, q.realization, *q.tap);
    if (!positions)
      throw StatusError(404, "no positions",
                        "tap " + std::to_string(*q.tap) + " of " + which + " is not stored (yet: " +
                            std::to_string(st.taps(job.id, q.realization).size()) +
                            " of its taps are, from tap 0)");
    frame.positions = *positions;
    frame.tap = *q.tap;
    std::string text = q.format == "csv" ? api::formats::positions_csv_header(false) : "";
    rs.set_content(text + positions_text(q.format, frame, false), type);
    return;
  }
  // The taps stored when the request came; their frames are read one by one as they are sent.
  auto taps = std::make_shared<std::vector<int>>();
  for (const auto& t : st.taps(job.id, q.realization)) taps->push_back(t.tap);
  if (taps->empty()) throw StatusError(404, "no positions", which + " has no stored taps yet");
  auto next = std::make_shared<std::size_t>(0);
  rs.set_chunked_content_provider(
      type, [this, q, frame, taps, next](std::size_t, httplib::DataSink& sink) mutable {
        if (*next == taps->size()) {
          sink.done();
          return true;
        }
        frame.tap = (*taps)[*next];
        const auto positions = reader(opt_.db).positions(frame.job, q.realization, frame.tap);
        // Gone since the list was read (a resumed task drops the taps past its checkpoint): the
        // stream breaks off rather than end short of a frame as if complete.
        if (!positions) return false;
        frame.positions = *positions;
        std::string text = *next == 0 && q.format == "csv" ? api::formats::positions_csv_header(true) : "";
        text += positions_text(q.format, frame, true);
        ++*next;
        return sink.write(text.data(), text.size());
      });
}

// GET /v1/jobs/{id}/phi
void Service::get_phi(const httplib::Request& rq, httplib::Response& rs) {
  store::Store& st = reader(opt_.db);
  const store::JobRow job = require_job(rq, st);
  reply(rs, 200, phi_json(job, st.taps(job.id)));
}

// GET /v1/jobs/{id}/fit
void Service::get_fit(const httplib::Request& rq, httplib::Response& rs) {
  store::Store& st = reader(opt_.db);
  const store::JobRow job = require_job(rq, st);
  reply(rs, 200, fit_json(job.id, fit_of(rq, phi_mean(st.taps(job.id)))));
}

// GET /v1/jobs/{id}/plots/phi.svg
void Service::phi_svg(const httplib::Request& rq, httplib::Response& rs) {
  store::Store& st = reader(opt_.db);
  const store::JobRow job = require_job(rq, st);
  const PhiMean m = phi_mean(st.taps(job.id));
  std::optional<PhiFit> fit;
  if (m.tap.size() >= 5) fit = fit_of(rq, m);
  rs.set_content(phi_plot_svg(job, m, fit), "image/svg+xml");
}

// GET /v1/jobs/{id}/observables
void Service::list_observables(const httplib::Request& rq, httplib::Response& rs) {
  store::Store& st = reader(opt_.db);
  const store::JobRow job = require_job(rq, st);
  std::map<std::string, std::pair<std::set<int>, std::set<int>>> index;
  std::set<std::string> per_grain;
  for (const auto& k : st.observable_index(job.id)) {
    index[k.name].first.insert(k.tap);
    index[k.name].second.insert(k.realization);
    if (k.per_grain) per_grain.insert(k.name);
  }
  json out = json::object();
  for (const auto& [name, tr] : index)
    out[name] = {{"taps", tr.first}, {"realizations", tr.second},
                 {"per_grain", per_grain.count(name) > 0}};
  const json scene = json::parse(job.scene_resolved);
  for (const char* name : {"msd", "trajectories"})
    if (scene.contains("observe") && scene["observe"].contains(name))
      out[name] = {{"from_positions", true}};
  reply(rs, 200, {{"job", job.id}, {"observables", out}});
}

// GET /v1/jobs/{id}/observables/{name}.csv
void Service::observable_csv(const httplib::Request& rq, httplib::Response& rs) {
  store::Store& st = reader(opt_.db);
  const store::JobRow job = require_job(rq, st);
  const std::string name = rq.matches[2];
  const auto tap = int_param(rq, "tap");
  if (!tap) throw StatusError(400, "bad parameter", "tap is required");
  const int realization = int_param(rq, "realization").value_or(0);
  const auto values = st.observable_grains(job.id, realization, *tap, name);
  const auto pos = st.positions(job.id, realization, *tap);
  if (!values || !pos)
    throw StatusError(404, "no per-grain values",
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
}

// GET /v1/jobs/{id}/observables/{name}
void Service::get_observable(const httplib::Request& rq, httplib::Response& rs) {
  store::Store& st = reader(opt_.db);
  const store::JobRow job = require_job(rq, st);
  const std::string name = rq.matches[2];
  const engine::Scene scene = api::parse_scene(job.scene_resolved);
  const auto realization = int_param(rq, "realization");
  if (name == "msd" || name == "trajectories") {
    const auto t_w = name == "msd" ? waiting_param(rq, "t_w", job) : std::nullopt;
    if (name == "msd" && !scene.observe.msd && !t_w)
      throw StatusError(404, "no results",
                         "the scene has no msd: give t_w=N to compute it from the stored positions");
    if (name == "trajectories" && !scene.observe.trajectories)
      throw StatusError(404, "no results", "the scene has no trajectories");
    const std::vector<json> results = stored(st, job.id, scene, name, realization, t_w);
    if (results.empty()) throw StatusError(404, "no results", name);
    if (name == "trajectories") return reply(rs, 200, {{"job", job.id}, {"trajectories", results}});
    return reply(rs, 200, pool_realizations(name, results));
  }
  const auto tap = int_param(rq, "tap");
  if (!tap) throw StatusError(400, "bad parameter", "tap is required");
  std::vector<json> results;
  for (const auto& row : st.observables(job.id, realization, name, *tap))
    results.push_back(json::parse(row.json));
  if (results.empty())
    throw StatusError(404, "no results",
                       name + " at tap " + std::to_string(*tap) + " (see /v1/jobs/" +
                           std::to_string(job.id) + "/observables)");
  if (realization) return reply(rs, 200, results.front());
  json pooled = or_status(422, "cannot pool", [&] { return pool_realizations(name, results); });
  pooled["realizations_expected"] = job.realizations;
  reply(rs, 200, pooled);
}

// GET /v1/jobs/{id}/plots/{name}.svg: the figure of one observable. ?taps=1,10,100 overlays taps
// (pooled over the realizations), ?view= picks a panel (voronoi: collapse; displacements: h,
// cos, kurtosis; heterogeneity: taps, fast); msd and trajectories need no taps.
void Service::observable_svg(const httplib::Request& rq, httplib::Response& rs) {
  store::Store& st = reader(opt_.db);
  const store::JobRow job = require_job(rq, st);
  const std::string name = rq.matches[2];
  const std::string view = rq.has_param("view") ? rq.get_param_value("view") : "";
  const engine::Scene scene = api::parse_scene(job.scene_resolved);
  std::string svg;
  if (name == "trajectories") {
    svg = trajectories_svg(st, job, scene, view, int_param(rq, "realization").value_or(0));
  } else if (name == "heterogeneity" && view == "fast") {
    svg = or_status(404, "no results", [&] {
      return stored_fast_grains_svg(st, job, scene, int_param(rq, "realization").value_or(0),
                                    int_param(rq, "tap"));
    });
  } else if (name == "displacements" && view == "kurtosis") {
    svg = kurtosis_svg(st, job, scene, waiting_param(rq, "n0", job));
  } else {
    const std::vector<std::pair<int, json>> by_tap =
        name == "msd" ? msd_by_tap(st, job, scene, waiting_param(rq, "t_w", job))
                      : pooled_by_tap(st, job.id, name, view, rq);
    svg = or_status(404, "no such plot",
                    [&] { return observable_plot_svg(job.id, name, view, by_tap); });
  }
  rs.set_content(svg, "image/svg+xml");
}

// GET /v1/compare: several finished jobs side by side (the paper's Figs. 2-5).
void Service::get_compare(const httplib::Request& rq, httplib::Response& rs) {
  const Comparison c = comparison(opt_.db, rq);
  require_converged(c.jobs);
  reply(rs, 200, compare_json(c.jobs, c.options));
}

// GET /v1/compare/phi.svg
void Service::compare_phi_plot(const httplib::Request& rq, httplib::Response& rs) {
  rs.set_content(compare_phi_svg(comparison(opt_.db, rq).jobs), "image/svg+xml");
}

// GET /v1/compare/tau.svg
void Service::compare_tau_plot(const httplib::Request& rq, httplib::Response& rs) {
  const std::string view = rq.has_param("view") ? rq.get_param_value("view") : "";
  rs.set_content(compare_tau_svg(comparison(opt_.db, rq).jobs, view), "image/svg+xml");
}

}  // namespace taplab::server
