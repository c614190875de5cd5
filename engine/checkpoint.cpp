#include "engine/checkpoint.hpp"

#include <bit>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <string_view>

#include "engine/protocol.hpp"

namespace taplab::engine {

namespace {

constexpr std::string_view kMagic = "TAPCKPT1";
constexpr std::uint32_t kVersion = 1;
constexpr std::size_t kVec3Bytes = 24;
constexpr std::size_t kSpringBytes = 32;
constexpr std::size_t kCounts = 6;  // floor, x, v, w, wall_shear, springs
constexpr std::size_t kHeaderBytes = 8 + 4 + 4 + 4 + 8 + 8 + 8 * kCounts;
constexpr std::size_t kChecksumBytes = 8;

std::uint64_t fnv1a(std::span<const std::byte> bytes) {
  std::uint64_t h = 1469598103934665603ULL;
  for (std::byte b : bytes) {
    h ^= static_cast<std::uint64_t>(b);
    h *= 1099511628211ULL;
  }
  return h;
}

bool finite(const Vec3& a) {
  return std::isfinite(a.x) && std::isfinite(a.y) && std::isfinite(a.z);
}

bool zero_bits(const Vec3& a) {
  return std::bit_cast<std::uint64_t>(a.x) == 0 && std::bit_cast<std::uint64_t>(a.y) == 0 &&
         std::bit_cast<std::uint64_t>(a.z) == 0;
}

// The rules every checkpoint obeys; `fail` throws.
template <class Fail>
void check_consistent(const Checkpoint& c, Fail&& fail) {
  const std::size_t n = c.x.size();
  constexpr auto int_max = static_cast<std::size_t>(std::numeric_limits<int>::max());
  if (c.realization < 0) fail("realization " + std::to_string(c.realization) + " is negative");
  if (c.tap < 0) fail("tap " + std::to_string(c.tap) + " is negative");
  if (!std::isfinite(c.time) || c.time < 0) fail("time is not a finite value >= 0");
  if (c.steps < 0) fail("steps " + std::to_string(c.steps) + " is negative");
  if (n > int_max || c.floor.size() > int_max - n)
    fail("too many grains for the engine's int indices");
  if (c.v.size() != n)
    fail(std::to_string(c.v.size()) + " velocities for " + std::to_string(n) + " mobile grains");
  if (!c.w.empty() && c.w.size() != n)
    fail(std::to_string(c.w.size()) + " angular velocities for " + std::to_string(n) +
         " mobile grains (must be 0 or one per grain)");
  if (!c.wall_shear.empty() && c.wall_shear.size() != n)
    fail(std::to_string(c.wall_shear.size()) + " flat-floor springs for " + std::to_string(n) +
         " mobile grains (must be 0 or one per grain)");
  if (!c.wall_shear.empty() && c.w.empty())
    fail("flat-floor springs without angular velocities (springs come with friction, which "
         "rotates the grains)");
  if (!c.springs.empty() && c.w.empty())
    fail("pair springs without angular velocities (springs come with friction, which rotates "
         "the grains)");
  auto finite_all = [&](const std::vector<Vec3>& a, const char* name) {
    for (std::size_t k = 0; k < a.size(); ++k)
      if (!finite(a[k])) fail(std::string(name) + "[" + std::to_string(k) + "] is not finite");
  };
  finite_all(c.floor, "floor");
  finite_all(c.x, "x");
  finite_all(c.v, "v");
  finite_all(c.w, "w");
  finite_all(c.wall_shear, "wall_shear");
  const long long nm = static_cast<long long>(n);
  const long long total = nm + static_cast<long long>(c.floor.size());
  for (std::size_t k = 0; k < c.springs.size(); ++k) {
    const Spring& s = c.springs[k];
    const std::string which = "spring " + std::to_string(k) + " (i = " + std::to_string(s.i) +
                              ", j = " + std::to_string(s.j) + ")";
    if (s.i < 0 || s.i >= nm)
      fail(which + ": i is not a mobile grain (there are " + std::to_string(nm) + ")");
    if (s.j < 0 || s.j >= total || s.j == s.i || (s.j < nm && s.j < s.i))
      fail(which + ": j must be a mobile grain above i or a floor grain (" +
           std::to_string(total) + " grains in all)");
    if (k > 0) {
      const Spring& p = c.springs[k - 1];
      if (p.i > s.i || (p.i == s.i && p.j >= s.j))
        fail(which + ": springs are not strictly ordered by (i, j)");
    }
    if (!finite(s.shear)) fail(which + ": shear is not finite");
    if (zero_bits(s.shear)) fail(which + ": zero shear (only stretched springs are stored)");
  }
}

// Little-endian writer.
class Writer {
 public:
  explicit Writer(std::size_t size) { out_.reserve(size); }
  void u32(std::uint32_t v) { put(v, 4); }
  void i32(std::int32_t v) { put(static_cast<std::uint32_t>(v), 4); }
  void u64(std::uint64_t v) { put(v, 8); }
  void i64(std::int64_t v) { put(static_cast<std::uint64_t>(v), 8); }
  void f64(double v) { put(std::bit_cast<std::uint64_t>(v), 8); }
  void vec3(const Vec3& a) { f64(a.x); f64(a.y); f64(a.z); }
  void vecs(const std::vector<Vec3>& a) { for (const auto& p : a) vec3(p); }
  void raw(std::string_view s) { for (char ch : s) out_.push_back(static_cast<std::byte>(ch)); }
  std::vector<std::byte>& bytes() { return out_; }

