// Observables computed by the service (PHYSICS.md §5; the scene's `observe`, docs/SCENE.md): what
// is due after a tap, its computation on one realization's resting state with taplab_observables,
// the ones computed on request from the stored positions (msd, trajectories), and the pooling of
// the results of several realizations (or taps). docs/OBSERVABLES.md describes every result.
//
// A result is a JSON object. It holds the parameters it was computed with, the additive parts
// (histogram counts with edges fixed by the scene, sums, central moments) and the quantities
// derived from them, and under "pooling" which of its members add up, merge, must be equal or are
// per realization: pool_realizations() follows that, then derives again with the same code, so a
// pooled result has the same shape as a single one. NaN (a quantity without a value: alpha_2 of
// equal displacements, the mean of an empty bin) is written as null.
#pragma once

#include <array>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/scene.hpp"
#include "engine/simulation.hpp"
#include "engine/vec3.hpp"
#include "store/records.hpp"

namespace taplab::server {

// The per-tap observables, in the order they are computed and listed.
inline constexpr std::array<std::string_view, 6> kPerTapObservables = {
    "voronoi", "gr", "forces", "displacements", "heterogeneity", "correlations"};
// Computed on request from the stored positions.
inline constexpr std::array<std::string_view, 2> kOnRequestObservables = {"msd", "trajectories"};

// The per-tap observables the scene asks for after tap `tap`, in kPerTapObservables order. None
// for a protocol other than "tap"; displacements, heterogeneity and correlations never at tap 0.
std::vector<std::string> observables_due(const engine::Scene& scene, int tap);

// Whether compute_observables needs the positions after tap - 1 (previous_mobile) at this tap;
// the positions after tap - 2 (before_previous_mobile) are used, when given, for cos alpha.
bool needs_previous_positions(const engine::Scene& scene, int tap);

struct TapObservables {
  // (name, result) for every observable due, in observables_due order. A result whose
  // computation threw is {"observable", "tap", "error": message} and has no per-grain values.
  std::vector<std::pair<std::string, nlohmann::json>> results;
  // (name, one value per mobile grain, in the grains' order):
  //   voronoi        v_i / d^3, the Voronoi volume of every mobile grain (bulk or not)
  //   forces         C_i / (m g), the compression sum_j |f_ij|
  //   displacements  |Delta_i| / d in the last tap
  std::vector<std::pair<std::string, std::vector<double>>> per_grain;

  bool empty() const { return results.empty(); }
};

// Computes what the scene's schedule asks for after tap `tap` of one realization, at rest.
//   all_grains      every centre [cm], mobile grains (unwrapped) first, then the frozen floor
//                   grains (engine State::x)
//   n_mobile        how many of them are mobile
//   previous_mobile the mobile positions after tap - 1 (the store has them); may be empty when
//                   nothing due needs them (tap 0)
//   model           the scene's derived constants (k_n, m, g, d, L)
//   before_previous_mobile  the mobile positions after tap - 2, for cos alpha; empty: the
//                   cos alpha histogram is left empty
// Bulk grains: the mobile grains whose centres lie in the measuring slab, computed exactly as the
// engine's bulk_phi (so it is the tap record's slab). Voronoi: every grain is a generator, x and
// y periodic, flat walls at z = 0 (lower if a centre is below 0) and d above the highest centre.
// Deterministic: the same inputs give the same bits (a resumed task recomputes them exactly).
TapObservables compute_observables(const engine::Scene& scene, int tap,
                                   std::span<const engine::Vec3> all_grains, int n_mobile,
                                   std::span<const engine::Vec3> previous_mobile,
                                   const engine::Model& model,
                                   std::span<const engine::Vec3> before_previous_mobile = {});

// The results as the store takes them (TaskQueue::append_task_tap, JobStore::append_tap): the
// JSON text of each result with its per-grain values.
std::vector<store::ObservableInput> to_store(const TapObservables& observables);

// The scene's msd from stored positions: mobile_by_tap[k] = the unwrapped mobile positions after
// tap first_tap + k (consecutive taps); `floor` the realization's floor grains (for the slab of
// a rough floor). Bulk grains are those in the measuring slab at t_w = observe.msd.waiting_taps.
// <r^2(t)> for t = 1 .. last - t_w, D from <r^2> = 6 D t over all lags (D = the mean of the
// per-grain fits, standard error from their scatter), alpha_2 of the total displacement since
// t_w per lag. Throws std::invalid_argument when the scene has no msd or the taps given do not
// include t_w and at least one later tap.
nlohmann::json msd_from_positions(const engine::Scene& scene,
                                  std::span<const std::vector<engine::Vec3>> mobile_by_tap,
                                  int first_tap, std::span<const engine::Vec3> floor);

// The scene's trajectories from stored positions (as msd_from_positions): the unwrapped position
// [cm] of every chosen grain after every tap given, its cage size (rms distance from its mean
// position, d) and its net displacement (d). Throws std::invalid_argument when the scene has no
// trajectories or no positions are given.
nlohmann::json trajectories_from_positions(const engine::Scene& scene,
                                           std::span<const std::vector<engine::Vec3>> mobile_by_tap,
                                           int first_tap);

// Pools results of one observable (of several realizations, or taps): results with "error" are
// skipped and listed under "skipped" (their indices); the others must have the same "pooling"
// description and equal members where it says "same" (parameters, histogram edges), else
// std::invalid_argument. Histogram counts, sums and moments add up; "collect" members become
// arrays in input order; "realization_mean" members get their mean and standard error over the
// results under "realization_means"; then everything derived is recomputed. Also throws for an
// empty input, for "trajectories" (per realization only) and for an unknown name.
nlohmann::json pool_realizations(std::string_view name,
                                 std::span<const nlohmann::json> results);

}  // namespace taplab::server
