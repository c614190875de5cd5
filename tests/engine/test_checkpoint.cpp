// Checkpoints at a tap boundary: a run resumed from one gives the same per-tap results and the
// same state, bit for bit, as a run never interrupted; the binary format is exact and rejects
// every truncated, corrupt or inconsistent input; a checkpoint of another scene is refused.
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "engine/checkpoint.hpp"
#include "engine/protocol.hpp"
#include "engine/random.hpp"
#include "tests/engine/helpers.hpp"

using namespace taplab;
using engine::Checkpoint;
using engine::Spring;
using engine::TapRecord;
using engine::Vec3;
using Bytes = std::vector<std::byte>;

namespace {

constexpr int kTaps = 4;

// Every field but the wall time, compared bit for bit.
void expect_same_record(const TapRecord& got, const TapRecord& want) {
  SCOPED_TRACE("tap " + std::to_string(want.tap));
  EXPECT_EQ(got.realization, want.realization);
  EXPECT_EQ(got.tap, want.tap);
  EXPECT_EQ(got.phi, want.phi);
  EXPECT_EQ(got.slab_lo, want.slab_lo);
  EXPECT_EQ(got.slab_hi, want.slab_hi);
  EXPECT_EQ(got.pulse_steps, want.pulse_steps);
  EXPECT_EQ(got.settle_steps, want.settle_steps);
  EXPECT_EQ(got.settle_time, want.settle_time);
  EXPECT_EQ(got.kinetic_energy, want.kinetic_energy);
  EXPECT_EQ(got.rotational_energy, want.rotational_energy);
  EXPECT_EQ(got.max_overlap, want.max_overlap);
}

Bytes blob_of(const engine::Realization& r, int tap) {
  return engine::encode_checkpoint(engine::make_checkpoint(r, tap));
}

// Equal encoded states; on a mismatch, where the bytes first differ rather than a dump of both.
::testing::AssertionResult same_state(const Bytes& got, const Bytes& want) {
  if (got == want) return ::testing::AssertionSuccess();
  std::size_t at = 0;
  while (at < got.size() && at < want.size() && got[at] == want[at]) ++at;
  return ::testing::AssertionFailure() << "encoded states differ (" << got.size() << " vs "
                                       << want.size() << " bytes), first at byte " << at;
}

// The uninterrupted run: records, state hashes and encoded full state after taps 0..kTaps.
struct Reference {
  std::vector<TapRecord> records;
  std::vector<std::uint64_t> hashes;
  std::vector<Bytes> blobs;
};

Reference run_uninterrupted(const engine::Scene& sc) {
  Reference ref;
  engine::Realization r(sc, 0);
  ref.records.push_back(r.prepare());
  ref.hashes.push_back(test::state_hash(r.simulation().state()));
  ref.blobs.push_back(blob_of(r, 0));
  for (int n = 1; n <= kTaps; ++n) {
    ref.records.push_back(r.tap(n));
    ref.hashes.push_back(test::state_hash(r.simulation().state()));
    ref.blobs.push_back(blob_of(r, n));
  }
  return ref;
}

// The job killed after tap `last`: only its encoded checkpoint survives.
Bytes run_and_checkpoint(const engine::Scene& sc, int last) {
  engine::Realization r(sc, 0);
  r.prepare();
  for (int n = 1; n <= last; ++n) r.tap(n);
  return blob_of(r, last);
}

// Resumes from `blob` and checks every later tap against the reference.
void expect_resume_matches(const engine::Scene& sc, const Bytes& blob, const Reference& ref) {
  const Checkpoint c = engine::decode_checkpoint(blob);
  SCOPED_TRACE("resumed after tap " + std::to_string(c.tap));
  engine::Realization r(sc, c);
  EXPECT_EQ(test::state_hash(r.simulation().state()), ref.hashes[c.tap]);
  EXPECT_TRUE(same_state(blob_of(r, c.tap), ref.blobs[c.tap]));  // restored as saved
  for (int n = c.tap + 1; n <= kTaps; ++n) {
    expect_same_record(r.tap(n), ref.records[n]);
    EXPECT_EQ(test::state_hash(r.simulation().state()), ref.hashes[n]) << "tap " << n;
    // Every state bit: x, v, w, floor, wall and pair springs, time and step counter.
    EXPECT_TRUE(same_state(blob_of(r, n), ref.blobs[n])) << "tap " << n;
  }
}

// The hash after tap 1 when resuming from `c` (to show that a part of the state matters).
std::uint64_t hash_after_one_tap(const engine::Scene& sc, const Checkpoint& c) {
  engine::Realization r(sc, c);
  r.tap(c.tap + 1);
  return test::state_hash(r.simulation().state());
}

bool any_stretched(const std::vector<Vec3>& a) {
  for (const auto& s : a)
    if (s != Vec3{}) return true;
  return false;
}

engine::Scene default_like() { return test::small_pack(70, 4.0, 0.005, 1.0); }

// With the default gamma (1000 g/s) and the energy rest criterion, this small pack is declared at
// rest while it still hovers above its floor (PHYSICS.md §4), so few contacts survive a tap. A
// weaker drag lets the lifted pack land by the end of every tap: many pair springs and, on a flat
// floor, stretched wall springs cross each tap boundary.
engine::Scene landing() {
  engine::Scene sc = test::small_pack(70, 4.0, 0.005, 2.0);
  sc.fluid.gamma = 30.0;  // V* ~ 1.2 cm/s < V: the pulse lifts the pack
  return sc;
}

}  // namespace

