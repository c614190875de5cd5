// The effect objects: every registry row has one, each switches on its own part of the step and
// no other, and the simulation builds what the listed effects switch on and nothing else.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "engine/effects.hpp"
#include "engine/scene.hpp"
#include "engine/simulation.hpp"
#include "tests/engine/helpers.hpp"

using namespace taplab;

namespace {

engine::StepPlan plan_of(std::vector<std::string> effects) {
  engine::Scene sc;
  sc.effects = std::move(effects);
  return engine::plan_step(sc);
}

TEST(Effects, EveryRowHasItsObject) {
  for (const auto& e : engine::effect_registry()) EXPECT_NE(e.effect, nullptr) << e.name;
}

TEST(Effects, EachSwitchesOnItsOwnPartOfTheStep) {
  const engine::StepPlan none = plan_of({});
  EXPECT_FALSE(none.gravity || none.contact || none.friction || none.drag);
  EXPECT_FALSE(none.needs.neighbors || none.needs.rotation || none.needs.shear_history ||
               none.needs.local_fraction);

  const engine::StepPlan g = plan_of({"gravity"});
  EXPECT_TRUE(g.gravity);
  EXPECT_FALSE(g.contact || g.friction || g.drag || g.needs.neighbors);

  const engine::StepPlan c = plan_of({"contact"});
  EXPECT_TRUE(c.contact && c.needs.neighbors);
  EXPECT_FALSE(c.gravity || c.friction || c.drag || c.needs.rotation || c.needs.shear_history);

  const engine::StepPlan cf = plan_of({"friction", "contact"});  // the list's order is not the plan's
  EXPECT_TRUE(cf.contact && cf.friction && cf.needs.rotation && cf.needs.shear_history);

  const engine::StepPlan d = plan_of({"fluid_drag"});
  EXPECT_TRUE(d.drag && d.needs.local_fraction);
  EXPECT_FALSE(d.gravity || d.contact || d.needs.neighbors);
}

TEST(Effects, WhatAnEffectCannotDoIsNotSwitchedOn) {
  // Friction lives on the contacts: without them it switches nothing on (api/ refuses the scene).
  const engine::StepPlan f = plan_of({"friction"});
  EXPECT_FALSE(f.friction || f.needs.rotation || f.needs.shear_history);
  // A constant drag (local_fraction "none") needs no local fraction.
  engine::Scene sc;
  sc.effects = {"fluid_drag"};
  sc.fluid.local_fraction = engine::LocalFraction::none;
  const engine::StepPlan d = engine::plan_step(sc);
  EXPECT_TRUE(d.drag);
  EXPECT_FALSE(d.needs.local_fraction);
}

TEST(Effects, TheSimulationBuildsWhatTheListedEffectsSwitchOn) {
  engine::Scene sc = test::bare_scene({"contact"});
  sc.grains.count = 2;
  const engine::Simulation bare(sc, {}, {{1, 1, 1}, {3, 1, 1}});
  EXPECT_EQ(bare.model().g, 0.0);  // no gravity listed: none felt
  EXPECT_TRUE(bare.state().w.empty());  // no friction: no rotation stored
  EXPECT_FALSE(bare.needs().local_fraction);
  sc.effects = {"gravity", "contact", "friction", "fluid_drag"};
  const engine::Simulation full(sc, {}, {{1, 1, 1}, {3, 1, 1}});
  EXPECT_EQ(full.model().g, sc.gravity.acceleration);
  EXPECT_EQ(full.state().w.size(), 2u);
  EXPECT_TRUE(full.needs().local_fraction && full.needs().shear_history);
}

}  // namespace
