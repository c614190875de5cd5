// Every endpoint of the service and every error it answers, against an in-process Service on an
// ephemeral loopback port, on each backend: a temporary SQLite file and a fresh PostgreSQL
// database (tests/http/helpers.hpp).
#include <cmath>
#include <regex>
#include <set>
#include <thread>
#include <vector>

#include "api/scene_json.hpp"
#include "tests/http/helpers.hpp"

namespace taplab::server::test {
namespace {

// A job that keeps a worker busy until it is cancelled (300 taps of ~0.1 s).
json long_scene() { return tiny_scene(300); }

std::string source_file(const std::string& relative) {
  // api::scene_schema_path() is the absolute path of api/scene.schema.json in the source tree.
  const std::filesystem::path schema(std::string(api::scene_schema_path()));
  return (schema.parent_path().parent_path() / relative).string();
}

// The suites that run on every backend (tests/http/helpers.hpp).
class HttpJobs : public ServiceTest {};
class HttpResults : public ServiceTest {};
class HttpService : public ServiceTest {};
TAPLAB_ON_EVERY_BACKEND(HttpJobs);
TAPLAB_ON_EVERY_BACKEND(HttpResults);
TAPLAB_ON_EVERY_BACKEND(HttpService);

TEST_P(HttpJobs, SubmitAnswers201WithLocationAndQueuedJob) {
  LiveService svc(serve_options(1), fresh_location());
  const json scene = tiny_scene(1);
  const Reply r = http_post(svc.port(), "/v1/jobs", scene.dump());
  ASSERT_EQ(r.status, 201) << r.body;
  const std::int64_t id = r.doc.at("id");
  EXPECT_EQ(r.header("Location"), "/v1/jobs/" + std::to_string(id));
  EXPECT_EQ(r.doc.at("status"), "queued");
  EXPECT_EQ(r.doc.at("grains"), 40);
  EXPECT_EQ(r.doc.at("realizations"), 1);
  EXPECT_EQ(r.doc.at("taps"), 1);
  EXPECT_EQ(r.doc.at("seed"), "1");  // 64-bit seeds travel as decimal text
  EXPECT_EQ(r.doc["progress"]["records_total"], 2);
  EXPECT_EQ(r.doc["progress"]["records_done"], 0);
  // The stored scene is resolved: defaults the submission left out are filled in.
  EXPECT_EQ(r.doc["scene"]["contact"]["restitution"], 0.8);
  EXPECT_EQ(r.doc["scene"]["grains"]["count"], 40);

  // The Location names the job.
  const Reply got = http_get(svc.port(), r.header("Location"));
  ASSERT_EQ(got.status, 200);
  EXPECT_EQ(got.doc.at("id"), id);
  EXPECT_EQ(wait_ended(svc.port(), id, 60), "done");
  const Reply done = http_get(svc.port(), r.header("Location"));
  EXPECT_EQ(done.doc["progress"]["records_done"], 2);
  EXPECT_EQ(done.doc["progress"]["fraction"], 1.0);
  EXPECT_GT(done.doc["cost"]["particle_steps"].get<double>(), 0);
  EXPECT_TRUE(done.doc["timings"]["finished"].is_string());
}

TEST_P(HttpJobs, BodyThatIsNotJsonIs400) {
  LiveService svc(serve_options(1), fresh_location());
  for (const std::string body : {"{\"grains\": ", "not json at all", "", "{} trailing"}) {
    const Reply r = http_post(svc.port(), "/v1/jobs", body);
    EXPECT_EQ(r.status, 400) << "body '" << body << "': " << r.body;
    EXPECT_EQ(r.doc.value("error", ""), "body is not JSON");
    EXPECT_FALSE(r.doc.value("detail", "").empty());
  }
  EXPECT_EQ(http_get(svc.port(), "/v1/jobs").doc.at("total"), 0);  // nothing was created
}

TEST_P(HttpJobs, BodyThatIsNotUtf8Is400NamingTheByte) {
  LiveService svc(serve_options(1), fresh_location());
  // A string field holding bytes that are no UTF-8 (it was a 500: the reply echoing them could
  // not be written as JSON), an overlong '/', and a lone surrogate.
  for (const std::string& body : {std::string("{\"grains\": {\"count\": \"\xff\xfe\"}}"),
                                 std::string("{\"name\": \"\xc0\xaf\"}"),
                                 std::string("{\"name\": \"\xed\xa0\x80\"}")}) {
    const Reply r = http_post(svc.port(), "/v1/jobs", body);
    EXPECT_EQ(r.status, 400) << r.body;
    EXPECT_EQ(r.doc.value("error", ""), "body is not UTF-8") << r.body;
    EXPECT_NE(r.doc.value("detail", "").find("byte "), std::string::npos) << r.body;
  }
  // Well-formed UTF-8 in an invalid field is a scene error, echoed intact.
  const Reply ok = http_post(svc.port(), "/v1/jobs", "{\"grains\": {\"count\": \"\xce\xa6\"}}");
  EXPECT_EQ(ok.status, 422) << ok.body;
  EXPECT_EQ(http_get(svc.port(), "/v1/jobs").doc.at("total"), 0);
}

TEST_P(HttpJobs, InvalidSceneIs422ListingEveryProblemWithItsPointer) {
  LiveService svc(serve_options(1), fresh_location());
  const json bad = {{"grains", {{"count", -5}}},
                    {"contact", {{"restitution", 1.5}}},
                    {"protocol", {{"taps", -1}}},
                    {"no_such_field", 1}};
  const Reply r = http_post(svc.port(), "/v1/jobs", bad.dump());
  ASSERT_EQ(r.status, 422) << r.body;
  EXPECT_EQ(r.doc.at("error"), "invalid scene");
  std::set<std::string> fields;
  for (const auto& e : r.doc.at("errors")) {
    fields.insert(e.at("field").get<std::string>());
    EXPECT_FALSE(e.at("detail").get<std::string>().empty());
  }
  for (const char* f : {"/grains/count", "/contact/restitution", "/protocol/taps", "/no_such_field"})
    EXPECT_TRUE(fields.count(f)) << "no error for " << f << " in " << r.body;
  // The first problem is repeated at the top level, as every error body has field and detail.
  EXPECT_EQ(r.doc.at("field"), r.doc["errors"][0]["field"]);
  EXPECT_EQ(r.doc.at("detail"), r.doc["errors"][0]["detail"]);

  // Valid JSON that is not an object is a scene error too.
  EXPECT_EQ(http_post(svc.port(), "/v1/jobs", "[1, 2]").status, 422);
  // Duplicate keys: `taplab validate` rejects them, so must the service.
  const Reply dup = http_post(svc.port(), "/v1/jobs", R"({"seed": 1, "seed": 2})");
  EXPECT_EQ(dup.status, 422) << dup.body;
  EXPECT_EQ(dup.doc.value("field", ""), "/seed");
  // A number beyond a double cannot be read: the client's mistake (400), not a 500 as it was.
  const Reply huge = http_post(svc.port(), "/v1/jobs", R"({"seed": 1e999})");
  EXPECT_EQ(huge.status, 400) << huge.body;
  EXPECT_NE(huge.doc.value("detail", "").find("1e999"), std::string::npos);
  EXPECT_EQ(http_get(svc.port(), "/v1/jobs").doc.at("total"), 0);
}

TEST_P(HttpJobs, BodyOverTheLimitIs413) {
  LiveService svc(serve_options(1, 1000, /*max_body=*/512), fresh_location());
  std::string body = tiny_scene(1).dump();
  body.insert(1, std::string(2000, ' '));  // still a valid scene, but too long
  const Reply r = http_post(svc.port(), "/v1/jobs", body);
  EXPECT_EQ(r.status, 413) << r.body;
  EXPECT_EQ(r.doc.value("error", ""), "body too large");
  EXPECT_NE(r.doc.value("detail", "").find("limit of 512 bytes"), std::string::npos) << r.body;
  // Under the limit it is accepted.
  EXPECT_EQ(http_post(svc.port(), "/v1/jobs", tiny_scene(1).dump()).status, 201);
}

TEST_P(HttpJobs, AFormEncodedSceneOverTheFormLimitIsToldToComeAsJson) {
  LiveService svc(serve_options(1), fresh_location());
  std::string body = tiny_scene(1).dump();
  body.insert(1, std::string(10000, ' '));  // a valid scene, over the library's 8 KB for forms
  const Reply r = http_post(svc.port(), "/v1/jobs", body, "application/x-www-form-urlencoded");
  EXPECT_EQ(r.status, 413) << r.body;
  EXPECT_NE(r.doc.value("detail", "").find("Content-Type: application/json"), std::string::npos) << r.body;
  EXPECT_EQ(http_post(svc.port(), "/v1/jobs", body).status, 201);  // the same scene as JSON
}

TEST_P(HttpJobs, FullQueueIs503) {
  LiveService svc(serve_options(/*workers=*/1, /*max_queued=*/1), fresh_location());
  const std::int64_t a = submit(svc.port(), long_scene());
  ASSERT_EQ(wait_job(svc.port(), a, [](const json& j) { return j["status"] == "running"; }, 30),
            "running");
  // The only worker is busy with a: b waits, and fills the queue.
  const std::int64_t b = submit(svc.port(), tiny_scene(1));
  const Reply c = http_post(svc.port(), "/v1/jobs", tiny_scene(1).dump());
  EXPECT_EQ(c.status, 503) << c.body;
  EXPECT_EQ(c.doc.value("error", ""), "queue full");
  EXPECT_EQ(http_get(svc.port(), "/v1/jobs").doc.at("total"), 2);
  EXPECT_EQ(http_delete(svc.port(), "/v1/jobs/" + std::to_string(b)).status, 202);
  EXPECT_EQ(http_delete(svc.port(), "/v1/jobs/" + std::to_string(a)).status, 202);
  EXPECT_EQ(wait_ended(svc.port(), a, 30), "cancelled");
  // With the queue empty again, a submission is accepted.
  EXPECT_EQ(http_post(svc.port(), "/v1/jobs", tiny_scene(1).dump()).status, 201);
}

TEST_P(HttpJobs, ListFiltersByStatusPagesAndCounts) {
  LiveService svc(serve_options(1), fresh_location());
  const int port = svc.port();
  const std::int64_t a = submit(port, tiny_scene(1));
  ASSERT_EQ(wait_ended(port, a, 60), "done");
  const std::int64_t b = submit(port, long_scene());
  ASSERT_EQ(wait_job(port, b, [](const json& j) { return j["status"] == "running"; }, 30),
            "running");
  const std::int64_t c = submit(port, tiny_scene(1));
  const std::int64_t d = submit(port, tiny_scene(1));

  auto ids = [](const Reply& r) {
    std::vector<std::int64_t> out;
    for (const auto& j : r.doc.at("jobs")) out.push_back(j.at("id"));
    return out;
  };
  const Reply all = http_get(port, "/v1/jobs");
  ASSERT_EQ(all.status, 200);
  EXPECT_EQ(all.doc.at("total"), 4);
  EXPECT_EQ(ids(all), (std::vector<std::int64_t>{d, c, b, a}));  // newest first
  EXPECT_EQ(all.doc.at("limit"), 50);
  EXPECT_EQ(all.doc.at("offset"), 0);
  for (const auto& j : all.doc["jobs"]) EXPECT_FALSE(j.contains("scene"));  // lists leave it out

  const Reply queued = http_get(port, "/v1/jobs?status=queued");
  EXPECT_EQ(queued.doc.at("total"), 2);
  EXPECT_EQ(ids(queued), (std::vector<std::int64_t>{d, c}));
  EXPECT_EQ(ids(http_get(port, "/v1/jobs?status=running")), (std::vector<std::int64_t>{b}));
  EXPECT_EQ(ids(http_get(port, "/v1/jobs?status=done")), (std::vector<std::int64_t>{a}));
  const Reply none = http_get(port, "/v1/jobs?status=failed");
  EXPECT_EQ(none.doc.at("total"), 0);
  EXPECT_TRUE(none.doc.at("jobs").empty());

  const Reply page = http_get(port, "/v1/jobs?limit=2&offset=1");
  EXPECT_EQ(ids(page), (std::vector<std::int64_t>{c, b}));
  EXPECT_EQ(page.doc.at("total"), 4);  // the total counts every match, not the page
  EXPECT_EQ(page.doc.at("limit"), 2);
  EXPECT_EQ(page.doc.at("offset"), 1);
  EXPECT_TRUE(http_get(port, "/v1/jobs?offset=10").doc.at("jobs").empty());

  for (const std::string q : {"status=bogus", "limit=0", "limit=1001", "limit=abc", "offset=-1",
                              "limit=", "limit=99999999999999999999", "limit=2x"}) {
    const Reply r = http_get(port, "/v1/jobs?" + q);
    EXPECT_EQ(r.status, 400) << q << ": " << r.body;
    EXPECT_EQ(r.doc.value("error", ""), "bad parameter") << q;
  }

  // The queued ones first: a worker freed by b's cancellation would otherwise claim c.
  for (const auto id : {d, c, b}) http_delete(port, "/v1/jobs/" + std::to_string(id));
  for (const auto id : {d, c, b}) EXPECT_EQ(wait_ended(port, id, 30), "cancelled");
  EXPECT_EQ(http_get(port, "/v1/jobs?status=cancelled").doc.at("total"), 3);
}

TEST_P(HttpJobs, UnknownJobsAndRoutesAre404) {
  LiveService svc(serve_options(1), fresh_location());
  const int port = svc.port();
  for (const std::string path : {"/v1/jobs/1", "/v1/jobs/1/phi", "/v1/jobs/1/taps",
                                 "/v1/jobs/1/events", "/v1/jobs/99999999999999999999999",
                                 "/v1/jobs/99999999999999999999999/phi"}) {
    const Reply r = http_get(port, path);
    EXPECT_EQ(r.status, 404) << path << ": " << r.body;
    EXPECT_EQ(r.doc.value("error", ""), "no such job") << path;
  }
  EXPECT_EQ(http_delete(port, "/v1/jobs/1").status, 404);
  EXPECT_EQ(http_delete(port, "/v1/jobs/99999999999999999999999").status, 404);
  const Reply route = http_get(port, "/v1/nothing-here");
  EXPECT_EQ(route.status, 404);
  EXPECT_EQ(route.doc.value("error", ""), "not found");
}

TEST_P(HttpJobs, AKnownPathUnderAnotherMethodIs405WithItsMethods) {
  LiveService svc(serve_options(1), fresh_location());
  const int port = svc.port();
  struct Case {
    const char* method;
    const char* path;
    const char* allow;
  };
  const Case cases[] = {
      {"DELETE", "/v1/jobs", "POST, GET, HEAD"},
      {"PUT", "/v1/jobs", "POST, GET, HEAD"},
      {"PATCH", "/v1/jobs/7", "GET, HEAD, DELETE"},
      {"POST", "/v1/jobs/7", "GET, HEAD, DELETE"},
      {"DELETE", "/v1/health", "GET, HEAD"},
      {"POST", "/v1/jobs/7/plots/phi.svg", "GET, HEAD"},
  };
  for (const auto& c : cases) {
    const Reply r = http_request(port, c.method, c.path, std::string(c.method) == "DELETE" ? "" : "{}");
    EXPECT_EQ(r.status, 405) << c.method << " " << c.path << ": " << r.body;
    EXPECT_EQ(r.header("Allow"), c.allow) << c.method << " " << c.path;
    EXPECT_EQ(r.doc.value("error", ""), "method not allowed");
    EXPECT_NE(r.doc.value("detail", "").find(std::string(c.method) + " " + c.path), std::string::npos) << r.body;
  }
  // OPTIONS asks which: 204 and the Allow header.
  const Reply o = http_request(port, "OPTIONS", "/v1/jobs/7");
  EXPECT_EQ(o.status, 204) << o.body;
  EXPECT_EQ(o.header("Allow"), "GET, HEAD, DELETE");
  // A path no route has stays 404, under any method.
  EXPECT_EQ(http_request(port, "PUT", "/v1/nothing-here", "{}").status, 404);
  // Requests the HTTP library refuses say why. A POST that does not say its body's length is
  // answered 411 before the library reads (it would wait for the body until its 5 s read timeout
  // and then answer 400).
  const std::string no_length = raw_exchange(port, "POST /v1/jobs HTTP/1.1\r\nHost: t\r\nConnection: close\r\n\r\n");
  EXPECT_EQ(no_length.rfind("HTTP/1.1 411", 0), 0u) << no_length;
  EXPECT_NE(no_length.find("has no Content-Length"), std::string::npos) << no_length;
  const std::string unknown = raw_exchange(port, "BREW /v1/jobs HTTP/1.1\r\nHost: t\r\nConnection: close\r\n\r\n");
  EXPECT_EQ(unknown.rfind("HTTP/1.1 400", 0), 0u) << unknown;
  EXPECT_NE(unknown.find("unknown method 'BREW'"), std::string::npos) << unknown;
}

TEST_P(HttpResults, PhiGivesEachRealizationAndTheMeanAndStandardErrorPerTap) {
  LiveService svc(serve_options(2), fresh_location());
  const int port = svc.port();
  const int taps = 3, reals = 3;
  const std::int64_t id = submit(port, tiny_scene(taps, reals, 11));
  const std::int64_t single = submit(port, tiny_scene(taps, 1, 12));
  ASSERT_EQ(wait_ended(port, id, 90), "done");
  ASSERT_EQ(wait_ended(port, single, 90), "done");

  const Reply r = http_get(port, "/v1/jobs/" + std::to_string(id) + "/phi");
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(r.doc.at("job"), id);
  EXPECT_EQ(r.doc.at("status"), "done");
  const auto records = store_taps(svc.db(), id);
  ASSERT_EQ(records.size(), static_cast<std::size_t>(reals * (taps + 1)));

  // Per realization: the taps in order and Phi exactly as stored (JSON carries 17 digits).
  const json& per = r.doc.at("realizations");
  ASSERT_EQ(per.size(), static_cast<std::size_t>(reals));
  std::map<int, std::vector<double>> by_tap;
  for (const auto& rec : records) by_tap[rec.tap].push_back(rec.phi);
  for (int k = 0; k < reals; ++k) {
    EXPECT_EQ(per[k].at("realization"), k);
    ASSERT_EQ(per[k].at("tap").size(), static_cast<std::size_t>(taps + 1));
    for (int n = 0; n <= taps; ++n) {
      EXPECT_EQ(per[k]["tap"][n], n);
      EXPECT_TRUE(same_bits(per[k]["phi"][n].get<double>(), by_tap[n][k]))
          << "realization " << k << " tap " << n;
    }
  }
  // Across realizations: mean and standard error of the mean, s / sqrt(k) with the k - 1 sample
  // variance, computed here from the stored taps.
  const json& mean = r.doc.at("mean");
  ASSERT_EQ(mean.at("tap").size(), static_cast<std::size_t>(taps + 1));
  bool spread = false;
  for (int n = 0; n <= taps; ++n) {
    const auto& v = by_tap[n];
    double m = 0;
    for (double x : v) m += x;
    m /= reals;
    double ss = 0;
    for (double x : v) ss += (x - m) * (x - m);
    const double se = std::sqrt(ss / (reals - 1)) / std::sqrt(static_cast<double>(reals));
    EXPECT_EQ(mean["tap"][n], n);
    EXPECT_EQ(mean["count"][n], reals);
    EXPECT_NEAR(mean["phi"][n].get<double>(), m, 1e-15);
    ASSERT_TRUE(mean["standard_error"][n].is_number());
    EXPECT_NEAR(mean["standard_error"][n].get<double>(), se, 1e-15 + 1e-12 * se);
    const double lo = *std::min_element(v.begin(), v.end()), hi = *std::max_element(v.begin(), v.end());
    EXPECT_GE(mean["phi"][n].get<double>(), lo);
    EXPECT_LE(mean["phi"][n].get<double>(), hi);
    if (hi > lo) spread = true;
  }
  EXPECT_TRUE(spread) << "the realizations should differ (different seeds per realization)";

  // With one realization there is no standard error.
  const Reply one = http_get(port, "/v1/jobs/" + std::to_string(single) + "/phi");
  ASSERT_EQ(one.status, 200);
  for (const auto& se : one.doc["mean"]["standard_error"]) EXPECT_TRUE(se.is_null());
  for (const auto& c : one.doc["mean"]["count"]) EXPECT_EQ(c, 1);
}

TEST_P(HttpResults, TapsFiltersByRangeAndRealization) {
  LiveService svc(serve_options(2), fresh_location());
  const int port = svc.port();
  const int taps = 3;
  const std::int64_t id = submit(port, tiny_scene(taps, 2, 21));
  ASSERT_EQ(wait_ended(port, id, 90), "done");
  const std::string base = "/v1/jobs/" + std::to_string(id) + "/taps";
  const auto records = store_taps(svc.db(), id);

  const Reply all = http_get(port, base);
  ASSERT_EQ(all.status, 200);
  EXPECT_EQ(all.doc.at("job"), id);
  ASSERT_EQ(all.doc.at("taps").size(), records.size());
  for (std::size_t k = 0; k < records.size(); ++k) {
    const json& t = all.doc["taps"][k];
    EXPECT_EQ(t.at("realization"), records[k].realization);
    EXPECT_EQ(t.at("tap"), records[k].tap);
    EXPECT_TRUE(same_bits(t.at("phi").get<double>(), records[k].phi));
    EXPECT_TRUE(same_bits(t["slab"][0].get<double>(), records[k].slab_lo));
    EXPECT_TRUE(same_bits(t["slab"][1].get<double>(), records[k].slab_hi));
    EXPECT_EQ(t.at("settle_steps"), records[k].settle_steps);
    EXPECT_EQ(t.at("pulse_steps"), records[k].pulse_steps);
    EXPECT_TRUE(same_bits(t.at("settle_time").get<double>(), records[k].settle_time));
  }

  const Reply range = http_get(port, base + "?from=1&to=2");
  ASSERT_EQ(range.status, 200);
  std::vector<std::pair<int, int>> got;
  for (const auto& t : range.doc["taps"]) got.emplace_back(t["realization"], t["tap"]);
  EXPECT_EQ(got, (std::vector<std::pair<int, int>>{{0, 1}, {0, 2}, {1, 1}, {1, 2}}));

  const Reply one = http_get(port, base + "?realization=1&from=2");
  got.clear();
  for (const auto& t : one.doc["taps"]) got.emplace_back(t["realization"], t["tap"]);
  EXPECT_EQ(got, (std::vector<std::pair<int, int>>{{1, 2}, {1, 3}}));
  EXPECT_TRUE(http_get(port, base + "?from=5").doc.at("taps").empty());

  for (const std::string q : {"from=abc", "to=1.5", "realization=", "from=99999999999"})
    EXPECT_EQ(http_get(port, base + "?" + q).status, 400) << q;
}

TEST_P(HttpResults, EventsStreamEveryTapOnceThenEnds) {
  LiveService svc(serve_options(2), fresh_location());
  const int port = svc.port();
  const int taps = 3, reals = 2;
  const std::int64_t id = submit(port, tiny_scene(taps, reals, 31));
  bool finished = false;
  int status = 0;
  const auto events = read_events(port, id, 90, &finished, &status);
  EXPECT_EQ(status, 200);
  ASSERT_TRUE(finished) << "the stream should end by itself when the job ends";

  std::map<std::pair<int, int>, int> seen;
  std::vector<std::string> statuses;
  const auto records = store_taps(svc.db(), id);
  std::map<std::pair<int, int>, double> stored;
  for (const auto& rec : records) stored[{rec.realization, rec.tap}] = rec.phi;
  for (const auto& ev : events) {
    ASSERT_FALSE(ev.data.is_discarded()) << "event data must be JSON";
    EXPECT_EQ(ev.data.at("job"), id);
    if (ev.event == "tap") {
      const std::pair<int, int> key{ev.data.at("realization"), ev.data.at("tap")};
      ++seen[key];
      ASSERT_TRUE(stored.count(key));
      EXPECT_TRUE(same_bits(ev.data.at("phi").get<double>(), stored[key]));
      EXPECT_TRUE(statuses.empty() || statuses.back() != "done") << "tap after the end";
    } else {
      ASSERT_EQ(ev.event, "status");
      statuses.push_back(ev.data.at("status"));
    }
  }
  EXPECT_EQ(seen.size(), static_cast<std::size_t>(reals * (taps + 1)));
  for (const auto& [key, n] : seen) EXPECT_EQ(n, 1) << "r" << key.first << " tap " << key.second;
  ASSERT_FALSE(statuses.empty());
  EXPECT_EQ(statuses.back(), "done");
  for (std::size_t k = 1; k < statuses.size(); ++k) EXPECT_NE(statuses[k], statuses[k - 1]);
  for (const auto& s : statuses) EXPECT_TRUE(s == "queued" || s == "running" || s == "done") << s;

  // A stream opened after the end replays every tap, then the final status, and ends.
  const auto replay = read_events(port, id, 30, &finished);
  EXPECT_TRUE(finished);
  ASSERT_EQ(replay.size(), static_cast<std::size_t>(reals * (taps + 1) + 1));
  EXPECT_EQ(replay.back().event, "status");
  EXPECT_EQ(replay.back().data.at("status"), "done");
}

// Every open stream holds an HTTP thread: past the daemon's limit a stream is refused, so that
// watchers can never take every thread from the rest of the API; a closed stream frees its place.
TEST_P(HttpResults, EventStreamsAreCappedAndTheApiKeepsAnswering) {
  ServeOptions o = serve_options(0);  // no workers: the job stays queued, its streams stay open
  o.http_threads = 6;                 // 6 - 4 kept for the API: 2 streams
  LiveService svc(o, fresh_location());
  const int port = svc.port();
  const std::int64_t id = submit(port, tiny_scene(2, 1, 5));
  auto open_streams = [&] { return parse_metrics(http_get(port, "/metrics").body)["taplab_event_streams"]; };
  std::vector<std::thread> watchers;
  for (int k = 0; k < 2; ++k)
    watchers.emplace_back([&] {
      bool finished = false;
      read_events(port, id, 2.0, &finished);
    });
  EXPECT_TRUE(wait_until([&] { return open_streams() == 2; }, 10.0, std::chrono::milliseconds(20)));
  const Reply third = http_get(port, "/v1/jobs/" + std::to_string(id) + "/events");
  EXPECT_EQ(third.status, 503);
  EXPECT_EQ(third.doc.value("error", ""), "too many event streams") << third.body;
  EXPECT_EQ(http_get(port, "/v1/health").status, 200);
  EXPECT_EQ(http_get(port, "/v1/jobs/" + std::to_string(id)).status, 200);
  for (auto& w : watchers) w.join();  // each ends at its client's read timeout
  // The watchers gave up (their clients timed out): the places are free again.
  EXPECT_TRUE(wait_until([&] { return open_streams() == 0; }, 10.0, std::chrono::milliseconds(20)));
  EXPECT_EQ(http_delete(port, "/v1/jobs/" + std::to_string(id)).status, 202);
  bool finished = false;
  int status = 0;
  const auto events = read_events(port, id, 10, &finished, &status);
  EXPECT_EQ(status, 200);
  EXPECT_TRUE(finished);
  ASSERT_FALSE(events.empty());
  EXPECT_EQ(events.back().data.value("status", ""), "cancelled");
}

TEST_P(HttpService, HealthReportsWorkersAndQueue) {
  LiveService svc(serve_options(2), fresh_location());
  const Reply r = http_get(svc.port(), "/v1/health");
  ASSERT_EQ(r.status, 200);
  EXPECT_EQ(r.doc.at("status"), "ok");
  EXPECT_EQ(r.doc.at("workers"), 2);
  EXPECT_EQ(r.doc.at("threads_per_worker"), 1);
  // The CPUs this process may run on: at least one, at most the machine's.
  EXPECT_GE(r.doc.at("cores").get<int>(), 1);
  EXPECT_LE(r.doc.at("cores").get<unsigned>(), std::max(1u, std::thread::hardware_concurrency()));
  EXPECT_EQ(r.doc.at("queued_tasks"), 0);
  EXPECT_EQ(r.doc.at("running_tasks"), 0);
  const std::int64_t id = submit(svc.port(), tiny_scene(200, 1));
  EXPECT_TRUE(wait_until(
      [&] { return http_get(svc.port(), "/v1/health").doc.value("running_tasks", 0) == 1; }, 30));
  http_delete(svc.port(), "/v1/jobs/" + std::to_string(id));
  EXPECT_EQ(wait_ended(svc.port(), id, 30), "cancelled");
}

// The store's WAL is copied into the database file by the daemon's own thread (its workers'
// commits no longer do it past 1000 pages); without the thread, nothing counts checkpoints.
// SQLite only: the WAL is SQLite's (a PostgreSQL store has no such thread).
TEST(HttpServiceOnSqlite, TheDaemonsThreadCheckpointsTheWal) {
  for (const double period : {0.05, 0.0}) {
    ServeOptions opt = serve_options(1);
    opt.wal_checkpoint_seconds = period;
    TempDir dir;
    LiveService svc(opt, dir.file("taplab.db"));
    const std::int64_t id = submit(svc.port(), tiny_scene(2));
    ASSERT_EQ(wait_ended(svc.port(), id, 60), "done");
    std::map<std::string, double> m;
    const bool counted = wait_until(
        [&] {
          m = parse_metrics(http_get(svc.port(), "/metrics").body);
          return m.at("taplab_wal_checkpoints_total") >= 1;
        },
        period > 0 ? 10 : 0.5);
    if (period > 0) {
      EXPECT_TRUE(counted);
      EXPECT_GT(m.at("taplab_wal_frames"), 0);
      EXPECT_GE(m.at("taplab_wal_checkpoint_seconds_total"), 0);
    } else {
      EXPECT_FALSE(counted);
      EXPECT_EQ(m.at("taplab_wal_checkpoints_total"), 0);
    }
  }
}

TEST_P(HttpService, MetricsInPrometheusText) {
  LiveService svc(serve_options(1), fresh_location());
  const int port = svc.port();
  const int taps = 2;
  const std::int64_t id = submit(port, tiny_scene(taps));
  ASSERT_EQ(wait_ended(port, id, 60), "done");
  EXPECT_EQ(http_get(port, "/v1/jobs/12345").status, 404);
  EXPECT_EQ(http_get(port, "/v1/jobs/" + std::to_string(id) + "/phi").status, 200);
  EXPECT_EQ(http_get(port, "/v1/scanner-probe-path").status, 404);

  // A request is counted once its answer is sent, so poll until the last ones show.
  std::map<std::string, double> m;
  Reply r;
  const std::string phi_200 = R"(taplab_http_requests_total{route="/v1/jobs/{id}/phi",code="200"})";
  const std::string job_404 = R"(taplab_http_requests_total{route="/v1/jobs/{id}",code="404"})";
  const std::string post_201 = R"(taplab_http_requests_total{route="/v1/jobs",code="201"})";
  ASSERT_TRUE(wait_until(
      [&] {
        r = http_get(port, "/metrics");
        m = parse_metrics(r.body);
        return m.count(phi_200) && m.count(job_404) &&
               m.count(R"(taplab_http_requests_total{route="unmatched",code="404"})");
      },
      10));
  EXPECT_EQ(r.status, 200);
  EXPECT_NE(r.header("Content-Type").find("text/plain"), std::string::npos);
  EXPECT_NE(r.body.find("# TYPE taplab_queue_depth gauge"), std::string::npos);
  EXPECT_EQ(m.at("taplab_queue_depth"), 0);
  EXPECT_EQ(m.at("taplab_tasks_running"), 0);
  EXPECT_EQ(m.at(R"(taplab_jobs{status="done"})"), 1);
  for (const char* s : {"queued", "running", "failed", "cancelled"})
    EXPECT_EQ(m.at(std::string("taplab_jobs{status=\"") + s + "\"}"), 0) << s;
  EXPECT_EQ(m.at("taplab_taps_finished_total"), taps + 1);
  EXPECT_EQ(m.at("taplab_taps_recorded"), taps + 1);
  EXPECT_GT(m.at("taplab_particle_steps_per_second"), 0);
  EXPECT_GT(m.at("taplab_particle_steps_total"), 0);
  EXPECT_GE(m.at("taplab_checkpoints_total"), 1);  // tap 0 is always checkpointed
  EXPECT_GT(m.at("taplab_checkpoint_bytes_total"), 0);
  EXPECT_EQ(m.at(post_201), 1);
  EXPECT_GE(m.at(job_404), 1);
  EXPECT_GE(m.at(phi_200), 1);
  EXPECT_GE(m.at(R"(taplab_http_requests_total{route="/v1/jobs/{id}",code="200"})"), 1);
  // A path no route knows is counted under one label, not under its own.
  EXPECT_EQ(r.body.find("scanner-probe-path"), std::string::npos);
  // Every sample line is "name{labels} number".
  const std::regex sample(R"(^[a-z_]+(\{[a-z_]+="[^"]*"(,[a-z_]+="[^"]*")*\})? [-+0-9.e]+$)");
  std::istringstream lines(r.body);
  for (std::string l; std::getline(lines, l);)
    if (!l.empty() && l[0] != '#') {
      EXPECT_TRUE(std::regex_match(l, sample)) << l;
    }
}

TEST_P(HttpService, EffectsListsTheRegistryWithParameters) {
  LiveService svc(serve_options(1), fresh_location());
  const Reply r = http_get(svc.port(), "/v1/effects");
  ASSERT_EQ(r.status, 200);
  std::map<std::string, json> by_name;
  for (const auto& e : r.doc.at("effects")) by_name[e.at("name")] = e;
  for (const char* name : {"gravity", "contact", "friction", "fluid_drag"}) {
    ASSERT_TRUE(by_name.count(name)) << name;
    const json& e = by_name[name];
    EXPECT_FALSE(e.at("summary").get<std::string>().empty());
    ASSERT_FALSE(e.at("parameters").empty()) << name;
    for (const auto& p : e["parameters"]) {
      EXPECT_EQ(p.at("field").get<std::string>().front(), '/');
      EXPECT_FALSE(p.at("unit").get<std::string>().empty());
      EXPECT_TRUE(p.contains("default"));
      EXPECT_FALSE(p.at("meaning").get<std::string>().empty());
    }
  }
  auto param = [&](const std::string& effect, const std::string& field) {
    for (const auto& p : by_name[effect]["parameters"])
      if (p["field"] == field) return p;
    return json();
  };
  EXPECT_EQ(param("gravity", "/gravity/acceleration").value("default", 0.0), 981.0);
  EXPECT_EQ(param("contact", "/contact/restitution").value("default", 0.0), 0.8);
  EXPECT_EQ(param("fluid_drag", "/fluid/gamma").value("unit", ""), "g/s");
  EXPECT_EQ(param("fluid_drag", "/fluid/local_fraction").value("default", ""), "exact");
  EXPECT_EQ(by_name["friction"]["requires"], "contact");
  EXPECT_TRUE(by_name["gravity"]["requires"].is_null());
}

// The paths of an OpenAPI document: the keys indented two spaces under the top-level "paths:".
// A small structural reading of the YAML (no YAML library is a dependency): it also checks that
// every line is indented by a multiple of two spaces and has no tab, as this document is written.
std::vector<std::string> openapi_paths(const std::string& yaml) {
  std::vector<std::string> paths;
  std::istringstream in(yaml);
  bool in_paths = false;
  for (std::string line; std::getline(in, line);) {
    EXPECT_EQ(line.find('\t'), std::string::npos) << line;
    if (line.empty()) continue;
    const auto indent = line.find_first_not_of(' ');
    if (indent == std::string::npos) continue;
    EXPECT_EQ(indent % 2, 0u) << line;
    if (indent == 0) {
      in_paths = line == "paths:";
      continue;
    }
    if (in_paths && indent == 2 && line.back() == ':') paths.push_back(line.substr(2, line.size() - 3));
  }
  return paths;
}

TEST_P(HttpService, ServesItsOpenApiDocumentAndTheSceneSchema) {
  LiveService svc(serve_options(1), fresh_location());
  const int port = svc.port();
  const Reply yaml = http_get(port, "/v1/openapi.yaml");
  ASSERT_EQ(yaml.status, 200);
  EXPECT_NE(yaml.header("Content-Type").find("yaml"), std::string::npos);
  EXPECT_EQ(yaml.body, read_text(source_file("api/openapi.yaml")));
  EXPECT_EQ(yaml.body.rfind("openapi: 3.", 0), 0u);
  const auto paths = openapi_paths(yaml.body);
  const std::set<std::string> documented(paths.begin(), paths.end());
  const std::set<std::string> expected{
      "/v1/jobs",        "/v1/jobs/{id}",   "/v1/jobs/{id}/phi",   "/v1/jobs/{id}/taps",
      "/v1/jobs/{id}/events", "/v1/health", "/metrics",            "/v1/effects",
      "/v1/openapi.yaml", "/v1/scene.schema.json", "/v1/jobs/{id}/fit",
      "/v1/jobs/{id}/plots/phi.svg", "/v1/jobs/{id}/observables",
      "/v1/jobs/{id}/observables/{name}", "/v1/jobs/{id}/observables/{name}.csv",
      "/v1/jobs/{id}/plots/{name}.svg", "/", "/v1/compare", "/v1/compare/phi.svg",
      "/v1/compare/tau.svg", "/v1/sweeps", "/v1/sweeps/{id}", "/v1/sweeps/{id}/summary",
      "/v1/sweeps/{id}/plots/{name}.svg", "/v1/jobs/{id}/positions"};
  EXPECT_EQ(documented, expected);
  // Every documented path is routed (a finished job stands in for {id}).
  const std::int64_t id = submit(port, tiny_scene(1));
  ASSERT_EQ(wait_ended(port, id, 60), "done");
  for (const auto& p : paths) {
    // Observables of a named kind are tested where a job computes them (test_observables_api).
    if (p.find("{name}") != std::string::npos) continue;
    // A sweep's routes are tested with sweeps (test_sweeps_api); its id is not a job's.
    if (p.rfind("/v1/sweeps/", 0) == 0) continue;
    // The comparison needs fits, which one tap cannot give: its routes answer, with 200 or 422.
    if (p.rfind("/v1/compare", 0) == 0) {
      const Reply r = http_get(port, p + "?jobs=" + std::to_string(id));
      EXPECT_TRUE(r.status == 200 || (r.status == 422 && r.doc["error"] == "fit did not converge"))
          << p << ": " << r.status << " " << r.body;
      continue;
    }
    std::string path = std::regex_replace(p, std::regex(R"(\{id\})"), std::to_string(id));
    if (p == "/v1/jobs/{id}/positions") path += "?tap=1";  // a tap is required
    EXPECT_EQ(http_get(port, path).status, 200) << path;
  }

  const Reply schema = http_get(port, "/v1/scene.schema.json");
  ASSERT_EQ(schema.status, 200);
  EXPECT_NE(schema.header("Content-Type").find("schema+json"), std::string::npos);
  ASSERT_FALSE(schema.doc.is_discarded()) << "the schema must parse as JSON";
  EXPECT_EQ(schema.doc, json::parse(read_text(source_file("api/scene.schema.json"))));
  EXPECT_TRUE(schema.doc.contains("$schema"));
  EXPECT_TRUE(schema.doc.at("properties").contains("grains"));
  EXPECT_TRUE(schema.doc.at("properties").contains("protocol"));
}

}  // namespace
}  // namespace taplab::server::test

namespace taplab::server::test {
namespace {

TEST_P(HttpService, TheClientFindsTheServerInTaplabServer) {
  LiveService svc(serve_options(1), fresh_location());
  const std::int64_t id = submit(svc.port(), tiny_scene(1));
  ::setenv("TAPLAB_SERVER", ("http://127.0.0.1:" + std::to_string(svc.port())).c_str(), 1);
  Child status({taplab_binary(), "status", std::to_string(id), "--json"}, svc.dir().file("status.log"));
  const auto code = status.wait_exit(30);
  ::unsetenv("TAPLAB_SERVER");
  ASSERT_TRUE(code.has_value());
  EXPECT_TRUE(WIFEXITED(*code) && WEXITSTATUS(*code) == 0) << status.log();
  EXPECT_NE(status.log().find("\"id\": " + std::to_string(id)), std::string::npos) << status.log();
}

TEST_P(HttpService, RefusesToListenBeyondLoopbackWithoutInsecureBind) {
  for (const std::string a : {"127.0.0.1", "127.0.1.1", "::1", "localhost"}) EXPECT_TRUE(is_loopback(a)) << a;
  for (const std::string a : {"0.0.0.0", "10.0.0.5", "192.168.1.2", "::", "example.org", ""})
    EXPECT_FALSE(is_loopback(a)) << a;
  ServeOptions o = serve_options(1);
  o.db = fresh_location();
  o.bind = "0.0.0.0";
  o.port = 0;
  {
    Service svc(o);
    try {
      svc.start();
      ADD_FAILURE() << "started on 0.0.0.0 without --insecure-bind";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("--insecure-bind"), std::string::npos) << e.what();
    }
  }
  o.insecure_bind = true;
  Service svc(o);
  const int port = svc.start();
  EXPECT_GT(port, 0);
  std::thread serving([&] { svc.run(); });
  EXPECT_TRUE(wait_until([&] { return svc.running(); }, 10.0));
  EXPECT_EQ(http_get(port, "/v1/health").status, 200);  // reached through the loopback
  svc.stop();
  serving.join();
}

}  // namespace
}  // namespace taplab::server::test
