// Scene: everything a tap job needs, in absolute CGS units (cm, g, s, dyn).
// Default member values are the paper's model (PHYSICS.md §1-4); api/ fills these structs from
// JSON and validates them, the engine reads them. No JSON here.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "engine/vec3.hpp"

namespace taplab::engine {

struct GrainsSpec {
  int count = 1600;       // mobile grains
  double diameter = 1.0;  // d [cm]
  double mass = 1.0;      // m [g]; moment of inertia I = m d^2 / 10
};

struct BoxSpec {
  double side = 10.0;           // L [cm], periodic in x and y
  double max_height = 1000.0;   // [cm] a grain above this stops the job (escaped)
};

enum class FloorType { rough, flat, none };

struct FloorSpec {
  FloorType type = FloorType::rough;
  // Frozen grains' centres [cm]; when empty and type == rough, a random jammed monolayer at
  // z = d/2 is generated from the seed (PHYSICS.md §1).
  std::vector<Vec3> positions;
};

struct ContactSpec {
  double normal_stiffness = 1.962e8;  // k_n [dyn/cm] = 2e5 m g / d (Silbert et al. 2001)
  double restitution = 0.8;           // e between two mobile grains, in (0, 1]
  double friction = 0.5;              // mu, Coulomb coefficient
  double tangential_ratio = 2.0 / 7;  // k_t / k_n
  double tangential_damping = 0.0;    // gamma_t / gamma_n (Silbert: 0)
  std::string law = "linear";         // a name in the contact-law registry (engine/contact/laws.hpp)
};

enum class LocalFraction { exact, centres, none };

struct FluidSpec {
  double gamma = 1000.0;      // [g/s] prefactor of A = gamma (1 - Phi_l)^(-exponent); see SCENE.md
  double exponent = 3.65;     // Wen-Yu / Di Felice voidage exponent
  double local_cube = 3.0;    // side of the cube for Phi_l, in units of d
  LocalFraction local_fraction = LocalFraction::exact;
  double max_local_fraction = 0.74;  // cap on Phi_l so that A stays finite
  // Phi_l (and A) are recomputed as soon as a grain has moved refresh_distance [d] since the last
  // time (0: never for that reason), and after refresh_steps steps at the latest (docs/ACCURACY.md).
  int refresh_steps = 10000;
  double refresh_distance = 1e-3;
};

struct GravitySpec {
  double acceleration = 981.0;  // g [cm/s^2], along -z
};

enum class ProtocolType { tap, run };
enum class RestCriterion { energy, strict, jammed };

// How the tap protocol builds its pack (without `initial`): the loose random column poured dry
// (gravity and contacts only), or released into the fluid at rest and settled under the drag.
enum class Preparation { dry_pour, sediment };

struct ProtocolSpec {
  ProtocolType type = ProtocolType::tap;
  int taps = 300;
  double pulse_duration = 0.03;  // tau_0 [s]
  double fluid_velocity = 0.2;   // V [cm/s] during a pulse (tap) or throughout (run)
  double duration = 0.0;         // [s] total time, protocol "run" only
  // Rest (PHYSICS.md §4). Energies in units of m g d.
  double rest_energy = 1e-5;            // translational kinetic energy per grain
  bool rest_includes_rotation = false;  // count rotational kinetic energy too
  RestCriterion rest_criterion = RestCriterion::jammed;  // docs/ACCURACY.md, "Settling"
  double rest_speed = 1e-3;   // strict: largest grain speed, in units of sqrt(g d)
  double rest_force = 0.1;    // strict: largest |contact + gravity force| per grain, units of m g
  // jammed: the strict bounds, except that a grain above the force bound with fewer than
  // rest_rattler_contacts contacts (a rattler rolling into place) is excused from it, as long as
  // no more than rest_max_rattlers of the grains are excused (docs/SCENE.md).
  int rest_rattler_contacts = 3;
  double rest_max_rattlers = 0.01;
  // jammed: a rattler is also excused from the speed bound while it is slower than this, in units
  // of sqrt(g d) (0: not excused; otherwise > rest_speed). A rattler falling free through the
  // fluid at rest moves at V* = m g / A, above the default rest_speed for the paper's drag.
  double rest_rattler_speed = 0.0;
  double min_settle_time = 0.0;   // [s] after the pulse before rest is checked
  double max_settle_time = 10.0;  // [s] a tap not at rest by then fails the job
  int rest_check_interval = 10;   // steps between rest checks
  // Sleeping grains while a pack settles (docs/SCENE.md; Simulation::SleepParams): a grain
  // slower than sleep_speed, with |contact + gravity force| below sleep_force, for sleep_time in
  // a row, is held still and skipped until its force has moved more than wake_force. Off when
  // sleep_speed is 0; never during a pulse.
  double sleep_speed = 0.0;   // units of sqrt(g d); 0: no sleeping
  double sleep_force = 0.05;  // units of m g
  double sleep_time = 0.005;  // [s]
  double wake_force = 0.02;   // units of m g
  // Preparation (tap protocol without `initial`): from a loose random column, poured dry or
  // sedimented through the fluid at rest.
  Preparation preparation = Preparation::dry_pour;
  double prepare_fraction = 0.25;     // volume fraction of the loose column
  double prepare_max_time = 20.0;     // [s] preparation not at rest by then fails the job
};

struct IntegratorSpec {
  double dt_fraction = 0.02;  // dt = dt_fraction * t_c (two mobile grains)
  double skin = 0.1;          // Verlet skin, in units of d
};

struct MeasureSpec {
  double slab_bottom = 2.0;  // slab starts this many d above the top of the floor
  double slab_top = 2.0;     // and ends this many d below the top of the pack
};

// A pack an earlier job stored: realization r of the new job starts from realization r of job
// `job` after tap `tap` -- its grains' positions (at rest: no velocities, no tangential springs)
// and its frozen floor. The service fills them in before the engine sees the scene
// (server/jobs/stored_pack.hpp); the engine refuses a scene where it has not.
struct StoredPack {
  int job = 0;  // >= 1
  int tap = 0;
};

struct InitialSpec {
  std::optional<StoredPack> from;         // instead of the three lists below
  std::vector<Vec3> positions;            // mobile grains' centres [cm]
  std::vector<Vec3> velocities;           // [cm/s]; empty = zero
  std::vector<Vec3> angular_velocities;   // [1/s]; empty = zero
};

// ---- Observables computed by the service after a tap (docs/SCENE.md, `observe`; PHYSICS.md §5).
// Each one present in ObserveSpec is computed; absent ones are not. Units: lengths in d unless
// said otherwise (forces.slab is in cm), volumes in d^3, compressions in m g.

// The taps an observable is computed after (0 is the prepared pack).
struct TapSchedule {
  enum class Kind { list, all, every, last };
  Kind kind = Kind::all;
  std::vector<int> list;  // Kind::list: these taps, in the order given (no duplicates)
  int every = 1;          // Kind::every: the taps n = 0, K, 2K, ... (n % K == 0), K >= 1

