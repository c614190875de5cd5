// The lexing every packing reader shares: numbers read strictly, whitespace fields, the file's
// lines with their numbers, and the row pieces (a coordinate, a radius) checked with the line
// and field they came from. Internal to api/formats/ (and `taplab analyze`'s report).
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "api/formats/packing.hpp"

namespace taplab::api::formats::detail {

using engine::Vec3;

std::string number(double v);  // shortest text that reads back as the same double
std::optional<double> to_double(std::string_view t);        // the whole token, finite
std::optional<long long> to_integer(std::string_view t);    // the whole token
std::vector<std::string_view> fields(std::string_view s);   // split on blanks and tabs
std::string lower(std::string_view s);
std::string quoted(std::string_view s);  // for messages: the start of s, quoted

struct Line {
  int number = 0;  // 1-based
  std::string_view text;
};
std::vector<Line> split_lines(std::string_view text);
bool blank_or_comment(std::string_view l);

// "true"/"false"/"T"/"F"/"1"/"0" (any case) into value; false when t is none of them.
bool logical(std::string_view t, bool& value);

// A coordinate token of a row: InputError naming the line, the field and `what` when it is not a
// finite number.
double coordinate(std::string_view token, int line, int field, const char* what);
// A radius (or, with `diameter`, a diameter halved) appended to p.radius; > 0 and finite.
void add_radius(Packing& p, std::string_view token, int line, int field, bool diameter);

}  // namespace taplab::api::formats::detail
