// The DEM engine: state, effects and the integrator. A Simulation advances one pack of mobile
// grains on a frozen floor; protocols (protocol.hpp) drive it through pulses and settling.
#pragma once

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/checkpoint.hpp"
#include "engine/contact/laws.hpp"
#include "engine/contact_kernel.hpp"
#include "engine/effects.hpp"
#include "engine/neighbors.hpp"
#include "engine/scene.hpp"
#include "engine/thread_team.hpp"
#include "engine/vec3.hpp"

namespace taplab::engine {

// A job cannot go on: non-finite state, a grain out of the domain, a tap that never settles.
struct SimulationError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Constants derived once from a scene.
struct Model {
  double radius = 0, diameter = 0, mass = 0, inertia = 0;
  std::size_t law = 0;  // the contact law's index in the registry (contact/laws.hpp)
  double kn = 0, kt = 0, gamma_n = 0, gamma_t = 0, mu = 0;
  double collision_time = 0;  // t_c between two mobile grains at impact_speed [s]
  double impact_speed = 0;    // [cm/s] the impact speed the law states e and t_c at
  double dt = 0;              // [s]
  double g = 0;               // [cm/s^2] (0 without the gravity effect)
  double g_unit = 0;          // g from the scene even without the gravity effect: energy unit m g d
  double side = 0;            // L [cm]
  double skin = 0;            // [cm]
  double cutoff = 0;          // d + skin [cm]
  double restitution_frozen = 0;  // e against a frozen grain or the flat floor
  double lift_threshold = 0;      // V* = m g / A at the prepared pack's mean A [cm/s]; 0 if no drag
  ElasticLaw elastic() const { return {law, kn, kt, diameter}; }
};
// Throws std::invalid_argument for a contact law the registry does not have.
Model derive_model(const Scene& scene);

// Hot state, one array per property. Mobile grains are [0, n_mobile), frozen floor grains
// [n_mobile, n). Positions of mobile grains are unwrapped in x and y (the periodic images are
// taken in the pair loop), so displacements and MSD read them directly.
struct State {
  int n_mobile = 0;
  std::vector<Vec3> x;      // all grains
  std::vector<Vec3> v, w;   // mobile: velocity [cm/s], angular velocity [1/s]
  std::vector<Vec3> f, t;   // mobile: force from contacts and gravity [dyn], torque [dyn cm]
  std::vector<Vec3> wall_shear;  // mobile: tangential spring against the flat floor
  double time = 0;          // [s]
  int n() const { return static_cast<int>(x.size()); }
};

// Bulk volume fraction in a horizontal slab, exact sphere-slab volumes (PHYSICS.md §4).
struct PhiResult {
  double phi = 0, slab_lo = 0, slab_hi = 0;
};

class Simulation {
 public:
  // `floor`: frozen grains' centres; `x`, `v`, `w`: the mobile grains (v, w may be empty = 0).
  Simulation(const Scene& scene, std::vector<Vec3> floor, std::vector<Vec3> x,
             std::vector<Vec3> v = {}, std::vector<Vec3> w = {});
  ~Simulation();

  // Fluid velocity along z [cm/s]; drag (if the scene has it) acts at all times, relative to it.
  // A new value wakes every sleeping grain.
  void set_fluid_velocity(double v);
  double fluid_velocity() const { return fluid_velocity_; }
  // Switches drag off or back on (the dry pour of the preparation runs without fluid).
  void set_drag_enabled(bool on);

  void step() { run(1); }
  void run(std::int64_t steps);

  // Threads that share each step (default 1). The results are the same bits for any count: work
  // is split by index ranges and every sum is formed by one thread in a fixed order.
  void set_threads(int threads);
  int threads() const;
  // How the team splits a step (diagnostics and tests): each phase's cuts of the mobile grains
  // in the engine's numbering (member m has [cut[m], cut[m + 1])), pair pass then grain pass.
  // The cuts follow the members' measured speeds as the run goes.
  std::pair<std::vector<int>, std::vector<int>> thread_cuts() const;
  // Sets the members' fractions of each phase's work (threads() entries each, positive; they
  // are normalised), from which the measured speeds then move on. Changes no bit of any result.
  // Throws std::invalid_argument for a wrong count or a weight that is not positive and finite.
  void set_thread_weights(std::span<const double> pair_pass, std::span<const double> grain_pass);

