// Results read back from the store: Phi(n) across realizations, the compaction fit, and the
// plots and page the service renders from them.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "observables/compaction_fit.hpp"
#include "store/store.hpp"

namespace taplab::server {

// Per tap, across the realizations that have recorded it.
struct PhiMean {
  std::vector<int> tap;
  std::vector<double> mean;
  std::vector<double> standard_error;  // NaN with one realization
  std::vector<int> count;
};
PhiMean phi_mean(const std::vector<engine::TapRecord>& taps);

// GET /v1/jobs/{id}/phi.
nlohmann::json phi_json(const store::JobRow& job, const std::vector<engine::TapRecord>& taps);

// The stretched-exponential fit to the realization mean over taps [from, to], weighted by the
// standard errors when every tap in range has one (>= 2 realizations), unweighted otherwise
// (then the uncertainties are scaled by chi2/dof).
struct PhiFit {
  observables::StretchedExpFit fit;
  int from = 0, to = 0, points = 0;
  bool weighted = false;
};
PhiFit fit_phi(const PhiMean& m, int from, int to, std::optional<double> fixed_c);
nlohmann::json fit_json(std::int64_t job, const PhiFit& f);

// Phi(n) with error bars and, when it converged, the fit drawn; tap n on a log axis (tap 0, the
// prepared pack, cannot sit on it and is noted).
std::string phi_plot_svg(const store::JobRow& job, const PhiMean& m, const std::optional<PhiFit>& f);

// An observable's figure in the paper's style, one curve per tap (pooled results): voronoi P(v)
// (view "collapse": sigma P(v) against (v - <v>)/sigma), gr g(r), forces P(f/<f>) on a log
// axis, displacements P(dz) (view "h": P(dh), "cos": P(cos alpha)) on a log axis, msd <r^2>(t)
// log-log (one curve). Throws std::invalid_argument for another name or view.
std::string observable_plot_svg(std::int64_t job, const std::string& name, const std::string& view,
                                const std::vector<std::pair<int, nlohmann::json>>& by_tap);

// GET /: the jobs with their status and progress, and each job's Phi(n) plot.
std::string index_html(const std::vector<store::JobRow>& jobs,
                       const std::vector<std::vector<store::TaskRow>>& tasks);

}  // namespace taplab::server
