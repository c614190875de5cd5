// Comma-separated values with a header row.
#include "api/formats/readers.hpp"

#include <algorithm>
#include <charconv>
#include <climits>
#include <cmath>
#include <limits>
#include <map>
#include <set>
#include <string>
#include <utility>

#include "api/formats/text.hpp"

namespace taplab::api::formats::detail {


// --- comma-separated values with a header row ---------------------------------------------------

// A CSV field: surrounding blanks and one pair of double quotes removed.
std::string_view csv_field(std::string_view f) {
  const std::size_t b = f.find_first_not_of(" \t");
  if (b == std::string_view::npos) return {};
  f = f.substr(b, f.find_last_not_of(" \t") - b + 1);
  if (f.size() >= 2 && f.front() == '"' && f.back() == '"') f = f.substr(1, f.size() - 2);
  return f;
}

std::vector<std::string_view> csv_fields(std::string_view l) {
  std::vector<std::string_view> out;
  std::size_t i = 0;
  for (;;) {
    const std::size_t c = l.find(',', i);
    out.push_back(csv_field(l.substr(i, c == std::string_view::npos ? l.npos : c - i)));
    if (c == std::string_view::npos) return out;
    i = c + 1;
  }
}

// A header row of a CSV: commas, and x, y and z among its column names (any case), as analyze's
// own --per-grain file has.
bool is_csv_header(std::string_view l) {
  if (l.find(',') == std::string_view::npos) return false;
  int found = 0;
  for (auto f : csv_fields(l)) {
    const std::string n = lower(f);
    found |= (n == "x") | (n == "y") << 1 | (n == "z") << 2;
  }
  return found == 7;
}

// Columns by name: x, y, z; radius or diameter; type or species; frozen (0/1, true/false, T/F).
// Other columns (an id, an index without a name, analyze's own per-grain results) are skipped and
// named in a note.
void read_csv(const std::vector<Line>& lines, std::size_t k, Packing& p) {
  p.format = "csv";
  const int header_line = lines[k].number;
  const auto names = csv_fields(lines[k].text);
  int cx = -1, cy = -1, cz = -1, csize = -1, ctype = -1, cfrozen = -1;
  bool diameter = false;
  std::vector<std::string> skipped;
  for (int c = 0; c < static_cast<int>(names.size()); ++c) {
    const std::string n = lower(names[static_cast<std::size_t>(c)]);
    int* slot = nullptr;
    if (n == "x") slot = &cx;
    else if (n == "y") slot = &cy;
    else if (n == "z") slot = &cz;
    else if (n == "radius" || n == "diameter") {
      if (csize >= 0) throw InputError(header_line, "the header names both a radius and a diameter column");
      slot = &csize;
      diameter = n == "diameter";
    } else if (n == "type" || n == "species") slot = &ctype;
    else if (n == "frozen") slot = &cfrozen;
    if (!slot) {
      if (n != "id") skipped.push_back(n.empty() ? "(unnamed)" : n);
      continue;
    }
    if (*slot >= 0)
      throw InputError(header_line, "the header names column " + quoted(std::string_view(n)) + " twice");
    *slot = c;
  }
  if (!skipped.empty()) {
    std::string list;
    for (const auto& n : skipped) list += (list.empty() ? "" : ", ") + n;
    p.notes.push_back("CSV columns not used: " + list);
  }
  for (++k; k < lines.size(); ++k) {
    const Line& l = lines[k];
    if (blank_or_comment(l.text)) continue;
    const auto f = csv_fields(l.text);
    if (f.size() != names.size())
      throw InputError(l.number, "the header (line " + std::to_string(header_line) + ") has " +
                                     std::to_string(names.size()) + " columns, the row " +
                                     std::to_string(f.size()));
    const auto at = [&](int c) { return f[static_cast<std::size_t>(c)]; };
    p.positions.push_back({coordinate(at(cx), l.number, cx + 1, "x"),
                           coordinate(at(cy), l.number, cy + 1, "y"),
                           coordinate(at(cz), l.number, cz + 1, "z")});
    p.line.push_back(l.number);
    if (csize >= 0) add_radius(p, at(csize), l.number, csize + 1, diameter);
    if (ctype >= 0) {
      if (at(ctype).empty()) throw InputError(l.number, "field " + std::to_string(ctype + 1) + " (type) is empty");
      p.type.emplace_back(at(ctype));
    }
    if (cfrozen >= 0) {
      bool value = false;
      if (!logical(at(cfrozen), value))
        throw InputError(l.number, "frozen " + quoted(at(cfrozen)) + " is not 0/1, true/false or T/F");
      p.frozen.push_back(value);
    }
  }
  if (p.positions.empty()) throw InputError(header_line, "the CSV has a header but no rows");
}

}  // namespace taplab::api::formats::detail
