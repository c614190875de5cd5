// Voronoi volumes through CGAL's Delaunay triangulation. This is the only translation unit that
// includes CGAL (DEPENDENCIES.md: one instantiation costs 10-15 s and ~800 MB to compile).
#include "observables/voronoi.hpp"

#include <CGAL/Delaunay_triangulation_3.h>
#include <CGAL/Delaunay_triangulation_cell_base_3.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Triangulation_cell_base_with_info_3.h>
#include <CGAL/Triangulation_data_structure_3.h>
#include <CGAL/Triangulation_vertex_base_with_info_3.h>

#include <algorithm>
#include <cmath>
#include <iterator>
#include <stdexcept>
#include <string>
#include <utility>

namespace taplab::observables {
namespace {

using K = CGAL::Exact_predicates_inexact_constructions_kernel;
// Vertex info: the generator's index for the generator itself, -1 for its images.
using Vb = CGAL::Triangulation_vertex_base_with_info_3<int, K>;
// Cell info: index into the cache of circumcentres, -1 until computed.
using Cb = CGAL::Triangulation_cell_base_with_info_3<int, K, CGAL::Delaunay_triangulation_cell_base_3<K>>;
using Tds = CGAL::Triangulation_data_structure_3<Vb, Cb>;
using Delaunay = CGAL::Delaunay_triangulation_3<K, Tds>;
using Point = K::Point_3;

constexpr int kImage = -1;

struct Region {  // where every point of the infinite periodic (mirrored) set is present
  double lo[3], hi[3];
};

// All heights of the images of a generator at z, within [lo, hi] and other than z itself.
// Walls: the reflections generate z + 2kH and 2 z_lo - z + 2kH; the reflection across z_hi is
// computed as 2 z_hi - z so that a generator on a wall is exactly its own image (then dropped).
std::vector<double> image_heights(double z, double z_lo, double z_hi, bool periodic, double lo,
                                  double hi) {
  const double H = z_hi - z_lo;
  std::vector<double> out;
  const int kmax = static_cast<int>(std::ceil((hi - lo) / H)) + 1;
  for (int k = -kmax; k <= kmax; ++k) {
    if (periodic) {
      if (k != 0) out.push_back(z + k * H);
      continue;
    }
    if (k != 0) out.push_back(z + 2.0 * k * H);
    out.push_back(k == 0 ? 2.0 * z_lo - z : k == 1 ? 2.0 * z_hi - z : 2.0 * z_lo - z + 2.0 * k * H);
  }
  std::erase_if(out, [&](double w) { return w < lo || w > hi || w == z; });
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

double wrap(double x, double L) {
  double w = x - L * std::floor(x / L);
  if (w >= L) w -= L;  // x slightly below a multiple of L rounds up to L
  return w;
}

struct Attempt {
  bool exact = false;
  bool short_xy = false, short_z = false;  // which margin a failing circumsphere crossed
  std::vector<double> volumes;
  std::size_t points = 0;
};

Attempt tessellate(std::span<const Vec3> gen, double L, double z_lo, double z_hi, bool periodic_z,
                   double m_xy, double m_z) {
  const std::size_t n = gen.size();
  const Region reg{{-m_xy, -m_xy, z_lo - m_z}, {L + m_xy, L + m_xy, z_hi + m_z}};
  std::vector<std::pair<Point, int>> pts;
  pts.reserve(n * 3);
  std::vector<char> on_wall(n, 0);
  for (std::size_t i = 0; i < n; ++i) {
    const double x = wrap(gen[i].x, L), y = wrap(gen[i].y, L);
    const double z = periodic_z ? z_lo + wrap(gen[i].z - z_lo, z_hi - z_lo) : gen[i].z;
    on_wall[i] = !periodic_z && (z == z_lo || z == z_hi);
    std::vector<double> zs = image_heights(z, z_lo, z_hi, periodic_z, reg.lo[2], reg.hi[2]);
    zs.push_back(z);
    const int kx0 = static_cast<int>(std::ceil((reg.lo[0] - x) / L));
    const int kx1 = static_cast<int>(std::floor((reg.hi[0] - x) / L));
    const int ky0 = static_cast<int>(std::ceil((reg.lo[1] - y) / L));
    const int ky1 = static_cast<int>(std::floor((reg.hi[1] - y) / L));
    for (int ky = ky0; ky <= ky1; ++ky)
      for (int kx = kx0; kx <= kx1; ++kx)
        for (double zz : zs) {
          const bool self = kx == 0 && ky == 0 && zz == z;
          pts.emplace_back(Point(x + kx * L, y + ky * L, zz), self ? static_cast<int>(i) : kImage);
        }
  }
  Attempt out;
  out.points = pts.size();

  Delaunay T;
  T.insert(pts.begin(), pts.end());
  std::vector<Delaunay::Vertex_handle> vertex_of(n);
  std::vector<char> found(n, 0);
  for (auto v : T.finite_vertex_handles())
    if (v->info() >= 0) {
      vertex_of[v->info()] = v;
      found[v->info()] = 1;
    }
  for (std::size_t i = 0; i < n; ++i)
    if (!found[i])
      throw std::invalid_argument("voronoi: generator " + std::to_string(i) +
                                  " coincides with another generator or a periodic image of one");
  for (auto c : T.all_cell_handles()) c->info() = -1;

  // Circumcentre and the exactness test of each cell, computed once.
  struct CellData {
    Point centre;
    bool inside[3];  // the circumsphere lies inside the region along x, y, z
  };
  std::vector<CellData> cache;
  const double slack = 1e-9 * (L + (z_hi - z_lo) + m_xy + m_z);
  const auto cell_data = [&](Delaunay::Cell_handle c) -> const CellData& {
    if (c->info() < 0) {
      const Point& a = c->vertex(0)->point();
      const Point centre =
          CGAL::circumcenter(a, c->vertex(1)->point(), c->vertex(2)->point(), c->vertex(3)->point());
      const double R = std::sqrt(CGAL::squared_distance(centre, a));
      CellData data{centre, {}};
      for (int k = 0; k < 3; ++k)
        data.inside[k] = centre[k] - R >= reg.lo[k] + slack && centre[k] + R <= reg.hi[k] - slack;
      c->info() = static_cast<int>(cache.size());
      cache.push_back(data);
    }
    return cache[c->info()];
  };

  out.volumes.assign(n, 0.0);
  std::vector<Delaunay::Cell_handle> cells;
  std::vector<Delaunay::Edge> edges;
  std::vector<Point> ring;
  // The exactness check over every generator first, so that one rebuild grows every margin
  // that needs it.
  for (std::size_t i = 0; i < n; ++i) {
    cells.clear();
    T.incident_cells(vertex_of[i], std::back_inserter(cells));
    for (auto c : cells) {
      if (T.is_infinite(c)) {
        out.short_xy = out.short_z = true;
        return out;
      }
      const CellData& data = cell_data(c);
      out.short_xy = out.short_xy || !data.inside[0] || !data.inside[1];
      out.short_z = out.short_z || !data.inside[2];
    }
  }
  if (out.short_xy || out.short_z) return out;  // a margin too thin

  for (std::size_t i = 0; i < n; ++i) {
    const auto v = vertex_of[i];
    const Point& p = v->point();
    edges.clear();
    T.incident_edges(v, std::back_inserter(edges));
    double volume = 0.0;
    for (const auto& e : edges) {
      ring.clear();
      auto cc = T.incident_cells(e), done = cc;
      do { ring.push_back(cell_data(cc).centre); } while (++cc != done);
      // The face dual to the edge is the planar convex polygon `ring`; the pyramid from p on it
      // is the fan of tetrahedra (p, ring[0], ring[m], ring[m+1]), all of one orientation.
      double six_v = 0.0;
      for (std::size_t k = 1; k + 1 < ring.size(); ++k)
        six_v += CGAL::determinant(ring[0] - p, ring[k] - p, ring[k + 1] - p);
      volume += std::abs(six_v) / 6.0;
    }
    out.volumes[i] = on_wall[i] ? 0.5 * volume : volume;
  }
  out.exact = true;
  return out;
}

}  // namespace

double default_voronoi_margin(std::size_t n, double side, double z_lo, double z_hi,
                              double at_least) {
  if (n == 0) return at_least;
  const double spacing = std::cbrt(side * side * (z_hi - z_lo) / static_cast<double>(n));
  return std::max(2.5 * spacing, at_least);
}

VoronoiCells voronoi_cells(std::span<const Vec3> generators, double side, double z_lo, double z_hi,
                           const VoronoiOptions& options) {
  if (!(side > 0.0) || !std::isfinite(side))
    throw std::invalid_argument("voronoi: side must be positive");
  if (!(z_hi > z_lo) || !std::isfinite(z_lo) || !std::isfinite(z_hi))
    throw std::invalid_argument("voronoi: need finite z_lo < z_hi");
  for (std::size_t i = 0; i < generators.size(); ++i) {
    const Vec3& g = generators[i];
    if (!std::isfinite(g.x) || !std::isfinite(g.y) || !std::isfinite(g.z))
      throw std::invalid_argument("voronoi: generator " + std::to_string(i) + " is not finite");
    if (!options.periodic_z && (g.z < z_lo || g.z > z_hi))
      throw std::invalid_argument("voronoi: generator " + std::to_string(i) +
                                  " lies outside [z_lo, z_hi]");
  }
  VoronoiCells out;
  if (generators.empty()) return out;
  const double m = options.margin.value_or(
      default_voronoi_margin(generators.size(), side, z_lo, z_hi, options.margin_at_least));
  if (!(m > 0.0) || !std::isfinite(m)) throw std::invalid_argument("voronoi: margin must be > 0");
  double m_xy = m, m_z = m;
  // A cell never reaches further than the generator's own nearest images (side in x and y,
  // the mirror or period in z), so a margin of a few box sizes always passes.
  const double cap = 4.0 * (side + (z_hi - z_lo)) + m;
  for (;;) {
    ++out.attempts;
    Attempt a = tessellate(generators, side, z_lo, z_hi, options.periodic_z, m_xy, m_z);
    out.points = a.points;
    if (a.exact) {
      out.volumes = std::move(a.volumes);
      out.margin_xy = m_xy;
      out.margin_z = m_z;
      return out;
    }
    if (std::max(m_xy, m_z) > cap)
      throw std::runtime_error("voronoi: no margin makes the cells exact (bug)");
    if (a.short_xy) m_xy *= 1.5;
    if (a.short_z) m_z *= 1.5;
  }
}

std::vector<double> voronoi_volumes(std::span<const Vec3> generators, double side, double z_lo,
                                    double z_hi, const VoronoiOptions& options) {
  return voronoi_cells(generators, side, z_lo, z_hi, options).volumes;
}

}  // namespace taplab::observables
