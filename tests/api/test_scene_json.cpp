// The scene wire format: parsing, validation with JSON pointers, the round trip, and the schema
// kept in step with the parser.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "api/scene_json.hpp"
#include "engine/effects.hpp"
#include "engine/simulation.hpp"

namespace taplab::api {
namespace {

using engine::Scene;
using engine::Vec3;
using nlohmann::json;

// ---- helpers

std::vector<FieldError> errors_of_text(std::string_view text) {
  try {
    (void)parse_scene(text);
  } catch (const SceneErrors& e) {
    return e.errors;
  }
  return {};
}
std::vector<FieldError> errors_of(const json& j) { return errors_of_text(j.dump()); }

std::vector<std::string> pointers(const std::vector<FieldError>& errors) {
  std::vector<std::string> out;
  for (const auto& e : errors) out.push_back(e.pointer);
  return out;
}
std::multiset<std::string> pointer_set(const std::vector<FieldError>& errors) {
  auto p = pointers(errors);
  return {p.begin(), p.end()};
}

std::string listing(const std::vector<FieldError>& errors) {
  std::string s;
  for (const auto& e : errors) s += "  " + e.pointer + ": " + e.message + "\n";
  return s;
}

int errors_at(const std::vector<FieldError>& errors, std::string_view pointer) {
  int n = 0;
  for (const auto& e : errors) n += e.pointer == pointer;
  return n;
}

// A document with one field set (intermediate objects created).
json with(std::string_view pointer, json value, json doc = json::object()) {
  doc[json::json_pointer(std::string(pointer))] = std::move(value);
  return doc;
}

// Expects exactly one error, at `pointer`; returns its message.
std::string single_error(const json& doc, std::string_view pointer) {
  auto errors = errors_of(doc);
  EXPECT_EQ(errors.size(), 1u) << doc.dump() << "\n" << listing(errors);
  EXPECT_EQ(errors_at(errors, pointer), 1) << doc.dump() << "\n" << listing(errors);
  return errors.empty() ? "" : errors.front().message;
}

void expect_scenes_equal(const Scene& a, const Scene& b) {
  EXPECT_EQ(a.seed, b.seed);
  EXPECT_EQ(a.realizations, b.realizations);
  EXPECT_EQ(a.grains.count, b.grains.count);
  EXPECT_EQ(a.grains.diameter, b.grains.diameter);
  EXPECT_EQ(a.grains.mass, b.grains.mass);
  EXPECT_EQ(a.box.side, b.box.side);
  EXPECT_EQ(a.box.max_height, b.box.max_height);
  EXPECT_EQ(a.floor.type, b.floor.type);
  EXPECT_EQ(a.floor.positions, b.floor.positions);
  EXPECT_EQ(a.effects, b.effects);
  EXPECT_EQ(a.contact.normal_stiffness, b.contact.normal_stiffness);
  EXPECT_EQ(a.contact.restitution, b.contact.restitution);
  EXPECT_EQ(a.contact.friction, b.contact.friction);
  EXPECT_EQ(a.contact.tangential_ratio, b.contact.tangential_ratio);
  EXPECT_EQ(a.contact.tangential_damping, b.contact.tangential_damping);
  EXPECT_EQ(a.contact.law, b.contact.law);
  EXPECT_EQ(a.fluid.gamma, b.fluid.gamma);
  EXPECT_EQ(a.fluid.exponent, b.fluid.exponent);
  EXPECT_EQ(a.fluid.local_cube, b.fluid.local_cube);
  EXPECT_EQ(a.fluid.local_fraction, b.fluid.local_fraction);
  EXPECT_EQ(a.fluid.max_local_fraction, b.fluid.max_local_fraction);
  EXPECT_EQ(a.fluid.refresh_steps, b.fluid.refresh_steps);
  EXPECT_EQ(a.fluid.refresh_distance, b.fluid.refresh_distance);
  EXPECT_EQ(a.gravity.acceleration, b.gravity.acceleration);
  EXPECT_EQ(a.protocol.type, b.protocol.type);
  EXPECT_EQ(a.protocol.taps, b.protocol.taps);
  EXPECT_EQ(a.protocol.pulse_duration, b.protocol.pulse_duration);
  EXPECT_EQ(a.protocol.fluid_velocity, b.protocol.fluid_velocity);
  EXPECT_EQ(a.protocol.duration, b.protocol.duration);
  EXPECT_EQ(a.protocol.rest_energy, b.protocol.rest_energy);
  EXPECT_EQ(a.protocol.rest_includes_rotation, b.protocol.rest_includes_rotation);
  EXPECT_EQ(a.protocol.rest_criterion, b.protocol.rest_criterion);
  EXPECT_EQ(a.protocol.rest_speed, b.protocol.rest_speed);
  EXPECT_EQ(a.protocol.rest_force, b.protocol.rest_force);
  EXPECT_EQ(a.protocol.rest_rattler_contacts, b.protocol.rest_rattler_contacts);
  EXPECT_EQ(a.protocol.rest_max_rattlers, b.protocol.rest_max_rattlers);
  EXPECT_EQ(a.protocol.rest_rattler_speed, b.protocol.rest_rattler_speed);
  EXPECT_EQ(a.protocol.min_settle_time, b.protocol.min_settle_time);
  EXPECT_EQ(a.protocol.max_settle_time, b.protocol.max_settle_time);
  EXPECT_EQ(a.protocol.rest_check_interval, b.protocol.rest_check_interval);
  EXPECT_EQ(a.protocol.sleep_speed, b.protocol.sleep_speed);
  EXPECT_EQ(a.protocol.sleep_force, b.protocol.sleep_force);
  EXPECT_EQ(a.protocol.sleep_time, b.protocol.sleep_time);
  EXPECT_EQ(a.protocol.wake_force, b.protocol.wake_force);
  EXPECT_EQ(a.protocol.preparation, b.protocol.preparation);
  EXPECT_EQ(a.protocol.prepare_fraction, b.protocol.prepare_fraction);
  EXPECT_EQ(a.protocol.prepare_max_time, b.protocol.prepare_max_time);
  EXPECT_EQ(a.integrator.dt_fraction, b.integrator.dt_fraction);
  EXPECT_EQ(a.integrator.skin, b.integrator.skin);
  EXPECT_EQ(a.measure.slab_bottom, b.measure.slab_bottom);
  EXPECT_EQ(a.measure.slab_top, b.measure.slab_top);
  ASSERT_EQ(a.initial.has_value(), b.initial.has_value());
  if (a.initial) {
    EXPECT_EQ(a.initial->positions, b.initial->positions);
    EXPECT_EQ(a.initial->velocities, b.initial->velocities);
    EXPECT_EQ(a.initial->angular_velocities, b.initial->angular_velocities);
  }
  EXPECT_TRUE(a.observe == b.observe) << scene_to_json(a)["observe"].dump() << "\n  vs\n"
                                      << scene_to_json(b)["observe"].dump();
}

// Every observable present, with its defaults.
engine::ObserveSpec every_observable() {
  engine::ObserveSpec o;
  o.voronoi.emplace();
  o.gr.emplace();
  o.forces.emplace();
  o.displacements.emplace();
  o.heterogeneity.emplace();
  o.correlations.emplace();
  o.msd.emplace();
  o.trajectories.emplace();
  return o;
}

// Simple cubic lattice, spacing d, nx * nx per layer, `layers` layers from z = z0.
std::vector<Vec3> cubic_lattice(int nx, int layers, double d, double z0) {
  std::vector<Vec3> p;
  for (int k = 0; k < layers; ++k)
    for (int j = 0; j < nx; ++j)
      for (int i = 0; i < nx; ++i) p.push_back({i * d, j * d, z0 + k * d});
  return p;
}

json triples(const std::vector<Vec3>& p) {
  json a = json::array();
  for (const auto& v : p) a.push_back({v.x, v.y, v.z});
  return a;
}

// A scene with explicit grains: n grains on a simple cubic lattice in a box of side nx d.
json lattice_scene(int nx, int layers) {
  auto p = cubic_lattice(nx, layers, 1.0, 0.5);
  return {{"grains", {{"count", p.size()}}},
          {"box", {{"side", double(nx)}}},
          {"initial", {{"positions", triples(p)}}}};
}

// Every pointer of the objects' keys in a document (arrays are leaves).
void document_pointers(const json& j, const std::string& at, std::set<std::string>& out) {
  if (!j.is_object()) return;
  for (auto it = j.begin(); it != j.end(); ++it) {
    out.insert(at + "/" + it.key());
    document_pointers(*it, at + "/" + it.key(), out);
  }
}

// Every property of a schema, with its pointer in a scene document.
void schema_properties(const json& node, const std::string& at,
                       std::vector<std::pair<std::string, const json*>>& out) {
  if (!node.contains("properties")) return;
  for (auto it = node["properties"].begin(); it != node["properties"].end(); ++it) {
    out.emplace_back(at + "/" + it.key(), &*it);
    schema_properties(*it, at + "/" + it.key(), out);
  }
}

json load_schema() {
  std::ifstream in{std::string(scene_schema_path())};
  EXPECT_TRUE(in.good()) << scene_schema_path();
  std::stringstream text;
  text << in.rdbuf();
  return json::parse(text.str());  // throws (fails the test) when not JSON
}

// A scene with an explicit initial state, so that every field of the format is present.
Scene full_scene() {
  Scene s;
  s.seed = std::numeric_limits<std::uint64_t>::max() - 12345;
  s.realizations = 7;
  s.grains.count = 8;
  s.grains.diameter = 0.1 + 0.2;  // 0.30000000000000004
  s.grains.mass = 2.0 / 3;
  s.box.side = 10.0 / 3;
  s.box.max_height = 123.456;
  s.floor.type = engine::FloorType::rough;
  for (int k = 0; k < 8; ++k) s.floor.positions.push_back({0.1 + 0.4 * k, 2.5, s.grains.diameter / 2});
  s.effects = {"fluid_drag", "contact"};
  s.contact = {1.234567890123e7, 0.9999999999999999, 0.0, 5e-324, 1e300};
  s.fluid = {0.0, 3.7, 2.5, engine::LocalFraction::centres, 0.7400000000000001, 3};
  s.gravity.acceleration = 978.49;
  s.protocol.type = engine::ProtocolType::tap;  // observables need the tap protocol
  s.protocol.taps = 12;
  s.protocol.pulse_duration = 0.0;
  s.protocol.fluid_velocity = -0.35;
  s.protocol.duration = 1.5;
  s.protocol.rest_energy = 2e-6;
  s.protocol.rest_includes_rotation = true;
  s.protocol.rest_criterion = engine::RestCriterion::jammed;  // the one rest_rattler_speed needs
  s.protocol.rest_speed = 3e-3;
  s.protocol.rest_force = 0.05;
  s.protocol.rest_rattler_contacts = 4;
  s.protocol.rest_max_rattlers = 0.05;
  s.protocol.rest_rattler_speed = 0.004;
  s.protocol.min_settle_time = 0.01;
  s.protocol.max_settle_time = 9.99;
  s.protocol.rest_check_interval = 7;
  s.protocol.sleep_speed = 1e-3;  // below rest_speed, and sleep + wake force below rest_force
  s.protocol.sleep_force = 0.01;
  s.protocol.sleep_time = 0.002;
  s.protocol.wake_force = 0.015;
  s.protocol.preparation = engine::Preparation::sediment;
  s.protocol.prepare_fraction = 0.5;
  s.protocol.prepare_max_time = 1e3;
  s.integrator = {0.2, 1.0};
  s.measure = {0.0, 3.5};
  engine::InitialSpec init;
  for (int i = 0; i < 8; ++i) {
    init.positions.push_back({0.1 + 0.4 * i, 1.0 / 3, 1.7 + i / 7.0});
    init.velocities.push_back({1e-310 * i, -0.0, std::sqrt(2.0) * i});
    init.angular_velocities.push_back({std::exp(-i), 1e22 / 3, -1.0 / (i + 1)});
  }
  s.initial = init;
  // Every observable, every field away from its default (half the box is 5.55 d).
  using engine::TapSchedule;
  s.observe.voronoi = engine::VoronoiObserve{TapSchedule::taps({12, 0, 5}), 7, {0.1 + 0.2, 1.0 / 3 + 1}};
  s.observe.gr = engine::GrObserve{TapSchedule::every_k(12), 5.5, 1};
  s.observe.forces = engine::ForcesObserve{TapSchedule::last_tap(), std::array<double, 2>{-0.5, 1e-3}, 10000, {0.0, 2.5}};
  s.observe.displacements = engine::DisplacementsObserve{TapSchedule::every_k(3), 3, 1.0 / 7};
  s.observe.heterogeneity = engine::HeterogeneityObserve{TapSchedule::taps({1}), {1.0, 0.3, 1e-3}, 5.5};
  s.observe.correlations = engine::CorrelationsObserve{TapSchedule::all_taps(), 2, {0.0, 0.7}, {1e-3, 1e9}};
  s.observe.msd = engine::MsdObserve{11};
  s.observe.trajectories = engine::TrajectoriesObserve{{7, 0, 3}};
  return s;
}

// ---- defaults and the round trip

TEST(SceneJson, EmptyDocumentIsThePapersScene) {
  const Scene parsed = parse_scene("{}");
  expect_scenes_equal(parsed, Scene{});
  EXPECT_FALSE(parsed.initial.has_value());
  EXPECT_TRUE(validate_scene(Scene{}).empty()) << listing(validate_scene(Scene{}));
  EXPECT_EQ(parsed.effects, (std::vector<std::string>{"gravity", "contact", "friction", "fluid_drag"}));
}

TEST(SceneJson, ToJsonWritesEveryFieldWithDefaults) {
  const json j = scene_to_json(Scene{});
  EXPECT_EQ(j.at("grains").at("count"), 1600);
  EXPECT_EQ(j.at("fluid").at("gamma"), 1000.0);
  EXPECT_EQ(j.at("floor").at("type"), "rough");
  EXPECT_EQ(j.at("floor").at("positions"), json::array());
  EXPECT_EQ(j.at("protocol").at("rest_criterion"), "jammed");
  EXPECT_FALSE(j.contains("initial"));  // absent initial means "prepare the pack"
  EXPECT_EQ(j, scene_to_json(parse_scene("{}")));
}

TEST(SceneJson, RoundTripIsExact) {
  const Scene s = full_scene();
  ASSERT_TRUE(validate_scene(s).empty()) << listing(validate_scene(s));
  const std::string text = scene_to_json(s).dump();
  const Scene back = parse_scene(text);
  expect_scenes_equal(back, s);
  EXPECT_EQ(scene_to_json(back), scene_to_json(s));
  EXPECT_TRUE(std::signbit(back.initial->velocities[0].y));  // -0.0 survives
  // And with pretty printing.
  expect_scenes_equal(parse_scene(scene_to_json(s).dump(2)), s);
  // The default scene too.
  expect_scenes_equal(parse_scene(scene_to_json(Scene{}).dump()), Scene{});
  // And a run (which has no observables).
  Scene run = full_scene();
  run.protocol.type = engine::ProtocolType::run;
  run.observe = {};
  ASSERT_TRUE(validate_scene(run).empty()) << listing(validate_scene(run));
  expect_scenes_equal(parse_scene(scene_to_json(run).dump()), run);
}

TEST(SceneJson, PartialSectionsKeepOtherDefaults) {
  const Scene s = parse_scene(R"({"contact": {"restitution": 0.9}, "grains": {"count": 100}})");
  EXPECT_EQ(s.contact.restitution, 0.9);
  EXPECT_EQ(s.contact.friction, Scene{}.contact.friction);
  EXPECT_EQ(s.grains.count, 100);
  EXPECT_EQ(s.grains.diameter, 1.0);
  // Numbers written as integers are accepted for real fields.
  EXPECT_EQ(parse_scene(R"({"fluid": {"gamma": 100000}})").fluid.gamma, 1e5);
}

// ---- seed

TEST(SceneJson, SeedIsUnsigned64Bit) {
  EXPECT_EQ(parse_scene(R"({"seed": 18446744073709551615})").seed, std::numeric_limits<std::uint64_t>::max());
  EXPECT_EQ(parse_scene(R"({"seed": 0})").seed, 0u);
  EXPECT_EQ(parse_scene(R"({"seed": 9223372036854775808})").seed, 9223372036854775808ull);
  EXPECT_EQ(scene_from_json(json{{"seed", 42}}).seed, 42u);  // a signed integer in a built document
  for (const char* bad : {R"({"seed": -1})", R"({"seed": 1.5})", R"({"seed": 1.0})", R"({"seed": "1"})",
                          R"({"seed": 18446744073709551616})", R"({"seed": null})"}) {
    auto errors = errors_of_text(bad);
    ASSERT_EQ(errors.size(), 1u) << bad << "\n" << listing(errors);
    EXPECT_EQ(errors[0].pointer, "/seed") << bad;
  }
}

// ---- malformed documents

TEST(SceneJson, MalformedJsonIsOneErrorWithPosition) {
  for (std::string_view bad : {"{\"seed\": 1,,}", "{\"grains\": {\"count\": 10}", "", "nul", "{'a': 1}"}) {
    auto errors = errors_of_text(bad);
    ASSERT_EQ(errors.size(), 1u) << bad << "\n" << listing(errors);
    EXPECT_EQ(errors[0].pointer, "") << bad;
    EXPECT_NE(errors[0].message.find("parse error"), std::string::npos) << errors[0].message;
  }
  auto errors = errors_of_text(("{\n  \"seed\": 1,,\n}"));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_NE(errors[0].message.find("line 2, column"), std::string::npos) << errors[0].message;
}

TEST(SceneJson, NumberOverflowIsAParseErrorWithPosition) {
  auto errors = errors_of_text(("{\n \"fluid\": {\"gamma\": 1e999}}"));
  ASSERT_EQ(errors.size(), 1u) << listing(errors);
  EXPECT_EQ(errors[0].pointer, "");
  EXPECT_NE(errors[0].message.find("1e999"), std::string::npos) << errors[0].message;
  EXPECT_NE(errors[0].message.find("line 2, column 21"), std::string::npos) << errors[0].message;
}

TEST(SceneJson, TopLevelMustBeAnObject) {
  for (std::string_view bad : {"[1, 2]", "3", "\"scene\"", "null", "true"}) {
    auto errors = errors_of_text(bad);
    ASSERT_EQ(errors.size(), 1u) << bad;
    EXPECT_EQ(errors[0].pointer, "") << bad;
  }
}

TEST(SceneJson, UnknownFieldsAtEveryLevel) {
  auto errors = errors_of_text((
      R"({"sed": 1, "grains": {"count": 10, "colour": "red"}, "initial": {"positions": [], "spin": []},
          "a/b~c": 0, "protocol": {"taps": 3, "tapz": 4}})"));
  EXPECT_EQ(pointer_set(errors),
            (std::multiset<std::string>{"/sed", "/grains/colour", "/initial/spin", "/a~1b~0c", "/protocol/tapz",
                                        "/initial/positions" /* 0 entries for 10 grains */}))
      << listing(errors);
  for (const auto& e : errors) {
    if (e.pointer == "/initial/positions") continue;
    EXPECT_EQ(e.message, "unknown field") << e.pointer;
  }
}

TEST(SceneJson, DuplicateKeysAreReported) {
  EXPECT_EQ(pointers(errors_of_text((R"({"seed": 1, "seed": 2})"))), (std::vector<std::string>{"/seed"}));
  EXPECT_EQ(pointers(errors_of_text((R"({"grains": {"count": 10, "count": 20}})"))),
            (std::vector<std::string>{"/grains/count"}));
  // Inside an array: the tracker follows indices too (the element is also not a string).
  auto errors = errors_of_text((R"({"effects": ["gravity", {"a": 1, "a": 2}]})"));
  EXPECT_EQ(pointer_set(errors), (std::multiset<std::string>{"/effects/1/a", "/effects/1"})) << listing(errors);
}

// ---- types

TEST(SceneJson, WrongTypesNameTheField) {
  EXPECT_NE(single_error(with("/grains/diameter", "1"), "/grains/diameter").find("must be a number"), std::string::npos);
  EXPECT_NE(single_error(with("/grains/count", 2.5), "/grains/count").find("must be an integer"), std::string::npos);
  single_error(with("/grains/count", 300.0), "/grains/count");  // written with a decimal point
  single_error(with("/protocol/taps", "300"), "/protocol/taps");
  single_error(with("/contact/friction", true), "/contact/friction");
  single_error(with("/contact/friction", nullptr), "/contact/friction");
  single_error(with("/protocol/rest_includes_rotation", 1), "/protocol/rest_includes_rotation");
  single_error(with("/contact", 5), "/contact");
  single_error(with("/gravity", json::array()), "/gravity");
  single_error(with("/initial", "none"), "/initial");
  single_error(with("/effects", "gravity"), "/effects");
  single_error(with("/effects", json::array({"gravity", 3})), "/effects/1");
  single_error(with("/floor/positions", 3), "/floor/positions");
  single_error(with("/realizations", json::object()), "/realizations");
}

TEST(SceneJson, IntegerFieldsOutsideIntRange) {
  EXPECT_EQ(single_error(with("/grains/count", 99999999999), "/grains/count"),
            "must be in [1, 10000000], got 99999999999");
  single_error(with("/fluid/refresh_steps", 2147483648), "/fluid/refresh_steps");
  single_error(with("/protocol/rest_check_interval", -2147483649), "/protocol/rest_check_interval");
  EXPECT_EQ(parse_scene(R"({"fluid": {"refresh_steps": 2147483647}})").fluid.refresh_steps, 2147483647);
}

TEST(SceneJson, EnumsListTheAllowedValues) {
  EXPECT_EQ(single_error(with("/floor/type", "wavy"), "/floor/type"),
            R"(must be one of "rough", "flat", "none", got the string "wavy")");
  EXPECT_NE(single_error(with("/fluid/local_fraction", "center"), "/fluid/local_fraction").find(R"("centres")"),
            std::string::npos);
  EXPECT_NE(single_error(with("/protocol/type", 1), "/protocol/type").find(R"("tap", "run")"), std::string::npos);
  EXPECT_NE(single_error(with("/protocol/rest_criterion", "Energy"), "/protocol/rest_criterion").find(R"("strict")"),
            std::string::npos);
  EXPECT_EQ(parse_scene(R"({"floor": {"type": "flat"}})").floor.type, engine::FloorType::flat);
  EXPECT_EQ(parse_scene(R"({"fluid": {"local_fraction": "none"}})").fluid.local_fraction, engine::LocalFraction::none);
}

// contact.law names a law of the engine's registry; "linear" by default.
TEST(SceneJson, ContactLawIsANameInTheRegistry) {
  EXPECT_EQ(parse_scene("{}").contact.law, "linear");
  EXPECT_EQ(scene_to_json(Scene{}).at("contact").at("law"), "linear");
  for (std::string_view name : engine::ContactLaws::names) {
    const Scene s = parse_scene(with("/contact/law", name).dump());
    EXPECT_EQ(s.contact.law, name);
    EXPECT_EQ(parse_scene(scene_to_json(s).dump()).contact.law, name);
    EXPECT_TRUE(errors_of(with("/contact/law", name)).empty()) << name;
  }
  const std::string unknown = single_error(with("/contact/law", "hooke"), "/contact/law");
  EXPECT_NE(unknown.find(R"(must be one of "linear")"), std::string::npos) << unknown;
  EXPECT_NE(unknown.find(R"("hooke")"), std::string::npos) << unknown;
  EXPECT_NE(single_error(with("/contact/law", 2), "/contact/law").find(R"("linear")"), std::string::npos);
  // Hertz states its restitution at sqrt(g d): no gravity, no impact speed (a run may have g = 0).
  json weightless = with("/protocol", {{"type", "run"}, {"duration", 1.0}}, with("/gravity/acceleration", 0.0));
  EXPECT_TRUE(errors_of(weightless).empty()) << listing(errors_of(weightless));
  EXPECT_NE(single_error(with("/contact/law", "hertz", weightless), "/contact/law").find("impact speed"),
            std::string::npos);
  Scene bad;
  bad.contact.law = "hooke";
  EXPECT_THROW(engine::derive_model(bad), std::invalid_argument);
}

TEST(SceneJson, VectorListsNameTheElement) {
  json doc = lattice_scene(4, 1);  // 16 grains
  doc["initial"]["positions"][3] = {1.0, 2.0};
  doc["initial"]["positions"][5] = {1.0, "y", 0.5};
  doc["initial"]["positions"][7] = "here";
  auto errors = errors_of(doc);
  // The malformed entries are not checked again (no overlap, height or length errors follow).
  EXPECT_EQ(pointer_set(errors), (std::multiset<std::string>{"/initial/positions/3", "/initial/positions/5/1",
                                                              "/initial/positions/7"}))
      << listing(errors);
}

TEST(SceneJson, NonFiniteNumbersAreRejected) {
  // A parsed text cannot hold NaN; a document built in code can.
  for (double bad : {std::nan(""), std::numeric_limits<double>::infinity()}) {
    try {
      (void)scene_from_json(json{{"grains", {{"diameter", bad}}}, {"initial", {{"velocities", {{0, bad, 0}}}}}});
      ADD_FAILURE() << "accepted " << bad;
    } catch (const SceneErrors& e) {
      EXPECT_EQ(errors_at(e.errors, "/grains/diameter"), 1) << listing(e.errors);
      EXPECT_EQ(errors_at(e.errors, "/initial/velocities/0/1"), 1) << listing(e.errors);
    }
  }
  // validate_scene on a scene built directly.
  Scene s;
  s.contact.restitution = std::nan("");
  s.floor.type = static_cast<engine::FloorType>(7);
  auto errors = validate_scene(s);
  EXPECT_EQ(pointer_set(errors), (std::multiset<std::string>{"/contact/restitution", "/floor/type"})) << listing(errors);
}

// ---- ranges

TEST(SceneJson, RangeMessage) {
  EXPECT_EQ(single_error(with("/contact/restitution", 1.5), "/contact/restitution"), "must be in (0, 1], got 1.5");
  EXPECT_EQ(single_error(with("/grains/mass", -2), "/grains/mass"), "must be > 0, got -2");
  EXPECT_EQ(single_error(with("/realizations", 0), "/realizations"), "must be in [1, 10000], got 0");
}

TEST(SceneJson, ScalesTheEngineCannotStepWithAreRefused) {
  // Each input is in range; their combination is not a step the engine can take.
  EXPECT_NE(single_error(with("/grains/mass", 1e-300), "/contact/normal_stiffness").find("collision time"),
            std::string::npos);
  const auto tiny = errors_of(with("/grains/diameter", 1e-300));
  EXPECT_EQ(errors_at(tiny, "/grains/diameter"), 1) << listing(tiny);
  EXPECT_NE(listing(tiny).find("moment of inertia"), std::string::npos) << listing(tiny);
  // dt far beyond the grains' scales: a step would carry a grain past its neighbours.
  const auto soft = errors_of(with("/contact/normal_stiffness", 1e-300));
  EXPECT_EQ(errors_at(soft, "/integrator/dt_fraction"), 1) << listing(soft);
  EXPECT_NE(listing(soft).find("more than half the skin"), std::string::npos) << listing(soft);
  EXPECT_NE(single_error(with("/protocol/fluid_velocity", 1e300), "/protocol/fluid_velocity").find("|V| dt"),
            std::string::npos);
  // ... unless the fluid is not simulated.
  json no_fluid = with("/protocol/fluid_velocity", 1e300);
  no_fluid["effects"] = {"gravity", "contact", "friction"};
  EXPECT_TRUE(errors_of(no_fluid).empty()) << listing(errors_of(no_fluid));
  EXPECT_NE(single_error(with("/protocol/pulse_duration", 1e-9), "/protocol/pulse_duration").find("0 steps"),
            std::string::npos);
  EXPECT_TRUE(errors_of(with("/protocol/pulse_duration", 0.0)).empty());  // taps without a pulse
  EXPECT_NE(single_error(with("/protocol/max_settle_time", 1e300), "/protocol/max_settle_time").find("would not finish"),
            std::string::npos);
  // The edges of what is sensible still pass: a soft contact (k_n 50 times below the paper's
  // 2e5 m g / d and so dt 7 times longer), a strong flow, a pulse of one step.
  EXPECT_TRUE(errors_of(with("/contact/normal_stiffness", 3.924e6)).empty());
  EXPECT_TRUE(errors_of(with("/protocol/fluid_velocity", -100.0)).empty());
  EXPECT_TRUE(errors_of(with("/protocol/pulse_duration", 3.2e-6)).empty());
}

TEST(SceneJson, EveryRangeIsChecked) {
  const std::vector<std::pair<const char*, json>> bad = {
      {"/realizations", 0},
      {"/realizations", 10001},
      {"/grains/count", 0},
      {"/grains/count", 10000001},
      {"/grains/diameter", 0.0},
      {"/grains/mass", 0.0},
      {"/box/side", 0.0},
      {"/box/max_height", -1.0},
      {"/contact/normal_stiffness", 0.0},
      {"/contact/restitution", 0.0},
      {"/contact/restitution", 1.0000000000000002},
      {"/contact/friction", -0.1},
      {"/contact/tangential_ratio", -1e-9},
      {"/contact/tangential_damping", -1.0},
      {"/fluid/gamma", -1.0},
      {"/fluid/exponent", -3.65},
      {"/fluid/local_cube", 0.0},
      {"/fluid/max_local_fraction", 0.0},
      {"/fluid/max_local_fraction", 1.0},
      {"/fluid/refresh_steps", 0},
      {"/fluid/refresh_distance", -1e-3},
      {"/gravity/acceleration", -981.0},
      {"/protocol/taps", 0},
      {"/protocol/taps", 1000001},
      {"/protocol/pulse_duration", -0.03},
      {"/protocol/duration", -1.0},
      {"/protocol/rest_energy", 0.0},
      {"/protocol/rest_speed", 0.0},
      {"/protocol/rest_force", -1.0},
      {"/protocol/rest_rattler_contacts", 0},
      {"/protocol/rest_rattler_contacts", 13},
      {"/protocol/rest_max_rattlers", -0.01},
      {"/protocol/rest_max_rattlers", 1.5},
      {"/protocol/rest_rattler_speed", -0.001},
      {"/protocol/min_settle_time", -1.0},
      {"/protocol/max_settle_time", 0.0},
      {"/protocol/rest_check_interval", 0},
      {"/protocol/sleep_speed", -1e-4},
      {"/protocol/sleep_force", -0.01},
      {"/protocol/sleep_time", 0.0},
      {"/protocol/wake_force", -0.01},
      {"/protocol/prepare_fraction", 0.0},
      {"/protocol/prepare_fraction", 0.51},
      {"/protocol/prepare_max_time", 0.0},
      {"/integrator/dt_fraction", 0.0},
      {"/integrator/dt_fraction", 0.21},
      {"/integrator/skin", 0.0},
      {"/integrator/skin", 1.5},
      {"/measure/slab_bottom", -1.0},
      {"/measure/slab_top", -0.5},
  };
  for (const auto& [pointer, value] : bad) single_error(with(pointer, value), pointer);

  const std::vector<std::pair<const char*, json>> good = {
      {"/realizations", 10000},        {"/grains/count", 1},
      {"/contact/restitution", 1.0},   {"/contact/friction", 0.0},
      {"/fluid/gamma", 0.0},           {"/fluid/exponent", 0.0},
      {"/protocol/taps", 1000000},
      {"/protocol/pulse_duration", 0}, {"/protocol/prepare_fraction", 0.5},
      {"/integrator/dt_fraction", 0.2}, {"/integrator/skin", 1.0},
      {"/measure/slab_bottom", 0.0},   {"/protocol/fluid_velocity", -2.0},
  };
  for (const auto& [pointer, value] : good)
    EXPECT_TRUE(errors_of(with(pointer, value)).empty()) << pointer << " = " << value.dump();
}

TEST(SceneJson, AllErrorsOfADocumentAreReported) {
  auto errors = errors_of_text((R"({
      "sede": 3,
      "grains": {"diameter": -1, "count": "many"},
      "contact": {"restitution": 2, "friction": -1},
      "floor": {"type": "wavy"},
      "effects": ["friction", "warp", "gravity", "gravity"],
      "fluid": {"max_local_fraction": 1},
      "integrator": {"dt_fraction": 1},
      "protocol": {"type": "run", "taps": 0, "min_settle_time": 20}
  })"));
  EXPECT_EQ(pointer_set(errors),
            (std::multiset<std::string>{"/sede", "/grains/diameter", "/grains/count", "/contact/restitution",
                                        "/contact/friction", "/floor/type", "/effects/0", "/effects/1", "/effects/3",
                                        "/fluid/max_local_fraction", "/integrator/dt_fraction", "/protocol/taps",
                                        "/protocol/duration", "/protocol/max_settle_time"}))
      << listing(errors);
  // what() carries every one of them.
  try {
    (void)parse_scene(R"({"grains": {"mass": 0}, "box": {"side": -1}})");
    ADD_FAILURE();
  } catch (const SceneErrors& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("/grains/mass: must be > 0, got 0"), std::string::npos) << what;
    EXPECT_NE(what.find("/box/side: must be > 0, got -1"), std::string::npos) << what;
  }
}

TEST(SceneJson, ABadValueDoesNotCascade) {
  // grains unreadable: the length of initial.positions is not compared with the default count.
  EXPECT_EQ(pointers(errors_of(with("/initial/positions", triples({{1, 1, 1}}), with("/grains", "abc")))),
            (std::vector<std::string>{"/grains"}));
  // A bad skin or diameter does not also fail the box-side check.
  single_error(with("/integrator/skin", 50.0), "/integrator/skin");
  single_error(with("/grains/diameter", -1.0), "/grains/diameter");
}

// ---- effects

TEST(SceneJson, Effects) {
  const json run = {{"protocol", {{"type", "run"}, {"duration", 1.0}}}};  // no pour: gravity optional
  EXPECT_TRUE(errors_of(with("/effects", json::array(), run)).empty());
  EXPECT_TRUE(errors_of(with("/effects", {"contact", "friction"}, run)).empty());
  EXPECT_TRUE(errors_of(with("/effects", {"fluid_drag"}, run)).empty());
  // The tap protocol prepares the pack by pouring it under gravity, unless initial is given.
  single_error(with("/effects", {"contact", "friction"}), "/effects");
  json given = lattice_scene(4, 1);
  given["effects"] = {"contact", "fluid_drag"};
  EXPECT_TRUE(errors_of(given).empty()) << listing(errors_of(given));
  EXPECT_NE(single_error(with("/effects", {"gravity", "friction"}), "/effects/1").find("\"contact\""),
            std::string::npos);
  EXPECT_EQ(single_error(with("/effects", {"contact", "gravity", "contact"}), "/effects/2"), "duplicate of /effects/0");
  EXPECT_NE(single_error(with("/effects", {"gravity", "lubrication"}), "/effects/1").find("\"fluid_drag\""),
            std::string::npos);
  EXPECT_EQ(parse_scene(R"({"effects": ["contact", "gravity"]})").effects,
            (std::vector<std::string>{"contact", "gravity"}));
}

// ---- consistency

TEST(SceneJson, BoxSideAgainstDiameterAndSkin) {
  // 2 (1 + 0.1) 1 = 2.2 cm.
  single_error(with("/box/side", 2.19), "/box/side");
  EXPECT_TRUE(errors_of(json{{"box", {{"side", 2.2}}}, {"grains", {{"count", 10}}}}).empty());
  single_error(json{{"box", {{"side", 3.0}}}, {"grains", {{"count", 10}}}, {"integrator", {{"skin", 0.6}}}},
               "/box/side");
}

TEST(SceneJson, GrainsMustFitInTheBox) {
  // 1e6 grains of 1 cm need 5.2e5 cm^3; 0.74 * 100 * 999 = 7.4e4 cm^3.
  single_error(with("/grains/count", 1000000), "/grains/count");
  single_error(with("/box/max_height", 1.0), "/grains/count");  // max_height - d = 0
  EXPECT_TRUE(errors_of(json{{"grains", {{"count", 1000000}}}, {"box", {{"max_height", 1e5}}}}).empty());
}

TEST(SceneJson, ProtocolConsistency) {
  // The rest bounds are in units of m g: a tap protocol needs g > 0; a run does not.
  single_error(with("/gravity/acceleration", 0.0), "/gravity/acceleration");
  EXPECT_TRUE(errors_of(with("/gravity/acceleration", 0.0, {{"protocol", {{"type", "run"}, {"duration", 1.0}}}})).empty());
  single_error(with("/protocol/type", "run"), "/protocol/duration");
  EXPECT_TRUE(errors_of(json{{"protocol", {{"type", "run"}, {"duration", 1.0}}}}).empty());
  EXPECT_EQ(single_error(json{{"protocol", {{"min_settle_time", 5.0}, {"max_settle_time", 5.0}}}},
                         "/protocol/max_settle_time"),
            "must be > protocol.min_settle_time = 5 s, got 5");
  // Sleeping grains must pass the strict bounds they are held at (not checked under "energy",
  // nor when sleeping is off).
  single_error(json{{"protocol", {{"sleep_speed", 1e-3}}}}, "/protocol/sleep_speed");
  single_error(json{{"protocol", {{"sleep_speed", 3e-4}, {"sleep_force", 0.08}}}}, "/protocol/sleep_force");
  single_error(json{{"protocol", {{"rest_criterion", "strict"}, {"sleep_speed", 3e-4}, {"wake_force", 0.06}}}},
               "/protocol/sleep_force");
  EXPECT_TRUE(errors_of(json{{"protocol", {{"sleep_speed", 3e-4}}}}).empty());
  EXPECT_TRUE(errors_of(json{{"protocol", {{"rest_criterion", "energy"}, {"sleep_speed", 1e-2}}}}).empty());
  EXPECT_TRUE(errors_of(json{{"protocol", {{"sleep_force", 0.5}}}}).empty());
  // Rattlers excused from the speed bound: jammed only, and above rest_speed.
  EXPECT_TRUE(errors_of(json{{"protocol", {{"rest_rattler_speed", 3e-3}}}}).empty());
  EXPECT_EQ(single_error(json{{"protocol", {{"rest_rattler_speed", 1e-3}}}}, "/protocol/rest_rattler_speed"),
            "must be 0 (off) or > protocol.rest_speed = 0.001, got 0.001");
  single_error(json{{"protocol", {{"rest_criterion", "strict"}, {"rest_rattler_speed", 3e-3}}}},
               "/protocol/rest_rattler_speed");
  // A sediment settles through the fluid: it needs the drag; a dry pour does not.
  const json sediment = {{"protocol", {{"preparation", "sediment"}}}};
  EXPECT_TRUE(errors_of(sediment).empty()) << listing(errors_of(sediment));
  EXPECT_NE(single_error(with("/effects", {"contact", "gravity", "friction"}, sediment),
                         "/protocol/preparation")
                .find("fluid_drag"),
            std::string::npos);
  EXPECT_TRUE(errors_of(with("/effects", {"contact", "gravity", "friction"})).empty());
  // With an initial state nothing is prepared.
  json given = lattice_scene(4, 1);
  given["protocol"] = {{"preparation", "sediment"}};
  given["effects"] = {"contact", "gravity"};
  EXPECT_TRUE(errors_of(given).empty()) << listing(errors_of(given));
}

TEST(SceneJson, InitialLengths) {
  json doc = lattice_scene(4, 1);  // 16 grains
  doc["grains"]["count"] = 17;
  single_error(doc, "/initial/positions");
  doc = lattice_scene(4, 1);
  doc["initial"]["velocities"] = triples(std::vector<Vec3>(15));
  doc["initial"]["angular_velocities"] = triples(std::vector<Vec3>(17));
  auto errors = errors_of(doc);
  EXPECT_EQ(pointer_set(errors), (std::multiset<std::string>{"/initial/velocities", "/initial/angular_velocities"}))
      << listing(errors);
  doc["initial"]["velocities"] = triples(std::vector<Vec3>(16, Vec3{1, 2, 3}));
  doc["initial"]["angular_velocities"] = json::array();
  EXPECT_TRUE(errors_of(doc).empty()) << listing(errors_of(doc));
  EXPECT_EQ(parse_scene(doc.dump()).initial->velocities[15], (Vec3{1, 2, 3}));
}

TEST(SceneJson, InitialPositionsInsideTheBox) {
  auto scene_with = [](std::vector<Vec3> p, const char* floor) {
    return json{{"grains", {{"count", p.size()}}},
                {"floor", {{"type", floor}}},
                {"initial", {{"positions", triples(p)}}}};
  };
  // Rough floor: not below the plane of the floor grains' centres, d/2 (the engine stops a job
  // with a grain below it); flat floor: resting on it at d/2, within the 1e-3 d tolerance.
  single_error(scene_with({{1, 1, 3}, {5, 5, 0.3}}, "rough"), "/initial/positions/1");
  single_error(scene_with({{1, 1, 3}, {5, 5, 0.4999}}, "rough"), "/initial/positions/1");
  EXPECT_TRUE(errors_of(scene_with({{1, 1, 3}, {5, 5, 0.5}}, "rough")).empty());
  single_error(scene_with({{1, 1, 3}, {5, 5, 0.4994}}, "flat"), "/initial/positions/1");
  EXPECT_TRUE(errors_of(scene_with({{1, 1, 3}, {5, 5, 0.4996}}, "flat")).empty());
  // No floor: any height in (0, max_height).
  EXPECT_TRUE(errors_of(scene_with({{1, 1, 3}, {5, 5, 0.3}}, "none")).empty());
  single_error(scene_with({{1, 1, 3}, {5, 5, -0.3}}, "none"), "/initial/positions/1");
  single_error(scene_with({{1, 1, 3}, {5, 5, 0.0}}, "none"), "/initial/positions/1");
  single_error(scene_with({{1, 1, 1000}, {5, 5, 3}}, "rough"), "/initial/positions/0");
  // x and y are periodic and may be unwrapped, within 1e6 box sides.
  EXPECT_TRUE(errors_of(scene_with({{10, -0.01, 3}, {-35, 125, 3}}, "rough")).empty());
  single_error(scene_with({{2e7, 1, 3}, {5, 5, 3}}, "rough"), "/initial/positions/0");
  single_error(scene_with({{1, -1e8, 3}, {5, 5, 3}}, "rough"), "/initial/positions/0");
  // Unwrapped positions overlap through their periodic images.
  single_error(scene_with({{5, 5, 3}, {25.5, -15, 3}}, "rough"), "/initial/positions/1");
}

TEST(SceneJson, OverlappingPairsNameBothGrains) {
  auto pair_scene = [](Vec3 a, Vec3 b) {
    return json{{"grains", {{"count", 2}}}, {"initial", {{"positions", triples({a, b})}}}};
  };
  const std::string message = single_error(pair_scene({2, 2, 3}, {2.5, 2, 3}), "/initial/positions/1");
  EXPECT_NE(message.find("/initial/positions/0"), std::string::npos) << message;
  EXPECT_NE(message.find("0.5 d"), std::string::npos) << message;
  // Within the tolerance of 1e-3 d.
  EXPECT_TRUE(errors_of(pair_scene({2, 2, 3}, {2.9995, 2, 3})).empty());
  single_error(pair_scene({2, 2, 3}, {2.9985, 2, 3}), "/initial/positions/1");
  // Across the periodic boundary (minimum image in x and in y), but not in z.
  single_error(pair_scene({0.2, 5, 3}, {9.5, 5, 3}), "/initial/positions/1");
  single_error(pair_scene({5, 9.9, 3}, {5, 0.3, 3}), "/initial/positions/1");
  EXPECT_TRUE(errors_of(pair_scene({5, 5, 0.6}, {5, 5, 999.5})).empty());
}

TEST(SceneJson, OverlapErrorsAreCappedWithASummary) {
  std::vector<Vec3> p;
  for (int k = 0; k < 30; ++k) {  // 30 overlapping pairs
    const double x = 0.5 + (k % 6) * 1.5, y = 0.5 + (k / 6) * 1.5;
    p.push_back({x, y, 1.0});
    p.push_back({x, y, 1.5});
  }
  auto errors = errors_of(json{{"grains", {{"count", p.size()}}}, {"initial", {{"positions", triples(p)}}}});
  ASSERT_EQ(errors.size(), 21u) << listing(errors);
  for (int k = 0; k < 20; ++k) EXPECT_EQ(errors[k].pointer, "/initial/positions/" + std::to_string(2 * k + 1));
  EXPECT_EQ(errors[20].pointer, "/initial/positions");
  EXPECT_NE(errors[20].message.find("10 more"), std::string::npos) << errors[20].message;
}

TEST(SceneJson, LatticeHasNoOverlapAndOneDisplacedGrainHasOne) {
  const int nx = 20, layers = 10;  // 4000 grains, touching exactly (distance d)
  json doc = lattice_scene(nx, layers);
  ASSERT_EQ(doc["initial"]["positions"].size(), 4000u);
  EXPECT_TRUE(errors_of(doc).empty()) << listing(errors_of(doc));

  // Grain (ix = 7, iy = 3, layer 4) pushed 0.3 d towards its -x neighbour.
  const int moved = (4 * nx + 3) * nx + 7;
  json displaced = doc;
  displaced["initial"]["positions"][moved][0] = 6.7;
  const std::string message = single_error(displaced, "/initial/positions/" + std::to_string(moved));
  EXPECT_NE(message.find("/initial/positions/" + std::to_string(moved - 1)), std::string::npos) << message;

  // Grain (ix = 19, iy = 11, layer 2) pushed across the periodic boundary onto (ix = 0).
  const int edge = (2 * nx + 11) * nx + 19;
  displaced = doc;
  displaced["initial"]["positions"][edge][0] = 19.6;
  const std::string wrapped = single_error(displaced, "/initial/positions/" + std::to_string(edge));
  EXPECT_NE(wrapped.find("/initial/positions/" + std::to_string(edge - 19) + " "), std::string::npos) << wrapped;
}

TEST(SceneJson, OverlapCheckScalesToALargePack) {
  // 10^5 grains: an O(N^2) check would take minutes; the cell grid is linear.
  Scene s;
  s.grains.count = 100000;
  s.box.side = 50;
  s.initial.emplace();
  s.initial->positions = cubic_lattice(50, 40, 1.0, 0.5);
  EXPECT_TRUE(validate_scene(s).empty());
  s.initial->positions[77777].z += 0.5;  // onto the grain above it
  auto errors = validate_scene(s);
  ASSERT_EQ(errors.size(), 1u) << listing(errors);
  EXPECT_EQ(errors[0].pointer, "/initial/positions/80277");  // 77777 + 50 * 50
}

TEST(SceneJson, FloorGrains) {
  const std::vector<Vec3> floor = {{1, 1, 0.5}, {2, 1, 0.5}, {3, 1, 0.5}};
  auto scene_with = [&](const std::vector<Vec3>& f, const std::vector<Vec3>& mobile, const char* type) {
    return json{{"grains", {{"count", mobile.size()}}},
                {"floor", {{"type", type}, {"positions", triples(f)}}},
                {"initial", {{"positions", triples(mobile)}}}};
  };
  const std::vector<Vec3> above = {{1.5, 1, 0.5 + std::sqrt(0.75)}, {5, 5, 1}};
  EXPECT_TRUE(errors_of(scene_with(floor, above, "rough")).empty()) << listing(errors_of(scene_with(floor, above, "rough")));
  // Explicit floor grains only with a rough floor.
  single_error(scene_with(floor, {{5, 5, 1}}, "flat"), "/floor/positions");
  single_error(scene_with(floor, {{5, 5, 1}}, "none"), "/floor/positions");
  // Floor grains overlapping each other.
  const std::string m = single_error(scene_with({{1, 1, 0.5}, {4, 1, 0.5}, {1.6, 1, 0.5}}, {{5, 5, 1}}, "rough"),
                                     "/floor/positions/2");
  EXPECT_NE(m.find("/floor/positions/0"), std::string::npos) << m;
  // A mobile grain overlapping a floor grain.
  const std::string f = single_error(scene_with(floor, {{5, 5, 1}, {2, 1, 1.2}}, "rough"), "/initial/positions/1");
  EXPECT_NE(f.find("floor grain /floor/positions/1"), std::string::npos) << f;
  // Floor grains may be unwrapped too, within 1e6 box sides.
  EXPECT_TRUE(errors_of(scene_with({{1, 1, 0.5}, {7.5, 14, 0.5}}, {{5, 5, 1}}, "rough")).empty());
  single_error(scene_with({{1, 1, 0.5}, {7.5, 2e7, 0.5}}, {{5, 5, 1}}, "rough"), "/floor/positions/1");
  // A mobile grain below the lowest explicit floor centre has fallen through the floor.
  single_error(scene_with({{1, 1, 2.0}, {2, 1, 2.0}}, {{5, 5, 1.5}, {5, 8, 3}}, "rough"), "/initial/positions/0");
  // Floor positions without an initial state.
  EXPECT_TRUE(errors_of(json{{"floor", {{"positions", triples(floor)}}}}).empty());
}

// ---- observe

TEST(SceneObserve, AbsentOrEmptyComputesNothing) {
  EXPECT_TRUE(parse_scene("{}").observe.empty());
  EXPECT_TRUE(parse_scene(R"({"observe": {}})").observe.empty());
  EXPECT_EQ(scene_to_json(Scene{}).at("observe"), json::object());
}

TEST(SceneObserve, EmptyEntriesTakeTheDocumentedDefaults) {
  const Scene s = parse_scene(R"({"observe": {"voronoi": {}, "gr": {}, "forces": {}, "displacements": {},
      "heterogeneity": {}, "correlations": {}, "msd": {}, "trajectories": {}}})");
  EXPECT_TRUE(s.observe == every_observable());
  using engine::TapSchedule;
  EXPECT_EQ(s.observe.voronoi->taps, TapSchedule::every_k(10));
  EXPECT_EQ(s.observe.voronoi->bins, 80);
  EXPECT_EQ(s.observe.voronoi->range, (std::array<double, 2>{0.6, 1.4}));
  EXPECT_EQ(s.observe.gr->taps, TapSchedule::every_k(50));
  EXPECT_EQ(s.observe.gr->r_max, 5.0);
  EXPECT_EQ(s.observe.gr->bins, 100);
  EXPECT_FALSE(s.observe.forces->slab.has_value());  // "bulk"
  EXPECT_EQ(s.observe.displacements->taps, TapSchedule::all_taps());
  EXPECT_EQ(s.observe.displacements->max, 0.05);
  EXPECT_EQ(s.observe.heterogeneity->fractions, (std::vector<double>{0.01, 0.02, 0.05, 0.1}));
  EXPECT_EQ(s.observe.heterogeneity->cutoff, 1.2);
  EXPECT_EQ(s.observe.correlations->compression_range, (std::array<double, 2>{0.0, 60.0}));
  EXPECT_EQ(s.observe.msd->waiting_taps, 100);
  EXPECT_EQ(s.observe.trajectories->grains, (std::vector<int>{0}));
  const json written = scene_to_json(s).at("observe");
  EXPECT_EQ(written.at("voronoi").at("taps"), "every 10");
  EXPECT_EQ(written.at("displacements").at("taps"), "all");
  EXPECT_EQ(written.at("forces").at("slab"), "bulk");
}

