// The vectorised contact law: every instruction set gives the same bits, for every law of the
// registry; the law's invariants hold lane by lane; a simulation gives the same bits for any
// number of threads.
#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <functional>
#include <vector>

#include "engine/contact_kernel.hpp"
#include "engine/protocol.hpp"
#include "engine/random.hpp"
#include "engine/simulation.hpp"
#include "tests/engine/helpers.hpp"

using namespace taplab;
using engine::KernelIsa;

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

// Pairs of every kind, each between its own two grains (owner 2p, partner 2p + 1) with a periodic
// image shift: apart, touching, touching with a spring far past the Coulomb cap (sliding), a
// spring with a large normal part (a frame that turned a lot), a zero spring, -0.0 components.
// 150 pairs: two full blocks of the kernel and a partial one; every fifth apart, unless `apart`
// says which (pair q is apart when apart(q)).
struct Pairs {
  static constexpr int kCount = 150;
  int count = kCount;
  std::vector<double> x, v, w;                // 2 count grains, (x, y, z) triples
  std::vector<int> owner, j;
  std::vector<std::int32_t> kx, ky;             // periodic images of j, period L
  std::vector<double> sx, sy, sz, fx, fy, fz, tx, ty, tz, overlap;
  std::vector<std::uint8_t> touch;             // the kernel's touch flags (7: never written)
  std::vector<double> dx, dy, dz;              // the separations as built, for the checks

  static constexpr double L = 3.0;
  std::size_t law = 0;  // the contact law the kernel runs (registry index; 0: linear)

  explicit Pairs(std::uint64_t seed, int n = kCount,
                 const std::function<bool(int)>& apart = [](int q) { return q % 5 == 0; })
      : count(n) {
    engine::Random rng(seed);
    for (int q = 0; q < count; ++q) {
      const double r = apart(q) ? rng.uniform(0.2, 0.22) : rng.uniform(0.199, 0.19999);
      const double ct = rng.uniform(-1, 1), ph = rng.uniform(0, 6.283185307179586);
      const double st = std::sqrt(1 - ct * ct);
      const double d[3] = {r * st * std::cos(ph), r * st * std::sin(ph), r * ct};
      const std::int32_t ix = q % 3 - 1, iy = (q / 3) % 3 - 1;
      const double shx = ix * L, shy = iy * L;
      const double xi[3] = {rng.uniform(0, L), rng.uniform(0, L), rng.uniform(0, 2)};
      // x_i - x_j - shift = d, with floating-point rounding: keep the separation actually built.
      const double xj[3] = {xi[0] - d[0] - shx, xi[1] - d[1] - shy, xi[2] - d[2]};
      for (int c = 0; c < 3; ++c) x.push_back(xi[c]);
      for (int c = 0; c < 3; ++c) x.push_back(xj[c]);
      dx.push_back(xi[0] - xj[0] - shx);
      dy.push_back(xi[1] - xj[1] - shy);
      dz.push_back(xi[2] - xj[2]);
      for (int c = 0; c < 6; ++c) v.push_back(rng.uniform(-5, 5));
      for (int c = 0; c < 6; ++c) w.push_back(rng.uniform(-50, 50));
      owner.push_back(2 * q);
      j.push_back(2 * q + 1);
      kx.push_back(ix);
      ky.push_back(iy);
      const double scale = q % 3 == 0 ? 1e-3 : 1e-7;  // 1e-3 cm: far past the cap
      sx.push_back(rng.uniform(-scale, scale));
      sy.push_back(rng.uniform(-scale, scale));
      sz.push_back(rng.uniform(-scale, scale));
      if (q % 7 == 0) sx.back() = sy.back() = sz.back() = 0.0;
      if (q % 11 == 0) sy.back() = -0.0;
    }
    for (auto* a : {&fx, &fy, &fz, &tx, &ty, &tz, &overlap}) a->assign(count, 0.0);
    touch.assign(count, 7);
  }