  // Rebuilds the neighbour list and refreshes Phi_l now; done at the start of every tap so that a
  // tap's result depends only on the state it starts from (checkpoints resume bit for bit).
  void restart_bookkeeping();

  // The shear springs of the current neighbour list with non-zero shear, ordered by (i, j)
  // (empty without shear history). A pair listed under several periodic images (a box narrower
  // than two cutoffs) appears once, with the shear of its first entry: the one a rebuild carries.
  std::vector<Spring> springs() const;
  // Resumes from a checkpointed tap boundary, for a Simulation just constructed from the
  // checkpoint's floor, x, v and w: sets the clock, the flat-floor springs and the pair springs,
  // then restarts the bookkeeping as a tap does. The springs are placed by (i, j) in a list built
  // fresh from the positions (every entry of the pair); throws std::runtime_error on a size
  // mismatch or a spring whose pair is not listed.
  void restore(double time, std::int64_t steps, std::span<const Vec3> wall_shear,
               std::span<const Spring> springs);

  const Model& model() const { return model_; }
  const Needs& needs() const { return needs_; }
  // The state in the caller's numbering of the grains (the order the constructor was given). A
  // copy made when asked for after the state changed; a reference to it stays valid but is only
  // brought up to date by the next call.
  const State& state() const;
  double time() const { return s_.time; }  // [s], without copying the state
  // Sets the velocity of mobile grain i (the caller's numbering) [cm/s]; wakes every grain.
  void set_velocity(int i, const Vec3& v);

  // Sleeping grains (docs/SCENE.md, protocol.sleep_speed): a grain whose speed (and the speed of
  // its rim, |w| r) has stayed below `speed` and whose |contact + gravity force| has stayed below
  // `force` for `steps` steps in a row is put to sleep: its velocities are set to zero and it is
  // no longer integrated. It wakes when its force has moved more than `wake` from the force it
  // fell asleep with (a moving grain pressing on it, or the load above it changing). A grain
  // whose listed partners are all asleep (floor grains always are) is quiet: its pairs and its
  // sums no longer change, and the pair and grain passes skip every aligned group of 8 grains
  // that is quiet (after one step computed so, so that every skipped result is a result with
  // all of its grains at rest). Every decision is the grain's own, from its state: the same bits
  // for any number of threads. speed 0 switches sleeping off and wakes every grain; so do a new
  // tap's bookkeeping (restart_bookkeeping) and set_velocity.
  struct SleepParams {
    double speed = 0;        // [cm/s]; 0: no sleeping
    double force = 0;        // [dyn]
    double wake = 0;         // [dyn]
    std::int64_t steps = 1;  // >= 1
  };
  void set_sleep(const SleepParams& p);
  void wake_all();
  int sleeping_grains() const;  // now
  // Since construction: the sum over steps of the grains asleep, and of the grains whose pairs
  // and sums the step skipped (quiet groups): the work saved is skipped / (steps n_mobile).
  std::int64_t sleeping_grain_steps() const { return sleeping_grain_steps_; }
  std::int64_t skipped_grain_steps() const { return skipped_grain_steps_; }
  std::int64_t steps() const { return steps_; }
  // How many times Phi_l and A have been computed (the constructor's, every tap's start and the
  // refreshes of fluid.refresh_distance / refresh_steps).
  std::int64_t local_fraction_refreshes() const { return refreshes_; }
  // The wall time those refreshes took [s] (the team's, timed by its first member).
  double local_fraction_seconds() const { return refresh_seconds_; }
  std::int64_t neighbor_builds() const { return nlist_.builds; }
  // The neighbour lists in the engine's own numbering: engine index k is the caller's grain
  // grain_order()[k] (mobile grains; floor grains keep their numbers).
  const NeighborList& neighbors() const { return nlist_; }
  std::span<const int> grain_order() const { return order_; }

