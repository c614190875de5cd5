// The vectorised contact law: every instruction set gives the same bits; the law's invariants hold
// lane by lane; a simulation gives the same bits for any number of threads.
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <vector>

#include "engine/contact_kernel.hpp"
#include "engine/protocol.hpp"
#include "engine/random.hpp"
#include "engine/simulation.hpp"
#include "tests/engine/helpers.hpp"

using namespace taplab;
using engine::KernelIsa;
using engine::PairBlock;

namespace {

engine::ContactParams params(double damp_t) {
  engine::ContactParams p;
  p.diameter = 0.2;
  p.radius = 0.1;
  p.kn = 1.962e8;
  p.kt = 2.0 / 7.0 * p.kn;
  p.damp_n = 1e-3 * 2800;
  p.damp_t = damp_t;
  p.mu = 0.5;
  p.dt = 3.18e-6;
  return p;
}

// Lanes of every kind: apart, touching, touching with a spring far past the Coulomb cap (sliding),
// a spring with a large normal part (a frame that turned a lot), a zero spring, -0.0 components.
PairBlock random_block(std::uint64_t seed) {
  engine::Random rng(seed);
  PairBlock b{};
  for (int l = 0; l < PairBlock::kLanes; ++l) {
    const double r = l % 5 == 0 ? rng.uniform(0.2, 0.22) : rng.uniform(0.199, 0.19999);
    const double ct = rng.uniform(-1, 1), ph = rng.uniform(0, 6.283185307179586);
    const double st = std::sqrt(1 - ct * ct);
    b.dx[l] = r * st * std::cos(ph); b.dy[l] = r * st * std::sin(ph); b.dz[l] = r * ct;
    b.vx[l] = rng.uniform(-5, 5); b.vy[l] = rng.uniform(-5, 5); b.vz[l] = rng.uniform(-5, 5);
    b.wx[l] = rng.uniform(-50, 50); b.wy[l] = rng.uniform(-50, 50); b.wz[l] = rng.uniform(-50, 50);
    const double scale = l % 3 == 0 ? 1e-3 : 1e-7;  // 1e-3 cm: far past the cap
    b.sx[l] = rng.uniform(-scale, scale); b.sy[l] = rng.uniform(-scale, scale);
    b.sz[l] = rng.uniform(-scale, scale);
    if (l % 7 == 0) b.sx[l] = b.sy[l] = b.sz[l] = 0.0;
    if (l % 11 == 0) b.sy[l] = -0.0;
  }
  return b;
}

std::vector<std::uint64_t> bits(const PairBlock& b) {
  std::vector<std::uint64_t> out;
  for (const double* a : {b.fx, b.fy, b.fz, b.tx, b.ty, b.tz, b.sx, b.sy, b.sz, b.overlap})
    for (int l = 0; l < PairBlock::kLanes; ++l) out.push_back(std::bit_cast<std::uint64_t>(a[l]));
  return out;
}

struct IsaGuard {
  KernelIsa saved = engine::kernel_isa();
  ~IsaGuard() { engine::set_kernel_isa(saved); }
};

}  // namespace

TEST(ContactKernel, EveryInstructionSetGivesTheSameBits) {
  IsaGuard guard;
  int compared = 0;
  for (double damp_t : {0.0, 1.4}) {
    const engine::ContactParams p = params(damp_t);
    for (std::uint64_t seed = 1; seed <= 20; ++seed) {
      for (int lanes : {PairBlock::kLanes, 13}) {
        using Fn = void (*)(const engine::ContactParams&, PairBlock&, int);
        for (Fn fn : {Fn{engine::contact_block_advance}, Fn{engine::contact_block_static},
                      Fn{engine::contact_block_frictionless}}) {
          engine::set_kernel_isa(KernelIsa::baseline);
          PairBlock ref = random_block(seed);
          fn(p, ref, lanes);
          for (KernelIsa isa : {KernelIsa::avx2, KernelIsa::avx512}) {
            if (!engine::kernel_isa_available(isa)) continue;
            engine::set_kernel_isa(isa);
            PairBlock b = random_block(seed);
            fn(p, b, lanes);
            ASSERT_EQ(bits(b), bits(ref)) << engine::kernel_isa_name(isa) << " seed " << seed;
            ++compared;
          }
        }
      }
    }
  }
  if (compared == 0) GTEST_SKIP() << "this CPU has only the baseline instruction set";
}

