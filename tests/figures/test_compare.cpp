// Several jobs side by side (server/figures/compare.hpp): the job list, the power law tau(V) recovered
// from synthetic compaction times with its reported uncertainty, the JSON, and the two figures.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <string>

#include "engine/random.hpp"
#include "observables/compaction_fit.hpp"
#include "server/figures/compare.hpp"
#include "tests/figures/xml_check.hpp"

using namespace taplab;
using server::CompareError;
using server::ComparedJob;

namespace {

using taplab::test::count;

int status_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const CompareError& e) {
    return e.status();
  }
  return 0;
}

double normal(engine::Random& rng) {  // Box-Muller
  const double u = 1.0 - rng.uniform(), w = rng.uniform();
  return std::sqrt(-2.0 * std::log(u)) * std::cos(2.0 * std::numbers::pi * w);
}

// A finished job at velocity v whose fit converged with these tau and Phi_inf, and a Phi(n) of a
// few taps (the figures draw them).
ComparedJob job(std::int64_t id, double v, double tau0, double tau, double sigma_tau, double phi_inf = 0.6) {
  ComparedJob c;
  c.job.id = id;
  c.job.status = "done";
  c.job.realizations = 2;
  c.job.taps = 20;
  c.fluid_velocity = v;
  c.pulse_duration = tau0;
  for (int n = 0; n <= 20; ++n) {
    c.phi.tap.push_back(n);
    c.phi.mean.push_back(observables::stretched_exponential(n, phi_inf, 0.57, tau, 1.0));
    c.phi.standard_error.push_back(0.001);
    c.phi.count.push_back(2);
  }
  c.fit.from = 0;
  c.fit.to = 20;
  c.fit.points = 21;
  c.fit.fit.converged = true;
  c.fit.fit.message = "converged";
  c.fit.fit.phi_inf = phi_inf;
  c.fit.fit.phi_0 = 0.57;
  c.fit.fit.tau = tau;
  c.fit.fit.c = 1.0;
  c.fit.fit.sigma_tau = sigma_tau;
  c.fit.fit.sigma_phi_inf = 0.002;
  c.diffusion_note = "the scene has no msd";
  return c;
}

}  // namespace

TEST(Compare, JobListsAreDistinctPositiveIds) {
  EXPECT_EQ(server::parse_job_list("3,1,2"), (std::vector<std::int64_t>{3, 1, 2}));
  EXPECT_EQ(server::parse_job_list("7"), (std::vector<std::int64_t>{7}));
  for (const char* bad : {"", "1,,2", "1,a", "0", "-1", "1,2,", "1 ,2", "2,2", "99999999999999999999"})
    EXPECT_EQ(status_of([&] { server::parse_job_list(bad); }), 400) << bad;
  try {
    server::parse_job_list("4,x5");
  } catch (const CompareError& e) {
    EXPECT_NE(std::string(e.what()).find("'x5'"), std::string::npos) << e.what();
  }
  std::string many;
  for (int k = 1; k <= 51; ++k) many += (k > 1 ? "," : "") + std::to_string(k);
  EXPECT_EQ(status_of([&] { server::parse_job_list(many); }), 400);
}