  // Per grain, in units of m g d; translational and rotational.
  double kinetic_energy_per_grain() const;
  double rotational_energy_per_grain() const;
  double max_speed() const;              // [cm/s]
  double max_unbalanced_force() const;   // largest |contact + gravity force| [dyn]
  // The mobile grains whose |contact + gravity force| is at least `bound` [dyn] (fast_grains:
  // whose speed is at least `bound` [cm/s]), largest first: the caller's number, the magnitude
  // [dyn or cm/s], and how many grains (or the flat floor) touch the grain. A grain with fewer
  // than three contacts is not held: a rattler rolling into place, which strong drag can make
  // take seconds.
  struct Held {
    int grain;
    double value;
    int contacts;
  };
  // With more than `count_contacts_up_to` such grains, their contacts are not counted (-1): the
  // pass over the pair lists is skipped when the caller has no use for it.
  std::vector<Held> unbalanced_grains(
      double bound, std::size_t count_contacts_up_to = static_cast<std::size_t>(-1)) const;
  std::vector<Held> fast_grains(
      double bound, std::size_t count_contacts_up_to = static_cast<std::size_t>(-1)) const;
  // How many grains (or the flat floor) touch each mobile grain, in the caller's numbering.
  std::vector<int> contact_counts() const;
  double mean_vertical_velocity() const; // [cm/s]
  double total_energy() const;           // kinetic + rotational + gravity + springs [erg]
  Vec3 total_momentum() const;

  // Largest overlap / d seen since the last reset.
  double max_overlap() const { return max_overlap_ / model_.diameter; }
  void reset_max_overlap() { max_overlap_ = 0; }

  // Drag coefficients A_i [g/s] and local fractions Phi_l as last refreshed (empty without drag),
  // in the caller's numbering.
  std::span<const double> drag_coefficients() const;
  std::span<const double> local_fractions() const;
  double mean_drag_coefficient() const;

  double floor_top() const;  // [cm] height of the top of the floor
  double pack_top() const;   // [cm] highest top of a mobile grain
  PhiResult bulk_phi() const;

  // Throws SimulationError naming the first grain with a non-finite value or out of the domain.
  void check_sane(const std::string& context) const;

