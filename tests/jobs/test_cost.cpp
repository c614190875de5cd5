// The cost model's rough preparation estimate, against the physics it stands on: a dry pour falls
// freely, a sediment sinks at the hindered settling speed m g / A of its column.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <string>

#include "engine/scene.hpp"
#include "engine/simulation.hpp"
#include "server/jobs/cost.hpp"
#include "store/sqlite/sqlite_store.hpp"

namespace taplab::server {
namespace {

TEST(CostModel, ASedimentIsPredictedToSinkAtTheHinderedSettlingSpeed) {
  store::SqliteStore st(":memory:");  // nothing to go by: the rough estimates
  const Throughput rate{1e7, 1, "calibration", "test"};
  engine::Scene dry;
  dry.grains.count = 400;
  dry.box.side = 5.0;
  dry.protocol.prepare_fraction = 0.45;
  engine::Scene wet = dry;
  wet.protocol.preparation = engine::Preparation::sediment;
  const auto dry_cost = predict_cost(dry, st, rate, 1, 0);
  const auto wet_cost = predict_cost(wet, st, rate, 1, 0);
  ASSERT_EQ(wet_cost["preparation_basis"]["kind"], "rough");
  EXPECT_NE(wet_cost["preparation_basis"]["detail"].get<std::string>().find("hindered settling"),
            std::string::npos);
  // The column sinks from its height to the sediment's (Phi 0.556) at m g / (gamma (1 - 0.45)^-3.65).
  const double v = std::numbers::pi / 6;
  const double drop = 400 * v / (0.45 * 25) - 400 * v / (0.556 * 25);
  const double speed = 1.0 * 981.0 / (1000.0 * std::pow(0.55, -3.65));
  const double t = 2 * drop / speed + 0.4;  // jammed rest: the strict quiet time
  const double dt = engine::derive_model(wet).dt;
  EXPECT_EQ(wet_cost["preparation_steps"].get<std::int64_t>(), std::llround(t / dt));
  // About a minute simulated, as measured (63 s for this column, docs/ACCURACY.md): a hundred
  // times the dry pour of the same column.
  EXPECT_GT(t, 50.0);
  EXPECT_LT(t, 80.0);
  EXPECT_GT(wet_cost["preparation_steps"].get<double>(), 50 * dry_cost["preparation_steps"].get<double>());
}

}  // namespace
}  // namespace taplab::server