TEST(ContactKernel, SetKernelIsaRejectsWhatTheCpuLacks) {
  IsaGuard guard;
  for (KernelIsa isa : {KernelIsa::baseline, KernelIsa::avx2, KernelIsa::avx512}) {
    if (engine::kernel_isa_available(isa)) {
      EXPECT_NO_THROW(engine::set_kernel_isa(isa));
      EXPECT_EQ(engine::kernel_isa(), isa);
    } else {
      EXPECT_THROW(engine::set_kernel_isa(isa), std::invalid_argument);
    }
  }
}

// The law, lane by lane, against its definition (PHYSICS.md §2).
TEST(ContactKernel, LanesObeyTheContactLaw) {
  for (double damp_t : {0.0, 1.4}) {
    const engine::ContactParams p = params(damp_t);
    for (std::uint64_t seed = 1; seed <= 10; ++seed) {
      const PairBlock in = random_block(seed);
      PairBlock b = in;
      engine::contact_block_advance(p, b, PairBlock::kLanes);
      int sliding = 0, sticking = 0, apart = 0;
      for (int l = 0; l < PairBlock::kLanes; ++l) {
        const double r = std::sqrt(in.dx[l] * in.dx[l] + in.dy[l] * in.dy[l] + in.dz[l] * in.dz[l]);
        if (r >= p.diameter) {
          ++apart;
          for (double v : {b.fx[l], b.fy[l], b.fz[l], b.tx[l], b.ty[l], b.tz[l], b.sx[l], b.sy[l],
                           b.sz[l], b.overlap[l]})
            EXPECT_EQ(v, 0.0);
          continue;
        }
        const double n[3] = {in.dx[l] / r, in.dy[l] / r, in.dz[l] / r};
        EXPECT_NEAR(b.overlap[l], p.diameter - r, 1e-15);
        // Contact-point velocity and its normal part.
        const double w[3] = {in.wx[l], in.wy[l], in.wz[l]};
        const double wxn[3] = {w[1] * n[2] - w[2] * n[1], w[2] * n[0] - w[0] * n[2],
                               w[0] * n[1] - w[1] * n[0]};
        const double vc[3] = {in.vx[l] - p.radius * wxn[0], in.vy[l] - p.radius * wxn[1],
                              in.vz[l] - p.radius * wxn[2]};
        const double vn = vc[0] * n[0] + vc[1] * n[1] + vc[2] * n[2];
        const double fn = p.kn * (p.diameter - r) - p.damp_n * vn;
        const double f[3] = {b.fx[l], b.fy[l], b.fz[l]};
        const double f_n = f[0] * n[0] + f[1] * n[1] + f[2] * n[2];
        EXPECT_NEAR(f_n, fn, 1e-9 * std::abs(fn) + 1e-6);
        const double ft[3] = {f[0] - f_n * n[0], f[1] - f_n * n[1], f[2] - f_n * n[2]};
        const double ftm = std::sqrt(ft[0] * ft[0] + ft[1] * ft[1] + ft[2] * ft[2]);
        EXPECT_LE(ftm, p.mu * std::abs(fn) * (1 + 1e-9) + 1e-9);  // Coulomb
        // The spring lies in the tangent plane.
        const double s[3] = {b.sx[l], b.sy[l], b.sz[l]};
        const double sm = std::sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
        EXPECT_LE(std::abs(s[0] * n[0] + s[1] * n[1] + s[2] * n[2]), 1e-12 * sm + 1e-300);
        // Torque on i: -R n x F_t.
        const double tq[3] = {-p.radius * (n[1] * ft[2] - n[2] * ft[1]),
                              -p.radius * (n[2] * ft[0] - n[0] * ft[2]),
                              -p.radius * (n[0] * ft[1] - n[1] * ft[0])};
        EXPECT_NEAR(b.tx[l], tq[0], 1e-9 * (ftm * p.radius) + 1e-12);
        EXPECT_NEAR(b.ty[l], tq[1], 1e-9 * (ftm * p.radius) + 1e-12);
        EXPECT_NEAR(b.tz[l], tq[2], 1e-9 * (ftm * p.radius) + 1e-12);
        if (ftm >= p.mu * std::abs(fn) * (1 - 1e-12)) {
          ++sliding;
          // A sliding contact's spring gives exactly the capped force (with gamma_t = 0).
          if (damp_t == 0) { EXPECT_NEAR(p.kt * sm, ftm, 1e-9 * ftm); }
        } else {
          ++sticking;
          // A sticking spring: old spring + v_t dt, projected, length kept.
          const double vt[3] = {vc[0] - vn * n[0], vc[1] - vn * n[1], vc[2] - vn * n[2]};
          const double s1[3] = {in.sx[l] + vt[0] * p.dt, in.sy[l] + vt[1] * p.dt,
                                in.sz[l] + vt[2] * p.dt};
          const double len1 = std::sqrt(s1[0] * s1[0] + s1[1] * s1[1] + s1[2] * s1[2]);
          EXPECT_NEAR(sm, len1, 1e-12 * len1);
        }
      }
      EXPECT_GT(sliding, 0);
      EXPECT_GT(sticking, 0);
      EXPECT_GT(apart, 0);
    }
  }
}

