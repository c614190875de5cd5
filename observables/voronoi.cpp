// Voronoi volumes through CGAL's Delaunay triangulation. This is the only translation unit that
// includes CGAL (DEPENDENCIES.md: one instantiation costs 10-15 s and ~800 MB to compile).
#include "observables/voronoi.hpp"

#include <cstddef>
#include <new>
#include <unordered_map>
#include <vector>

namespace taplab::observables::detail {

// Memory for the CGAL containers of this translation unit (the CGAL_ALLOCATOR hook of
// CGAL/memory.h, so no other code is affected): the blocks a triangulation frees are kept by the
// thread, up to kKeptBytes, and handed to the next triangulation that asks for the same size --
// which the next one does, block after block, since CGAL's containers grow by a fixed sequence of
// block sizes. Memory fresh from the system costs a page fault per page on first touch; on the
// 1600-grain bed that was ~30 % of a tessellation (bench/README.md, Voronoi), paid again by every
// tap's tessellation without this. Freed with the thread.
class BlockPool {
 public:
  static constexpr std::size_t kKeptBytes = std::size_t{64} << 20;

  static void* take(std::size_t bytes) {
    BlockPool& pool = local();
    auto it = pool.free_.find(bytes);
    if (it != pool.free_.end() && !it->second.empty()) {
      void* p = it->second.back();
      it->second.pop_back();
      pool.kept_ -= bytes;
      return p;
    }
    return ::operator new(bytes);
  }
  static void give(void* p, std::size_t bytes) noexcept {
    BlockPool& pool = local();
    if (pool.kept_ + bytes <= kKeptBytes) {
      try {
        pool.free_[bytes].push_back(p);
        pool.kept_ += bytes;
        return;
      } catch (...) {  // no memory to remember it: give it back
      }
    }
    ::operator delete(p);
  }

  ~BlockPool() {
    for (auto& [bytes, blocks] : free_)
      for (void* p : blocks) ::operator delete(p);
  }

 private:
  static BlockPool& local() {
    thread_local BlockPool pool;
    return pool;
  }
  std::unordered_map<std::size_t, std::vector<void*>> free_;
  std::size_t kept_ = 0;
};

template <class T>
struct RecyclingAllocator {
  using value_type = T;
  RecyclingAllocator() noexcept = default;
  template <class U>
  RecyclingAllocator(const RecyclingAllocator<U>&) noexcept {}
  T* allocate(std::size_t n) {
    static_assert(alignof(T) <= __STDCPP_DEFAULT_NEW_ALIGNMENT__);
    return static_cast<T*>(BlockPool::take(n * sizeof(T)));
  }
  void deallocate(T* p, std::size_t n) noexcept { BlockPool::give(p, n * sizeof(T)); }
  template <class U>
  friend bool operator==(const RecyclingAllocator&, const RecyclingAllocator<U>&) noexcept {
    return true;
  }
};

}  // namespace taplab::observables::detail

#define CGAL_ALLOCATOR(T) ::taplab::observables::detail::RecyclingAllocator<T>

#include <CGAL/Delaunay_triangulation_3.h>
#include <CGAL/Delaunay_triangulation_cell_base_3.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Triangulation_cell_base_with_info_3.h>
#include <CGAL/Triangulation_data_structure_3.h>
#include <CGAL/Triangulation_vertex_base_with_info_3.h>

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <iterator>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

namespace taplab::observables {
namespace {

using K = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point = K::Point_3;
using Vector = K::Vector_3;

// Per Delaunay cell, filled on first use: its circumcentre and what is known of its circumsphere.
// Cells made by later insertions start blank (the info is default-constructed).
struct CellInfo {
  Point centre;
  double radius = 0;
  signed char known = 0;    // centre, radius and inside computed
  signed char inside = 0;   // the circumsphere lies inside the region of the starting images
  signed char empty = -1;   // searched for images left out: 1 none inside, 0 some; -1 not yet
};

// Vertex info: the generator's index for the generator itself, -1 for its images.
using Vb = CGAL::Triangulation_vertex_base_with_info_3<int, K>;
using Cb = CGAL::Triangulation_cell_base_with_info_3<CellInfo, K,
                                                     CGAL::Delaunay_triangulation_cell_base_3<K>>;
using Tds = CGAL::Triangulation_data_structure_3<Vb, Cb>;
using Delaunay = CGAL::Delaunay_triangulation_3<K, Tds>;

constexpr int kImage = -1;
// The sparsest set voronoi_cells() takes: mean spacing / the box's smallest extent.
constexpr double kMaxSpacingOverExtent = 4.0;
// The most periodic images of the base (columns kx, ky) one circumsphere's search may visit.
constexpr double kMaxImageColumns = 4096;

// The generators as the tessellation sees them: x and y wrapped into [0, Lx) x [0, Ly), z wrapped into
// [z_lo, z_hi) when periodic, and the group of isometries that makes the infinite point set.
struct Generators {
  double Lx = 0, Ly = 0, z_lo = 0, z_hi = 0;
  bool periodic_z = false;
  std::vector<Vec3> at;
  std::vector<char> on_wall;  // exactly on a wall: its own mirror image

