#include "observables/compaction_fit.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

namespace taplab::observables {
namespace {

// Internal parameters q = (Phi_inf, Phi_0, ln tau[, ln c]).
struct Problem {
  std::span<const double> n, phi;
  std::vector<double> w;  // 1 / sigma
  bool fixed = false;
  double c_fixed = 1.0;
  int np() const { return fixed ? 3 : 4; }
  double c_of(const Eigen::VectorXd& q) const { return fixed ? c_fixed : std::exp(q[3]); }
};

// u = (n/tau)^c, with u = 0 at n = 0.
inline double u_of(double n, double tau, double c) {
  return n > 0 ? std::exp(c * (std::log(n) - std::log(tau))) : 0.0;
}

// Weighted residuals r_k = w_k (phi_k - f_k) and, if J is given, the Jacobian of w_k f_k.
double evaluate(const Problem& P, const Eigen::VectorXd& q, Eigen::VectorXd& r,
                Eigen::MatrixXd* J) {
  const double pinf = q[0], p0 = q[1], tau = std::exp(q[2]), c = P.c_of(q);
  const std::size_t m = P.n.size();
  r.resize(m);
  if (J) J->resize(m, P.np());
  double chi2 = 0;
  for (std::size_t k = 0; k < m; ++k) {
    const double u = u_of(P.n[k], tau, c), e = std::exp(-u);
    const double f = pinf - (pinf - p0) * e;
    r[k] = P.w[k] * (P.phi[k] - f);
    chi2 += r[k] * r[k];
    if (J) {
      // df/du = (pinf - p0) e; e u -> 0 as u -> infinity (e = 0 must not meet u = inf).
      const double eu = e > 0 ? e * u : 0.0;
      (*J)(k, 0) = P.w[k] * (1.0 - e);
      (*J)(k, 1) = P.w[k] * e;
      (*J)(k, 2) = P.w[k] * (pinf - p0) * eu * (-c);  // du/d ln tau = -c u
      if (!P.fixed)                                    // du/d ln c = c ln(n/tau) u
        (*J)(k, 3) = P.w[k] * (pinf - p0) * (eu > 0 ? eu * c * std::log(P.n[k] / tau) : 0.0);
    }
  }
  return std::isfinite(chi2) ? chi2 : std::numeric_limits<double>::infinity();
}

// Phi_inf and Phi_0 by weighted linear least squares for a given (tau, c); returns chi2.
double linear_start(const Problem& P, double tau, double c, double& pinf, double& p0) {
  double a11 = 0, a12 = 0, a22 = 0, b1 = 0, b2 = 0;
  for (std::size_t k = 0; k < P.n.size(); ++k) {
    const double e = std::exp(-u_of(P.n[k], tau, c)), w2 = P.w[k] * P.w[k];
    const double g1 = 1.0 - e, g2 = e;  // f = pinf g1 + p0 g2
    a11 += w2 * g1 * g1;
    a12 += w2 * g1 * g2;
    a22 += w2 * g2 * g2;
    b1 += w2 * g1 * P.phi[k];
    b2 += w2 * g2 * P.phi[k];
  }
  const double det = a11 * a22 - a12 * a12;
  if (!(std::abs(det) > 1e-12 * (a11 * a22))) return std::numeric_limits<double>::infinity();
  pinf = (b1 * a22 - b2 * a12) / det;
  p0 = (a11 * b2 - a12 * b1) / det;
  double chi2 = 0;
  for (std::size_t k = 0; k < P.n.size(); ++k) {
    const double e = std::exp(-u_of(P.n[k], tau, c));
    const double d = P.w[k] * (P.phi[k] - (pinf * (1.0 - e) + p0 * e));
    chi2 += d * d;
  }
  return chi2;
}

}  // namespace

double stretched_exponential(double n, double phi_inf, double phi_0, double tau, double c) {
  return phi_inf - (phi_inf - phi_0) * std::exp(-u_of(n, tau, c));
}

StretchedExpFit fit_stretched_exponential(std::span<const double> n, std::span<const double> phi,
                                          std::span<const double> sigma,
                                          std::optional<double> fixed_c) {
  if (n.size() != phi.size()) throw std::invalid_argument("fit: n and phi differ in size");
  if (!sigma.empty() && sigma.size() != n.size())
    throw std::invalid_argument("fit: sigma must be empty or the size of n");
  if (fixed_c && !(*fixed_c > 0.0 && std::isfinite(*fixed_c)))
    throw std::invalid_argument("fit: fixed c must be positive");
  Problem P{n, phi, {}, fixed_c.has_value(), fixed_c.value_or(1.0)};
  double n_min = std::numeric_limits<double>::infinity(), n_max = 0;
  for (std::size_t k = 0; k < n.size(); ++k) {
    if (!(n[k] >= 0.0) || !std::isfinite(n[k]) || !std::isfinite(phi[k]))
      throw std::invalid_argument("fit: n must be >= 0 and finite, phi finite");
    if (n[k] > 0) { n_min = std::min(n_min, n[k]); n_max = std::max(n_max, n[k]); }
    const double s = sigma.empty() ? 1.0 : sigma[k];
    if (!(s > 0.0) || !std::isfinite(s)) throw std::invalid_argument("fit: sigma must be > 0");
    P.w.push_back(1.0 / s);
  }
  if (!(n_max > 0)) throw std::invalid_argument("fit: need some n > 0");
  const int np = P.np();
  if (static_cast<int>(n.size()) < np + 1)
    throw std::invalid_argument("fit: need more points than free parameters");

  StretchedExpFit out;
  out.c_fixed = P.fixed;
  out.errors_scaled = sigma.empty();
  out.dof = static_cast<int>(n.size()) - np;

  // Start: a log grid in tau over [n_min/2, 2 n_max] and c over [0.2, 3].
  Eigen::VectorXd q(np);
  double best = std::numeric_limits<double>::infinity();
  const int tau_steps = 40, c_steps = P.fixed ? 1 : 16;
  for (int a = 0; a < tau_steps; ++a) {
    const double tau = 0.5 * n_min * std::pow(4.0 * n_max / n_min, a / (tau_steps - 1.0));
    for (int b = 0; b < c_steps; ++b) {
      const double c = P.fixed ? P.c_fixed : 0.2 * std::pow(15.0, b / (c_steps - 1.0));
      double pinf = 0, p0 = 0;
      const double chi2 = linear_start(P, tau, c, pinf, p0);
      if (chi2 < best) {
        best = chi2;
        q[0] = pinf;
        q[1] = p0;
        q[2] = std::log(tau);
        if (!P.fixed) q[3] = std::log(c);
      }
    }
  }
  if (!std::isfinite(best)) {  // e.g. all n equal: nothing to start from
    q[0] = q[1] = phi[0];
    q[2] = std::log(n_max);
    if (!P.fixed) q[3] = 0.0;
  }

  // Levenberg-Marquardt.
  constexpr int kMaxIterations = 500;
  constexpr double kGtol = 1e-10, kXtol = 1e-12;
  // chi2 is a sum of n squares: it is known only to ~n machine epsilons relative, so a predicted
  // reduction below that is round-off (with 200 points a fixed 1e-14 was below it, and a fit
  // sitting at its minimum ended as "no step reduces chi2").
  const double kFtol = std::max(1e-14, 16.0 * std::numeric_limits<double>::epsilon() *
                                           static_cast<double>(n.size()));
  Eigen::VectorXd r, r_try;
  Eigen::MatrixXd J;
  double chi2 = evaluate(P, q, r, &J);
  double lambda = 1e-3;
  bool done = false;
  out.message = "not converged: iteration limit reached";
  for (out.iterations = 0; out.iterations < kMaxIterations && !done; ++out.iterations) {
    const Eigen::MatrixXd A = J.transpose() * J;
    const Eigen::VectorXd g = J.transpose() * r;
    // Converged when the residuals are orthogonal to every column of J (MINPACK's gtol).
    double cosine = 0;
    for (int i = 0; i < np; ++i)
      if (A(i, i) > 0 && chi2 > 0) cosine = std::max(cosine, std::abs(g[i]) / std::sqrt(A(i, i) * chi2));
    if (chi2 == 0 || cosine <= kGtol) {
      out.converged = true;
      out.message = "converged: gradient orthogonal to the residuals";
      break;
    }
    // Or when even the undamped Gauss-Newton step predicts no reduction of chi2 beyond
    // round-off: the minimum is reached to the precision chi2 can be evaluated with.
    const Eigen::VectorXd gauss_newton = A.ldlt().solve(g);
    const double predicted_gn = gauss_newton.dot(g);
    if (gauss_newton.allFinite() && predicted_gn >= 0 && predicted_gn <= kFtol * chi2) {
      out.converged = true;
      out.message = "converged: predicted chi2 reduction below tolerance";
      break;
    }
    const double scale = A.diagonal().maxCoeff();
    for (;;) {
      Eigen::MatrixXd M = A;
      for (int i = 0; i < np; ++i) M(i, i) += lambda * std::max(A(i, i), 1e-12 * scale);
      const Eigen::VectorXd step = M.ldlt().solve(g);
      const Eigen::VectorXd q_try = q + step;
      const double chi2_try = step.allFinite() ? evaluate(P, q_try, r_try, nullptr)
                                               : std::numeric_limits<double>::infinity();
      if (chi2_try < chi2) {
        const double actual = chi2 - chi2_try;
        const double predicted = 2.0 * step.dot(g) - step.dot(A * step);
        double xrel = 0;
        for (int i = 0; i < np; ++i)
          xrel = std::max(xrel, std::abs(step[i]) / (std::abs(q[i]) + kXtol));
        q = q_try;
        chi2 = evaluate(P, q, r, &J);
        // Small steps only mean convergence when they are nearly Gauss-Newton steps, not
        // steps cut short by heavy damping.
        const bool near_gauss_newton = lambda <= 1.0;
        lambda = std::max(lambda * 0.1, 1e-15);
        if (!near_gauss_newton) break;
        if (actual <= kFtol * chi2 && std::abs(predicted) <= kFtol * chi2) {
          out.converged = done = true;
          out.message = "converged: relative chi2 reduction below tolerance";
        } else if (xrel <= kXtol) {
          out.converged = done = true;
          out.message = "converged: relative step below tolerance";
        }
        break;
      }
      lambda *= 10.0;
      if (lambda > 1e16) {
        done = true;
        out.message = "not converged: no step reduces chi2";
        break;
      }
    }
  }

  out.phi_inf = q[0];
  out.phi_0 = q[1];
  out.tau = std::exp(q[2]);
  out.c = P.c_of(q);
  out.chi2 = chi2;
  out.chi2_per_dof = chi2 / out.dof;

  const double nan = std::numeric_limits<double>::quiet_NaN();
  const auto fail = [&](const std::string& why) {
    out.converged = false;
    out.message = why;
    out.sigma_phi_inf = out.sigma_phi_0 = out.sigma_tau = out.sigma_c = nan;
    for (auto& row : out.covariance) row.fill(nan);
    return out;
  };
  if (!out.converged) return fail(out.message);

  // Covariance. Identifiability first: the curvature matrix scaled to unit diagonal must be
  // well conditioned, or some combination of parameters is not fixed by the data.
  const Eigen::MatrixXd A = J.transpose() * J;
  Eigen::VectorXd d(np);
  for (int i = 0; i < np; ++i) {
    if (!(A(i, i) > 0)) return fail("not converged: parameters not determined by the data (singular J^T W J)");
    d[i] = 1.0 / std::sqrt(A(i, i));
  }
  const Eigen::MatrixXd S = d.asDiagonal() * A * d.asDiagonal();
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(S);
  if (!(eig.eigenvalues().minCoeff() > 1e-12 * eig.eigenvalues().maxCoeff()))
    return fail("not converged: parameters not determined by the data (singular J^T W J)");
  Eigen::MatrixXd Cq = d.asDiagonal() * S.inverse() * d.asDiagonal();
  if (out.errors_scaled) Cq *= out.chi2_per_dof;
  // Back to (Phi_inf, Phi_0, tau, c): d tau / d ln tau = tau, d c / d ln c = c.
  Eigen::VectorXd G(np);
  G[0] = 1.0;
  G[1] = 1.0;
  G[2] = out.tau;
  if (!P.fixed) G[3] = out.c;
  const Eigen::MatrixXd Cp = G.asDiagonal() * Cq * G.asDiagonal();
  for (int i = 0; i < np; ++i)
    for (int j = 0; j < np; ++j) out.covariance[i][j] = Cp(i, j);
  out.sigma_phi_inf = std::sqrt(Cp(0, 0));
  out.sigma_phi_0 = std::sqrt(Cp(1, 1));
  out.sigma_tau = std::sqrt(Cp(2, 2));
  out.sigma_c = P.fixed ? 0.0 : std::sqrt(Cp(3, 3));
  return out;
}

}  // namespace taplab::observables
