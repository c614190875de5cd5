// Committed state hashes: a change that is not meant to change the physics keeps every bit of
// these runs, whatever the thread count and the contact kernel's instruction set. A change that
// is meant to (a new law of motion, another integrator) updates the numbers here and says why in
// its commit message.
//
// The numbers were recorded with GCC 12 (Debian 12) on x86-64 with glibc 2.36, whose libm picks
// its exp and log by CPU (FMA variants): another compiler or C library may round a transcendental
// differently in the last bit, which these tests would report as a changed state.
#include <gtest/gtest.h>

#include <bit>
#include <cstdint>
#include <cstdio>

#include "engine/checkpoint.hpp"
#include "engine/contact_kernel.hpp"
#include "engine/protocol.hpp"
#include "tests/engine/helpers.hpp"

namespace taplab {
namespace {

std::string hex(std::uint64_t h) {
  char s[24];
  std::snprintf(s, sizeof s, "0x%016llx", static_cast<unsigned long long>(h));
  return s;
}

// The instruction sets this CPU has, each set in turn; the widest again at the end.
template <class F>
void for_each_isa(F&& f) {
  const engine::KernelIsa widest = engine::kernel_isa();
  for (engine::KernelIsa isa : {engine::KernelIsa::baseline, engine::KernelIsa::avx2, engine::KernelIsa::avx512}) {
    if (!engine::kernel_isa_available(isa)) continue;
    engine::set_kernel_isa(isa);
    f(isa);
  }
  engine::set_kernel_isa(widest);
}

// The stirred, compressed lattice above the rough floor (test::stirred_pack): dry collisions, then
// a fluid that flows up and stops — drag with Phi_l refreshes, neighbour-list rebuilds, contacts
// forming and sliding, run as the protocols call it (a few steps at a time).
TEST(Determinism, StirredPackKeepsItsCommittedHash) {
  constexpr std::uint64_t kCommitted = 0x1d59dbf64d1fd157ULL;
  const test::StirredPack pack = test::stirred_pack();
  for_each_isa([&](engine::KernelIsa isa) {
    for (int threads = 1; threads <= 3; ++threads) {
      const test::StirredRun run = test::run_stirred(pack, threads);
      EXPECT_EQ(hex(run.hash), hex(kCommitted)) << engine::kernel_isa_name(isa) << ", " << threads << " threads";
      EXPECT_EQ(run.neighbor_builds, 15);
    }
  });
}

// The protocols end to end: a dry pour of 80 grains from a loose column onto the rough floor
// (seeded floor and column), settled, then one tap (a fluid pulse, settling by the energy bound).
TEST(Determinism, PouredAndTappedPackKeepsItsCommittedHash) {
  constexpr std::uint64_t kCommitted = 0xf8a1cc3994eba173ULL;
  engine::Scene sc = test::small_pack(80, 4.0, 0.005, 1.0);
  sc.seed = 5;
  for (int threads = 1; threads <= 2; ++threads) {
    engine::Realization r(sc, 0);
    r.simulation().set_threads(threads);
    r.prepare();
    const engine::TapRecord rec = r.tap(1);
    const std::uint64_t h = test::state_hash(r.simulation().state()) ^ std::bit_cast<std::uint64_t>(rec.phi);
    EXPECT_EQ(hex(h), hex(kCommitted)) << threads << " threads";
  }
}

// A tap with sleeping grains (0.3 rest_speed, a short sleep_time so that this small pack sleeps
// before it rests) under the jammed rest criterion, from the pour above: grains fall asleep, wake
// and are skipped, and their bits are pinned too (the thread counts are SameBitsForAnyThreadCount's).
TEST(Determinism, SleepingPackKeepsItsCommittedHash) {
  constexpr std::uint64_t kCommitted = 0x892ba3860c941fd4ULL;
  engine::Scene sc = test::small_pack(80, 4.0, 0.005, 1.0);
  sc.seed = 5;
  engine::Realization poured(sc, 0);
  poured.prepare();
  sc.protocol.rest_criterion = engine::RestCriterion::jammed;
  sc.protocol.sleep_speed = 3e-4;
  sc.protocol.sleep_time = 5e-4;
  engine::Realization r(sc, engine::make_checkpoint(poured, 0));
  const engine::TapRecord rec = r.tap(1);
  EXPECT_GT(r.simulation().skipped_grain_steps(), 0) << "nothing was skipped: the hash pins no sleeping";
  const std::uint64_t h = test::state_hash(r.simulation().state()) ^ std::bit_cast<std::uint64_t>(rec.phi) ^
                          static_cast<std::uint64_t>(r.simulation().skipped_grain_steps());
  EXPECT_EQ(hex(h), hex(kCommitted));
}

}  // namespace
}  // namespace taplab