  static TapSchedule all_taps() { return {}; }
  static TapSchedule every_k(int k) { return {Kind::every, {}, k}; }
  static TapSchedule last_tap() { return {Kind::last, {}, 1}; }
  static TapSchedule taps(std::vector<int> t) { return {Kind::list, std::move(t), 1}; }

  // Whether tap `tap` is selected, for a protocol of `last` taps (protocol.taps).
  bool includes(int tap, int last) const;
  friend bool operator==(const TapSchedule&, const TapSchedule&) = default;
};

// P(v) of the bulk grains' Voronoi cells, its collapse and k-Gamma k.
struct VoronoiObserve {
  TapSchedule taps = TapSchedule::every_k(10);
  int bins = 80;
  std::array<double, 2> range{0.6, 1.4};  // [d^3] histogram range of v
  friend bool operator==(const VoronoiObserve&, const VoronoiObserve&) = default;
};

// g(r) of the bulk grains.
struct GrObserve {
  TapSchedule taps = TapSchedule::every_k(50);
  double r_max = 5.0;  // [d]; r_max d <= box.side / 2
  int bins = 100;
  friend bool operator==(const GrObserve&, const GrObserve&) = default;
};

// P(f/<f>) of the normal contact forces with contact points in a slab; compression per grain.
struct ForcesObserve {
  TapSchedule taps = TapSchedule::every_k(10);
  std::optional<std::array<double, 2>> slab;  // [cm] z_lo < z < z_hi; empty = the bulk slab
  int bins = 30;
  std::array<double, 2> range{0.0, 6.0};      // [<f>] histogram range of f/<f>
  friend bool operator==(const ForcesObserve&, const ForcesObserve&) = default;
};

// Per-tap displacements from the previous tap: P(dz), P(dh), alpha_2, cos alpha.
struct DisplacementsObserve {
  TapSchedule taps = TapSchedule::all_taps();
  int bins = 100;
  double max = 0.05;  // [d] P(dz) on [-max, max], P(dh) on [0, max]
  friend bool operator==(const DisplacementsObserve&, const DisplacementsObserve&) = default;
};

// xi_p: clustering of the grains that moved most in the last tap.
struct HeterogeneityObserve {
  TapSchedule taps = TapSchedule::every_k(10);
  std::vector<double> fractions{0.01, 0.02, 0.05, 0.1};  // p, each in (0, 1]
  double cutoff = 1.2;                                    // [d]; cutoff d <= box.side / 2
  friend bool operator==(const HeterogeneityObserve&, const HeterogeneityObserve&) = default;
};

// <|Delta|> against V_F and C, <C> against v, per grain of the bulk.
struct CorrelationsObserve {
  TapSchedule taps = TapSchedule::every_k(10);
  int bins = 20;
  std::array<double, 2> volume_range{0.6, 1.2};       // [d^3] bins of v (V_F: minus pi/6)
  std::array<double, 2> compression_range{0.0, 60.0}; // [m g] bins of C
  friend bool operator==(const CorrelationsObserve&, const CorrelationsObserve&) = default;
};

// Mean square displacement from tap waiting_taps on (from the stored positions, on request).
struct MsdObserve {
  int waiting_taps = 100;  // t_w [taps], < protocol.taps
  friend bool operator==(const MsdObserve&, const MsdObserve&) = default;
};

// Trajectories of chosen grains over the taps (from the stored positions, on request).
struct TrajectoriesObserve {
  std::vector<int> grains{0};  // indices of mobile grains
  friend bool operator==(const TrajectoriesObserve&, const TrajectoriesObserve&) = default;
};

struct ObserveSpec {
  std::optional<VoronoiObserve> voronoi;
  std::optional<GrObserve> gr;
  std::optional<ForcesObserve> forces;
  std::optional<DisplacementsObserve> displacements;
  std::optional<HeterogeneityObserve> heterogeneity;
  std::optional<CorrelationsObserve> correlations;
  std::optional<MsdObserve> msd;
  std::optional<TrajectoriesObserve> trajectories;

  bool empty() const {
    return !voronoi && !gr && !forces && !displacements && !heterogeneity && !correlations &&
           !msd && !trajectories;
  }
  friend bool operator==(const ObserveSpec&, const ObserveSpec&) = default;
};

struct Scene {
  std::uint64_t seed = 1;
  int realizations = 1;
  GrainsSpec grains;
  BoxSpec box;
  FloorSpec floor;
  std::vector<std::string> effects{"gravity", "contact", "friction", "fluid_drag"};
  ContactSpec contact;
  FluidSpec fluid;
  GravitySpec gravity;
  ProtocolSpec protocol;
  IntegratorSpec integrator;
  MeasureSpec measure;
  std::optional<InitialSpec> initial;
  ObserveSpec observe;  // empty: nothing beyond the per-tap record

  bool has_effect(const std::string& name) const;
};

}  // namespace taplab::engine