 private:
  // The mobile grains whose |of[i]| is at least `bound` (unbalanced_grains, fast_grains).
  std::vector<Held> grains_at_least(const std::vector<Vec3>& of, double bound,
                                    std::size_t count_contacts_up_to) const;
  // What the pair pass does with the springs: none without friction; advanced by the step, or
  // only read (re-evaluating a given state). The law is a template parameter of the passes.
  Springs springs(bool advance_springs) const;
  std::vector<int> engine_contact_counts() const;  // contact_counts() in the engine's numbering
  void compute_forces(bool advance_springs);  // single-threaded, outside a step
  void rebuild_neighbors();
  // The team's shares. Each phase of a step cuts the mobile grains (in the engine's order: slabs
  // of the pack) into one contiguous range per member: in the pair pass member m computes the
  // pairs owned by its grains (the entries whose i they are), in the grain pass it sums and
  // integrates its grains. The ranges stay put step after step, so a grain's state and its pairs'
  // results stay in the cache of one core; only the pairs that reach across a cut are read by the
  // neighbouring member. Each phase's cuts split an estimate of the phase's work per grain by
  // the members' weights, and the weights follow the members' measured speeds (a member on a
  // core that the host gives less time gets less work; see ThreadTeam::rebalance). Which member
  // computes a grain or a pair changes no bit: every result depends on the state alone.
  struct Split {
    std::vector<double> prefix;  // estimated work of grains [0, i), i = 0 .. n_mobile
    std::vector<double> weight;  // member m's fraction of the work (they sum to 1)
    std::vector<int> cut;        // member m's grains [cut[m], cut[m + 1])
  };
  static constexpr int kGrainChunk = 128;  // the grain pass runs the next half-step per chunk
  // The weights are rebalanced every kBalanceWindow steps, by at most kBalanceStep of the work;
  // cuts fall on 8-grain boundaries, so no cache line of x, v, f is written by two members.
  static constexpr int kBalanceWindow = 32, kCutAlign = 8;
  static constexpr double kBalanceStep = 0.02;
  void plan_shares();  // the estimates and cuts for the present lists and team
  // With `skip`, the groups marked kSkip are left out (their results are kept from before).
  template <class Law, Springs kSprings> void pair_range(int g0, int g1, double& max_overlap, bool skip = false);
  // Sleeping: the quiet groups among grains [g0, g1) (8-aligned) found anew from who is asleep.
  // A group quiet now and at the last search is marked kSkip, one quiet only now kQuiet (it is
  // computed once more, at rest). Adds the grains asleep, in kSkip groups and in kQuiet groups.
  static constexpr std::uint8_t kAwake = 0, kQuiet = 1, kSkip = 2;
  static constexpr int kGroup = kCutAlign;  // a group never straddles two members
  void find_quiet(int g0, int g1, int& asleep, int& skipped, int& newly);
  // f(a, b) for each maximal run [a, b) of grains in [g0, g1) outside kSkip groups.
  template <class F> void for_each_unskipped(int g0, int g1, F&& f) const {
    for (int a = g0; a < g1;) {
      while (a < g1 && group_[static_cast<std::size_t>(a / kGroup)] == kSkip)
        a = std::min(g1, (a / kGroup + 1) * kGroup);
      int b = a;
      while (b < g1 && group_[static_cast<std::size_t>(b / kGroup)] != kSkip)
        b = std::min(g1, (b / kGroup + 1) * kGroup);
      if (b > a) f(a, b);
      a = b;
    }
  }
  // Renumbers the mobile grains along space from their positions alone (z layers of one
  // diameter, then rows, then cells; ties by the caller's number), so that the neighbours of a
  // grain sit near it in memory, and rebuilds the lists with the springs `user_springs` (the
  // caller's numbering, as springs() gives them). Throws std::runtime_error ("restore: ...") if a
  // spring's pair is not listed; the lists then carry `fallback` instead.
  void reorder_and_rebuild(std::span<const Spring> user_springs, std::span<const Spring> fallback);
  void place_springs(std::span<const Spring> user_springs);
  void invalidate_views() const;
  // The pair pass's results, per entry of a list: force and torque on i (the overlaps are not
  // kept: only their maximum is).
  struct PairForces {
    std::vector<double> fx, fy, fz, tx, ty, tz;
    std::vector<std::uint8_t> touch;  // 1: the pair touches; 0: its results are all +0.0
    void resize(std::size_t n, bool torque) {
      for (auto* a : {&fx, &fy, &fz}) a->resize(n);
      touch.resize(n);
      if (torque) for (auto* a : {&tx, &ty, &tz}) a->resize(n);
    }
  };
  template <class Law, Springs kSprings, bool kFrozen>
  void pair_pass(PairList& pl, const ContactParams& p, PairForces& out, int k0, int k1,
                 double& max_overlap);
  // `changed`: set when a grain fell asleep or woke (sleeping on, kIntegrate only).
  template <class Law, Springs kSprings, bool kFlat, bool kIntegrate, bool kDrag, bool kRotation>
  void grain_pass(int g0, int g1, double& max_overlap, bool& changed);
  template <class Law, Springs kSprings, bool kIntegrate, bool kDrag, bool kRotation>
  void grain_pass(int g0, int g1, double& max_overlap, bool& changed);
  // Returns whether one of the grains moved more than half the skin since the list was built;
  // sets `moved` if one moved more than fluid.refresh_distance since Phi_l was refreshed.
  template <bool kDrag, bool kRotation> bool integrate_first_half(int g0, int g1, bool& moved);
  template <bool kDrag, bool kRotation> void run_steps(std::int64_t steps);
  template <class Law, Springs kSprings, bool kDrag, bool kRotation> void run_steps(std::int64_t steps);
  void barrier();
  void barrier_if(int members);  // a team barrier when `members` share the work
  void refresh_drag();
  void refresh_drag(int member, int members, int g0, int g1);  // member m: rows [g0, g1)
  void update_drag_coefficients(int g0, int g1);
  // Whether Phi_l is also refreshed by motion (fluid.refresh_distance), so positions are watched.
  bool refreshes_by_motion() const {
    return scene_.fluid.refresh_distance > 0.0 && needs_.local_fraction;
  }

