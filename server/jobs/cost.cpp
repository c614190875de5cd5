#include "server/jobs/cost.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <limits>
#include <numbers>
#include <set>

#include "api/scene_json.hpp"
#include "engine/protocol.hpp"
#include "engine/random.hpp"
#include "engine/simulation.hpp"

namespace taplab::server {

namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// How far back the prediction looks: the newest jobs of the store, and at most this many taps.
constexpr int kHistoryJobs = 200;
constexpr std::size_t kHistoryTaps = 2000;
constexpr int kThroughputTaps = 50;

// Rough settle times when no earlier job of the store matches (docs/API.md, "Cost and accuracy"):
// after the pulse the pack sinks back for about the pulse duration, then its motion dies out in
// a "quiet" time; a pour takes about twice the free fall of its loose column, then a longer quiet
// time. Read off this code's small packs (40 grains energy rest: taps 0.05-0.07 s, pours 0.40-0.45
// s; 40 and 200 grains strict rest: taps 0.09-0.41 s, pours 0.44-0.77 s). Order of magnitude
// only, and the basis says so: deep packs take longer (the paper's 1600 grains at strict rest
// settle for seconds).
constexpr double kQuietEnergy = 0.05;      // [s] after a tap, energy criterion
constexpr double kQuietStrict = 0.3;       // [s] after a tap, strict criterion
constexpr double kPourQuietEnergy = 0.2;   // [s] after a pour's fall, energy criterion
constexpr double kPourQuietStrict = 0.4;   // [s] after a pour's fall, strict criterion
// A sediment's volume fraction, for the height its column sinks to: 0.556-0.558 measured on 400
// grains (docs/ACCURACY.md, "Preparation"). 2 x the sinking time gives 65 s and 97 s against the
// 63 s and 70 s measured there for columns at 0.45 and 0.30.
constexpr double kSedimentPhi = 0.556;
// Phi of a tapped pack at rest, for its sink-back speed V* (docs/ACCURACY.md: 0.56-0.60).
constexpr double kSettledPhi = 0.58;

json finite_or_null(double x) { return std::isfinite(x) ? json(x) : json(nullptr); }


std::string number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3g", v);
  return buf;
}