  double H() const { return z_hi - z_lo; }
  double longer_side() const { return std::max(Lx, Ly); }
  // The height of image k of a generator at z: translated by k periods (mirror false), or
  // reflected across z_lo and then translated by k periods (walls only). The period is 2H between
  // walls (the two reflections compose to a translation by 2H), H when periodic; the reflection
  // across z_hi is computed as 2 z_hi - z.
  double image_z(double z, bool mirror, int k) const {
    if (periodic_z) return z + k * H();
    if (!mirror) return z + 2.0 * k * H();
    return k == 0 ? 2.0 * z_lo - z : k == 1 ? 2.0 * z_hi - z : 2.0 * z_lo - z + 2.0 * k * H();
  }
  double period_z() const { return periodic_z ? H() : 2.0 * H(); }
  // Whether generator i has mirror images: not with z periodic, and not on a wall, where every
  // mirror image is also a translated one (z_lo + k 2H, z_hi + k 2H).
  int mirrors(std::size_t i) const { return !periodic_z && !on_wall[i]; }
  Point image(int i, int kx, int ky, bool mirror, int k) const {
    const Vec3& p = at[i];
    return Point(p.x + kx * Lx, p.y + ky * Ly, image_z(p.z, mirror, k));
  }
};

// One point of the infinite set: generator i moved by (kx Lx, ky Ly) and image (mirror, k) in z.
struct ImageKey {
  int i, kx, ky, k;
  bool mirror;
  friend auto operator<=>(const ImageKey&, const ImageKey&) = default;
};

struct Region {  // where every point of the infinite periodic (mirrored) set is in T from the start
  double lo[3], hi[3];
};

double wrap(double x, double L) {
  double w = x - L * std::floor(x / L);
  if (w >= L) w -= L;  // x slightly below a multiple of L rounds up to L
  return w;
}

// The generators binned over the fundamental box, to find the points of the infinite set inside
// a sphere: the exactness test of a circumsphere that reaches beyond the starting images.
class ImageIndex {
 public:
  explicit ImageIndex(const Generators& g) : g_(g) {
    const std::size_t n = g.at.size();
    const double spacing = std::cbrt(g.Lx * g.Ly * g.H() / static_cast<double>(n));
    n_[0] = std::clamp(static_cast<int>(g.Lx / spacing), 1, 1 << 10);
    n_[1] = std::clamp(static_cast<int>(g.Ly / spacing), 1, 1 << 10);
    n_[2] = std::clamp(static_cast<int>(g.H() / spacing), 1, 1 << 10);
    h_[0] = g.Lx / n_[0];
    h_[1] = g.Ly / n_[1];
    h_[2] = g.H() / n_[2];
    start_.assign(static_cast<std::size_t>(n_[0]) * n_[1] * n_[2] + 1, 0);
    std::vector<int> bin(n);
    for (std::size_t i = 0; i < n; ++i) {
      bin[i] = bin_of(g.at[i]);
      ++start_[bin[i] + 1];
    }
    for (std::size_t b = 1; b < start_.size(); ++b) start_[b] += start_[b - 1];
    items_.resize(n);
    std::vector<int> fill(start_.begin(), start_.end() - 1);
    for (std::size_t i = 0; i < n; ++i) items_[fill[bin[i]]++] = static_cast<int>(i);
  }