TEST(CheckpointResume, DefaultSceneResumesBitForBit) {
  const engine::Scene sc = default_like();  // gravity, contact, friction, fluid_drag, rough floor
  const Reference ref = run_uninterrupted(sc);
  const Bytes after2 = run_and_checkpoint(sc, 2);
  EXPECT_TRUE(same_state(after2, ref.blobs[2]));
  const Checkpoint c2 = engine::decode_checkpoint(after2);
  EXPECT_FALSE(c2.springs.empty());
  EXPECT_EQ(c2.w.size(), c2.x.size());
  EXPECT_TRUE(c2.wall_shear.empty());
  expect_resume_matches(sc, after2, ref);
  expect_resume_matches(sc, ref.blobs[0], ref);
  // The springs are part of what makes the resumed run exact.
  Checkpoint no_springs = engine::decode_checkpoint(ref.blobs[0]);
  no_springs.springs.clear();
  EXPECT_NE(hash_after_one_tap(sc, no_springs), ref.hashes[1]);
}

TEST(CheckpointResume, LandingPackResumesBitForBit) {
  const engine::Scene sc = landing();
  const Reference ref = run_uninterrupted(sc);
  const Bytes after2 = run_and_checkpoint(sc, 2);
  EXPECT_TRUE(same_state(after2, ref.blobs[2]));
  const Checkpoint c2 = engine::decode_checkpoint(after2);
  EXPECT_GT(c2.springs.size(), c2.x.size());  // a landed pack: more contacts than grains
  int on_floor = 0;
  for (const Spring& s : c2.springs) on_floor += s.j >= static_cast<int>(c2.x.size());
  EXPECT_GT(on_floor, 0);
  expect_resume_matches(sc, after2, ref);
  expect_resume_matches(sc, ref.blobs[0], ref);
}

TEST(CheckpointResume, FlatFloorWithFrictionResumesBitForBit) {
  engine::Scene sc = landing();
  sc.floor.type = engine::FloorType::flat;
  const Reference ref = run_uninterrupted(sc);
  const Bytes after2 = run_and_checkpoint(sc, 2);
  EXPECT_TRUE(same_state(after2, ref.blobs[2]));
  const Checkpoint c2 = engine::decode_checkpoint(after2);
  EXPECT_TRUE(c2.floor.empty());
  ASSERT_EQ(c2.wall_shear.size(), c2.x.size());
  EXPECT_TRUE(any_stretched(c2.wall_shear));
  expect_resume_matches(sc, after2, ref);
  expect_resume_matches(sc, ref.blobs[0], ref);
  // The wall springs are part of what makes the resumed run exact.
  Checkpoint no_wall = engine::decode_checkpoint(ref.blobs[0]);
  ASSERT_TRUE(any_stretched(no_wall.wall_shear));
  for (auto& s : no_wall.wall_shear) s = Vec3{};
  EXPECT_NE(hash_after_one_tap(sc, no_wall), ref.hashes[1]);
}

TEST(CheckpointResume, FrictionlessSceneResumesBitForBit) {
  engine::Scene sc = default_like();
  sc.effects = {"gravity", "contact", "fluid_drag"};
  const Reference ref = run_uninterrupted(sc);
  const Bytes after2 = run_and_checkpoint(sc, 2);
  EXPECT_TRUE(same_state(after2, ref.blobs[2]));
  const Checkpoint c2 = engine::decode_checkpoint(after2);
  EXPECT_TRUE(c2.w.empty());
  EXPECT_TRUE(c2.springs.empty());
  EXPECT_TRUE(c2.wall_shear.empty());
  expect_resume_matches(sc, after2, ref);
  expect_resume_matches(sc, ref.blobs[0], ref);
}

