// The Hertz-Mindlin law (PHYSICS.md §2) against its analytic collision, its restitution curve and
// its energy; the same bits on every instruction set and thread count; LAMMPS's
// gran/hertz/history when `lmp` is on the PATH.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <unistd.h>

#include "engine/contact/hertz.hpp"
#include "engine/contact_kernel.hpp"
#include "engine/simulation.hpp"
#include "tests/engine/helpers.hpp"

using namespace taplab;

namespace {

// Johnson's constant: 2 (5/4)^{2/5} (2/5) B(2/5, 1/2).
const double kHertzDuration =
    2 * std::pow(1.25, 0.4) * 0.4 * std::tgamma(0.4) * std::tgamma(0.5) / std::tgamma(0.9);

engine::Scene hertz_scene(double e, double dt_fraction = 0.02) {
  engine::Scene sc = test::bare_scene({"contact"});
  sc.contact.law = "hertz";
  sc.contact.restitution = e;
  sc.integrator.dt_fraction = dt_fraction;
  sc.grains.count = 2;
  return sc;
}

using test::Collision;
using test::collide_pair;

// The restitution the law's curve gives two mobile grains at `speed`: zeta grows as v^{1/5}.
double curve_restitution(const engine::Model& md, double speed) {
  const double K = md.kn / std::sqrt(md.diameter);
  const double delta0 = std::pow(0.5 * md.mass * speed * speed / K, 0.4);
  const double zeta = md.gamma_n * std::pow(delta0, 1.5) / (speed * std::sqrt(md.diameter));
  return engine::hertz_collision(zeta).restitution;
}

}  // namespace

TEST(Hertz, DimensionlessCollisionHasJohnsonsDuration) {
  EXPECT_NEAR(kHertzDuration, 3.21807, 1e-5);
  const engine::HertzCollision c = engine::hertz_collision(0.0);
  EXPECT_NEAR(c.duration, kHertzDuration, 1e-7);
  EXPECT_NEAR(c.restitution, 1.0, 1e-7);
  // The damped collision lasts longer and rebounds slower; zeta_for inverts the restitution.
  double previous = 1.0;
  for (double zeta : {0.01, 0.1, 0.3, 1.0, 3.0}) {
    const engine::HertzCollision d = engine::hertz_collision(zeta);
    EXPECT_LT(d.restitution, previous);
    EXPECT_GT(d.duration, c.duration);
    EXPECT_NEAR(engine::hertz_zeta_for(d.restitution), zeta, 1e-9 * (1 + zeta));
    previous = d.restitution;
  }
}

// Undamped: t_c = 3.21807 (m_eff/K)^{2/5} v^{-1/5} at every impact speed, slope -1/5 on log-log.
TEST(Hertz, UndampedCollisionTimeScalesAsTheImpactSpeedToTheMinusOneFifth) {
  const engine::Scene sc = hertz_scene(1.0, 0.005);
  const engine::Model md = engine::derive_model(sc);
  EXPECT_EQ(md.gamma_n, 0.0);
  const double K = md.kn / std::sqrt(md.diameter), m_eff = 0.5 * md.mass;
  std::vector<double> log_v, log_t;
  for (double speed : {0.3, 3.0, 30.0, 300.0}) {
    const Collision c = collide_pair(sc, speed);
    const double analytic = kHertzDuration * std::pow(m_eff / K, 0.4) * std::pow(speed, -0.2);
    EXPECT_NEAR(c.duration / analytic, 1.0, 1e-3) << "speed " << speed;
    EXPECT_NEAR(c.restitution, 1.0, 1e-4) << "speed " << speed;
    log_v.push_back(std::log(speed));
    log_t.push_back(std::log(c.duration));
  }
  const double n = static_cast<double>(log_v.size());
  double sv = 0, st = 0, svv = 0, svt = 0;
  for (std::size_t k = 0; k < log_v.size(); ++k) {
    sv += log_v[k]; st += log_t[k]; svv += log_v[k] * log_v[k]; svt += log_v[k] * log_t[k];
  }
  const double slope = (n * svt - sv * st) / (n * svv - sv * sv);
  EXPECT_NEAR(slope, -0.2, 0.002);
  // dt is dt_fraction of the collision time at the reference speed sqrt(g d).
  EXPECT_NEAR(md.impact_speed, std::sqrt(981.0 * md.diameter), 1e-12);
  EXPECT_NEAR(md.collision_time,
              kHertzDuration * std::pow(m_eff / K, 0.4) * std::pow(md.impact_speed, -0.2),
              1e-6 * md.collision_time);
  EXPECT_DOUBLE_EQ(md.dt, 0.005 * md.collision_time);
}

