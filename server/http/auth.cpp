#include "server/http/auth.hpp"

#include <cctype>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <stdexcept>

#include <nlohmann/json.hpp>

namespace taplab::server {

namespace {

using nlohmann::json;

constexpr std::uint32_t kRound[64] = {
    0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5,
    0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174,
    0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da,
    0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967,
    0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85,
    0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070,
    0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
    0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2};

std::uint32_t rotr(std::uint32_t x, int n) { return (x >> n) | (x << (32 - n)); }

bool valid_user(const std::string& u) {
  if (u.empty() || u.size() > 64) return false;
  for (const char c : u)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '-')) return false;
  return true;
}

std::optional<std::array<std::uint8_t, 32>> from_hex(const std::string& hex) {
  if (hex.size() != 64) return std::nullopt;
  std::array<std::uint8_t, 32> out{};
  for (std::size_t i = 0; i < 32; ++i) {
    int v = 0;
    for (int k = 0; k < 2; ++k) {
      const char c = hex[2 * i + k];
      int d = -1;
      if (c >= '0' && c <= '9') d = c - '0';
      else if (c >= 'a' && c <= 'f') d = c - 'a' + 10;
      else if (c >= 'A' && c <= 'F') d = c - 'A' + 10;
      if (d < 0) return std::nullopt;
      v = v * 16 + d;
    }
    out[i] = static_cast<std::uint8_t>(v);
  }
  return out;
}

}  // namespace

