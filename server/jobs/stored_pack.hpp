// Scenes that start from a pack an earlier job stored (`initial.from`, docs/SCENE.md): checked
// against the store when they are submitted, and resolved, one realization at a time, when a
// worker starts a realization. A lab prepares its packs once (a sediment takes minutes) and taps
// the same packs at every fluid velocity of a sweep.
#pragma once

#include "engine/scene.hpp"
#include "store/job_store.hpp"

namespace taplab::server {

// Throws api::SceneErrors, each error naming the field, when the scene's initial.from cannot be
// run from what `st` holds: no such job; a job of the run protocol (its state is not at rest);
// other grains (count, diameter), box side or floor type than the stored job's; more realizations
// than it has; the tap not stored for one of the realizations (yet, or beyond its taps); a stored
// grain at or above this scene's box.max_height. Does nothing for a scene without initial.from.
// Reads every needed realization's positions once.
void check_stored_pack(const engine::Scene& scene, const store::JobStore& st);

// The scene realization `realization` runs: initial.from replaced by that realization's stored
// positions (velocities and spins zero) and, on a rough floor, its stored floor as the explicit
// floor.positions. The scene itself when it has no initial.from. Throws std::runtime_error when
// the pack or the floor is not stored.
engine::Scene with_stored_pack(const engine::Scene& scene, const store::JobStore& st, int realization);

}  // namespace taplab::server