  // The point of the infinite set (the generators and all their periodic and mirror images)
  // nearest to c among those inside the sphere (c, R), other than the sphere's own four points
  // `on` (the tetrahedron's vertices, compared bit for bit: they were made by the same
  // arithmetic); none when the sphere is empty. "Inside" is by more than 1e-10 R^2 in squared
  // distance: a point on the sphere, as in a lattice, leaves the tetrahedron Delaunay, so
  // rounding must not count it in.
  std::optional<ImageKey> nearest_inside(const Point& c, double R, const Point* on) const {
    double best = R * R * (1.0 - 1e-10);
    std::optional<ImageKey> out;
    const double Lx = g_.Lx, Ly = g_.Ly, P = g_.period_z();
    const double pad = 1e-9 * (g_.longer_side() + g_.H() + R);
    // A sphere across thousands of periods (a box far emptier than a packing; a wall ~100 periods
    // above the grains): its search alone would take seconds.
    const double columns = (2.0 * R / Lx + 2.0) * (2.0 * R / Ly + 2.0);
    if (columns > kMaxImageColumns)
      throw std::invalid_argument(
          "voronoi: the generators leave so much of the box empty that a cell reaches across more "
          "than " + std::to_string(static_cast<int>(kMaxImageColumns)) +
          " periodic images of the base: a packing should fill its box (check the box: its height "
          "above the grains, its periods)");
    for (int kx = static_cast<int>(std::floor((c.x() - R) / Lx));
         kx <= static_cast<int>(std::floor((c.x() + R) / Lx)); ++kx)
      for (int ky = static_cast<int>(std::floor((c.y() - R) / Ly));
           ky <= static_cast<int>(std::floor((c.y() + R) / Ly)); ++ky)
        for (int mirror = 0; mirror <= (g_.periodic_z ? 0 : 1); ++mirror) {
          // Image k of z is z + k P (translation) or 2 z_lo - z + k P (mirror): the generators
          // whose image k lies within [c.z - R, c.z + R] have z in [z0, z1].
          const double base = mirror ? 2.0 * g_.z_lo : 0.0;
          const double a = mirror ? base - c.z() - R : c.z() - R;
          const double b = mirror ? base - c.z() + R : c.z() + R;
          const int k_lo = static_cast<int>(std::ceil((mirror ? g_.z_lo - b : a - g_.z_hi) / P));
          const int k_hi = static_cast<int>(std::floor((mirror ? g_.z_hi - a : b - g_.z_lo) / P));
          for (int k = k_lo - 1; k <= k_hi + 1; ++k) {
            const double z0 = mirror ? a + k * P : a - k * P, z1 = mirror ? b + k * P : b - k * P;
            const double lo[3] = {c.x() - R - kx * Lx - pad, c.y() - R - ky * Ly - pad,
                                  std::max(z0, g_.z_lo) - pad};
            const double hi[3] = {c.x() + R - kx * Lx + pad, c.y() + R - ky * Ly + pad,
                                  std::min(z1, g_.z_hi) + pad};
            if (lo[2] > hi[2] || lo[0] > Lx || hi[0] < 0 || lo[1] > Ly || hi[1] < 0) continue;
            int b0[3], b1[3];
            for (int d = 0; d < 3; ++d) {
              const double origin = d == 2 ? g_.z_lo : 0.0;
              b0[d] = std::clamp(static_cast<int>(std::floor((lo[d] - origin) / h_[d])), 0, n_[d] - 1);
              b1[d] = std::clamp(static_cast<int>(std::floor((hi[d] - origin) / h_[d])), 0, n_[d] - 1);
            }
            for (int bz = b0[2]; bz <= b1[2]; ++bz)
              for (int by = b0[1]; by <= b1[1]; ++by)
                for (int bx = b0[0]; bx <= b1[0]; ++bx) {
                  const int bin = (bz * n_[1] + by) * n_[0] + bx;
                  for (int t = start_[bin]; t < start_[bin + 1]; ++t) {
                    const int i = items_[t];
                    if (mirror && !g_.mirrors(i)) continue;
                    const Point q = g_.image(i, kx, ky, mirror, k);
                    const double r2 = CGAL::squared_distance(q, c);
                    if (r2 >= best) continue;
                    if (q == on[0] || q == on[1] || q == on[2] || q == on[3]) continue;
                    best = r2;
                    out = ImageKey{i, kx, ky, k, mirror != 0};
                  }
                }
          }
        }
    return out;
  }

