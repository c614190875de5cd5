// The figures of the paper that read several stored results of a finished job: xi_p, the
// correlations, the trajectories and the kurtosis since n0; msd at another waiting time; the page
// linking them.
#include <gtest/gtest.h>

#include <string>

#include "tests/http/helpers.hpp"
#include "tests/figures/xml_check.hpp"

namespace taplab::server::test {
namespace {

using taplab::test::count;

// A plot that must render: 200, an SVG document, well-formed.
std::string svg_ok(int port, const std::string& path) {
  const Reply r = http_get(port, path);
  EXPECT_EQ(r.status, 200) << path << ": " << r.body;
  EXPECT_EQ(r.header("Content-Type"), "image/svg+xml") << path;
  const auto check = taplab::test::check_xml(r.body);
  EXPECT_EQ(check.error, std::nullopt) << path << ": " << check.error.value_or("");
  return r.body;
}

// One finished job that asked for every figure of this file (2 realizations, 5 taps), shared by
// the tests below: each checks one figure, so that a failure names it. One such job per backend,
// made by the first test of the backend and kept (with its store) until the suite ends.
class HttpFigures : public ServiceTest {
 protected:
  struct Shared {
    explicit Shared(const std::string& location) : svc(serve_options(2), location) {
      json scene = tiny_scene(5, 2);
      scene["observe"] = {{"displacements", {{"taps", "all"}}},
                          {"heterogeneity", {{"taps", "all"}}},
                          {"correlations", {{"taps", "all"}}},
                          {"trajectories", {{"grains", {0, 3}}}},
                          {"msd", {{"waiting_taps", 1}}}};
      id = submit(svc.port(), scene);
      status = wait_ended(svc.port(), id, 180);
    }
    LiveService svc;
    std::int64_t id = 0;
    std::string status;
  };
  // Declared before the services, so that each service stops before its store goes.
  static inline std::map<Backend, std::unique_ptr<store::test::StoreLocation>> locations_;
  static inline std::map<Backend, std::unique_ptr<Shared>> shared_;