// Damped: e is the scene's at sqrt(g d) and follows E(zeta(v)) elsewhere, falling with speed.
TEST(Hertz, DampedRestitutionFollowsItsCurveAcrossImpactSpeeds) {
  const engine::Scene sc = hertz_scene(0.8);
  const engine::Model md = engine::derive_model(sc);
  EXPECT_NEAR(curve_restitution(md, md.impact_speed), 0.8, 1e-9);
  const engine::Scene fine = hertz_scene(0.8, 0.0025);
  double previous = 1.0;
  for (double speed : {0.1, 1.0, md.impact_speed, 300.0, 3000.0}) {
    const double expected = curve_restitution(md, speed);
    EXPECT_NEAR(collide_pair(sc, speed).restitution, expected, 3e-3) << "speed " << speed;
    EXPECT_NEAR(collide_pair(fine, speed).restitution, expected, 2e-4) << "speed " << speed;
    EXPECT_LT(expected, previous);
    previous = expected;
  }
  EXPECT_NEAR(collide_pair(fine, md.impact_speed).restitution, 0.8, 2e-4);
}

// Against a frozen grain (m_eff = m) the same gamma_n gives Model::restitution_frozen at sqrt(g d).
TEST(Hertz, RestitutionAgainstAFrozenGrainUsesTheMobileMass) {
  engine::Scene sc = hertz_scene(0.8, 0.0025);
  sc.floor.type = engine::FloorType::rough;
  sc.grains.count = 1;
  const engine::Model md = engine::derive_model(sc);
  EXPECT_LT(md.restitution_frozen, 0.8);
  const double d = sc.grains.diameter, v = md.impact_speed;
  engine::Simulation sim(sc, {{10, 10, 10}}, {{10, 10, 10 + d}}, {{0, 0, -v}});
  for (int k = 0; k < 100000 && (k == 0 || sim.state().x[0].z - 10 < d); ++k) sim.step();
  EXPECT_NEAR(sim.state().v[0].z / v, md.restitution_frozen, 2e-4);
}

// Undamped, the energy with the elastic (2/5) K delta^{5/2} is conserved to O(dt^2).
TEST(Hertz, UndampedCollisionConservesEnergy) {
  const double coarse = collide_pair(hertz_scene(1.0, 0.02), 30.0).energy_error;
  const double fine = collide_pair(hertz_scene(1.0, 0.01), 30.0).energy_error;
  EXPECT_LT(coarse, 2e-3);
  EXPECT_GT(coarse, 0.0);
  EXPECT_NEAR(coarse / fine, 4.0, 0.6);
}

// The kernel's pair force: h (k_n delta - m_eff gamma_n v_n) along n, h = sqrt(delta / d).
TEST(Hertz, KernelGivesTheScaledNormalForce) {
  engine::ContactParams p;
  p.diameter = 1.0;
  p.radius = 0.5;
  p.kn = 1.962e8;
  p.damp_n = 700.0;
  p.dt = 1e-5;
  const std::vector<double> x = {0, 0, 0, -0.99, 0, 0}, v = {1.5, 0, 0, -2.0, 0, 0};
  // One pair, in arrays as long as a vector of the widest gather.
  const std::vector<int> owner(8, 0), j(8, 1);
  const std::vector<std::int32_t> kx(8, 0), ky(8, 0);
  std::vector<double> f(3 * 8, 0.0), overlaps(8, 0.0);
  engine::PairArrays a;
  a.owner = owner.data(); a.j = j.data(); a.kx = kx.data(); a.ky = ky.data(); a.period = 20;
  a.fx = f.data(); a.fy = f.data() + 8; a.fz = f.data() + 16; a.overlap = overlaps.data();
  const engine::GrainArrays g{x.data(), v.data(), nullptr};
  engine::contact_pairs(engine::contact_law_index<engine::Hertz>(), engine::Springs::none, false, p,
                        g, a, 0, 1);
  const double delta = 0.01, vn = 3.5;
  const double fx = f[0], fy = f[8], fz = f[16], overlap = overlaps[0];
  EXPECT_NEAR(overlap, delta, 1e-15);
  EXPECT_NEAR(fx, std::sqrt(delta) * (p.kn * delta - p.damp_n * vn), 1e-9 * std::abs(fx));
  EXPECT_EQ(fy, 0.0);
  EXPECT_EQ(fz, 0.0);
  const engine::ElasticLaw law{engine::contact_law_index<engine::Hertz>(), p.kn, 0.0, p.diameter};
  EXPECT_DOUBLE_EQ(law.normal_force(delta), p.kn * std::pow(delta, 1.5));
  EXPECT_DOUBLE_EQ(law.normal_energy(delta), 0.4 * p.kn * std::pow(delta, 2.5));
}

