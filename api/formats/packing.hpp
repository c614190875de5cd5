// Packings from other codes: the file formats `taplab analyze` reads -- plain `x y z` rows, XYZ and
// extended XYZ (one frame or a trajectory), CSV with a header row, and LAMMPS text dumps and data
// files -- into one Packing. Beside the scene format (api/scene_json.hpp); no engine and no JSON.
//
// The box: periodic in x and y with periods x_hi - x_lo and y_hi - y_lo (a rectangular base; the
// service's scenes are square), flat walls at z_lo and z_hi.
#pragma once

#include <array>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "engine/vec3.hpp"

namespace taplab::api::formats {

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

}  // namespace taplab::api::formats