  static void TearDownTestSuite() {
    shared_.clear();
    locations_.clear();
  }
  void SetUp() override {
    ServiceTest::SetUp();
    if (IsSkipped() || HasFatalFailure()) return;
    if (!shared_.count(backend())) {
      auto& location = locations_[backend()];
      location = std::make_unique<store::test::StoreLocation>(backend(), /*in_memory=*/false);
      shared_[backend()] = std::make_unique<Shared>(location->location());
    }
    ASSERT_EQ(shared_.at(backend())->status, "done");
  }
  int port() const { return shared_.at(backend())->svc.port(); }
  std::string plots() const { return "/v1/jobs/" + std::to_string(id()) + "/plots/"; }
  std::int64_t id() const { return shared_.at(backend())->id; }
};
TAPLAB_ON_EVERY_BACKEND(HttpFigures);
class HttpFigureErrors : public ServiceTest {};
TAPLAB_ON_EVERY_BACKEND(HttpFigureErrors);

// xi_p against p: four of the five taps (spread over the run), the random expectation drawn;
// against the taps: every tap, one curve per p.
TEST_P(HttpFigures, HeterogeneityAgainstPAndAgainstTheTaps) {
  const std::string het = svg_ok(port(), plots() + "heterogeneity.svg");
  for (const char* tap : {">tap 1</text>", ">tap 2</text>", ">tap 4</text>", ">tap 5</text>"})
    EXPECT_NE(het.find(tap), std::string::npos) << tap;
  EXPECT_EQ(het.find(">tap 3</text>"), std::string::npos);
  EXPECT_NE(het.find("random choice of n_p grains"), std::string::npos);
  EXPECT_NE(svg_ok(port(), plots() + "heterogeneity.svg?taps=3").find(">tap 3</text>"), std::string::npos);
  const std::string over = svg_ok(port(), plots() + "heterogeneity.svg?view=taps");
  for (const char* p : {"p = 1 %", "p = 2 %", "p = 5 %", "p = 10 %"}) EXPECT_NE(over.find(p), std::string::npos) << p;
  const std::size_t g = over.find("<g class=\"markers\" data-index=\"0\"");
  ASSERT_NE(g, std::string::npos);
  EXPECT_EQ(count(over.substr(g, over.find("</g>", g) - g), "/>"), 5u);
}

TEST_P(HttpFigures, CorrelationsInEachViewWithTheirSlopes) {
  for (const char* q : {"correlations.svg", "correlations.svg?view=compression", "correlations.svg?view=volume"})
    EXPECT_NE(svg_ok(port(), plots() + q).find("slope"), std::string::npos) << q;
  EXPECT_EQ(http_get(port(), plots() + "correlations.svg?view=sideways").status, 404);
}

TEST_P(HttpFigures, TrajectoriesOfTheChosenGrainsPerRealization) {
  const std::string traj = svg_ok(port(), plots() + "trajectories.svg");
  EXPECT_NE(traj.find("grain 0 ("), std::string::npos);
  EXPECT_NE(traj.find("grain 3 ("), std::string::npos);
  EXPECT_NE(traj.find("realization 0"), std::string::npos);
  EXPECT_NE(svg_ok(port(), plots() + "trajectories.svg?view=xy&realization=1").find("realization 1"),
            std::string::npos);
  EXPECT_NE(svg_ok(port(), plots() + "trajectories.svg?view=z").find(">z [cm]</text>"), std::string::npos);
  EXPECT_EQ(http_get(port(), plots() + "trajectories.svg?realization=7").status, 404);
  EXPECT_EQ(http_get(port(), plots() + "trajectories.svg?view=sideways").status, 404);
}

// alpha_2 of the total displacement since n0: the scene's t_w by default, or n0 = 3; and the
// single-tap alpha_2.
TEST_P(HttpFigures, KurtosisSinceN0AndOfSingleTaps) {
  EXPECT_NE(svg_ok(port(), plots() + "displacements.svg?view=kurtosis").find("since tap 1"), std::string::npos);
  EXPECT_NE(svg_ok(port(), plots() + "displacements.svg?view=kurtosis&n0=3").find("since tap 3"),
            std::string::npos);
  for (const char* bad : {"n0=5", "n0=-1", "n0=x"})
    EXPECT_EQ(http_get(port(), plots() + "displacements.svg?view=kurtosis&" + bad).status, 400) << bad;
  const std::string single = svg_ok(port(), plots() + "displacements.svg?view=alpha2");
  EXPECT_NE(single.find("α₂ʰ (Δx, Δy)"), std::string::npos);
}

// Fig. 14: the fastest grains of one realization, one panel per p; the last tap by default.
TEST_P(HttpFigures, FastestGrainsOnePanelPerFraction) {
  const std::string fast = svg_ok(port(), plots() + "heterogeneity.svg?view=fast");
  EXPECT_EQ(count(fast, "<svg "), 5u);
  EXPECT_NE(fast.find("moved most in tap 5"), std::string::npos);
  EXPECT_NE(svg_ok(port(), plots() + "heterogeneity.svg?view=fast&tap=2&realization=1").find("realization 1: "),
            std::string::npos);
  EXPECT_EQ(http_get(port(), plots() + "heterogeneity.svg?view=fast&tap=0").status, 404);
}

// The msd JSON at another waiting time, computed from the same positions.
TEST_P(HttpFigures, MsdAtAnotherWaitingTime) {
  const std::string obs = "/v1/jobs/" + std::to_string(id()) + "/observables/msd";
  const Reply msd = http_get(port(), obs + "?t_w=3");
  ASSERT_EQ(msd.status, 200) << msd.body;
  EXPECT_EQ(msd.doc["t_w"], 3);
  EXPECT_EQ(msd.doc["t"], json({1, 2}));
  EXPECT_EQ(http_get(port(), obs).doc["t_w"], 1);
  EXPECT_EQ(http_get(port(), obs + "?t_w=9").status, 400);
}

// The page links every figure the scene makes.
// Phi(n) of the finished job: every tap drawn, tap 0 left of the log axis's break; when the fit
// converged, its legend gives the parameters with their errors and chi2/dof.
TEST_P(HttpFigures, PhiDrawsTapZeroAndTheFitWithItsErrors) {
  const std::string job = "/v1/jobs/" + std::to_string(id());
  const std::string phi = svg_ok(port(), plots() + "phi.svg?c=1");
  EXPECT_NE(phi.find("<g class=\"axis-break\">"), std::string::npos);
  EXPECT_EQ(phi.find("not shown"), std::string::npos);
  EXPECT_NE(phi.find("tap 0: the prepared pack"), std::string::npos);
  const std::size_t g = phi.find("<g class=\"markers\" data-index=\"0\"");
  ASSERT_NE(g, std::string::npos);
  EXPECT_EQ(count(phi.substr(g, phi.find("</g>", g) - g), "<circle"), 6u);  // taps 0..5
  EXPECT_NE(phi.find("mean of 2 of 2 realization(s)"), std::string::npos);
  const Reply fit = http_get(port(), job + "/fit?c=1");
  ASSERT_EQ(fit.status, 200);
  if (fit.doc["converged"].get<bool>()) {
    EXPECT_NE(phi.find("χ²/dof = "), std::string::npos);
    EXPECT_NE(phi.find("c = 1 (fixed)"), std::string::npos);
    EXPECT_NE(phi.find("Φ∞ = "), std::string::npos);
    EXPECT_NE(phi.find(" ± "), std::string::npos);
  }
}

TEST_P(HttpFigures, ThePageLinksEveryFigure) {
  const Reply page = http_get(port(), "/");
  ASSERT_EQ(page.status, 200);
  for (const char* link : {"heterogeneity.svg?view=taps", "heterogeneity.svg?view=fast",
                           "correlations.svg?view=volume", "trajectories.svg?view=z",
                           "displacements.svg?view=kurtosis", "displacements.svg?view=alpha2"})
    EXPECT_NE(page.body.find(plots() + link), std::string::npos) << link;
}

TEST_P(HttpFigureErrors, WhatTheSceneDidNotAskForIsAClearError) {
  LiveService svc(serve_options(1), fresh_location());
  const std::int64_t id = submit(svc.port(), tiny_scene(3, 1));
  ASSERT_EQ(wait_ended(svc.port(), id, 120), "done");
  const std::string plots = "/v1/jobs/" + std::to_string(id) + "/plots/";
  for (const char* q : {"heterogeneity.svg", "heterogeneity.svg?view=fast", "correlations.svg", "trajectories.svg"}) {
    const Reply r = http_get(svc.port(), plots + q);
    EXPECT_EQ(r.status, 404) << q;
    EXPECT_EQ(r.doc["error"], "no results") << q;
  }
  // No msd: the kurtosis needs its n0, the msd its t_w; given, they come from the positions.
  const Reply kurtosis = http_get(svc.port(), plots + "displacements.svg?view=kurtosis");
  EXPECT_EQ(kurtosis.status, 400);
  EXPECT_NE(kurtosis.doc["detail"].get<std::string>().find("n0 is required"), std::string::npos);
  EXPECT_EQ(http_get(svc.port(), plots + "displacements.svg?view=kurtosis&n0=1").status, 200);
  const std::string msd = "/v1/jobs/" + std::to_string(id) + "/observables/msd";
  EXPECT_EQ(http_get(svc.port(), msd).status, 404);
  EXPECT_EQ(http_get(svc.port(), msd + "?t_w=0").status, 200);
  EXPECT_EQ(http_get(svc.port(), "/v1/jobs/" + std::to_string(id) + "/observables/trajectories").status, 404);
}

}  // namespace
}  // namespace taplab::server::test