double median(std::vector<double> v) {
  if (v.empty()) return kNaN;
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

std::string job_list(const std::set<std::int64_t>& jobs) {
  std::string s;
  std::size_t k = 0;
  for (auto it = jobs.begin(); it != jobs.end() && k < 10; ++it, ++k) s += (k ? ", " : "") + std::to_string(*it);
  if (jobs.size() > 10) s += ", …";
  return s;
}

// The rest criterion a tap's settle time depends on (PHYSICS.md §4).
bool same_rest(const engine::ProtocolSpec& a, const engine::ProtocolSpec& b) {
  if (a.rest_criterion != b.rest_criterion || a.rest_energy != b.rest_energy ||
      a.rest_includes_rotation != b.rest_includes_rotation || a.min_settle_time != b.min_settle_time)
    return false;
  // Grains held still may end a tap at another step.
  if (a.sleep_speed != b.sleep_speed) return false;
  if (a.sleep_speed > 0 && (a.sleep_force != b.sleep_force || a.sleep_time != b.sleep_time ||
                            a.wake_force != b.wake_force))
    return false;
  if (a.rest_criterion == engine::RestCriterion::energy) return true;
  if (a.rest_speed != b.rest_speed || a.rest_force != b.rest_force) return false;
  if (a.rest_criterion == engine::RestCriterion::jammed)
    return a.rest_rattler_contacts == b.rest_rattler_contacts && a.rest_max_rattlers == b.rest_max_rattlers &&
           a.rest_rattler_speed == b.rest_rattler_speed;
  return true;
}

std::string rest_text(const engine::ProtocolSpec& p) {
  const auto c = p.rest_criterion;
  std::string s = c == engine::RestCriterion::strict ? "strict rest"
                  : c == engine::RestCriterion::jammed ? "jammed rest" : "energy rest";
  s += " (kinetic energy < " + number(p.rest_energy) + " m g d";
  if (c != engine::RestCriterion::energy)
    s += ", speed < " + number(p.rest_speed) + " √(g d), force < " + number(p.rest_force) + " m g";
  if (c == engine::RestCriterion::jammed)
    s += " but for rattlers (fewer than " + std::to_string(p.rest_rattler_contacts) + " contacts, at most " +
         number(p.rest_max_rattlers) + " of the grains" +
         (p.rest_rattler_speed > 0 ? ", rattlers slower than " + number(p.rest_rattler_speed) + " √(g d)" : "") +
         ")";
  if (p.sleep_speed > 0)
    s += ", with sleeping grains (speed < " + number(p.sleep_speed) + " √(g d), force < " + number(p.sleep_force) +
         " m g for " + number(p.sleep_time) + " s; woken by a change > " + number(p.wake_force) + " m g)";
  return s + ")";
}

struct History {
  std::vector<double> settle_times;       // taps >= 1 [s]
  std::vector<double> preparation_times;  // tap 0 [s]
  std::set<std::int64_t> jobs, preparation_jobs;
};

// Whether a tap of `other` settles as one of `scene` does: the same pack height (grains per
// base area, to 1 %, and diameter), the same driving (fluid velocity, pulse duration), drag
// (gamma, exponent, effects) and rest criterion. The grain count itself may differ: 400 grains
// on L = 5 cm settle as 1600 on L = 10 cm, in seconds; the throughput scales the wall time by N.
bool same_settling(const engine::Scene& other, const engine::Scene& scene) {
  const double height = scene.grains.count / (scene.box.side * scene.box.side);
  const double other_height = other.grains.count / (other.box.side * other.box.side);
  return std::abs(other_height - height) <= 0.01 * height && other.grains.diameter == scene.grains.diameter &&
         other.protocol.fluid_velocity == scene.protocol.fluid_velocity &&
         other.protocol.pulse_duration == scene.protocol.pulse_duration &&
         other.fluid.gamma == scene.fluid.gamma && other.fluid.exponent == scene.fluid.exponent &&
         other.effects == scene.effects && same_rest(other.protocol, scene.protocol);
}

// Settle times of earlier tap jobs that settle as this one does (same_settling; and, for tap 0,
// the same grain count and pour: no initial positions, same base and column fraction).
History history_of(const engine::Scene& scene, store::JobStore& st) {
  History h;
  for (const auto& job : st.jobs(std::nullopt, kHistoryJobs, 0)) {
    if (job.status == "queued") continue;
    engine::Scene other;
    try {
      other = api::parse_scene(job.scene_resolved);
    } catch (const std::exception&) {
      continue;  // a scene an older build wrote and this one cannot read: no evidence
    }
    if (other.protocol.type != engine::ProtocolType::tap || !same_settling(other, scene)) continue;
    const bool same_pour = !scene.initial && !other.initial && other.box.side == scene.box.side &&
                           other.grains.count == scene.grains.count &&
                           other.protocol.preparation == scene.protocol.preparation &&
                           other.protocol.prepare_fraction == scene.protocol.prepare_fraction;
    for (const auto& t : st.taps(job.id)) {
      if (t.tap >= 1 && h.settle_times.size() < kHistoryTaps) {
        h.settle_times.push_back(t.settle_time);
        h.jobs.insert(job.id);
      } else if (t.tap == 0 && same_pour && h.preparation_times.size() < kHistoryTaps) {
        h.preparation_times.push_back(t.settle_time);
        h.preparation_jobs.insert(job.id);
      }
    }
    if (h.settle_times.size() >= kHistoryTaps) break;
  }
  return h;
}

}  // namespace

std::string iso_time(double unix_seconds) {
  const std::time_t t = static_cast<std::time_t>(std::floor(unix_seconds));
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[40];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%S", &tm);
  char out[48];
  std::snprintf(out, sizeof out, "%s.%03dZ", buf,
                static_cast<int>((unix_seconds - std::floor(unix_seconds)) * 1000));
  return out;
}

json Throughput::to_json() const {
  return {{"particle_steps_per_second", particle_steps_per_second},
          {"threads", threads},
          {"basis", basis},
          {"detail", detail}};
}