 private:
  int bin_of(const Vec3& p) const {
    const int bx = std::clamp(static_cast<int>(p.x / h_[0]), 0, n_[0] - 1);
    const int by = std::clamp(static_cast<int>(p.y / h_[1]), 0, n_[1] - 1);
    const int bz = std::clamp(static_cast<int>((p.z - g_.z_lo) / h_[2]), 0, n_[2] - 1);
    return (bz * n_[1] + by) * n_[0] + bx;
  }

  const Generators& g_;
  int n_[3];
  double h_[3];
  std::vector<int> start_, items_;
};

struct Attempt {
  bool exact = false;  // false: a generator lay on the hull of T (a margin far too thin)
  std::vector<double> volumes;
  std::size_t points = 0, images_added = 0;
  int rounds = 0;
};

// The tessellation of the generators, their images within the margins (the region), and every
// further image that a circumsphere around a generator turns out to contain.
[[noreturn]] void too_sparse(std::size_t n, std::size_t points) {
  throw std::invalid_argument("voronoi: the " + std::to_string(n) +
                              " generator(s) leave so much of the box empty that their cells need more "
                              "than " + std::to_string(points) +
                              " periodic and mirror images: a packing should fill its box (check "
                              "the box: its height above the grains, its periods)");
}

// `budget`: the most points (generators and images) the tessellation may hold.
Attempt tessellate(const Generators& gen, double m_xy, double m_z, const ImageIndex& index,
                   std::size_t budget) {
  const std::size_t n = gen.at.size();
  const double Lx = gen.Lx, Ly = gen.Ly;
  const Region reg{{-m_xy, -m_xy, gen.z_lo - m_z}, {Lx + m_xy, Ly + m_xy, gen.z_hi + m_z}};
  std::vector<std::pair<Point, int>> pts;
  pts.reserve(n * 2);
  const double P = gen.period_z();
  std::vector<double> zs;
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3& g = gen.at[i];
    const int kx0 = static_cast<int>(std::ceil((reg.lo[0] - g.x) / Lx));
    const int kx1 = static_cast<int>(std::floor((reg.hi[0] - g.x) / Lx));
    const int ky0 = static_cast<int>(std::ceil((reg.lo[1] - g.y) / Ly));
    const int ky1 = static_cast<int>(std::floor((reg.hi[1] - g.y) / Ly));
    const int kz = static_cast<int>(std::ceil((reg.hi[2] - reg.lo[2]) / P)) + 1;
    // The heights of the images within the region.
    zs.assign(1, g.z);
    for (int k = -kz; k <= kz; ++k)
      for (int mirror = 0; mirror <= gen.mirrors(i); ++mirror) {
        if (k == 0 && !mirror) continue;
        const double w = gen.image_z(g.z, mirror, k);
        if (w >= reg.lo[2] && w <= reg.hi[2] && w != g.z) zs.push_back(w);
      }
    for (int ky = ky0; ky <= ky1; ++ky)
      for (int kx = kx0; kx <= kx1; ++kx)
        for (std::size_t t = 0; t < zs.size(); ++t) {
          const bool self = kx == 0 && ky == 0 && t == 0;
          pts.emplace_back(Point(g.x + kx * Lx, g.y + ky * Ly, zs[t]),
                           self ? static_cast<int>(i) : kImage);
        }
  }

  if (pts.size() > budget) too_sparse(n, budget);
  Delaunay T;
  T.insert(pts.begin(), pts.end());  // spatially sorted by CGAL, each insertion hinted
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

  const double slack = 1e-9 * (gen.longer_side() + gen.H() + m_xy + m_z);
  const auto info = [&](Delaunay::Cell_handle c) -> CellInfo& {
    CellInfo& d = c->info();
    if (!d.known) {
      const Point& a = c->vertex(0)->point();
      d.centre = CGAL::circumcenter(a, c->vertex(1)->point(), c->vertex(2)->point(),
                                    c->vertex(3)->point());
      d.radius = std::sqrt(CGAL::squared_distance(d.centre, a));
      bool in = true;
      for (int k = 0; k < 3; ++k)
        in = in && d.centre[k] - d.radius >= reg.lo[k] + slack &&
             d.centre[k] + d.radius <= reg.hi[k] - slack;
      d.inside = in;
      d.known = 1;
    }
    return d;
  };

