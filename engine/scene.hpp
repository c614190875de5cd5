// Scene: everything a tap job needs, in absolute CGS units (cm, g, s, dyn).
// Default member values are the paper's model (PHYSICS.md §1-4); api/ fills these structs from
// JSON and validates them, the engine reads them. No JSON here.
#pragma once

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
};

enum class LocalFraction { exact, centres, none };

struct FluidSpec {
  double gamma = 1000.0;      // [g/s] prefactor of A = gamma (1 - Phi_l)^(-exponent); see SCENE.md
  double exponent = 3.65;     // Wen-Yu / Di Felice voidage exponent
  double local_cube = 3.0;    // side of the cube for Phi_l, in units of d
  LocalFraction local_fraction = LocalFraction::exact;
  double max_local_fraction = 0.74;  // cap on Phi_l so that A stays finite
  int refresh_steps = 100;           // Phi_l (and A) recomputed every this many steps
};

struct GravitySpec {
  double acceleration = 981.0;  // g [cm/s^2], along -z
};

enum class ProtocolType { tap, run };
enum class RestCriterion { energy, strict };

struct ProtocolSpec {
  ProtocolType type = ProtocolType::tap;
  int taps = 300;
  double pulse_duration = 0.03;  // tau_0 [s]
  double fluid_velocity = 0.2;   // V [cm/s] during a pulse (tap) or throughout (run)
  double duration = 0.0;         // [s] total time, protocol "run" only
  // Rest (PHYSICS.md §4). Energies in units of m g d.
  double rest_energy = 1e-5;            // translational kinetic energy per grain
  bool rest_includes_rotation = false;  // count rotational kinetic energy too
  RestCriterion rest_criterion = RestCriterion::energy;
  double rest_speed = 1e-3;   // strict: largest grain speed, in units of sqrt(g d)
  double rest_force = 0.1;    // strict: largest |contact + gravity force| per grain, units of m g
  double min_settle_time = 0.0;   // [s] after the pulse before rest is checked
  double max_settle_time = 10.0;  // [s] a tap not at rest by then fails the job
  int rest_check_interval = 10;   // steps between rest checks
  // Preparation (tap protocol without `initial`): pour dry from a loose random column.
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

struct InitialSpec {
  std::vector<Vec3> positions;            // mobile grains' centres [cm]
  std::vector<Vec3> velocities;           // [cm/s]; empty = zero
  std::vector<Vec3> angular_velocities;   // [1/s]; empty = zero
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

  bool has_effect(const std::string& name) const;
};

}  // namespace taplab::engine
