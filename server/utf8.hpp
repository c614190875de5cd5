// UTF-8 as RFC 3629 defines it: the sequences the service accepts in a request body and copies
// into SVG text.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string_view>

namespace taplab::server::utf8 {

struct Sequence {
  int length = 0;          // bytes of the sequence at the position; 0 when malformed
  std::uint32_t code = 0;  // its code point
};

// The sequence starting at s[i] (i < s.size()): well formed when it is complete, in shortest
// form, not a surrogate and at most U+10FFFF; otherwise length 0.
inline Sequence at(std::string_view s, std::size_t i) {
  const auto* b = reinterpret_cast<const unsigned char*>(s.data());
  const unsigned char c = b[i];
  if (c < 0x80) return {1, c};
  const int len = c > 0xF4 ? 0 : c >= 0xF0 ? 4 : c >= 0xE0 ? 3 : c >= 0xC2 ? 2 : 0;
  if (len == 0 || i + static_cast<std::size_t>(len) > s.size()) return {};
  std::uint32_t cp = len == 4 ? c & 0x07u : len == 3 ? c & 0x0Fu : c & 0x1Fu;
  for (int k = 1; k < len; ++k) {
    if ((b[i + k] & 0xC0) != 0x80) return {};
    cp = (cp << 6) | (b[i + k] & 0x3Fu);
  }
  const std::uint32_t smallest = len == 4 ? 0x10000 : len == 3 ? 0x800 : 0x80;
  if (cp < smallest || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) return {};
  return {len, cp};
}

// The offset of the first malformed byte, or s.size() when all of s is well formed.
inline std::size_t first_malformed(std::string_view s) {
  for (std::size_t i = 0; i < s.size();) {
    const Sequence q = at(s, i);
    if (q.length == 0) return i;
    i += static_cast<std::size_t>(q.length);
  }
  return s.size();
}

}  // namespace taplab::server::utf8