  Attempt out;
  out.volumes.assign(n, 0.0);
  // The cell of generator p is exact when every Delaunay tetrahedron incident to p is a Delaunay
  // tetrahedron of the infinite set: its circumsphere holds no point of it. A circumsphere inside
  // the region holds none (every point there is in T, and T is Delaunay); one reaching beyond it
  // is searched for the points left out (ImageIndex), and the one nearest its centre is inserted.
  // Then the generators whose stars changed -- the neighbours of the new points -- are checked
  // (and their volumes computed) again, until no circumsphere holds a missing point. A
  // circumsphere larger than the box (near the hull of T, with a margin far too thin) asks
  // for a wider margin instead, as does a point found inside that T already holds (rounding in a
  // sliver).
  //
  // Volume: the face of p's cell dual to the Delaunay edge (p, q) is the polygon of the
  // circumcentres C_k of the tetrahedra around the edge, in the plane bisecting pq, whose foot
  // from p is the midpoint M. The pyramid from p on it has volume
  //   (1/6) sum_k det(C_k - M, C_k+1 - M, M - p),
  // all terms taken in one sense of rotation around the oriented edge p -> q (a term may be
  // negative when M lies outside the polygon; the sum is not). CGAL's next_around_edge(i, j)
  // gives, in every cell, the neighbour that follows it in one and the same sense around the
  // oriented edge (v_i, v_j), so the cell volume is the sum over the cells c incident to p and
  // the three edges (p, q) of c of det(C(c) - M, C(next) - M, M - p) / 6, up to one global sign.
  const double huge = gen.longer_side() + gen.H();
  std::vector<int> work(n);
  for (std::size_t i = 0; i < n; ++i) work[i] = static_cast<int>(i);
  std::vector<Delaunay::Cell_handle> cells;
  std::vector<Delaunay::Vertex_handle> adjacent;
  std::vector<std::pair<ImageKey, int>> missing;  // the point and the generator that found it
  std::vector<char> again(n, 0);
  while (!work.empty()) {
    ++out.rounds;
    missing.clear();
    for (int i : work) {
      const auto v = vertex_of[i];
      const Point& p = v->point();
      cells.clear();
      T.incident_cells(v, std::back_inserter(cells));
      for (auto c : cells) {
        if (T.is_infinite(c)) return out;  // on the hull: not exact
        CellInfo& d = info(c);
        if (d.inside || d.empty >= 0) continue;
        if (d.radius > huge) return out;
        const Point on[4] = {c->vertex(0)->point(), c->vertex(1)->point(),
                             c->vertex(2)->point(), c->vertex(3)->point()};
        const std::optional<ImageKey> key = index.nearest_inside(d.centre, d.radius, on);
        d.empty = !key;
        if (key) missing.emplace_back(*key, i);
      }
      double six_v = 0.0;
      for (auto c : cells) {
        const Vector centre = info(c).centre - CGAL::ORIGIN;
        const int ip = c->index(v);
        for (int j = 0; j < 4; ++j) {
          if (j == ip) continue;
          const auto next = c->neighbor(Delaunay::next_around_edge(ip, j));
          const Point m = CGAL::midpoint(p, c->vertex(j)->point());
          six_v += CGAL::determinant(centre - (m - CGAL::ORIGIN), info(next).centre - m, m - p);
        }
      }
      out.volumes[i] = (gen.on_wall[i] ? 0.5 : 1.0) * std::abs(six_v) / 6.0;
    }
    std::sort(missing.begin(), missing.end());
    missing.erase(std::unique(missing.begin(), missing.end(),
                              [](const auto& a, const auto& b) { return a.first == b.first; }),
                  missing.end());
    work.clear();
    for (const auto& [key, near] : missing) {
      const std::size_t before = T.number_of_vertices();
      const auto v = T.insert(gen.image(key.i, key.kx, key.ky, key.mirror, key.k), vertex_of[near]);
      if (T.number_of_vertices() == before) return out;  // it was there: not a missing point
      v->info() = kImage;
      ++out.images_added;
      if (T.number_of_vertices() > budget) too_sparse(n, budget);
      adjacent.clear();
      T.finite_adjacent_vertices(v, std::back_inserter(adjacent));
      for (auto a : adjacent)
        if (a->info() >= 0 && !again[a->info()]) {
          again[a->info()] = 1;
          work.push_back(a->info());
        }
    }
    for (int i : work) again[i] = 0;
  }
  out.points = T.number_of_vertices();
  out.exact = true;
  return out;
}

}  // namespace