TEST(SceneObserve, TheBriefsExampleParsesAndRoundTrips) {
  const Scene s = parse_scene(R"({"observe": {"voronoi": {"taps": [1, 10, 100, 300]},
      "forces": {"taps": "every 10", "slab": [8, 10]}, "gr": {"taps": "every 50", "r_max": 5.0, "bins": 100},
      "displacements": {"taps": "all"}, "heterogeneity": {"taps": "every 10", "fractions": [0.01, 0.02, 0.05, 0.1],
      "cutoff": 1.2}, "trajectories": {"grains": [0, 17, 42]}, "msd": {"waiting_taps": 100},
      "correlations": {"taps": "every 10"}}})");
  EXPECT_EQ(s.observe.voronoi->taps, engine::TapSchedule::taps({1, 10, 100, 300}));
  EXPECT_EQ(s.observe.forces->slab, (std::array<double, 2>{8, 10}));
  EXPECT_EQ(s.observe.trajectories->grains, (std::vector<int>{0, 17, 42}));
  expect_scenes_equal(parse_scene(scene_to_json(s).dump()), s);
  EXPECT_EQ(scene_to_json(parse_scene(scene_to_json(s).dump())), scene_to_json(s));
}

TEST(SceneObserve, ScheduleForms) {
  using engine::TapSchedule;
  auto schedule = [](json taps) {
    return parse_scene(with("/observe/voronoi/taps", std::move(taps)).dump()).observe.voronoi->taps;
  };
  EXPECT_EQ(schedule("all"), TapSchedule::all_taps());
  EXPECT_EQ(schedule("last"), TapSchedule::last_tap());
  EXPECT_EQ(schedule("every 1"), TapSchedule::every_k(1));
  EXPECT_EQ(schedule("every 300"), TapSchedule::every_k(300));
  EXPECT_EQ(schedule({300, 0, 7}), TapSchedule::taps({300, 0, 7}));  // order kept
  for (json bad : {json("every"), json("every 0"), json("every -3"), json("every 05"), json("every 2.5"),
                   json("every  5"), json("Every 5"), json("every 5 taps"), json("first"), json(5), json(true),
                   json::object(), json("every 99999999999")}) {
    const std::string m = single_error(with("/observe/voronoi/taps", bad), "/observe/voronoi/taps");
    EXPECT_NE(m.find("\"every K\""), std::string::npos) << bad.dump() << ": " << m;
  }
  single_error(with("/observe/voronoi/taps", json::array()), "/observe/voronoi/taps");
  // Elements: integers, in 0 .. protocol.taps, distinct.
  single_error(with("/observe/voronoi/taps", {1, 2.0}), "/observe/voronoi/taps/1");
  single_error(with("/observe/voronoi/taps", {1, "2"}), "/observe/voronoi/taps/1");
  single_error(with("/observe/voronoi/taps", {-1, 2}), "/observe/voronoi/taps/0");
  EXPECT_EQ(single_error(with("/observe/voronoi/taps", {1, 301}), "/observe/voronoi/taps/1"),
            "tap 301 is beyond protocol.taps = 300");
  EXPECT_EQ(single_error(with("/observe/voronoi/taps", {4, 9, 4}), "/observe/voronoi/taps/2"),
            "duplicate of /observe/voronoi/taps/0");
  EXPECT_TRUE(errors_of(with("/observe/voronoi/taps", {0, 300})).empty());
  // "every K" within the protocol; against a shorter protocol.
  single_error(with("/observe/voronoi/taps", "every 301"), "/observe/voronoi/taps");
  single_error(with("/observe/gr/taps", {5, 20}, {{"protocol", {{"taps", 19}}}}), "/observe/gr/taps/1");
  // A bad protocol.taps is reported once, not again against every schedule.
  EXPECT_EQ(pointers(errors_of(with("/observe/gr/taps", {5, 20}, {{"protocol", {{"taps", "many"}}}}))),
            (std::vector<std::string>{"/protocol/taps"}));
}

