#include "server/figures/sweep.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <set>

namespace taplab::server {

namespace {

using nlohmann::json;

// tau counts as determined when its fit error is at most this fraction of it.
constexpr double kResolvedTauError = 0.5;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

json value_error(double v, double e) { return {{"value", finite_or_null(v)}, {"error", finite_or_null(e)}}; }

std::vector<store::JobRow> children_of(store::JobStore& st, const store::SweepRow& sweep) {
  std::vector<store::JobRow> out;
  for (const std::int64_t id : sweep.jobs)
    if (auto j = st.job(id)) out.push_back(std::move(*j));
  return out;
}

// The children that are done, read and fitted.
std::vector<ComparedJob> done_children(store::JobStore& st, const std::vector<store::JobRow>& children,
                                       const CompareFitOptions& options) {
  std::vector<std::int64_t> done;
  for (const auto& j : children)
    if (j.status == "done") done.push_back(j.id);
  return load_comparison(st, done, options);
}

json power_law_json(const PowerLawFit& f, const char* model, double sign) {
  return {{"model", model},
          {"points", f.points},
          {"beta", value_error(sign * f.exponent, f.exponent_error)},
          {"prefactor", value_error(f.prefactor, f.prefactor_error)},
          {"weighted", f.weighted},
          {"chi2", finite_or_null(f.chi2)},
          {"chi2_per_dof", finite_or_null(f.chi2_per_dof)}};
}

}  // namespace

std::string sweep_status(const std::vector<store::JobRow>& children) {
  bool all_queued = true, open = false, failed = false, cancelled = false, all_done = true;
  for (const auto& j : children) {
    all_queued = all_queued && j.status == "queued";
    open = open || j.status == "queued" || j.status == "running";
    failed = failed || j.status == "failed";
    cancelled = cancelled || j.status == "cancelled";
    all_done = all_done && j.status == "done";
  }
  if (children.empty()) return "cancelled";
  if (all_queued) return "queued";
  if (open) return "running";
  if (all_done) return "done";
  return failed ? "failed" : "cancelled";
}

json sweep_summary(store::JobStore& st, const store::SweepRow& sweep, const CompareFitOptions& options) {
  const std::vector<store::JobRow> children = children_of(st, sweep);
  const std::vector<ComparedJob> done = done_children(st, children, options);
  std::map<std::int64_t, std::string> status_of;
  for (const auto& j : children) status_of[j.id] = j.status;
  const json compared = compare_json(done, options);
  std::map<std::int64_t, const ComparedJob*> by_job;
  std::map<std::int64_t, json> entry_of;
  for (std::size_t k = 0; k < done.size(); ++k) {
    by_job[done[k].job.id] = &done[k];
    entry_of[done[k].job.id] = compared["jobs"][k];
  }
  // Per point.
  json points = json::array();
  json pending = json::array();
  // The laws: the children grouped by every axis value but V's.
  std::map<std::string, std::pair<json, std::vector<std::size_t>>> groups;
  for (std::size_t k = 0; k < sweep.jobs.size(); ++k) {
    const std::int64_t id = sweep.jobs[k];
    const json point = json::parse(sweep.points[k]);
    json p{{"child", k}, {"job", id}, {"point", point}};
    const auto known = status_of.find(id);
    p["status"] = known == status_of.end() ? std::string("missing") : known->second;
    const auto it = by_job.find(id);
    if (it == by_job.end()) {
      pending.push_back(id);
      p["fit"] = nullptr;
      p["diffusion"] = nullptr;
    } else {
      const ComparedJob& c = *it->second;
      const json& e = entry_of[id];
      p["fluid_velocity"] = c.fluid_velocity;
      p["pulse_duration"] = c.pulse_duration;
      p["realizations"] = c.job.realizations;
      p["taps"] = c.job.taps;
      if (!c.phi.mean.empty()) {
        p["phi_first"] = value_error(c.phi.mean.front(), c.phi.standard_error.front());
        p["phi_last"] = value_error(c.phi.mean.back(), c.phi.standard_error.back());
      }
      p["fit"] = e["fit"];
      // A converged fit can still leave tau undetermined (a curve that has not bent yet).
      const auto& ff = c.fit.fit;
      const bool resolved = ff.converged && std::isfinite(ff.sigma_tau) && ff.tau > 0 &&
                            ff.sigma_tau <= kResolvedTauError * ff.tau;
      p["tau_resolved"] = resolved;
      p["diffusion"] = e["diffusion"];
      if (e.contains("diffusion_note")) p["diffusion_note"] = e["diffusion_note"];
      const auto& f = c.fit.fit;
      if (f.converged && c.diffusion) {
        const double td = f.tau * c.diffusion->d;
        const double rel_tau = f.sigma_tau / f.tau, rel_d = diffusion_error(*c.diffusion) / c.diffusion->d;
        p["tau_times_D"] = value_error(td, td * std::sqrt(rel_tau * rel_tau + rel_d * rel_d));
      } else {
        p["tau_times_D"] = nullptr;
      }
      json others = point;
      others.erase(kVelocityAxis);
      auto& g = groups[others.dump()];
      g.first = others;
      g.second.push_back(k);
    }
    points.push_back(std::move(p));
  }

  json laws = json::array();
  const bool has_v = json::parse(sweep.axes).contains(kVelocityAxis);
  for (const auto& [key, group] : groups) {
    if (!has_v) break;
    json law{{"axes_held", group.first}};
    std::vector<double> v_tau, tau, s_tau, v_d, d, s_d, td;
    json jobs = json::array(), unresolved = json::array();
    for (const std::size_t k : group.second) {
      const ComparedJob& c = *by_job.at(sweep.jobs[k]);
      jobs.push_back(c.job.id);
      const auto& f = c.fit.fit;
      if (f.converged && !(std::isfinite(f.sigma_tau) && f.sigma_tau <= kResolvedTauError * f.tau))
        unresolved.push_back(c.job.id);
      if (f.converged && f.tau > 0 && c.fluid_velocity > 0) {
        v_tau.push_back(c.fluid_velocity);
        tau.push_back(f.tau);
        s_tau.push_back(f.sigma_tau);
      }
      if (c.diffusion && c.diffusion->d > 0 && c.fluid_velocity > 0) {
        v_d.push_back(c.fluid_velocity);
        d.push_back(c.diffusion->d);
        s_d.push_back(diffusion_error(*c.diffusion));
      }
      if (f.converged && c.diffusion) td.push_back(f.tau * c.diffusion->d);
    }
    law["jobs"] = jobs;
    // Converged fits whose tau is not determined (error above half of it) enter the law with
    // their large errors; they are named so that no one reads beta without seeing them.
    law["tau_unresolved_jobs"] = unresolved;
    auto distinct = [](const std::vector<double>& x) { return std::set<double>(x.begin(), x.end()).size(); };
    if (distinct(v_tau) >= 2) law["tau"] = power_law_json(fit_power_law(v_tau, tau, s_tau), "tau = a V^(-beta)", -1.0);
    else {
      law["tau"] = nullptr;
      law["tau_note"] = "fewer than two fluid velocities with a converged compaction fit";
    }
    if (distinct(v_d) >= 2) law["diffusion"] = power_law_json(fit_power_law(v_d, d, s_d), "D = b V^beta", 1.0);
    else {
      law["diffusion"] = nullptr;
      law["diffusion_note"] = "fewer than two fluid velocities with D (the scene needs observe.msd)";
    }
    if (!td.empty()) {
      double mean = 0;
      for (double x : td) mean += x;
      mean /= static_cast<double>(td.size());
      double var = 0;
      for (double x : td) var += (x - mean) * (x - mean);
      const double sd = td.size() > 1 ? std::sqrt(var / static_cast<double>(td.size() - 1)) : kNaN;
      law["tau_times_D"] = {{"mean", mean}, {"relative_spread", finite_or_null(sd / mean)}, {"points", td.size()}};
    } else {
      law["tau_times_D"] = nullptr;
    }
    laws.push_back(std::move(law));
  }
  json out{{"sweep", sweep.id},
           {"status", sweep_status(children)},
           {"axes", json::parse(sweep.axes)},
           {"points", points},
           {"pending", pending},
           {"power_laws", laws},
           {"fit_options", compared["fit_options"]},
           {"units", {{"fluid_velocity", "cm/s"}, {"pulse_duration", "s"}, {"tau", "taps"}, {"D", "d^2/tap"},
                      {"tau_times_D", "d^2"}}}};
  if (!has_v) out["power_laws_note"] = std::string("the sweep has no ") + kVelocityAxis + " axis";
  return out;
}

const std::vector<std::string>& sweep_plot_names() {
  static const std::vector<std::string> names{"phi", "laws", "tau", "phi_inf", "diffusion", "stokes_einstein"};
  return names;
}

std::string sweep_plot(store::JobStore& st, const store::SweepRow& sweep, const std::string& name) {
  const auto& names = sweep_plot_names();
  if (std::find(names.begin(), names.end(), name) == names.end()) {
    std::string list;
    for (const auto& n : names) list += (list.empty() ? "" : ", ") + n;
    throw CompareError(404, "no such plot", "a sweep's plots are " + list + " (.svg)");
  }
  const std::vector<ComparedJob> done = done_children(st, children_of(st, sweep), {});
  if (done.empty())
    throw CompareError(409, "no child done", "sweep " + std::to_string(sweep.id) + " has no child job done yet");
  if (name == "phi") return compare_phi_svg(done);
  return compare_tau_svg(done, name == "laws" ? std::string() : name);
}

}  // namespace taplab::server
