// Plain rows, XYZ and extended XYZ.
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

// --- plain and XYZ rows ------------------------------------------------------------------------

// `x y z` or `species x y z`; false when the line is not a row at all (an XYZ comment line). In
// an XYZ file (`xyz`: after its count and comment lines) the species may be a number too, as
// LAMMPS's `dump xyz` writes the atom type; in plain rows four numbers are refused (ambiguous).
bool plain_row(std::string_view text, int line, Packing& p, bool throw_if_not, bool xyz) {
  const std::size_t hash = text.find('#');
  if (hash != std::string_view::npos) text = text.substr(0, hash);
  const auto f = fields(text);
  const bool species = f.size() == 4 && (xyz || !to_double(f[0]));
  if (f.size() != 3 && !species) {
    if (!throw_if_not) return false;
    throw InputError(line, "expected `x y z` (three numbers) or `species x y z`, got " +
                               std::to_string(f.size()) + " field" + (f.size() == 1 ? "" : "s") +
                               (text.find(',') != std::string_view::npos
                                    ? " (comma-separated rows need a header row naming x, y and z)"
                                    : ""));
  }
  const std::size_t o = species ? 1 : 0;
  if (!throw_if_not)
    for (std::size_t k = o; k < f.size(); ++k)
      if (!to_double(f[k])) return false;
  const char* names[] = {"x", "y", "z"};
  Vec3 x;
  double* c[] = {&x.x, &x.y, &x.z};
  for (int k = 0; k < 3; ++k) *c[k] = coordinate(f[o + k], line, static_cast<int>(o + k + 1), names[k]);
  // The type column is per grain once any row names a species: a row without one has the empty
  // type (it matches no --frozen-type), whether it comes before the first species or after.
  static const std::string kMixed = "rows without a species have the empty type (other rows name one)";
  const bool mixed = species ? p.type.size() < p.positions.size() : !p.type.empty();
  if (mixed && std::find(p.notes.begin(), p.notes.end(), kMixed) == p.notes.end()) p.notes.push_back(kMixed);
  if (species) {
    p.type.resize(p.positions.size());
    p.type.emplace_back(f[0]);
  } else if (!p.type.empty()) {
    p.type.emplace_back();
  }
  p.positions.push_back(x);
  p.line.push_back(line);
  return true;
}

// --- extended XYZ ------------------------------------------------------------------------------

std::vector<std::pair<std::string, std::string>> header_pairs(std::string_view h, int line) {
  std::vector<std::pair<std::string, std::string>> out;
  std::size_t i = 0;
  while (i < h.size()) {
    while (i < h.size() && (h[i] == ' ' || h[i] == '\t')) ++i;
    if (i >= h.size()) break;
    const std::size_t k0 = i;
    while (i < h.size() && h[i] != '=' && h[i] != ' ' && h[i] != '\t') ++i;
    std::string key = lower(h.substr(k0, i - k0));
    std::string value;
    if (i < h.size() && h[i] == '=') {
      ++i;
      if (i < h.size() && (h[i] == '"' || h[i] == '\'')) {
        const char q = h[i++];
        const std::size_t e = h.find(q, i);
        if (e == std::string_view::npos)
          throw InputError(line, "the value of " + key + "= opens a quote that never closes");
        value = std::string(h.substr(i, e - i));
        i = e + 1;
      } else {
        const std::size_t v0 = i;
        while (i < h.size() && h[i] != ' ' && h[i] != '\t') ++i;
        value = std::string(h.substr(v0, i - v0));
      }
    } else {
      value = "T";  // a bare key is a flag
    }
    out.emplace_back(std::move(key), std::move(value));
  }
  return out;
}

std::vector<Column> properties(std::string_view spec, int line) {
  std::vector<std::string_view> parts;
  std::size_t i = 0;
  for (;;) {
    const std::size_t c = spec.find(':', i);
    parts.push_back(spec.substr(i, c == std::string_view::npos ? spec.npos : c - i));
    if (c == std::string_view::npos) break;
    i = c + 1;
  }
  if (parts.size() % 3 != 0)
    throw InputError(line, "Properties= must be name:type:count triples, got " + quoted(spec));
  std::vector<Column> cols;
  int offset = 0;
  for (std::size_t k = 0; k < parts.size(); k += 3) {
    Column c;
    c.name = lower(parts[k]);
    const std::string type = lower(parts[k + 1]);
    const auto count = to_integer(parts[k + 2]);
    if (c.name.empty() || type.size() != 1 || std::string("sril").find(type[0]) == std::string::npos)
      throw InputError(line, "Properties=: column " + quoted(parts[k]) + " has type " +
                                 quoted(parts[k + 1]) + " (S, R, I or L expected)");
    if (!count || *count < 1 || *count > 1000)
      throw InputError(line, "Properties=: column " + quoted(parts[k]) + " has count " +
                                 quoted(parts[k + 2]));
    c.type = static_cast<char>(std::toupper(type[0]));
    c.count = static_cast<int>(*count);
    c.offset = offset;
    offset += c.count;
    cols.push_back(c);
  }
  return cols;
}

