#include "server/figures/compare.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <set>

#include "api/scene_json.hpp"
#include "server/jobs/observe.hpp"
#include "server/figures/svg.hpp"

namespace taplab::server {

namespace {

using nlohmann::json;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();


std::string number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.4g", v);
  return buf;
}

std::string job_label(const ComparedJob& c) {
  return "V = " + number(c.fluid_velocity) + " cm/s, τ₀ = " + number(c.pulse_duration) + " s (job " +
         std::to_string(c.job.id) + ")";
}

std::string list_text(const std::vector<std::int64_t>& ids) {
  std::string s;
  for (std::size_t k = 0; k < ids.size(); ++k) s += (k ? "," : "") + std::to_string(ids[k]);
  return s;
}

std::optional<ComparedDiffusion> diffusion_of(store::JobStore& st, const store::JobRow& job,
                                              const engine::Scene& scene, std::string& note) {
  if (!scene.observe.msd) {
    note = "the scene has no msd";
    return std::nullopt;
  }
  try {
    const std::vector<json> results = from_stored_positions(st, job.id, scene, "msd", std::nullopt);
    if (results.empty()) {
      note = "no realization has positions";
      return std::nullopt;
    }
    const json pooled = pool_realizations("msd", results);
    ComparedDiffusion d;
    d.t_w = pooled.at("t_w").get<int>();
    const json& diff = pooled.at("diffusion");
    d.d = diff.at("D").is_number() ? diff.at("D").get<double>() : kNaN;
    d.standard_error = diff.at("standard_error").is_number() ? diff.at("standard_error").get<double>() : kNaN;
    d.realization_error = kNaN;
    const json& means = pooled.at("realization_means");
    if (means.contains("/diffusion/D") && means["/diffusion/D"].at("standard_error").is_number())
      d.realization_error = means["/diffusion/D"]["standard_error"].get<double>();
    d.realizations = pooled.value("realizations", 0);
    if (!std::isfinite(d.d)) {
      note = "D is undefined (no bulk grains at t_w)";
      return std::nullopt;
    }
    return d;
  } catch (const std::invalid_argument& e) {
    note = e.what();
    return std::nullopt;
  }
}

}  // namespace

double diffusion_error(const ComparedDiffusion& d) {
  return std::isfinite(d.realization_error) ? d.realization_error : d.standard_error;
}

