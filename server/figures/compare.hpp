// Several finished tap jobs side by side: the paper's Figs. 2-5, where runs at several fluid
// velocities V are overlaid (Phi(n)), and the compaction fit's tau and Phi_inf, and the diffusion
// coefficient, are plotted against V (PHYSICS.md §5). GET /v1/compare and /v1/compare/*.svg.
#pragma once

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/figures/results.hpp"
#include "server/status_error.hpp"
#include "store/job_store.hpp"

namespace taplab::server {

// A comparison that cannot be made, with the HTTP status that says why: 400 a bad list or
// parameter, 404 an unknown job, 409 a job not finished, 422 a job that cannot be compared (not
// a tap job, a fit that did not converge, no msd). `error` is the short reason, what() the detail
// naming the job.
class CompareError : public StatusError {
 public:
  using StatusError::StatusError;
};

// At most this many jobs in one comparison.
inline constexpr std::size_t kMaxComparedJobs = 50;

// "1,2,3": distinct job ids >= 1, at least one, at most kMaxComparedJobs, in the order given.
// Throws CompareError (400) naming the offending item.
std::vector<std::int64_t> parse_job_list(std::string_view text);

// The fit each job gets, as GET /v1/jobs/{id}/fit takes it: taps [from, to] (to: each job's last
// tap when absent), c fixed when given.
struct CompareFitOptions {
  int from = 0;
  std::optional<int> to;
  std::optional<double> c;
};

// D from the msd of a job whose scene asks for it (pooled over the realizations).
struct ComparedDiffusion {
  int t_w = 0;
  double d = 0;                      // [d^2/tap]
  double standard_error = 0;         // from the scatter of the grains' D_i (NaN for < 2)
  double realization_error = 0;      // of the realizations' D (NaN for < 2 realizations)
  int realizations = 0;
};

struct ComparedJob {
  store::JobRow job;
  double fluid_velocity = 0;   // V [cm/s]
  double pulse_duration = 0;   // tau_0 [s]
  PhiMean phi;
  PhiFit fit;
  std::optional<ComparedDiffusion> diffusion;  // when the scene has msd and it could be computed
  std::string diffusion_note;                  // why there is none
};

// Reads and fits every job in `ids`, in that order. Throws CompareError: 404 for an unknown job,
// 422 for a job of another protocol, 409 for one that is not done (queued, running, failed or
// cancelled: a comparison needs every tap). Fits that do not converge are returned as such.
std::vector<ComparedJob> load_comparison(store::JobStore& st, const std::vector<std::int64_t>& ids,
                                         const CompareFitOptions& options);

// Throws CompareError (422) naming the first job whose fit did not converge, with its message.
void require_converged(const std::vector<ComparedJob>& jobs);

// y = a x^k by least squares of ln y on ln x, weighted by (y/sigma)^2 when every sigma is finite
// and > 0 (else unweighted, the errors scaled by chi2/dof). Needs >= 2 distinct x, all x, y > 0.
struct PowerLawFit {
  int points = 0;
  double exponent = 0, exponent_error = 0;    // k; error NaN when it cannot be estimated
  double prefactor = 0, prefactor_error = 0;  // a
  double chi2 = 0, chi2_per_dof = 0;          // chi2_per_dof NaN for two points
  bool weighted = false;
};
PowerLawFit fit_power_law(const std::vector<double>& x, const std::vector<double>& y,
                          const std::vector<double>& sigma);

// The error bar of D: the realizations' scatter when there are several, else the grains'.
double diffusion_error(const ComparedDiffusion& d);

// tau = a V^(-beta) by weighted least squares of ln tau on ln V (weights (tau/sigma_tau)^2; the
// errors scaled by chi2/dof when some sigma is missing), one law per pulse duration tau_0 with at
// least two distinct V among converged fits. The paper finds beta = 1.17 +- 0.04 at tau_0 = 0.03 s.
struct TauPowerLaw {
  double pulse_duration = 0;
  std::vector<std::int64_t> jobs;
  int points = 0;
  double beta = 0, beta_error = 0;        // error NaN when it cannot be estimated
  double prefactor = 0, prefactor_error = 0;  // a [taps (cm/s)^beta]
  double chi2 = 0, chi2_per_dof = 0;      // chi2_per_dof NaN for two points
  bool weighted = false;
};
std::vector<TauPowerLaw> tau_power_laws(const std::vector<ComparedJob>& jobs);

// GET /v1/compare: per job its V, tau_0, grains, realizations and taps, the fit (as
// /v1/jobs/{id}/fit) and D when available; the power laws tau(V).
nlohmann::json compare_json(const std::vector<ComparedJob>& jobs, const CompareFitOptions& options);

// Phi(n) of every job with error bars, its fit dashed in the same colour where it converged (a
// note names the others), tap n on a log axis.
std::string compare_phi_svg(const std::vector<ComparedJob>& jobs);

// view "": two panels, tau against V (log-log, with the power law) and Phi_inf against V; "tau" and
// "phi_inf" one of them; "diffusion" 1/D against V (log-log; 422 unless every job has D);
// "stokes_einstein" tau against 1/D (log-log, the inset of the paper's Fig. 5; needs D and the
// fits). One series per pulse duration. Except for "diffusion" the fits must have converged
// (require_converged). Throws CompareError (400) for another view.
std::string compare_tau_svg(const std::vector<ComparedJob>& jobs, const std::string& view);

}  // namespace taplab::server