 private:
  void put(std::uint64_t v, int n) {
    for (int k = 0; k < n; ++k) out_.push_back(static_cast<std::byte>((v >> (8 * k)) & 0xff));
  }
  std::vector<std::byte> out_;
};

// Little-endian reader over a span; every read is bounds-checked.
class Reader {
 public:
  explicit Reader(std::span<const std::byte> bytes) : bytes_(bytes) {}
  std::size_t offset() const { return pos_; }
  std::size_t left() const { return bytes_.size() - pos_; }
  void need(std::size_t n, const char* what) const {
    if (n > left())
      throw std::runtime_error("checkpoint: truncated: " + std::string(what) + " needs " +
                               std::to_string(n) + " bytes at offset " + std::to_string(pos_) +
                               ", only " + std::to_string(left()) + " left");
  }
  std::uint64_t get(int n, const char* what) {
    need(static_cast<std::size_t>(n), what);
    std::uint64_t v = 0;
    for (int k = 0; k < n; ++k) v |= static_cast<std::uint64_t>(bytes_[pos_ + k]) << (8 * k);
    pos_ += static_cast<std::size_t>(n);
    return v;
  }
  std::uint32_t u32(const char* what) { return static_cast<std::uint32_t>(get(4, what)); }
  std::int32_t i32(const char* what) { return static_cast<std::int32_t>(u32(what)); }
  std::uint64_t u64(const char* what) { return get(8, what); }
  std::int64_t i64(const char* what) { return static_cast<std::int64_t>(u64(what)); }
  double f64(const char* what) { return std::bit_cast<double>(u64(what)); }
  Vec3 vec3(const char* what) {
    const double x = f64(what), y = f64(what), z = f64(what);
    return {x, y, z};
  }
  std::vector<Vec3> vecs(std::size_t count, const char* what) {
    need(count * kVec3Bytes, what);  // count was checked against the size: no overflow
    std::vector<Vec3> a(count);
    for (auto& p : a) p = vec3(what);
    return a;
  }

