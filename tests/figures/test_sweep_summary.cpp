// A sweep's summary (server/figures/sweep.hpp) on synthetic children whose Phi(n) follow the
// stretched exponential exactly with tau = 40 V^-1.17: the fits and the law across V come back.
#include <gtest/gtest.h>

#include <cmath>

#include "api/scene_json.hpp"
#include "observables/compaction_fit.hpp"
#include "server/figures/sweep.hpp"
#include "store/sqlite/sqlite_store.hpp"

using namespace taplab;
using nlohmann::json;

namespace {

store::JobRow row(std::int64_t id, const std::string& status) {
  store::JobRow j;
  j.id = id;
  j.status = status;
  return j;
}

}  // namespace

TEST(SweepSummary, StatusFollowsTheChildren) {
  using server::sweep_status;
  EXPECT_EQ(sweep_status({row(1, "queued"), row(2, "queued")}), "queued");
  EXPECT_EQ(sweep_status({row(1, "done"), row(2, "queued")}), "running");
  EXPECT_EQ(sweep_status({row(1, "failed"), row(2, "running")}), "running");
  EXPECT_EQ(sweep_status({row(1, "done"), row(2, "done")}), "done");
  EXPECT_EQ(sweep_status({row(1, "done"), row(2, "failed"), row(3, "cancelled")}), "failed");
  EXPECT_EQ(sweep_status({row(1, "done"), row(2, "cancelled")}), "cancelled");
}

TEST(SweepSummary, FitsEachPointAndRecoversTheLawAcrossV) {
  store::SqliteStore st(":memory:");
  const std::vector<double> velocities{0.2, 0.4, 0.8, 1.6};
  const std::vector<double> pulses{0.03, 0.05};
  const int taps = 80;
  store::NewSweep s;
  s.axes = json({{"/protocol/fluid_velocity", velocities}, {"/protocol/pulse_duration", pulses}}).dump();
  s.body = json({{"scene", json::object()}, {"axes", json::parse(s.axes)}}).dump();
  std::vector<double> tau_of;
  for (const double v : velocities)
    for (const double t0 : pulses) {
      engine::Scene scene;
      scene.grains.count = 1;
      scene.realizations = 2;
      scene.protocol.taps = taps;
      scene.protocol.fluid_velocity = v;
      scene.protocol.pulse_duration = t0;
      const std::string text = api::scene_to_json(scene).dump();
      s.jobs.push_back({text, text, 1, 2, taps, 1, std::nullopt, std::nullopt});
      s.points.push_back(json({{"/protocol/fluid_velocity", v}, {"/protocol/pulse_duration", t0}}).dump());
      // The longer pulse compacts twice as fast, with the same exponent.
      tau_of.push_back((t0 == 0.03 ? 40.0 : 20.0) * std::pow(v, -1.17));
    }
  const auto id = st.create_sweep_if_room(s, 100);
  ASSERT_TRUE(id);
  const store::SweepRow sweep = *st.sweep(*id);
  // Every child but the last done; the last still running.
  for (std::size_t k = 0; k < sweep.jobs.size(); ++k) {
    const std::int64_t job = sweep.jobs[k];
    st.mark_running(job);
    for (int r = 0; r < 2; ++r)
      for (int n = 0; n <= taps; ++n) {
        engine::TapRecord rec;
        rec.realization = r;
        rec.tap = n;
        // The two realizations straddle the law: their mean is on it, its error 1e-4.
        rec.phi = observables::stretched_exponential(n, 0.62, 0.57, tau_of[k], 0.8) + (r == 0 ? 1e-4 : -1e-4);
        const engine::Vec3 p{0.5, 0.5, 0.5};
        st.append_tap(job, rec, std::span<const engine::Vec3>(&p, 1));
      }
    if (k + 1 < sweep.jobs.size()) st.finish_job(job, "done", std::nullopt);
  }
  const json out = server::sweep_summary(st, sweep, {});
  EXPECT_EQ(out["status"], "running");
  ASSERT_EQ(out["points"].size(), 8u);
  EXPECT_EQ(out["pending"], json::array({sweep.jobs.back()}));
  for (std::size_t k = 0; k + 1 < 8; ++k) {
    const json& p = out["points"][k];
    ASSERT_TRUE(p["fit"]["converged"].get<bool>()) << p.dump();
    EXPECT_NEAR(p["fit"]["parameters"]["tau"]["value"].get<double>(), tau_of[k], 1e-4 * tau_of[k]);
    EXPECT_NEAR(p["fit"]["parameters"]["c"]["value"].get<double>(), 0.8, 1e-4);
    EXPECT_TRUE(p["tau_resolved"].get<bool>());
    EXPECT_TRUE(p["diffusion"].is_null());
    EXPECT_TRUE(p["tau_times_D"].is_null());
  }
  EXPECT_TRUE(out["points"][7]["fit"].is_null());
  // One law per pulse duration (the other axis), each across the velocities it has.
  ASSERT_EQ(out["power_laws"].size(), 2u);
  for (const auto& law : out["power_laws"]) {
    const double t0 = law["axes_held"]["/protocol/pulse_duration"];
    EXPECT_EQ(law["tau"]["points"], t0 == 0.03 ? 4 : 3);
    EXPECT_NEAR(law["tau"]["beta"]["value"].get<double>(), 1.17, 1e-4) << law.dump();
    EXPECT_NEAR(law["tau"]["prefactor"]["value"].get<double>(), t0 == 0.03 ? 40.0 : 20.0, 1e-2);
    EXPECT_TRUE(law["diffusion"].is_null());
    EXPECT_TRUE(law["tau_unresolved_jobs"].empty());
    EXPECT_FALSE(law["diffusion_note"].get<std::string>().empty());
  }
  // The plots draw the children that are done.
  EXPECT_NE(server::sweep_plot(st, sweep, "phi").find("<svg"), std::string::npos);
  EXPECT_NE(server::sweep_plot(st, sweep, "laws").find("<svg"), std::string::npos);
}