TEST(SceneObserve, DisplacementsNeedAPreviousTap) {
  for (const char* name : {"displacements", "heterogeneity", "correlations"}) {
    const std::string p = std::string("/observe/") + name + "/taps";
    EXPECT_NE(single_error(with(p, {0, 5}), p + "/0").find("no previous tap"), std::string::npos) << name;
    EXPECT_TRUE(errors_of(with(p, "all")).empty()) << name;  // tap 0 is skipped
    EXPECT_TRUE(errors_of(with(p, "every 10")).empty()) << name;
  }
  EXPECT_TRUE(errors_of(with("/observe/voronoi/taps", {0})).empty());  // a static observable may take tap 0
}

TEST(SceneObserve, UnknownNamesAndFieldsAreErrors) {
  auto errors = errors_of_text(R"({"observe": {"voronoy": {}, "gr": {"rmax": 3}, "msd": {"taps": "all"},
                                   "trajectories": {"taps": [1]}}})");
  EXPECT_EQ(pointer_set(errors), (std::multiset<std::string>{"/observe/voronoy", "/observe/gr/rmax", "/observe/msd/taps",
                                                              "/observe/trajectories/taps"}))
      << listing(errors);
  for (const auto& e : errors) EXPECT_EQ(e.message, "unknown field") << e.pointer;
  single_error(with("/observe", json::array()), "/observe");
  single_error(with("/observe/gr", 5), "/observe/gr");
  single_error(with("/observe/gr", nullptr), "/observe/gr");
}

