// Histograms and binned means against hand-counted answers.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

#include "observables/histogram.hpp"

using namespace taplab::observables;

TEST(Histogram, CountsValuesIntoHalfOpenBinsWithTheTopEdgeInTheLastBin) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const std::vector<double> v{0.0, 0.5, 1.0, 1.5, 2.0, -0.1, 2.1, nan};
  const Histogram h = histogram(v, 4, std::pair{0.0, 2.0});
  ASSERT_EQ(h.edges.size(), 5u);
  EXPECT_DOUBLE_EQ(h.edges[0], 0.0);
  EXPECT_DOUBLE_EQ(h.edges[4], 2.0);
  EXPECT_EQ(h.counts, (std::vector<double>{1, 1, 1, 2}));
  EXPECT_EQ(h.samples, 5u);  // -0.1, 2.1 and NaN are outside
  double integral = 0;
  for (int b = 0; b < 4; ++b) integral += h.density[b] * (h.edges[b + 1] - h.edges[b]);
  EXPECT_NEAR(integral, 1.0, 1e-15);
  EXPECT_DOUBLE_EQ(h.density[3], 2.0 / (5 * 0.5));
}

TEST(Histogram, AutomaticRangeSpansTheValuesAndWidensAConstantSample) {
  const Histogram h = histogram(std::vector<double>{3.0, 1.0, 2.0}, 2);
  EXPECT_DOUBLE_EQ(h.edges.front(), 1.0);
  EXPECT_DOUBLE_EQ(h.edges.back(), 3.0);
  EXPECT_EQ(h.counts, (std::vector<double>{1, 2}));
  const Histogram c = histogram(std::vector<double>{4.0, 4.0}, 3);
  EXPECT_DOUBLE_EQ(c.edges.front(), 3.5);
  EXPECT_DOUBLE_EQ(c.edges.back(), 4.5);
  EXPECT_EQ(c.counts, (std::vector<double>{0, 2, 0}));
  const Histogram e = histogram(std::vector<double>{}, 3);
  EXPECT_EQ(e.samples, 0u);
  for (double d : e.density) EXPECT_EQ(d, 0.0);
}

TEST(Histogram, RejectsBadArguments) {
  const std::vector<double> v{1.0};
  EXPECT_THROW(histogram(v, 0), std::invalid_argument);
  EXPECT_THROW(histogram(v, 3, std::pair{1.0, 1.0}), std::invalid_argument);
}

TEST(BinnedMean, MeanAndStandardErrorPerBin) {
  // Bin [0, 1): y = 1, 2, 3 -> mean 2, s = 1, SE = 1/sqrt(3); bin [1, 2): one point; [2, 3) empty.
  const std::vector<double> x{0.1, 0.5, 0.9, 1.5, 3.0};
  const std::vector<double> y{1.0, 2.0, 3.0, 7.0, 5.0};
  const BinnedMean b = binned_mean(x, y, 3, std::pair{0.0, 3.0});
  EXPECT_EQ(b.count, (std::vector<std::size_t>{3, 1, 1}));
  EXPECT_DOUBLE_EQ(b.centre[0], 0.5);
  EXPECT_DOUBLE_EQ(b.mean[0], 2.0);
  EXPECT_NEAR(b.standard_error[0], 1.0 / std::sqrt(3.0), 1e-15);
  EXPECT_DOUBLE_EQ(b.mean[1], 7.0);
  EXPECT_TRUE(std::isnan(b.standard_error[1]));
  EXPECT_DOUBLE_EQ(b.mean[2], 5.0);  // x = 3 is the top edge
  const BinnedMean e = binned_mean(x, y, 4, std::pair{10.0, 11.0});
  EXPECT_TRUE(std::isnan(e.mean[0]));
  EXPECT_EQ(e.count[0], 0u);
  EXPECT_THROW(binned_mean(x, std::vector<double>{1.0}, 2), std::invalid_argument);
}
