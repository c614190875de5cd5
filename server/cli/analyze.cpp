#include "server/cli/analyze.hpp"

#include <algorithm>
#include <climits>
#include <array>
#include <charconv>
#include <cmath>
#include <fstream>
#include <iostream>
#include <iterator>
#include <limits>
#include <map>
#include <numbers>
#include <numeric>
#include <set>
#include <sstream>
#include <tuple>

#include "engine/neighbors.hpp"
#include "engine/scene.hpp"
#include "observables/contacts.hpp"
#include "observables/displacements.hpp"
#include "observables/heterogeneity.hpp"
#include "observables/histogram.hpp"
#include "observables/radial_distribution.hpp"
#include "observables/voronoi.hpp"

namespace taplab::server::analyze {

InputError::InputError(int line, const std::string& message)
    : std::runtime_error(line > 0 ? "line " + std::to_string(line) + ": " + message : message),
      line_(line),
      message_(message) {}

namespace {

using engine::Vec3;
using nlohmann::json;

// Aste and Di Matteo's minimum Voronoi volume of monodisperse spheres, in units of d^3
// (PHYSICS.md §5), for the k-Gamma k reported beside the one from the sample minimum.
constexpr double kAsteVMin = 0.694;

// --- numbers and text --------------------------------------------------------------------------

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

struct Line {
  int number;
  std::string_view text;
};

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

// --- plain and XYZ rows ------------------------------------------------------------------------

// `x y z` or `species x y z`; false when the line is not a row at all (an XYZ comment line). In
// an XYZ file (`xyz`: after its count and comment lines) the species may be a number too, as
// LAMMPS's `dump xyz` writes the atom type; in plain rows four numbers are refused (ambiguous).
bool plain_row(std::string_view text, int line, Packing& p, bool throw_if_not, bool xyz = false) {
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
  p.positions.push_back(x);
  p.line.push_back(line);
  if (species) p.type.emplace_back(f[0]);
  return true;
}

// --- extended XYZ ------------------------------------------------------------------------------

struct Column {
  std::string name;
  char type = 'R';  // S R I L
  int count = 1;
  int offset = 0;   // first field of the column in a row
};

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

bool logical(std::string_view t, bool& value) {
  const std::string l = lower(t);
  if (l == "t" || l == "true" || l == "1") return value = true, true;
  if (l == "f" || l == "false" || l == "0") return value = false, true;
  return false;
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

// --- LAMMPS text dumps -------------------------------------------------------------------------

bool starts_with_item(std::string_view l) {
  const std::size_t k = l.find_first_not_of(" \t");
  return k != std::string_view::npos && l.substr(k, 5) == "ITEM:";
}

// The text after "ITEM:", trimmed.
std::string_view item_of(std::string_view l) {
  l.remove_prefix(l.find("ITEM:") + 5);
  const std::size_t b = l.find_first_not_of(" \t");
  if (b == std::string_view::npos) return {};
  l.remove_prefix(b);
  return l.substr(0, l.find_last_not_of(" \t") + 1);
}

// One frame of a LAMMPS text dump (dump atom or custom; the LAMMPS manual, `dump` command): the
// items TIMESTEP, NUMBER OF ATOMS, BOX BOUNDS (orthogonal, x and y periodic: pp pp) and ATOMS with
// x y z, xu yu zu (unwrapped) or xs ys zs / xsu ysu zsu (scaled by the box), and radius or
// diameter when written; other items and columns are skipped.
// Where each frame of a dump starts: its ITEM: TIMESTEP line.
std::vector<std::size_t> frame_starts(const std::vector<Line>& lines, std::size_t k) {
  std::vector<std::size_t> starts;
  for (std::size_t i = k; i < lines.size(); ++i)
    if (starts_with_item(lines[i].text) && item_of(lines[i].text) == "TIMESTEP") starts.push_back(i);
  return starts;
}

// A --timestep value: a whole number, or nullopt for "last"; anything else is invalid_argument.
std::optional<long long> chosen_frame(std::string_view want) {
  if (want == "last") return std::nullopt;
  const auto n = to_integer(want);
  if (!n) throw std::invalid_argument("--timestep needs a whole number or 'last', got '" + std::string(want) + "'");
  return n;
}

// One frame from lines[k] on; with `chosen` (one frame of several) the next TIMESTEP item ends
// it, otherwise a second frame is an error.
void read_dump_frame(const std::vector<Line>& lines, std::size_t k, Packing& p, bool chosen);

void read_lammps_dump(const std::vector<Line>& lines, std::size_t k, Packing& p,
                      std::string_view want) {
  // A chosen frame of several: its TIMESTEP item is where the reading starts, the next one ends it.
  const bool chosen = !want.empty();
  if (chosen) {
    const std::optional<long long> step = chosen_frame(want);
    std::optional<std::size_t> start;
    std::string seen;
    for (const std::size_t i : frame_starts(lines, k)) {
      if (i + 1 >= lines.size()) continue;  // reported when that frame is read
      const auto f = fields(lines[i + 1].text);
      const auto t = f.size() == 1 ? to_integer(f[0]) : std::nullopt;
      if (!t) continue;  // reported when that frame is read
      if (!step || *t == *step) start = i;
      if (seen.size() < 200) seen += (seen.empty() ? "" : ", ") + std::to_string(*t);
    }
    if (!start)
      throw InputError(0, "no frame at timestep " + std::string(want) + " (the dump has " +
                              (seen.empty() ? std::string("none") : seen) + ")");
    k = *start;
  }
  read_dump_frame(lines, k, p, chosen);
}

void read_dump_frame(const std::vector<Line>& lines, std::size_t k, Packing& p, bool chosen) {
  p.format = "lammps-dump";
  std::optional<long long> count;
  std::optional<long long> timestep;
  int count_line = 0;
  auto next_value_line = [&](std::size_t& i, const char* item) -> const Line& {
    ++i;
    if (i >= lines.size() || starts_with_item(lines[i].text))
      throw InputError(i < lines.size() ? lines[i].number : lines.back().number,
                       std::string("ITEM: ") + item + " has no value line");
    return lines[i];
  };
  for (; k < lines.size(); ++k) {
    const Line& l = lines[k];
    if (blank_or_comment(l.text)) continue;
    if (!starts_with_item(l.text))
      throw InputError(l.number, !p.positions.empty()
                                     ? "more rows than the NUMBER OF ATOMS, " + std::to_string(p.positions.size())
                                     : "expected an ITEM: line of a LAMMPS dump, got " + quoted(l.text));
    const std::string_view item = item_of(l.text);
    if (item == "TIMESTEP") {
      if (timestep && chosen) break;  // the chosen frame ends here
      if (timestep)
        throw InputError(l.number, "a second frame starts here (the file's frame at timestep " +
                                       std::to_string(*timestep) +
                                       " came first); analyze reads one packing: choose one with "
                                       "--timestep T or --timestep last");
      const Line& v = next_value_line(k, "TIMESTEP");
      const auto f = fields(v.text);
      timestep = f.empty() ? std::nullopt : to_integer(f[0]);
      if (!timestep) throw InputError(v.number, "the TIMESTEP is not an integer: " + quoted(v.text));
    } else if (item == "NUMBER OF ATOMS") {
      const Line& v = next_value_line(k, "NUMBER OF ATOMS");
      const auto f = fields(v.text);
      count = f.size() == 1 ? to_integer(f[0]) : std::nullopt;
      count_line = v.number;
      if (!count || *count < 1 || *count > 100'000'000)
        throw InputError(v.number, "the number of atoms must be between 1 and 10^8, got " + quoted(v.text));
    } else if (item.substr(0, 10) == "BOX BOUNDS") {
      const auto flags = fields(item.substr(10));
      for (auto f : flags)
        if (f == "xy" || f == "xz" || f == "yz")
          throw InputError(l.number, "a triclinic box (" + std::string(item) +
                                         "); analyze takes an orthogonal one: pass --box");
      if (flags.size() == 3 && (flags[0] != "pp" || flags[1] != "pp"))
        throw InputError(l.number, "the box is " + std::string(item.substr(11)) +
                                       ": analyze needs x and y periodic (pp pp) and puts flat walls in z");
      if (flags.size() == 3 && flags[2] == "pp")
        p.notes.push_back("the dump says z is periodic; analyze puts flat walls at z_lo and z_hi");
      double b[6];
      for (int a = 0; a < 3; ++a) {
        const Line& v = next_value_line(k, "BOX BOUNDS");
        const auto f = fields(v.text);
        if (f.size() != 2)
          throw InputError(v.number, "BOX BOUNDS: expected `lo hi`, got " + std::to_string(f.size()) + " fields");
        b[2 * a] = coordinate(f[0], v.number, 1, "lo");
        b[2 * a + 1] = coordinate(f[1], v.number, 2, "hi");
      }
      p.lattice = Box{b[0], b[1], b[2], b[3], b[4], b[5]};
    } else if (item.substr(0, 5) == "ATOMS") {
      if (!count) throw InputError(l.number, "ITEM: ATOMS before ITEM: NUMBER OF ATOMS");
      const auto names = fields(item.substr(5));
      int cx = -1, cy = -1, cz = -1, cr = -1;
      bool scaled = false, diameter = false;
      static constexpr std::array<std::array<const char*, 3>, 4> kSets{
          {{"x", "y", "z"}, {"xu", "yu", "zu"}, {"xs", "ys", "zs"}, {"xsu", "ysu", "zsu"}}};
      for (const auto& set : kSets) {
        int c[3] = {-1, -1, -1};
        for (std::size_t i = 0; i < names.size(); ++i)
          for (int a = 0; a < 3; ++a)
            if (names[i] == set[a]) c[a] = static_cast<int>(i);
        if (c[0] >= 0 && c[1] >= 0 && c[2] >= 0) {
          cx = c[0], cy = c[1], cz = c[2];
          scaled = set[0][1] == 's';  // xs, xsu
          break;
        }
      }
      if (cx < 0)
        throw InputError(l.number, "ITEM: ATOMS has no x y z columns (nor xu yu zu, xs ys zs, xsu ysu zsu)");
      if (scaled && !p.lattice) throw InputError(l.number, "scaled coordinates without ITEM: BOX BOUNDS");
      int ct = -1, cid = -1, cim[3] = {-1, -1, -1};
      for (std::size_t i = 0; i < names.size(); ++i) {
        if (names[i] == "type") ct = static_cast<int>(i);
        if (names[i] == "id") cid = static_cast<int>(i);
        for (int a = 0; a < 3; ++a)
          if (names[i] == std::array<const char*, 3>{"ix", "iy", "iz"}[a]) cim[a] = static_cast<int>(i);
        if (names[i] == "radius") cr = static_cast<int>(i), diameter = false;
        else if (names[i] == "diameter" && cr < 0) cr = static_cast<int>(i), diameter = true;
      }
      const Box box = p.lattice.value_or(Box{});
      for (long long row = 0; row < *count; ++row) {
        ++k;
        while (k < lines.size() && blank_or_comment(lines[k].text)) ++k;
        if (k >= lines.size() || starts_with_item(lines[k].text))
          throw InputError(count_line, "the number of atoms is " + std::to_string(*count) + " but " +
                                           std::to_string(row) + " row" + (row == 1 ? " follows" : "s follow"));
        const Line& r = lines[k];
        const auto f = fields(r.text);
        if (f.size() != names.size())
          throw InputError(r.number, "ITEM: ATOMS names " + std::to_string(names.size()) +
                                         " columns, the row has " + std::to_string(f.size()));
        Vec3 x{coordinate(f[cx], r.number, cx + 1, "x"), coordinate(f[cy], r.number, cy + 1, "y"),
               coordinate(f[cz], r.number, cz + 1, "z")};
        if (scaled)
          x = {box.x_lo + x.x * (box.x_hi - box.x_lo), box.y_lo + x.y * (box.y_hi - box.y_lo),
               box.z_lo + x.z * (box.z_hi - box.z_lo)};
        p.positions.push_back(x);
        p.line.push_back(r.number);
        if (ct >= 0) p.type.emplace_back(f[ct]);
        if (cr >= 0) add_radius(p, f[cr], r.number, cr + 1, diameter);
        if (cid >= 0) {
          const auto id = to_integer(f[cid]);
          if (!id) throw InputError(r.number, "field " + std::to_string(cid + 1) + " (id) " + quoted(f[cid]) + " is not an integer");
          p.id.push_back(*id);
        }
        if (cim[0] >= 0 && cim[1] >= 0 && cim[2] >= 0) {
          std::array<int, 3> im{};
          for (int a = 0; a < 3; ++a) {
            const auto v = to_integer(f[cim[a]]);
            if (!v || *v < INT_MIN || *v > INT_MAX)
              throw InputError(r.number, "field " + std::to_string(cim[a] + 1) + " (image flag) " +
                                             quoted(f[cim[a]]) + " is not an integer");
            im[a] = static_cast<int>(*v);
          }
          p.image.push_back(im);
        }
      }
    } else {
      // Another item (UNITS, TIME, ...): its value lines are skipped.
      while (k + 1 < lines.size() && !starts_with_item(lines[k + 1].text)) ++k;
    }
  }
  if (p.positions.empty()) throw InputError(0, "the dump holds no ITEM: ATOMS section");
  p.timestep = timestep;
  if (timestep) p.notes.push_back("LAMMPS dump, the frame at timestep " + std::to_string(*timestep));
}

// --- LAMMPS data files -------------------------------------------------------------------------

// "N atoms" (the header line a data file cannot do without).
std::optional<long long> atoms_count(std::string_view l) {
  const std::size_t hash = l.find('#');
  const auto f = fields(l.substr(0, hash));
  if (f.size() == 2 && f[1] == "atoms") return to_integer(f[0]);
  return std::nullopt;
}

// Whether `lines` read as a LAMMPS data file: a first line of free text, then a header with
// "N atoms" before the first section.
bool is_lammps_data(const std::vector<Line>& lines) {
  if (lines.empty()) return false;
  // An XYZ file's first line is its count (and its comment line may well say "N atoms").
  const auto first = fields(lines[0].text);
  if (first.size() == 1 && to_integer(first[0])) return false;
  for (std::size_t k = 1; k < lines.size() && k < 64; ++k) {
    if (atoms_count(lines[k].text)) return true;
    const auto f = fields(lines[k].text);
    if (!f.empty() && !to_double(f[0]) && f[0].front() != '#') return false;  // a section: too late
  }
  return false;
}

// A data file as `write_data` writes it (the LAMMPS manual, `read_data`): the header's atom
// count and xlo xhi / ylo yhi / zlo zhi (an orthogonal box; tilt factors refused), then the
// Atoms section, whose columns follow its atom style (`Atoms # sphere`; without the comment,
// 5 or 8 columns are read as atomic). Other sections are skipped.
void read_lammps_data(const std::vector<Line>& lines, Packing& p) {
  p.format = "lammps-data";
  std::optional<long long> count;
  int count_line = 0;
  double b[6];
  bool bounds[3] = {false, false, false};
  std::size_t k = 1;
  for (; k < lines.size(); ++k) {
    const Line& l = lines[k];
    if (blank_or_comment(l.text)) continue;
    const auto f = fields(l.text.substr(0, l.text.find('#')));
    if (f.empty()) continue;
    if (!to_double(f[0])) break;  // the first section
    if (const auto n = atoms_count(l.text)) {
      count = n;
      count_line = l.number;
    } else if (f.size() == 4) {
      for (int a = 0; a < 3; ++a) {
        const std::string lo = std::string(1, "xyz"[a]) + "lo", hi = std::string(1, "xyz"[a]) + "hi";
        if (f[2] == lo && f[3] == hi) {
          b[2 * a] = coordinate(f[0], l.number, 1, lo.c_str());
          b[2 * a + 1] = coordinate(f[1], l.number, 2, hi.c_str());
          bounds[a] = true;
        }
      }
    } else if (f.size() == 6 && f[3] == "xy" && f[4] == "xz" && f[5] == "yz") {
      for (int t = 0; t < 3; ++t)
        if (coordinate(f[t], l.number, t + 1, "tilt") != 0)
          throw InputError(l.number, "a triclinic box (tilt factors); analyze takes an orthogonal one: pass --box");
    }
  }
  if (!count || *count < 1 || *count > 100'000'000)
    throw InputError(count_line, "the header's atom count must be between 1 and 10^8");
  if (bounds[0] && bounds[1] && bounds[2]) p.lattice = Box{b[0], b[1], b[2], b[3], b[4], b[5]};
  p.notes.push_back("LAMMPS data file: x and y taken as periodic, flat walls at the box's z bounds");
  bool atoms = false;
  while (k < lines.size()) {
    const Line& head = lines[k];
    const std::size_t hash = head.text.find('#');
    const auto name = fields(head.text.substr(0, hash));
    std::string section;
    for (auto w : name) section += (section.empty() ? "" : " ") + std::string(w);
    ++k;
    // The section's rows: every following line that starts with a number.
    std::vector<const Line*> rows;
    for (; k < lines.size(); ++k) {
      if (blank_or_comment(lines[k].text)) continue;
      const auto f = fields(lines[k].text);
      if (!to_double(f[0])) break;
      rows.push_back(&lines[k]);
    }
    if (section != "Atoms") continue;
    if (atoms) throw InputError(head.number, "a second Atoms section");
    atoms = true;
    std::string style;
    if (hash != std::string_view::npos) {
      const auto f = fields(head.text.substr(hash + 1));
      if (!f.empty()) style = std::string(f[0]);
    }
    // Columns before x y z, and the diameter's, per atom style.
    int x0 = -1, width = 0, diameter = -1, type = 1;
    if (style == "atomic" || style == "hybrid") x0 = 2, width = 5;
    else if (style == "sphere") x0 = 4, width = 7, diameter = 2;
    else if (style == "charge") x0 = 3, width = 6;
    else if (style == "bond" || style == "angle" || style == "molecular") x0 = 3, width = 6, type = 2;
    else if (style == "full") x0 = 4, width = 7, type = 2;
    else if (style == "ellipsoid") x0 = 4, width = 7;
    else if (style.empty()) {
      const std::size_t nf = rows.empty() ? 0 : fields(rows[0]->text.substr(0, rows[0]->text.find('#'))).size();
      if (nf != 5 && nf != 8)
        throw InputError(head.number, "the Atoms section names no atom style and its rows have " +
                                          std::to_string(nf) +
                                          " columns: write it as `Atoms # sphere` (or atomic, charge, "
                                          "bond, molecular, full)");
      x0 = 2, width = 5;
    } else {
      throw InputError(head.number, "atom style '" + style +
                                        "': analyze reads atomic, sphere, charge, bond, angle, "
                                        "molecular, full, ellipsoid and hybrid (x y z after id type)");
    }
    if (static_cast<long long>(rows.size()) != *count)
      throw InputError(head.number, "the header says " + std::to_string(*count) + " atoms, the Atoms section has " +
                                        std::to_string(rows.size()) + " row" + (rows.size() == 1 ? "" : "s"));
    for (const Line* r : rows) {
      const auto f = fields(r->text.substr(0, r->text.find('#')));
      if (static_cast<int>(f.size()) != width && static_cast<int>(f.size()) != width + 3)
        throw InputError(r->number, "atom style " + (style.empty() ? std::string("atomic") : style) + " has " +
                                        std::to_string(width) + " columns (+3 image flags), the row has " +
                                        std::to_string(f.size()));
      p.positions.push_back({coordinate(f[x0], r->number, x0 + 1, "x"),
                             coordinate(f[x0 + 1], r->number, x0 + 2, "y"),
                             coordinate(f[x0 + 2], r->number, x0 + 3, "z")});
      p.line.push_back(r->number);
      p.type.emplace_back(f[type]);
      if (diameter >= 0) add_radius(p, f[diameter], r->number, diameter + 1, true);
    }
  }
  if (!atoms) throw InputError(0, "the data file has no Atoms section");
}

// --- the packing's geometry --------------------------------------------------------------------

double wrap(double v, double lo, double period) {
  double w = v - lo;
  w -= period * std::floor(w / period);
  if (w >= period) w = 0;  // -tiny wraps to period in floating point
  return w;
}

std::string grain(const Packing& p, std::size_t i) {
  return "grain " + std::to_string(i) + " (line " + std::to_string(p.line[i]) + ")";
}

json histogram_json(const observables::Histogram& h) {
  return {{"edges", h.edges}, {"counts", h.counts}, {"density", h.density}, {"samples", h.samples}};
}

struct Moments {
  double mean = NAN, sigma = NAN, min = NAN, max = NAN;
};
Moments moments(const std::vector<double>& v) {
  Moments m;
  if (v.empty()) return m;
  double s = 0;
  for (double x : v) s += x;
  m.mean = s / v.size();
  double ss = 0;
  for (double x : v) ss += (x - m.mean) * (x - m.mean);
  m.sigma = v.size() > 1 ? std::sqrt(ss / (v.size() - 1)) : NAN;
  m.min = *std::min_element(v.begin(), v.end());
  m.max = *std::max_element(v.begin(), v.end());
  return m;
}

// Coincident generators always; with a known diameter also pairs closer than d/2, which no
// packing at rest has (DEM overlaps are ~1e-3 d). `pos` is wrapped into [0, lx) x [0, ly).
void check_separations(const Packing& p, const std::vector<Vec3>& pos, double lx, double ly,
                       double coincident, std::optional<double> too_close, double diameter) {
  const double reach = std::max(coincident, too_close.value_or(0.0));
  if (pos.size() < 2 || !(reach > 0)) return;
  const double height = [&] {
    double lo = pos[0].z, hi = pos[0].z;
    for (const auto& x : pos) lo = std::min(lo, x.z), hi = std::max(hi, x.z);
    return std::max(hi - lo, reach);
  }();
  const double spacing = std::cbrt(lx * ly * height / pos.size());
  engine::CellGrid grid;
  grid.build(pos, lx, ly, std::max(reach, std::min({spacing, lx, ly})));
  const double reach2 = reach * reach;
  for (std::size_t i = 0; i < pos.size(); ++i) {
    grid.for_each_near(pos[i], reach, [&](int j, int kx, int ky) {
      if (static_cast<std::size_t>(j) <= i) return;
      const Vec3 d{pos[j].x + kx * lx - pos[i].x, pos[j].y + ky * ly - pos[i].y,
                   pos[j].z - pos[i].z};
      const double r2 = engine::norm2(d);
      if (r2 >= reach2) return;
      const double r = std::sqrt(r2);
      // Close only through the periodicity: say so, the file's own coordinates are far apart.
      const double raw = engine::norm(p.positions[j] - p.positions[i]);
      const bool image = std::abs(raw - r) > 1e-9 * (raw + r);
      if (r < coincident)
        throw InputError(p.line[j], "grain " + std::to_string(j) + " coincides with " + grain(p, i) +
                                        (image ? " (x and y periodic)" : "") + ", distance " +
                                        number(r) + ": two Voronoi generators cannot share a point");
      if (too_close && r < *too_close)
        throw InputError(p.line[j], "grain " + std::to_string(j) + " and " + grain(p, i) + " are " + number(r) +
                                        " apart, less than d/2 = " + number(0.5 * diameter) +
                                        ": overlapping grains (check --diameter and the units)");
    });
  }
}

// The diameter: --diameter, else a radius column (one radius: the observables are for
// monodisperse packs), else the scene's d.
struct Diameter {
  double value = engine::GrainsSpec{}.diameter;
  std::string source = "default (the scene's d; pass --diameter)";
  bool known = false;
};
Diameter diameter_of(const Packing& packing, const Options& options) {
  Diameter d;
  d.known = options.diameter || !packing.radius.empty();
  if (options.diameter) {
    d.value = *options.diameter;
    d.source = "--diameter";
    if (!(d.value > 0 && std::isfinite(d.value))) throw InputError(0, "--diameter must be positive");
  } else if (!packing.radius.empty()) {
    const double r0 = packing.radius[0];
    for (std::size_t i = 1; i < packing.radius.size(); ++i)
      if (std::abs(packing.radius[i] - r0) > 1e-9 * r0)
        throw InputError(packing.line[i], "grain " + std::to_string(i) + " has radius " +
                                              number(packing.radius[i]) + ", " + grain(packing, 0) +
                                              " has " + number(r0) +
                                              ": the observables take one diameter (monodisperse "
                                              "packs); pass --diameter to choose it");
    d.value = 2 * r0;
    d.source = "radius column";
  }
  return d;
}

// Per grain, frozen or not: the file's frozen column, and the grains of the --frozen-type
// species/types. Empty when neither says anything.
std::vector<bool> frozen_of(const Packing& packing, const Options& options) {
  const std::size_t n = packing.positions.size();
  std::vector<bool> frozen = packing.frozen;
  if (!options.frozen_types.empty()) {
    if (packing.type.size() != n)
      throw InputError(0, "--frozen-type: the file has no species or type column to match");
    if (frozen.empty()) frozen.assign(n, false);
    std::size_t matched = 0;
    for (std::size_t i = 0; i < n; ++i)
      if (std::find(options.frozen_types.begin(), options.frozen_types.end(), packing.type[i]) !=
          options.frozen_types.end()) {
        frozen[i] = true;
        ++matched;
      }
    if (matched == 0) throw InputError(0, "--frozen-type: no grain has any of the types given");
  }
  return frozen;
}

}  // namespace

// --- reading -----------------------------------------------------------------------------------

Packing read_packing(std::string_view text, std::string_view timestep) {
  Packing p;
  if (text.substr(0, 3) == "\xef\xbb\xbf") text.remove_prefix(3);  // a UTF-8 byte-order mark
  const std::vector<Line> lines = split_lines(text);
  std::size_t k = 0;
  while (k < lines.size() && blank_or_comment(lines[k].text)) ++k;
  if (k == lines.size()) throw InputError(0, "the file holds no grains");
  if (starts_with_item(lines[k].text)) {
    read_lammps_dump(lines, k, p, timestep);
    return p;
  }
  if (!timestep.empty() && !is_lammps_data(lines)) {
    // A frame of an XYZ trajectory, by its index from 0, or the last.
    const std::optional<long long> index = chosen_frame(timestep);
    std::vector<Packing> frames = read_frames(text);
    if (index && (*index < 0 || *index >= static_cast<long long>(frames.size())))
      throw InputError(0, "no frame " + std::to_string(*index) + ": the file has " + std::to_string(frames.size()) +
                              " XYZ frame" + (frames.size() == 1 ? "" : "s") + ", numbered from 0");
    Packing chosen = std::move(frames[index ? static_cast<std::size_t>(*index) : frames.size() - 1]);
    chosen.notes.push_back("XYZ frame " + std::to_string(*chosen.timestep) + " of " + std::to_string(frames.size()));
    return chosen;
  }
  if (!timestep.empty())
    throw InputError(0, "--timestep chooses a frame of a LAMMPS dump or an XYZ trajectory; this file is a data file");
  if (is_lammps_data(lines)) {
    read_lammps_data(lines, p);
    return p;
  }
  if (is_csv_header(lines[k].text)) {
    read_csv(lines, k, p);
    return p;
  }

  const auto first = fields(lines[k].text);
  std::optional<long long> count;
  if (first.size() == 1) count = to_integer(first[0]);
  if (!count) {  // plain rows from here
    p.format = "plain";
    for (; k < lines.size(); ++k)
      if (!blank_or_comment(lines[k].text)) plain_row(lines[k].text, lines[k].number, p, true);
    return p;
  }
  const int count_line = lines[k].number;
  if (*count < 1 || *count > 100'000'000)
    throw InputError(count_line, "the grain count must be between 1 and 10^8, got " +
                                     std::to_string(*count));
  ++k;
  // The line after the count: an extended XYZ header, an XYZ comment, or already a row.
  std::vector<Column> cols;
  const Column *pos = nullptr, *radius = nullptr, *frozen = nullptr, *species = nullptr;
  bool extended = false;
  if (k < lines.size()) {
    const std::string l = lower(lines[k].text);
    if (l.find("properties=") != std::string::npos || l.find("lattice=") != std::string::npos) {
      extended = true;
      p.format = "extxyz";
      read_extxyz_header(lines[k].text, lines[k].number, p, cols, pos, radius, frozen, species);
      ++k;
    } else if (!blank_or_comment(lines[k].text) &&
               plain_row(lines[k].text, lines[k].number, p, false)) {
      p.format = "plain";
      ++k;
    } else {
      p.format = "xyz";
      ++k;  // the comment line
    }
  }
  for (; k < lines.size(); ++k) {
    const Line& l = lines[k];
    if (blank_or_comment(l.text)) continue;
    if (static_cast<long long>(p.positions.size()) == *count) {
      const auto f = fields(l.text);
      if (f.size() == 1 && to_integer(f[0]))
        throw InputError(l.number, "a second frame starts here; analyze reads one packing "
                                   "(keep one frame of the file)");
      throw InputError(l.number, "more rows than the count " + std::to_string(*count) +
                                     " on line " + std::to_string(count_line));
    }
    if (extended) extxyz_row(l.text, l.number, cols, *pos, radius, frozen, species, p);
    else plain_row(l.text, l.number, p, true, p.format == "xyz");
  }
  if (static_cast<long long>(p.positions.size()) != *count)
    throw InputError(count_line, "the count says " + std::to_string(*count) + " grains but " +
                                     std::to_string(p.positions.size()) + " row" +
                                     (p.positions.size() == 1 ? " follows" : "s follow"));
  return p;
}

std::vector<Packing> read_frames(std::string_view text) {
  if (text.substr(0, 3) == "\xef\xbb\xbf") text.remove_prefix(3);
  const std::vector<Line> lines = split_lines(text);
  std::size_t k = 0;
  while (k < lines.size() && blank_or_comment(lines[k].text)) ++k;
  if (k == lines.size()) throw InputError(0, "the file holds no grains");
  if (!starts_with_item(lines[k].text)) {
    // XYZ or extended XYZ frames (a trajectory as ASE or OVITO write it): a count line, a
    // comment or header line and that many rows, again and again. Each frame is read as
    // read_packing reads one file; its lines keep their numbers in the whole file.
    std::vector<Packing> frames;
    for (std::size_t i = k; i < lines.size();) {
      if (lines[i].text.find_first_not_of(" \t") == std::string_view::npos) {  // blank between frames
        ++i;
        continue;
      }
      const auto f = fields(lines[i].text);
      const long long count = f.size() == 1 ? to_integer(f[0]).value_or(0) : 0;
      const std::string which = "frame " + std::to_string(frames.size());
      if (count < 1 || count > 100'000'000)
        throw InputError(lines[i].number,
                         frames.empty() ? "--timestep all reads the frames of a LAMMPS text dump or an (extended) "
                                          "XYZ file, each frame opening with its grain count; this file is neither"
                                        : "expected the grain count that opens " + which + ", got " + quoted(lines[i].text));
      const std::size_t last = i + 1 + static_cast<std::size_t>(count);
      if (last >= lines.size())
        throw InputError(lines[i].number, which + ": the count says " + std::to_string(count) + " grains but " +
                                              std::to_string(lines.size() - std::min(lines.size(), i + 2)) +
                                              " lines follow");
      const char* b = lines[i].text.data();
      const std::string_view frame(b, static_cast<std::size_t>(lines[last].text.data() + lines[last].text.size() - b));
      const int offset = lines[i].number - 1;
      Packing p;
      try {
        p = read_packing(frame);
      } catch (const InputError& e) {
        throw InputError(e.line() > 0 ? e.line() + offset : lines[i].number, which + ": " + e.message());
      }
      for (int& l : p.line) l += offset;
      p.timestep = static_cast<long long>(frames.size());
      frames.push_back(std::move(p));
      i = last + 1;
    }
    frames.front().notes.push_back("XYZ frames, numbered from 0 (the file has no timesteps): " +
                                   std::to_string(frames.size()) + " frames");
    return frames;
  }
  const std::vector<std::size_t> starts = frame_starts(lines, k);
  if (starts.empty()) throw InputError(lines[k].number, "the dump has no ITEM: TIMESTEP");
  if (starts.front() != k)
    throw InputError(lines[k].number, "expected ITEM: TIMESTEP first, got " + quoted(lines[k].text));
  std::vector<Packing> frames(starts.size());
  for (std::size_t f = 0; f < starts.size(); ++f) read_dump_frame(lines, starts[f], frames[f], true);
  return frames;
}

// --- the observables ---------------------------------------------------------------------------

const std::vector<ObservableInfo>& known_observables() {
  static const std::vector<ObservableInfo> kObservables = {
      {"voronoi", "Voronoi volumes: mean, sigma, k-Gamma k, v_min, P(v), sigma P(v) collapse"},
      {"gr", "radial distribution function g(r) of the bulk grains"},
      {"forces", "normal contact forces: P(f/<f>), compression C_i, coordination"},
      {"displacements", "between the frames of a dump (--timestep all): P(dz), P(dh), alpha_2, cos alpha, MSD"},
      {"heterogeneity", "between the frames of a dump (--timestep all): xi_p, do the fastest grains cluster"},
  };
  return kObservables;
}

std::vector<std::string> parse_observables(std::string_view list) {
  std::string known;
  for (const auto& o : known_observables()) known += (known.empty() ? "" : ", ") + std::string(o.name);
  std::vector<bool> asked(known_observables().size(), false);
  std::size_t i = 0;
  for (;;) {
    const std::size_t c = list.find(',', i);
    std::string name = lower(list.substr(i, c == std::string_view::npos ? list.npos : c - i));
    name.erase(0, name.find_first_not_of(' '));
    name.erase(name.find_last_not_of(' ') + 1);
    const auto& reg = known_observables();
    const auto it = std::find_if(reg.begin(), reg.end(), [&](const ObservableInfo& o) { return name == o.name; });
    if (it == reg.end())
      throw std::invalid_argument(name.empty() ? "--observe: an empty name (known: " + known + ")"
                                               : "--observe: unknown observable '" + name +
                                                     "' (known: " + known + ")");
    asked[it - reg.begin()] = true;
    if (c == std::string_view::npos) break;
    i = c + 1;
  }
  std::vector<std::string> out;
  for (std::size_t k = 0; k < asked.size(); ++k)
    if (asked[k]) out.push_back(known_observables()[k].name);
  return out;
}

Result analyze(const Packing& packing, const Options& options) {
  const std::size_t n = packing.positions.size();
  if (n == 0) throw InputError(0, "the file holds no grains");
  const auto wants = [&](const char* name) {
    return std::find(options.observe.begin(), options.observe.end(), name) != options.observe.end();
  };
  if (options.observe.empty()) throw InputError(0, "nothing to observe");
  for (const char* between : {"displacements", "heterogeneity"})
    if (wants(between))
      throw InputError(0, std::string(between) + " are between frames: give a LAMMPS dump of several frames "
                          "with --timestep all");
  std::vector<std::string> notes = packing.notes;

  const Diameter dia = diameter_of(packing, options);
  const double d = dia.value;
  const std::string d_source = dia.source;
  const bool d_known = dia.known;
  if (!d_known) notes.push_back("no diameter given: d = " + number(d) + " assumed (--diameter D)");

  // The box.
  if (!options.box && !packing.lattice)
    throw InputError(0, "no box: " + std::string(packing.format == "extxyz"        ? "the header has no Lattice=, "
                                                 : packing.format == "lammps-dump" ? "the dump has no ITEM: BOX BOUNDS, "
                                                 : packing.format == "lammps-data" ? "the data file's header has no xlo xhi ylo yhi zlo zhi, "
                                                                                   : "plain files carry none, ") +
                            "pass --box XMIN XMAX YMIN YMAX ZMIN ZMAX");
  Box box = options.box ? *options.box : *packing.lattice;
  std::string z_source;  // where the walls come from, when not from the box
  if (options.walls && options.walls->pack) {
    // As the service places them: at the lowest grain's bottom and a radius above the highest
    // grain's top.
    double lo = packing.positions[0].z, hi = lo;
    for (const Vec3& x : packing.positions) {
      lo = std::min(lo, x.z);
      hi = std::max(hi, x.z);
    }
    box.z_lo = lo - 0.5 * d;
    box.z_hi = hi + d;
    z_source = "--walls pack: the lowest grain's bottom, d above the highest grain's centre";
  } else if (options.walls) {
    box.z_lo = options.walls->z_lo;
    box.z_hi = options.walls->z_hi;
    z_source = "--walls";
  }
  for (auto [lo, hi, axis] : {std::tuple{box.x_lo, box.x_hi, "x"}, std::tuple{box.y_lo, box.y_hi, "y"},
                              std::tuple{box.z_lo, box.z_hi, "z"}})
    if (!(std::isfinite(lo) && std::isfinite(hi) && lo < hi))
      throw InputError(0, std::string("the box is empty in ") + axis + ": [" + number(lo) + ", " +
                              number(hi) + "]");
  // The base: periods lx and ly (a rectangle; a square one is the case lx = ly).
  const double lx = box.x_hi - box.x_lo, ly = box.y_hi - box.y_lo;
  const double shorter = std::min(lx, ly), z_lo = box.z_lo, z_hi = box.z_hi;
  if (!std::isfinite(lx) || !std::isfinite(ly) || !std::isfinite(z_hi - z_lo))
    throw InputError(0, "the box's extents overflow: " + number(lx) + " x " + number(ly) + " x " +
                            number(z_hi - z_lo));

  if (options.slab) {
    const auto [lo, hi] = *options.slab;
    if (!(std::isfinite(lo) && std::isfinite(hi) && lo < hi))
      throw InputError(0, "the slab must have ZLO < ZHI");
    if (lo < z_lo || hi > z_hi)
      throw InputError(0, "the slab [" + number(lo) + ", " + number(hi) + "] is not inside the box [" +
                              number(z_lo) + ", " + number(z_hi) + "] in z");
  }
  if (!(options.bins >= 1)) throw InputError(0, "bins must be at least 1");


  // Frozen grains: the file's frozen column, and the grains of the --frozen-type species/types.
  const std::vector<bool> frozen = frozen_of(packing, options);
  // Mobile grains first, then frozen ones (the layout normal_contacts() expects), x and y wrapped.
  std::vector<std::size_t> order;
  for (std::size_t i = 0; i < n; ++i)
    if (frozen.empty() || !frozen[i]) order.push_back(i);
  const std::size_t n_mobile = order.size();
  for (std::size_t i = 0; i < n; ++i)
    if (!frozen.empty() && frozen[i]) order.push_back(i);
  std::vector<Vec3> all(n);
  std::vector<Vec3> wrapped_in(n);  // input order
  std::size_t wrapped = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3& x = packing.positions[i];
    if (x.z < z_lo || x.z > z_hi)
      throw InputError(packing.line[i], "grain " + std::to_string(i) + " has z = " + number(x.z) +
                                            ", outside the box's walls [" + number(z_lo) + ", " +
                                            number(z_hi) + "]");
    // Unwrapped positions a few periods out are normal (trajectories); 2^20 periods out, the
    // wrapped position has lost 20 bits: most likely a wrong box or column.
    for (auto [v, lo, period, axis] : {std::tuple{x.x, box.x_lo, lx, "x"}, std::tuple{x.y, box.y_lo, ly, "y"}})
      if (std::abs(v - lo) > 0x1p20 * period)
        throw InputError(packing.line[i], "grain " + std::to_string(i) + " has " + axis + " = " + number(v) +
                                              ", more than 2^20 periods (" + number(period) +
                                              ") from the box: check the box and the columns");
    if (x.x < box.x_lo || x.x >= box.x_hi || x.y < box.y_lo || x.y >= box.y_hi) ++wrapped;
    wrapped_in[i] = {wrap(x.x, box.x_lo, lx), wrap(x.y, box.y_lo, ly), x.z};
  }
  for (std::size_t k = 0; k < n; ++k) all[k] = wrapped_in[order[k]];
  if (wrapped)
    notes.push_back(std::to_string(wrapped) + " grain" + (wrapped == 1 ? " lies" : "s lie") +
                    " outside the box in x or y: wrapped into it (x and y are periodic)");