TEST(Compare, PowerLawRecoversBetaWithinItsError) {
  // tau = 50 V^-1.17 with 5 % log-normal scatter, the fit errors saying 5 %: the paper's law.
  engine::Random rng(3);
  std::vector<ComparedJob> jobs;
  for (int k = 0; k < 24; ++k) {
    const double v = 0.1 * std::pow(20.0, k / 23.0);
    const double tau = 50 * std::pow(v, -1.17) * std::exp(0.05 * normal(rng));
    jobs.push_back(job(k + 1, v, 0.03, tau, 0.05 * tau));
  }
  // A second pulse duration, exactly on tau = 20 V^-0.5: its own law, chi2 = 0.
  for (int k = 0; k < 3; ++k) {
    const double v = 0.2 * (k + 1);
    jobs.push_back(job(100 + k, v, 0.01, 20 * std::pow(v, -0.5), 1.0));
  }
  const auto laws = server::tau_power_laws(jobs);
  ASSERT_EQ(laws.size(), 2u);
  const auto& slow = laws[1].pulse_duration == 0.03 ? laws[1] : laws[0];
  const auto& fast = laws[1].pulse_duration == 0.03 ? laws[0] : laws[1];
  EXPECT_EQ(slow.points, 24);
  EXPECT_TRUE(slow.weighted);
  EXPECT_NEAR(slow.beta, 1.17, 3 * slow.beta_error);
  EXPECT_GT(slow.beta_error, 0.0);
  EXPECT_LT(slow.beta_error, 0.05);
  EXPECT_NEAR(slow.chi2_per_dof, 1.0, 0.6);  // 22 dof: chi2/dof ~ 1 +- 0.3
  EXPECT_NEAR(fast.beta, 0.5, 1e-12);
  EXPECT_NEAR(fast.prefactor, 20.0, 1e-9);
  EXPECT_NEAR(fast.chi2, 0.0, 1e-20);
  // One velocity is no law; a fit that did not converge is left out.
  std::vector<ComparedJob> one = {job(1, 0.2, 0.03, 40, 2), job(2, 0.2, 0.03, 41, 2), job(3, 0.4, 0.03, 20, 1)};
  one[2].fit.fit.converged = false;
  EXPECT_TRUE(server::tau_power_laws(one).empty());
}

TEST(Compare, UnconvergedFitsAreRefusedNamingTheJob) {
  std::vector<ComparedJob> jobs = {job(4, 0.2, 0.03, 40, 2), job(9, 0.4, 0.03, 20, 1)};
  EXPECT_NO_THROW(server::require_converged(jobs));
  jobs[1].fit.fit.converged = false;
  jobs[1].fit.fit.message = "not enough taps to fit: 3 in range, 5 needed";
  try {
    server::require_converged(jobs);
    ADD_FAILURE() << "no error";
  } catch (const CompareError& e) {
    EXPECT_EQ(e.status(), 422);
    EXPECT_NE(std::string(e.what()).find("job 9: not enough taps"), std::string::npos) << e.what();
  }
  EXPECT_EQ(status_of([&] { server::compare_tau_svg(jobs, ""); }), 422);
  // Phi(n) is still drawn, without that fit, and says so.
  const std::string phi = server::compare_phi_svg(jobs);
  EXPECT_EQ(taplab::test::check_xml(phi).error, std::nullopt);
  EXPECT_NE(phi.find("no fit drawn for job 9: not enough taps"), std::string::npos);
  EXPECT_NE(phi.find("fit, job 4:"), std::string::npos);
  EXPECT_EQ(phi.find("fit, job 9:"), std::string::npos);
}

TEST(Compare, JsonGivesEachJobsVelocityFitAndTheLaw) {
  const std::vector<ComparedJob> jobs = {job(1, 0.2, 0.03, 40, 2), job(2, 0.4, 0.03, 20, 1),
                                         job(3, 0.8, 0.03, 10, 0.5)};
  const auto j = server::compare_json(jobs, {0, std::nullopt, 1.0});
  ASSERT_EQ(j["jobs"].size(), 3u);
  EXPECT_EQ(j["jobs"][1]["job"], 2);
  EXPECT_DOUBLE_EQ(j["jobs"][1]["fluid_velocity"].get<double>(), 0.4);
  EXPECT_DOUBLE_EQ(j["jobs"][1]["fit"]["parameters"]["tau"]["value"].get<double>(), 20.0);
  EXPECT_TRUE(j["jobs"][1]["diffusion"].is_null());
  EXPECT_EQ(j["jobs"][1]["diffusion_note"], "the scene has no msd");
  EXPECT_EQ(j["fit_options"]["c"], 1.0);
  ASSERT_EQ(j["tau_power_laws"].size(), 1u);
  EXPECT_NEAR(j["tau_power_laws"][0]["beta"]["value"].get<double>(), 1.0, 1e-12);  // tau = 8 / V
  EXPECT_EQ(j["tau_power_laws"][0]["jobs"], (nlohmann::json{1, 2, 3}));
}

