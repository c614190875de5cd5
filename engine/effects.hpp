// The effect registry: one table, keyed by the name a scene's "effects" list uses. Each entry says
// what the effect needs from the simulation (so an absent effect costs nothing), which other
// effects it requires, and the scene parameters it reads (JSON pointer, unit, default, meaning);
// api/ validates against it and the service lists it at /v1/effects.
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

struct EffectInfo {
  const char* name;      // as in the scene's "effects" list
  const char* summary;
  const char* requires_effect;  // another effect this one needs, or nullptr
  std::span<const ParamInfo> params;
  Needs needs;  // what the simulation must build when this effect is present
};

// The union of the needs of the listed effects (unknown names are ignored: api/ rejects them).
template <class Names>
Needs needs_of(const Names& effect_names);

std::span<const EffectInfo> effect_registry();
const EffectInfo* find_effect(std::string_view name);  // nullptr when unknown

template <class Names>
Needs needs_of(const Names& effect_names) {
  Needs need{};
  for (const auto& name : effect_names)
    if (const EffectInfo* e = find_effect(name)) need |= e->needs;
  return need;
}

}  // namespace taplab::engine