  if (d_known && d > shorter)
    throw InputError(0, "grains of diameter " + number(d) + " overlap their own periodic images: the base is " +
                            number(lx) + " x " + number(ly) + " (check --box, --diameter and the units)");
  // Coincident: closer than 1e-9 of the mean spacing, or of the box's smallest extent when the
  // grains are sparse in it.
  const double spacing = std::cbrt(lx * ly * (z_hi - z_lo) / n);
  const double scale = std::min({spacing, shorter, z_hi - z_lo});
  check_separations(packing, wrapped_in, lx, ly, 1e-9 * scale,
                    d_known ? std::optional<double>(0.5 * d) : std::nullopt, d);

  // The bulk: mobile grains, within the slab when one is given.
  std::vector<int> bulk;  // indices into `all`
  for (std::size_t k = 0; k < n_mobile; ++k)
    if (!options.slab || (all[k].z >= options.slab->first && all[k].z <= options.slab->second))
      bulk.push_back(static_cast<int>(k));
  const std::string bulk_rule =
      std::string(frozen.empty() ? "all grains" : "grains not frozen") +
      (options.slab ? " with " + number(options.slab->first) + " <= z <= " + number(options.slab->second)
                    : "");
  if (!options.slab)
    notes.push_back("statistics over all " + std::string(frozen.empty() ? "" : "mobile ") +
                    "grains: pass --slab ZLO ZHI to keep only the bulk (the paper leaves out 2 d at "
                    "the floor and at the top)");

