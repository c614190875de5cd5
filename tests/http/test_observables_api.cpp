// The observables, fit and plot endpoints on a finished job.
#include <gtest/gtest.h>

#include <cmath>

#include "store/codec.hpp"
#include "store/store.hpp"
#include "tests/http/helpers.hpp"

namespace taplab::server::test {
namespace {

class HttpObservables : public ServiceTest {};  // on every backend (tests/http/helpers.hpp)
TAPLAB_ON_EVERY_BACKEND(HttpObservables);

TEST_P(HttpObservables, StoredWithTheTapsPooledAndExported) {
  LiveService svc(serve_options(2), fresh_location());
  json scene = tiny_scene(4, 2);
  scene["observe"] = {{"voronoi", {{"taps", "all"}}},
                      {"displacements", {{"taps", "all"}}},
                      {"trajectories", {{"grains", {0, 3}}}}};
  const std::int64_t id = submit(svc.port(), scene);
  ASSERT_EQ(wait_ended(svc.port(), id, 120), "done");

  const Reply index = http_get(svc.port(), "/v1/jobs/" + std::to_string(id) + "/observables");
  ASSERT_EQ(index.status, 200);
  EXPECT_EQ(index.doc["observables"]["voronoi"]["taps"], json({0, 1, 2, 3, 4}));
  EXPECT_EQ(index.doc["observables"]["displacements"]["taps"], json({1, 2, 3, 4}));
  EXPECT_EQ(index.doc["observables"]["voronoi"]["realizations"], json({0, 1}));

  // Pooled over the two realizations: the mean cell volume is the count-weighted mean of each.
  const std::string base = "/v1/jobs/" + std::to_string(id) + "/observables/voronoi?tap=2";
  const Reply pooled = http_get(svc.port(), base);
  ASSERT_EQ(pooled.status, 200) << pooled.body;
  EXPECT_EQ(pooled.doc["realizations"], 2);
  const Reply r0 = http_get(svc.port(), base + "&realization=0");
  const Reply r1 = http_get(svc.port(), base + "&realization=1");
  ASSERT_EQ(r0.status, 200);
  ASSERT_EQ(r1.status, 200);
  EXPECT_NE(r0.body, r1.body);

  // Per-grain CSV: one row per mobile grain, positions as stored after that tap.
  const Reply csv = http_get(svc.port(), "/v1/jobs/" + std::to_string(id) +
                                             "/observables/voronoi.csv?tap=2&realization=1");
  ASSERT_EQ(csv.status, 200);
  EXPECT_EQ(csv.body.rfind("grain,x,y,z,voronoi\n", 0), 0u);
  EXPECT_EQ(std::count(csv.body.begin(), csv.body.end(), '\n'), 41);
  const auto opened = store::open_store(svc.db());
  store::Store& st = *opened;
  const auto pos = st.positions(id, 1, 2);
  ASSERT_TRUE(pos);
  char first[128];
  std::snprintf(first, sizeof first, "\n0,%.17g,%.17g,%.17g,", (*pos)[0].x, (*pos)[0].y, (*pos)[0].z);
  EXPECT_NE(csv.body.find(first), std::string::npos);

  const Reply traj = http_get(svc.port(), "/v1/jobs/" + std::to_string(id) + "/observables/trajectories");
  ASSERT_EQ(traj.status, 200) << traj.body;
  EXPECT_EQ(traj.doc["trajectories"].size(), 2u);

  // The figures: one curve per tap, pooled; unknown views and observables not computed are 404.
  const std::string plots = "/v1/jobs/" + std::to_string(id) + "/plots/";
  for (const char* q : {"voronoi.svg", "voronoi.svg?view=collapse&taps=1,3", "displacements.svg",
                        "displacements.svg?view=h", "displacements.svg?view=cos"}) {
    const Reply r = http_get(svc.port(), plots + q);
    EXPECT_EQ(r.status, 200) << q << ": " << r.body;
    EXPECT_NE(r.body.find("</svg>"), std::string::npos) << q;
  }
  EXPECT_EQ(http_get(svc.port(), plots + "voronoi.svg?view=sideways").status, 404);
  EXPECT_EQ(http_get(svc.port(), plots + "gr.svg").status, 404);
  EXPECT_EQ(http_get(svc.port(), plots + "voronoi.svg?taps=1,x").status, 400);
  EXPECT_EQ(http_get(svc.port(), "/v1/jobs/" + std::to_string(id) + "/observables/gr?tap=1").status, 404);
  EXPECT_EQ(http_get(svc.port(), "/v1/jobs/" + std::to_string(id) + "/observables/voronoi").status, 400);
}

TEST_P(HttpObservables, FitPlotAndPage) {
  LiveService svc(serve_options(1), fresh_location());
  const std::int64_t id = submit(svc.port(), tiny_scene(6, 1));
  ASSERT_EQ(wait_ended(svc.port(), id, 120), "done");
  const std::string job = "/v1/jobs/" + std::to_string(id);
  const Reply fit = http_get(svc.port(), job + "/fit?c=1&from=0&to=6");
  ASSERT_EQ(fit.status, 200) << fit.body;
  EXPECT_EQ(fit.doc["points"], 7);
  EXPECT_TRUE(fit.doc["c_fixed"].get<bool>());
  EXPECT_FALSE(fit.doc["weighted"].get<bool>());  // one realization: no standard errors
  EXPECT_EQ(http_get(svc.port(), job + "/fit?c=0").status, 400);
  EXPECT_EQ(http_get(svc.port(), job + "/fit?from=5&to=2").status, 400);
  const Reply svg = http_get(svc.port(), job + "/plots/phi.svg");
  ASSERT_EQ(svg.status, 200);
  EXPECT_NE(svg.body.find("<svg"), std::string::npos);
  EXPECT_NE(svg.body.find("</svg>"), std::string::npos);
  const Reply page = http_get(svc.port(), "/");
  ASSERT_EQ(page.status, 200);
  EXPECT_NE(page.body.find(job + "/plots/phi.svg"), std::string::npos);
}

}  // namespace
}  // namespace taplab::server::test