namespace taplab::server::test {
namespace {

// Jobs that never ran (no workers: they stay queued), for the figures and pages of jobs without
// taps.
class HttpJobPages : public ServiceTest {};
TAPLAB_ON_EVERY_BACKEND(HttpJobPages);

// A queued job's Phi(n) says so, instead of an empty 0-1 box.
TEST_P(HttpJobPages, PhiOfAJobWithoutTapsSaysNoTapsYet) {
  LiveService svc(serve_options(0), fresh_location());
  const std::int64_t id = submit(svc.port(), tiny_scene(3));
  const std::string svg = svg_ok(svc.port(), "/v1/jobs/" + std::to_string(id) + "/plots/phi.svg");
  EXPECT_NE(svg.find(">no taps yet (job queued)</text>"), std::string::npos) << svg;
  EXPECT_EQ(svg.find("class=\"tick-labels\""), std::string::npos);
  EXPECT_EQ(svg.find("class=\"markers\""), std::string::npos);
}

// 52 jobs: the page lists the newest 50 and links the older ones; page 2 lists jobs 1 and 2 and
// links back; a page before the first is a 400.
TEST_P(HttpJobPages, ThePageOfJobsPagesThroughThemNewestFirst) {
  LiveService svc(serve_options(0), fresh_location());
  std::vector<std::int64_t> ids;
  for (int k = 0; k < 52; ++k) ids.push_back(submit(svc.port(), tiny_scene(2)));
  auto listed = [](const std::string& page, std::int64_t id) {
    return page.find("<a href=\"/v1/jobs/" + std::to_string(id) + "\">") != std::string::npos;
  };
  const Reply first = http_get(svc.port(), "/");
  ASSERT_EQ(first.status, 200);
  EXPECT_TRUE(listed(first.body, ids.back()));
  EXPECT_TRUE(listed(first.body, ids[2]));
  EXPECT_FALSE(listed(first.body, ids[1]));
  EXPECT_NE(first.body.find("page 1 of 2"), std::string::npos);
  EXPECT_NE(first.body.find("href=\"/?page=2\""), std::string::npos);
  EXPECT_EQ(first.body.find("rel=\"prev\""), std::string::npos);

  const Reply second = http_get(svc.port(), "/?page=2");
  ASSERT_EQ(second.status, 200);
  EXPECT_TRUE(listed(second.body, ids[0]));
  EXPECT_TRUE(listed(second.body, ids[1]));
  EXPECT_FALSE(listed(second.body, ids[2]));
  EXPECT_NE(second.body.find("page 2 of 2 (jobs 51–52 of 52"), std::string::npos);
  EXPECT_NE(second.body.find("href=\"/?page=1\""), std::string::npos);
  EXPECT_EQ(second.body.find("rel=\"next\""), std::string::npos);

  EXPECT_EQ(http_get(svc.port(), "/?page=0").status, 400);
  EXPECT_EQ(http_get(svc.port(), "/?page=two").status, 400);
}

}  // namespace
}  // namespace taplab::server::test