  Result result;
  json& r = result.report;
  r["input"] = {{"format", packing.format},
                {"grains", n},
                {"mobile", n_mobile},
                {"frozen", n - n_mobile},
                {"radius_column", !packing.radius.empty()}};
  r["box"] = {{"x_lo", box.x_lo}, {"x_hi", box.x_hi}, {"y_lo", box.y_lo}, {"y_hi", box.y_hi},
              {"z_lo", z_lo},     {"z_hi", z_hi},     {"side_x", lx},     {"side_y", ly},
              {"source", options.box                        ? "--box"
                         : packing.format == "lammps-dump" ? "BOX BOUNDS"
                         : packing.format == "lammps-data" ? "the data file's header"
                                                           : "Lattice="},
              {"periodic", "x y"}, {"walls", "z"}};
  if (!z_source.empty()) r["box"]["z_source"] = z_source;
  if (lx == ly) r["box"]["side"] = lx;  // a square base's one period
  r["diameter"] = {{"value", d}, {"source", d_source}};
  r["bulk"] = {{"grains", bulk.size()}, {"rule", bulk_rule}};
  if (options.slab) r["bulk"]["slab"] = {{"z_lo", options.slab->first}, {"z_hi", options.slab->second}};
  r["observe"] = options.observe;

  auto to_input_order = [&](const std::vector<double>& v) {
    std::vector<double> out(n);
    for (std::size_t k = 0; k < n; ++k) out[order[k]] = v[k];
    return out;
  };
  // An observable refusing this packing is a problem with the input, not with the arguments.
  auto guarded = [&](const char* name, auto&& f) {
    try {
      f();
    } catch (const std::invalid_argument& e) {
      // The library's messages may already start with the observable's name.
      std::string what = e.what();
      const std::string prefix = std::string(name) + ": ";
      if (what.rfind(prefix, 0) == 0) what.erase(0, prefix.size());
      throw InputError(0, prefix + what);
    }
  };

