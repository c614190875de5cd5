#include "store/codec.hpp"

#include <bit>
#include <cstring>
#include <limits>
#include <string>

namespace taplab::store {

namespace {

static_assert(std::endian::native == std::endian::little,
              "the point encoding is little-endian; this host needs a byte swap in encode/decode");
static_assert(std::numeric_limits<double>::is_iec559 && sizeof(double) == 8,
              "the point encoding is IEEE-754 binary64");
constexpr std::size_t kPointBytes = 3 * sizeof(double);

}  // namespace

std::vector<std::byte> encode_points(std::span<const engine::Vec3> points) {
  std::vector<std::byte> bytes(points.size() * kPointBytes);
  std::byte* out = bytes.data();
  for (const engine::Vec3& p : points) {
    std::memcpy(out, &p.x, sizeof(double));
    std::memcpy(out + sizeof(double), &p.y, sizeof(double));
    std::memcpy(out + 2 * sizeof(double), &p.z, sizeof(double));
    out += kPointBytes;
  }
  return bytes;
}

std::vector<engine::Vec3> decode_points(std::span<const std::byte> bytes) {
  if (bytes.size() % kPointBytes != 0)
    throw StoreError("point data of " + std::to_string(bytes.size()) +
                     " bytes is not a whole number of 3-vectors of doubles");
  std::vector<engine::Vec3> points(bytes.size() / kPointBytes);
  const std::byte* in = bytes.data();
  for (engine::Vec3& p : points) {
    std::memcpy(&p.x, in, sizeof(double));
    std::memcpy(&p.y, in + sizeof(double), sizeof(double));
    std::memcpy(&p.z, in + 2 * sizeof(double), sizeof(double));
    in += kPointBytes;
  }
  return points;
}

std::vector<std::byte> encode_doubles(std::span<const double> values) {
  std::vector<std::byte> bytes(values.size() * sizeof(double));
  if (!values.empty()) std::memcpy(bytes.data(), values.data(), bytes.size());
  return bytes;
}

std::vector<double> decode_doubles(std::span<const std::byte> bytes) {
  if (bytes.size() % sizeof(double) != 0)
    throw StoreError("per-grain data of " + std::to_string(bytes.size()) +
                     " bytes is not a whole number of doubles");
  std::vector<double> values(bytes.size() / sizeof(double));
  if (!values.empty()) std::memcpy(values.data(), bytes.data(), bytes.size());
  return values;
}

}  // namespace taplab::store
