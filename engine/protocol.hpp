// Protocols drive a Simulation: the preparation (a dry pour from a loose random column, settled
// to rest), the tap (a fluid pulse, then settling to rest), and a plain run for a duration.
#pragma once

#include <functional>
#include <memory>
#include <span>
#include <vector>

#include "engine/checkpoint.hpp"
#include "engine/random.hpp"
#include "engine/records.hpp"
#include "engine/scene.hpp"
#include "engine/simulation.hpp"

namespace taplab::engine {

// Thrown from inside a protocol loop when the caller's cancellation check says stop.
struct Cancelled : std::runtime_error {
  Cancelled() : std::runtime_error("cancelled") {}
};

// A frozen random monolayer at z = d/2 (PHYSICS.md §1): random sequential addition, then every
// hole a grain could pass through is filled, so that no point of the plane z = d/2 is farther
// than d (to 1e-3 d) from a floor centre. Non-overlapping to the same tolerance.
std::vector<Vec3> make_rough_floor(double side, double diameter, Random& rng);

// The largest distance from any point of the floor plane to its nearest floor centre, evaluated
// at every Voronoi vertex (where the maximum lies). A grain of diameter d can pass the floor only
// where this exceeds d.
double largest_floor_gap(std::span<const Vec3> floor, double side, double diameter);

// Non-overlapping random positions at volume fraction `fraction` in a column above `z0`.
std::vector<Vec3> make_loose_column(int count, double side, double diameter, double z0,
                                    double fraction, Random& rng);

// A dense random pack on `floor` without any dynamics: `count` centres at random, at volume
// fraction `fraction`, between z = d and the height that gives it, then every overlapping pair
// (mobile-mobile, or mobile-floor with the floor grain fixed) pushed apart along its line of
// centres, sweep after sweep, until no two grains overlap by more than `tolerance` d; centres
// stay at z >= d and the top is free, so the pack grows a little (to a bulk fraction ~0.60 from
// 0.62). In about 100 sweeps for a few hundred grains: a realistic bed in milliseconds, where a
// pour takes seconds (the cost calibration, tests). Throws std::runtime_error if it does not
// converge in `max_sweeps`.
std::vector<Vec3> make_dense_pack(int count, double side, double diameter, std::span<const Vec3> floor,
                                  Random& rng, double fraction = 0.62, double tolerance = 1e-3,
                                  int max_sweeps = 20000);

class Realization {
 public:
  // Builds the floor and the initial pack of realization `index` (seeded from scene.seed and the
  // index); nothing is integrated yet.
  Realization(const Scene& scene, int index);
  // Resumes realization `c.realization` from a checkpoint taken after tap `c.tap` with the same
  // scene: the floor and the state are the checkpoint's (no floor or loose column is generated),
  // the springs restored. The next call is tap(c.tap + 1). Throws std::runtime_error when the
  // checkpoint does not fit the scene (grain count, floor type, rotation, flat-floor springs).
  Realization(const Scene& scene, const Checkpoint& c);

  // Tap 0: with `initial` positions, the pack as given; otherwise the dry pour settled to rest.
  TapRecord prepare();
  // One tap: the fluid flows at V for the pulse duration, then the pack settles to rest.
  TapRecord tap(int n);
  // Protocol "run": plain integration for protocol.duration at a constant fluid velocity.
  TapRecord run_for_duration();

  // Checked every few steps inside the loops; return true to stop with Cancelled.
  void set_cancel_check(std::function<bool()> cancelled) { cancelled_ = std::move(cancelled); }
  // Called after every rest check while a pack settles (diagnostics: bench/bench_settling.cpp),
  // with the steps since the settling began, whether the pack has started sinking, whether the
  // bulk has stopped sinking since, and whether the check found rest. Reads only.
  using SettleWatch = std::function<void(std::int64_t steps, bool sinking, bool sunk, bool rest)>;
  void set_settle_watch(SettleWatch watch) { settle_watch_ = std::move(watch); }

  int index() const { return index_; }
  const Simulation& simulation() const { return *sim_; }
  Simulation& simulation() { return *sim_; }
  const std::vector<Vec3>& floor() const { return floor_; }
  std::vector<Vec3> mobile_positions() const;  // unwrapped

 private:
  struct SettleResult {
    std::int64_t steps = 0;
    double time = 0;
    std::int64_t sink_steps = -1;  // TapRecord::sink_steps
    int rattlers = 0;              // TapRecord::rattlers
    double sleeping = 0;           // TapRecord::sleeping
    int sleeping_at_rest = 0;      // TapRecord::sleeping_at_rest
    void into(TapRecord& rec) const {  // the record's settle_* fields
      rec.settle_steps = steps;
      rec.settle_time = time;
      rec.sink_steps = sink_steps;
      rec.rattlers = rattlers;
      rec.sleeping = sleeping;
      rec.sleeping_at_rest = sleeping_at_rest;
    }
  };
  SettleResult settle(const std::string& context, double min_time, double max_time,
                      bool sinking_from_start);
  bool at_rest();  // sets rest_excused_
  void poll(const std::string& context);
  TapRecord record(int tap, double wall_seconds) const;

  Scene scene_;
  int index_ = 0;
  std::vector<Vec3> floor_;
  std::unique_ptr<Simulation> sim_;
  std::function<bool()> cancelled_;
  SettleWatch settle_watch_;
  int rest_excused_ = 0;  // grains the last rest check excused from the force bound (jammed)
  double column_fall_time_ = 0;
};

}  // namespace taplab::engine
