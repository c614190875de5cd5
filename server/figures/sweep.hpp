// A sweep's children side by side (GET /v1/sweeps/{id}/summary and /plots): per point the
// compaction fit (Phi_inf, Phi_0, tau, c) and D from the stationary msd, and, across the fluid
// velocity V with every other axis held, the power laws tau = a V^(-beta) and D = b V^(beta_D)
// and the product tau D (the paper: beta = 1.17 +- 0.04 for both, tau proportional to 1/D).
// A summary is the comparison of /v1/compare over the children that are done.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/figures/compare.hpp"
#include "store/job_store.hpp"

namespace taplab::server {

// The axis the power laws run along.
inline constexpr const char* kVelocityAxis = "/protocol/fluid_velocity";

// queued (every child queued), running (any child queued or running, not all queued), done
// (every child done), failed (all ended, one failed), cancelled (all ended, none failed, one
// cancelled).
std::string sweep_status(const std::vector<store::JobRow>& children);

nlohmann::json sweep_summary(store::JobStore& st, const store::SweepRow& sweep, const CompareFitOptions& options);

// The names sweep_plot draws.
const std::vector<std::string>& sweep_plot_names();
// "phi": Phi(n) of every child with its fit; "laws": tau and Phi_inf against V; "tau", "phi_inf",
// "diffusion" (1/D against V), "stokes_einstein" (tau against 1/D): as /v1/compare/tau.svg's
// views, over the children that are done. Throws CompareError: 404 for another name, 409 when no
// child is done, 422 as compare_tau_svg.
std::string sweep_plot(store::JobStore& st, const store::SweepRow& sweep, const std::string& name);

}  // namespace taplab::server