// A stirred, compressed lattice above the rough floor, dry, then in a fluid that flows up and stops (drag with Phi_l refreshes, neighbour-list rebuilds, contacts forming and sliding): the
// same bits with 1, 2 and 3 threads for positions, velocities, spins and springs.
TEST(Threads, ResultsAreTheSameBitsForAnyThreadCount) {
  engine::Scene sc = test::small_pack(300, 3.0, 0.01, 2.0);
  sc.fluid.gamma = 100.0;
  sc.fluid.refresh_steps = 20;
  engine::Random rng(7);
  const double d = sc.grains.diameter;
  const auto floor = engine::make_rough_floor(sc.box.side, d, rng);
  // Layers 0.995 d apart of square lattices of spacing d, jittered by 0.002 d: every grain
  // starts pressed against the layers above and below and touching some in-layer neighbours.
  std::vector<engine::Vec3> column;
  const int row = static_cast<int>(sc.box.side / d);
  const double a = sc.box.side / row;
  for (int i = 0; column.size() < static_cast<std::size_t>(sc.grains.count); ++i)
    column.push_back({(i % row + 0.5) * a + rng.uniform(-0.002, 0.002) * d,
                      ((i / row) % row + 0.5) * a + rng.uniform(-0.002, 0.002) * d,
                      1.6 * d + (i / (row * row)) * 0.995 * d});
  std::vector<engine::Vec3> v, w;  // stirred: grains collide at once
  for (int i = 0; i < sc.grains.count; ++i) {
    v.push_back({rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-3, 3)});
    w.push_back({rng.uniform(-100, 100), rng.uniform(-100, 100), rng.uniform(-100, 100)});
  }
  auto run = [&](int threads) {
    engine::Simulation sim(sc, floor, column, v, w);
    sim.set_threads(threads);
    EXPECT_EQ(sim.threads(), threads);
    sim.set_drag_enabled(false);  // stirred grains collide before any drag slows them
    sim.run(1500);
    const std::size_t springs_mid = sim.springs().size();
    sim.set_drag_enabled(true);
    sim.set_fluid_velocity(2.0);
    sim.run(1000);
    sim.set_fluid_velocity(0.0);
    for (int k = 0; k < 20; ++k) sim.run(100);  // as the protocols call it: a few steps at a time
    std::uint64_t h = test::state_hash(sim.state());
    for (const auto& sp : sim.springs())
      for (double c : {sp.shear.x, sp.shear.y, sp.shear.z})
        h = h * 1099511628211ULL ^ std::bit_cast<std::uint64_t>(c);
    for (double phi : sim.local_fractions()) h = h * 1099511628211ULL ^ std::bit_cast<std::uint64_t>(phi);
    return std::tuple{h, springs_mid, sim.neighbor_builds(), sim.max_overlap()};
  };
  const auto one = run(1);
  EXPECT_GT(std::get<1>(one), 20u);  // contacts with springs at mid-run
  EXPECT_GT(std::get<2>(one), 5);     // the list was rebuilt many times
  EXPECT_EQ(run(2), one);
  EXPECT_EQ(run(3), one);
}

TEST(Threads, RejectsANonPositiveCount) {
  engine::Scene sc = test::small_pack(20, 3.0, 0.01, 1.0);
  engine::Realization r(sc, 0);
  EXPECT_THROW(r.simulation().set_threads(0), std::invalid_argument);
  EXPECT_NO_THROW(r.simulation().set_threads(2));
}
