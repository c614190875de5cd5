// Sweeps (POST/GET/DELETE /v1/sweeps, summary, plots) and jobs that start from another job's
// stored pack (initial.from), against an in-process Service.
#include <set>

#include "store/store.hpp"
#include "tests/http/helpers.hpp"

namespace taplab::server::test {
namespace {

// The suites that run on every backend (tests/http/helpers.hpp).
class Sweeps : public ServiceTest {};
class StoredPack : public ServiceTest {};
TAPLAB_ON_EVERY_BACKEND(Sweeps);
TAPLAB_ON_EVERY_BACKEND(StoredPack);

json sweep_body(const json& scene, const json& axes) { return {{"scene", scene}, {"axes", axes}}; }

std::vector<std::int64_t> child_ids(const json& sweep) {
  std::vector<std::int64_t> ids;
  for (const auto& j : sweep.at("jobs")) ids.push_back(j.at("job"));
  return ids;
}

std::string wait_sweep(int port, std::int64_t id, double seconds) {
  std::string status;
  wait_until(
      [&] {
        status = http_get(port, "/v1/sweeps/" + std::to_string(id)).doc.value("status", "");
        return status == "done" || status == "failed" || status == "cancelled";
      },
      seconds, std::chrono::milliseconds(100));
  return status;
}

TEST_P(Sweeps, ASweepIsTheProductOfItsAxesAndEachChildAnOrdinaryJob) {
  LiveService svc(serve_options(2), fresh_location());
  const json axes{{"/protocol/fluid_velocity", {3.0, 5.0}}, {"/seed", {1, 2}}};
  const Reply r = http_post(svc.port(), "/v1/sweeps", sweep_body(tiny_scene(2), axes).dump());
  ASSERT_EQ(r.status, 201) << r.body;
  const std::int64_t id = r.doc.at("id");
  EXPECT_EQ(r.header("Location"), "/v1/sweeps/" + std::to_string(id));
  EXPECT_EQ(r.doc.at("children"), 4);
  ASSERT_EQ(r.doc.at("jobs").size(), 4u);
  // The axes in the order of their pointers, the first varying slowest.
  const std::vector<std::pair<double, int>> want{{3.0, 1}, {3.0, 2}, {5.0, 1}, {5.0, 2}};
  for (std::size_t k = 0; k < 4; ++k) {
    const json& j = r.doc["jobs"][k];
    EXPECT_EQ(j.at("child"), k);
    EXPECT_EQ(j["point"]["/protocol/fluid_velocity"], want[k].first);
    EXPECT_EQ(j["point"]["/seed"], want[k].second);
    // Each child is an ordinary job whose scene holds its point.
    const Reply job = http_get(svc.port(), "/v1/jobs/" + std::to_string(j.at("job").get<std::int64_t>()));
    ASSERT_EQ(job.status, 200);
    EXPECT_EQ(job.doc["scene"]["protocol"]["fluid_velocity"], want[k].first);
    EXPECT_EQ(job.doc["scene"]["seed"], want[k].second);
    EXPECT_EQ(job.doc["scene"]["grains"]["count"], 40);  // the rest from the base scene
    EXPECT_TRUE(job.doc["cost"]["predicted"]["wall_seconds"].is_number());
  }
  // The whole sweep's predicted cost is the children's sum.
  ASSERT_TRUE(r.doc["prediction"]["wall_seconds"].is_number()) << r.doc["prediction"].dump();
  double sum = 0;
  for (const auto id_k : child_ids(r.doc))
    sum += http_get(svc.port(), "/v1/jobs/" + std::to_string(id_k)).doc["cost"]["predicted"]["wall_seconds"].get<double>();
  EXPECT_NEAR(r.doc["prediction"]["wall_seconds"].get<double>(), sum, 1e-9 * sum);
  EXPECT_NEAR(r.doc["prediction"]["core_hours"].get<double>(), sum / 3600, 1e-9 * sum);

  EXPECT_EQ(wait_sweep(svc.port(), id, 120), "done");
  const Reply got = http_get(svc.port(), "/v1/sweeps/" + std::to_string(id));
  EXPECT_EQ(got.doc["jobs_by_status"]["done"], 4);
  EXPECT_EQ(got.doc["progress"]["fraction"], 1.0);
  EXPECT_EQ(got.doc["scene"], tiny_scene(2));

  const Reply list = http_get(svc.port(), "/v1/sweeps");
  ASSERT_EQ(list.status, 200);
  EXPECT_EQ(list.doc["total"], 1);
  EXPECT_EQ(list.doc["sweeps"][0]["id"], id);

  const Reply s = http_get(svc.port(), "/v1/sweeps/" + std::to_string(id) + "/summary");
  ASSERT_EQ(s.status, 200) << s.body;
  ASSERT_EQ(s.doc["points"].size(), 4u);
  for (const auto& p : s.doc["points"]) {
    EXPECT_EQ(p["status"], "done");
    EXPECT_TRUE(p["fit"].is_object());
    EXPECT_TRUE(p["phi_last"]["value"].is_number());
  }
  EXPECT_TRUE(s.doc["pending"].empty());
  // One law per value of the other axis (the seed), across the two velocities.
  ASSERT_EQ(s.doc["power_laws"].size(), 2u);
  EXPECT_EQ(s.doc["power_laws"][0]["axes_held"], json({{"/seed", 1}}));
  EXPECT_EQ(s.doc["power_laws"][0]["jobs"].size(), 2u);

  const Reply plot = http_get(svc.port(), "/v1/sweeps/" + std::to_string(id) + "/plots/phi.svg");
  EXPECT_EQ(plot.status, 200);
  EXPECT_NE(plot.body.find("<svg"), std::string::npos);
  EXPECT_EQ(http_get(svc.port(), "/v1/sweeps/" + std::to_string(id) + "/plots/nothing.svg").status, 404);
  // Every child has ended: nothing to cancel.
  EXPECT_EQ(http_delete(svc.port(), "/v1/sweeps/" + std::to_string(id)).status, 409);
}

TEST_P(Sweeps, AnInvalidChildIs422NamingTheAxisAndTheChildAndNothingIsCreated) {
  LiveService svc(serve_options(1), fresh_location());
  {
    const Reply r = http_post(svc.port(), "/v1/sweeps",
                              sweep_body(tiny_scene(1), {{"/protocol/fluid_velocity", {5.0, "fast"}}}).dump());
    ASSERT_EQ(r.status, 422) << r.body;
    ASSERT_EQ(r.doc["errors"].size(), 1u) << r.body;
    const json& e = r.doc["errors"][0];
    EXPECT_EQ(e["field"], "/protocol/fluid_velocity");
    EXPECT_EQ(e["axis"], "/protocol/fluid_velocity");
    EXPECT_EQ(e["child"], 1);
    EXPECT_EQ(e["point"], json({{"/protocol/fluid_velocity", "fast"}}));
    EXPECT_EQ(r.doc["field"], "/protocol/fluid_velocity");
  }
  {
    // An axis over an object: the errors inside it are the axis's.
    const Reply r = http_post(svc.port(), "/v1/sweeps",
                              sweep_body(tiny_scene(1), {{"/grains", {json{{"count", 40}}, json{{"count", -3}}}}}).dump());
    ASSERT_EQ(r.status, 422) << r.body;
    EXPECT_EQ(r.doc["errors"][0]["field"], "/grains/count");
    EXPECT_EQ(r.doc["errors"][0]["axis"], "/grains");
    EXPECT_EQ(r.doc["errors"][0]["child"], 1);
  }
  {
    // An error of the base scene, shared by every child, is listed once, with no axis.
    json scene = tiny_scene(1);
    scene["contact"] = {{"restitution", 7}};
    const Reply r = http_post(svc.port(), "/v1/sweeps",
                              sweep_body(scene, {{"/protocol/fluid_velocity", {1.0, 2.0, 3.0}}}).dump());
    ASSERT_EQ(r.status, 422) << r.body;
    ASSERT_EQ(r.doc["errors"].size(), 1u) << r.body;
    EXPECT_EQ(r.doc["errors"][0]["field"], "/contact/restitution");
    EXPECT_TRUE(r.doc["errors"][0]["axis"].is_null());
    EXPECT_EQ(r.doc["errors"][0]["child"], 0);
  }
  // The request's own fields.
  const std::vector<std::pair<json, std::string>> bad{
      {json{{"scene", tiny_scene(1)}}, "/axes"},
      {json{{"scene", tiny_scene(1)}, {"axes", json::object()}}, "/axes"},
      {json{{"scene", tiny_scene(1)}, {"axes", {{"protocol/taps", {1, 2}}}}}, "/axes/protocol~1taps"},
      {json{{"scene", tiny_scene(1)}, {"axes", {{"/protocol/taps", json::array()}}}}, "/axes/~1protocol~1taps"},
      {json{{"scene", tiny_scene(1)}, {"axes", {{"/protocol/taps", {1, 1}}}}}, "/axes/~1protocol~1taps/1"},
      {json{{"scene", tiny_scene(1)}, {"axes", {{"/protocol", {json::object()}}, {"/protocol/taps", {1}}}}},
       "/axes/~1protocol~1taps"},
      {json{{"scene", 3}, {"axes", {{"/seed", {1}}}}}, "/scene"},
      {json{{"scene", tiny_scene(1)}, {"axes", {{"/seed", {1}}}}, {"name", "x"}}, "/name"},
      {json{{"scene", tiny_scene(1)}, {"axes", {{"/seed", json::array()}}}}, "/axes/~1seed"},
  };
  for (const auto& [body, field] : bad) {
    const Reply r = http_post(svc.port(), "/v1/sweeps", body.dump());
    EXPECT_EQ(r.status, 422) << body.dump() << ": " << r.body;
    EXPECT_EQ(r.doc.value("field", ""), field) << body.dump() << ": " << r.body;
  }
  // Too many children.
  json many = json::array();
  for (int k = 0; k < 40; ++k) many.push_back(k + 1);
  const Reply r = http_post(svc.port(), "/v1/sweeps",
                            sweep_body(tiny_scene(1), {{"/seed", many}, {"/protocol/taps", many}}).dump());
  EXPECT_EQ(r.status, 422) << r.body;
  EXPECT_EQ(r.doc.value("field", ""), "/axes");
  EXPECT_EQ(http_post(svc.port(), "/v1/sweeps", "{\"scene\": ").status, 400);
  EXPECT_EQ(http_get(svc.port(), "/v1/jobs").doc.at("total"), 0);
  EXPECT_EQ(http_get(svc.port(), "/v1/sweeps").doc.at("total"), 0);
}

TEST_P(Sweeps, AFullQueueRefusesTheWholeSweep) {
  LiveService svc(serve_options(0, 3), fresh_location());  // no workers: everything stays queued
  const Reply r = http_post(svc.port(), "/v1/sweeps", sweep_body(tiny_scene(1), {{"/seed", {1, 2, 3, 4}}}).dump());
  EXPECT_EQ(r.status, 503) << r.body;
  EXPECT_EQ(http_get(svc.port(), "/v1/jobs").doc.at("total"), 0);
  EXPECT_EQ(http_post(svc.port(), "/v1/sweeps", sweep_body(tiny_scene(1), {{"/seed", {1, 2, 3}}}).dump()).status, 201);
}

TEST_P(Sweeps, DeleteCancelsEveryChildThatHasNotEnded) {
  LiveService svc(serve_options(1), fresh_location());
  const Reply r = http_post(svc.port(), "/v1/sweeps", sweep_body(tiny_scene(300), {{"/seed", {1, 2, 3}}}).dump());
  ASSERT_EQ(r.status, 201) << r.body;
  const std::int64_t id = r.doc.at("id");
  EXPECT_EQ(http_get(svc.port(), "/v1/sweeps/" + std::to_string(id) + "/plots/phi.svg").status, 409);
  const Reply c = http_delete(svc.port(), "/v1/sweeps/" + std::to_string(id));
  EXPECT_EQ(c.status, 202) << c.body;
  EXPECT_EQ(wait_sweep(svc.port(), id, 60), "cancelled");
  for (const auto job : child_ids(r.doc)) EXPECT_EQ(wait_ended(svc.port(), job, 30), "cancelled");
  EXPECT_EQ(http_get(svc.port(), "/v1/sweeps/99").status, 404);
  EXPECT_EQ(http_delete(svc.port(), "/v1/sweeps/99").status, 404);
  EXPECT_EQ(http_get(svc.port(), "/v1/sweeps/99/summary").status, 404);
}

TEST_P(Sweeps, TheClientFollowsEveryChildAndPrintsTheSummary) {
  LiveService svc(serve_options(2), fresh_location());
  const std::string file = svc.dir().file("sweep.json");
  write_text(file, sweep_body(tiny_scene(2), {{"/protocol/fluid_velocity", {3.0, 5.0}}}).dump());
  Child client({taplab_binary(), "sweep", file, "--server", "http://127.0.0.1:" + std::to_string(svc.port()),
                "--follow"},
               svc.dir().file("client.log"));
  const auto status = client.wait_exit(120);
  ASSERT_TRUE(status.has_value()) << client.log();
  EXPECT_TRUE(WIFEXITED(*status) && WEXITSTATUS(*status) == 0) << client.log();
  const std::string log = client.log();
  EXPECT_NE(log.find("submitted sweep 1: 2 jobs; predicted"), std::string::npos) << log;
  // A line per child as it moves, the last saying done.
  EXPECT_NE(log.find("sweep 1 child 0 job 1 done      100.0% (3/3 records)  /protocol/fluid_velocity=3.0"),
            std::string::npos) << log;
  EXPECT_NE(log.find("sweep 1 child 1 job 2 done      100.0% (3/3 records)  /protocol/fluid_velocity=5.0"),
            std::string::npos) << log;
  EXPECT_NE(log.find("sweep 1 done"), std::string::npos) << log;
  EXPECT_NE(log.find("# across V, holding nothing else:"), std::string::npos) << log;
  // An invalid sweep: exit 2, each problem with its child and axis.
  write_text(file, sweep_body(tiny_scene(2), {{"/protocol/pulse_duration", {0.01, -1.0}}}).dump());
  Child bad({taplab_binary(), "sweep", file, "--server", "http://127.0.0.1:" + std::to_string(svc.port())},
            svc.dir().file("bad.log"));
  const auto bad_status = bad.wait_exit(30);
  ASSERT_TRUE(bad_status.has_value());
  EXPECT_TRUE(WIFEXITED(*bad_status) && WEXITSTATUS(*bad_status) == 2) << bad.log();
  EXPECT_NE(bad.log().find("child 1 (/protocol/pulse_duration=-1.0), axis /protocol/pulse_duration"),
            std::string::npos) << bad.log();
}

// ---- initial.from

TEST_P(StoredPack, AJobStartsFromTheStoredPackOfEachRealizationOfAnother) {
  LiveService svc(serve_options(2), fresh_location());
  const std::int64_t a = submit(svc.port(), tiny_scene(2, 2));
  ASSERT_EQ(wait_ended(svc.port(), a, 120), "done");
  json b_scene = tiny_scene(1, 2, /*seed=*/9);
  b_scene["initial"] = {{"from", {{"job", a}, {"tap", 2}}}};
  const Reply b = http_post(svc.port(), "/v1/jobs", b_scene.dump());
  ASSERT_EQ(b.status, 201) << b.body;
  EXPECT_EQ(b.doc["scene"]["initial"]["from"], json({{"job", a}, {"tap", 2}}));
  const std::int64_t b_id = b.doc.at("id");
  ASSERT_EQ(wait_ended(svc.port(), b_id, 120), "done");
  const auto opened = store::open_store(svc.db());
  store::Store& st = *opened;
  for (int r = 0; r < 2; ++r) {
    // Tap 0 is the stored pack, bit for bit, on the stored floor.
    EXPECT_EQ(*st.positions(b_id, r, 0), *st.positions(a, r, 2)) << "realization " << r;
    EXPECT_EQ(*st.floor(b_id, r), *st.floor(a, r)) << "realization " << r;
    EXPECT_EQ(st.taps(b_id, r, 0, 0).at(0).phi, st.taps(a, r, 2, 2).at(0).phi);
    EXPECT_EQ(st.taps(b_id, r, 0, 0).at(0).settle_steps, 0);
  }
  // A sweep whose base scene starts from the stored pack: every child does.
  json base = tiny_scene(1, 2);
  base["initial"] = {{"from", {{"job", a}}}};
  const Reply s = http_post(svc.port(), "/v1/sweeps", sweep_body(base, {{"/protocol/fluid_velocity", {3.0, 5.0}}}).dump());
  ASSERT_EQ(s.status, 201) << s.body;
  ASSERT_EQ(wait_sweep(svc.port(), s.doc.at("id"), 120), "done");
  for (const auto child : child_ids(s.doc))
    for (int r = 0; r < 2; ++r) EXPECT_EQ(*st.positions(child, r, 0), *st.positions(a, r, 0));
}

TEST_P(StoredPack, WhatTheStoredJobCannotGiveIs422NamingTheField) {
  LiveService svc(serve_options(1), fresh_location());
  const std::int64_t a = submit(svc.port(), tiny_scene(1, 2));
  ASSERT_EQ(wait_ended(svc.port(), a, 120), "done");
  auto from = [&](json scene, json initial) {
    scene["initial"] = initial;
    return http_post(svc.port(), "/v1/jobs", scene.dump());
  };
  const json ok{{"from", {{"job", a}}}};
  struct Case {
    json scene;
    json initial;
    std::string field;
  };
  json more_grains = tiny_scene(1, 2);
  more_grains["grains"]["count"] = 41;
  json wider = tiny_scene(1, 2);
  wider["box"]["side"] = 5.0;
  json low = tiny_scene(1, 2);
  low["box"]["max_height"] = 2.9;  // room for 40 grains, but below the stored packs' top
  const std::vector<Case> cases{
      {tiny_scene(1, 2), {{"from", {{"job", 999}}}}, "/initial/from/job"},
      {tiny_scene(1, 3), ok, "/realizations"},
      {tiny_scene(1, 2), {{"from", {{"job", a}, {"tap", 5}}}}, "/initial/from/tap"},
      {more_grains, ok, "/grains/count"},
      {wider, ok, "/box/side"},
      {low, ok, "/box/max_height"},
      {tiny_scene(1, 2), {{"from", {{"tap", 0}}}}, "/initial/from/job"},
      {tiny_scene(1, 2), {{"from", {{"job", a}}}, {"positions", {{1, 1, 1}}}}, "/initial/positions"},
      {tiny_scene(1, 2), {{"from", {{"job", 0}}}}, "/initial/from/job"},
  };
  for (const auto& c : cases) {
    const Reply r = from(c.scene, c.initial);
    EXPECT_EQ(r.status, 422) << c.initial.dump() << ": " << r.body;
    EXPECT_EQ(r.doc.value("field", ""), c.field) << c.initial.dump() << ": " << r.body;
  }
  // A job still running has no pack after a tap it has not reached.
  const std::int64_t running = submit(svc.port(), tiny_scene(300));
  wait_job(svc.port(), running, [](const json& j) { return j.value("status", "") == "running"; }, 30);
  const Reply r = from(tiny_scene(1), {{"from", {{"job", running}, {"tap", 250}}}});
  EXPECT_EQ(r.status, 422) << r.body;
  EXPECT_EQ(r.doc.value("field", ""), "/initial/from/tap");
  EXPECT_NE(r.doc.value("detail", "").find("running"), std::string::npos) << r.body;
  EXPECT_EQ(http_delete(svc.port(), "/v1/jobs/" + std::to_string(running)).status, 202);
}

}  // namespace
}  // namespace taplab::server::test
