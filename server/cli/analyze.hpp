// `taplab analyze`: the service's analyses (PHYSICS.md §5: Voronoi volumes, g(r), normal contact
// forces) on a packing the user brings, in any format api/formats/packing.hpp reads. Every grain
// is a Voronoi generator.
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

#include "api/formats/packing.hpp"
#include "engine/vec3.hpp"

namespace taplab::server::analyze {

// The packing readers live beside the scene format (api/formats/packing.hpp).
using api::formats::Box;
using api::formats::InputError;
using api::formats::Packing;
using api::formats::read_frames;
using api::formats::read_packing;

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
