// One realization's protocol, record by record, as the workers and `taplab run` both run it: the
// preparation (tap 0) and taps 1..N of a tap protocol, or the one record of a "run" protocol.
// Each record comes back with what the store keeps beside it: the mobile positions after it, the
// scene's observables due at that tap (server/jobs/observe.hpp), and the steps it took. Where
// the records go, when to checkpoint and when to stop is the caller's.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "engine/protocol.hpp"
#include "engine/records.hpp"
#include "engine/scene.hpp"
#include "engine/vec3.hpp"
#include "store/records.hpp"

namespace taplab::server {

struct TapResult {
  engine::TapRecord record;
  std::vector<engine::Vec3> mobile;                 // unwrapped mobile positions after it
  std::vector<store::ObservableInput> observables;  // the scene's observables due at this tap
  std::vector<std::string> observable_errors;       // "name: why" for each one that threw
  std::int64_t steps = 0;                           // integration steps it took
};

class TapRunner {
 public:
  // A fresh realization: the next record is the preparation (or the run).
  TapRunner(const engine::Scene& scene, engine::Realization& real);
  // A realization restored from the checkpoint taken after tap `last_tap`, with the mobile
  // positions stored after that tap and after the one before it (either may be empty when not
  // stored; the observables that need them then say so).
  TapRunner(const engine::Scene& scene, engine::Realization& real, int last_tap,
            std::vector<engine::Vec3> after_last, std::vector<engine::Vec3> before_last);

  bool done() const;  // every record of the protocol is out
  int next_tap() const { return next_; }
  // Runs the next record (preparation, tap or run) and returns it. Throws engine::Cancelled when
  // the realization's cancel check says so, and whatever the engine throws.
  TapResult next();

 private:
  const engine::Scene& scene_;
  engine::Realization& real_;
  bool tap_protocol_;
  int last_;  // the last record: the protocol's taps, or 0 for a run
  int next_;
  std::int64_t steps_before_;
  // Mobile positions after the last two records: displacements need tap n-1, cos alpha n-2.
  std::vector<engine::Vec3> previous_, before_previous_;
};

}  // namespace taplab::server