// The stirred pack under Hertz (friction, sliding, drag, rebuilds): the same bits on every
// instruction set and for 1 and 2 threads.
TEST(Hertz, SameBitsOnEveryInstructionSetAndThreadCount) {
  test::StirredPack pack = test::stirred_pack(150);
  pack.scene.contact.law = "hertz";
  const engine::KernelIsa widest = engine::kernel_isa();
  engine::set_kernel_isa(engine::KernelIsa::baseline);
  const test::StirredRun ref = test::run_stirred(pack, 1);
  EXPECT_GT(ref.springs_mid, 10u);
  for (engine::KernelIsa isa : {engine::KernelIsa::baseline, engine::KernelIsa::avx2, engine::KernelIsa::avx512}) {
    if (!engine::kernel_isa_available(isa)) continue;
    engine::set_kernel_isa(isa);
    for (int threads : {1, 2}) EXPECT_EQ(test::run_stirred(pack, threads), ref) << engine::kernel_isa_name(isa);
  }
  engine::set_kernel_isa(widest);
  pack.scene.contact.law = "linear";
  EXPECT_NE(test::run_stirred(pack, 1).hash, ref.hash);
}

namespace {

// The rebound v_rel' / v_rel of two grains meeting head-on at `speed` in LAMMPS (cgs units):
// gran/hertz/history scales by sqrt(delta R_i R_j / (R_i + R_j)) = (d/2) sqrt(delta/d) for equal
// grains, so its k_n, k_t and gamma_n are 2/d times taplab's; same dt, velocity Verlet.
double lammps_rebound(const engine::Model& md, double speed, const std::filesystem::path& dir) {
  const double d = md.diameter;
  const double K = md.kn / std::sqrt(d);
  const double t_c = 3.21807 * std::pow(0.5 * md.mass / K, 0.4) * std::pow(speed, -0.2);
  const long steps = static_cast<long>(std::ceil(5 * t_c / md.dt)) + 10;  // damping lengthens it
  std::ostringstream in;
  in.precision(17);
  in << "units cgs\natom_style sphere\natom_modify map array\nboundary p p p\n"
     << "region box block 0 20 0 20 0 20\ncreate_box 1 box\n"
     << "create_atoms 1 single " << 10 - 0.5 * d << " 10 10\n"
     << "create_atoms 1 single " << 10 + 0.5 * d << " 10 10\n"
     << "set atom * diameter " << d << "\n"
     << "set atom * density " << md.mass / (std::acos(-1.0) / 6 * d * d * d) << "\n"
     << "velocity all set 0 0 0\nset atom 1 vx " << 0.5 * speed << "\nset atom 2 vx " << -0.5 * speed << "\n"
     << "pair_style gran/hertz/history " << 2 * md.kn / d << " " << 2 * md.kt / d << " "
     << 2 * md.gamma_n / d << " 0.0 " << md.mu << " 1\n"
     << "pair_coeff * *\nneighbor " << 0.1 * d << " bin\ncomm_modify vel yes\nfix 1 all nve/sphere\n"
     << "timestep " << md.dt << "\nthermo " << steps << "\nrun " << steps << "\n"
     << "variable v1 equal vx[1]\nvariable v2 equal vx[2]\n"
     << "print \"${v1} ${v2}\" file " << (dir / "rebound.txt").string() << "\n";
  std::ofstream(dir / "in.pair") << in.str();
  const std::string cmd = "cd '" + dir.string() + "' && lmp -in in.pair -log none -screen none > lmp.out 2>&1";
  if (std::system(cmd.c_str()) != 0) {
    ADD_FAILURE() << "lmp failed: see " << (dir / "lmp.out").string();
    return 0;
  }
  double v1 = 0, v2 = 0;
  std::ifstream(dir / "rebound.txt") >> v1 >> v2;
  return (v2 - v1) / speed;
}

}  // namespace

// LAMMPS's gran/hertz/history on the same two grains, undamped and with the damping taplab
// derives from e = 0.8, at three impact speeds: the same rebound to the last few digits.
TEST(HertzVsLammps, ReboundMatchesGranHertzHistory) {
  if (std::system("command -v lmp > /dev/null 2>&1") != 0) GTEST_SKIP() << "lmp is not on the PATH";
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("taplab-hertz-lammps-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  for (double e : {1.0, 0.8}) {
    const engine::Scene sc = hertz_scene(e);
    const engine::Model md = engine::derive_model(sc);
    for (double speed : {3.0, md.impact_speed, 300.0}) {
      const double ours = collide_pair(sc, speed).restitution;
      const double theirs = lammps_rebound(md, speed, dir);
      std::printf("e %.2f  v %8.3f cm/s  taplab %.12f  LAMMPS %.12f  curve %.12f\n", e, speed, ours,
                  theirs, curve_restitution(md, speed));
      EXPECT_NEAR(ours, theirs, 1e-9) << "e " << e << " speed " << speed;
    }
  }
  std::filesystem::remove_all(dir);
}
