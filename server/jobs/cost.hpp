// What a job costs and what its accuracy is (docs/API.md, "Cost and accuracy"): the cost predicted
// when the job is submitted (steps per tap, wall time per tap and for the whole job, from this
// machine's measured throughput), the cost measured from its tap records, and the accuracy
// indicators of the integration (largest overlap, dt/t_c, the restitution the integrator really
// gives at this dt).
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/records.hpp"
#include "engine/scene.hpp"
#include "store/job_store.hpp"

namespace taplab::server {

// Particle-steps per second of one worker of this machine (a realization stepped by `threads`
// threads), and where the number comes from.
struct Throughput {
  double particle_steps_per_second = 0;
  int threads = 1;
  std::string basis;   // "store": recent taps of this machine; "calibration": a timed engine run
  std::string detail;  // what was measured, for people
  nlohmann::json to_json() const;
};

// Times the engine on a small pack with the paper's effects and contact law (gravity, contact,
// friction, fluid drag with the exact local fraction): `grains_per_side`^2 x `layers` grains of a
// dense random pack (engine::make_dense_pack, fraction 0.62, overlaps below 1e-3 d) on a rough
// floor of side `grains_per_side` d, `steps` steps per run, the median of `runs` runs (after a
// warm-up run). The number is indicative, and the store's own taps replace it as soon as there
// are any. About 0.5 s at the defaults: 1024 grains in 16 layers, the depth of the paper's bed.
// Measured side by side with real default-scene taps (1600 grains, one thread): taps 1.32-1.33e7
// particle-steps/s, this calibration 1.34-1.35e7; 4 layers of the same pack said 1.6-1.7e7 (a
// shallow pack's Phi_l cubes are half empty), and the compressed simple cubic lattice used before
// 1.8-2.0e7 (its cubes have few edge and corner cuts): first predictions 25-45 % short.
// `threads` step the pack, as a worker's threads step a realization: the slabs of a 16-layer
// pack share its steps as a job's would (2 threads: 1.38-1.52x on it, 1.29-1.56x on default taps
// run in between; on 4 layers the slabs' common face is a quarter of the pack: no speed-up at
// all from 2 threads on 16 x 16 x 4 grains of the lattice).
Throughput calibrate_throughput(int threads = 1, int grains_per_side = 8, int layers = 16, int steps = 1000,
                                int runs = 3);

// The throughput of this machine's most recent taps in the store: tasks whose worker starts with
// `host_prefix` ("host/"), up to 50 taps stepped by `threads` threads of jobs with `grains`
// grains, or, when there are none, of any grain count: sum of grains x steps over sum of wall
// seconds. nullopt when there are none (taps run with another thread count are no evidence).
std::optional<Throughput> measured_throughput(store::JobStore& st, std::string_view host_prefix, int grains,
                                              int threads = 1);

// The cost of a scene about to be submitted (JSON, docs/API.md): dt, pulse steps (exact:
// round(pulse_duration / dt), as the engine does), settle steps (the median settle time of the
// finished taps of earlier jobs in the store with the same grain count and rest criterion,
// divided by dt; without any, a rough estimate) and preparation steps (likewise from their tap 0),
// the throughput used, wall seconds per tap, for the preparation, for all realizations (as
// cost.wall_seconds counts them) and elapsed with `workers` workers free; each estimate names its
// basis.
nlohmann::json predict_cost(const engine::Scene& scene, store::JobStore& st, const Throughput& throughput,
                            int workers, double now_unix);

// The cost measured from a job's tap records (steps, wall seconds and throughput per tap, the
// preparation apart) and its ratio to the prediction; null before the first record.
nlohmann::json measured_cost(const store::JobRow& job, const std::vector<engine::TapRecord>& taps,
                             const nlohmann::json& prediction);

// A head-on collision of two mobile grains of the scene, integrated by the engine at the scene's
// dt with only the contact effect: the restitution the discrete integrator gives (relative
// separation speed over approach speed) against the scene's e. The impact speed sets an overlap
// of about 1e-3 d; the linear model's restitution does not depend on it.
struct RestitutionCheck {
  double scene = 0;       // e asked for
  double integrated = 0;  // e measured (NaN if the grains never separated)
  double impact_speed = 0;  // [cm/s]
  int contact_steps = 0;    // steps in contact
};
RestitutionCheck integrated_restitution(const engine::Scene& scene);

// dt, t_c, dt/t_c, the restitution check, the largest overlap / d over all tap records (null
// before the first) and where it happened.
nlohmann::json accuracy_json(const engine::Scene& scene, const std::vector<engine::TapRecord>& taps);

// Seconds since the epoch as UTC ISO 8601 with milliseconds: "2026-12-13T07:30:45.123Z".
std::string iso_time(double unix_seconds);

}  // namespace taplab::server