// ---------------------------------------------------------------------------------------------
// The binary format.

namespace {

constexpr std::size_t kCountsOffset = 36;  // after magic, version, realization, tap, time, steps

// A checkpoint with every field in use and awkward doubles (signed zero, subnormal, extremes).
Checkpoint synthetic() {
  const double tiny = std::numeric_limits<double>::denorm_min();
  const double big = std::numeric_limits<double>::max();
  Checkpoint c;
  c.realization = 3;
  c.tap = 7;
  c.time = 0.1234567890123;
  c.steps = 123456789012345;
  c.floor = {{0.5, 0.5, 0.5}, {1.5, 0.25, 0.5}};
  c.x = {{1.0 / 3, -0.0, 2.0}, {tiny, -tiny, 3.0}, {big, -big, 1e-300}, {7.0, 8.0, 9.0}};
  c.v = {{-0.0, 0.0, -1.0}, {1e-17, 2.0, 3.0}, {4.0, 5.0, 6.0}, {0.1, 0.2, 0.3}};
  c.w = {{1.0, 2.0, 3.0}, {-4.0, -5.0, -6.0}, {tiny, 0.0, -0.0}, {9.0, 8.0, 7.0}};
  c.wall_shear = {{0.0, 0.0, 0.0}, {1e-9, -2e-9, 0.0}, {0.0, 0.0, 0.0}, {-0.0, 0.0, 0.0}};
  c.springs = {{0, 1, {1e-6, 2e-6, 3e-6}},
               {0, 4, {-0.0, 0.0, 0.0}},
               {1, 2, {tiny, 0.0, 0.0}},
               {3, 5, {-1e-5, 1e-5, 0.0}}};
  return c;
}

bool same_bits(const std::vector<Vec3>& a, const std::vector<Vec3>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(),
                                                           a.size() * sizeof(Vec3)) == 0);
}

std::uint64_t fnv1a(const std::byte* p, std::size_t n) {
  std::uint64_t h = 1469598103934665603ULL;
  for (std::size_t k = 0; k < n; ++k) {
    h ^= static_cast<std::uint64_t>(p[k]);
    h *= 1099511628211ULL;
  }
  return h;
}

void put_u64(Bytes& b, std::size_t at, std::uint64_t v) {
  for (int k = 0; k < 8; ++k) b[at + k] = static_cast<std::byte>((v >> (8 * k)) & 0xff);
}
void put_u32(Bytes& b, std::size_t at, std::uint32_t v) {
  for (int k = 0; k < 4; ++k) b[at + k] = static_cast<std::byte>((v >> (8 * k)) & 0xff);
}
// Recomputes the trailing checksum after a deliberate edit, to reach the checks behind it.
void reseal(Bytes& b) { put_u64(b, b.size() - 8, fnv1a(b.data(), b.size() - 8)); }

