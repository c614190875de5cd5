#include "engine/effects.hpp"

#include <array>

#include "engine/scene.hpp"

namespace taplab::engine {
namespace {

constexpr ParamInfo kGravityParams[] = {
    {"/gravity/acceleration", "cm/s^2", "981.0", "gravitational acceleration g, along -z"},
};

constexpr ParamInfo kContactParams[] = {
    {"/contact/law", "-", "\"linear\"",
     "contact law by name (docs/SCENE.md): \"linear\" is the spring-dashpot of Silbert et al., "
     "\"hertz\" Hertz-Mindlin (gran/hertz/history)"},
    {"/contact/normal_stiffness", "dyn/cm", "1.962e8", "normal spring k_n (2e5 m g/d)"},
    {"/contact/restitution", "1", "0.8",
     "normal restitution e between two mobile grains; sets the damping gamma_n"},
};

constexpr ParamInfo kFrictionParams[] = {
    {"/contact/friction", "1", "0.5", "Coulomb coefficient mu"},
    {"/contact/tangential_ratio", "1", "0.2857142857", "k_t / k_n"},
    {"/contact/tangential_damping", "1", "0.0", "gamma_t / gamma_n"},
};

constexpr ParamInfo kFluidParams[] = {
    {"/fluid/gamma", "g/s", "1000.0", "drag prefactor: A = gamma (1 - Phi_l)^(-exponent)"},
    {"/fluid/exponent", "1", "3.65", "voidage exponent (Wen-Yu / Di Felice)"},
    {"/fluid/local_cube", "d", "3.0", "side of the cube around a grain in which Phi_l is taken"},
    {"/fluid/local_fraction", "-", "\"exact\"",
     "Phi_l method: exact sphere-cube volumes, centres counted, or none (A = gamma)"},
    {"/fluid/max_local_fraction", "1", "0.74", "cap on Phi_l so that A stays finite"},
    {"/fluid/refresh_distance", "d", "0.001",
     "Phi_l and A are recomputed as soon as a grain has moved this far since the last time (0: off)"},
    {"/fluid/refresh_steps", "steps", "10000",
     "Phi_l and A are recomputed after this many steps at the latest (see refresh_distance)"},
    {"/protocol/fluid_velocity", "cm/s", "0.2", "fluid velocity V during a pulse"},
};

// The objects. Each switches on its part of the step; the requirements between them (friction
// on contact) are checked by api/ at submission, and a scene built in code that breaks one gets
// the effect switched off rather than a step the engine cannot take.
class Gravity final : public Effect {
 public:
  void enable(const Scene&, StepPlan& plan) const override { plan.gravity = true; }
};
class Contact final : public Effect {
 public:
  void enable(const Scene&, StepPlan& plan) const override { plan.contact = true; }
};
class Friction final : public Effect {
 public:
  void enable(const Scene&, StepPlan& plan) const override {
    plan.friction = plan.contact;  // tangential springs live on the contacts
    if (!plan.friction) plan.needs.rotation = plan.needs.shear_history = false;
  }
};
class FluidDrag final : public Effect {
 public:
  void enable(const Scene& scene, StepPlan& plan) const override {
    plan.drag = true;
    // With "none" A is the constant gamma: no Phi_l to compute.
    if (scene.fluid.local_fraction == LocalFraction::none) plan.needs.local_fraction = false;
  }
};
const Gravity kGravity;
const Contact kContact;
const Friction kFriction;
const FluidDrag kFluidDrag;

constexpr std::array kRegistry = {
    EffectInfo{"gravity", "uniform gravity on the mobile grains", nullptr, kGravityParams, Needs{},
               &kGravity},
    EffectInfo{"contact",
               "normal contact between grains and with the floor by the law contact.law names: "
               "linear spring-dashpot (Silbert et al. 2001, model L) or Hertz",
               nullptr, kContactParams, Needs{.neighbors = true}, &kContact},
    EffectInfo{"friction",
               "tangential spring with shear history and Coulomb cap; grains rotate",
               "contact", kFrictionParams,
               Needs{.neighbors = true, .rotation = true, .shear_history = true}, &kFriction},
    EffectInfo{"fluid_drag",
               "drag -A(v - V_f) from a vertical flow, A set by the local packing fraction; "
               "integrated exactly over each step",
               nullptr, kFluidParams, Needs{.local_fraction = true}, &kFluidDrag},
};

}  // namespace

std::span<const EffectInfo> effect_registry() { return kRegistry; }

StepPlan plan_step(const Scene& scene) {
  StepPlan plan;
  for (const EffectInfo& e : kRegistry)
    if (scene.has_effect(e.name)) {
      plan.needs |= e.needs;
      e.effect->enable(scene, plan);
    }
  return plan;
}

const EffectInfo* find_effect(std::string_view name) {
  for (const auto& e : kRegistry)
    if (name == e.name) return &e;
  return nullptr;
}

}  // namespace taplab::engine