TEST(Compare, FiguresOverlayTheJobsAndPanelTauAndPhiInf) {
  std::vector<ComparedJob> jobs = {job(1, 0.2, 0.03, 40, 2, 0.61), job(2, 0.4, 0.03, 20, 1, 0.60),
                                   job(3, 0.8, 0.03, 10, 0.5, 0.59)};
  const std::string phi = server::compare_phi_svg(jobs);
  ASSERT_EQ(taplab::test::check_xml(phi).error, std::nullopt);
  for (const char* label : {"V = 0.2 cm/s, τ₀ = 0.03 s (job 1)", "V = 0.8 cm/s, τ₀ = 0.03 s (job 3)", "fit, job 2:"})
    EXPECT_NE(phi.find(label), std::string::npos) << label;
  EXPECT_EQ(count(phi, "stroke-dasharray=\"6 4\""), 3u + 3u);  // each fit and its legend entry
  EXPECT_NE(phi.find(">tap n [1]</text>"), std::string::npos);
  // Each fit's legend entry gives its errors and chi2/dof; each job's, its realizations.
  EXPECT_EQ(count(phi, "χ²/dof = "), 3u);
  EXPECT_GE(count(phi, " ± "), 3u * 2u);  // Φ∞ and τ of each fit (c too when it has an error)
  EXPECT_NE(phi.find("(job 1), 2 realization(s)"), std::string::npos);

  const std::string both = server::compare_tau_svg(jobs, "");
  const auto check = taplab::test::check_xml(both);
  ASSERT_EQ(check.error, std::nullopt) << *check.error;
  EXPECT_EQ(count(both, "<svg "), 3u);  // the document and its two panels
  EXPECT_NE(both.find(">τ [taps]</text>"), std::string::npos);
  EXPECT_NE(both.find(">Φ∞ [1]</text>"), std::string::npos);
  EXPECT_NE(both.find("β = 1 ± "), std::string::npos);
  const std::string tau = server::compare_tau_svg(jobs, "tau");
  EXPECT_EQ(count(tau, "<svg "), 1u);
  EXPECT_NE(tau.find(">V [cm/s]</text>"), std::string::npos);
  EXPECT_EQ(status_of([&] { server::compare_tau_svg(jobs, "sideways"); }), 400);
  // 1/D needs every job's D.
  EXPECT_EQ(status_of([&] { server::compare_tau_svg(jobs, "diffusion"); }), 422);
  for (auto& c : jobs) c.diffusion = server::ComparedDiffusion{10, 0.01 * c.fluid_velocity, 1e-4, 2e-4, 2};
  const std::string diffusion = server::compare_tau_svg(jobs, "diffusion");
  EXPECT_EQ(taplab::test::check_xml(diffusion).error, std::nullopt);
  EXPECT_NE(diffusion.find(">1/D [taps/d²]</text>"), std::string::npos);
  // The inset of Fig. 5: tau against 1/D, one marker per job.
  const std::string einstein = server::compare_tau_svg(jobs, "stokes_einstein");
  EXPECT_EQ(taplab::test::check_xml(einstein).error, std::nullopt);
  EXPECT_NE(einstein.find(">1/D [taps/d²]</text>"), std::string::npos);
  EXPECT_NE(einstein.find(">τ [taps]</text>"), std::string::npos);
  const std::size_t g = einstein.find("<g class=\"markers\" data-index=\"0\"");
  ASSERT_NE(g, std::string::npos);
  EXPECT_EQ(count(einstein.substr(g, einstein.find("</g>", g) - g), "/>"), 3u);
  jobs[0].fit.fit.converged = false;
  EXPECT_EQ(status_of([&] { server::compare_tau_svg(jobs, "stokes_einstein"); }), 422);
  EXPECT_NO_THROW(server::compare_tau_svg(jobs, "diffusion"));  // 1/D needs no fit
}