std::vector<std::int64_t> parse_job_list(std::string_view text) {
  if (text.empty())
    throw CompareError(400, "bad parameter",
                       "jobs must be a comma-separated list of job ids, e.g. jobs=1,2,3");
  std::vector<std::int64_t> ids;
  std::set<std::int64_t> seen;
  std::size_t start = 0;
  for (;;) {
    const std::size_t comma = text.find(',', start);
    const std::string_view item = text.substr(start, comma == std::string_view::npos ? text.npos : comma - start);
    std::int64_t id = 0;
    const auto [end, ec] = std::from_chars(item.data(), item.data() + item.size(), id);
    if (item.empty() || ec != std::errc() || end != item.data() + item.size() || id < 1)
      throw CompareError(400, "bad parameter",
                         "jobs: '" + std::string(item) + "' is not a job id (a whole number >= 1)");
    if (!seen.insert(id).second)
      throw CompareError(400, "bad parameter", "jobs: job " + std::to_string(id) + " is listed twice");
    ids.push_back(id);
    if (ids.size() > kMaxComparedJobs)
      throw CompareError(400, "bad parameter",
                         "jobs: at most " + std::to_string(kMaxComparedJobs) + " jobs at a time");
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
  return ids;
}

std::vector<ComparedJob> load_comparison(store::JobStore& st, const std::vector<std::int64_t>& ids,
                                         const CompareFitOptions& options) {
  if (options.from < 0 || (options.to && *options.to < options.from))
    throw CompareError(400, "bad parameter", "need 0 <= from <= to");
  std::vector<ComparedJob> out;
  for (const std::int64_t id : ids) {
    const auto job = st.job(id);
    if (!job) throw CompareError(404, "no such job", "job " + std::to_string(id) + " (in jobs=" + list_text(ids) + ")");
    const engine::Scene scene = api::parse_scene(job->scene_resolved);
    if (scene.protocol.type != engine::ProtocolType::tap)
      throw CompareError(422, "not a tap job",
                         "job " + std::to_string(id) + " runs the protocol \"run\": it has no Φ(n) to compare");
    if (job->status != "done")
      throw CompareError(409, "job not finished",
                         "job " + std::to_string(id) + " is " + job->status +
                             (job->status == "queued" || job->status == "running"
                                  ? ": compare it once it is done"
                                  : ": its taps are incomplete; only jobs that are done can be compared"));
    ComparedJob c;
    c.job = *job;
    c.fluid_velocity = scene.protocol.fluid_velocity;
    c.pulse_duration = scene.protocol.pulse_duration;
    c.phi = phi_mean(st.taps(id));
    const int last = c.phi.tap.empty() ? 0 : c.phi.tap.back();
    c.fit = fit_phi(c.phi, options.from, options.to.value_or(last), options.c);
    c.diffusion = diffusion_of(st, *job, scene, c.diffusion_note);
    out.push_back(std::move(c));
  }
  return out;
}

void require_converged(const std::vector<ComparedJob>& jobs) {
  for (const auto& c : jobs)
    if (!c.fit.fit.converged)
      throw CompareError(422, "fit did not converge",
                         "job " + std::to_string(c.job.id) + ": " + c.fit.fit.message +
                             " (try c=1, or another from/to)");
}

PowerLawFit fit_power_law(const std::vector<double>& x, const std::vector<double>& y,
                          const std::vector<double>& sigma) {
  PowerLawFit f;
  f.points = static_cast<int>(x.size());
  // ln y = ln a + k ln x; sigma(ln y) = sigma_y / y. Weighted only when every sigma is known.
  f.weighted = sigma.size() == x.size();
  for (std::size_t i = 0; f.weighted && i < sigma.size(); ++i)
    f.weighted = std::isfinite(sigma[i]) && sigma[i] > 0;
  double s = 0, sx = 0, sy = 0, sxx = 0, sxy = 0;
  std::vector<double> lx, ly, w;
  for (std::size_t i = 0; i < x.size(); ++i) {
    const double a = std::log(x[i]), b = std::log(y[i]);
    const double rel = f.weighted ? sigma[i] / y[i] : 1.0;
    const double wi = 1.0 / (rel * rel);
    s += wi;
    sx += wi * a;
    sy += wi * b;
    sxx += wi * a * a;
    sxy += wi * a * b;
    lx.push_back(a);
    ly.push_back(b);
    w.push_back(wi);
  }
  const double delta = s * sxx - sx * sx;
  const double slope = (s * sxy - sx * sy) / delta;
  const double intercept = (sxx * sy - sx * sxy) / delta;
  double chi2 = 0;
  for (std::size_t k = 0; k < lx.size(); ++k) {
    const double r = ly[k] - intercept - slope * lx[k];
    chi2 += w[k] * r * r;
  }
  const int dof = f.points - 2;
  // Weighted: the errors the sigmas give; unweighted: the scatter's (chi2/dof), none for dof 0.
  const double scale = f.weighted ? 1.0 : (dof > 0 ? chi2 / dof : kNaN);
  f.exponent = slope;
  f.exponent_error = std::sqrt(s / delta * scale);
  f.prefactor = std::exp(intercept);
  f.prefactor_error = f.prefactor * std::sqrt(sxx / delta * scale);
  f.chi2 = chi2;
  f.chi2_per_dof = dof > 0 ? chi2 / dof : kNaN;
  return f;
}

std::vector<TauPowerLaw> tau_power_laws(const std::vector<ComparedJob>& jobs) {
  std::map<double, std::vector<const ComparedJob*>> by_tau0;
  for (const auto& c : jobs)
    if (c.fit.fit.converged && c.fit.fit.tau > 0 && c.fluid_velocity > 0) by_tau0[c.pulse_duration].push_back(&c);
  std::vector<TauPowerLaw> laws;
  for (const auto& [tau0, group] : by_tau0) {
    std::set<double> velocities;
    for (const auto* c : group) velocities.insert(c->fluid_velocity);
    if (velocities.size() < 2) continue;
    std::vector<double> xs, ys, sigmas;
    for (const auto* c : group) {
      xs.push_back(c->fluid_velocity);
      ys.push_back(c->fit.fit.tau);
      sigmas.push_back(c->fit.fit.sigma_tau);
    }
    const PowerLawFit f = fit_power_law(xs, ys, sigmas);
    TauPowerLaw law;
    law.pulse_duration = tau0;
    for (const auto* c : group) law.jobs.push_back(c->job.id);
    law.points = f.points;
    law.beta = -f.exponent;
    law.beta_error = f.exponent_error;
    law.prefactor = f.prefactor;
    law.prefactor_error = f.prefactor_error;
    law.chi2 = f.chi2;
    law.chi2_per_dof = f.chi2_per_dof;
    law.weighted = f.weighted;
    laws.push_back(std::move(law));
  }
  return laws;
}

json compare_json(const std::vector<ComparedJob>& jobs, const CompareFitOptions& options) {
  json list = json::array();
  for (const auto& c : jobs) {
    json fit = fit_json(c.job.id, c.fit);
    fit.erase("job");
    json entry{{"job", c.job.id},
               {"status", c.job.status},
               {"fluid_velocity", c.fluid_velocity},
               {"pulse_duration", c.pulse_duration},
               {"grains", c.job.grains},
               {"realizations", c.job.realizations},
               {"taps", c.job.taps},
               {"fit", fit}};
    if (c.diffusion) {
      const auto& d = *c.diffusion;
      entry["diffusion"] = {{"t_w", d.t_w},
                            {"D", d.d},
                            {"standard_error", finite_or_null(d.standard_error)},
                            {"realization_standard_error", finite_or_null(d.realization_error)},
                            {"realizations", d.realizations}};
    } else {
      entry["diffusion"] = nullptr;
      entry["diffusion_note"] = c.diffusion_note;
    }
    list.push_back(std::move(entry));
  }
  json laws = json::array();
  for (const auto& l : tau_power_laws(jobs))
    laws.push_back({{"pulse_duration", l.pulse_duration},
                    {"jobs", l.jobs},
                    {"points", l.points},
                    {"model", "tau = a V^(-beta)"},
                    {"beta", {{"value", l.beta}, {"error", finite_or_null(l.beta_error)}}},
                    {"a", {{"value", l.prefactor}, {"error", finite_or_null(l.prefactor_error)}}},
                    {"weighted", l.weighted},
                    {"chi2", l.chi2},
                    {"chi2_per_dof", finite_or_null(l.chi2_per_dof)}});
  return {{"jobs", list},
          {"fit_options", {{"from", options.from},
                           {"to", options.to ? json(*options.to) : json(nullptr)},
                           {"c", options.c ? json(*options.c) : json(nullptr)}}},
          {"units", {{"fluid_velocity", "cm/s"}, {"pulse_duration", "s"}, {"tau", "taps"}, {"D", "d^2/tap"}}},
          {"tau_power_laws", laws}};
}

std::string compare_phi_svg(const std::vector<ComparedJob>& jobs) {
  svg::Plot plot;
  plot.title = "bulk volume fraction after each tap, jobs " + [&] {
    std::vector<std::int64_t> ids;
    for (const auto& c : jobs) ids.push_back(c.job.id);
    return list_text(ids);
  }();
  plot.x = {"tap n", "1", true, std::nullopt, /*zero_slot=*/true};
  plot.y = {"Φ", "1", false, std::nullopt};
  std::vector<std::string> unfitted;
  for (std::size_t k = 0; k < jobs.size(); ++k) {
    const ComparedJob& c = jobs[k];
    svg::Series data;
    int pooled = 0;  // the most realizations behind one mean
    for (int n : c.phi.count) pooled = std::max(pooled, n);
    data.label = job_label(c) + ", " + std::to_string(pooled) + " realization(s)";
    data.style = svg::Series::points;
    data.colour = static_cast<int>(k);
    bool errors = false;
    for (std::size_t i = 0; i < c.phi.tap.size(); ++i) {
      data.x.push_back(c.phi.tap[i]);
      data.y.push_back(c.phi.mean[i]);
      const double se = c.phi.standard_error[i];
      data.y_err.push_back(std::isfinite(se) ? se : 0.0);
      errors = errors || std::isfinite(se);
    }
    if (!errors) data.y_err.clear();
    plot.series.push_back(std::move(data));
    const auto& r = c.fit.fit;
    if (!r.converged || c.phi.tap.empty()) {
      unfitted.push_back("job " + std::to_string(c.job.id) + ": " + r.message);
      continue;
    }
    svg::Series curve;
    char chi2[64];
    std::snprintf(chi2, sizeof chi2, ", χ²/dof = %.3g", r.chi2_per_dof);
    curve.label = "fit, job " + std::to_string(c.job.id) + ": Φ∞ = " + with_error(r.phi_inf, r.sigma_phi_inf) +
                  "\nτ = " + with_error(r.tau, r.sigma_tau) + " taps, c = " +
                  (r.c_fixed ? with_error(r.c, NAN) + " (fixed)" : with_error(r.c, r.sigma_c)) + chi2;
    curve.colour = static_cast<int>(k);
    curve.dashed = true;
    const double lo = std::max(1.0, static_cast<double>(c.fit.from));
    const double hi = std::max(lo * 1.01, static_cast<double>(std::min(c.fit.to, c.phi.tap.back())));
    for (int i = 0; i <= 200; ++i) {
      const double n = lo * std::pow(hi / lo, i / 200.0);
      curve.x.push_back(n);
      curve.y.push_back(observables::stretched_exponential(n, r.phi_inf, r.phi_0, r.tau, r.c));
    }
    plot.series.push_back(std::move(curve));
  }
  plot.notes.push_back("points: mean over the realizations ± standard error; dashed: "
                       "Φ∞ − (Φ∞ − Φ₀) exp[−(n/τ)^c]");
  for (const auto& u : unfitted) plot.notes.push_back("no fit drawn for " + u);
  plot.height = std::max(420, 150 + 16 * static_cast<int>(plot.series.size()) +
                                  14 * static_cast<int>(plot.notes.size()));
  plot.width = 760;
  return svg::render(plot);
}

std::string compare_tau_svg(const std::vector<ComparedJob>& jobs, const std::string& view) {
  if (!(view.empty() || view == "tau" || view == "phi_inf" || view == "diffusion" || view == "stokes_einstein"))
    throw CompareError(400, "bad parameter",
                       "view must be tau, phi_inf, diffusion or stokes_einstein, got '" + view + "'");
  if (view == "diffusion" || view == "stokes_einstein") {
    for (const auto& c : jobs)
      if (!c.diffusion)
        throw CompareError(422, "no diffusion coefficient",
                           "job " + std::to_string(c.job.id) + ": " + c.diffusion_note);
  }
  if (view != "diffusion") require_converged(jobs);
  // One series per pulse duration, ordered by V.
  std::map<double, std::vector<const ComparedJob*>> by_tau0;
  for (const auto& c : jobs) by_tau0[c.pulse_duration].push_back(&c);
  for (auto& [tau0, group] : by_tau0)
    std::sort(group.begin(), group.end(),
              [](const ComparedJob* a, const ComparedJob* b) { return a->fluid_velocity < b->fluid_velocity; });
  const std::vector<TauPowerLaw> laws = tau_power_laws(jobs);

  auto panel = [&](const std::string& which) {
    svg::Plot p;
    p.x = {"V", "cm/s", true, std::nullopt};
    if (which == "stokes_einstein") {
      // The paper's inset of Fig. 5: the compaction time against the inverse diffusion
      // coefficient at stationarity.
      p.title = "compaction time against the inverse diffusion coefficient";
      p.x = {"1/D", "taps/d²", true, std::nullopt};
      p.y = {"τ", "taps", true, std::nullopt};
      int colour = 0;
      for (const auto& [tau0, group] : by_tau0) {
        svg::Series s;
        s.label = "τ₀ = " + number(tau0) + " s";
        s.style = svg::Series::points;
        s.colour = colour++;
        for (const auto* c : group) {
          s.x.push_back(1.0 / c->diffusion->d);
          s.y.push_back(c->fit.fit.tau);
          s.y_err.push_back(std::isfinite(c->fit.fit.sigma_tau) ? c->fit.fit.sigma_tau : 0.0);
        }
        p.series.push_back(std::move(s));
      }
      p.notes.push_back("τ of the compaction fit ± its error; D from ⟨r²⟩ = 6 D t after the waiting time");
      return p;
    }
    int colour = 0;
    for (const auto& [tau0, group] : by_tau0) {
      svg::Series s;
      s.label = "τ₀ = " + number(tau0) + " s";
      s.style = svg::Series::points;
      s.colour = colour;
      for (const auto* c : group) {
        const auto& r = c->fit.fit;
        s.x.push_back(c->fluid_velocity);
        double y = 0, e = 0;
        if (which == "tau") {
          y = r.tau;
          e = r.sigma_tau;
        } else if (which == "phi_inf") {
          y = r.phi_inf;
          e = r.sigma_phi_inf;
        } else {
          y = 1.0 / c->diffusion->d;
          e = diffusion_error(*c->diffusion) / (c->diffusion->d * c->diffusion->d);
        }
        s.y.push_back(y);
        s.y_err.push_back(std::isfinite(e) ? e : 0.0);
      }
      p.series.push_back(std::move(s));
      if (which == "tau")
        for (const auto& law : laws) {
          if (law.pulse_duration != tau0) continue;
          svg::Series line;
          line.label = "τ = a V^−β, β = " + number(law.beta) +
                       (std::isfinite(law.beta_error) ? " ± " + number(law.beta_error) : "");
          line.colour = colour;
          line.dashed = true;
          const double lo = group.front()->fluid_velocity, hi = group.back()->fluid_velocity;
          for (int k = 0; k <= 20; ++k) {
            const double v = lo * std::pow(hi / lo, k / 20.0);
            line.x.push_back(v);
            line.y.push_back(law.prefactor * std::pow(v, -law.beta));
          }
          p.series.push_back(std::move(line));
        }
      ++colour;
    }
    if (which == "tau") {
      p.title = "relaxation time of the compaction";
      p.y = {"τ", "taps", true, std::nullopt};
      p.notes.push_back("τ of Φ(n) = Φ∞ − (Φ∞ − Φ₀) exp[−(n/τ)^c] ± its fit error");
    } else if (which == "phi_inf") {
      p.title = "volume fraction at stationarity";
      p.y = {"Φ∞", "1", false, std::nullopt};
      p.notes.push_back("Φ∞ of the compaction fit ± its fit error");
    } else {
      p.title = "inverse diffusion coefficient";
      p.y = {"1/D", "taps/d²", true, std::nullopt};
      p.notes.push_back("D from ⟨r²⟩ = 6 D t after the waiting time t_w (msd); error bars: the "
                        "realizations' scatter, or the grains' with one realization");
    }
    return p;
  };
  if (!view.empty()) return svg::render(panel(view));
  std::vector<std::int64_t> ids;
  for (const auto& c : jobs) ids.push_back(c.job.id);
  return svg::render_panels({panel("tau"), panel("phi_inf")}, 2,
                            "compaction fits against the fluid velocity, jobs " + list_text(ids));
}

}  // namespace taplab::server