  double run(engine::Springs springs, bool frozen, const engine::ContactParams& p) {
    return run(springs, frozen, p, 0, count);
  }
  // Entries [k0, k1) only, under the contact law `law` (registry index).
  double run(engine::Springs springs, bool frozen, const engine::ContactParams& p, int k0, int k1) {
    engine::GrainArrays g{x.data(), v.data(), w.data()};
    engine::PairArrays a;
    a.owner = owner.data(); a.j = j.data(); a.kx = kx.data(); a.ky = ky.data(); a.period = L;
    a.sx = sx.data(); a.sy = sy.data(); a.sz = sz.data();
    a.fx = fx.data(); a.fy = fy.data(); a.fz = fz.data();
    a.tx = tx.data(); a.ty = ty.data(); a.tz = tz.data();
    a.overlap = overlap.data();
    a.touch = touch.data();
    return engine::contact_pairs(law, springs, frozen, p, g, a, k0, k1);
  }

  std::vector<std::uint64_t> bits() const {
    std::vector<std::uint64_t> out;
    for (const auto* a : {&fx, &fy, &fz, &tx, &ty, &tz, &sx, &sy, &sz, &overlap})
      for (double c : *a) out.push_back(std::bit_cast<std::uint64_t>(c));
    for (std::uint8_t t : touch) out.push_back(t);
    return out;
  }
};

struct IsaGuard {
  KernelIsa saved = engine::kernel_isa();
  ~IsaGuard() { engine::set_kernel_isa(saved); }
};

}  // namespace

