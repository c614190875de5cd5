// How a team cuts its work: cuts by weight over an estimate of the work per item, and weights
// that follow the members' measured speeds (engine/thread_team.hpp).
#include <gtest/gtest.h>

#include <cmath>
#include <numeric>
#include <vector>

#include "engine/thread_team.hpp"

namespace engine = taplab::engine;
using engine::ThreadTeam;

namespace {

// prefix of n items whose work is w(i)
template <class F>
std::vector<double> prefix_of(int n, F&& w) {
  std::vector<double> p(static_cast<std::size_t>(n) + 1, 0.0);
  for (int i = 0; i < n; ++i) p[static_cast<std::size_t>(i) + 1] = p[static_cast<std::size_t>(i)] + w(i);
  return p;
}

double work(const std::vector<double>& prefix, const std::vector<int>& cut, std::size_t q) {
  return prefix[static_cast<std::size_t>(cut[q + 1])] - prefix[static_cast<std::size_t>(cut[q])];
}

}  // namespace

TEST(ThreadTeamCuts, EqualWeightsOnUniformWorkGiveEqualAlignedRanges) {
  const auto prefix = prefix_of(6400, [](int) { return 1.0; });
  std::vector<int> cut;
  ThreadTeam::cut_by_weight(prefix, std::vector<double>{0.5, 0.5}, 8, cut);
  EXPECT_EQ(cut, (std::vector<int>{0, 3200, 6400}));
  ThreadTeam::cut_by_weight(prefix, std::vector<double>{1.0 / 3, 1.0 / 3, 1.0 / 3}, 8, cut);
  ASSERT_EQ(cut.size(), 4u);
  EXPECT_EQ(cut[0], 0);
  EXPECT_EQ(cut[3], 6400);
  for (int q = 1; q < 3; ++q) {
    EXPECT_EQ(cut[q] % 8, 0);
    EXPECT_LE(std::abs(cut[q] - q * 6400 / 3), 4);
  }
}

TEST(ThreadTeamCuts, FollowTheEstimatedWorkNotTheItemCount) {
  // the first quarter of the items carries three quarters of the work
  const auto prefix = prefix_of(1000, [](int i) { return i < 250 ? 9.0 : 1.0; });
  std::vector<int> cut;
  ThreadTeam::cut_by_weight(prefix, std::vector<double>{0.5, 0.5}, 1, cut);
  EXPECT_NEAR(work(prefix, cut, 0), work(prefix, cut, 1), 9.0);
  EXPECT_LT(cut[1], 250);
}

TEST(ThreadTeamCuts, StayOrderedAndInsideForExtremeWeightsAndFewItems) {
  for (int n : {0, 1, 5, 17}) {
    const auto prefix = prefix_of(n, [](int) { return 1.0; });
    for (const std::vector<double>& w :
         {std::vector<double>{0.98, 0.01, 0.01}, std::vector<double>{0.01, 0.01, 0.98},
          std::vector<double>{0.25, 0.25, 0.25, 0.25}}) {
      std::vector<int> cut;
      ThreadTeam::cut_by_weight(prefix, w, 8, cut);
      ASSERT_EQ(cut.size(), w.size() + 1);
      EXPECT_EQ(cut.front(), 0);
      EXPECT_EQ(cut.back(), n);
      for (std::size_t q = 1; q < cut.size(); ++q) EXPECT_LE(cut[q - 1], cut[q]) << "n " << n;
    }
  }
}

TEST(ThreadTeamCuts, RebalancingMovesWorkToTheFasterMemberAndConverges) {
  const auto prefix = prefix_of(8000, [](int i) { return 1.0 + (i % 7); });
  std::vector<double> weight{0.5, 0.5};
  std::vector<int> cut;
  ThreadTeam::cut_by_weight(prefix, weight, 8, cut);
  const double speed[2] = {1.0, 2.0};  // member 1 is twice as fast
  std::vector<double> busy(2);
  auto measure = [&] {
    for (std::size_t q = 0; q < 2; ++q) busy[q] = work(prefix, cut, q) / speed[q];
  };
  measure();
  ThreadTeam::rebalance(prefix, cut, busy, 0.02, weight);
  EXPECT_NEAR(weight[0], 0.48, 1e-12);  // one step, capped at 2 % of the work
  EXPECT_NEAR(weight[0] + weight[1], 1.0, 1e-15);
  for (int k = 0; k < 100; ++k) {
    ThreadTeam::cut_by_weight(prefix, weight, 8, cut);
    measure();
    ThreadTeam::rebalance(prefix, cut, busy, 0.02, weight);
  }
  EXPECT_NEAR(weight[0], 1.0 / 3, 2e-3);  // equal times: a third of the work for the slower one
  ThreadTeam::cut_by_weight(prefix, weight, 8, cut);
  measure();
  EXPECT_NEAR(busy[0] / busy[1], 1.0, 0.01);
}

TEST(ThreadTeamCuts, RebalancingWithoutAMeasurementKeepsTheWeights) {
  const auto prefix = prefix_of(100, [](int) { return 1.0; });
  std::vector<double> weight{0.7, 0.3};
  std::vector<int> cut;
  ThreadTeam::cut_by_weight(prefix, weight, 1, cut);
  ThreadTeam::rebalance(prefix, cut, std::vector<double>{0.0, 1.0}, 0.02, weight);
  EXPECT_EQ(weight, (std::vector<double>{0.7, 0.3}));
  ThreadTeam::rebalance(prefix, cut, std::vector<double>{NAN, 1.0}, 0.02, weight);
  EXPECT_EQ(weight, (std::vector<double>{0.7, 0.3}));
  // a member with nothing to do measured no work either
  ThreadTeam::cut_by_weight(prefix, std::vector<double>{1.0, 1e-9}, 1, cut);
  ThreadTeam::rebalance(prefix, cut, std::vector<double>{1.0, 1.0}, 0.02, weight);
  EXPECT_EQ(weight, (std::vector<double>{0.7, 0.3}));
}

TEST(ThreadTeamCuts, AStalledMemberKeepsAtLeastATenthOfItsShare) {
  const auto prefix = prefix_of(1000, [](int) { return 1.0; });
  std::vector<double> weight{0.5, 0.5};
  std::vector<int> cut;
  for (int k = 0; k < 200; ++k) {
    ThreadTeam::cut_by_weight(prefix, weight, 1, cut);
    ThreadTeam::rebalance(prefix, cut, std::vector<double>{1e6, 1.0}, 0.02, weight);
  }
  EXPECT_NEAR(weight[0], 0.05 / (0.05 + 0.95), 0.01);
  EXPECT_GT(weight[0], 0.04);
}