  if (wants("voronoi")) guarded("voronoi", [&] {
    observables::VoronoiOptions vo;
    vo.margin_at_least = 1.0 * d;  // the library's floor (1 d), in this packing's length unit
    const auto cells = observables::voronoi_cells(all, lx, ly, z_lo, z_hi, vo);
    std::vector<double> bulk_v;
    for (int k : bulk) bulk_v.push_back(cells.volumes[k]);
    double sum = 0;
    for (double v : cells.volumes) sum += v;
    json j = {{"grains", bulk_v.size()},
              {"generators", n},
              {"sum_of_cells", sum},
              {"box_volume", lx * ly * (z_hi - z_lo)},
              {"tessellation",
               {{"attempts", cells.attempts}, {"margin_xy", cells.margin_xy},
                {"margin_z", cells.margin_z}, {"points", cells.points}}}};
    if (bulk_v.size() >= 2) {
      const auto st = observables::voronoi_stats(bulk_v, options.bins);
      const double v_aste = kAsteVMin * d * d * d;
      j["mean"] = st.mean;
      j["sigma"] = st.sigma;
      j["skewness"] = st.skewness;
      j["v_min"] = st.v_min;
      j["k"] = st.k;
      j["k_moments"] = st.k_moments;
      j["v_min_moments"] = st.v_min_moments;
      j["k_aste"] = {{"v_min", v_aste},
                     {"k", st.sigma > 0 ? (st.mean - v_aste) * (st.mean - v_aste) / (st.sigma * st.sigma)
                                        : NAN}};
      j["free_volume_mean"] = st.mean - std::numbers::pi * d * d * d / 6;
      j["phi"] = std::numbers::pi * d * d * d / 6 / st.mean;  // the bulk's volume fraction
      j["p_v"] = histogram_json(st.p_v);
      j["collapsed"] = histogram_json(st.collapsed);
    } else {
      notes.push_back("voronoi: fewer than 2 bulk grains, no statistics");
    }
    r["voronoi"] = std::move(j);
    result.columns.push_back("voronoi_volume");
    result.values.push_back(to_input_order(cells.volumes));
  });

