// The observables the service computes (server/jobs/observe.hpp) against configurations whose answers
// are known: simple cubic lattices (Voronoi cells a^3, shells of g(r), equal contact forces),
// uniform shifts (displacements equal, alpha_2 undefined or of a two-point law), a fast layer
// (xi_p counted by hand); the schedule; the storage form; pooling realizations.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "api/scene_json.hpp"
#include "engine/scene.hpp"
#include "engine/simulation.hpp"
#include "observables/diffusion.hpp"
#include "observables/displacements.hpp"
#include "server/jobs/observe.hpp"

namespace taplab::server {
namespace {

using engine::Scene;
using engine::TapSchedule;
using engine::Vec3;
using nlohmann::json;

// n x n x layers simple cubic sites ((i + 1/2) a, (j + 1/2) a, z0 + k a), i fastest.
std::vector<Vec3> lattice(int n, int layers, double a, double z0) {
  std::vector<Vec3> x;
  for (int k = 0; k < layers; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) x.push_back({(i + 0.5) * a, (j + 0.5) * a, z0 + k * a});
  return x;
}

constexpr int kN = 6, kLayers = 8;

// A pack of 6 x 6 x 8 grains of d = 1 cm on a flat floor, spacing a, side 6 a; k_n such that an
// overlap of 0.01 d carries the weight m g of one grain.
Scene lattice_scene(double a) {
  Scene s;
  s.grains.count = kN * kN * kLayers;
  s.box.side = kN * a;
  s.floor.type = engine::FloorType::flat;
  s.contact.normal_stiffness = 981.0 / 0.01;
  s.protocol.taps = 10;
  return s;
}

std::vector<Vec3> shifted(std::vector<Vec3> x, Vec3 by) {
  for (auto& p : x) p += by;
  return x;
}

const json& result(const TapObservables& o, const std::string& name) {
  for (const auto& [n, j] : o.results)
    if (n == name) return j;
  throw std::runtime_error("no result " + name);
}
const std::vector<double>& per_grain(const TapObservables& o, const std::string& name) {
  for (const auto& [n, v] : o.per_grain)
    if (n == name) return v;
  throw std::runtime_error("no per-grain values " + name);
}

// Index of the only non-zero bin, or -1.
int only_bin(const json& counts) {
  int at = -1;
  for (std::size_t k = 0; k < counts.size(); ++k)
    if (counts[k].get<double>() != 0) {
      if (at >= 0) return -2;
      at = static_cast<int>(k);
    }
  return at;
}

// Through text, as the store keeps it and the endpoint reads it.
json through_text(const json& j) { return json::parse(j.dump()); }

// ---- The schedule

TEST(ObserveSchedule, WhichObservablesAtWhichTap) {
  Scene s;
  s.protocol.taps = 20;
  EXPECT_TRUE(observables_due(s, 0).empty());  // nothing asked for
  s.observe.voronoi = engine::VoronoiObserve{TapSchedule::taps({0, 5, 20})};
  s.observe.gr = engine::GrObserve{TapSchedule::every_k(10)};
  s.observe.forces.emplace();
  s.observe.forces->taps = TapSchedule::last_tap();
  s.observe.displacements = engine::DisplacementsObserve{TapSchedule::all_taps()};
  s.observe.heterogeneity = engine::HeterogeneityObserve{TapSchedule::every_k(5)};
  s.observe.correlations = engine::CorrelationsObserve{TapSchedule::taps({5})};
  s.observe.msd.emplace();
  s.observe.trajectories.emplace();
  using V = std::vector<std::string>;
  EXPECT_EQ(observables_due(s, 0), (V{"voronoi", "gr"}));  // no displacement at tap 0
  EXPECT_EQ(observables_due(s, 1), (V{"displacements"}));
  EXPECT_EQ(observables_due(s, 5), (V{"voronoi", "displacements", "heterogeneity", "correlations"}));
  EXPECT_EQ(observables_due(s, 10), (V{"gr", "displacements", "heterogeneity"}));
  EXPECT_EQ(observables_due(s, 20), (V{"voronoi", "gr", "forces", "displacements", "heterogeneity"}));
  EXPECT_TRUE(observables_due(s, 21).empty());
  EXPECT_TRUE(observables_due(s, -1).empty());
  EXPECT_FALSE(needs_previous_positions(s, 0));
  EXPECT_TRUE(needs_previous_positions(s, 1));
  s.observe.displacements.reset();
  EXPECT_FALSE(needs_previous_positions(s, 1));
  EXPECT_TRUE(needs_previous_positions(s, 5));
  // msd and trajectories are never per tap; a run has no observables.
  for (int n = 0; n <= 20; ++n)
    for (const auto& name : observables_due(s, n)) EXPECT_TRUE(name != "msd" && name != "trajectories");
  s.protocol.type = engine::ProtocolType::run;
  EXPECT_TRUE(observables_due(s, 0).empty());
  // Nothing due: nothing computed, no grain touched.
  Scene plain = lattice_scene(1.0);
  EXPECT_TRUE(compute_observables(plain, 3, {}, 0, {}, engine::derive_model(plain)).empty());
}

// ---- The bulk slab is the engine's

TEST(ObserveBulk, SlabIsTheTapRecordsForFlatAndRoughFloors) {
  for (auto floor : {engine::FloorType::flat, engine::FloorType::rough}) {
    Scene s = lattice_scene(0.99);
    s.floor.type = floor;
    s.observe.voronoi.emplace();
    s.observe.voronoi->taps = TapSchedule::all_taps();
    std::vector<Vec3> floor_grains;
    double z0 = 0.495;
    if (floor == engine::FloorType::rough) {
      floor_grains = lattice(kN, 1, 0.99, 0.5);
      z0 = 0.5 + 0.99;
    }
    const std::vector<Vec3> mobile = lattice(kN, kLayers, 0.99, z0);
    engine::Simulation sim(s, floor_grains, mobile);
    const engine::PhiResult phi = sim.bulk_phi();
    const auto& all = sim.state().x;
    const TapObservables o = compute_observables(s, 0, all, sim.state().n_mobile, {}, sim.model());
    const json& v = result(o, "voronoi");
    ASSERT_FALSE(v.contains("error")) << v.dump();
    EXPECT_EQ(v.at("bulk").at("slab")[0].get<double>(), phi.slab_lo);  // same bits
    EXPECT_EQ(v.at("bulk").at("slab")[1].get<double>(), phi.slab_hi);
    EXPECT_EQ(v.at("bulk").at("grains"), 4 * kN * kN);  // four layers inside the slab
  }
}

// ---- voronoi

TEST(ObserveVoronoi, SimpleCubicCellsAreCubes) {
  const double a = 0.99;
  Scene s = lattice_scene(a);
  s.observe.voronoi = engine::VoronoiObserve{TapSchedule::all_taps(), 20, {0.6, 1.4}};
  const std::vector<Vec3> x = lattice(kN, kLayers, a, 0.5 * a);
  const TapObservables o = compute_observables(s, 0, x, static_cast<int>(x.size()), {}, engine::derive_model(s));
  const json v = through_text(result(o, "voronoi"));
  ASSERT_FALSE(v.contains("error")) << v.dump();
  const double a3 = a * a * a;
  EXPECT_EQ(v.at("observable"), "voronoi");
  EXPECT_EQ(v.at("tap"), 0);
  EXPECT_EQ(v.at("parameters"), api::scene_to_json(s).at("observe").at("voronoi"));
  // Walls at z = 0 and d above the highest centre.
  EXPECT_EQ(v.at("domain").at("z_lo").get<double>(), 0.0);
  EXPECT_DOUBLE_EQ(v.at("domain").at("z_hi").get<double>(), 7.5 * a + 1.0);
  EXPECT_NEAR(v.at("volume_check").get<double>(), 1.0, 1e-12);
  // 144 bulk cells of a^3 = 0.970299 d^3: all in bin (0.970299 - 0.6) / 0.04 = 9.
  const json& h = v.at("p_v");
  EXPECT_EQ(h.at("edges").size(), 21u);
  EXPECT_DOUBLE_EQ(h.at("edges")[0].get<double>(), 0.6);
  EXPECT_DOUBLE_EQ(h.at("edges")[20].get<double>(), 1.4);
  EXPECT_EQ(only_bin(h.at("counts")), 9);
  EXPECT_EQ(h.at("counts")[9], 144);
  EXPECT_EQ(h.at("samples"), 144);
  EXPECT_EQ(h.at("below"), 0);
  EXPECT_EQ(h.at("above"), 0);
  EXPECT_NEAR(h.at("density")[9].get<double>(), 1.0 / 0.04, 1e-9);
  EXPECT_EQ(v.at("moments").at("n"), 144);
  EXPECT_NEAR(v.at("mean").get<double>(), a3, 1e-12);
  EXPECT_LT(v.at("sigma").get<double>(), 1e-10);
  EXPECT_NEAR(v.at("min").get<double>(), a3, 1e-12);
  EXPECT_NEAR(v.at("max").get<double>(), a3, 1e-12);
  EXPECT_NEAR(v.at("phi_voronoi").get<double>(), std::numbers::pi / 6 / a3, 1e-12);
  // Per grain: every mobile grain; the bottom layer meets the wall at z = 0 a spacing below the
  // next plane (a^3), the top layer reaches the top wall: a^2 (a/2 + d).
  const auto& pg = per_grain(o, "voronoi");
  ASSERT_EQ(pg.size(), x.size());
  for (std::size_t i = 0; i < x.size(); ++i) {
    const int layer = static_cast<int>(i) / (kN * kN);
    const double want = layer == kLayers - 1 ? a * a * (0.5 * a + 1.0) : a3;
    EXPECT_NEAR(pg[i], want, 1e-12) << "grain " << i;
  }
  // A range that misses every cell counts them apart.
  s.observe.voronoi->range = {1.0, 1.4};
  const json w = result(compute_observables(s, 0, x, static_cast<int>(x.size()), {}, engine::derive_model(s)), "voronoi");
  EXPECT_EQ(w.at("p_v").at("samples"), 0);
  EXPECT_EQ(w.at("p_v").at("below"), 144);
}

// ---- gr

TEST(ObserveGr, NearestShellOfASimpleCubicSlab) {
  const double a = 0.99;
  Scene s = lattice_scene(a);
  s.observe.gr = engine::GrObserve{TapSchedule::all_taps(), 2.5, 10};
  const std::vector<Vec3> x = lattice(kN, kLayers, a, 0.5 * a);
  const json g = through_text(
      result(compute_observables(s, 0, x, static_cast<int>(x.size()), {}, engine::derive_model(s)), "gr"));
  ASSERT_FALSE(g.contains("error")) << g.dump();
  ASSERT_EQ(g.at("edges").size(), 11u);
  EXPECT_DOUBLE_EQ(g.at("edges")[10].get<double>(), 2.5);
  EXPECT_DOUBLE_EQ(g.at("r")[0].get<double>(), 0.125);
  // Bin [0.75, 1): the 6 neighbours at a of each bulk grain that lie in the slab (layers 2..5):
  // 5 for the two outer layers, 6 for the two inner ones.
  for (int k = 0; k < 3; ++k) EXPECT_EQ(g.at("pairs")[k], 0) << k;
  EXPECT_EQ(g.at("pairs")[3], 36 * (5 + 6 + 6 + 5));
  EXPECT_EQ(g.at("bulk").at("grains"), 144);
  EXPECT_EQ(g.at("partners"), 144);
  const double slab = 7.5 * a + 0.5 - 2.0 - 2.0;
  EXPECT_NEAR(g.at("slab_volume").get<double>(), kN * a * kN * a * slab, 1e-9);
  EXPECT_NEAR(g.at("density").get<double>(), 144 / (kN * a * kN * a * slab), 1e-12);
  for (int k = 0; k < 10; ++k)
    EXPECT_NEAR(g.at("g")[k].get<double>(), g.at("pairs")[k].get<double>() / g.at("ideal")[k].get<double>(), 1e-12);
  // A pack too thin for a slab: empty, defined edges, undefined g.
  Scene thin = s;
  thin.measure.slab_bottom = 5;
  thin.measure.slab_top = 5;
  const json e = result(compute_observables(thin, 0, x, static_cast<int>(x.size()), {}, engine::derive_model(thin)), "gr");
  ASSERT_FALSE(e.contains("error")) << e.dump();
  EXPECT_EQ(e.at("bulk").at("grains"), 0);
  EXPECT_EQ(e.at("edges")[10].get<double>(), 2.5);
  EXPECT_TRUE(e.at("g")[3].is_null());
}

// ---- forces

TEST(ObserveForces, EqualOverlapsGiveEqualForcesAndSixContactsPerGrain) {
  const double a = 0.99;  // every neighbour pair overlaps by 0.01 d: f = k_n 0.01 d = m g
  Scene s = lattice_scene(a);
  s.observe.forces = engine::ForcesObserve{TapSchedule::all_taps(), std::nullopt, 25, {0.0, 6.0}};
  const std::vector<Vec3> x = lattice(kN, kLayers, a, 0.5 * a);
  const TapObservables o = compute_observables(s, 0, x, static_cast<int>(x.size()), {}, engine::derive_model(s));
  const json f = through_text(result(o, "forces"));
  ASSERT_FALSE(f.contains("error")) << f.dump();
  // Every neighbour pair: 2 per grain in each layer, 1 per grain between layers.
  EXPECT_EQ(f.at("contacts"), 2 * 36 * kLayers + 36 * (kLayers - 1));
  // Contact points strictly inside the bulk slab (2, 5.925): 4 layers of horizontal contacts and
  // the 3 planes of vertical ones at 2.97, 3.96, 4.95.
  EXPECT_EQ(f.at("p_f").at("samples"), 4 * 72 + 3 * 36);
  EXPECT_EQ(only_bin(f.at("p_f").at("counts")), 4);  // f/<f> = 1 in [0.96, 1.2)
  EXPECT_NEAR(f.at("mean_force").get<double>(), 1.0, 1e-9);
  EXPECT_NEAR(f.at("mean_force_dyn").get<double>(), 981.0, 1e-6);
  EXPECT_EQ(f.at("weight_dyn").get<double>(), 981.0);
  EXPECT_DOUBLE_EQ(f.at("coordination").get<double>(), 6.0);
  // Compression: 6 m g inside, 5 m g in the end layers (the flat floor is not a grain contact).
  const auto& c = per_grain(o, "forces");
  ASSERT_EQ(c.size(), x.size());
  for (std::size_t i = 0; i < x.size(); ++i) {
    const int layer = static_cast<int>(i) / (kN * kN);
    EXPECT_NEAR(c[i], layer == 0 || layer == kLayers - 1 ? 5.0 : 6.0, 1e-9) << "grain " << i;
  }
  // A slab above the pack holds no contact: nothing counted, <f> undefined.
  s.observe.forces->slab = std::array<double, 2>{8.0, 10.0};
  const json none = through_text(result(compute_observables(s, 0, x, static_cast<int>(x.size()), {}, engine::derive_model(s)), "forces"));
  EXPECT_EQ(none.at("p_f").at("samples"), 0);
  EXPECT_TRUE(none.at("mean_force").is_null());
  EXPECT_EQ(none.at("slab"), json::array({8.0, 10.0}));
}

// ---- displacements

TEST(ObserveDisplacements, UniformShiftHasNoVerticalKurtosisAndATwoPointHorizontalOne) {
  // Spacing 1 and dyadic shifts: every difference is exact.
  Scene s = lattice_scene(1.0);
  s.observe.displacements = engine::DisplacementsObserve{TapSchedule::all_taps(), 50, 0.05};
  const Vec3 shift{1.0 / 64, 0.0, -1.0 / 32};
  const std::vector<Vec3> now = lattice(kN, kLayers, 1.0, 0.5);
  const std::vector<Vec3> before = shifted(now, -shift);
  const std::vector<Vec3> two_before = shifted(before, -shift);
  const engine::Model m = engine::derive_model(s);
  const TapObservables o = compute_observables(s, 4, now, static_cast<int>(now.size()), before, m, two_before);
  const json d = through_text(result(o, "displacements"));
  ASSERT_FALSE(d.contains("error")) << d.dump();
  EXPECT_EQ(d.at("bulk").at("grains"), 144);
  // P(dz): all at -1/32 in bin (-1/32 + 0.05) / 0.002 = 9; P(dh): |dx| = 1/64 in bin 15, |dy| = 0 in bin 0.
  EXPECT_EQ(only_bin(d.at("p_dz").at("counts")), 9);
  EXPECT_EQ(d.at("p_dz").at("samples"), 144);
  EXPECT_EQ(d.at("p_dh").at("samples"), 288);
  EXPECT_EQ(d.at("p_dh").at("counts")[0], 144);
  EXPECT_EQ(d.at("p_dh").at("counts")[15], 144);
  // Equal vertical displacements have zero variance: alpha_2^z is undefined (null). The signed
  // dx and dy pooled are 1/64 and 0, half each: a two-point law, alpha_2^h = -2/3.
  EXPECT_TRUE(d.at("alpha2").at("z").is_null());
  EXPECT_NEAR(d.at("alpha2").at("h").get<double>(), -2.0 / 3, 1e-12);
  std::vector<Vec3> bulk_delta(144, shift);
  EXPECT_NEAR(d.at("alpha2").at("h").get<double>(), observables::displacement_kurtosis(bulk_delta).h, 1e-12);
  EXPECT_TRUE(std::isnan(observables::displacement_kurtosis(bulk_delta).z));
  EXPECT_EQ(d.at("mean_dz").get<double>(), -1.0 / 32);
  EXPECT_NEAR(d.at("mean_magnitude").get<double>(), engine::norm(shift), 1e-15);
  // The same shift twice: cos alpha = 1, in the last bin.
  EXPECT_TRUE(d.at("cos_alpha_available").get<bool>());
  EXPECT_EQ(d.at("p_cos_alpha").at("counts")[49], 144);
  EXPECT_EQ(d.at("p_cos_alpha").at("undefined"), 0);
  // Per grain: |Delta| of every mobile grain.
  const auto& pg = per_grain(o, "displacements");
  ASSERT_EQ(pg.size(), now.size());
  for (double v : pg) EXPECT_EQ(v, engine::norm(shift));

  // No displacement before: cos alpha undefined for every grain (counted, not binned).
  const json still = result(compute_observables(s, 4, now, static_cast<int>(now.size()), before, m, before), "displacements");
  EXPECT_EQ(still.at("p_cos_alpha").at("samples"), 0);
  EXPECT_EQ(still.at("p_cos_alpha").at("undefined"), 144);
  // Without the tap before the previous one: no cos alpha at all.
  const json first = result(compute_observables(s, 1, now, static_cast<int>(now.size()), before, m), "displacements");
  EXPECT_FALSE(first.at("cos_alpha_available").get<bool>());
  EXPECT_EQ(first.at("p_cos_alpha").at("undefined"), 0);
  // No previous positions: the result says so, the other observables go on.
  s.observe.voronoi = engine::VoronoiObserve{TapSchedule::all_taps()};
  const TapObservables missing = compute_observables(s, 2, now, static_cast<int>(now.size()), {}, m);
  ASSERT_EQ(missing.results.size(), 2u);
  EXPECT_FALSE(result(missing, "voronoi").contains("error"));
  EXPECT_NE(result(missing, "displacements").at("error").get<std::string>().find("after tap 1"), std::string::npos);
  EXPECT_EQ(missing.per_grain.size(), 1u);  // voronoi's only
  // At tap 0 displacements are not due.
  EXPECT_EQ(compute_observables(s, 0, now, static_cast<int>(now.size()), {}, m).results.size(), 1u);
}

// ---- heterogeneity

TEST(ObserveHeterogeneity, AFastLayerClusters) {
  Scene s = lattice_scene(1.0);
  s.observe.heterogeneity = engine::HeterogeneityObserve{TapSchedule::all_taps(), {0.25, 1.0}, 1.2};
  const std::vector<Vec3> now = lattice(kN, kLayers, 1.0, 0.5);
  std::vector<Vec3> before = now;
  // The grains of layer 3 (inside the bulk, layers 2..5) moved by 0.1 d, the others not at all.
  for (int i = 3 * 36; i < 4 * 36; ++i) before[i].x -= 0.1;
  const json h = through_text(result(
      compute_observables(s, 1, now, static_cast<int>(now.size()), before, engine::derive_model(s)), "heterogeneity"));
  ASSERT_FALSE(h.contains("error")) << h.dump();
  // Close pairs (< 1.2 d) of the 144 bulk grains: 72 in each of 4 layers, 36 between each of 3.
  const double s_total = 4 * 72 + 3 * 36;
  const json& quarter = h.at("fractions")[0];
  EXPECT_EQ(quarter.at("p"), 0.25);
  EXPECT_EQ(quarter.at("n"), 144);
  EXPECT_EQ(quarter.at("n_p"), 36);
  EXPECT_EQ(quarter.at("s_total"), s_total);
  EXPECT_EQ(quarter.at("s_p"), 72);  // the fast layer's own pairs
  const double s_random = s_total * 36 * 35 / (144.0 * 143);
  EXPECT_NEAR(quarter.at("s_random").get<double>(), s_random, 1e-9);
  EXPECT_NEAR(quarter.at("xi").get<double>(), (72 - s_random) / s_random, 1e-12);
  // p = 1: every grain, xi = 0.
  EXPECT_EQ(h.at("fractions")[1].at("s_p"), s_total);
  EXPECT_NEAR(h.at("fractions")[1].at("xi").get<double>(), 0.0, 1e-12);
}

// ---- correlations

TEST(ObserveCorrelations, OneBinForALatticeMovedUniformly) {
  const double a = 0.99;
  Scene s = lattice_scene(a);
  s.observe.correlations = engine::CorrelationsObserve{TapSchedule::all_taps(), 20, {0.6, 1.2}, {0.0, 60.0}};
  s.observe.correlations->bins = 16;  // C = 6 m g mid-bin
  const std::vector<Vec3> now = lattice(kN, kLayers, a, 0.5 * a);
  const Vec3 shift{0.003, -0.004, 0.0};  // |Delta| = 0.005 d
  const json c = through_text(result(compute_observables(s, 1, now, static_cast<int>(now.size()),
                                                         shifted(now, -shift), engine::derive_model(s)),
                                     "correlations"));
  ASSERT_FALSE(c.contains("error")) << c.dump();
  const double a3 = a * a * a, vf = a3 - std::numbers::pi / 6;
  const json& by_vf = c.at("displacement_vs_free_volume");
  EXPECT_NEAR(by_vf.at("edges")[0].get<double>(), 0.6 - std::numbers::pi / 6, 1e-15);
  const int bin = static_cast<int>((vf - (0.6 - std::numbers::pi / 6)) / (0.6 / 16));
  EXPECT_EQ(only_bin(by_vf.at("count")), bin);
  EXPECT_EQ(by_vf.at("count")[bin], 144);
  EXPECT_NEAR(by_vf.at("mean")[bin].get<double>(), 0.005, 1e-12);
  EXPECT_NEAR(by_vf.at("standard_error")[bin].get<double>(), 0.0, 1e-12);
  EXPECT_TRUE(by_vf.at("mean")[0].is_null());  // an empty bin has no mean
  const json& by_c = c.at("displacement_vs_compression");
  EXPECT_EQ(only_bin(by_c.at("count")), 1);  // C = 6 m g in [3.75, 7.5)
  const json& c_v = c.at("compression_vs_volume");
  EXPECT_EQ(c_v.at("count")[bin], 144);
  EXPECT_NEAR(c_v.at("mean")[bin].get<double>(), 6.0, 1e-9);
  EXPECT_EQ(c.at("fits").at("compression_vs_volume").at("comoments").at("n"), 144);
}

// ---- storage form

TEST(ObserveStore, ResultsAsTheStoreTakesThem) {
  Scene s = lattice_scene(0.99);
  s.observe.voronoi = engine::VoronoiObserve{TapSchedule::all_taps()};
  s.observe.gr = engine::GrObserve{TapSchedule::all_taps(), 2.5, 10};
  const std::vector<Vec3> x = lattice(kN, kLayers, 0.99, 0.495);
  const TapObservables o = compute_observables(s, 0, x, static_cast<int>(x.size()), {}, engine::derive_model(s));
  const auto inputs = to_store(o);
  ASSERT_EQ(inputs.size(), 2u);
  EXPECT_EQ(inputs[0].name, "voronoi");
  EXPECT_EQ(inputs[0].per_grain, per_grain(o, "voronoi"));
  EXPECT_EQ(inputs[1].name, "gr");
  EXPECT_TRUE(inputs[1].per_grain.empty());
  EXPECT_EQ(json::parse(inputs[0].json), through_text(result(o, "voronoi")));
  // The same inputs give the same bits (a resumed task recomputes them exactly).
  const auto again = to_store(compute_observables(s, 0, x, static_cast<int>(x.size()), {}, engine::derive_model(s)));
  EXPECT_EQ(again[0].json, inputs[0].json);
  EXPECT_EQ(again[1].json, inputs[1].json);
}

// ---- pooling

TEST(ObservePool, VoronoiCountsAddAndMomentsMerge) {
  Scene s = lattice_scene(0.99);
  s.observe.voronoi = engine::VoronoiObserve{TapSchedule::all_taps(), 20, {0.6, 1.4}};
  Scene t = lattice_scene(1.02);
  t.observe = s.observe;
  const auto xs = lattice(kN, kLayers, 0.99, 0.495);
  const auto xt = lattice(kN, kLayers, 1.02, 0.51);
  const json a = through_text(result(compute_observables(s, 3, xs, 288, {}, engine::derive_model(s)), "voronoi"));
  const json b = through_text(result(compute_observables(t, 3, xt, 288, {}, engine::derive_model(t)), "voronoi"));
  const json err = {{"observable", "voronoi"}, {"tap", 3}, {"error", "boom"}};
  const std::vector<json> both = {a, err, b};
  const json p = pool_realizations("voronoi", both);
  EXPECT_EQ(p.at("realizations"), 2);
  EXPECT_EQ(p.at("skipped"), json::array({1}));
  EXPECT_EQ(p.at("p_v").at("samples"), 288);
  EXPECT_EQ(p.at("p_v").at("counts")[9], 144);   // 0.970 d^3
  EXPECT_EQ(p.at("p_v").at("counts")[11], 144);  // 1.061 d^3
  EXPECT_EQ(p.at("bulk").at("grains"), 288);
  const double va = 0.99 * 0.99 * 0.99, vb = 1.02 * 1.02 * 1.02;
  EXPECT_NEAR(p.at("mean").get<double>(), 0.5 * (va + vb), 1e-12);
  // Two equal halves: sample variance (vb - va)^2 / 4 * n / (n - 1).
  EXPECT_NEAR(p.at("sigma").get<double>(), 0.5 * (vb - va) * std::sqrt(288.0 / 287), 1e-9);
  EXPECT_NEAR(p.at("skewness").get<double>(), 0.0, 1e-6);
  EXPECT_NEAR(p.at("min").get<double>(), va, 1e-12);
  EXPECT_NEAR(p.at("max").get<double>(), vb, 1e-12);
  EXPECT_NEAR(p.at("p_v").at("density")[9].get<double>(), 0.5 / 0.04, 1e-9);
  // Per-realization members are collected; the realization means have their spread.
  EXPECT_EQ(p.at("tap"), json::array({3, 3}));
  EXPECT_EQ(p.at("bulk").at("slab").size(), 2u);
  const json& mean = p.at("realization_means").at("/mean");
  EXPECT_NEAR(mean.at("mean").get<double>(), 0.5 * (va + vb), 1e-12);
  EXPECT_NEAR(mean.at("standard_error").get<double>(), 0.5 * (vb - va), 1e-12);
  EXPECT_EQ(mean.at("n"), 2);
  // The collapse is of the pooled P(v): two bins at -1 and +1 sigma (about).
  EXPECT_EQ(p.at("collapse").at("x").size(), 20u);
  // Pooling one result gives it back.
  const std::vector<json> one = {a};
  const json single = pool_realizations("voronoi", one);
  EXPECT_EQ(single.at("p_v"), a.at("p_v"));
  EXPECT_EQ(single.at("moments"), a.at("moments"));
}

TEST(ObservePool, DisplacementsOfTwoShiftsHaveATwoPointKurtosis) {
  Scene s = lattice_scene(1.0);
  s.observe.displacements = engine::DisplacementsObserve{TapSchedule::all_taps(), 50, 0.05};
  const auto now = lattice(kN, kLayers, 1.0, 0.5);
  const engine::Model m = engine::derive_model(s);
  const json up = through_text(result(compute_observables(s, 2, now, 288, shifted(now, {0, 0, -1.0 / 64}), m), "displacements"));
  const json down = through_text(result(compute_observables(s, 2, now, 288, shifted(now, {0, 0, 1.0 / 64}), m), "displacements"));
  EXPECT_TRUE(up.at("alpha2").at("z").is_null());
  const std::vector<json> both = {up, down};
  const json p = pool_realizations("displacements", both);
  // dz = +-1/64, half each: alpha_2^z = -2/3, <dz> = 0.
  EXPECT_NEAR(p.at("alpha2").at("z").get<double>(), -2.0 / 3, 1e-12);
  EXPECT_NEAR(p.at("mean_dz").get<double>(), 0.0, 1e-15);
  EXPECT_EQ(p.at("p_dz").at("samples"), 288);
  // Neither realization has an alpha_2^z: their mean has no value either.
  EXPECT_EQ(p.at("realization_means").at("/alpha2/z").at("n"), 0);
  EXPECT_TRUE(p.at("realization_means").at("/alpha2/z").at("mean").is_null());
}

TEST(ObservePool, MismatchesAreRefused) {
  Scene s = lattice_scene(1.0);
  s.observe.gr = engine::GrObserve{TapSchedule::all_taps(), 2.5, 10};
  const auto x = lattice(kN, kLayers, 1.0, 0.5);
  const json a = result(compute_observables(s, 0, x, 288, {}, engine::derive_model(s)), "gr");
  s.observe.gr->bins = 20;
  const json b = result(compute_observables(s, 0, x, 288, {}, engine::derive_model(s)), "gr");
  const std::vector<json> mixed = {a, b};
  EXPECT_THROW(pool_realizations("gr", mixed), std::invalid_argument);
  const std::vector<json> same = {a, a};
  const json p = pool_realizations("gr", same);
  EXPECT_EQ(p.at("pairs")[4].get<double>(), 2 * a.at("pairs")[4].get<double>());
  EXPECT_NEAR(p.at("g")[4].get<double>(), a.at("g")[4].get<double>(), 1e-12);
  EXPECT_NEAR(p.at("density").get<double>(), a.at("density").get<double>(), 1e-12);
  EXPECT_THROW(pool_realizations("voronoi", same), std::invalid_argument);  // not voronoi results
  EXPECT_THROW(pool_realizations("gr", std::vector<json>{}), std::invalid_argument);
  EXPECT_THROW(pool_realizations("trajectories", same), std::invalid_argument);
  EXPECT_THROW(pool_realizations("colour", same), std::invalid_argument);
  const std::vector<json> failed = {json{{"observable", "gr"}, {"error", "x"}}};
  EXPECT_EQ(pool_realizations("gr", failed).at("realizations"), 0);
}

TEST(ObservePool, HeterogeneityPoolsItsCounts) {
  Scene s = lattice_scene(1.0);
  s.observe.heterogeneity = engine::HeterogeneityObserve{TapSchedule::all_taps(), {0.25}, 1.2};
  const auto now = lattice(kN, kLayers, 1.0, 0.5);
  std::vector<Vec3> layer3 = now, layer4 = now;
  for (int i = 3 * 36; i < 4 * 36; ++i) layer3[i].x -= 0.1;
  for (int i = 4 * 36; i < 5 * 36; ++i) layer4[i].x -= 0.1;
  const engine::Model m = engine::derive_model(s);
  const std::vector<json> both = {result(compute_observables(s, 1, now, 288, layer3, m), "heterogeneity"),
                                  result(compute_observables(s, 1, now, 288, layer4, m), "heterogeneity")};
  const json p = pool_realizations("heterogeneity", both);
  const json& e = p.at("fractions")[0];
  EXPECT_EQ(e.at("s_p"), 144);
  EXPECT_EQ(e.at("s_total"), 2 * 396);
  const double s_random = 2 * 396 * 36 * 35 / (144.0 * 143);
  EXPECT_NEAR(e.at("xi").get<double>(), (144 - s_random) / s_random, 1e-12);
  EXPECT_NEAR(p.at("realization_means").at("/fractions/0/xi").at("mean").get<double>(), e.at("xi").get<double>(), 1e-12);
}

// ---- msd and trajectories, from stored positions

// Taps 0..5: half the grains drift by +delta in x per tap, the other half by -delta.
std::vector<std::vector<Vec3>> drifting(double delta) {
  const auto x0 = lattice(kN, kLayers, 1.0, 0.5);
  std::vector<std::vector<Vec3>> by_tap;
  for (int t = 0; t <= 5; ++t) {
    auto x = x0;
    for (std::size_t i = 0; i < x.size(); ++i) x[i].x += (i % 2 ? -1 : 1) * t * delta;
    by_tap.push_back(x);
  }
  return by_tap;
}

TEST(ObserveMsd, BallisticDriftFromTheWaitingTime) {
  Scene s = lattice_scene(1.0);
  s.observe.msd = engine::MsdObserve{2};
  const double delta = 1.0 / 16;
  const auto by_tap = drifting(delta);
  const json m = through_text(msd_from_positions(s, by_tap, 0, {}));
  EXPECT_EQ(m.at("t_w"), 2);
  EXPECT_EQ(m.at("last_tap"), 5);
  EXPECT_EQ(m.at("t"), json::array({1, 2, 3}));
  EXPECT_EQ(m.at("bulk").at("grains"), 144);
  for (int t = 1; t <= 3; ++t) {
    EXPECT_EQ(m.at("r2").at("count")[t - 1], 144);
    EXPECT_EQ(m.at("r2").at("mean")[t - 1].get<double>(), t * t * delta * delta);
    EXPECT_EQ(m.at("r2").at("standard_error")[t - 1].get<double>(), 0.0);
    // x displacements +-t delta, y and z none: h pools +-t delta (a quarter each) and 0 (half):
    // alpha_2 = (1/2) / (3/4) - 1 = -1/3; z has no variance.
    EXPECT_NEAR(m.at("alpha2").at("h")[t - 1].get<double>(), -1.0 / 3, 1e-12);
    EXPECT_TRUE(m.at("alpha2").at("z")[t - 1].is_null());
  }
  // D = delta^2 sum t^3 / (6 sum t^2) over lags 1..3 = delta^2 36 / 84; all grains alike.
  EXPECT_NEAR(m.at("diffusion").at("D").get<double>(), delta * delta * 36 / 84, 1e-15);
  EXPECT_NEAR(m.at("diffusion").at("standard_error").get<double>(), 0.0, 1e-15);
  // The library's msd and fit over the same grains and lags agree.
  std::vector<std::vector<Vec3>> from_tw(by_tap.begin() + 2, by_tap.end());
  std::vector<int> bulk;
  for (int i = 2 * 36; i < 6 * 36; ++i) bulk.push_back(i);
  const auto lib = observables::fit_diffusion(observables::msd(from_tw, 0, bulk), 1, 3);
  EXPECT_NEAR(m.at("diffusion").at("D").get<double>(), lib.D, 1e-15);
  // Pooled with itself: the same curve from twice the grains.
  const std::vector<json> two = {m, m};
  const json p = pool_realizations("msd", two);
  EXPECT_EQ(p.at("r2").at("count")[0], 288);
  EXPECT_EQ(p.at("r2").at("mean")[2].get<double>(), 9 * delta * delta);
  EXPECT_NEAR(p.at("diffusion").at("D").get<double>(), delta * delta * 36 / 84, 1e-15);
  // A later first tap works the same; taps not reaching past t_w are refused.
  const std::vector<std::vector<Vec3>> from_one(by_tap.begin() + 1, by_tap.end());
  EXPECT_EQ(msd_from_positions(s, from_one, 1, {}).at("r2"), m.at("r2"));
  const std::vector<std::vector<Vec3>> short_run(by_tap.begin(), by_tap.begin() + 3);
  EXPECT_THROW(msd_from_positions(s, short_run, 0, {}), std::invalid_argument);
  EXPECT_THROW(msd_from_positions(s, from_one, 3, {}), std::invalid_argument);
  Scene without = lattice_scene(1.0);
  EXPECT_THROW(msd_from_positions(without, by_tap, 0, {}), std::invalid_argument);
}

TEST(ObserveTrajectories, PositionsCageAndNet) {
  Scene s = lattice_scene(1.0);
  s.observe.trajectories = engine::TrajectoriesObserve{{1, 0, 287}};
  const double delta = 1.0 / 16;
  const auto by_tap = drifting(delta);
  const json t = through_text(trajectories_from_positions(s, by_tap, 0));
  EXPECT_EQ(t.at("first_tap"), 0);
  EXPECT_EQ(t.at("last_tap"), 5);
  ASSERT_EQ(t.at("grains").size(), 3u);
  const json& g1 = t.at("grains")[0];
  EXPECT_EQ(g1.at("grain"), 1);
  ASSERT_EQ(g1.at("positions").size(), 6u);
  EXPECT_EQ(g1.at("positions")[5][0].get<double>(), by_tap[5][1].x);
  // Six equally spaced positions: rms distance from their mean delta sqrt(35/12).
  EXPECT_NEAR(g1.at("cage_size").get<double>(), delta * std::sqrt(35.0 / 12), 1e-15);
  EXPECT_NEAR(g1.at("net_displacement").get<double>(), 5 * delta, 1e-15);
  s.observe.trajectories->grains = {288};
  EXPECT_THROW(trajectories_from_positions(s, by_tap, 0), std::invalid_argument);
  EXPECT_THROW(trajectories_from_positions(s, std::vector<std::vector<Vec3>>{}, 0), std::invalid_argument);
}

}  // namespace
}  // namespace taplab::server
