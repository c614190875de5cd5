// The stored positions as the service gives them out: extended XYZ frames (OVITO, ASE), LAMMPS
// text dump frames (read_dump, OVITO) and CSV rows, each readable by the readers beside it
// (packing.hpp). Every number is written in its shortest round-trip form, so a read gives back
// the same bits.
#pragma once

#include <cstdint>
#include <span>
#include <string>

#include "engine/vec3.hpp"

namespace taplab::api::formats {

// One frame: the unwrapped positions of every mobile grain after one tap of one realization.
struct PositionsFrame {
  std::span<const engine::Vec3> positions;  // [cm], unwrapped in x and y
  double side = 0;                          // L [cm], the period in x and y
  double radius = 0;                        // [cm]
  std::int64_t job = 0;
  int realization = 0;
  int tap = 0;
};

// A coordinate wrapped into the period [0, L) and the periods it crossed: wrapped + image * L
// gives the unwrapped coordinate back to the rounding of one subtraction.
struct Wrapped {
  double x = 0;
  int image = 0;
};
Wrapped wrap(double x, double side);

// Count line, header (the engine's frame cell, engine/xyz.hpp;
// Properties=species:S:1:pos:R:3:radius:R:1; job=, realization=, tap=), one `G x y z r` row per
// grain, positions unwrapped.
std::string extxyz_frame(const PositionsFrame& f);

// ITEM: TIMESTEP (the tap), NUMBER OF ATOMS, BOX BOUNDS pp pp ff (the same cell), ATOMS id type
// x y z ix iy iz radius: ids from 1, type 1, x and y wrapped into [0, L) with their image flags,
// iz = 0.
std::string lammps_dump_frame(const PositionsFrame& f);

// `grain,x,y,z` (with `with_tap`: `tap,grain,x,y,z`), grain from 0, positions unwrapped.
std::string positions_csv_header(bool with_tap);
std::string positions_csv_rows(const PositionsFrame& f, bool with_tap);

}  // namespace taplab::api::formats