 private:
  std::span<const std::byte> bytes_;
  std::size_t pos_ = 0;
};

}  // namespace

Checkpoint make_checkpoint(const Realization& r, int tap) {
  const Simulation& sim = r.simulation();
  const State& s = sim.state();
  Checkpoint c;
  c.realization = r.index();
  c.tap = tap;
  c.time = s.time;
  c.steps = sim.steps();
  c.floor.assign(s.x.begin() + s.n_mobile, s.x.end());
  c.x.assign(s.x.begin(), s.x.begin() + s.n_mobile);
  c.v = s.v;
  c.w = s.w;
  c.wall_shear = s.wall_shear;
  c.springs = sim.springs();
  return c;
}

std::vector<std::byte> encode_checkpoint(const Checkpoint& c) {
  check_consistent(c, [](const std::string& why) {
    throw std::invalid_argument("encode_checkpoint: inconsistent checkpoint: " + why);
  });
  const std::size_t vecs =
      c.floor.size() + c.x.size() + c.v.size() + c.w.size() + c.wall_shear.size();
  Writer w(kHeaderBytes + kVec3Bytes * vecs + kSpringBytes * c.springs.size() + kChecksumBytes);
  w.raw(kMagic);
  w.u32(kVersion);
  w.i32(c.realization);
  w.i32(c.tap);
  w.f64(c.time);
  w.i64(c.steps);
  for (std::size_t count : {c.floor.size(), c.x.size(), c.v.size(), c.w.size(),
                            c.wall_shear.size(), c.springs.size()})
    w.u64(count);
  w.vecs(c.floor);
  w.vecs(c.x);
  w.vecs(c.v);
  w.vecs(c.w);
  w.vecs(c.wall_shear);
  for (const Spring& s : c.springs) {
    w.i32(s.i);
    w.i32(s.j);
    w.vec3(s.shear);
  }
  w.u64(fnv1a(w.bytes()));
  return std::move(w.bytes());
}

Checkpoint decode_checkpoint(std::span<const std::byte> bytes) {
  Reader r(bytes);
  r.need(kMagic.size(), "the magic \"TAPCKPT1\"");
  for (std::size_t k = 0; k < kMagic.size(); ++k)
    if (bytes[k] != static_cast<std::byte>(kMagic[k]))
      throw std::runtime_error("checkpoint: bad magic: not a taplab checkpoint (it must start "
                               "with \"TAPCKPT1\")");
  r.get(static_cast<int>(kMagic.size()), "the magic");
  const std::uint32_t version = r.u32("the format version");
  if (version != kVersion)
    throw std::runtime_error("checkpoint: format version " + std::to_string(version) +
                             " is not supported (this build reads version " +
                             std::to_string(kVersion) + ")");
  Checkpoint c;
  c.realization = r.i32("the realization");
  c.tap = r.i32("the tap");
  c.time = r.f64("the time");
  c.steps = r.i64("the step counter");

  // Counts, each checked against the bytes that are left before anything is allocated.
  static constexpr const char* kNames[kCounts] = {"floor", "x", "v", "w", "wall_shear",
                                                  "springs"};
  std::uint64_t count[kCounts];
  for (std::size_t k = 0; k < kCounts; ++k) count[k] = r.u64("the counts");
  std::size_t body = 0;  // bytes the counts call for; each term <= bytes.size(): no overflow
  for (std::size_t k = 0; k < kCounts; ++k) {
    const std::size_t unit = k + 1 == kCounts ? kSpringBytes : kVec3Bytes;
    if (count[k] > r.left() / unit)
      throw std::runtime_error("checkpoint: " + std::string(kNames[k]) + " count " +
                               std::to_string(count[k]) + " needs more than the " +
                               std::to_string(r.left()) + " bytes left (truncated or corrupt)");
    body += static_cast<std::size_t>(count[k]) * unit;
  }
  if (body > r.left() || r.left() - body < kChecksumBytes)
    throw std::runtime_error("checkpoint: truncated: the counts call for " +
                             std::to_string(body + kChecksumBytes) + " more bytes, only " +
                             std::to_string(r.left()) + " left");
  if (r.left() - body > kChecksumBytes)
    throw std::runtime_error("checkpoint: " + std::to_string(r.left() - body - kChecksumBytes) +
                             " unexpected bytes after the end");
  const std::size_t sealed = bytes.size() - kChecksumBytes;
  std::uint64_t stored = 0;
  for (std::size_t k = 0; k < kChecksumBytes; ++k)
    stored |= static_cast<std::uint64_t>(bytes[sealed + k]) << (8 * k);
  if (stored != fnv1a(bytes.first(sealed)))
    throw std::runtime_error("checkpoint: checksum mismatch: the bytes are corrupt");

  c.floor = r.vecs(count[0], "floor");
  c.x = r.vecs(count[1], "x");
  c.v = r.vecs(count[2], "v");
  c.w = r.vecs(count[3], "w");
  c.wall_shear = r.vecs(count[4], "wall_shear");
  c.springs.resize(count[5]);
  for (Spring& s : c.springs) {
    s.i = r.i32("springs");
    s.j = r.i32("springs");
    s.shear = r.vec3("springs");
  }
  check_consistent(c, [](const std::string& why) {
    throw std::runtime_error("checkpoint: inconsistent: " + why);
  });
  return c;
}

}  // namespace taplab::engine