TEST(SceneObserve, ParametersAreChecked) {
  // Ranges: [lo, hi], 0 <= lo < hi.
  for (const char* p : {"/observe/voronoi/range", "/observe/forces/range", "/observe/correlations/volume_range",
                        "/observe/correlations/compression_range"}) {
    single_error(with(p, {1.0, 1.0}), p);
    single_error(with(p, {-0.1, 1.0}), p);
    single_error(with(p, {2.0, 1.0}), p);
    single_error(with(p, {1.0}), p);
    single_error(with(p, {1.0, 2.0, 3.0}), p);
    single_error(with(p, "wide"), p);
    single_error(with(p, {1.0, "2"}), std::string(p) + "/1");
    EXPECT_TRUE(errors_of(with(p, {0, 3})).empty()) << p;
  }
  // The forces' slab: "bulk" or [z_lo, z_hi] with z_lo < z_hi, any height.
  EXPECT_TRUE(errors_of(with("/observe/forces/slab", {-1.5, 0.5})).empty());
  EXPECT_TRUE(errors_of(with("/observe/forces/slab", "bulk")).empty());
  single_error(with("/observe/forces/slab", {10, 8}), "/observe/forces/slab");
  single_error(with("/observe/forces/slab", "top"), "/observe/forces/slab");
  // Distances within half the box (box.side / 2 = 5 d by default; 2.5 d for a 5 cm box).
  EXPECT_TRUE(errors_of(with("/observe/gr/r_max", 5.0)).empty());
  EXPECT_NE(single_error(with("/observe/gr/r_max", 5.01), "/observe/gr/r_max").find("box.side / (2 d) = 5"),
            std::string::npos);
  single_error(json{{"observe", {{"gr", json::object()}}}, {"box", {{"side", 5.0}}}}, "/observe/gr/r_max");
  EXPECT_TRUE(errors_of(json{{"observe", {{"gr", {{"r_max", 2.5}}}}}, {"box", {{"side", 5.0}}}}).empty());
  single_error(with("/observe/heterogeneity/cutoff", 6.0), "/observe/heterogeneity/cutoff");
  // A bad box is reported once.
  EXPECT_EQ(pointers(errors_of(with("/observe/gr/r_max", 50.0, {{"box", {{"side", -1.0}}}}))),
            (std::vector<std::string>{"/box/side"}));
  // Fractions in (0, 1], distinct, at least one.
  single_error(with("/observe/heterogeneity/fractions", {0.1, 0.0}), "/observe/heterogeneity/fractions/1");
  single_error(with("/observe/heterogeneity/fractions", {1.5}), "/observe/heterogeneity/fractions/0");
  single_error(with("/observe/heterogeneity/fractions", {0.1, 0.1}), "/observe/heterogeneity/fractions/1");
  single_error(with("/observe/heterogeneity/fractions", {0.1, "x"}), "/observe/heterogeneity/fractions/1");
  single_error(with("/observe/heterogeneity/fractions", json::array()), "/observe/heterogeneity/fractions");
  EXPECT_TRUE(errors_of(with("/observe/heterogeneity/fractions", {1.0})).empty());
  // The msd's waiting time below protocol.taps.
  EXPECT_TRUE(errors_of(with("/observe/msd/waiting_taps", 299)).empty());
  single_error(with("/observe/msd/waiting_taps", 300), "/observe/msd/waiting_taps");
  single_error(json{{"observe", {{"msd", json::object()}}}, {"protocol", {{"taps", 20}}}}, "/observe/msd/waiting_taps");
  // Trajectories of grains that exist, once each.
  EXPECT_TRUE(errors_of(with("/observe/trajectories/grains", {1599, 0})).empty());
  EXPECT_EQ(single_error(with("/observe/trajectories/grains", {0, 1600}), "/observe/trajectories/grains/1"),
            "grain 1600 does not exist: grains.count is 1600 (indices 0 to count - 1)");
  single_error(with("/observe/trajectories/grains", {3, 3}), "/observe/trajectories/grains/1");
  single_error(with("/observe/trajectories/grains", {-3}), "/observe/trajectories/grains/0");
  single_error(with("/observe/trajectories/grains", {1.0}), "/observe/trajectories/grains/0");
  single_error(with("/observe/trajectories/grains", json::array()), "/observe/trajectories/grains");
  // Bins.
  single_error(with("/observe/voronoi/bins", 0), "/observe/voronoi/bins");
  single_error(with("/observe/displacements/bins", 10001), "/observe/displacements/bins");
  single_error(with("/observe/displacements/max", 0.0), "/observe/displacements/max");
}

