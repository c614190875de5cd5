// Fluid drag integrated exactly over a step (PHYSICS.md §3, §6).
#include <gtest/gtest.h>

#include <cmath>

#include "engine/geometry.hpp"
#include "engine/protocol.hpp"
#include "engine/random.hpp"
#include "engine/simulation.hpp"
#include "tests/engine/helpers.hpp"

using namespace taplab;
using engine::Vec3;

namespace {

// One grain in a uniform upward flow, drag with constant A = gamma (local_fraction none).
struct DragRun {
  double lambda_dt;  // A dt / m
  bool gravity;
};

void check_relaxation(const DragRun& run) {
  engine::Scene sc = test::bare_scene(run.gravity ? std::vector<std::string>{"gravity", "fluid_drag"}
                                                  : std::vector<std::string>{"fluid_drag"});
  sc.fluid.local_fraction = engine::LocalFraction::none;
  sc.grains.count = 1;
  const engine::Model md0 = engine::derive_model(sc);
  const double A = run.lambda_dt * md0.mass / md0.dt;
  sc.fluid.gamma = A;
  const double V = 0.7, v0 = -3.0;
  engine::Simulation sim(sc, {}, {{10, 10, 500}}, {{0.4, 0, v0}});
  sim.set_fluid_velocity(V);
  const engine::Model& md = sim.model();
  const double lambda = A / md.mass;
  const double terminal = V - (run.gravity ? md.mass * md.g / A : 0.0);
  const double z0 = 500;
  // Long enough that the grain reaches the terminal velocity to round-off: lambda t = 40 at small
  // stiffness, 5e4 at huge.
  const int steps = run.lambda_dt < 1 ? 40000 : 50;
  for (int k = 1; k <= steps; ++k) {
    sim.step();
    const double t = sim.state().time;
    // v(t) = u + (v0 - u) e^{-lambda t}; z(t) = z0 + u t + (v0 - u)(1 - e^{-lambda t})/lambda.
    const double decay = std::exp(-lambda * t);
    const double v_exact = terminal + (v0 - terminal) * decay;
    const double z_exact = z0 + terminal * t - (v0 - terminal) * std::expm1(-lambda * t) / lambda;
    const double vx_exact = 0.4 * decay;
    ASSERT_NEAR(sim.state().v[0].z, v_exact, 1e-12 * (std::abs(v0) + std::abs(V) + 1))
        << "step " << k << " A dt/m = " << run.lambda_dt;
    ASSERT_NEAR(sim.state().v[0].x, vx_exact, 1e-13);
    ASSERT_NEAR(sim.state().x[0].z, z_exact, 1e-11 * z0) << "step " << k;
  }
  EXPECT_NEAR(sim.state().v[0].z, terminal, 1e-12 * (std::abs(V) + 1));
  EXPECT_NEAR(sim.state().v[0].x, 0.0, 1e-13);
}

}  // namespace

TEST(Drag, RelaxesExactlyToFlowAtSmallAndHugeStiffness) {
  check_relaxation({1e-3, false});
  check_relaxation({1e3, false});
}

TEST(Drag, WithGravityReachesFlowMinusSettlingVelocity) {
  check_relaxation({1e-3, true});
  check_relaxation({1e3, true});
}

TEST(Drag, LocalFractionSetsTheCoefficient) {
  // A grain alone in its cube: Phi_l = (pi/6) d^3 / (3 d)^3 exactly.
  engine::Scene sc = test::bare_scene({"fluid_drag"});
  sc.grains.count = 1;
  engine::Simulation sim(sc, {}, {{10, 10, 10}});
  const double phi = (M_PI / 6) / 27.0;
  ASSERT_EQ(sim.local_fractions().size(), 1u);
  EXPECT_NEAR(sim.local_fractions()[0], phi, 1e-14);
  EXPECT_NEAR(sim.drag_coefficients()[0], sc.fluid.gamma * std::pow(1 - phi, -3.65), 1e-9);
}

TEST(Drag, StiffDragPackStaysFiniteAndSettles) {
  // gamma = 3e7 g/s: A dt/m >= 1e3 inside the pack (the paper's gamma read literally, 1e5 g/s,
  // already gives ~10). An explicit update of the drag explodes here; the exact one stays
  // finite and the pack stays at rest.
  engine::Scene sc = test::small_pack(60, 4.0, 0.002, 0.5);
  sc.fluid.gamma = 3e7;
  engine::Realization r(sc, 0);
  r.prepare();
  const auto& sim = r.simulation();
  double max_lambda_dt = 0;
  for (double a : sim.drag_coefficients()) max_lambda_dt = std::max(max_lambda_dt, a / sim.model().mass * sim.model().dt);
  EXPECT_GE(max_lambda_dt, 1e3);
  const auto rec = r.tap(1);
  EXPECT_TRUE(std::isfinite(rec.phi));
  EXPECT_LT(rec.kinetic_energy, sc.protocol.rest_energy);
  EXPECT_LT(rec.max_overlap, 0.01);
}

