// Extended XYZ output (the format OVITO and ASE read).
#pragma once

#include <iosfwd>
#include <string>

#include "engine/simulation.hpp"

namespace taplab::engine {

// One frame: mobile grains (frozen = 0) then floor grains (frozen = 1), with
// Properties=species:S:1:pos:R:3:velo:R:3:omega:R:3:radius:R:1:frozen:I:1, the periodic cell in
// Lattice= (x and y periodic, pbc="T T F"), and Time= in seconds. Positions are unwrapped.
void write_extended_xyz(std::ostream& out, const Simulation& sim, const std::string& comment = "");

}  // namespace taplab::engine