  if (wants("gr")) guarded("gr", [&] {
    const double r_max = std::min(4.0 * d, 0.5 * shorter);
    const int bins = static_cast<int>(std::clamp(std::lround(r_max / (0.05 * d)), 20L, 2000L));
    const auto g = observables::radial_distribution(all, bulk, lx, ly, z_lo, z_hi, r_max, bins);
    r["gr"] = {{"r", g.r},
               {"g", g.g},
               {"edges", g.edges},
               {"pairs", g.pairs},
               {"r_max", r_max},
               {"bins", bins},
               {"bulk_grains", g.bulk_grains},
               {"partners", g.partners},
               {"density", g.density},
               {"normalisation", "exact sphere-in-slab shells, partners: every grain in the box"}};
  });

  if (wants("forces")) guarded("forces", [&] {
    const double kn = options.stiffness.value_or(engine::ContactSpec{}.normal_stiffness);
    if (!(kn > 0 && std::isfinite(kn))) throw InputError(0, "--stiffness must be positive");
    if (!options.stiffness)
      notes.push_back("forces: k_n = " + number(kn) + " assumed (the scene's; --stiffness KN)");
    if (shorter < 2 * d)
      throw InputError(0, "forces: the base side " + number(shorter) + " is less than 2 diameters (d = " +
                              number(d) + "): a pair could touch through two images");
    const auto contacts = observables::normal_contacts(all, static_cast<int>(n_mobile), lx, ly, d, kn);
    const double lo = options.slab ? options.slab->first : -INFINITY;
    const double hi = options.slab ? options.slab->second : INFINITY;
    const auto fd = observables::forces_in_slab(contacts, lo, hi, options.bins);
    const std::vector<double> c = observables::compression(contacts, n);
    std::vector<double> z(n, 0.0);
    double max_overlap = 0;
    for (const auto& k : contacts) {
      z[k.i] += 1;
      z[k.j] += 1;
      max_overlap = std::max(max_overlap, k.overlap);
    }
    std::vector<double> bulk_c, bulk_z;
    std::size_t rattlers = 0;
    for (int k : bulk) {
      bulk_c.push_back(c[k]);
      bulk_z.push_back(z[k]);
      rattlers += z[k] == 0;
    }
    const Moments mc = moments(bulk_c), mz = moments(bulk_z);
    json j = {{"stiffness", kn},
              {"diameter", d},
              {"contacts", contacts.size()},
              {"max_overlap", max_overlap},
              {"slab", options.slab ? json{{"z_lo", lo}, {"z_hi", hi}} : json("whole box")},
              {"in_slab", fd.contacts},
              {"mean_force", fd.mean_force},
              {"p", histogram_json(fd.p)},
              {"compression",
               {{"grains", bulk_c.size()}, {"mean", mc.mean}, {"sigma", mc.sigma}, {"min", mc.min},
                {"max", mc.max},
                {"histogram", bulk_c.empty() ? json(nullptr)
                                             : histogram_json(observables::histogram(bulk_c, options.bins))}}},
              {"coordination", {{"mean", mz.mean}, {"rattlers", rattlers}}}};
    if (contacts.empty()) notes.push_back("forces: no two grains closer than d = " + number(d));
    r["forces"] = std::move(j);
    result.columns.push_back("compression");
    result.values.push_back(to_input_order(c));
    result.columns.push_back("coordination");
    result.values.push_back(to_input_order(z));
  });