TEST(SceneObserve, NeedsTheTapProtocol) {
  const json run = {{"protocol", {{"type", "run"}, {"duration", 1.0}}}};
  EXPECT_NE(single_error(with("/observe/voronoi", json::object(), run), "/observe").find("\"tap\""), std::string::npos);
  EXPECT_TRUE(errors_of(with("/observe", json::object(), run)).empty());
}

TEST(SceneObserve, ValidateSceneChecksBuiltScenes) {
  Scene s;
  s.observe.voronoi = engine::VoronoiObserve{engine::TapSchedule::every_k(0)};
  s.observe.gr = engine::GrObserve{engine::TapSchedule::taps({}), 1.0, 5};
  s.observe.forces = engine::ForcesObserve{};
  s.observe.forces->slab = std::array<double, 2>{std::nan(""), 1.0};
  s.observe.trajectories = engine::TrajectoriesObserve{{1, 2, 1}};
  auto errors = validate_scene(s);
  EXPECT_EQ(pointer_set(errors), (std::multiset<std::string>{"/observe/voronoi/taps", "/observe/gr/taps",
                                                              "/observe/forces/slab", "/observe/trajectories/grains/2"}))
      << listing(errors);
}

TEST(SceneObserve, TapScheduleIncludes) {
  using engine::TapSchedule;
  auto selected = [](const TapSchedule& t, int last) {
    std::vector<int> out;
    for (int n = -1; n <= last + 1; ++n)
      if (t.includes(n, last)) out.push_back(n);
    return out;
  };
  EXPECT_EQ(selected(TapSchedule::all_taps(), 4), (std::vector<int>{0, 1, 2, 3, 4}));
  EXPECT_EQ(selected(TapSchedule::last_tap(), 4), (std::vector<int>{4}));
  EXPECT_EQ(selected(TapSchedule::every_k(10), 35), (std::vector<int>{0, 10, 20, 30}));
  EXPECT_EQ(selected(TapSchedule::every_k(1), 2), (std::vector<int>{0, 1, 2}));
  EXPECT_EQ(selected(TapSchedule::taps({7, 3, 40}), 10), (std::vector<int>{3, 7}));
}

