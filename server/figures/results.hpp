// Results read back from the store: Phi(n) across realizations, the compaction fit, and the
// plots and page the service renders from them.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/scene.hpp"
#include "observables/compaction_fit.hpp"
#include "store/job_store.hpp"

namespace taplab::server {

// Per tap, across the realizations that have recorded it.
struct PhiMean {
  std::vector<int> tap;
  std::vector<double> mean;
  std::vector<double> standard_error;  // NaN with one realization
  std::vector<int> count;
};
PhiMean phi_mean(const std::vector<engine::TapRecord>& taps);

// A number, or null when it is not finite (NaN errors, an undefined fit): JSON has no NaN.
nlohmann::json finite_or_null(double x);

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

// "value ± error", both to the error's second significant digit (0.6312 ± 0.0011, 123 ± 15);
// the value alone to four significant digits when there is no error (a fit that did not
// converge, a fixed parameter).
std::string with_error(double value, double error);

// Phi(n) with error bars and, when it converged, the fit drawn; tap n on a log axis (tap 0, the
// prepared pack, cannot sit on it and is noted).
std::string phi_plot_svg(const store::JobRow& job, const PhiMean& m, const std::optional<PhiFit>& f);

// An observable's figure in the paper's style, one curve per tap (pooled results): voronoi P(v)
// (view "collapse": sigma P(v) against (v - <v>)/sigma), gr g(r), forces P(f/<f>) on a log
// axis, displacements P(dz) (view "h": P(dh), "cos": P(cos alpha)) on a log axis, msd <r^2>(t)
// log-log (one curve). Error bars of scalars are the standard errors over the realizations
// ("realization_means"), of binned means their per-bin standard errors:
//   displacements view "alpha2"  single-tap alpha_2^h and alpha_2^z against the tap (log n)
//   heterogeneity                xi_p against p [%] (log), one curve per tap; view "taps": xi_p
//                                against the tap (log n), one curve per p (the paper's figure);
//                                both with the random expectation xi_p = 0 drawn and explained
//   correlations                 <|Delta|> against V_F (default), view "compression": <|Delta|>
//                                against C, view "volume": <C> against v; the legend gives the
//                                least-squares slope of each tap
// Throws std::invalid_argument for another name or view.
std::string observable_plot_svg(std::int64_t job, const std::string& name, const std::string& view,
                                const std::vector<std::pair<int, nlohmann::json>>& by_tap);

// The trajectories of the chosen grains of one realization (trajectories_from_positions, with
// "realization"): view "" the x-z projection and "xy" the view from above, both relative to the
// first tap in units of `diameter` [cm]; view "z" the height z [cm] against the tap. Throws
// std::invalid_argument for another view.
std::string trajectories_plot_svg(std::int64_t job, const std::string& view,
                                  const nlohmann::json& trajectories, double diameter);

// The paper's Fig. 14: where the n_p = p N bulk grains that moved most in the last tap sit, one
// panel per fraction p, x (wrapped into the base [0, side)) against z [cm], over all N bulk grains.
// `bulk` the positions of the bulk grains after the tap, `magnitude` their |Delta| [d], in the same
// order; n_p and the ranking as the heterogeneity observable (round(p N), at least 2; ties by
// order). Throws std::invalid_argument for sizes that differ or fewer than two bulk grains.
std::string fast_grains_plot_svg(std::int64_t job, int tap, int realization,
                                 const std::vector<engine::Vec3>& bulk,
                                 const std::vector<double>& magnitude, double side,
                                 const std::vector<double>& fractions);

// fast_grains_plot_svg of a stored job: the per-grain |Delta| of the displacements observable of
// one realization at `tap` (default: its last tap with them), the bulk grains those of the slab
// that result was computed in, the scene's heterogeneity fractions (or the default ones). Throws
// std::invalid_argument, saying what is missing, when there is nothing to draw.
std::string stored_fast_grains_svg(store::JobStore& st, const store::JobRow& job, const engine::Scene& scene,
                                   int realization, std::optional<int> tap);

// The excess kurtosis alpha_2^h, alpha_2^z of the total displacement r(n) - r(n0) against
// n - n0 on a log axis (a pooled msd result, n0 = its t_w), with the Gaussian alpha_2 = 0.
std::string kurtosis_plot_svg(std::int64_t job, const nlohmann::json& pooled_msd);

// msd or trajectories of each realization (or of one), computed from the stored positions: from
// the waiting time (msd) or tap 0 (trajectories) to the last recorded tap of each realization.
// `waiting_taps` replaces the scene's msd waiting time (or gives one to a scene without msd).
// Throws std::invalid_argument when not enough taps are recorded yet, or the scene does not ask
// for the observable (and no waiting time is given for msd).
std::vector<nlohmann::json> from_stored_positions(store::JobStore& st, std::int64_t job,
                                                  const engine::Scene& scene,
                                                  const std::string& name,
                                                  std::optional<int> realization,
                                                  std::optional<int> waiting_taps = std::nullopt);

// Which page of the job list GET / shows: page `number` (from 1) of `per_page` jobs, newest
// first, out of `total` jobs in the store.
struct JobsPage {
  int number = 1;
  int per_page = 50;
  std::int64_t total = 0;
};

// GET /: one page of the jobs with their status and progress, and each job's Phi(n) plot, with
// links to the newer and older pages (?page=N).
std::string index_html(const std::vector<store::JobRow>& jobs,
                       const std::vector<std::vector<store::TaskRow>>& tasks,
                       const JobsPage& page = {});

}  // namespace taplab::server
