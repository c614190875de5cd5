// Normal contacts: a pair across the periodic boundary, a compressed simple cubic lattice on a
// frozen layer (every force and every compression known), agreement with a brute-force search,
// and the slab selection of P(f/<f>).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <set>
#include <stdexcept>
#include <tuple>
#include <vector>

#include "engine/random.hpp"
#include "observables/contacts.hpp"
#include "tests/observables/helpers.hpp"

using namespace taplab;
using namespace taplab::observables;
using engine::Vec3;

TEST(Contacts, PairAcrossThePeriodicBoundary) {
  const double side = 5.0, d = 1.0, kn = 2e5;
  const std::vector<Vec3> x{{0.2, 1.0, 1.0}, {4.3 + 2 * side, 1.0, 1.0}};  // unwrapped twice
  const auto c = normal_contacts(x, 2, side, d, kn);
  ASSERT_EQ(c.size(), 1u);
  EXPECT_EQ(c[0].i, 0);
  EXPECT_EQ(c[0].j, 1);
  EXPECT_NEAR(c[0].overlap, 0.1, 1e-12);
  EXPECT_NEAR(c[0].force, kn * 0.1, 1e-7);
  EXPECT_NEAR(c[0].normal.x, 1.0, 1e-15);  // from j's image at x = -0.7 towards i
  EXPECT_NEAR(c[0].point.x, -0.25, 1e-12);
  EXPECT_NEAR(c[0].point.z, 1.0, 1e-15);
}

TEST(Contacts, CompressedSimpleCubicLatticeOnAFrozenLayer) {
  const double d = 1.0, a = 0.98, kn = 1000.0, f = kn * (d - a);
  const int n = 4, layers = 5;
  // Mobile layers 1..layers-1 first, then the frozen bottom layer 0 (the engine's ordering).
  std::vector<Vec3> x;
  for (const auto& p : test::simple_cubic(n, layers, a))
    if (p.z > a) x.push_back(p);
  const int n_mobile = static_cast<int>(x.size());
  for (const auto& p : test::simple_cubic(n, 1, a)) x.push_back(p);
  const auto c = normal_contacts(x, n_mobile, n * a, d, kn);
  const int mobile_layers = layers - 1;
  const std::size_t in_plane = 2 * n * n * mobile_layers, vertical = n * n * (mobile_layers - 1);
  const std::size_t with_frozen = n * n;  // frozen-frozen bonds are not listed
  EXPECT_EQ(c.size(), in_plane + vertical + with_frozen);
  for (const auto& k : c) {
    EXPECT_LT(k.i, n_mobile);
    EXPECT_LT(k.i, k.j);
    EXPECT_NEAR(k.force, f, 1e-9);
  }
  EXPECT_TRUE(std::is_sorted(c.begin(), c.end(), [](const Contact& p, const Contact& q) {
    return std::tie(p.i, p.j) < std::tie(q.i, q.j);
  }));
  const auto C = compression(c, x.size());
  for (std::size_t i = 0; i < x.size(); ++i) {
    const bool frozen = static_cast<int>(i) >= n_mobile;
    const bool top = x[i].z > (layers - 1) * a;
    const double expected = frozen ? f : top ? 5 * f : 6 * f;
    EXPECT_NEAR(C[i], expected, 1e-9) << "grain " << i << " z " << x[i].z;
  }
  EXPECT_THROW(compression(c, 3), std::invalid_argument);
}

namespace {

// Every pair (i mobile, j > i) closer than d, minimum image in x and y, by trying them all.
std::set<std::pair<int, int>> brute_force_contacts(const std::vector<Vec3>& x, int n_mobile,
                                                   double lx, double ly, double d) {
  std::set<std::pair<int, int>> out;
  for (int i = 0; i < n_mobile; ++i)
    for (int j = i + 1; j < static_cast<int>(x.size()); ++j) {
      double dx = x[i].x - x[j].x, dy = x[i].y - x[j].y;
      dx -= lx * std::round(dx / lx);
      dy -= ly * std::round(dy / ly);
      const double dz = x[i].z - x[j].z;
      if (dx * dx + dy * dy + dz * dz < d * d) out.insert({i, j});
    }
  return out;
}

}  // namespace

TEST(Contacts, AgreeWithABruteForceSearch) {
  engine::Random rng(4);
  const double side = 6.0, d = 1.0;
  const auto x = test::uniform_points(300, side, 0.0, 6.0, rng);
  const int n_mobile = 250;
  const auto expected = brute_force_contacts(x, n_mobile, side, side, d);
  std::set<std::pair<int, int>> got;
  for (const auto& k : normal_contacts(x, n_mobile, side, d, 1.0)) got.insert({k.i, k.j});
  EXPECT_GT(expected.size(), 100u);
  EXPECT_EQ(got, expected);
  EXPECT_THROW(normal_contacts(x, n_mobile, 1.5, d, 1.0), std::invalid_argument);
}

TEST(Contacts, AgreeWithABruteForceSearchOnARectangularBase) {
  engine::Random rng(5);
  const double lx = 2.5, ly = 9.0, d = 1.0;
  const auto x = test::uniform_points(250, lx, ly, 0.0, 6.0, rng);
  const int n_mobile = 200;
  const auto expected = brute_force_contacts(x, n_mobile, lx, ly, d);
  std::set<std::pair<int, int>> got;
  for (const auto& k : normal_contacts(x, n_mobile, lx, ly, d, 1.0)) got.insert({k.i, k.j});
  EXPECT_GT(expected.size(), 100u);
  EXPECT_EQ(got, expected);
  EXPECT_THROW(normal_contacts(x, n_mobile, lx, 1.9, d, 1.0), std::invalid_argument);
  EXPECT_THROW(normal_contacts(x, n_mobile, 1.9, ly, d, 1.0), std::invalid_argument);
}

TEST(Contacts, ForceDistributionInASlab) {
  std::vector<Contact> c(6);
  const double z[6] = {7.5, 8.5, 9.0, 9.5, 10.0, 11.0};
  const double f[6] = {100, 1, 2, 3, 4, 100};
  for (int k = 0; k < 6; ++k) {
    c[k].force = f[k];
    c[k].point = {0, 0, z[k]};
  }
  const auto p = forces_in_slab(c, 8.0, 10.0, 4);  // strict: z = 10 is out
  EXPECT_EQ(p.contacts, 3u);
  EXPECT_DOUBLE_EQ(p.mean_force, 2.0);
  EXPECT_DOUBLE_EQ(p.p.edges.front(), 0.0);
  EXPECT_DOUBLE_EQ(p.p.edges.back(), 1.5);  // f/<f> = 0.5, 1, 1.5
  EXPECT_EQ(p.p.counts, (std::vector<double>{0, 1, 1, 1}));
  double integral = 0;
  for (int b = 0; b < 4; ++b) integral += p.p.density[b] * (p.p.edges[b + 1] - p.p.edges[b]);
  EXPECT_NEAR(integral, 1.0, 1e-15);
  const auto none = forces_in_slab(c, 20.0, 30.0);
  EXPECT_EQ(none.contacts, 0u);
  EXPECT_EQ(none.mean_force, 0.0);
}
