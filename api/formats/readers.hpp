// Each format's entry points, as read_packing and read_frames (packing.cpp) dispatch to them.
// Internal to api/formats/.
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "api/formats/packing.hpp"
#include "api/formats/text.hpp"

namespace taplab::api::formats::detail {

// ---- xyz.cpp: plain rows, XYZ, extended XYZ

// `x y z` or `species x y z`; false when the line is not a row at all (an XYZ comment line),
// InputError instead when throw_if_not. `xyz`: after an XYZ file's count and comment lines, where
// the species may be a number too (LAMMPS's `dump xyz` writes the atom type).
bool plain_row(std::string_view text, int line, Packing& p, bool throw_if_not, bool xyz = false);

// One column of an extended XYZ Properties= list.
struct Column {
  std::string name;
  char type = 'R';  // S R I L
  int count = 1;
  int offset = 0;   // first field of the column in a row
};
// The header line: Properties= (pos:R:3 required), Lattice= with Origin=, pbc=; pos, radius,
// frozen and species point into cols (null when absent).
void read_extxyz_header(std::string_view header, int line, Packing& p, std::vector<Column>& cols,
                        const Column*& pos, const Column*& radius, const Column*& frozen,
                        const Column*& species);
void extxyz_row(std::string_view text, int line, const std::vector<Column>& cols, const Column& pos,
                const Column* radius, const Column* frozen, const Column* species, Packing& p);

// ---- csv.cpp

bool is_csv_header(std::string_view l);
void read_csv(const std::vector<Line>& lines, std::size_t k, Packing& p);

// ---- lammps.cpp: text dumps and data files

bool starts_with_item(std::string_view l);  // "ITEM: ..."
// The lines where each ITEM: TIMESTEP of a dump starts, from line k.
std::vector<std::size_t> frame_starts(const std::vector<Line>& lines, std::size_t k);
// "last" (nullopt) or a whole number; std::invalid_argument for anything else.
std::optional<long long> chosen_frame(std::string_view want);
void read_dump_frame(const std::vector<Line>& lines, std::size_t k, Packing& p, bool chosen);
// The frame `want` chooses ("last" or its TIMESTEP; empty: the dump must hold one frame).
void read_lammps_dump(const std::vector<Line>& lines, std::size_t k, Packing& p,
                      std::string_view want);
bool is_lammps_data(const std::vector<Line>& lines);
void read_lammps_data(const std::vector<Line>& lines, Packing& p);

}  // namespace taplab::api::formats::detail