TEST(Drag, LocalFractionsMatchABruteForceSumAcrossPeriodicImages) {
  // Each pair is computed once and counted for both grains; check against summing every grain
  // and every periodic image for every grain, in a box small enough for several images to count.
  for (double side : {3.0, 7.0}) {
    engine::Scene sc = test::bare_scene({"fluid_drag"});
    sc.box.side = side;
    sc.floor.type = engine::FloorType::rough;
    engine::Random rng(5);
    std::vector<Vec3> x, floor;
    for (int k = 0; k < 40; ++k) x.push_back({rng.uniform(0, side), rng.uniform(0, side), rng.uniform(1, 5)});
    for (int k = 0; k < 8; ++k) floor.push_back({rng.uniform(0, side), rng.uniform(0, side), 0.5});
    sc.grains.count = static_cast<int>(x.size());
    for (auto method : {engine::LocalFraction::exact, engine::LocalFraction::centres}) {
      sc.fluid.local_fraction = method;
      engine::Simulation sim(sc, floor, x);
      std::vector<Vec3> all = x;
      all.insert(all.end(), floor.begin(), floor.end());
      const double half = 1.5, r = 0.5, cube = 27.0;
      for (std::size_t i = 0; i < x.size(); ++i) {
        double v = 0;
        for (const auto& g : all)
          for (int kx = -3; kx <= 3; ++kx)
            for (int ky = -3; ky <= 3; ++ky) {
              const Vec3 c{g.x + kx * side - x[i].x, g.y + ky * side - x[i].y, g.z - x[i].z};
              if (method == engine::LocalFraction::exact)
                v += engine::sphere_box_volume(c, r, {-half, -half, -half}, {half, half, half});
              else if (std::abs(c.x) < half && std::abs(c.y) < half && std::abs(c.z) < half)
                v += M_PI / 6;
            }
        EXPECT_NEAR(sim.local_fractions()[i], v / cube, 1e-13) << "side " << side << " grain " << i;
      }
    }
  }
}

// fluid.refresh_distance: Phi_l is taken anew at exactly the steps where some grain has moved
// farther than the distance since it was last taken (checked step by step from the outside: a
// refresh shows as new local fractions, none as the very same bits), and a run of many steps,
// on one thread or two, gives the bits of the same steps taken one at a time.
TEST(Drag, RefreshDistanceRefreshesWhenAGrainHasMovedThatFar) {
  test::StirredPack pack = test::stirred_pack(300, 11);
  pack.scene.fluid.refresh_steps = 1'000'000;  // only the distance decides
  pack.scene.fluid.refresh_distance = 2e-3;    // [d]
  const double reach = pack.scene.fluid.refresh_distance * pack.scene.grains.diameter;
  engine::Simulation sim(pack.scene, pack.floor, pack.x, pack.v, pack.w);
  sim.set_fluid_velocity(1.0);
  const auto mobile = [](const engine::State& s) {
    return std::vector<Vec3>(s.x.begin(), s.x.begin() + s.n_mobile);
  };
  const auto fractions = [&] {
    const auto f = sim.local_fractions();
    return std::vector<double>(f.begin(), f.end());
  };
  std::vector<Vec3> taken_at = mobile(sim.state());
  std::vector<double> phi = fractions();
  const std::int64_t refreshes_at_start = sim.local_fraction_refreshes();
  int refreshes = 0, quiet = 0;
  for (int step = 1; step <= 400; ++step) {
    sim.step();
    const std::vector<Vec3> x = mobile(sim.state());
    bool far = false;
    for (std::size_t i = 0; i < x.size(); ++i) far |= engine::norm2(x[i] - taken_at[i]) > reach * reach;
    const std::vector<double> now = fractions();
    const bool refreshed = now != phi;
    ASSERT_EQ(refreshed, far) << "step " << step;
    if (refreshed) {
      ++refreshes;
      taken_at = x;
      phi = now;
    } else {
      ++quiet;
    }
  }
  EXPECT_GT(refreshes, 5);
  EXPECT_GT(quiet, 5);
  EXPECT_EQ(sim.local_fraction_refreshes() - refreshes_at_start, refreshes);

  for (int threads : {1, 2}) {
    engine::Simulation many(pack.scene, pack.floor, pack.x, pack.v, pack.w);
    many.set_fluid_velocity(1.0);
    many.set_threads(threads);
    many.run(400);
    EXPECT_EQ(test::state_hash(many.state()), test::state_hash(sim.state())) << threads << " threads";
    const auto f = many.local_fractions();
    EXPECT_EQ(std::vector<double>(f.begin(), f.end()), phi) << threads << " threads";
  }
}
