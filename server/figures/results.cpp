#include "server/figures/results.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <sstream>

#include "server/jobs/observe.hpp"
#include "server/figures/svg.hpp"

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

json finite_or_null(double x) { return std::isfinite(x) ? json(x) : json(nullptr); }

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

std::vector<json> from_stored_positions(store::JobStore& st, std::int64_t id, const engine::Scene& scene_in,
                                        const std::string& name, std::optional<int> realization,
                                        std::optional<int> waiting_taps) {
  engine::Scene scene = scene_in;
  if (name == "msd" && waiting_taps) scene.observe.msd = engine::MsdObserve{*waiting_taps};
  std::vector<json> results;
  const int first = name == "msd" && scene.observe.msd ? scene.observe.msd->waiting_taps : 0;
  const std::optional<store::JobRow> job = st.job(id);
  for (int r = 0; job && r < job->realizations; ++r) {
    if (realization && r != *realization) continue;
    // The taps recorded so far: positions are stored with each tap record, in tap order.
    std::vector<std::vector<engine::Vec3>> by_tap;
    for (int n = first;; ++n) {
      auto p = st.positions(id, r, n);
      if (!p) break;
      by_tap.push_back(std::move(*p));
    }
    if (name == "msd") {
      const auto floor = st.floor(id, r).value_or(std::vector<engine::Vec3>{});
      results.push_back(msd_from_positions(scene, by_tap, first, floor));
    } else {
      json tr = trajectories_from_positions(scene, by_tap, first);
      tr["realization"] = r;
      results.push_back(std::move(tr));
    }
  }
  return results;
}

std::string with_error(double value, double error) {
  char buf[96];
  if (!(std::isfinite(error) && error > 0)) {
    std::snprintf(buf, sizeof buf, "%.4g", value);
    return buf;
  }
  const int decimals = std::clamp(1 - static_cast<int>(std::floor(std::log10(error))), 0, 12);
  std::snprintf(buf, sizeof buf, "%.*f ± %.*f", decimals, value, decimals, error);
  return buf;
}