double default_voronoi_margin(std::size_t n, double side_x, double side_y, double z_lo,
                              double z_hi, double at_least) {
  if (n == 0) return at_least;
  const double spacing = std::cbrt(side_x * side_y * (z_hi - z_lo) / static_cast<double>(n));
  return std::max(1.5 * spacing, at_least);
}

VoronoiCells voronoi_cells(std::span<const Vec3> generators, double side_x, double side_y,
                           double z_lo, double z_hi, const VoronoiOptions& options) {
  if (!(side_x > 0.0) || !std::isfinite(side_x) || !(side_y > 0.0) || !std::isfinite(side_y))
    throw std::invalid_argument("voronoi: the base's sides must be positive");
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
  // A set much sparser than its box: its cells reach across many periods (or between the walls
  // many times), and the images they need grow as the cube of the ratio. Refused beyond 4 times
  // the smallest extent, before any work (the budgets below bound what gets past).
  {
    const double extent = std::min({side_x, side_y, z_hi - z_lo});
    const double volume = side_x * side_y * (z_hi - z_lo);
    const double spacing = std::cbrt(volume / static_cast<double>(generators.size()));
    if (spacing > kMaxSpacingOverExtent * extent) {
      std::ostringstream m;
      m << std::setprecision(4) << "voronoi: " << generators.size()
        << " generator(s) are too sparse for the box: their mean spacing " << spacing
        << " is more than " << kMaxSpacingOverExtent << " times its smallest extent " << extent
        << " (x period, y period or height), so every cell would reach across many periods";
      throw std::invalid_argument(m.str());
    }
  }
  const double m = options.margin.value_or(
      default_voronoi_margin(generators.size(), side_x, side_y, z_lo, z_hi, options.margin_at_least));
  if (!(m > 0.0) || !std::isfinite(m)) throw std::invalid_argument("voronoi: margin must be > 0");
  Generators gen;
  gen.Lx = side_x;
  gen.Ly = side_y;
  gen.z_lo = z_lo;
  gen.z_hi = z_hi;
  gen.periodic_z = options.periodic_z;
  gen.at.resize(generators.size());
  gen.on_wall.assign(generators.size(), 0);
  for (std::size_t i = 0; i < generators.size(); ++i) {
    const Vec3& g = generators[i];
    const double z = gen.periodic_z ? z_lo + wrap(g.z - z_lo, z_hi - z_lo) : g.z;
    gen.at[i] = {wrap(g.x, side_x), wrap(g.y, side_y), z};
    gen.on_wall[i] = !gen.periodic_z && (z == z_lo || z == z_hi);
  }
  const ImageIndex index(gen);
  // A packing's tessellation holds about twice its generators (the settled bed: 3166 points for
  // 1671 generators); a set that leaves most of its box empty needs images without end.
  const std::size_t budget = std::max<std::size_t>(100000, 100 * generators.size());
  double margin = m;
  // Between walls, the mirror images of the lowest and highest generators close the hull of T
  // below and above them: the margin in z starts wide enough to hold them (a box far higher than
  // its pack would otherwise grow both margins until it did, and the one in x and y with it).
  double margin_z = m;
  if (!gen.periodic_z) {
    double lowest = gen.at[0].z, highest = gen.at[0].z;
    for (const Vec3& g : gen.at) lowest = std::min(lowest, g.z), highest = std::max(highest, g.z);
    // Only gaps wider than the usual margin widen it (a little more than the gap: the mirror
    // image lies 2 gaps from its generator, 1 gap beyond the wall).
    margin_z = std::max({m, 1.01 * (highest > z_hi - m ? 0.0 : z_hi - highest),
                         1.01 * (lowest < z_lo + m ? 0.0 : lowest - z_lo)});
  }
  // A generator on the hull of T (no image around it on some side) needs a wider start.
  const double cap = 4.0 * (gen.longer_side() + (z_hi - z_lo)) + m;
  for (;;) {
    ++out.attempts;
    Attempt a = tessellate(gen, margin, margin_z, index, budget);
    out.points = a.points;
    out.images_added = a.images_added;
    out.rounds = a.rounds;
    if (a.exact) {
      out.volumes = std::move(a.volumes);
      out.margin_xy = margin;
      out.margin_z = margin_z;
      return out;
    }
    if (margin > cap) throw std::runtime_error("voronoi: no margin makes the cells exact (bug)");
    margin *= 1.5;
    margin_z *= 1.5;
  }
}

}  // namespace taplab::observables
