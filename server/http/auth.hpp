// Tokens and owners (`taplab serve --auth tokens.json`): who may use the service and who owns a
// job. The file is a JSON list of {"user": "alice", "token_sha256": "<64 hex digits>",
// "role": "user" | "admin"}; tokens themselves are never stored, only their SHA-256
// (`taplab token add` makes one). A request names its token as `Authorization: Bearer <token>`.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace taplab::server {

// SHA-256 (FIPS 180-4) of `data`.
std::array<std::uint8_t, 32> sha256(std::string_view data);
std::string to_hex(const std::array<std::uint8_t, 32>& digest);

struct AuthUser {
  std::string user;
  bool admin = false;
};

class TokenFile {
 public:
  // Reads and checks the file; throws std::runtime_error naming the entry and field at fault
  // (not a list, a user that is empty or repeated or has characters other than letters, digits,
  // '.', '_', '-', a hash that is not 64 hex digits, an unknown role).
  static TokenFile load(const std::string& path);
  static TokenFile parse(std::string_view text, const std::string& what);

  // The user whose token this is, comparing its SHA-256 against every entry in constant time
  // (no early exit: the time does not tell which entry, or how many digits, matched).
  std::optional<AuthUser> authenticate(std::string_view token) const;
  std::size_t size() const { return entries_.size(); }

 private:
  struct Entry {
    std::string user;
    std::array<std::uint8_t, 32> hash{};
    bool admin = false;
  };
  std::vector<Entry> entries_;
};

// The token of an `Authorization: Bearer <token>` header value; nullopt for any other form.
std::optional<std::string_view> bearer_token(std::string_view header);

// `taplab token add USER [--admin] --file FILE`: a new random token (32 bytes from
// /dev/urandom, hex), printed once on stdout; its hash appended to FILE (created if missing).
// Returns the exit code; errors on stderr.
int token_add_command(const std::string& user, bool admin, const std::string& file);

}  // namespace taplab::server
