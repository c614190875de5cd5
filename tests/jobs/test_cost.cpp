// The cost model's rough preparation estimate, against the physics it stands on: a dry pour falls
// freely, a sediment sinks at the hindered settling speed m g / A of its column.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <string>

#include "api/scene_json.hpp"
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

TEST(CostModel, ATapSettlesAsEarlierTapsOfTheSameHeightAndDrivingDidOrSinksBackAtVStar) {
  store::SqliteStore st(":memory:");
  const Throughput rate{1e7, 1, "calibration", "test"};
  engine::Scene small;
  small.grains.count = 400;
  small.box.side = 5.0;
  small.protocol.fluid_velocity = 0.4;
  // Nothing to go by: the pulse, then the lifted pack sinks back at V* = m g / A(0.58).
  const double a = 1000.0 * std::pow(1 - 0.58, -3.65);
  const double v_star = 981.0 / a;
  const double sink = (0.4 - v_star) * 0.03 / v_star;
  const auto rough = predict_cost(small, st, rate, 1, 0);
  ASSERT_EQ(rough["settle_basis"]["kind"], "rough");
  const double dt = engine::derive_model(small).dt;
  EXPECT_EQ(rough["settle_steps"].get<std::int64_t>(), std::llround((sink + 0.3) / dt));
  engine::Scene faster = small;
  faster.protocol.fluid_velocity = 0.8;
  // Twice the velocity lifts the pack (V - V*) tau_0 higher: it takes that much longer to sink.
  const double longer = predict_cost(faster, st, rate, 1, 0)["settle_steps"].get<double>() -
                        rough["settle_steps"].get<double>();
  EXPECT_NEAR(longer * dt, 0.4 * 0.03 / v_star, 2 * dt);
  // Below V* nothing is lifted: the pulse and the quiet time.
  engine::Scene still = small;
  still.protocol.fluid_velocity = 0.5 * v_star;
  EXPECT_EQ(predict_cost(still, st, rate, 1, 0)["settle_steps"].get<std::int64_t>(), std::llround((0.03 + 0.3) / dt));

  // A finished job of the small pack: its taps settled in 0.25 s.
  const std::string text = R"({"grains": {"count": 400}, "box": {"side": 5.0},
                              "protocol": {"fluid_velocity": 0.4, "taps": 3}})";
  const engine::Scene stored = api::parse_scene(text);
  const std::int64_t job = st.create_job({text, api::scene_to_json(stored).dump(), 1, 1, 3, 400, std::nullopt, std::nullopt});
  st.mark_running(job);
  std::vector<engine::Vec3> x(400, engine::Vec3{1, 1, 1});
  for (int n = 0; n <= 3; ++n) {
    engine::TapRecord rec;
    rec.tap = n;
    rec.settle_time = n == 0 ? 5.0 : 0.25;
    st.append_tap(job, rec, x);
  }
  st.finish_job(job, "done", std::nullopt);
  // The same height at four times the grains settles as it did, in seconds.
  engine::Scene big = small;
  big.grains.count = 1600;
  big.box.side = 10.0;
  const auto from_small = predict_cost(big, st, rate, 1, 0);
  EXPECT_EQ(from_small["settle_basis"]["kind"], "history");
  EXPECT_EQ(from_small["settle_steps"].get<std::int64_t>(), std::llround(0.25 / dt));
  // Another fluid velocity, or another height, does not.
  EXPECT_EQ(predict_cost(faster, st, rate, 1, 0)["settle_basis"]["kind"], "rough");
  engine::Scene taller = small;
  taller.grains.count = 800;
  EXPECT_EQ(predict_cost(taller, st, rate, 1, 0)["settle_basis"]["kind"], "rough");
}

}  // namespace
}  // namespace taplab::server
