// LAMMPS text dumps (one frame or all) and data files.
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
      // A frame has one ATOMS section: a second one (a frame whose TIMESTEP item is damaged runs
      // into the next) would append grains whose columns differ from the first's.
      if (!p.positions.empty())
        throw InputError(l.number, "a second ITEM: ATOMS in one frame (each frame opens with ITEM: TIMESTEP)");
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

}  // namespace taplab::api::formats::detail