Throughput calibrate_throughput(int threads, int grains_per_side, int layers, int steps, int runs) {
  threads = std::max(1, threads);
  engine::Scene sc;  // the paper's model: contact law, friction, drag with the exact fraction
  const double d = sc.grains.diameter;
  sc.box.side = grains_per_side * d;
  sc.grains.count = grains_per_side * grains_per_side * layers;
  engine::Random rng(20061, 7);
  std::vector<engine::Vec3> floor = engine::make_rough_floor(sc.box.side, d, rng);
  std::vector<engine::Vec3> x = engine::make_dense_pack(sc.grains.count, sc.box.side, d, floor, rng);
  engine::Simulation sim(sc, std::move(floor), std::move(x));
  sim.set_threads(threads);
  sim.run(steps / 4);  // warm-up: the first neighbour list, caches
  std::vector<double> seconds;
  for (int r = 0; r < std::max(1, runs); ++r) {
    const auto t0 = Clock::now();
    sim.run(steps);
    seconds.push_back(std::chrono::duration<double>(Clock::now() - t0).count());
  }
  const double s = median(seconds);
  Throughput t;
  t.particle_steps_per_second = s > 0 ? static_cast<double>(sc.grains.count) * steps / s : kNaN;
  t.threads = threads;
  t.basis = "calibration";
  t.detail = "engine run at daemon start: " + std::to_string(sc.grains.count) +
             " grains of a dense random pack on a rough floor, paper's effects, median of " +
             std::to_string(std::max(1, runs)) + " runs of " + std::to_string(steps) + " steps (" +
             number(s) + " s each" + (threads > 1 ? ", " + std::to_string(threads) + " threads" : "") + ")";
  return t;
}

std::optional<Throughput> measured_throughput(store::JobStore& st, std::string_view host_prefix, int grains,
                                              int threads) {
  for (const bool same_grains : {true, false}) {
    const auto taps = st.recent_tap_costs(host_prefix, same_grains ? std::optional<int>(grains) : std::nullopt,
                                          kThroughputTaps, threads);
    double particle_steps = 0, wall = 0;
    std::set<std::int64_t> jobs;
    std::set<int> counts;
    int used = 0;
    for (const auto& t : taps) {
      if (!(t.wall_seconds > 0)) continue;
      particle_steps += static_cast<double>(t.grains) * static_cast<double>(t.pulse_steps + t.settle_steps);
      wall += t.wall_seconds;
      jobs.insert(t.job);
      counts.insert(t.grains);
      ++used;
    }
    if (used == 0 || !(particle_steps > 0)) continue;
    Throughput out;
    out.particle_steps_per_second = particle_steps / wall;
    out.threads = threads;
    out.basis = "store";
    std::string grains_text;
    for (int g : counts) grains_text += (grains_text.empty() ? "" : ", ") + std::to_string(g);
    out.detail = "the " + std::to_string(used) + " most recent taps run on this host" +
                 (threads > 1 ? " by " + std::to_string(threads) + " threads" : "") + " (jobs " + job_list(jobs) +
                 "; " + grains_text + " grains" +
                 (same_grains ? "" : ": none with " + std::to_string(grains) + " grains yet") + ")";
    return out;
  }
  return std::nullopt;
}

