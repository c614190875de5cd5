// The lexing the readers share (text.hpp).
#include "api/formats/text.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <limits>
#include <map>
#include <set>
#include <string>
#include <utility>

#include "api/formats/text.hpp"

namespace taplab::api::formats::detail {

std::string number(double v) {
  if (std::isnan(v)) return "nan";
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);  // shortest round trip
  return std::string(buf, r.ptr);
}

std::optional<double> to_double(std::string_view t) {
  if (!t.empty() && t.front() == '+') t.remove_prefix(1);
  double v = 0;
  const auto r = std::from_chars(t.data(), t.data() + t.size(), v);
  if (r.ec != std::errc() || r.ptr != t.data() + t.size()) return std::nullopt;
  return v;
}

std::optional<long long> to_integer(std::string_view t) {
  if (!t.empty() && t.front() == '+') t.remove_prefix(1);
  long long v = 0;
  const auto r = std::from_chars(t.data(), t.data() + t.size(), v);
  if (r.ec != std::errc() || r.ptr != t.data() + t.size()) return std::nullopt;
  return v;
}

std::vector<std::string_view> fields(std::string_view s) {
  std::vector<std::string_view> out;
  std::size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && (s[i] == ' ' || s[i] == '\t')) ++i;
    const std::size_t b = i;
    while (i < s.size() && s[i] != ' ' && s[i] != '\t') ++i;
    if (i > b) out.push_back(s.substr(b, i - b));
  }
  return out;
}

std::string lower(std::string_view s) {
  std::string o(s);
  for (char& c : o) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return o;
}

std::string quoted(std::string_view s) {
  std::string shown(s.substr(0, 40));
  if (s.size() > 40) shown += "...";
  return "'" + shown + "'";
}

std::vector<Line> split_lines(std::string_view text) {
  std::vector<Line> out;
  int n = 0;
  std::size_t i = 0;
  while (i <= text.size()) {
    const std::size_t e = text.find('\n', i);
    std::string_view l = text.substr(i, e == std::string_view::npos ? text.npos : e - i);
    if (!l.empty() && l.back() == '\r') l.remove_suffix(1);
    ++n;
    if (!(e == std::string_view::npos && l.empty())) out.push_back({n, l});
    if (e == std::string_view::npos) break;
    i = e + 1;
  }
  return out;
}

bool blank_or_comment(std::string_view l) {
  const std::size_t k = l.find_first_not_of(" \t");
  return k == std::string_view::npos || l[k] == '#';
}

// A finite coordinate, or an InputError naming the line and the field.
double coordinate(std::string_view token, int line, int field, const char* what) {
  const auto v = to_double(token);
  if (!v)
    throw InputError(line, "field " + std::to_string(field) + " (" + what + ") " + quoted(token) +
                               " is not a number");
  if (!std::isfinite(*v))
    throw InputError(line, "field " + std::to_string(field) + " (" + what + ") is not finite");
  return *v;
}

// A grain's size column (a radius, or a diameter, halved), which must be a positive number.
void add_radius(Packing& p, std::string_view token, int line, int field, bool diameter) {
  const char* what = diameter ? "diameter" : "radius";
  const double v = coordinate(token, line, field, what);
  if (!(v > 0)) throw InputError(line, std::string("the ") + what + " must be positive, got " + number(v));
  p.radius.push_back(diameter ? 0.5 * v : v);
}


bool logical(std::string_view t, bool& value) {
  const std::string l = lower(t);
  if (l == "t" || l == "true" || l == "1") return value = true, true;
  if (l == "f" || l == "false" || l == "0") return value = false, true;
  return false;
}

}  // namespace taplab::api::formats::detail
