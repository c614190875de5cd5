// Deterministic random numbers: splitmix64 to seed, xoshiro256** to draw. Our own generator and
// our own conversions, so the same seed gives the same bits with any compiler or standard library
// (std::uniform_real_distribution is implementation-defined).
#pragma once

#include <array>
#include <cstdint>

namespace taplab::engine {

std::uint64_t splitmix64(std::uint64_t& state);

class Random {
 public:
  explicit Random(std::uint64_t seed);
  // An independent stream for (seed, stream): realizations, floors and packs draw from their own.
  Random(std::uint64_t seed, std::uint64_t stream);

  std::uint64_t next();
  double uniform();                        // [0, 1), 53 random bits
  double uniform(double lo, double hi);    // [lo, hi)

  std::array<std::uint64_t, 4> state() const { return s_; }
  void set_state(const std::array<std::uint64_t, 4>& s) { s_ = s; }

 private:
  std::array<std::uint64_t, 4> s_{};
};

}  // namespace taplab::engine
