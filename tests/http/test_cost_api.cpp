// A job's predicted cost (before it runs, with its basis), its measured cost and its accuracy
// indicators (after), checked against the engine's own definitions and the tap records.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "api/scene_json.hpp"
#include "engine/simulation.hpp"
#include "tests/http/helpers.hpp"

namespace taplab::server::test {
namespace {

engine::Model model_of(const json& scene) { return engine::derive_model(api::parse_scene(scene.dump())); }

class HttpCost : public ServiceTest {};  // on every backend (tests/http/helpers.hpp)
TAPLAB_ON_EVERY_BACKEND(HttpCost);

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

TEST_P(HttpCost, PredictedBeforeTheRunMeasuredAfter) {
  LiveService svc(serve_options(1), fresh_location());
  const int port = svc.port();
  const json scene = tiny_scene(3, 1);
  const engine::Model md = model_of(scene);

  // The 201 shows the job queued, with its prediction and nothing measured yet.
  const Reply created = http_post(port, "/v1/jobs", scene.dump());
  ASSERT_EQ(created.status, 201) << created.body;
  const std::int64_t id = created.doc["id"].get<std::int64_t>();
  EXPECT_EQ(created.doc["status"], "queued");
  const json p = created.doc["cost"]["predicted"];
  ASSERT_TRUE(p.is_object()) << created.body;
  EXPECT_TRUE(created.doc["cost"]["measured"].is_null());
  // The pulse is exact, as the engine counts it; nothing in this store to go by for the settling.
  EXPECT_EQ(p["pulse_steps"], std::llround(0.01 / md.dt));
  EXPECT_DOUBLE_EQ(p["dt"].get<double>(), md.dt);
  EXPECT_EQ(p["settle_basis"]["kind"], "rough");
  EXPECT_EQ(p["preparation_basis"]["kind"], "rough");
  EXPECT_EQ(p["throughput_basis"]["kind"], "calibration");
  EXPECT_FALSE(p["throughput_basis"]["detail"].get<std::string>().empty());
  const double rate = p["particle_steps_per_second"].get<double>();
  EXPECT_GT(rate, 0.0);
  EXPECT_EQ(p["steps_per_tap"].get<std::int64_t>(),
            p["pulse_steps"].get<std::int64_t>() + p["settle_steps"].get<std::int64_t>());
  EXPECT_NEAR(p["wall_seconds_per_tap"].get<double>(), p["steps_per_tap"].get<double>() * 40 / rate, 1e-12);
  const double per_realization =
      p["wall_seconds_preparation"].get<double>() + 3 * p["wall_seconds_per_tap"].get<double>();
  EXPECT_NEAR(p["wall_seconds"].get<double>(), per_realization, 1e-9);
  EXPECT_NEAR(p["elapsed_seconds"].get<double>(), per_realization, 1e-9);
  // Accuracy known before the run: dt/t_c, and the restitution the integrator gives at this dt,
  // which exceeds e by at most gamma_n dt (the dashpot impulse of the step that separates).
  const json& acc = created.doc["accuracy"];
  EXPECT_DOUBLE_EQ(acc["dt_over_collision_time"].get<double>(), 0.02);
  const double e = acc["restitution"]["integrated"].get<double>();
  EXPECT_GE(e, 0.8);
  EXPECT_LE(e - 0.8, md.gamma_n * md.dt);
  EXPECT_TRUE(acc["max_overlap"].is_null());

  ASSERT_EQ(wait_ended(port, id, 120), "done");
  const Reply job = http_get(port, "/v1/jobs/" + std::to_string(id));
  const Reply taps = http_get(port, "/v1/jobs/" + std::to_string(id) + "/taps");
  ASSERT_EQ(taps.doc["taps"].size(), 4u);
  double steps = 0, wall = 0, all_steps = 0, all_wall = 0, overlap = 0;
  std::vector<double> settle_times;
  for (const auto& t : taps.doc["taps"]) {
    const double s = t["pulse_steps"].get<double>() + t["settle_steps"].get<double>();
    all_steps += s;
    all_wall += t["wall_seconds"].get<double>();
    overlap = std::max(overlap, t["max_overlap"].get<double>());
    if (t["tap"] == 0) continue;
    steps += s;
    wall += t["wall_seconds"].get<double>();
    settle_times.push_back(t["settle_time"].get<double>());
  }
  const json m = job.doc["cost"]["measured"];
  ASSERT_TRUE(m.is_object()) << job.body;
  EXPECT_EQ(m["taps"], 3);
  EXPECT_DOUBLE_EQ(m["steps_per_tap"].get<double>(), steps / 3);
  EXPECT_DOUBLE_EQ(m["pulse_steps_per_tap"].get<double>(), p["pulse_steps"].get<double>());
  EXPECT_NEAR(m["wall_seconds_per_tap"].get<double>(), wall / 3, 1e-12);
  EXPECT_NEAR(m["particle_steps_per_second"].get<double>(), 40 * all_steps / all_wall, 1e-6 * 40 * all_steps / all_wall);
  EXPECT_NEAR(m["versus_prediction"]["steps_per_tap"].get<double>(), steps / 3 / p["steps_per_tap"].get<double>(), 1e-12);
  EXPECT_DOUBLE_EQ(job.doc["accuracy"]["max_overlap"].get<double>(), overlap);
  EXPECT_GT(overlap, 0.0);
  // The prediction made at submission is kept as it was.
  EXPECT_EQ(job.doc["cost"]["predicted"], p);

  // The next job of the same grains and rest criterion goes by the first one's taps, and this
  // machine's throughput by its taps.
  const Reply again = http_post(port, "/v1/jobs", scene.dump());
  ASSERT_EQ(again.status, 201);
  const json q = again.doc["cost"]["predicted"];
  EXPECT_EQ(q["settle_basis"]["kind"], "history");
  EXPECT_EQ(q["settle_basis"]["jobs"], json({id}));
  EXPECT_EQ(q["settle_basis"]["taps"], 3);
  EXPECT_EQ(q["settle_steps"], std::llround(median(settle_times) / md.dt));
  EXPECT_EQ(q["preparation_basis"]["kind"], "history");
  EXPECT_EQ(q["throughput_basis"]["kind"], "store");
  EXPECT_NEAR(q["particle_steps_per_second"].get<double>(), 40 * all_steps / all_wall, 1e-6 * 40 * all_steps / all_wall);
  EXPECT_EQ(http_delete(port, "/v1/jobs/" + again.doc["id"].dump()).status, 202);

  // Another grain count or another rest criterion has no history here.
  json other = scene;
  other["grains"]["count"] = 41;
  const Reply more = http_post(port, "/v1/jobs", other.dump());
  EXPECT_EQ(more.doc["cost"]["predicted"]["settle_basis"]["kind"], "rough");
  EXPECT_EQ(more.doc["cost"]["predicted"]["throughput_basis"]["kind"], "store");  // any grain count
  EXPECT_NE(more.doc["cost"]["predicted"]["throughput_basis"]["detail"].get<std::string>().find("none with 41"),
            std::string::npos);
  http_delete(port, "/v1/jobs/" + more.doc["id"].dump());
  json strict = scene;
  strict["protocol"]["rest_criterion"] = "strict";
  const Reply s = http_post(port, "/v1/jobs", strict.dump());
  EXPECT_EQ(s.doc["cost"]["predicted"]["settle_basis"]["kind"], "rough");
  http_delete(port, "/v1/jobs/" + s.doc["id"].dump());

  // Halving dt halves the integrator's restitution error (first order, PHYSICS.md §6).
  json fine = scene;
  fine["integrator"] = {{"dt_fraction", 0.01}};
  const Reply f = http_post(port, "/v1/jobs", fine.dump());
  const double e_fine = f.doc["accuracy"]["restitution"]["integrated"].get<double>();
  EXPECT_NEAR((e - 0.8) / (e_fine - 0.8), 2.0, 0.1);
  EXPECT_DOUBLE_EQ(f.doc["accuracy"]["dt_over_collision_time"].get<double>(), 0.01);
  EXPECT_EQ(f.doc["cost"]["predicted"]["pulse_steps"], std::llround(0.01 / model_of(fine).dt));
  http_delete(port, "/v1/jobs/" + f.doc["id"].dump());

  // The list carries the prediction, not the per-tap detail.
  const Reply list = http_get(port, "/v1/jobs?limit=100");
  for (const auto& j : list.doc["jobs"]) {
    EXPECT_TRUE(j["cost"]["predicted"].is_object());
    EXPECT_FALSE(j["cost"].contains("measured"));
    EXPECT_FALSE(j.contains("accuracy"));
  }
}

// A wall time is a cost only with the thread count that produced it: a daemon sharing each
// realization among two threads neither goes by the taps of one-thread workers nor calibrates
// with one thread, and its own taps say 2.
TEST_P(HttpCost, ThroughputGoesByTheWorkersThreadCount) {
  const std::string db = fresh_location();
  const json scene = tiny_scene(2, 1);
  double one_thread_rate = 0;
  {
    LiveService one(serve_options(1), db);
    const Reply r = http_post(one.port(), "/v1/jobs", scene.dump());
    ASSERT_EQ(r.status, 201) << r.body;
    EXPECT_EQ(r.doc["cost"]["predicted"]["throughput_basis"]["threads"], 1);
    ASSERT_EQ(wait_ended(one.port(), r.doc["id"].get<std::int64_t>(), 120), "done");
    const Reply taps = http_get(one.port(), "/v1/jobs/" + r.doc["id"].dump() + "/taps");
    for (const auto& t : taps.doc["taps"]) EXPECT_EQ(t["threads"], 1);
    const Reply next = http_post(one.port(), "/v1/jobs", scene.dump());
    EXPECT_EQ(next.doc["cost"]["predicted"]["throughput_basis"]["kind"], "store");
    one_thread_rate = next.doc["cost"]["predicted"]["particle_steps_per_second"].get<double>();
    http_delete(one.port(), "/v1/jobs/" + next.doc["id"].dump());
  }
  ServeOptions o = serve_options(1);
  o.threads_per_worker = 2;
  LiveService two(o, db);
  const Reply r = http_post(two.port(), "/v1/jobs", scene.dump());
  ASSERT_EQ(r.status, 201) << r.body;
  const json& basis = r.doc["cost"]["predicted"]["throughput_basis"];
  EXPECT_EQ(basis["kind"], "calibration") << basis.dump();
  EXPECT_EQ(basis["threads"], 2);
  EXPECT_NE(basis["detail"].get<std::string>().find("2 threads"), std::string::npos) << basis.dump();
  const std::int64_t id = r.doc["id"].get<std::int64_t>();
  ASSERT_EQ(wait_ended(two.port(), id, 120), "done");
  const Reply taps = http_get(two.port(), "/v1/jobs/" + std::to_string(id) + "/taps");
  ASSERT_EQ(taps.doc["taps"].size(), 3u);
  double steps = 0, wall = 0;
  for (const auto& t : taps.doc["taps"]) {
    EXPECT_EQ(t["threads"], 2);
    steps += t["pulse_steps"].get<double>() + t["settle_steps"].get<double>();
    wall += t["wall_seconds"].get<double>();
  }
  const Reply next = http_post(two.port(), "/v1/jobs", scene.dump());
  const json& p = next.doc["cost"]["predicted"];
  EXPECT_EQ(p["throughput_basis"]["kind"], "store");
  EXPECT_EQ(p["throughput_basis"]["threads"], 2);
  // Its own three taps only, not the first daemon's.
  EXPECT_NEAR(p["particle_steps_per_second"].get<double>(), 40 * steps / wall, 1e-6 * 40 * steps / wall);
  EXPECT_NE(p["particle_steps_per_second"].get<double>(), one_thread_rate);
  http_delete(two.port(), "/v1/jobs/" + next.doc["id"].dump());
}

}  // namespace
}  // namespace taplab::server::test