// ---- the user documentation

// docs/SCENE.md opens with "{}" written out in full, and gives examples: they must parse, and
// the full one must be the built-in defaults.
TEST(SceneDocs, ExamplesParseAndTheFullOneIsTheDefaults) {
  const auto path = std::filesystem::path(std::string(scene_schema_path())).parent_path().parent_path() / "docs" / "SCENE.md";
  std::ifstream in(path);
  ASSERT_TRUE(in.good()) << path;
  std::stringstream text;
  text << in.rdbuf();
  const std::string doc = text.str();
  std::vector<std::string> blocks;
  for (std::size_t at = doc.find("```json\n"); at != std::string::npos; at = doc.find("```json\n", at)) {
    const std::size_t begin = at + 8, end = doc.find("```", begin);
    ASSERT_NE(end, std::string::npos);
    blocks.push_back(doc.substr(begin, end - begin));
    at = end + 3;
  }
  ASSERT_GE(blocks.size(), 2u);
  expect_scenes_equal(parse_scene(blocks[0]), Scene{});
  EXPECT_EQ(json::parse(blocks[0]), scene_to_json(Scene{}));  // every field, no more
  for (const auto& b : blocks) EXPECT_TRUE(errors_of_text(b).empty()) << b << listing(errors_of_text(b));
}