std::string phi_plot_svg(const store::JobRow& job, const PhiMean& m, const std::optional<PhiFit>& f) {
  svg::Plot plot;
  plot.title = "job " + std::to_string(job.id) + ": bulk volume fraction after each tap";
  // Tap n on a log axis, tap 0 (the prepared pack) in a slot left of the axis's break.
  plot.x = {"tap n", "1", true, std::nullopt, /*zero_slot=*/true};
  plot.y = {"Φ", "1", false, std::nullopt};
  plot.empty_text = "no taps yet (job " + job.status + ")";
  svg::Series data;
  // The realizations behind the means: fewer at the last taps while a job runs.
  int fewest = m.count.empty() ? 0 : m.count.front(), most = fewest;
  for (int c : m.count) fewest = std::min(fewest, c), most = std::max(most, c);
  data.label = "Φ(n) ± s.e., mean of " +
               (fewest == most ? std::to_string(most)
                               : std::to_string(fewest) + "–" + std::to_string(most)) +
               " of " + std::to_string(job.realizations) + " realization(s)";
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
  if (!m.tap.empty() && m.tap.front() == 0)
    plot.notes.push_back("tap 0: the prepared pack, drawn left of the break in the log tap axis");
  if (f && f->fit.converged && !m.tap.empty()) {
    const auto& r = f->fit;
    svg::Series curve;
    char head[160];
    std::snprintf(head, sizeof head, "fit: taps %d–%d, χ²/dof = %.3g (%d dof)", f->from,
                  std::min(f->to, m.tap.back()), r.chi2_per_dof, r.dof);
    curve.label = std::string(head) + "\nΦ∞ = " + with_error(r.phi_inf, r.sigma_phi_inf) +
                  ", Φ₀ = " + with_error(r.phi_0, r.sigma_phi_0) + "\nτ = " +
                  with_error(r.tau, r.sigma_tau) + " taps, c = " +
                  (r.c_fixed ? with_error(r.c, NAN) + " (fixed)" : with_error(r.c, r.sigma_c));
    const double lo = std::max(1.0, static_cast<double>(f->from));
    const double hi = std::max(lo * 1.01, static_cast<double>(std::min(f->to, m.tap.back())));
    for (int k = 0; k <= 200; ++k) {
      const double n = lo * std::pow(hi / lo, k / 200.0);
      curve.x.push_back(n);
      curve.y.push_back(observables::stretched_exponential(n, r.phi_inf, r.phi_0, r.tau, r.c));
    }
    plot.series.push_back(std::move(curve));
    plot.notes.push_back(
        "fit Φ(n) = Φ∞ − (Φ∞ − Φ₀) exp(−(n/τ)^c), ± one standard error; " +
        std::string(f->weighted ? "weighted by the standard errors of the means"
                                : "unweighted (a tap in range has no standard error, e.g. one "
                                  "realization): χ²/dof is then the residual variance, and the "
                                  "errors are scaled by it"));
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

// The standard error over the realizations of the scalar at `pointer` of a pooled result
// ("realization_means"); 0 (no error bar) when there is none (one realization).
double realization_error(const json& pooled, const std::string& pointer) {
  if (!pooled.contains("realization_means")) return 0.0;
  const json& means = pooled.at("realization_means");
  if (!means.contains(pointer)) return 0.0;
  const double se = number_or_nan(means.at(pointer).at("standard_error"));
  return std::isfinite(se) ? se : 0.0;
}

// A horizontal reference line at y over the x range of the series drawn so far.
svg::Series reference_line(const std::vector<svg::Series>& drawn, double y, const std::string& label) {
  double lo = INFINITY, hi = -INFINITY;
  for (const auto& s : drawn)
    for (double x : s.x)
      if (std::isfinite(x)) {
        lo = std::min(lo, x);
        hi = std::max(hi, x);
      }
  svg::Series line;
  line.label = label;
  line.colour = 6;  // black
  line.dashed = true;
  if (lo <= hi) {
    line.x = {lo, hi};
    line.y = {y, y};
  }
  return line;
}

// What the curves pool, as a line under the plot: the realizations and the bulk grains (Voronoi
// cells, for voronoi) behind each tap's curve, as a range when the taps differ, and for forces
// the contacts.
std::string pooled_note(const std::string& name, const std::vector<std::pair<int, json>>& by_tap) {
  auto range = [](double lo, double hi) {
    char buf[64];
    if (lo == hi) std::snprintf(buf, sizeof buf, "%.0f", lo);
    else std::snprintf(buf, sizeof buf, "%.0f–%.0f", lo, hi);
    return std::string(buf);
  };
  double r_lo = INFINITY, r_hi = -INFINITY, g_lo = INFINITY, g_hi = -INFINITY, c_lo = INFINITY,
         c_hi = -INFINITY;
  for (const auto& [tap, r] : by_tap) {
    (void)tap;
    const double reals = number_or_nan(r.value("realizations", json()));
    if (std::isfinite(reals)) r_lo = std::min(r_lo, reals), r_hi = std::max(r_hi, reals);
    if (r.contains("bulk") && r["bulk"].is_object() && r["bulk"].contains("grains")) {
      const double g = number_or_nan(r["bulk"]["grains"]);
      if (std::isfinite(g)) g_lo = std::min(g_lo, g), g_hi = std::max(g_hi, g);
    }
    if (r.contains("contacts")) {
      const double c = number_or_nan(r["contacts"]);
      if (std::isfinite(c)) c_lo = std::min(c_lo, c), c_hi = std::max(c_hi, c);
    }
  }
  if (!(r_lo <= r_hi)) return "";
  std::string out = (by_tap.size() > 1 ? "each curve pools " : "pooled over ") + range(r_lo, r_hi) +
                    " realization(s)";
  if (g_lo <= g_hi)
    out += ", " + range(g_lo, g_hi) + (name == "voronoi" ? " Voronoi cells (bulk grains)" : " bulk grains");
  if (c_lo <= c_hi) out += ", " + range(c_lo, c_hi) + " contacts";
  return out;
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
      plot.y = {"P(v)", "d⁻³", false, std::nullopt};
      per_tap("p_v");
    } else {
      plot.title = who + "collapse of the Voronoi volume distributions";
      plot.x = {"(v − ⟨v⟩)/σ_v", "1", false, std::nullopt};
      plot.y = {"σ_v P(v)", "1", false, std::nullopt};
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
    plot.y = {"g(r)", "1", false, std::nullopt};
    for (const auto& [tap, r] : by_tap) {
      svg::Series c;
      c.label = "tap " + std::to_string(tap);
      for (const auto& x : r.at("r")) c.x.push_back(number_or_nan(x));
      for (const auto& y : r.at("g")) c.y.push_back(number_or_nan(y));
      plot.series.push_back(std::move(c));
    }
  } else if (name == "forces" && view.empty()) {
    plot.title = who + "normal contact forces in the slab";
    plot.x = {"f/⟨f⟩", "1", false, std::nullopt};
    plot.y = {"P(f/⟨f⟩)", "1", true, std::nullopt};
    per_tap("p_f");
  } else if (name == "displacements" && (view.empty() || view == "h" || view == "cos")) {
    plot.y = {"", "", view != "cos", std::nullopt};
    if (view.empty()) {
      plot.title = who + "vertical displacements in one tap";
      plot.x = {"Δz", "d", false, std::nullopt};
      plot.y.label = "P(Δz)";
      plot.y.unit = "d⁻¹";
      per_tap("p_dz");
    } else if (view == "h") {
      plot.title = who + "horizontal displacements in one tap";
      plot.x = {"Δh", "d", false, std::nullopt};
      plot.y.label = "P(Δh)";
      plot.y.unit = "d⁻¹";
      per_tap("p_dh");
    } else {
      plot.title = who + "angle between consecutive displacements";
      plot.x = {"cos α", "1", false, std::nullopt};
      plot.y.label = "P(cos α)";
      plot.y.unit = "1";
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
  } else if (name == "displacements" && view == "alpha2") {
    // Single-tap excess kurtosis against the tap (the paper quotes its mean over the taps).
    plot.title = who + "excess kurtosis of the displacements in one tap";
    plot.x = {"tap n", "1", true, std::nullopt};
    plot.y = {"α₂", "1", false, std::nullopt};
    for (const auto& [component, label] :
         {std::pair<std::string, std::string>{"h", "α₂ʰ (Δx, Δy)"}, {"z", "α₂ᶻ (Δz)"}}) {
      svg::Series c;
      c.label = label;
      c.style = svg::Series::points;
      for (const auto& [tap, r] : by_tap) {
        c.x.push_back(tap);
        c.y.push_back(number_or_nan(r.at("alpha2").at(component)));
        c.y_err.push_back(realization_error(r, "/alpha2/" + component));
      }
      plot.series.push_back(std::move(c));
    }
    plot.series.push_back(reference_line(plot.series, 0.0, "Gaussian: α₂ = 0"));
    plot.notes.push_back("pooled over the realizations at each tap; error bars: standard error "
                         "of the realizations' α₂ (none with one realization)");
  } else if (name == "heterogeneity" && (view.empty() || view == "taps")) {
    plot.y = {"ξ_p", "1", false, std::nullopt};
    if (view.empty()) {
      plot.title = who + "clustering of the fastest grains";
      plot.x = {"p", "%", true, std::nullopt};
      for (const auto& [tap, r] : by_tap) {
        svg::Series c;
        c.label = "tap " + std::to_string(tap);
        c.style = svg::Series::points;
        const auto& fractions = r.at("fractions");
        for (std::size_t k = 0; k < fractions.size(); ++k) {
          c.x.push_back(100.0 * fractions[k].at("p").get<double>());
          c.y.push_back(number_or_nan(fractions[k].at("xi")));
          c.y_err.push_back(realization_error(r, "/fractions/" + std::to_string(k) + "/xi"));
        }
        plot.series.push_back(std::move(c));
      }
    } else {
      // The paper's figure: xi_p against the number of taps, one curve per fraction p.
      plot.title = who + "clustering of the fastest grains over the taps";
      plot.x = {"tap n", "1", true, std::nullopt};
      std::map<double, svg::Series> by_p;
      for (const auto& [tap, r] : by_tap) {
        const auto& fractions = r.at("fractions");
        for (std::size_t k = 0; k < fractions.size(); ++k) {
          const double p = fractions[k].at("p").get<double>();
          svg::Series& c = by_p[p];
          if (c.label.empty()) {
            char label[48];
            std::snprintf(label, sizeof label, "p = %g %%", 100.0 * p);
            c.label = label;
            c.style = svg::Series::points;
          }
          c.x.push_back(tap);
          c.y.push_back(number_or_nan(fractions[k].at("xi")));
          c.y_err.push_back(realization_error(r, "/fractions/" + std::to_string(k) + "/xi"));
        }
      }
      for (auto it = by_p.rbegin(); it != by_p.rend(); ++it) plot.series.push_back(it->second);
    }
    plot.series.push_back(reference_line(plot.series, 0.0, "random choice of n_p grains: ξ_p = 0"));
    plot.notes.push_back("ξ_p = (s_p − s_p^random)/s_p^random. s_p: close pairs (centres nearer than "
                         "the cutoff) among the n_p = p N bulk grains that moved most in the last "
                         "tap; s_p^random = s_total n_p (n_p − 1)/(N (N − 1)), its exact mean for "
                         "n_p grains drawn at random. So ξ_p = 0 for a random choice, ξ_p > 0 when "
                         "the fast grains cluster.");
    plot.notes.push_back("Counts pooled over the realizations; error bars: standard error of the "
                         "realizations' ξ_p (none with one realization).");
  } else if (name == "correlations" &&
             (view.empty() || view == "compression" || view == "volume")) {
    std::string member, fit_name;
    if (view.empty()) {
      plot.title = who + "mean displacement against free volume";
      plot.x = {"V_F = v − πd³/6", "d³", false, std::nullopt};
      plot.y = {"⟨Δ⟩", "d", false, std::nullopt};
      member = "displacement_vs_free_volume";
    } else if (view == "compression") {
      plot.title = who + "mean displacement against compression";
      plot.x = {"C", "m g", false, std::nullopt};
      plot.y = {"⟨Δ⟩", "d", false, std::nullopt};
      member = "displacement_vs_compression";
    } else {
      plot.title = who + "mean compression against Voronoi volume";
      plot.x = {"v", "d³", false, std::nullopt};
      plot.y = {"⟨C⟩", "m g", false, std::nullopt};
      member = "compression_vs_volume";
    }
    for (const auto& [tap, r] : by_tap) {
      const json& b = r.at(member);
      svg::Series c;
      c.style = svg::Series::points;
      const double slope = number_or_nan(r.at("fits").at(member).at("slope"));
      char label[96];
      if (std::isfinite(slope))
        std::snprintf(label, sizeof label, "tap %d (slope %.3g)", tap, slope);
      else
        std::snprintf(label, sizeof label, "tap %d", tap);
      c.label = label;
      for (std::size_t k = 0; k < b.at("centre").size(); ++k) {
        c.x.push_back(number_or_nan(b.at("centre")[k]));
        c.y.push_back(number_or_nan(b.at("mean")[k]));
        const double se = number_or_nan(b.at("standard_error")[k]);
        c.y_err.push_back(std::isfinite(se) ? se : 0.0);
      }
      plot.series.push_back(std::move(c));
    }
    plot.notes.push_back("bin means over the bulk grains of every realization; error bars: "
                         "standard error s/√n of each bin (none for n < 2)");
    plot.notes.push_back("slope: least-squares line through the grains (not the bins), "
                         "in the axes' units");
  } else {
    throw std::invalid_argument("no plot for " + name + (view.empty() ? "" : " view " + view));
  }
  if (const std::string pooled = pooled_note(name, by_tap); !pooled.empty())
    plot.notes.insert(plot.notes.begin(), pooled);
  return svg::render(plot);
}

std::string trajectories_plot_svg(std::int64_t job, const std::string& view, const json& result,
                                  double diameter) {
  if (!(diameter > 0)) throw std::invalid_argument("trajectories plot: the diameter must be positive");
  svg::Plot plot;
  const std::string who = "job " + std::to_string(job) + ": ";
  const int realization = result.value("realization", 0);
  const int first = result.at("first_tap").get<int>();
  if (view.empty() || view == "xy") {
    plot.title = who + "trajectories, realization " + std::to_string(realization) +
                 (view.empty() ? " (x–z projection)" : " (seen from above)");
    plot.x = {"x − x(" + std::to_string(first) + ")", "d", false, std::nullopt};
    plot.y = {view.empty() ? "z − z(" + std::to_string(first) + ")"
                           : "y − y(" + std::to_string(first) + ")",
              "d", false, std::nullopt};
  } else if (view == "z") {
    plot.title = who + "height of the chosen grains, realization " + std::to_string(realization);
    plot.x = {"tap n", "1", false, std::nullopt};
    plot.y = {"z", "cm", false, std::nullopt};
  } else {
    throw std::invalid_argument("no plot for trajectories view " + view);
  }
  const double unit = diameter;
  for (const auto& g : result.at("grains")) {
    svg::Series c;
    char label[96];
    std::snprintf(label, sizeof label, "grain %d (cage %.3g d, net %.3g d)", g.at("grain").get<int>(),
                  number_or_nan(g.at("cage_size")), number_or_nan(g.at("net_displacement")));
    c.label = label;
    const auto& path = g.at("positions");
    if (path.empty()) continue;
    const double x0 = path[0][0].get<double>(), y0 = path[0][1].get<double>(),
                 z0 = path[0][2].get<double>();
    for (std::size_t k = 0; k < path.size(); ++k) {
      const double x = path[k][0].get<double>(), y = path[k][1].get<double>(),
                   z = path[k][2].get<double>();
      if (view == "z") {
        c.x.push_back(first + static_cast<double>(k));
        c.y.push_back(z);
      } else {
        c.x.push_back((x - x0) / unit);
        c.y.push_back(((view.empty() ? z - z0 : y - y0)) / unit);
      }
    }
    plot.series.push_back(std::move(c));
  }
  plot.notes.push_back("unwrapped positions after every tap from " + std::to_string(first) + " to " +
                       std::to_string(result.at("last_tap").get<int>()) +
                       "; cage: rms distance from the mean position");
  return svg::render(plot);
}

std::string fast_grains_plot_svg(std::int64_t job, int tap, int realization,
                                 const std::vector<engine::Vec3>& bulk, const std::vector<double>& magnitude,
                                 double side, const std::vector<double>& fractions) {
  if (bulk.size() != magnitude.size())
    throw std::invalid_argument("fast grains: " + std::to_string(bulk.size()) + " positions and " +
                                std::to_string(magnitude.size()) + " displacements");
  const std::size_t n = bulk.size();
  if (n < 2) throw std::invalid_argument("fast grains: fewer than two bulk grains");
  std::vector<std::size_t> order(n);
  for (std::size_t i = 0; i < n; ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return magnitude[a] > magnitude[b]; });
  double z_lo = INFINITY, z_hi = -INFINITY;
  for (const auto& p : bulk) {
    z_lo = std::min(z_lo, p.z);
    z_hi = std::max(z_hi, p.z);
  }
  if (!(z_hi > z_lo)) z_hi = z_lo + 1;
  auto wrap = [side](double x) {
    double w = x - side * std::floor(x / side);
    return w >= side ? 0.0 : w;
  };
  std::vector<svg::Plot> panels;
  for (const double p : fractions) {
    const std::size_t n_p =
        std::clamp<std::size_t>(static_cast<std::size_t>(std::floor(p * static_cast<double>(n) + 0.5)), 2, n);
    svg::Plot plot;
    char title[96];
    std::snprintf(title, sizeof title, "p = %g %%: the %zu fastest of %zu bulk grains", 100.0 * p, n_p, n);
    plot.title = title;
    plot.x = {"x (wrapped)", "cm", false, std::pair{0.0, side}};
    plot.y = {"z", "cm", false, std::pair{z_lo, z_hi}};
    svg::Series all, fast;
    all.label = "bulk grains";
    all.style = svg::Series::points;
    all.colour = 5;
    fast.label = "fastest " + std::to_string(n_p);
    fast.style = svg::Series::points;
    fast.colour = 1;
    for (std::size_t k = 0; k < n; ++k) {
      const auto& g = bulk[order[k]];
      svg::Series& s = k < n_p ? fast : all;
      s.x.push_back(wrap(g.x));
      s.y.push_back(g.z);
    }
    plot.series = {std::move(all), std::move(fast)};
    plot.width = 520;
    plot.height = 400;
    panels.push_back(std::move(plot));
  }
  return svg::render_panels(panels, 2,
                            "job " + std::to_string(job) + ", realization " + std::to_string(realization) +
                                ": the grains that moved most in tap " + std::to_string(tap) + " (x–z projection)");
}

std::string stored_fast_grains_svg(store::JobStore& st, const store::JobRow& job, const engine::Scene& scene,
                                   int realization, std::optional<int> tap) {
  if (!tap)
    for (const auto& k : st.observable_index(job.id))
      if (k.name == "displacements" && k.realization == realization && k.per_grain)
        tap = std::max(tap.value_or(k.tap), k.tap);
  const std::string what = "view=fast needs the displacements observable (its per-grain |Δ|) at " +
                           (tap ? "tap " + std::to_string(*tap) : std::string("some tap")) + " of realization " +
                           std::to_string(realization);
  if (!tap) throw std::invalid_argument(what);
  const auto magnitude = st.observable_grains(job.id, realization, *tap, "displacements");
  const auto positions = st.positions(job.id, realization, *tap);
  const auto rows = st.observables(job.id, realization, "displacements", *tap);
  if (!magnitude || !positions || rows.empty()) throw std::invalid_argument(what);
  // The bulk grains of that tap: those of the slab the displacements result was computed in.
  const json result = json::parse(rows.front().json);
  if (!result.contains("bulk")) throw std::invalid_argument(what + " (its computation failed)");
  const double lo = result["bulk"]["slab"][0].get<double>(), hi = result["bulk"]["slab"][1].get<double>();
  std::vector<engine::Vec3> bulk;
  std::vector<double> moved;
  for (std::size_t i = 0; i < positions->size() && i < magnitude->size(); ++i)
    if ((*positions)[i].z >= lo && (*positions)[i].z <= hi && std::isfinite((*magnitude)[i])) {
      bulk.push_back((*positions)[i]);
      moved.push_back((*magnitude)[i]);
    }
  const std::vector<double> fractions = scene.observe.heterogeneity ? scene.observe.heterogeneity->fractions
                                                                    : engine::HeterogeneityObserve{}.fractions;
  return fast_grains_plot_svg(job.id, *tap, realization, bulk, moved, scene.box.side, fractions);
}

std::string kurtosis_plot_svg(std::int64_t job, const json& msd) {
  svg::Plot plot;
  const int t_w = msd.at("t_w").get<int>();
  plot.title = "job " + std::to_string(job) + ": excess kurtosis of the displacement since tap " +
               std::to_string(t_w);
  plot.x = {"n − n₀", "taps", true, std::nullopt};
  plot.y = {"α₂", "1", false, std::nullopt};
  for (const auto& [component, label] :
       {std::pair<std::string, std::string>{"h", "α₂ʰ (x, y)"}, {"z", "α₂ᶻ (z)"}}) {
    svg::Series c;
    c.label = label;
    c.style = svg::Series::points;
    const auto& t = msd.at("t");
    const auto& a = msd.at("alpha2").at(component);
    for (std::size_t k = 0; k < t.size() && k < a.size(); ++k) {
      c.x.push_back(number_or_nan(t[k]));
      c.y.push_back(number_or_nan(a[k]));
    }
    plot.series.push_back(std::move(c));
  }
  plot.series.push_back(reference_line(plot.series, 0.0, "Gaussian: α₂ = 0"));
  plot.notes.push_back("components of r(n) − r(n₀), n₀ = " + std::to_string(t_w) +
                       ", of the grains in the measuring slab at n₀, pooled over " +
                       std::to_string(msd.value("realizations", 1)) + " realization(s)");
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

std::string scene_protocol(const store::JobRow& job) {
  const json scene = json::parse(job.scene_resolved, nullptr, /*allow_exceptions=*/false);
  if (!scene.is_object() || !scene.contains("protocol")) return "";
  return scene["protocol"].value("type", "");
}

// The figures a job's scene makes available: (path under /plots/, link text).
std::vector<std::pair<std::string, std::string>> plot_links(const store::JobRow& job) {
  const json scene = json::parse(job.scene_resolved, nullptr, /*allow_exceptions=*/false);
  std::vector<std::pair<std::string, std::string>> links;
  if (!scene.is_object() || !scene.contains("observe") || !scene["observe"].is_object())
    return links;
  const json& o = scene["observe"];
  auto add = [&](const char* name, std::initializer_list<std::pair<const char*, const char*>> views) {
    if (!o.contains(name)) return;
    for (const auto& [view, text] : views)
      links.emplace_back(std::string(name) + ".svg" + (*view ? std::string("?view=") + view : ""), text);
  };
  add("voronoi", {{"", "P(v)"}, {"collapse", "σ_v P(v) collapse"}});
  add("gr", {{"", "g(r)"}});
  add("forces", {{"", "P(f/⟨f⟩)"}});
  add("displacements", {{"", "P(Δz)"}, {"h", "P(Δh)"}, {"cos", "P(cos α)"}, {"alpha2", "α₂ per tap"}});
  add("heterogeneity", {{"", "ξ_p against p"}, {"taps", "ξ_p against n"}});
  if (o.contains("displacements")) links.emplace_back("heterogeneity.svg?view=fast", "fastest grains");
  add("correlations", {{"", "⟨Δ⟩ against V_F"}, {"compression", "⟨Δ⟩ against C"},
                       {"volume", "⟨C⟩ against v"}});
  add("msd", {{"", "⟨r²⟩(t)"}});
  if (o.contains("msd")) links.emplace_back("displacements.svg?view=kurtosis", "α₂ since n₀");
  add("trajectories", {{"", "trajectories x–z"}, {"xy", "trajectories x–y"}, {"z", "z(n)"}});
  return links;
}

}  // namespace

std::string index_html(const std::vector<store::JobRow>& jobs,
                       const std::vector<std::vector<store::TaskRow>>& tasks, const JobsPage& page) {
  const std::int64_t total = std::max<std::int64_t>(page.total, static_cast<std::int64_t>(jobs.size()));
  const std::int64_t per_page = std::max(1, page.per_page);
  const std::int64_t pages = std::max<std::int64_t>(1, (total + per_page - 1) / per_page);
  const std::int64_t first = (page.number - 1) * per_page;  // jobs on newer pages
  std::ostringstream nav;
  nav << "<nav class=\"pages\">";
  if (page.number > 1)
    nav << "<a rel=\"prev\" href=\"/?page=" << page.number - 1 << "\">← newer jobs</a> ";
  nav << "page " << page.number << " of " << pages;
  if (!jobs.empty())
    nav << " (jobs " << first + 1 << "–" << first + static_cast<std::int64_t>(jobs.size()) << " of "
        << total << ", newest first)";
  if (page.number < pages)
    nav << " <a rel=\"next\" href=\"/?page=" << page.number + 1 << "\">older jobs →</a>";
  nav << "</nav>\n";
  std::ostringstream out;
  out << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
      << "<meta http-equiv=\"refresh\" content=\"10\">"
      << "<title>taplab jobs</title><style>"
      << "body{font-family:sans-serif;font-size:18px;line-height:1.4;margin:2em;color:#222}"
      << "table{border-collapse:collapse;font-size:1.05em}td,th{padding:.35em .9em;"
      << "border-bottom:1px solid #ddd;text-align:left}th{font-size:1.05em}"
      << ".done{color:#0a7}.failed{color:#c33}.running{color:#06c}.cancelled{color:#888}"
      << "nav.pages{margin:1em 0;font-size:1.1em}nav.pages a{padding:0 .5em}"
      << "figure{display:inline-block;margin:1em}figcaption{font-size:1em}</style></head><body>\n"
      << "<h1>taplab</h1><p>Jobs in this store, newest first, " << per_page << " a page (the page "
      << "refreshes every 10 s). API: <a href=\"/v1/openapi.yaml\">/v1/openapi.yaml</a>.</p>\n"
      << nav.str() << "<table><tr><th>job</th>"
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
  out << "</table>\n" << nav.str();
  std::vector<std::int64_t> finished;  // done tap jobs, oldest first, for the comparison
  for (auto it = jobs.rbegin(); it != jobs.rend(); ++it)
    if (it->status == "done" && scene_protocol(*it) == "tap") finished.push_back(it->id);
  if (finished.size() >= 2) {
    std::string ids;
    for (std::size_t k = 0; k < finished.size() && k < 20; ++k)
      ids += (k ? "," : "") + std::to_string(finished[k]);
    out << "<p>Finished jobs side by side: <a href=\"/v1/compare/phi.svg?jobs=" << ids
        << "\">Φ(n)</a>, <a href=\"/v1/compare/tau.svg?jobs=" << ids
        << "\">τ and Φ∞ against V</a>, <a href=\"/v1/compare?jobs=" << ids
        << "\">fits (JSON)</a>.</p>\n";
  }
  for (const auto& j : jobs) {
    if (j.status == "queued") continue;
    const std::string base = "/v1/jobs/" + std::to_string(j.id);
    out << "<figure><img src=\"" << base << "/plots/phi.svg\" alt=\"Phi(n) of job " << j.id
        << "\" width=\"640\" height=\"420\"><figcaption>job " << j.id << " (<a href=\"" << base
        << "/fit\">fit</a>, <a href=\"" << base << "/phi\">data</a>)";
    const auto links = plot_links(j);
    if (!links.empty()) {
      out << "<br>plots:";
      for (const auto& [href, text] : links)
        out << " <a href=\"" << base << "/plots/" << html_escape(href) << "\">" << html_escape(text)
            << "</a>";
    }
    out << "</figcaption></figure>\n";
  }
  out << "</body></html>\n";
  return out.str();
}

}  // namespace taplab::server
