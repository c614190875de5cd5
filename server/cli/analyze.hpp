// `taplab analyze`: the service's analyses (PHYSICS.md §5: Voronoi volumes, g(r), normal contact
// forces) on a packing the user brings, as plain `x y z` rows, extended XYZ, or a LAMMPS text
// dump or data file.
//
// The box: periodic in x and y with periods x_hi - x_lo and y_hi - y_lo (a rectangular base; the
// service's scenes are square), flat walls at z_lo and z_hi, every grain a Voronoi generator.
#pragma once

#include <array>
#include <iosfwd>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/vec3.hpp"

namespace taplab::server::analyze {

// A problem with the input file (line > 0: its 1-based line) or with the packing it describes.
class InputError : public std::runtime_error {
 public:
  InputError(int line, const std::string& message);
  int line() const { return line_; }
  const std::string& message() const { return message_; }  // without the "line N: " prefix

 private:
  int line_;
  std::string message_;
};

struct Box {
  double x_lo = 0, x_hi = 0, y_lo = 0, y_hi = 0, z_lo = 0, z_hi = 0;  // [length]
};

struct Packing {
  std::string format;                   // "plain", "xyz" (count + comment line), "extxyz",
                                        // "csv", "lammps-dump" or "lammps-data"
  std::vector<engine::Vec3> positions;  // input order, as written (x and y may be unwrapped)
  std::vector<int> line;                // the line each grain was read from
  std::vector<bool> frozen;             // per grain; empty without a `frozen` column
  std::vector<std::string> type;        // per grain: species or atom type; empty without one
  std::vector<double> radius;           // per grain; empty without a `radius` column
  std::optional<Box> lattice;           // extended XYZ Lattice= (+ Origin=), axis-aligned; a dump's BOX BOUNDS
  std::optional<long long> timestep;    // a LAMMPS dump frame's TIMESTEP
  std::vector<long long> id;            // per grain, a LAMMPS dump's id column; empty without one
  std::vector<std::array<int, 3>> image;  // per grain, a dump's ix iy iz (periods crossed); empty without
  std::vector<std::string> notes;       // things the reader assumed, for the report
};

// Plain: one `x y z` row per grain (or `species x y z`), '#' comments and blank lines ignored,
// optionally a first line holding the count (then a second line that is not a row is taken as
// the XYZ comment line). Extended XYZ: count, then a header with Properties= (pos:R:3 required;
// radius:R:1 and frozen:I:1 or frozen:L:1 honoured), Lattice= (a diagonal cell) with an optional
// Origin=, pbc= (x and y must be periodic). A LAMMPS text dump (first line `ITEM: ...`): BOX
// BOUNDS (orthogonal, pp pp in x and y), ATOMS with x y z, xu yu zu, xs ys zs or xsu ysu zsu and
// radius or diameter if present. A LAMMPS data file (a header with `N atoms`): the header's xlo
// xhi ylo yhi zlo zhi and the Atoms section's x y z by its atom style (sphere: the diameter too).
// CSV: a header row naming x, y and z (any case, any order, fields may be double-quoted), and
// radius or diameter, type or species, frozen if present (other columns, such as analyze's own
// --per-grain results, are skipped). A UTF-8 byte-order mark is skipped.
// One frame: `timestep` chooses one of a LAMMPS dump's frames ("last" or its TIMESTEP); empty,
// the file must hold one. Throws InputError naming the line, std::invalid_argument for a
// `timestep` that is neither a whole number nor "last".
Packing read_packing(std::string_view text, std::string_view timestep = {});

// Every frame of a LAMMPS text dump, or of an XYZ / extended XYZ trajectory (count line, header
// line, rows; again; timestep = the frame's index from 0), in file order, each read as
// read_packing reads one. Throws InputError for a file that is neither, or a frame that cannot
// be read (naming its line in the whole file).
std::vector<Packing> read_frames(std::string_view text);

// The observables `analyze` knows, in the order they are reported.
struct ObservableInfo {
  const char* name;
  const char* what;
};
const std::vector<ObservableInfo>& known_observables();

// "voronoi,gr" -> {"voronoi", "gr"} in the registry's order, duplicates dropped. Throws
// std::invalid_argument naming an unknown or empty name and listing the known ones.
std::vector<std::string> parse_observables(std::string_view list);

// The flat walls in z, in place of the box's z extent.
struct Walls {
  bool pack = false;  // at the lowest grain's bottom and d above the highest grain's centre
  double z_lo = 0, z_hi = 0;  // otherwise: here
};

struct Options {
  std::vector<std::string> observe;                  // names from known_observables()
  std::optional<Box> box;                            // absent: the file's Lattice=
  std::optional<std::pair<double, double>> slab;     // bulk z range (statistics, contacts)
  std::optional<double> diameter;                    // d [length]; absent: radius column, or 1
  std::optional<double> stiffness;                   // k_n [force/length]; absent: the scene's
  int bins = 30;                                     // histogram bins
  std::vector<std::string> frozen_types;             // these species/types are frozen (floor)
  std::optional<Walls> walls;                        // absent: the box's z extent
};

struct Result {
  nlohmann::json report;      // what `taplab analyze` prints
  std::vector<std::string> columns;          // per-grain quantities: voronoi_volume, ...
  std::vector<std::vector<double>> values;   // values[c][i], grain i in input order
};

// Runs the observables on the packing. Throws InputError for grains outside the box in z (x and
// y are periodic: they are wrapped), coincident generators, grains overlapping by more than half
// a diameter (when the diameter is known: --diameter or a radius column), a box or slab that is
// empty, or what an observable cannot do with this packing.
Result analyze(const Packing& packing, const Options& options);

// A LAMMPS dump's frames analysed in turn (`--timestep all`): per frame, the report of analyze()
// for the per-packing observables asked for; with "displacements", the grains matched across
// frames by their id (grain i is the i-th smallest id, so the rows' order does not matter; an XYZ
// trajectory's grains by their row), each grain's motion unwrapped (by its image flags when the dump has them,
// otherwise by the nearest image, which assumes a grain moves less than half a period between
// frames), and per pair of consecutive frames P(dz), P(dh), alpha_2 of h and z, <dz>, <|D|>
// and, from the third frame, cos alpha between successive displacements; since the first frame,
// alpha_2 of the total displacement and the mean square displacement (PHYSICS.md §5); with
// "heterogeneity", per pair xi_p of the fastest grains (the service's fractions and cutoff).
// These are under "between_frames": "steps" (one per pair) and "since_first"; "series" lists the
// frames' headline numbers in arrays (timestep, voronoi_phi/mean/sigma/k, coordination, mean_dz,
// msd), null where a frame has none. Lengths in units
// of d. The bulk is the mobile grains within the slab at the later frame of a pair (as the
// service takes a tap's), and at the first frame for since_first.
// With `per_grain`, the per-grain table of every frame goes there, one after the other:
// `frame,timestep,id,x,y,z,<columns>`, frame from 0, id the file's id column (a frame's rows as
// read) or else the row from 0; the report's "per_grain" names the columns.
nlohmann::json analyze_series(const std::vector<Packing>& frames, const Options& options,
                              std::ostream* per_grain = nullptr);

// The per-grain table: header `id,x,y,z,<columns>`, one row per grain in input order, id 0-based,
// x y z as read, every number in the shortest form that reads back to the same double.
std::string per_grain_csv(const Packing& packing, const Result& result);

// The command: arguments after `analyze`. Prints the report on stdout; returns 0, or 2 for a
// problem with the input (message on stderr). Throws std::invalid_argument for bad arguments.
int analyze_command(const std::vector<std::string>& args);

}  // namespace taplab::server::analyze
