// The effect registry: one table, keyed by the name a scene's "effects" list uses. Each row holds
// the effect's object, which switches on its part of the step, and says what the effect needs
// from the simulation (so an absent effect costs nothing), which other effects it requires, and
// the scene parameters it reads (JSON pointer, unit, default, meaning); api/ validates against it
// and the service lists it at /v1/effects. The simulation builds the step from the objects of the
// effects the scene lists (plan_step) and of no others.
#pragma once

#include <memory>
#include <span>
#include <string_view>

namespace taplab::engine {

struct Scene;

struct Needs {
  bool neighbors = false;       // pair contacts: cell list + Verlet list
  bool rotation = false;        // integrate angular velocities
  bool shear_history = false;   // per-contact tangential spring
  bool local_fraction = false;  // Phi_l around each grain (fluid drag)
  Needs& operator|=(const Needs& o) {
    neighbors |= o.neighbors; rotation |= o.rotation;
    shear_history |= o.shear_history; local_fraction |= o.local_fraction;
    return *this;
  }
};

struct ParamInfo {
  const char* pointer;  // JSON pointer in the scene, e.g. "/contact/restitution"
  const char* unit;     // CGS unit or "1"
  const char* default_text;  // default value as written in a scene
  const char* meaning;
};

// What the step computes, as the listed effects switch it on. The step is one compiled loop per
// combination of these switches (simulation.cpp): an absent effect costs nothing, and a present
// one no indirect call per grain.
struct StepPlan {
  bool gravity = false;   // m g on the mobile grains (Model::g; 0 without)
  bool contact = false;   // pair contacts between grains, and with the floor
  bool friction = false;  // tangential springs with history, torques, rotation
  bool drag = false;      // -A (v - V_f), A from the local fraction
  Needs needs;            // what the simulation builds for them
};

// One physical ingredient a scene can list.
class Effect {
 public:
  virtual ~Effect() = default;
  // Switches on this effect's part of the step for `scene`, and adjusts what it needs (the row's
  // `needs`, already added to the plan). Called in the registry's order, so an effect that
  // requires another sees that one's switches already set.
  virtual void enable(const Scene& scene, StepPlan& plan) const = 0;
};

struct EffectInfo {
  const char* name;      // as in the scene's "effects" list
  const char* summary;
  const char* requires_effect;  // another effect this one needs, or nullptr
  std::span<const ParamInfo> params;
  Needs needs;  // what the simulation must build when this effect is present
  const Effect* effect;  // its object
};

// The step of the effects the scene lists, in the registry's order (unknown names are api/'s to
// reject: they switch nothing on).
StepPlan plan_step(const Scene& scene);

std::span<const EffectInfo> effect_registry();
const EffectInfo* find_effect(std::string_view name);  // nullptr when unknown

}  // namespace taplab::engine