json predict_cost(const engine::Scene& scene, store::JobStore& st, const Throughput& throughput, int workers,
                  double now_unix) {
  const engine::Model md = engine::derive_model(scene);
  const double dt = md.dt;
  const int n = scene.grains.count;
  const bool tap = scene.protocol.type == engine::ProtocolType::tap;
  json p;
  p["made"] = iso_time(now_unix);
  p["dt"] = dt;
  p["workers"] = workers;
  const double rate = throughput.particle_steps_per_second;
  p["particle_steps_per_second"] = finite_or_null(rate);
  p["throughput_basis"] = {{"kind", throughput.basis}, {"threads", throughput.threads}, {"detail", throughput.detail}};
  auto wall_of = [&](double steps) { return rate > 0 ? steps * n / rate : kNaN; };

  double steps_per_tap = 0, preparation_steps = 0;
  int taps = 1;
  if (!tap) {
    // Protocol "run": one stretch of protocol.duration, exact.
    steps_per_tap = static_cast<double>(std::llround(scene.protocol.duration / dt));
    p["pulse_steps"] = static_cast<std::int64_t>(steps_per_tap);
    p["pulse_basis"] = "exact: round(duration / dt)";
    p["settle_steps"] = 0;
    p["settle_basis"] = {{"kind", "exact"}, {"detail", "a run has no settling"}};
  } else {
    taps = scene.protocol.taps;
    const double pulse = static_cast<double>(std::llround(scene.protocol.pulse_duration / dt));
    const History h = history_of(scene, st);
    double settle_time = 0;
    json basis;
    if (!h.settle_times.empty()) {
      settle_time = median(h.settle_times);
      basis = {{"kind", "history"},
               {"detail", "median settle time " + number(settle_time) + " s of " +
                              std::to_string(h.settle_times.size()) + " taps of earlier jobs " + job_list(h.jobs) +
                              " of the same pack height, fluid velocity, pulse, drag and " +
                              rest_text(scene.protocol) + ", divided by this dt"},
               {"taps", h.settle_times.size()},
               {"jobs", h.jobs},
               {"median_settle_time", settle_time}};
    } else {
      const bool strict = scene.protocol.rest_criterion != engine::RestCriterion::energy;
      const double quiet = strict ? kQuietStrict : kQuietEnergy;
      // The lifted pack sinks back at V* = m g / A, A = gamma (1 - Phi)^-exponent at a settled
      // pack's Phi (kSettledPhi): (V - V*) tau_0 / V* after the pulse (the physical floor of
      // docs/ACCURACY.md, "Settling"); nothing is lifted below V*.
      double sink = 0;
      if (scene.has_effect("fluid_drag") && scene.fluid.gamma > 0) {
        const double a = scene.fluid.gamma * std::pow(1 - kSettledPhi, -scene.fluid.exponent);
        const double v_star = scene.grains.mass * scene.gravity.acceleration / a;
        const double v = scene.protocol.fluid_velocity;
        if (v_star > 0 && v > v_star) sink = (v - v_star) * scene.protocol.pulse_duration / v_star;
      }
      settle_time = std::max({scene.protocol.min_settle_time, scene.protocol.pulse_duration, sink}) + quiet;
      basis = {{"kind", "rough"},
               {"detail", "no earlier job of the same pack height, fluid velocity, pulse, drag and " +
                              rest_text(scene.protocol) + ": settle time ≈ max(min_settle_time, pulse_duration, " +
                              "(V - V*) tau_0 / V* = " + number(sink) + " s) + " + number(quiet) + " s = " +
                              number(settle_time) + " s (order of magnitude; docs/API.md)"},
               {"settle_time", settle_time}};
    }
    const double settle = std::round(settle_time / dt);
    steps_per_tap = pulse + settle;
    p["pulse_steps"] = static_cast<std::int64_t>(pulse);
    p["pulse_basis"] = "exact: round(pulse_duration / dt)";
    p["settle_steps"] = static_cast<std::int64_t>(settle);
    p["settle_basis"] = basis;

    json prep_basis;
    if (scene.initial) {
      preparation_steps = 0;
      prep_basis = {{"kind", "exact"}, {"detail", "the scene gives the initial positions: tap 0 integrates nothing"}};
    } else if (!h.preparation_times.empty()) {
      const double t = median(h.preparation_times);
      preparation_steps = std::round(t / dt);
      prep_basis = {{"kind", "history"},
                    {"detail", "median preparation time " + number(t) + " s of " + std::to_string(h.preparation_times.size()) +
                                   " preparations of earlier jobs " + job_list(h.preparation_jobs) +
                                   " (same grains, base, preparation, column fraction and rest), divided by this dt"},
                    {"taps", h.preparation_times.size()},
                    {"jobs", h.preparation_jobs},
                    {"median_settle_time", t}};
    } else {
      // The loose column (prepare_fraction) falls about its height, then settles: freely in a dry
      // pour; in a sediment at the hindered settling speed m g / A of the column,
      // A = gamma (1 - Phi)^-exponent, down to the sediment's height (Phi ~ kSedimentPhi).
      const double grain_volume = (std::numbers::pi / 6) * std::pow(scene.grains.diameter, 3);
      const double base = scene.box.side * scene.box.side;
      const double column = n * grain_volume / (scene.protocol.prepare_fraction * base);
      const double g = md.g > 0 ? md.g : md.g_unit;
      const bool sediment = scene.protocol.preparation == engine::Preparation::sediment;
      double fall = 0;
      std::string how;
      if (sediment) {
        const double drop = std::max(column - n * grain_volume / (kSedimentPhi * base), scene.grains.diameter);
        const double phi = std::min(scene.protocol.prepare_fraction, scene.fluid.max_local_fraction);
        const double a = scene.fluid.gamma * std::pow(1 - phi, -scene.fluid.exponent);
        const double speed = g > 0 ? scene.grains.mass * g / a : 0.0;
        fall = speed > 0 ? drop / speed : 0.0;
        how = "sediment time ≈ 2 × the " + number(drop) + " cm the column sinks at the hindered settling speed " +
              number(speed) + " cm/s (" + number(fall) + " s)";
      } else {
        fall = g > 0 ? std::sqrt(2 * column / g) : 0.0;
        how = "pour time ≈ 2 × the fall time " + number(fall) + " s of the loose column (" + number(column) +
              " cm high)";
      }
      const bool strict = scene.protocol.rest_criterion != engine::RestCriterion::energy;
      const double quiet = strict ? kPourQuietStrict : kPourQuietEnergy;
      const double t = 2 * fall + quiet;
      preparation_steps = std::round(t / dt);
      prep_basis = {{"kind", "rough"},
                    {"detail", "no earlier preparation to go by: " + how + " + " + number(quiet) + " s = " +
                                   number(t) + " s (order of magnitude; docs/API.md)"},
                    {"settle_time", t}};
    }
    p["preparation_steps"] = static_cast<std::int64_t>(preparation_steps);
    p["preparation_basis"] = prep_basis;
  }
  p["steps_per_tap"] = static_cast<std::int64_t>(steps_per_tap);
  const double per_tap = wall_of(steps_per_tap), prep = wall_of(preparation_steps);
  const double per_realization = prep + taps * per_tap;
  const int w = std::max(1, workers), r = std::max(1, scene.realizations);
  p["wall_seconds_per_tap"] = finite_or_null(per_tap);
  p["wall_seconds_preparation"] = finite_or_null(prep);
  p["particle_steps"] =
      static_cast<std::int64_t>(static_cast<double>(r) * n * (preparation_steps + taps * steps_per_tap));
  p["wall_seconds"] = finite_or_null(r * per_realization);
  // Realizations run side by side, one per free worker; waiting in the queue is not included.
  p["elapsed_seconds"] = finite_or_null(((r + w - 1) / w) * per_realization);
  return p;
}

