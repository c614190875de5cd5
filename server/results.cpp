#include "server/results.hpp"

#include <cmath>
#include <limits>
#include <map>
#include <sstream>

#include "server/svg.hpp"

namespace taplab::server {

using nlohmann::json;

PhiMean phi_mean(const std::vector<engine::TapRecord>& taps) {
  std::map<int, std::vector<double>> by_tap;
  for (const auto& t : taps) by_tap[t.tap].push_back(t.phi);
  PhiMean m;
  for (const auto& [n, v] : by_tap) {
    const double k = static_cast<double>(v.size());
    double mean = 0;
    for (double x : v) mean += x;
    mean /= k;
    double var = 0;
    for (double x : v) var += (x - mean) * (x - mean);
    m.tap.push_back(n);
    m.mean.push_back(mean);
    m.count.push_back(static_cast<int>(v.size()));
    m.standard_error.push_back(v.size() > 1 ? std::sqrt(var / (k - 1) / k)
                                            : std::numeric_limits<double>::quiet_NaN());
  }
  return m;
}

namespace {

json finite_or_null(double x) { return std::isfinite(x) ? json(x) : json(nullptr); }

}  // namespace

json phi_json(const store::JobRow& job, const std::vector<engine::TapRecord>& taps) {
  std::map<int, std::pair<json, json>> by_real;
  for (const auto& t : taps) {
    auto& [tap, phi] = by_real[t.realization];
    if (tap.is_null()) { tap = json::array(); phi = json::array(); }
    tap.push_back(t.tap);
    phi.push_back(t.phi);
  }
  json reals = json::array();
  for (const auto& [r, tp] : by_real)
    reals.push_back({{"realization", r}, {"tap", tp.first}, {"phi", tp.second}});
  const PhiMean m = phi_mean(taps);
  json sem = json::array();
  for (double s : m.standard_error) sem.push_back(finite_or_null(s));
  return {{"job", job.id},
          {"status", job.status},
          {"realizations", reals},
          {"mean", {{"tap", m.tap}, {"phi", m.mean}, {"standard_error", sem}, {"count", m.count}}}};
}

PhiFit fit_phi(const PhiMean& m, int from, int to, std::optional<double> fixed_c) {
  PhiFit f;
  f.from = from;
  f.to = to;
  std::vector<double> n, phi, sigma;
  bool all_sigma = true;
  for (std::size_t k = 0; k < m.tap.size(); ++k) {
    if (m.tap[k] < from || m.tap[k] > to) continue;
    n.push_back(m.tap[k]);
    phi.push_back(m.mean[k]);
    sigma.push_back(m.standard_error[k]);
    if (!(m.standard_error[k] > 0)) all_sigma = false;
  }
  f.points = static_cast<int>(n.size());
  f.weighted = all_sigma && !n.empty();
  const int needed = fixed_c ? 4 : 5;  // free parameters + 1
  if (f.points < needed) {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    f.fit.converged = false;
    f.fit.c_fixed = fixed_c.has_value();
    f.fit.message = "not enough taps to fit: " + std::to_string(f.points) + " in range, " +
                    std::to_string(needed) + " needed";
    f.fit.phi_inf = f.fit.phi_0 = f.fit.tau = f.fit.c = nan;
    f.fit.sigma_phi_inf = f.fit.sigma_phi_0 = f.fit.sigma_tau = f.fit.sigma_c = nan;
    f.fit.chi2 = f.fit.chi2_per_dof = nan;
    return f;
  }
  const std::vector<double> none;
  f.fit = observables::fit_stretched_exponential(n, phi, f.weighted ? sigma : none, fixed_c);
  return f;
}

json fit_json(std::int64_t job, const PhiFit& f) {
  const auto& r = f.fit;
  return {{"job", job},
          {"model", "phi(n) = phi_inf - (phi_inf - phi_0) exp(-(n/tau)^c)"},
          {"converged", r.converged},
          {"message", r.message},
          {"taps", {f.from, f.to}},
          {"points", f.points},
          {"weighted", f.weighted},
          {"errors_scaled_by_chi2", r.errors_scaled},
          {"c_fixed", r.c_fixed},
          {"parameters",
           {{"phi_inf", {{"value", finite_or_null(r.phi_inf)}, {"error", finite_or_null(r.sigma_phi_inf)}}},
            {"phi_0", {{"value", finite_or_null(r.phi_0)}, {"error", finite_or_null(r.sigma_phi_0)}}},
            {"tau", {{"value", finite_or_null(r.tau)}, {"error", finite_or_null(r.sigma_tau)}}},
            {"c", {{"value", finite_or_null(r.c)}, {"error", finite_or_null(r.sigma_c)}}}}},
          {"chi2", finite_or_null(r.chi2)},
          {"dof", r.dof},
          {"chi2_per_dof", finite_or_null(r.chi2_per_dof)},
          {"iterations", r.iterations}};
}

std::string phi_plot_svg(const store::JobRow& job, const PhiMean& m, const std::optional<PhiFit>& f) {
  svg::Plot plot;
  plot.title = "job " + std::to_string(job.id) + ": bulk volume fraction after each tap";
  plot.x = {"tap n", "", true, std::nullopt};
  plot.y = {"Φ", "", false, std::nullopt};
  svg::Series data;
  data.label = "Φ(n), mean of " + std::to_string(job.realizations) + " realization(s)";
  data.style = svg::Series::points;
  bool errors = false;
  for (std::size_t k = 0; k < m.tap.size(); ++k) {
    data.x.push_back(m.tap[k]);
    data.y.push_back(m.mean[k]);
    data.y_err.push_back(std::isfinite(m.standard_error[k]) ? m.standard_error[k] : 0.0);
    errors = errors || std::isfinite(m.standard_error[k]);
  }
  if (!errors) data.y_err.clear();
  plot.series.push_back(std::move(data));
  if (f && f->fit.converged && !m.tap.empty()) {
    const auto& r = f->fit;
    svg::Series curve;
    char label[160];
    std::snprintf(label, sizeof label, "fit: Φ∞ = %.4f, Φ₀ = %.4f, τ = %.3g, c = %.3g", r.phi_inf,
                  r.phi_0, r.tau, r.c);
    curve.label = label;
    const double lo = std::max(1.0, static_cast<double>(f->from));
    const double hi = std::max(lo * 1.01, static_cast<double>(std::min(f->to, m.tap.back())));
    for (int k = 0; k <= 200; ++k) {
      const double n = lo * std::pow(hi / lo, k / 200.0);
      curve.x.push_back(n);
      curve.y.push_back(observables::stretched_exponential(n, r.phi_inf, r.phi_0, r.tau, r.c));
    }
    plot.series.push_back(std::move(curve));
  }
  return svg::render(plot);
}

namespace {

// A histogram {edges, density} as a step curve over its bin centres.
svg::Series histogram_series(const json& h, const std::string& label) {
  svg::Series out;
  out.label = label;
  out.style = svg::Series::steps;
  const auto& edges = h.at("edges");
  const auto& density = h.at("density");
  for (std::size_t k = 0; k + 1 < edges.size() && k < density.size(); ++k) {
    out.x.push_back(0.5 * (edges[k].get<double>() + edges[k + 1].get<double>()));
    out.y.push_back(density[k].is_number() ? density[k].get<double>()
                                           : std::numeric_limits<double>::quiet_NaN());
  }
  return out;
}

double number_or_nan(const json& j) {
  return j.is_number() ? j.get<double>() : std::numeric_limits<double>::quiet_NaN();
}

}  // namespace

std::string observable_plot_svg(std::int64_t job, const std::string& name, const std::string& view,
                                const std::vector<std::pair<int, json>>& by_tap) {
  svg::Plot plot;
  const std::string who = "job " + std::to_string(job) + ": ";
  auto per_tap = [&](const char* member) {
    for (const auto& [tap, r] : by_tap)
      plot.series.push_back(histogram_series(r.at(member), "tap " + std::to_string(tap)));
  };
  if (name == "voronoi" && (view.empty() || view == "collapse")) {
    if (view.empty()) {
      plot.title = who + "Voronoi volume distribution";
      plot.x = {"v", "d³", false, std::nullopt};
      plot.y = {"P(v)", "", false, std::nullopt};
      per_tap("p_v");
    } else {
      plot.title = who + "collapse of the Voronoi volume distributions";
      plot.x = {"(v − ⟨v⟩)/σ_v", "", false, std::nullopt};
      plot.y = {"σ_v P(v)", "", false, std::nullopt};
      for (const auto& [tap, r] : by_tap) {
        svg::Series c;
        c.label = "tap " + std::to_string(tap);
        c.style = svg::Series::points;
        for (const auto& x : r.at("collapse").at("x")) c.x.push_back(number_or_nan(x));
        for (const auto& y : r.at("collapse").at("y")) c.y.push_back(number_or_nan(y));
        plot.series.push_back(std::move(c));
      }
    }
  } else if (name == "gr" && view.empty()) {
    plot.title = who + "radial distribution of bulk grains";
    plot.x = {"r", "d", false, std::nullopt};
    plot.y = {"g(r)", "", false, std::nullopt};
    for (const auto& [tap, r] : by_tap) {
      svg::Series c;
      c.label = "tap " + std::to_string(tap);
      for (const auto& x : r.at("r")) c.x.push_back(number_or_nan(x));
      for (const auto& y : r.at("g")) c.y.push_back(number_or_nan(y));
      plot.series.push_back(std::move(c));
    }
  } else if (name == "forces" && view.empty()) {
    plot.title = who + "normal contact forces in the slab";
    plot.x = {"f/⟨f⟩", "", false, std::nullopt};
    plot.y = {"P(f/⟨f⟩)", "", true, std::nullopt};
    per_tap("p_f");
  } else if (name == "displacements" && (view.empty() || view == "h" || view == "cos")) {
    plot.y = {"", "", view != "cos", std::nullopt};
    if (view.empty()) {
      plot.title = who + "vertical displacements in one tap";
      plot.x = {"Δz", "d", false, std::nullopt};
      plot.y.label = "P(Δz)";
      per_tap("p_dz");
    } else if (view == "h") {
      plot.title = who + "horizontal displacements in one tap";
      plot.x = {"Δh", "d", false, std::nullopt};
      plot.y.label = "P(Δh)";
      per_tap("p_dh");
    } else {
      plot.title = who + "angle between consecutive displacements";
      plot.x = {"cos α", "", false, std::nullopt};
      plot.y.label = "P(cos α)";
      per_tap("p_cos_alpha");
    }
  } else if (name == "msd" && view.empty()) {
    plot.title = who + "mean square displacement after the waiting time";
    plot.x = {"t", "taps", true, std::nullopt};
    plot.y = {"⟨r²⟩", "d²", true, std::nullopt};
    for (const auto& [tap, r] : by_tap) {
      (void)tap;
      svg::Series c;
      c.label = "t_w = " + std::to_string(r.value("t_w", 0));
      c.style = svg::Series::points;
      for (const auto& x : r.at("t")) c.x.push_back(number_or_nan(x));
      for (const auto& y : r.at("r2").at("mean")) c.y.push_back(number_or_nan(y));
      if (r.at("r2").contains("standard_error"))
        for (const auto& e : r.at("r2").at("standard_error"))
          c.y_err.push_back(e.is_number() ? e.get<double>() : 0.0);
      if (c.y_err.size() != c.y.size()) c.y_err.clear();
      plot.series.push_back(std::move(c));
    }
  } else {
    throw std::invalid_argument("no plot for " + name + (view.empty() ? "" : " view " + view));
  }
  return svg::render(plot);
}

namespace {

std::string html_escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '&': out += "&amp;"; break;
      case '"': out += "&quot;"; break;
      default: out += c;
    }
  }
  return out;
}

}  // namespace

