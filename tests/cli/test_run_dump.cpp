// `taplab run --dump FILE --dump-every N`: realization 0's trajectory, a frame after tap 0, every
// N-th tap and the last, each the extended XYZ --dump writes, whose mobile grains are the
// positions the run stored after that tap (to the bit).
#include <gtest/gtest.h>

#include <bit>
#include <cstdint>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "api/formats/packing.hpp"
#include "server/jobs/run_job.hpp"
#include "store/store.hpp"
#include "tests/common/temp_dir.hpp"

namespace {

using taplab::api::formats::Packing;
using taplab::engine::Vec3;
using nlohmann::json;

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

bool same_bits(double a, double b) { return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b); }

// 40 grains on a 4 cm base, the energy rest criterion: a tap in well under a second.
json tiny_scene(int taps) {
  return {{"seed", 3},
          {"realizations", 1},
          {"grains", {{"count", 40}}},
          {"box", {{"side", 4.0}}},
          {"fluid", {{"gamma", 100.0}}},
          {"measure", {{"slab_bottom", 0.5}, {"slab_top", 0.5}}},
          {"protocol", {{"taps", taps}, {"pulse_duration", 0.01}, {"fluid_velocity", 5.0},
                        {"rest_criterion", "energy"}}}};
}

TEST(RunDump, EveryNthTapAndTheLastMakeATrajectoryOfTheStoredPositions) {
  taplab::test::TempDir dir("run-dump");
  const std::string scene = dir.file("scene.json");
  std::ofstream(scene) << tiny_scene(5).dump();
  taplab::server::RunOptions opt;
  opt.db = dir.file("lab.db");
  opt.dump = dir.file("trajectory.xyz");
  opt.dump_every = 2;
  ASSERT_EQ(taplab::server::run_command(scene, opt), 0);

  const std::string text = read_text(*opt.dump);
  const std::vector<Packing> frames = taplab::api::formats::read_frames(text);
  const std::vector<int> taps{0, 2, 4, 5};  // every second tap, and the last
  ASSERT_EQ(frames.size(), taps.size());
  const auto st = taplab::store::open_store(opt.db);
  for (std::size_t f = 0; f < taps.size(); ++f) {
    EXPECT_NE(text.find("realization 0 tap " + std::to_string(taps[f]) + "\""), std::string::npos);
    const std::vector<Vec3> stored = st->positions(1, 0, taps[f]).value();
    std::vector<Vec3> mobile;
    ASSERT_EQ(frames[f].frozen.size(), frames[f].positions.size());
    for (std::size_t i = 0; i < frames[f].positions.size(); ++i)
      if (!frames[f].frozen[i]) mobile.push_back(frames[f].positions[i]);
    ASSERT_EQ(mobile.size(), stored.size()) << "tap " << taps[f];
    for (std::size_t i = 0; i < stored.size(); ++i)
      EXPECT_TRUE(same_bits(mobile[i].x, stored[i].x) && same_bits(mobile[i].y, stored[i].y) &&
                  same_bits(mobile[i].z, stored[i].z))
          << "tap " << taps[f] << " grain " << i;
    ASSERT_TRUE(frames[f].lattice);
    EXPECT_EQ(frames[f].lattice->x_hi, 4.0);
  }

  // Without --dump-every, --dump is the final frame alone.
  opt.dump = dir.file("final.xyz");
  opt.dump_every = 0;
  ASSERT_EQ(taplab::server::run_command(scene, opt), 0);
  EXPECT_EQ(taplab::api::formats::read_frames(read_text(*opt.dump)).size(), 1u);
}

}  // namespace