json measured_cost(const store::JobRow& job, const std::vector<engine::TapRecord>& taps,
                   const json& prediction) {
  if (taps.empty()) return nullptr;
  double steps = 0, wall = 0, pulse = 0, settle = 0, tap_wall = 0, prep_steps = 0, prep_wall = 0;
  std::vector<double> settles;
  int n_taps = 0, n_prep = 0;
  for (const auto& t : taps) {
    const double s = static_cast<double>(t.pulse_steps + t.settle_steps);
    steps += s;
    wall += t.wall_seconds;
    if (t.tap == 0 && t.pulse_steps == 0) {  // the preparation of the tap protocol
      prep_steps += s;
      prep_wall += t.wall_seconds;
      ++n_prep;
    } else {
      pulse += static_cast<double>(t.pulse_steps);
      settle += static_cast<double>(t.settle_steps);
      settles.push_back(static_cast<double>(t.settle_steps));
      tap_wall += t.wall_seconds;
      ++n_taps;
    }
  }
  json m;
  m["records"] = taps.size();
  m["taps"] = n_taps;
  m["particle_steps_per_second"] = wall > 0 ? json(job.grains * steps / wall) : json(nullptr);
  if (n_taps > 0) {
    m["pulse_steps_per_tap"] = pulse / n_taps;
    m["settle_steps_per_tap"] = settle / n_taps;
    m["settle_steps_median"] = median(settles);
    m["steps_per_tap"] = (pulse + settle) / n_taps;
    m["wall_seconds_per_tap"] = tap_wall / n_taps;
  } else {
    for (const char* k : {"pulse_steps_per_tap", "settle_steps_per_tap", "settle_steps_median", "steps_per_tap",
                          "wall_seconds_per_tap"})
      m[k] = nullptr;
  }
  m["preparation_steps"] = n_prep > 0 ? json(prep_steps / n_prep) : json(nullptr);
  m["wall_seconds_preparation"] = n_prep > 0 ? json(prep_wall / n_prep) : json(nullptr);
  // Measured over predicted: 1 is a perfect prediction.
  json ratio = json::object();
  if (prediction.is_object())
    for (const char* k : {"steps_per_tap", "wall_seconds_per_tap", "preparation_steps", "wall_seconds_preparation",
                          "particle_steps_per_second"}) {
      const json& a = m[k];
      const json b = prediction.value(k, json(nullptr));
      ratio[k] = a.is_number() && b.is_number() && b.get<double>() > 0 ? json(a.get<double>() / b.get<double>())
                                                                       : json(nullptr);
    }
  m["versus_prediction"] = ratio;
  return m;
}