TEST(ContactKernel, EveryInstructionSetGivesTheSameBits) {
  IsaGuard guard;
  int compared = 0;
  for (std::size_t law = 0; law < engine::ContactLaws::size; ++law)
  for (double damp_t : {0.0, 1.4})
    for (std::uint64_t seed = 1; seed <= 20; ++seed)
      for (auto springs : {engine::Springs::advance, engine::Springs::fixed,
                           engine::Springs::none})
        for (bool frozen : {false, true}) {
          engine::set_kernel_isa(KernelIsa::baseline);
          Pairs ref(seed);
          ref.law = law;
          const double ref_max = ref.run(springs, frozen, params(damp_t));
          for (KernelIsa isa : {KernelIsa::avx2, KernelIsa::avx512}) {
            if (!engine::kernel_isa_available(isa)) continue;
            engine::set_kernel_isa(isa);
            Pairs b(seed);
            b.law = law;
            EXPECT_EQ(b.run(springs, frozen, params(damp_t)), ref_max);
            ASSERT_EQ(b.bits(), ref.bits()) << engine::kernel_isa_name(isa) << " seed " << seed
                                            << " law " << engine::ContactLaws::names[law];
            ++compared;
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

// The law, pair by pair, against its definition (PHYSICS.md §2).
TEST(ContactKernel, PairsObeyTheContactLaw) {
  for (double damp_t : {0.0, 1.4}) {
    const engine::ContactParams p = params(damp_t);
    for (std::uint64_t seed = 1; seed <= 10; ++seed) {
      const Pairs in(seed);
      Pairs b = in;
      double largest = 0;
      const double reported = b.run(engine::Springs::advance, false, p);
      int sliding = 0, sticking = 0, apart = 0;
      for (int q = 0; q < b.count; ++q) {
        const double r = std::sqrt(in.dx[q] * in.dx[q] + in.dy[q] * in.dy[q] + in.dz[q] * in.dz[q]);
        if (r >= p.diameter) {
          ++apart;
          for (double v : {b.fx[q], b.fy[q], b.fz[q], b.tx[q], b.ty[q], b.tz[q], b.sx[q], b.sy[q],
                           b.sz[q], b.overlap[q]})
            EXPECT_EQ(v, 0.0);
          continue;
        }
        largest = std::max(largest, p.diameter - r);
        const double n[3] = {in.dx[q] / r, in.dy[q] / r, in.dz[q] / r};
        EXPECT_NEAR(b.overlap[q], p.diameter - r, 1e-15);
        const int i3 = 6 * q, j3 = 6 * q + 3;
        const double w[3] = {in.w[i3] + in.w[j3], in.w[i3 + 1] + in.w[j3 + 1],
                             in.w[i3 + 2] + in.w[j3 + 2]};
        const double wxn[3] = {w[1] * n[2] - w[2] * n[1], w[2] * n[0] - w[0] * n[2],
                               w[0] * n[1] - w[1] * n[0]};
        const double vc[3] = {in.v[i3] - in.v[j3] - p.radius * wxn[0],
                              in.v[i3 + 1] - in.v[j3 + 1] - p.radius * wxn[1],
                              in.v[i3 + 2] - in.v[j3 + 2] - p.radius * wxn[2]};
        const double vn = vc[0] * n[0] + vc[1] * n[1] + vc[2] * n[2];
        const double fn = p.kn * (p.diameter - r) - p.damp_n * vn;
        const double f[3] = {b.fx[q], b.fy[q], b.fz[q]};
        const double f_n = f[0] * n[0] + f[1] * n[1] + f[2] * n[2];
        EXPECT_NEAR(f_n, fn, 1e-9 * std::abs(fn) + 1e-6);
        const double ft[3] = {f[0] - f_n * n[0], f[1] - f_n * n[1], f[2] - f_n * n[2]};
        const double ftm = std::sqrt(ft[0] * ft[0] + ft[1] * ft[1] + ft[2] * ft[2]);
        EXPECT_LE(ftm, p.mu * std::abs(fn) * (1 + 1e-9) + 1e-9);  // Coulomb
        // The spring lies in the tangent plane.
        const double s[3] = {b.sx[q], b.sy[q], b.sz[q]};
        const double sm = std::sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
        EXPECT_LE(std::abs(s[0] * n[0] + s[1] * n[1] + s[2] * n[2]), 1e-12 * sm + 1e-300);
        // Torque on i: -R n x F_t.
        const double tq[3] = {-p.radius * (n[1] * ft[2] - n[2] * ft[1]),
                              -p.radius * (n[2] * ft[0] - n[0] * ft[2]),
                              -p.radius * (n[0] * ft[1] - n[1] * ft[0])};
        EXPECT_NEAR(b.tx[q], tq[0], 1e-9 * (ftm * p.radius) + 1e-12);
        EXPECT_NEAR(b.ty[q], tq[1], 1e-9 * (ftm * p.radius) + 1e-12);
        EXPECT_NEAR(b.tz[q], tq[2], 1e-9 * (ftm * p.radius) + 1e-12);
        if (ftm >= p.mu * std::abs(fn) * (1 - 1e-12)) {
          ++sliding;
          // A sliding contact's spring gives exactly the capped force (with gamma_t = 0).
          if (damp_t == 0) { EXPECT_NEAR(p.kt * sm, ftm, 1e-9 * ftm); }
        } else {
          ++sticking;
          // A sticking spring: old spring + v_t dt, projected, length kept.
          const double vt[3] = {vc[0] - vn * n[0], vc[1] - vn * n[1], vc[2] - vn * n[2]};
          const double s1[3] = {in.sx[q] + vt[0] * p.dt, in.sy[q] + vt[1] * p.dt,
                                in.sz[q] + vt[2] * p.dt};
          const double len1 = std::sqrt(s1[0] * s1[0] + s1[1] * s1[1] + s1[2] * s1[2]);
          EXPECT_NEAR(sm, len1, 1e-12 * len1);
        }
      }
      EXPECT_NEAR(reported, largest, 1e-15);
      EXPECT_GT(sliding, 0);
      EXPECT_GT(sticking, 0);
      EXPECT_GT(apart, 0);
    }
  }
}

// With the frozen flag the partner's velocities are not read: the same forces as a partner at rest.
TEST(ContactKernel, FrozenPartnerIsAtRest) {
  const engine::ContactParams p = params(0.0);
  Pairs frozen(3), resting(3);
  for (int q = 0; q < Pairs::kCount; ++q)
    for (int c = 0; c < 3; ++c) resting.v[6 * q + 3 + c] = resting.w[6 * q + 3 + c] = 0.0;
  frozen.run(engine::Springs::advance, true, p);
  resting.run(engine::Springs::advance, false, p);
  EXPECT_EQ(frozen.bits(), resting.bits());
}

// The kernel runs the law on a block's touching pairs only when few of them touch (packed into
// the first lanes) and on every pair otherwise, choosing by what the previous block of the range
// was. Neither may change a bit: over blocks that touch everywhere, nowhere, here and there, and
// in every order of those, every pair's results, the springs and the largest overlap are those of
// the pair evaluated alone, on every instruction set and wherever the range starts.
TEST(ContactKernel, APairsResultsDoNotDependOnTheOtherPairsOfItsBlock) {
  IsaGuard guard;
  // Blocks of 64 entries (the kernel's): the fraction of touching pairs in each, the last one
  // partial.
  const std::vector<double> touching = {1.0, 0.1, 0.1, 0.0, 1.0, 0.4, 0.7, 0.05, 0.3, 0.9, 0.2};
  const int count = 64 * 10 + 37;
  std::vector<bool> apart(count);
  engine::Random pick(7);
  for (int q = 0; q < count; ++q) apart[q] = pick.uniform(0, 1) >= touching[q / 64];
  auto make = [&](std::uint64_t seed, std::size_t law) {
    Pairs p(seed, count, [&](int q) { return apart[q]; });
    p.law = law;
    return p;
  };
  int isas = 0;
  for (KernelIsa isa : {KernelIsa::baseline, KernelIsa::avx2, KernelIsa::avx512}) {
    if (!engine::kernel_isa_available(isa)) continue;
    engine::set_kernel_isa(isa);
    ++isas;
    for (std::size_t law = 0; law < engine::ContactLaws::size; ++law)
    for (double damp_t : {0.0, 1.4})
      for (auto springs : {engine::Springs::advance, engine::Springs::fixed,
                           engine::Springs::none})
        for (bool frozen : {false, true})
          for (std::uint64_t seed : {1, 2}) {
            const engine::ContactParams p = params(damp_t);
            Pairs alone = make(seed, law);
            double largest_alone = 0;
            for (int q = 0; q < count; ++q)
              largest_alone = std::max(largest_alone, alone.run(springs, frozen, p, q, q + 1));
            Pairs together = make(seed, law);
            EXPECT_EQ(together.run(springs, frozen, p), largest_alone);
            // The touch flags say r^2 < d^2, and a pair flagged apart has every result +0.0
            // (what lets the grain pass skip it without changing a bit).
            const double d2 = p.diameter * p.diameter;
            for (int q = 0; q < count; ++q) {
              const double r2 = together.dx[q] * together.dx[q] + together.dy[q] * together.dy[q] +
                                together.dz[q] * together.dz[q];
              ASSERT_EQ(together.touch[q], r2 < d2 ? 1 : 0) << "pair " << q;
              if (together.touch[q] == 0) {
                for (const auto* a : {&together.fx, &together.fy, &together.fz, &together.tx,
                                      &together.ty, &together.tz, &together.overlap}) {
                  ASSERT_EQ(std::bit_cast<std::uint64_t>((*a)[q]), 0u) << "pair " << q;
                }
              }
            }
            ASSERT_EQ(together.bits(), alone.bits())
                << engine::kernel_isa_name(isa) << " seed " << seed << " springs "
                << static_cast<int>(springs) << " law " << engine::ContactLaws::names[law]
                << (frozen ? " frozen" : "");
            // In three calls, cut at k0 and count / 2 + k0: the blocks start elsewhere, and each
            // call's first block is dense whatever came before.
            for (int k0 : {3, 61}) {
              Pairs part = make(seed, law);
              part.run(springs, frozen, p, 0, k0);
              part.run(springs, frozen, p, k0, count / 2 + k0);
              part.run(springs, frozen, p, count / 2 + k0, count);
              ASSERT_EQ(part.bits(), alone.bits()) << engine::kernel_isa_name(isa) << " k0 " << k0;
            }
          }
  }
  EXPECT_GE(isas, 1);
}

// A stirred, compressed lattice above the rough floor (test::stirred_pack), dry, then in a fluid
// that flows up and stops (drag with Phi_l refreshes, neighbour-list rebuilds, contacts forming
// and sliding): the same bits with 1, 2 and 3 threads for positions, velocities, spins and springs.
TEST(Threads, ResultsAreTheSameBitsForAnyThreadCount) {
  const test::StirredPack pack = test::stirred_pack();
  const test::StirredRun one = test::run_stirred(pack, 1);
  EXPECT_GT(one.springs_mid, 20u);     // contacts with springs at mid-run
  EXPECT_GT(one.neighbor_builds, 5);   // the list was rebuilt many times
  EXPECT_EQ(test::run_stirred(pack, 2), one);
  EXPECT_EQ(test::run_stirred(pack, 3), one);
}

// However the team cuts the work (here far from even, and different in the two phases, while the
// measured speeds move the cuts as the run goes): the same bits as one thread.
TEST(Threads, ResultsDoNotDependOnHowTheWorkIsCut) {
  const test::StirredPack pack = test::stirred_pack();
  auto run = [&](int threads, std::vector<double> pair_w, std::vector<double> grain_w) {
    engine::Simulation sim(pack.scene, pack.floor, pack.x, pack.v, pack.w);
    sim.set_threads(threads);
    if (!pair_w.empty()) {
      sim.set_thread_weights(pair_w, grain_w);
      const auto [pc, gc] = sim.thread_cuts();
      EXPECT_EQ(pc.size(), static_cast<std::size_t>(threads) + 1);
      // the last member has most of the pairs, the first most of the grains
      if (pair_w.back() > 0.5 && grain_w.front() > 0.5) {
        EXPECT_LT(pc[threads - 1], gc[1]);
      }
    }
    sim.run(800);
    return std::tuple{test::simulation_hash(sim, /*local_fractions=*/false), sim.neighbor_builds(),
                      sim.max_overlap()};
  };
  const auto one = run(1, {}, {});
  EXPECT_GT(std::get<1>(one), 2);  // rebuilds, which cut the work anew
  EXPECT_EQ(run(3, {0.1, 0.1, 0.8}, {0.8, 0.1, 0.1}), one);
  EXPECT_EQ(run(2, {0.2, 0.8}, {0.7, 0.3}), one);
  // Members of a few grains or none, in a different place in each phase.
  EXPECT_EQ(run(4, {0.45, 0.02, 0.02, 0.51}, {0.02, 0.45, 0.51, 0.02}), one);
}

TEST(Threads, RejectsBadWeights) {
  engine::Scene sc = test::small_pack(20, 3.0, 0.01, 1.0);
  engine::Realization r(sc, 0);
  engine::Simulation& sim = r.simulation();
  sim.set_threads(2);
  const std::vector<double> ok{1, 2}, three{1, 1, 1}, zero{1, 0}, nan{1, NAN};
  EXPECT_THROW(sim.set_thread_weights(three, ok), std::invalid_argument);
  EXPECT_THROW(sim.set_thread_weights(ok, zero), std::invalid_argument);
  EXPECT_THROW(sim.set_thread_weights(nan, ok), std::invalid_argument);
  EXPECT_NO_THROW(sim.set_thread_weights(ok, ok));
}

TEST(Threads, RejectsANonPositiveCount) {
  engine::Scene sc = test::small_pack(20, 3.0, 0.01, 1.0);
  engine::Realization r(sc, 0);
  EXPECT_THROW(r.simulation().set_threads(0), std::invalid_argument);
  EXPECT_NO_THROW(r.simulation().set_threads(2));
}