  r["notes"] = notes;
  return result;
}

namespace {

// The per-grain table's rows: `lead`, the grain's id (the file's id column with `file_ids`, else
// its row from 0), x, y, z and the result's columns.
void append_per_grain_rows(std::string& out, const Packing& p, const Result& result, const std::string& lead,
                           bool file_ids) {
  for (std::size_t i = 0; i < p.positions.size(); ++i) {
    const Vec3& x = p.positions[i];
    out += lead + std::to_string(file_ids ? p.id[i] : static_cast<long long>(i)) + ',' + number(x.x) + ',' +
           number(x.y) + ',' + number(x.z);
    for (const auto& v : result.values) out += ',' + number(v[i]);
    out += '\n';
  }
}

}  // namespace

json analyze_series(const std::vector<Packing>& frames, const Options& options, std::ostream* per_grain) {
  if (frames.empty()) throw InputError(0, "the dump holds no frames");
  const auto asked = [&](const char* name) {
    return std::find(options.observe.begin(), options.observe.end(), name) != options.observe.end();
  };
  const bool displacements = asked("displacements"), heterogeneity = asked("heterogeneity");
  Options per_frame = options;
  std::erase_if(per_frame.observe, [](const std::string& o) { return o == "displacements" || o == "heterogeneity"; });
  const auto frame_name = [&](std::size_t f) {
    return (frames[f].format == "lammps-dump" ? "the frame at timestep " : "frame ") +
           std::to_string(frames[f].timestep.value_or(static_cast<long long>(f)));
  };
  json out;
  out["input"] = {{"format", frames.front().format}, {"frames", frames.size()}};
  json& reports = out["frames"] = json::array();
  std::vector<std::string> columns;  // of the per-grain table, from the first frame
  for (std::size_t f = 0; f < frames.size(); ++f) {
    json rep;
    Result result;
    if (!per_frame.observe.empty()) {
      try {
        result = analyze(frames[f], per_frame);
      } catch (const InputError& e) {
        throw InputError(e.line(), frame_name(f) + ": " + e.message());
      }
      rep = std::move(result.report);
    }
    if (per_grain) {
      const Packing& p = frames[f];
      if (f == 0) {
        columns = {"frame", "timestep", "id", "x", "y", "z"};
        columns.insert(columns.end(), result.columns.begin(), result.columns.end());
        std::string header;
        for (const std::string& c : columns) header += (header.empty() ? "" : ",") + c;
        *per_grain << header << '\n';
      }
      const std::string lead = std::to_string(f) + ',' + std::to_string(p.timestep.value_or(static_cast<long long>(f))) + ',';
      std::string rows;
      append_per_grain_rows(rows, p, result, lead, p.id.size() == p.positions.size());
      *per_grain << rows;
    }
    rep["timestep"] = frames[f].timestep.value_or(-1);
    reports.push_back(std::move(rep));
  }
  if (per_grain) out["per_grain"] = {{"columns", columns}};
  // The frames' headline numbers side by side (Phi(n) of a run made elsewhere, and so on).
  json& series = out["series"];
  series["timestep"] = json::array();
  for (const json& rep : reports) series["timestep"].push_back(rep["timestep"]);
  const auto column = [&](const std::string& pointer) {  // one value per frame, null where none
    json c = json::array();
    const json::json_pointer at(pointer);
    for (const json& rep : reports) c.push_back(rep.contains(at) ? rep.at(at) : json(nullptr));
    return c;
  };
  if (asked("voronoi"))
    for (const char* key : {"phi", "mean", "sigma", "k"})
      series[std::string("voronoi_") + key] = column(std::string("/voronoi/") + key);
  if (asked("forces")) series["coordination"] = column("/forces/coordination/mean");
  if (!displacements && !heterogeneity) return out;

  // Grains matched by id: the grains in every frame (a run that inserts or removes grains keeps
  // the others), ranked by id so that the rows' order in the file changes nothing.
  const Packing& first = frames.front();
  if (frames.size() < 2)
    throw InputError(0, std::string(displacements ? "displacements" : "heterogeneity") +
                            " need two frames or more; the dump has one");
  std::size_t n = first.positions.size();
  std::size_t partial = 0;  // grains (ids) in some frames only, left out
  std::vector<std::vector<std::size_t>> row(frames.size());  // row[f][i]: grain i's row in frame f
  if (first.id.empty() && first.format != "lammps-dump") {
    // An XYZ trajectory has no ids: its rows keep their grains (as ASE and OVITO write them).
    for (std::size_t f = 0; f < frames.size(); ++f) {
      if (frames[f].positions.size() != n)
        throw InputError(0, frame_name(f) + " has " + std::to_string(frames[f].positions.size()) +
                                " grains, the first " + std::to_string(n) +
                                ": an XYZ trajectory's grains are matched by row, so every frame needs the same "
                                "grains (a LAMMPS dump with an id column can differ)");
      row[f].resize(n);
      std::iota(row[f].begin(), row[f].end(), std::size_t{0});
    }
  } else {
    std::vector<std::map<long long, std::size_t>> rows_of(frames.size());  // id -> row, per frame
    for (std::size_t f = 0; f < frames.size(); ++f) {
      const Packing& p = frames[f];
      if (p.id.size() != p.positions.size())
        throw InputError(0, f == 0 ? "displacements match grains by the dump's id column (a dump's rows come in "
                                     "any order); ITEM: ATOMS has none"
                                   : frame_name(f) + " has no id column");
      for (std::size_t k = 0; k < p.id.size(); ++k)
        if (!rows_of[f].emplace(p.id[k], k).second)
          throw InputError(p.line[k], "id " + std::to_string(p.id[k]) + " appears twice in " + frame_name(f));
    }
    std::vector<long long> common;  // in increasing id
    std::set<long long> seen;
    for (const auto& ids : rows_of)
      for (const auto& [id, k] : ids) seen.insert(id);
    for (const auto& [id, k] : rows_of.front())
      if (std::all_of(rows_of.begin(), rows_of.end(), [&](const auto& ids) { return ids.count(id) > 0; }))
        common.push_back(id);
    n = common.size();
    partial = seen.size() - n;
    if (n == 0) throw InputError(0, "no id is in every frame: no grain to follow");
    for (std::size_t f = 0; f < frames.size(); ++f) {
      row[f].resize(n);
      for (std::size_t i = 0; i < n; ++i) row[f][i] = rows_of[f].at(common[i]);
    }
  }
  const Diameter dia = diameter_of(first, options);
  const double d = dia.value;
  const std::vector<bool> frozen = frozen_of(first, options);
  const bool images = std::all_of(frames.begin(), frames.end(),
                                  [&](const Packing& p) { return p.image.size() == p.positions.size(); });
  // Unwrapped positions in units of d, per frame, grain i in the first frame's order.
  std::vector<std::vector<Vec3>> u(frames.size(), std::vector<Vec3>(n));
  std::vector<std::pair<double, double>> base(frames.size());  // each frame's periods [d]
  for (std::size_t f = 0; f < frames.size(); ++f) {
    const Packing& p = frames[f];
    if (!options.box && !p.lattice) throw InputError(0, frame_name(f) + " has no box: pass --box");
    const Box box = options.box ? *options.box : *p.lattice;
    const double lx = box.x_hi - box.x_lo, ly = box.y_hi - box.y_lo, lz = box.z_hi - box.z_lo;
    base[f] = {lx / d, ly / d};
    if (!(lx > 0 && ly > 0 && std::isfinite(lx) && std::isfinite(ly)))
      throw InputError(0, frame_name(f) + ": the box is empty or not finite in x or y");
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t k = row[f][i];
      Vec3 x = p.positions[k];
      if (images) {
        x.x += p.image[k][0] * lx;
        x.y += p.image[k][1] * ly;
        x.z += p.image[k][2] * lz;
      } else if (f > 0) {  // the nearest image of the grain's position in the frame before
        const Vec3& prev = u[f - 1][i];
        x.x -= lx * std::round((x.x - prev.x * d) / lx);
        x.y -= ly * std::round((x.y - prev.y * d) / ly);
      }
      u[f][i] = x * (1.0 / d);
    }
  }
  // The bulk at a frame: mobile grains, within the slab when one is given.
  const auto bulk_at = [&](std::size_t f) {
    std::vector<int> b;
    for (std::size_t i = 0; i < n; ++i) {
      if (!frozen.empty() && frozen[row[0][i]]) continue;  // frozen_of is per row of the first frame
      const double z = frames[f].positions[row[f][i]].z;
      if (options.slab && !(z >= options.slab->first && z <= options.slab->second)) continue;
      b.push_back(static_cast<int>(i));
    }
    return b;
  };
  json& dj = out["between_frames"];
  dj["observe"] = json::array();
  if (displacements) dj["observe"].push_back("displacements");
  if (heterogeneity) dj["observe"].push_back("heterogeneity");
  dj["units"] = {{"length", "d"}, {"d", d}, {"d_source", dia.source}};
  dj["matching"] = first.id.empty() ? "by row order (the file has no ids)" : "by the dump's id column";
  dj["grains"] = n;  // followed: in every frame
  if (partial > 0)
    dj["left_out"] = {{"grains", partial},
                      {"why", "in some frames only (inserted or removed during the run): not followed"}};
  dj["unwrapping"] = images ? "the dump's image flags ix iy iz"
                            : "the nearest image of the position in the frame before (assumes a grain moves "
                              "less than half a period between frames)";
  dj["bulk"] = std::string(frozen.empty() ? "all grains" : "grains not frozen") +
               (options.slab ? " with " + number(options.slab->first) + " <= z <= " + number(options.slab->second) +
                                   " at the later frame of each step (since_first: at the first frame)"
                             : "");
  json& steps = dj["steps"] = json::array();
  std::vector<Vec3> before_delta;  // the previous pair's displacements, all grains
  const engine::HeterogeneityObserve xi_spec;  // the service's fractions and cutoff
  if (heterogeneity) dj["xi"] = {{"fractions", xi_spec.fractions}, {"cutoff", xi_spec.cutoff}};
  for (std::size_t f = 1; f < frames.size(); ++f) {
    const std::vector<int> grains = bulk_at(f);
    json st{{"from", frames[f - 1].timestep.value_or(-1)}, {"to", frames[f].timestep.value_or(-1)},
            {"grains", grains.size()}};
    std::vector<Vec3> delta(n);
    for (std::size_t i = 0; i < n; ++i) delta[i] = u[f][i] - u[f - 1][i];
    if (heterogeneity && grains.size() >= 2) {
      // xi_p from the grains' positions at the later frame (wrapped by PeriodicNeighbors) and
      // the magnitudes of their displacements since the frame before, as the service takes a tap's.
      std::vector<Vec3> pos;
      std::vector<double> mag;
      for (int i : grains) {
        pos.push_back(u[f][static_cast<std::size_t>(i)]);
        mag.push_back(engine::norm(delta[static_cast<std::size_t>(i)]));
      }
      json xs = json::array();
      for (double frac : xi_spec.fractions) {
        observables::Heterogeneity h;
        try {
          h = observables::heterogeneity(pos, mag, frac, xi_spec.cutoff, base[f].first, base[f].second);
        } catch (const std::invalid_argument& e) {  // a base narrower than twice the cutoff
          throw InputError(0, frame_name(f) + ": heterogeneity: " + e.what());
        }
        xs.push_back({{"p", frac}, {"n", h.n}, {"n_p", h.n_p}, {"s_p", h.s_p}, {"s_total", h.s_total},
                      {"s_random", h.s_random}, {"xi", std::isfinite(h.xi) ? json(h.xi) : json(nullptr)}});
      }
      st["xi"] = std::move(xs);
    }
    if (!displacements) {
      steps.push_back(std::move(st));
      continue;
    }
    if (grains.size() >= 2) {
      const observables::DisplacementStats ds = observables::displacement_stats(u[f - 1], u[f], grains, options.bins);
      st["p_dz"] = histogram_json(ds.dz);
      st["p_dh"] = histogram_json(ds.dh);
      st["alpha2"] = {{"h", ds.alpha2.h}, {"z", ds.alpha2.z}};
      st["mean_dz"] = ds.mean_dz;
      st["mean_magnitude"] = ds.mean_magnitude;
      if (!before_delta.empty()) {
        std::vector<Vec3> a, b;
        for (int i : grains) {
          a.push_back(before_delta[static_cast<std::size_t>(i)]);
          b.push_back(delta[static_cast<std::size_t>(i)]);
        }
        const std::vector<double> cos = observables::cos_alpha(a, b);
        std::vector<double> defined;
        for (double c : cos)
          if (std::isfinite(c)) defined.push_back(c);
        st["mean_cos_alpha"] = defined.empty() ? json(nullptr) : json(moments(defined).mean);
        st["p_cos_alpha"] = histogram_json(observables::histogram(defined, options.bins, std::pair{-1.0, 1.0}));
      }
    } else {
      st["note"] = "fewer than 2 bulk grains: no statistics";
    }
    before_delta = std::move(delta);
    steps.push_back(std::move(st));
  }
  if (!displacements) return out;
  series["mean_dz"] = json::array({nullptr});  // per frame: since the frame before (none for the first)
  for (const json& st : steps) series["mean_dz"].push_back(st.value("mean_dz", json(nullptr)));
  // Since the first frame: the total displacement's alpha_2 and the mean square displacement.
  const std::vector<int> bulk0 = bulk_at(0);
  json& since = dj["since_first"] = json::array();
  for (std::size_t f = 1; f < frames.size(); ++f) {
    json e{{"timestep", frames[f].timestep.value_or(-1)}, {"grains", bulk0.size()}};
    if (bulk0.size() >= 2) {
      const observables::DisplacementKurtosis k = observables::displacement_kurtosis(u[0], u[f], bulk0);
      double h2 = 0, z2 = 0;
      for (int i : bulk0) {
        const Vec3 t = u[f][static_cast<std::size_t>(i)] - u[0][static_cast<std::size_t>(i)];
        h2 += t.x * t.x + t.y * t.y;
        z2 += t.z * t.z;
      }
      const double m = static_cast<double>(bulk0.size());
      e["alpha2"] = {{"h", k.h}, {"z", k.z}};
      e["msd"] = (h2 + z2) / m;
      e["msd_h"] = h2 / m;
      e["msd_z"] = z2 / m;
    }
    since.push_back(std::move(e));
  }
  series["msd"] = json::array({0.0});
  for (const json& e : since) series["msd"].push_back(e.value("msd", json(nullptr)));
  return out;
}