RestitutionCheck integrated_restitution(const engine::Scene& scene) {
  engine::Scene sc = scene;
  sc.effects = {"contact"};
  sc.floor.type = engine::FloorType::none;
  sc.floor.positions.clear();
  sc.initial.reset();
  sc.observe = {};
  sc.grains.count = 2;
  const double d = sc.grains.diameter;
  sc.box.side = 20 * d;
  sc.box.max_height = std::max(sc.box.max_height, 40 * d);
  const engine::Model md = engine::derive_model(sc);
  // The speed the law states e at (linear: any; the one whose overlap peaks near 1e-3 d).
  const double speed = md.impact_speed;
  const double c = 10 * d;
  engine::Simulation sim(sc, {}, {{c - 0.5 * d, c, c}, {c + 0.5 * d, c, c}},
                         {{0.5 * speed, 0, 0}, {-0.5 * speed, 0, 0}});
  RestitutionCheck r;
  r.scene = scene.contact.restitution;
  r.impact_speed = speed;
  r.integrated = kNaN;
  // The contact lasts t_c = dt / dt_fraction steps; allow ten times that.
  const int limit = static_cast<int>(std::ceil(10.0 / sc.integrator.dt_fraction)) + 100;
  for (int k = 1; k <= limit; ++k) {
    sim.step();
    const auto& s = sim.state();
    if (s.x[1].x - s.x[0].x >= d) {
      r.contact_steps = k;
      r.integrated = (s.v[1].x - s.v[0].x) / speed;
      break;
    }
  }
  return r;
}

json accuracy_json(const engine::Scene& scene, const std::vector<engine::TapRecord>& taps) {
  const engine::Model md = engine::derive_model(scene);
  const RestitutionCheck e = integrated_restitution(scene);
  json a;
  a["dt"] = md.dt;
  a["collision_time"] = md.collision_time;
  a["dt_over_collision_time"] = md.dt / md.collision_time;
  a["restitution"] = {{"scene", e.scene},
                      {"integrated", finite_or_null(e.integrated)},
                      {"error", finite_or_null(e.integrated - e.scene)},
                      {"relative_error", finite_or_null((e.integrated - e.scene) / e.scene)},
                      {"impact_speed", e.impact_speed},
                      {"contact_steps", e.contact_steps},
                      {"against_frozen_analytic", md.restitution_frozen}};
  const engine::TapRecord* worst = nullptr;
  for (const auto& t : taps)
    if (!worst || t.max_overlap > worst->max_overlap) worst = &t;
  a["max_overlap"] = worst ? json(worst->max_overlap) : json(nullptr);
  a["max_overlap_at"] = worst ? json{{"realization", worst->realization}, {"tap", worst->tap}} : json(nullptr);
  return a;
}

}  // namespace taplab::server