std::vector<double> numbers(std::string_view s, std::size_t want, int line, const char* key) {
  std::vector<double> v;
  for (auto f : fields(s)) {
    const auto d = to_double(f);
    if (!d || !std::isfinite(*d))
      throw InputError(line, std::string(key) + "= holds " + quoted(f) + ", not a number");
    v.push_back(*d);
  }
  if (v.size() != want)
    throw InputError(line, std::string(key) + "= needs " + std::to_string(want) + " numbers, got " +
                               std::to_string(v.size()));
  return v;
}

void read_extxyz_header(std::string_view header, int line, Packing& p, std::vector<Column>& cols,
                        const Column*& pos, const Column*& radius, const Column*& frozen,
                        const Column*& species) {
  std::optional<std::vector<double>> lattice, origin;
  std::optional<std::string> pbc;
  for (const auto& [key, value] : header_pairs(header, line)) {
    if (key == "properties") cols = properties(value, line);
    else if (key == "lattice") lattice = numbers(value, 9, line, "Lattice");
    else if (key == "origin") origin = numbers(value, 3, line, "Origin");
    else if (key == "pbc") pbc = value;
  }
  if (cols.empty())  // extended XYZ without Properties= is species:S:1:pos:R:3
    cols = {{"species", 'S', 1, 0}, {"pos", 'R', 3, 1}};
  for (const auto& c : cols) {
    if (c.name == "pos") pos = &c;
    if (c.name == "radius" || c.name == "radii") radius = &c;
    if (c.name == "frozen") frozen = &c;
    if (c.name == "species" && c.count == 1) species = &c;
  }
  if (!pos) throw InputError(line, "Properties= has no pos column (pos:R:3)");
  if (pos->type != 'R' || pos->count != 3)
    throw InputError(line, "Properties=: pos must be R:3, not " + std::string(1, pos->type) + ":" +
                               std::to_string(pos->count));
  if (radius && (radius->type != 'R' || radius->count != 1))
    throw InputError(line, "Properties=: " + radius->name + " must be R:1");
  if (frozen && !((frozen->type == 'I' || frozen->type == 'L') && frozen->count == 1))
    throw InputError(line, "Properties=: frozen must be I:1 or L:1");
  if (lattice) {
    const auto& a = *lattice;
    const double scale = std::max({std::abs(a[0]), std::abs(a[4]), std::abs(a[8])});
    for (int k : {1, 2, 3, 5, 6, 7})
      if (std::abs(a[k]) > 1e-12 * scale)
        throw InputError(line, "Lattice= is not an axis-aligned box (off-diagonal entries); "
                               "analyze takes an orthorhombic cell: pass --box");
    if (!(a[0] > 0 && a[4] > 0 && a[8] > 0))
      throw InputError(line, "Lattice= has a non-positive diagonal");
    const std::vector<double> o = origin.value_or(std::vector<double>{0, 0, 0});
    p.lattice = Box{o[0], o[0] + a[0], o[1], o[1] + a[4], o[2], o[2] + a[8]};
  }
  if (pbc) {
    const auto f = fields(*pbc);
    bool px = true, py = true, pz = false;
    if (f.size() != 3 || !logical(f[0], px) || !logical(f[1], py) || !logical(f[2], pz))
      throw InputError(line, "pbc=\"" + *pbc + "\" is not three of T/F");
    if (!px || !py)
      throw InputError(line, "pbc=\"" + *pbc + "\": analyze needs x and y periodic (its box is "
                             "periodic in x and y with flat walls in z)");
    if (pz) p.notes.push_back("the file says z is periodic; analyze puts flat walls at z_lo and z_hi");
  }
}

void extxyz_row(std::string_view text, int line, const std::vector<Column>& cols, const Column& pos,
                const Column* radius, const Column* frozen, const Column* species, Packing& p) {
  const auto f = fields(text);
  const int want = cols.back().offset + cols.back().count;
  if (static_cast<int>(f.size()) != want)
    throw InputError(line, "Properties= describes " + std::to_string(want) + " fields, the row has " +
                               std::to_string(f.size()));
  Vec3 x{coordinate(f[pos.offset], line, pos.offset + 1, "pos x"),
         coordinate(f[pos.offset + 1], line, pos.offset + 2, "pos y"),
         coordinate(f[pos.offset + 2], line, pos.offset + 3, "pos z")};
  p.positions.push_back(x);
  p.line.push_back(line);
  if (species) p.type.emplace_back(f[species->offset]);
  if (radius) add_radius(p, f[radius->offset], line, radius->offset + 1, false);
  if (frozen) {
    const std::string_view t = f[frozen->offset];
    bool value = false;
    if (frozen->type == 'L') {
      if (!logical(t, value))
        throw InputError(line, "frozen " + quoted(t) + " is not T or F");
    } else {
      const auto i = to_integer(t);
      if (!i) throw InputError(line, "frozen " + quoted(t) + " is not an integer");
      value = *i != 0;
    }
    p.frozen.push_back(value);
  }
}

}  // namespace taplab::api::formats::detail
