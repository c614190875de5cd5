// Voronoi volumes of the grains and the statistics of their distribution (paper Sec. "Voronoi
// tessellation", Fig. 6; PHYSICS.md §5): P(v), its collapse sigma_v P(v) against
// (v - <v>)/sigma_v, and the k-Gamma shape parameter of Aste and Di Matteo.
#pragma once

#include <cstddef>
#include <optional>
#include <span>
#include <vector>

#include "engine/vec3.hpp"
#include "observables/histogram.hpp"

namespace taplab::observables {

using Vec3 = engine::Vec3;

// The image margin when the caller gives none: 1.5 mean spacings (side_x side_y (z_hi - z_lo) /
// n)^(1/3),
// and never less than `at_least` (in the caller's length unit; the default 1.0 is d for the
// paper's d = 1 cm). It only sets the cost: voronoi_cells() verifies every cell and adds the
// images a thin margin left out. Of the starts tried on a settled bed and a 50 000-grain pack
// (1.0-2.5 spacings, bench/run_voronoi.sh), 1.5 was as fast as any.
double default_voronoi_margin(std::size_t n, double side_x, double side_y, double z_lo,
                              double z_hi, double at_least);
// A square base.
inline double default_voronoi_margin(std::size_t n, double side, double z_lo, double z_hi,
                                     double at_least = 1.0) {
  return default_voronoi_margin(n, side, side, z_lo, z_hi, at_least);
}

struct VoronoiOptions {
  // Width of the layer of periodic and mirror images inserted around the box from the start
  // [length] (images beyond it are added where a cell needs them); absent:
  // default_voronoi_margin(n, side_x, side_y, z_lo, z_hi, margin_at_least).
  std::optional<double> margin;
  double margin_at_least = 1.0;
  // z periodic with period z_hi - z_lo instead of flat walls (bulk lattices, tests).
  bool periodic_z = false;
};

struct VoronoiCells {
  std::vector<double> volumes;   // one per generator, in the generators' order [length^3]
  double margin_xy = 0;          // the margins of the images inserted from the start [length]
  double margin_z = 0;
  int attempts = 0;              // tessellations built (1 unless the margin had to grow)
  int rounds = 0;                // exactness checks in the last one (1 unless images were added)
  std::size_t images_added = 0;  // images beyond the margins that the check found and inserted
  std::size_t points = 0;        // generators + images in the last tessellation
};

// Volume of the Voronoi cell of every generator in the box [0, side_x) x [0, side_y) x [z_lo, z_hi],
// x and y periodic with periods side_x and side_y (generators' x, y are wrapped; unwrapped
// positions are fine), z
// bounded by flat walls at z_lo and z_hi: the cells are those of the points plus their mirror
// images across both walls, which is the Voronoi tessellation clipped by the walls (PHYSICS.md §5:
// floor grains are generators too; keep only the bulk grains' volumes for statistics).
//
// Method: a CGAL Delaunay_triangulation_3 (exact predicates, inexact constructions) of the
// generators, their periodic images with x or y within `margin` outside the box and the mirror
// images within `margin` beyond each wall. The cell of a generator is the dual of its Delaunay
// star: for each Delaunay edge (p, q) the Voronoi face is the polygon of the circumcentres of the
// tetrahedra around the edge; the cell volume is the sum of the pyramids from p on its faces.
// Exactness check: a cell is exact when the circumsphere of every tetrahedron incident to its
// generator holds no point of the infinite periodic-mirrored set. A sphere inside the region
// where all images are present holds none; one reaching beyond it is searched for the images left
// out (a grid of the generators), the one nearest its centre is inserted, and the generators next
// to it are checked again, until every cell passes. So the result never depends on the margin,
// only the cost. A margin so thin that a generator lies on the hull of the triangulation (or a
// circumsphere is larger than the box) is multiplied by 1.5 and the tessellation rebuilt.
// Cost (bench/README.md, run_voronoi.sh; 2-core EPYC VM): the settled 1600-grain bed with its
// floor, walls at z = 0 and d above the top, takes ~15 ms (3173 points, one tessellation, 3
// rounds, 44 images added), 1.00-1.13x voro++; 52 195 grains 0.5-0.7 s, 1.18-1.34x voro++. The
// first call of a thread takes ~20-30 % more: later calls reuse CGAL's memory (voronoi.cpp).
//
// A generator exactly on a wall is its own mirror image: its cell is symmetric about the wall and
// the half inside the box is reported. The cells of all generators add up to
// side_x side_y (z_hi - z_lo). Throws std::invalid_argument for a side <= 0, z_hi <= z_lo, a
// non-finite generator, one outside [z_lo, z_hi] (walls), two generators that coincide (also
// through a periodic image), or a set so sparse that its mean spacing (V/n)^(1/3) exceeds 4 times
// the box's smallest extent (the cells would span many periods; the cost grows as its cube).
VoronoiCells voronoi_cells(std::span<const Vec3> generators, double side_x, double side_y,
                           double z_lo, double z_hi, const VoronoiOptions& options = {});
// A square base.
inline VoronoiCells voronoi_cells(std::span<const Vec3> generators, double side, double z_lo,
                                  double z_hi, const VoronoiOptions& options = {}) {
  return voronoi_cells(generators, side, side, z_lo, z_hi, options);
}

// voronoi_cells(...).volumes.
inline std::vector<double> voronoi_volumes(std::span<const Vec3> generators, double side_x,
                                           double side_y, double z_lo, double z_hi,
                                           const VoronoiOptions& options = {}) {
  return voronoi_cells(generators, side_x, side_y, z_lo, z_hi, options).volumes;
}
inline std::vector<double> voronoi_volumes(std::span<const Vec3> generators, double side,
                                           double z_lo, double z_hi,
                                           const VoronoiOptions& options = {}) {
  return voronoi_cells(generators, side, side, z_lo, z_hi, options).volumes;
}

struct VoronoiStats {
  std::size_t samples = 0;
  double mean = 0;        // <v>
  double sigma = 0;       // sample standard deviation (n - 1) sigma_v
  double skewness = 0;    // m3 / m2^(3/2) of the sample (population moments)
  // k-Gamma shape k = (<v> - v_min)^2 / sigma_v^2 (PHYSICS.md §5, Aste and Di Matteo). v_min is
  // the caller's value when given (Aste's 0.694 d^3 for monodisperse spheres), otherwise the
  // smallest volume of the sample (which depends on the sample size: more cells, smaller min).
  double v_min = 0;
  bool v_min_given = false;
  double k = 0;
  // Moment estimate for comparison: a k-Gamma has skewness 2/sqrt(k), hence k = 4 / skewness^2
  // and v_min = <v> - 2 sigma_v / skewness. NaN when the skewness is not positive.
  double k_moments = 0, v_min_moments = 0;
  Histogram p_v;        // P(v) on [min, max]
  // The histogram of the reduced volume x = (v - <v>)/sigma_v: its density is sigma_v P(v), the
  // quantity of the paper's collapse (Fig. 6b).
  Histogram collapsed;
};

// Throws std::invalid_argument for fewer than 2 volumes or bins < 1. With sigma_v = 0 the
// reduced histogram is left empty and k is NaN.
VoronoiStats voronoi_stats(std::span<const double> volumes, int bins,
                           std::optional<double> v_min = std::nullopt);

}  // namespace taplab::observables