std::string index_html(const std::vector<store::JobRow>& jobs,
                       const std::vector<std::vector<store::TaskRow>>& tasks) {
  std::ostringstream out;
  out << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
      << "<meta http-equiv=\"refresh\" content=\"10\">"
      << "<title>taplab jobs</title><style>"
      << "body{font-family:sans-serif;margin:2em;color:#222}"
      << "table{border-collapse:collapse}td,th{padding:.3em .8em;border-bottom:1px solid #ddd;"
      << "text-align:left}.done{color:#0a7}.failed{color:#c33}.running{color:#06c}"
      << ".cancelled{color:#888}figure{display:inline-block;margin:1em}</style></head><body>\n"
      << "<h1>taplab</h1><p>Jobs in this store, newest first (the page refreshes every 10 s). "
      << "API: <a href=\"/v1/openapi.yaml\">/v1/openapi.yaml</a>.</p>\n<table><tr><th>job</th>"
      << "<th>status</th><th>progress</th><th>grains</th><th>realizations</th><th>taps</th>"
      << "<th>error</th></tr>\n";
  for (std::size_t k = 0; k < jobs.size(); ++k) {
    const auto& j = jobs[k];
    int done = 0;
    for (const auto& t : tasks[k]) done += std::max(0, t.taps_done + 1);
    const int total = (j.taps + 1) * j.realizations;
    char pct[32];
    std::snprintf(pct, sizeof pct, "%.0f%%", total > 0 ? 100.0 * std::min(done, total) / total : 0.0);
    out << "<tr><td><a href=\"/v1/jobs/" << j.id << "\">" << j.id << "</a></td><td class=\""
        << html_escape(j.status) << "\">" << html_escape(j.status) << "</td><td>" << pct
        << "</td><td>" << j.grains << "</td><td>" << j.realizations << "</td><td>" << j.taps
        << "</td><td>" << html_escape(j.error.value_or("")) << "</td></tr>\n";
  }
  out << "</table>\n";
  for (const auto& j : jobs)
    if (j.status != "queued")
      out << "<figure><img src=\"/v1/jobs/" << j.id << "/plots/phi.svg\" alt=\"Phi(n) of job "
          << j.id << "\" width=\"640\" height=\"420\"><figcaption>job " << j.id << " (<a href=\"/v1/jobs/"
          << j.id << "/fit\">fit</a>, <a href=\"/v1/jobs/" << j.id << "/phi\">data</a>)"
          << "</figcaption></figure>\n";
  out << "</body></html>\n";
  return out.str();
}

}  // namespace taplab::server
