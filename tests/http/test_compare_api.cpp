// GET /v1/compare and its figures: several finished jobs at different fluid velocities, and every
// way a list can be wrong (named in the answer).
#include <gtest/gtest.h>

#include <string>

#include "tests/http/helpers.hpp"
#include "tests/figures/xml_check.hpp"

namespace taplab::server::test {
namespace {

using taplab::test::count;

std::string id_text(std::int64_t id) { return std::to_string(id); }

class HttpCompare : public ServiceTest {};  // on every backend (tests/http/helpers.hpp)
TAPLAB_ON_EVERY_BACKEND(HttpCompare);

TEST_P(HttpCompare, JobsAtSeveralVelocitiesSideBySide) {
  LiveService svc(serve_options(2), fresh_location());
  const int port = svc.port();
  json slow = tiny_scene(8, 2, 1, 3.0), fast = tiny_scene(8, 2, 1, 5.0);
  slow["observe"] = fast["observe"] = {{"msd", {{"waiting_taps", 2}}}};
  const std::int64_t a = submit(port, slow), b = submit(port, fast);
  const std::int64_t few = submit(port, tiny_scene(2, 1, 1, 5.0));  // too few taps for a fit
  ASSERT_EQ(wait_ended(port, a, 240), "done");
  ASSERT_EQ(wait_ended(port, b, 240), "done");
  ASSERT_EQ(wait_ended(port, few, 240), "done");
  const std::string ab = id_text(a) + "," + id_text(b);

  const Reply cmp = http_get(port, "/v1/compare?jobs=" + ab + "&c=1");
  ASSERT_EQ(cmp.status, 200) << cmp.body;
  ASSERT_EQ(cmp.doc["jobs"].size(), 2u);
  // Each job's V from its scene, its fit as /fit gives it, D from its msd.
  EXPECT_EQ(cmp.doc["jobs"][0]["job"], a);
  EXPECT_DOUBLE_EQ(cmp.doc["jobs"][0]["fluid_velocity"].get<double>(), 3.0);
  EXPECT_DOUBLE_EQ(cmp.doc["jobs"][1]["fluid_velocity"].get<double>(), 5.0);
  EXPECT_DOUBLE_EQ(cmp.doc["jobs"][0]["pulse_duration"].get<double>(), 0.01);
  const Reply fit = http_get(port, "/v1/jobs/" + id_text(b) + "/fit?c=1");
  json expected = fit.doc;
  expected.erase("job");
  EXPECT_EQ(cmp.doc["jobs"][1]["fit"], expected);
  EXPECT_TRUE(cmp.doc["jobs"][1]["fit"]["converged"].get<bool>());
  EXPECT_EQ(cmp.doc["jobs"][0]["diffusion"]["t_w"], 2);
  EXPECT_GT(cmp.doc["jobs"][0]["diffusion"]["D"].get<double>(), 0.0);
  EXPECT_EQ(cmp.doc["fit_options"]["c"], 1.0);
  ASSERT_EQ(cmp.doc["tau_power_laws"].size(), 1u);
  EXPECT_EQ(cmp.doc["tau_power_laws"][0]["points"], 2);

  // The figures: Phi(n) overlaid, tau and Phi_inf against V in two panels, 1/D against V.
  const Reply phi = http_get(port, "/v1/compare/phi.svg?jobs=" + ab + "," + id_text(few) + "&c=1");
  ASSERT_EQ(phi.status, 200) << phi.body;
  EXPECT_EQ(phi.header("Content-Type"), "image/svg+xml");
  EXPECT_EQ(taplab::test::check_xml(phi.body).error, std::nullopt);
  EXPECT_NE(phi.body.find("V = 3 cm/s, τ₀ = 0.01 s (job " + id_text(a) + ")"), std::string::npos);
  EXPECT_NE(phi.body.find("fit, job " + id_text(b) + ":"), std::string::npos);
  EXPECT_NE(phi.body.find("no fit drawn for job " + id_text(few)), std::string::npos);
  const Reply tau = http_get(port, "/v1/compare/tau.svg?jobs=" + ab + "&c=1");
  ASSERT_EQ(tau.status, 200) << tau.body;
  EXPECT_EQ(taplab::test::check_xml(tau.body).error, std::nullopt);
  EXPECT_EQ(count(tau.body, "<svg "), 3u);
  for (const char* view : {"tau", "phi_inf", "diffusion", "stokes_einstein"}) {
    const Reply one = http_get(port, "/v1/compare/tau.svg?jobs=" + ab + "&c=1&view=" + view);
    EXPECT_EQ(one.status, 200) << view << ": " << one.body;
    EXPECT_EQ(count(one.body, "<svg "), 1u) << view;
  }

  // Errors say what and which job.
  auto error = [&](const std::string& query, int status, const std::string& needle) {
    for (const char* route : {"/v1/compare", "/v1/compare/tau.svg"}) {
      const Reply r = http_get(port, route + query);
      EXPECT_EQ(r.status, status) << route << query << ": " << r.body;
      EXPECT_NE(r.doc.value("detail", "").find(needle), std::string::npos) << route << query << ": " << r.body;
    }
  };
  error("", 400, "jobs is required");
  error("?jobs=", 400, "comma-separated");
  error("?jobs=" + id_text(a) + ",x", 400, "'x'");
  error("?jobs=" + id_text(a) + "," + id_text(a), 400, "listed twice");
  error("?jobs=" + id_text(a) + ",999", 404, "job 999");
  error("?jobs=" + ab + "," + id_text(few) + "&c=1", 422, "job " + id_text(few) + ": not enough taps");
  error("?jobs=" + ab + "&c=0", 400, "c must be a positive number");
  error("?jobs=" + ab + "&from=5&to=2", 400, "from <= to");
  EXPECT_EQ(http_get(port, "/v1/compare/tau.svg?jobs=" + ab + "&view=sideways").status, 400);
  const Reply no_msd = http_get(port, "/v1/compare/tau.svg?jobs=" + id_text(a) + "," + id_text(few) + "&view=diffusion");
  EXPECT_EQ(no_msd.status, 422);
  EXPECT_NE(no_msd.doc["detail"].get<std::string>().find("job " + id_text(few) + ": the scene has no msd"),
            std::string::npos);

  // A job still running, then cancelled: 409, naming it.
  const std::int64_t busy = submit(port, tiny_scene(300, 1));
  error("?jobs=" + ab + "," + id_text(busy), 409, "job " + id_text(busy) + " is ");
  EXPECT_EQ(http_delete(port, "/v1/jobs/" + id_text(busy)).status, 202);
  ASSERT_EQ(wait_ended(port, busy, 60), "cancelled");
  error("?jobs=" + id_text(busy), 409, "job " + id_text(busy) + " is cancelled");

  // The page offers the comparison of the finished jobs.
  EXPECT_NE(http_get(port, "/").body.find("/v1/compare/phi.svg?jobs="), std::string::npos);
}

}  // namespace
}  // namespace taplab::server::test