// ---- the schema

TEST(SceneSchema, ParsesAndNamesEveryFieldTheParserAccepts) {
  const json schema = load_schema();
  EXPECT_EQ(schema.at("$schema"), "https://json-schema.org/draft/2020-12/schema");
  std::vector<std::pair<std::string, const json*>> properties;
  schema_properties(schema, "", properties);
  std::set<std::string> in_schema;
  for (const auto& [p, node] : properties) in_schema.insert(p);

  std::set<std::string> in_document;
  document_pointers(scene_to_json(full_scene()), "", in_document);
  // initial.from replaces the positions: no one scene has both.
  in_document.insert({"/initial/from", "/initial/from/job", "/initial/from/tap"});
  EXPECT_EQ(in_schema, in_document);
}

TEST(SceneSchema, EveryLevelIsClosedAndEveryFieldDescribed) {
  const json schema = load_schema();
  EXPECT_EQ(schema.at("additionalProperties"), false);
  std::vector<std::pair<std::string, const json*>> properties;
  schema_properties(schema, "", properties);
  for (const auto& [pointer, node] : properties) {
    EXPECT_TRUE(node->contains("description")) << pointer;
    if (node->contains("properties")) {
      EXPECT_EQ(node->value("additionalProperties", true), false) << pointer;
      EXPECT_EQ(node->value("type", ""), "object") << pointer;
    } else {
      const std::string description = node->value("description", "");
      if (pointer != "/initial/from/job") {  // required: it has none
        EXPECT_TRUE(node->contains("default")) << pointer;
        EXPECT_NE(description.find("Default"), std::string::npos) << pointer;
      }
      EXPECT_EQ(description.front(), '[') << pointer << ": the description starts with the unit";
    }
  }
}

