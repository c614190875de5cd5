// The checkpoint decoder (engine/checkpoint.hpp) on any bytes, twice: as given, and with the last
// 8 bytes replaced by the right FNV-1a checksum of the others, so that mutated bodies get past the
// checksum to the counts and consistency checks. A clean refusal: std::runtime_error. A finding:
// a crash, a sanitizer report (a read outside the bytes), any other exception, or a decoded
// checkpoint that does not encode back to the very same bytes (the format is exact).
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>
#include <stdexcept>
#include <vector>

#include "engine/checkpoint.hpp"
#include "fuzz/finding.hpp"

using namespace taplab;

namespace {

void decode(std::span<const std::byte> bytes) {
  engine::Checkpoint c;
  try {
    c = engine::decode_checkpoint(bytes);
  } catch (const std::runtime_error&) {
    return;
  } catch (const std::exception& e) {
    fuzz::unexpected("decode_checkpoint", e);
  }
  std::vector<std::byte> again;
  try {
    again = engine::encode_checkpoint(c);
  } catch (const std::exception& e) {
    fuzz::finding(std::string("encode_checkpoint refused what decode_checkpoint accepted: ") + e.what());
  }
  if (again.size() != bytes.size() || std::memcmp(again.data(), bytes.data(), bytes.size()) != 0)
    fuzz::finding("a decoded checkpoint does not encode back to the same bytes");
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto* bytes = reinterpret_cast<const std::byte*>(data);
  decode({bytes, size});
  if (size < 8) return 0;
  std::vector<std::byte> sealed(bytes, bytes + size);
  std::uint64_t h = 1469598103934665603ULL;  // FNV-1a 64, as the format's trailer
  for (std::size_t k = 0; k < size - 8; ++k) {
    h ^= static_cast<std::uint64_t>(sealed[k]);
    h *= 1099511628211ULL;
  }
  for (int k = 0; k < 8; ++k) sealed[size - 8 + k] = static_cast<std::byte>((h >> (8 * k)) & 0xff);
  decode(sealed);
  return 0;
}