// The decode error, or "" if the bytes decode.
std::string decode_error(std::span<const std::byte> bytes) {
  try {
    engine::decode_checkpoint(bytes);
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

std::string ctor_error(const engine::Scene& sc, const Checkpoint& c) {
  try {
    engine::Realization r(sc, c);
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(CheckpointFormat, RoundTripIsExact) {
  const Checkpoint c = synthetic();
  const Bytes blob = engine::encode_checkpoint(c);
  EXPECT_EQ(blob.size(), 92 + 24 * (2 + 4 + 4 + 4 + 4) + 32 * 4u);
  EXPECT_EQ(std::memcmp(blob.data(), "TAPCKPT1", 8), 0);
  const Checkpoint d = engine::decode_checkpoint(blob);
  EXPECT_EQ(d.realization, c.realization);
  EXPECT_EQ(d.tap, c.tap);
  EXPECT_EQ(std::bit_cast<std::uint64_t>(d.time), std::bit_cast<std::uint64_t>(c.time));
  EXPECT_EQ(d.steps, c.steps);
  EXPECT_TRUE(same_bits(d.floor, c.floor));
  EXPECT_TRUE(same_bits(d.x, c.x));
  EXPECT_TRUE(same_bits(d.v, c.v));
  EXPECT_TRUE(same_bits(d.w, c.w));
  EXPECT_TRUE(same_bits(d.wall_shear, c.wall_shear));
  ASSERT_EQ(d.springs.size(), c.springs.size());
  for (std::size_t k = 0; k < c.springs.size(); ++k) {
    EXPECT_EQ(d.springs[k].i, c.springs[k].i);
    EXPECT_EQ(d.springs[k].j, c.springs[k].j);
    EXPECT_EQ(std::memcmp(&d.springs[k].shear, &c.springs[k].shear, sizeof(Vec3)), 0);
  }
  EXPECT_TRUE(same_state(engine::encode_checkpoint(d), blob));

  // An empty pack (no grains, no floor) is a valid checkpoint too.
  const Checkpoint empty;
  EXPECT_TRUE(same_state(
      engine::encode_checkpoint(engine::decode_checkpoint(engine::encode_checkpoint(empty))),
      engine::encode_checkpoint(empty)));
  EXPECT_EQ(engine::encode_checkpoint(empty).size(), 92u);
}

TEST(CheckpointFormat, EveryTruncationAndExtensionIsRejected) {
  const Bytes blob = engine::encode_checkpoint(synthetic());
  for (std::size_t len = 0; len < blob.size(); ++len)
    EXPECT_NE(decode_error(std::span(blob).first(len)), "") << "length " << len;
  Bytes longer = blob;
  longer.push_back(std::byte{0});
  EXPECT_NE(decode_error(longer).find("unexpected bytes"), std::string::npos);
  EXPECT_NE(decode_error(std::span(blob).first(40)).find("truncated"), std::string::npos);
}

TEST(CheckpointFormat, BadMagicVersionAndAbsurdCountsAreRejected) {
  const Bytes blob = engine::encode_checkpoint(synthetic());
  Bytes b = blob;
  b[3] = std::byte{'X'};
  EXPECT_NE(decode_error(b).find("magic"), std::string::npos) << decode_error(b);
  for (std::uint32_t version : {0u, 2u, 0xffffffffu}) {
    b = blob;
    put_u32(b, 8, version);
    EXPECT_NE(decode_error(b).find("version " + std::to_string(version)), std::string::npos)
        << decode_error(b);
  }
  const char* names[] = {"floor", "x", "v", "w", "wall_shear", "springs"};
  for (int k = 0; k < 6; ++k)
    for (std::uint64_t count : {std::uint64_t{1} << 62, ~std::uint64_t{0}, std::uint64_t{1} << 32,
                                std::uint64_t{100000}}) {
      b = blob;
      put_u64(b, kCountsOffset + 8 * k, count);
      reseal(b);  // the checksum would catch it too; the count check comes first
      const std::string why = decode_error(b);
      EXPECT_NE(why.find(names[k]), std::string::npos) << count << ": " << why;
      EXPECT_NE(why.find("count " + std::to_string(count)), std::string::npos) << why;
    }
}

TEST(CheckpointFormat, EveryCorruptByteIsRejected) {
  const Bytes blob = engine::encode_checkpoint(synthetic());
  for (std::size_t at = 0; at < blob.size(); ++at)
    for (unsigned flip : {0x01u, 0x80u, 0xffu}) {
      Bytes b = blob;
      b[at] ^= static_cast<std::byte>(flip);
      EXPECT_NE(decode_error(b), "") << "byte " << at << " ^ " << flip;
    }
}

TEST(CheckpointFormat, InconsistentContentIsRejectedEvenWithAValidChecksum) {
  const Bytes blob = engine::encode_checkpoint(synthetic());
  const std::size_t data = 92 - 8;            // start of the arrays
  const std::size_t x0 = data + 24 * 2;        // x[0] after two floor grains
  const std::size_t springs = data + 24 * (2 + 4 + 4 + 4 + 4);
  auto edited = [&](auto&& edit) {
    Bytes b = blob;
    edit(b);
    reseal(b);
    return decode_error(b);
  };
  auto expect_has = [](const std::string& why, const std::string& part) {
    EXPECT_NE(why.find(part), std::string::npos) << "'" << why << "' lacks '" << part << "'";
  };
  // One more x and one fewer v: same size, inconsistent counts.
  expect_has(edited([&](Bytes& b) {
               put_u64(b, kCountsOffset + 8, 5);
               put_u64(b, kCountsOffset + 16, 3);
             }),
             "3 velocities for 5 mobile grains");
  expect_has(edited([&](Bytes& b) {
               put_u64(b, x0, std::bit_cast<std::uint64_t>(std::nan("")));
             }),
             "x[0] is not finite");
  expect_has(edited([&](Bytes& b) { put_u32(b, 16, 0x80000000u); }), "tap -2147483648");
  expect_has(edited([&](Bytes& b) { put_u64(b, 20, std::bit_cast<std::uint64_t>(-1.0)); }),
             "time");
  // Spring 3 is (3, 5): j = 6 is past the 6 grains, j = 2 below i is a mobile pair stored twice.
  expect_has(edited([&](Bytes& b) { put_u32(b, springs + 32 * 3 + 4, 6); }),
             "spring 3 (i = 3, j = 6)");
  expect_has(edited([&](Bytes& b) { put_u32(b, springs + 32 * 3 + 4, 2); }), "j must be");
  expect_has(edited([&](Bytes& b) { put_u32(b, springs + 32 * 3, 4); }), "i is not a mobile grain");
  expect_has(edited([&](Bytes& b) { put_u32(b, springs + 32 * 1 + 4, 1); }), "strictly ordered");
  expect_has(edited([&](Bytes& b) { put_u64(b, springs + 32 * 1 + 8, 0); }), "zero shear");

  // encode refuses what decode would refuse.
  Checkpoint bad = synthetic();
  bad.v.pop_back();
  EXPECT_THROW(engine::encode_checkpoint(bad), std::invalid_argument);
}

TEST(CheckpointFormat, RandomMutationsNeverCrash) {
  const Bytes blob = engine::encode_checkpoint(synthetic());
  engine::Random rng(42);
  int decoded = 0;
  for (int trial = 0; trial < 3000; ++trial) {
    Bytes b = blob;
    const int edits = 1 + static_cast<int>(rng.next() % 4);
    for (int e = 0; e < edits; ++e) {
      const std::size_t at = kCountsOffset + rng.next() % (b.size() - kCountsOffset);
      b[at] = static_cast<std::byte>(rng.next() & 0xff);
    }
    if (rng.next() % 4 == 0) b.resize(rng.next() % (b.size() + 1));
    if (b.size() >= 8 && rng.next() % 2 == 0) reseal(b);
    try {
      const Checkpoint c = engine::decode_checkpoint(b);
      EXPECT_TRUE(same_state(engine::encode_checkpoint(c), b));  // what decodes is canonical
      ++decoded;
    } catch (const std::runtime_error&) {
    }
  }
  EXPECT_LT(decoded, 3000);
}

// ---------------------------------------------------------------------------------------------
// Resuming into the wrong scene.

TEST(CheckpointResume, ACheckpointOfAnotherSceneIsRejected) {
  const engine::Scene sc = default_like();
  engine::Realization r(sc, 0);
  r.prepare();
  const Checkpoint c = engine::decode_checkpoint(blob_of(r, 0));
  EXPECT_EQ(ctor_error(sc, c), "");

  engine::Scene fewer = sc;
  fewer.grains.count = 60;
  const std::string why = ctor_error(fewer, c);
  EXPECT_NE(why.find("70 mobile grains"), std::string::npos) << why;
  EXPECT_NE(why.find("grains.count = 60"), std::string::npos) << why;

  engine::Scene frictionless = sc;
  frictionless.effects = {"gravity", "contact", "fluid_drag"};
  EXPECT_NE(ctor_error(frictionless, c).find("angular velocities"), std::string::npos)
      << ctor_error(frictionless, c);

  engine::Scene flat = sc;
  flat.floor.type = engine::FloorType::flat;
  EXPECT_NE(ctor_error(flat, c).find("floor"), std::string::npos) << ctor_error(flat, c);

  // A flat-floor checkpoint lacks the wall springs of a flat floor with friction.
  Checkpoint no_floor = c;
  no_floor.floor.clear();
  no_floor.springs.clear();
  EXPECT_NE(ctor_error(flat, no_floor).find("flat-floor springs"), std::string::npos)
      << ctor_error(flat, no_floor);

  // A spring on a pair of grains far apart is not in the neighbour list of these positions.
  Checkpoint far = c;
  ASSERT_FALSE(far.springs.empty());
  const int i = far.springs[0].i;
  int farthest = -1;
  double d2 = 0;
  for (int j = i + 1; j < static_cast<int>(far.x.size()); ++j) {
    const Vec3 dx = far.x[j] - far.x[i];
    if (std::abs(dx.z) > 2.0 && engine::norm2(dx) > d2) { d2 = engine::norm2(dx); farthest = j; }
  }
  ASSERT_GE(farthest, 0);
  far.springs.erase(far.springs.begin() + 1, far.springs.end());
  far.springs[0].j = farthest;
  const std::string missing = ctor_error(sc, far);
  EXPECT_NE(missing.find("not in the neighbour list"), std::string::npos) << missing;
}