std::array<std::uint8_t, 32> sha256(std::string_view data) {
  std::uint32_t h[8] = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a,
                        0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
  // The message, a 1 bit, zeros to 56 mod 64 bytes, and its length in bits (big-endian).
  std::string m(data);
  const std::uint64_t bits = static_cast<std::uint64_t>(data.size()) * 8;
  m.push_back(static_cast<char>(0x80));
  while (m.size() % 64 != 56) m.push_back('\0');
  for (int k = 7; k >= 0; --k) m.push_back(static_cast<char>((bits >> (8 * k)) & 0xff));
  for (std::size_t block = 0; block < m.size(); block += 64) {
    std::uint32_t w[64];
    for (int t = 0; t < 16; ++t)
      w[t] = (static_cast<std::uint32_t>(static_cast<std::uint8_t>(m[block + 4 * t])) << 24) |
             (static_cast<std::uint32_t>(static_cast<std::uint8_t>(m[block + 4 * t + 1])) << 16) |
             (static_cast<std::uint32_t>(static_cast<std::uint8_t>(m[block + 4 * t + 2])) << 8) |
             static_cast<std::uint32_t>(static_cast<std::uint8_t>(m[block + 4 * t + 3]));
    for (int t = 16; t < 64; ++t) {
      const std::uint32_t s0 = rotr(w[t - 15], 7) ^ rotr(w[t - 15], 18) ^ (w[t - 15] >> 3);
      const std::uint32_t s1 = rotr(w[t - 2], 17) ^ rotr(w[t - 2], 19) ^ (w[t - 2] >> 10);
      w[t] = w[t - 16] + s0 + w[t - 7] + s1;
    }
    std::uint32_t a = h[0], b = h[1], c = h[2], d = h[3], e = h[4], f = h[5], g = h[6], hh = h[7];
    for (int t = 0; t < 64; ++t) {
      const std::uint32_t t1 = hh + (rotr(e, 6) ^ rotr(e, 11) ^ rotr(e, 25)) + ((e & f) ^ (~e & g)) + kRound[t] + w[t];
      const std::uint32_t t2 = (rotr(a, 2) ^ rotr(a, 13) ^ rotr(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
      hh = g;
      g = f;
      f = e;
      e = d + t1;
      d = c;
      c = b;
      b = a;
      a = t1 + t2;
    }
    h[0] += a;
    h[1] += b;
    h[2] += c;
    h[3] += d;
    h[4] += e;
    h[5] += f;
    h[6] += g;
    h[7] += hh;
  }
  std::array<std::uint8_t, 32> out{};
  for (int i = 0; i < 8; ++i)
    for (int k = 0; k < 4; ++k) out[4 * i + k] = static_cast<std::uint8_t>(h[i] >> (24 - 8 * k));
  return out;
}

std::string to_hex(const std::array<std::uint8_t, 32>& digest) {
  static const char* digits = "0123456789abcdef";
  std::string s;
  for (const auto b : digest) {
    s.push_back(digits[b >> 4]);
    s.push_back(digits[b & 15]);
  }
  return s;
}

TokenFile TokenFile::load(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read the token file " + path);
  std::ostringstream text;
  text << in.rdbuf();
  return parse(text.str(), path);
}

TokenFile TokenFile::parse(std::string_view text, const std::string& what) {
  json doc;
  try {
    doc = json::parse(text);
  } catch (const json::exception& e) {
    throw std::runtime_error(what + ": not JSON: " + e.what());
  }
  if (!doc.is_array()) throw std::runtime_error(what + ": must be a JSON list of {user, token_sha256, role}");
  TokenFile f;
  for (std::size_t i = 0; i < doc.size(); ++i) {
    const json& e = doc[i];
    const std::string at = what + ": entry " + std::to_string(i);
    if (!e.is_object()) throw std::runtime_error(at + " must be an object");
    for (auto it = e.begin(); it != e.end(); ++it)
      if (it.key() != "user" && it.key() != "token_sha256" && it.key() != "role")
        throw std::runtime_error(at + ": unknown field " + it.key() + " (tokens are stored as token_sha256 only)");
    const std::string user = e.value("user", json()).is_string() ? e["user"].get<std::string>() : "";
    if (!valid_user(user))
      throw std::runtime_error(at + ": user must be 1-64 letters, digits, '.', '_' or '-'");
    for (const auto& other : f.entries_)
      if (other.user == user) throw std::runtime_error(at + ": user " + user + " is listed twice");
    const auto hash = e.value("token_sha256", json()).is_string() ? from_hex(e["token_sha256"].get<std::string>())
                                                                  : std::nullopt;
    if (!hash) throw std::runtime_error(at + ": token_sha256 must be the 64 hex digits of the token's SHA-256");
    const std::string role = e.value("role", json("user")).is_string() ? e.value("role", std::string("user")) : "";
    if (role != "user" && role != "admin") throw std::runtime_error(at + ": role must be \"user\" or \"admin\"");
    f.entries_.push_back({user, *hash, role == "admin"});
  }
  return f;
}

std::optional<AuthUser> TokenFile::authenticate(std::string_view token) const {
  const auto digest = sha256(token);
  const Entry* found = nullptr;
  for (const auto& e : entries_) {
    std::uint8_t diff = 0;
    for (std::size_t i = 0; i < digest.size(); ++i) diff |= static_cast<std::uint8_t>(digest[i] ^ e.hash[i]);
    if (diff == 0 && !found) found = &e;
  }
  if (!found || token.empty()) return std::nullopt;
  return AuthUser{found->user, found->admin};
}

std::optional<std::string_view> bearer_token(std::string_view header) {
  constexpr std::string_view kPrefix = "Bearer ";
  if (header.size() <= kPrefix.size() || header.substr(0, kPrefix.size()) != kPrefix) return std::nullopt;
  return header.substr(kPrefix.size());
}

int token_add_command(const std::string& user, bool admin, const std::string& file) {
  if (!valid_user(user)) {
    std::cerr << "taplab: user must be 1-64 letters, digits, '.', '_' or '-'\n";
    return 2;
  }
  json list = json::array();
  {
    std::ifstream in(file, std::ios::binary);
    if (in) {
      std::ostringstream text;
      text << in.rdbuf();
      try {
        TokenFile::parse(text.str(), file);  // refuses a broken file before anything is added
        list = json::parse(text.str());
      } catch (const std::exception& e) {
        std::cerr << "taplab: " << e.what() << '\n';
        return 2;
      }
      for (const auto& e : list)
        if (e.value("user", std::string()) == user) {
          std::cerr << "taplab: " << file << " already has a token for " << user << '\n';
          return 2;
        }
    }
  }
  std::array<std::uint8_t, 32> raw{};
  {
    std::ifstream random("/dev/urandom", std::ios::binary);
    if (!random.read(reinterpret_cast<char*>(raw.data()), raw.size())) {
      std::cerr << "taplab: cannot read /dev/urandom\n";
      return 1;
    }
  }
  const std::string token = to_hex(raw);
  list.push_back({{"user", user}, {"token_sha256", to_hex(sha256(token))}, {"role", admin ? "admin" : "user"}});
  const std::string tmp = file + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    out << list.dump(2) << '\n';
    if (!out) {
      std::cerr << "taplab: cannot write " << tmp << '\n';
      return 1;
    }
  }
  if (std::rename(tmp.c_str(), file.c_str()) != 0) {
    std::cerr << "taplab: cannot replace " << file << '\n';
    return 1;
  }
  std::cout << token << '\n';
  std::cerr << "taplab: token for " << user << (admin ? " (admin)" : "") << " added to " << file
            << "; it is shown only now (the file keeps its SHA-256)\n";
  return 0;
}

}  // namespace taplab::server