std::string per_grain_csv(const Packing& packing, const Result& result) {
  std::string out = "id,x,y,z";
  for (const auto& c : result.columns) out += "," + c;
  out += '\n';
  append_per_grain_rows(out, packing, result, "", false);
  return out;
}

// --- the command -------------------------------------------------------------------------------

namespace {

double flag_number(const std::string& flag, const std::string& v) {
  const auto d = to_double(v);
  if (!d || !std::isfinite(*d))
    throw std::invalid_argument(flag + " needs numbers, got '" + v + "'");
  return *d;
}

}  // namespace

int analyze_command(const std::vector<std::string>& args) {
  std::optional<std::string> path, csv;
  std::string timestep;
  Options opt;
  bool observe_given = false, series_only = false;
  auto values = [&](std::size_t& k, const std::string& flag, std::size_t count, const char* names) {
    if (k + count >= args.size())
      throw std::invalid_argument(flag + " needs " + std::to_string(count) + " value" +
                                  (count == 1 ? "" : "s") + ": " + names);
    std::vector<std::string> v(args.begin() + k + 1, args.begin() + k + 1 + count);
    k += count;
    return v;
  };
  for (std::size_t k = 0; k < args.size(); ++k) {
    const std::string& a = args[k];
    if (a == "--observe") {
      opt.observe = parse_observables(values(k, a, 1, "LIST")[0]);
      observe_given = true;
    } else if (a == "--box") {
      const auto v = values(k, a, 6, "XMIN XMAX YMIN YMAX ZMIN ZMAX");
      opt.box = Box{flag_number(a, v[0]), flag_number(a, v[1]), flag_number(a, v[2]),
                    flag_number(a, v[3]), flag_number(a, v[4]), flag_number(a, v[5])};
    } else if (a == "--walls") {
      if (k + 1 < args.size() && args[k + 1] == "pack") {
        opt.walls = Walls{true, 0, 0};
        ++k;
      } else {
        const auto v = values(k, a, 2, "ZMIN ZMAX (or pack)");
        opt.walls = Walls{false, flag_number(a, v[0]), flag_number(a, v[1])};
      }
    } else if (a == "--slab") {
      const auto v = values(k, a, 2, "ZLO ZHI");
      opt.slab = std::pair{flag_number(a, v[0]), flag_number(a, v[1])};
    } else if (a == "--per-grain") {
      csv = values(k, a, 1, "OUT.csv")[0];
    } else if (a == "--diameter" || a == "--stiffness") {
      const double v = flag_number(a, values(k, a, 1, a == "--diameter" ? "D" : "KN")[0]);
      if (!(v > 0)) throw std::invalid_argument(a + " must be positive");
      (a == "--diameter" ? opt.diameter : opt.stiffness) = v;
    } else if (a == "--timestep") {
      timestep = values(k, a, 1, "T|last|all")[0];
      if (timestep.empty()) throw std::invalid_argument("--timestep needs a whole number, 'last' or 'all'");
    } else if (a == "--frozen-type") {
      const std::string list = values(k, a, 1, "T[,T...]")[0];
      for (std::size_t i = 0;;) {
        const std::size_t c = list.find(',', i);
        std::string t = list.substr(i, c == std::string::npos ? std::string::npos : c - i);
        if (t.empty()) throw std::invalid_argument("--frozen-type: an empty type in '" + list + "'");
        opt.frozen_types.push_back(std::move(t));
        if (c == std::string::npos) break;
        i = c + 1;
      }
    } else if (a == "--series-only") {
      series_only = true;
    } else if (a == "--bins") {
      const auto v = to_integer(values(k, a, 1, "N")[0]);
      if (!v || *v < 1 || *v > 100000) throw std::invalid_argument("--bins needs a whole number in [1, 100000]");
      opt.bins = static_cast<int>(*v);
    } else if (a.rfind("--", 0) == 0) {
      throw std::invalid_argument("unknown option " + a);
    } else if (path) {
      throw std::invalid_argument("analyze takes one packing file");
    } else {
      path = a;
    }
  }
  if (!path) throw std::invalid_argument("analyze takes one packing file");
  if (!observe_given) {
    std::string known;
    for (const auto& o : known_observables()) known += (known.empty() ? "" : ",") + std::string(o.name);
    throw std::invalid_argument("analyze needs --observe LIST (from " + known + ")");
  }

  // "-": the packing from standard input (a pipe: `zcat run.lammpstrj.gz | taplab analyze - ...`).
  std::string text;
  if (*path == "-") {
    text.assign(std::istreambuf_iterator<char>(std::cin), std::istreambuf_iterator<char>());
    path = "(standard input)";
  } else {
    std::ifstream in(*path, std::ios::binary);
    if (!in) {
      std::cerr << "taplab analyze: cannot read " << *path << '\n';
      return 2;
    }
    text.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  if (series_only && timestep != "all") throw std::invalid_argument("--series-only goes with --timestep all");
  if (timestep == "all") {
    // Every frame of a dump, and the displacements between them.
    json series;
    std::ofstream table;
    if (csv) {
      table.open(*csv, std::ios::binary);
      if (!table) {
        std::cerr << "taplab analyze: cannot write " << *csv << '\n';
        return 1;
      }
    }
    try {
      series = analyze_series(read_frames(text), opt, csv ? &table : nullptr);
    } catch (const InputError& e) {
      std::cerr << "taplab analyze: " << *path << ": " << e.what() << '\n';
      return 2;
    }
    if (csv) {
      table.close();
      if (!table) {
        std::cerr << "taplab analyze: cannot write " << *csv << '\n';
        return 1;
      }
      series["per_grain"]["file"] = *csv;
    }
    series["input"]["file"] = *path;
    if (!series["frames"].empty())
      for (const auto& note : series["frames"][0].value("notes", json::array()))
        std::cerr << "taplab analyze: note: " << note.get<std::string>() << '\n';
    if (series_only) {
      // The arrays alone, and each step's numbers without its histograms: thousands of frames.
      series.erase("frames");
      if (series.contains("between_frames"))
        for (auto& st : series["between_frames"]["steps"])
          for (const char* h : {"p_dz", "p_dh", "p_cos_alpha"}) st.erase(h);
    }
    std::cout << series.dump(2) << '\n';
    return 0;
  }
  Packing packing;
  Result result;
  try {
    packing = read_packing(text, timestep);
    result = analyze(packing, opt);
  } catch (const InputError& e) {
    std::cerr << "taplab analyze: " << *path << ": " << e.what() << '\n';
    return 2;
  }
  result.report["input"]["file"] = *path;
  if (csv) {
    std::ofstream out(*csv, std::ios::binary);
    out << per_grain_csv(packing, result);
    out.close();
    if (!out) {
      std::cerr << "taplab analyze: cannot write " << *csv << '\n';
      return 1;
    }
    std::vector<std::string> header = {"id", "x", "y", "z"};
    header.insert(header.end(), result.columns.begin(), result.columns.end());
    result.report["per_grain"] = {{"file", *csv}, {"columns", header}};
  }
  for (const auto& note : result.report["notes"]) std::cerr << "taplab analyze: note: " << note.get<std::string>() << '\n';
  std::cout << result.report.dump(2) << '\n';
  return 0;
}

}  // namespace taplab::server::analyze
