// Extended XYZ output (the format OVITO and ASE read), and the cell every frame the service
// writes is given in (its extended XYZ, its LAMMPS dumps).
#pragma once

#include <iosfwd>
#include <span>
#include <string>

#include "engine/simulation.hpp"
#include "engine/vec3.hpp"

namespace taplab::engine {

// The cell of a frame: the periodic L x L base from x = y = 0, and in z from z_lo to z_hi, which
// hold every mobile grain: z_lo = 0, or the lowest grain's bottom when a scene without a floor
// has grains below 0; z_hi the highest top of a mobile grain, at least one diameter above z_lo.
struct FrameCell {
  double side = 0;         // L [cm]
  double z_lo = 0, z_hi = 0;  // [cm]
};
FrameCell frame_cell(std::span<const Vec3> mobile, double side, double radius);

// Lattice="L 0 0 0 L 0 0 0 H" (H = z_hi - z_lo), Origin="0 0 z_lo" when z_lo is not 0, and
// pbc="T T F": the cell as OVITO and ASE read it, every number in its shortest round-trip form.
std::string extxyz_cell(const FrameCell& cell);

// One frame: mobile grains (frozen = 0) then floor grains (frozen = 1), with
// Properties=species:S:1:pos:R:3:velo:R:3:omega:R:3:radius:R:1:frozen:I:1, the mobile grains'
// frame_cell (x and y periodic), and Time= in seconds. Positions are unwrapped.
void write_extended_xyz(std::ostream& out, const Simulation& sim, const std::string& comment = "");

}  // namespace taplab::engine
