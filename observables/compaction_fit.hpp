// The compaction law Phi(n) = Phi_inf - (Phi_inf - Phi_0) exp[-(n/tau)^c] (paper Eq. 2, Fig. 2;
// PHYSICS.md §5: Levenberg-Marquardt with parameter uncertainties; the paper finds c ~ 1 and
// tau ~ V^-beta).
#pragma once

#include <array>
#include <optional>
#include <span>
#include <string>

namespace taplab::observables {

double stretched_exponential(double n, double phi_inf, double phi_0, double tau, double c);

struct StretchedExpFit {
  double phi_inf = 0, phi_0 = 0, tau = 0, c = 0;
  // Standard errors from the covariance; sigma_c = 0 when c is fixed; NaN when not converged.
  double sigma_phi_inf = 0, sigma_phi_0 = 0, sigma_tau = 0, sigma_c = 0;
  // Covariance of (phi_inf, phi_0, tau, c); the row and column of a fixed c are zero.
  std::array<std::array<double, 4>, 4> covariance{};
  double chi2 = 0;            // sum of ((phi - model) / sigma)^2 (sigma = 1 when not given)
  int dof = 0;                // points - free parameters
  double chi2_per_dof = 0;
  bool c_fixed = false;
  bool errors_scaled = false; // covariance multiplied by chi2/dof (no sigma given)
  bool converged = false;     // false: the parameters are the last iterate, not a result
  int iterations = 0;         // Levenberg-Marquardt iterations
  std::string message;        // how it ended
};

// Weighted least squares: minimises chi2 = sum_k ((phi_k - Phi(n_k)) / sigma_k)^2 over
// (Phi_inf, Phi_0, tau, c), or over three parameters with c = *fixed_c. Levenberg-Marquardt
// (Eigen; Marquardt's diagonal scaling) in the parameters (Phi_inf, Phi_0, ln tau, ln c), which
// keeps tau and c positive; the covariance is reported for (Phi_inf, Phi_0, tau, c). The start
// is the best point of a grid in (tau, c), where Phi_inf and Phi_0 are solved linearly.
// Uncertainties: C = (J^T W J)^-1 with W = diag(1/sigma^2). When `sigma` is given, the errors
// are taken as known and C is not rescaled (chi2_per_dof then tests the fit); when `sigma` is
// empty the weights are unknown (all 1) and C is multiplied by chi2/dof.
// Not converged (converged = false, message says why, sigmas NaN): no step reduces chi2, the
// iteration limit, or a singular J^T W J at the end, i.e. parameters the data do not determine
// (a flat line fixes neither tau nor c).
// Throws std::invalid_argument for size mismatches, negative or non-finite n, a sigma <= 0,
// no n > 0, fewer points than free parameters + 1, or fixed_c <= 0.
StretchedExpFit fit_stretched_exponential(std::span<const double> n, std::span<const double> phi,
                                          std::span<const double> sigma,
                                          std::optional<double> fixed_c = std::nullopt);

}  // namespace taplab::observables
