// Sweeps in the store (schema 9): a sweep and its child jobs are written together or not at all.
#include <gtest/gtest.h>

#include "store/store.hpp"
#include "tests/store/helpers.hpp"

namespace taplab::store {
namespace {

using namespace taplab::store::test;

// The suites that run on every backend (tests/store/helpers.hpp).
class StoreSweeps : public BackendTest {};
class StoreOwners : public BackendTest {};
TAPLAB_ON_EVERY_BACKEND(StoreSweeps);
TAPLAB_ON_EVERY_BACKEND(StoreOwners);

NewSweep sweep_of(int children) {
  NewSweep s;
  s.body = R"({"scene":{},"axes":{"/seed":[1,2,3]}})";
  s.axes = R"({"/seed":[1,2,3]})";
  s.prediction = R"({"wall_seconds":12.5})";
  for (int k = 0; k < children; ++k) {
    s.jobs.push_back(new_job(static_cast<std::uint64_t>(k + 1)));
    s.points.push_back(R"({"/seed":)" + std::to_string(k + 1) + "}");
  }
  return s;
}

TEST_P(StoreSweeps, ASweepAndItsChildrenAreWrittenInOneTransactionAndReadBackInOrder) {
  const auto opened = open_store(single_connection_location());
  Store& st = *opened;
  const auto id = st.create_sweep_if_room(sweep_of(3), 100);
  ASSERT_TRUE(id.has_value());
  const auto row = st.sweep(*id);
  ASSERT_TRUE(row.has_value());
  EXPECT_EQ(row->axes, R"({"/seed":[1,2,3]})");
  EXPECT_EQ(row->prediction, std::optional<std::string>(R"({"wall_seconds":12.5})"));
  ASSERT_EQ(row->jobs.size(), 3u);
  ASSERT_EQ(row->points.size(), 3u);
  for (int k = 0; k < 3; ++k) {
    const auto job = st.job(row->jobs[k]);
    ASSERT_TRUE(job.has_value());
    EXPECT_EQ(job->seed, static_cast<std::uint64_t>(k + 1));  // the children in the order given
    EXPECT_EQ(job->status, "queued");
    EXPECT_EQ(st.tasks(job->id).size(), 2u);  // each with its tasks
    EXPECT_EQ(row->points[k], R"({"/seed":)" + std::to_string(k + 1) + "}");
  }
  EXPECT_EQ(st.count_sweeps(), 1);
  EXPECT_FALSE(st.sweep(*id + 1).has_value());
  const auto second = st.create_sweep_if_room(sweep_of(1), 100);
  ASSERT_TRUE(second.has_value());
  const auto list = st.sweeps(10, 0);
  ASSERT_EQ(list.size(), 2u);
  EXPECT_EQ(list[0].id, *second);  // newest first
  EXPECT_EQ(list[1].jobs.size(), 3u);
  EXPECT_EQ(st.sweeps(1, 1).at(0).id, *id);
}

TEST_P(StoreSweeps, NothingIsWrittenWhenTheChildrenWouldOverfillTheQueueOrARowIsRefused) {
  const auto opened = open_store(single_connection_location());
  Store& st = *opened;
  st.create_job(new_job());
  EXPECT_FALSE(st.create_sweep_if_room(sweep_of(3), 3).has_value());  // 1 + 3 > 3
  EXPECT_EQ(st.count_jobs(std::nullopt), 1);
  EXPECT_EQ(st.count_sweeps(), 0);
  // A child refused inside the transaction (its prediction is not JSON) takes the others with it.
  NewSweep bad = sweep_of(3);
  bad.jobs[2].prediction = "{not json";
  EXPECT_THROW(st.create_sweep_if_room(bad, 100), StoreError);
  NewSweep bad_point = sweep_of(2);
  bad_point.points[1] = "[1,";
  EXPECT_THROW(st.create_sweep_if_room(bad_point, 100), StoreError);
  NewSweep uneven = sweep_of(2);
  uneven.points.pop_back();
  EXPECT_THROW(st.create_sweep_if_room(uneven, 100), StoreError);
  EXPECT_THROW(st.create_sweep_if_room(sweep_of(0), 100), StoreError);
  EXPECT_EQ(st.count_jobs(std::nullopt), 1);
  EXPECT_EQ(st.count_sweeps(), 0);
  EXPECT_TRUE(st.create_sweep_if_room(sweep_of(2), 3).has_value());  // 1 + 2 <= 3
}

TEST_P(StoreOwners, JobsAndSweepsKeepTheirOwnerAndJobsFilterByIt) {
  const auto opened = open_store(single_connection_location());
  Store& st = *opened;
  NewJob a = new_job(1), b = new_job(2), none = new_job(3);
  a.owner = "alice";
  b.owner = "bob";
  const auto ia = st.create_job(a), ib = st.create_job(b), in = st.create_job(none);
  EXPECT_EQ(st.job(ia)->owner, std::optional<std::string>("alice"));
  EXPECT_FALSE(st.job(in)->owner.has_value());
  const auto alices = st.jobs(std::nullopt, 10, 0, std::string_view("alice"));
  ASSERT_EQ(alices.size(), 1u);
  EXPECT_EQ(alices[0].id, ia);
  EXPECT_EQ(st.count_jobs(std::nullopt, std::string_view("bob")), 1);
  EXPECT_EQ(st.count_jobs(std::string_view("queued"), std::string_view("bob")), 1);
  EXPECT_EQ(st.count_jobs(std::string_view("done"), std::string_view("bob")), 0);
  EXPECT_TRUE(st.jobs(std::string_view("running"), 10, 0, std::string_view("bob")).empty());
  EXPECT_EQ(st.jobs(std::nullopt, 10, 0).size(), 3u);
  (void)ib;
  NewSweep s = sweep_of(2);
  s.owner = "carol";
  const auto id = st.create_sweep_if_room(s, 100);
  EXPECT_EQ(st.sweep(*id)->owner, std::optional<std::string>("carol"));
}

}  // namespace
}  // namespace taplab::store