TEST(SceneSchema, DefaultsAreTheStructDefaults) {
  const json schema = load_schema();
  Scene with_observables;  // so that the observables' defaults are written too
  with_observables.observe = every_observable();
  const json defaults = scene_to_json(with_observables);
  std::vector<std::pair<std::string, const json*>> properties;
  schema_properties(schema, "", properties);
  int compared = 0;
  for (const auto& [pointer, node] : properties) {
    if (!node->contains("default") || pointer.starts_with("/initial")) continue;
    const json& expected = defaults.at(json::json_pointer(pointer));
    const json& given = node->at("default");
    if (expected.is_number())
      EXPECT_EQ(given.get<double>(), expected.get<double>()) << pointer;
    else
      EXPECT_EQ(given, expected) << pointer;
    ++compared;
  }
  EXPECT_EQ(compared, 49 + 24);
}

// The effect registry (served at /v1/effects) names scene parameters by pointer, with defaults.
TEST(SceneSchema, EffectRegistryParametersExistWithTheirDefaults) {
  const json defaults = scene_to_json(Scene{});
  for (const auto& effect : engine::effect_registry()) {
    for (const auto& param : effect.params) {
      const json::json_pointer pointer{std::string(param.pointer)};
      ASSERT_TRUE(defaults.contains(pointer)) << effect.name << ": " << param.pointer;
      const json given = json::parse(param.default_text);
      const json& expected = defaults.at(pointer);
      if (expected.is_number())
        EXPECT_NEAR(given.get<double>(), expected.get<double>(), 1e-9 * std::abs(expected.get<double>()))
            << param.pointer;
      else
        EXPECT_EQ(given, expected) << param.pointer;
    }
  }
}

TEST(SceneSchema, EnumsMatchTheParser) {
  const json schema = load_schema();
  std::vector<std::pair<std::string, const json*>> properties;
  schema_properties(schema, "", properties);
  int enums = 0;
  for (const auto& [pointer, node] : properties) {
    if (!node->contains("enum")) continue;
    ++enums;
    for (const auto& value : node->at("enum")) {
      auto errors = errors_of(with(pointer, value, pointer == "/protocol/type" ? with("/protocol/duration", 1.0) : json::object()));
      EXPECT_TRUE(errors.empty()) << pointer << " = " << value.dump() << "\n" << listing(errors);
    }
    single_error(with(pointer, "not-a-value"), pointer);
  }
  EXPECT_EQ(enums, 6);
  // The contact laws' names are the registry's.
  const json& laws = schema.at("properties").at("contact").at("properties").at("law").at("enum");
  EXPECT_EQ(laws.get<std::vector<std::string>>(),
            std::vector<std::string>(engine::ContactLaws::names.begin(), engine::ContactLaws::names.end()));
  // The effects' names are the registry's.
  std::vector<std::string> registry;
  for (const auto& e : engine::effect_registry()) registry.emplace_back(e.name);
  EXPECT_EQ(schema.at("properties").at("effects").at("items").at("enum").get<std::vector<std::string>>(), registry);
}

// The schedule strings the schema allows are those the parser reads (K within protocol.taps).
TEST(SceneSchema, ScheduleFormsMatchTheParser) {
  const json schema = load_schema();
  const json& one_of = schema.at("$defs").at("schedule").at("oneOf");
  ASSERT_EQ(one_of.size(), 3u);
  const auto words = one_of.at(1).at("enum").get<std::vector<std::string>>();
  const std::regex every(one_of.at(2).at("pattern").get<std::string>());
  for (const std::string text : {"all", "last", "every 1", "every 10", "every 300", "every", "every 0", "every 01",
                                 "every -1", "every +5", "every 1.5", "every  2", " every 2", "every 2 ", "ALL",
                                 "Last", "every 1e2", "first", ""}) {
    const bool in_schema = std::find(words.begin(), words.end(), text) != words.end() || std::regex_match(text, every);
    EXPECT_EQ(errors_of(with("/observe/voronoi/taps", text)).empty(), in_schema) << "\"" << text << "\"";
  }
  // Every schedule field refers to it.
  std::vector<std::pair<std::string, const json*>> properties;
  schema_properties(schema, "", properties);
  int schedules = 0;
  for (const auto& [pointer, node] : properties)
    if (pointer.starts_with("/observe/") && pointer.ends_with("/taps")) {
      EXPECT_EQ(node->value("$ref", ""), "#/$defs/schedule") << pointer;
      ++schedules;
    }
  EXPECT_EQ(schedules, 6);
}

TEST(SceneSchema, TypesAndBoundsMatchTheValidator) {
  const json schema = load_schema();
  std::vector<std::pair<std::string, const json*>> properties;
  schema_properties(schema, "", properties);
  // Inside the bound these fields meet a consistency check instead (tested above): a tiny box
  // side fails 2 (1 + skin) d, ten million grains do not fit the default box.
  // Zero gravity is fine for a run but not for the default tap protocol.
  // The msd's waiting time must also be below protocol.taps. A diameter of 5e-324 cm gives an
  // inertia m d^2 / 10 of 0 (the scales the engine steps with, tested above).
  const std::set<std::string> consistency_bound = {"/box/side", "/grains/count", "/gravity/acceleration",
                                                   "/observe/msd/waiting_taps", "/grains/diameter"};
  int bounds = 0;
  for (const auto& [pointer, node] : properties) {
    // initial.from's other fields are read with its required job.
    const json base = pointer.starts_with("/initial/from/") && pointer != "/initial/from/job"
                          ? with("/initial/from/job", 1)
                          : json::object();
    auto with_base = [&](std::string_view p, json v) { return with(p, std::move(v), base); };
    const std::string type = node->value("type", "");
    if (type == "boolean") {
      single_error(with_base(pointer, 0), pointer);
      continue;
    }
    if ((type != "number" && type != "integer") || pointer == "/seed") continue;
    const bool integer = type == "integer";
    single_error(with_base(pointer, "1"), pointer);
    if (integer) single_error(with_base(pointer, 1.5), pointer);
    auto inside_ok = [&](json v) {
      if (consistency_bound.contains(pointer)) return;
      auto errors = errors_of(with_base(pointer, v));
      EXPECT_EQ(errors_at(errors, pointer), 0) << pointer << " = " << v.dump() << "\n" << listing(errors);
    };
    auto step = [&](double v, double towards) -> json {
      if (integer) return static_cast<std::int64_t>(v + (towards > v ? 1 : -1));
      return std::nextafter(v, towards);
    };
    auto as_json = [&](double v) -> json { return integer ? json(static_cast<std::int64_t>(v)) : json(v); };
    constexpr double kInf = std::numeric_limits<double>::infinity();
    if (node->contains("minimum")) {
      const double m = node->at("minimum").get<double>();
      inside_ok(as_json(m));
      single_error(with_base(pointer, step(m, -kInf)), pointer);
      ++bounds;
    }
    if (node->contains("exclusiveMinimum")) {
      const double m = node->at("exclusiveMinimum").get<double>();
      single_error(with_base(pointer, as_json(m)), pointer);
      inside_ok(step(m, kInf));
      ++bounds;
    }
    if (node->contains("maximum")) {
      const double m = node->at("maximum").get<double>();
      inside_ok(as_json(m));
      single_error(with_base(pointer, step(m, kInf)), pointer);
      ++bounds;
    }
    if (node->contains("exclusiveMaximum")) {
      const double m = node->at("exclusiveMaximum").get<double>();
      single_error(with_base(pointer, as_json(m)), pointer);
      inside_ok(step(m, -kInf));
      ++bounds;
    }
  }
  EXPECT_GE(bounds, 40);
}

}  // namespace
}  // namespace taplab::api

namespace taplab::api {
namespace {

// Sizes that would exhaust the engine's memory or the store are refused at submission, with the
// bound in the message, instead of failing in the preparation (a box of 1e308 cm once failed
// there with "grain fell through the floor", one of 1e6 cm with std::bad_alloc).
TEST(SceneSizes, WhatTheEngineCannotAllocateIsRefusedWithItsBound) {
  for (const double side : {1e308, 1e6, 1001.0}) {
    const std::string m = single_error(with("/box/side", side), "/box/side");
    EXPECT_NE(m.find("at most 1000 d"), std::string::npos) << side << ": " << m;
  }
  {
    json doc = with("/box/side", 1000.0);  // the bound itself is fine
    EXPECT_EQ(errors_at(errors_of(doc), "/box/side"), 0) << listing(errors_of(doc));
  }
  for (const double height : {1e300, 2e6}) {
    const std::string m = single_error(with("/box/max_height", height), "/box/max_height");
    EXPECT_NE(m.find("at most 1e6 d"), std::string::npos) << m;
  }
  // Ten million grains x 10^4 taps x 1 realization: 2.4 TB of positions.
  json big = with("/protocol/taps", 10000);
  big["grains"]["count"] = 10'000'000;
  big["box"]["side"] = 1000.0;
  const auto errors = errors_of(big);
  ASSERT_EQ(errors_at(errors, "/protocol/taps"), 1) << listing(errors);
  for (const auto& e : errors) {
    if (e.pointer == "/protocol/taps") {
      EXPECT_NE(e.message.find("more than a job may store (1 TiB)"), std::string::npos);
    }
  }
  // The paper's full scene stores 1600 x 301 x 32 x 24 bytes = 370 MB: fine.
  EXPECT_TRUE(errors_of(with("/realizations", 32)).empty()) << listing(errors_of(with("/realizations", 32)));
}

}  // namespace
}  // namespace taplab::api
