// The generator against published reference values (not its own earlier output): splitmix64 and
// xoshiro256** are Vigna's, whose reference implementations give these sequences.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>

#include "engine/random.hpp"

namespace taplab {
namespace {

// splitmix64 from state 1234567: the test vector of the reference implementation (also what
// Java's SplittableRandom gives for that seed).
TEST(Random, Splitmix64MatchesItsReferenceSequence) {
  std::uint64_t state = 1234567;
  const std::uint64_t expected[] = {6457827717110365317ULL, 3203168211198807973ULL,
                                    9817491932198370423ULL, 4593380528125082431ULL,
                                    16408922859458223821ULL};
  for (std::uint64_t e : expected) EXPECT_EQ(engine::splitmix64(state), e);
}

// xoshiro256** from the state {1, 2, 3, 4}: the reference implementation's first ten outputs.
TEST(Random, Xoshiro256StarStarMatchesItsReferenceSequence) {
  engine::Random rng(0);
  rng.set_state({1, 2, 3, 4});
  const std::uint64_t expected[] = {11520ULL,
                                    0ULL,
                                    1509978240ULL,
                                    1215971899390074240ULL,
                                    1216172134540287360ULL,
                                    607988272756665600ULL,
                                    16172922978634559625ULL,
                                    8476171486693032832ULL,
                                    10595114339597558777ULL,
                                    2904607092377533576ULL};
  for (std::uint64_t e : expected) EXPECT_EQ(rng.next(), e);
}

// uniform(): the top 53 bits of a draw times 2^-53, in [0, 1); uniform(lo, hi) scales it.
TEST(Random, UniformTakesTheTop53Bits) {
  engine::Random rng(0);
  rng.set_state({1, 2, 3, 4});
  EXPECT_EQ(rng.uniform(), std::ldexp(static_cast<double>(11520ULL >> 11), -53));
  EXPECT_EQ(rng.uniform(), 0.0);
  EXPECT_EQ(rng.uniform(), std::ldexp(static_cast<double>(1509978240ULL >> 11), -53));
  engine::Random a(7), b(7);
  for (int k = 0; k < 1000; ++k) {
    const double u = a.uniform(-2.0, 3.0);
    EXPECT_GE(u, -2.0);
    EXPECT_LT(u, 3.0);
    EXPECT_EQ(u, -2.0 + 5.0 * b.uniform());
  }
}

}  // namespace
}  // namespace taplab