  Scene scene_;
  Model model_;
  Needs needs_;
  bool gravity_ = false, contact_ = false, friction_ = false, drag_ = false, drag_on_ = false;
  State s_;
  NeighborList nlist_;
  CellGrid fluid_grid_;
  double fluid_velocity_ = 0;
  double max_overlap_ = 0;
  std::int64_t steps_ = 0;
  std::int64_t steps_since_refresh_ = 0;
  std::int64_t refreshes_ = 0;
  double refresh_seconds_ = 0;
  double floor_min_z_ = 0;
  // Drag: A_i and the exact-integration coefficients per grain, refreshed with Phi_l.
  std::vector<double> phi_local_, drag_a_;
  std::vector<Vec3> x_at_refresh_;  // the positions Phi_l was last taken at (refresh_distance > 0)
  std::vector<double> c_decay_, c_x_v_, c_x_f_, c_x_flow_, c_v_f0_, c_v_f1_, c_v_flow_;
  // Phi_l's work space: per member, the (j, volume) pairs of its rows; per grain, its row's sum.
  struct FluidPair {
    int j;
    double volume;
  };
  std::vector<std::vector<FluidPair>> fluid_rows_;
  struct FluidCandidates {  // a row's: grain j, the centre of (its image) relative to i, volume
    std::vector<int> j;
    std::vector<Vec3> c;
    std::vector<double> volume;
  };
  std::vector<FluidCandidates> fluid_near_;  // per member
  std::vector<double> fluid_row_sum_;
  // The contact law's constants for mobile-mobile (m_eff = m/2) and mobile-frozen (m_eff = m)
  // pairs, and the pair pass's per-pair results (indexed like the lists' entries).
  ContactParams contact_mobile_, contact_frozen_;
  PairForces pair_m_, pair_f_;
  // Threads sharing each step (none: one thread), and their per-step exchanges.
  std::unique_ptr<ThreadTeam> team_;
  Split pair_split_, grain_split_;
  struct alignas(64) MemberSlot {  // a cache line each: written by one member, read by all
    bool stale = false;  // a grain of this member moved more than half the skin
    bool moved = false;  // ... more than fluid.refresh_distance since Phi_l was refreshed
    bool slept = false;  // a grain of this member fell asleep or woke
    int asleep = 0, skipped = 0, newly = 0;  // its grains' counts at the last find_quiet
    double pair_busy = 0, grain_busy = 0;  // [s] this member's busy time in each phase, so far
  };
  std::vector<MemberSlot> member_;
  // Sleeping grains (engine numbering): the parameters, who is asleep, the steps each has been
  // calm, the force it fell asleep with, and per group of kGroup grains kAwake/kQuiet/kSkip.
  SleepParams sleep_;
  std::vector<std::uint8_t> asleep_, group_;
  std::vector<std::int64_t> calm_steps_;
  std::vector<Vec3> sleep_force_;
  bool sleep_pending_ = false;  // the groups must be found anew before the next pair pass
  int asleep_count_ = 0, skipped_count_ = 0;
  std::int64_t sleeping_grain_steps_ = 0, skipped_grain_steps_ = 0;
  std::vector<double> member_max_overlap_;
  // The engine's numbering of the mobile grains: engine index k is the caller's grain order_[k],
  // and the caller's grain u is engine index rank_[u]. The state in the caller's numbering is
  // copied out on demand (state(), local_fractions(), drag_coefficients()).
  std::vector<int> order_, rank_;
  mutable std::mutex view_mu_;
  mutable State view_;
  mutable std::vector<double> view_phi_, view_drag_;
  mutable bool view_fresh_ = false, view_drag_fresh_ = false;
};

}  // namespace taplab::engine
