// Spatial bookkeeping: a cell grid periodic in x and y, and the Verlet neighbour list built from it
// with per-contact shear history that survives rebuilds (ARCHITECTURE.md, "The engine inside").
#pragma once

#include <cmath>
#include <cstdint>
#include <span>
#include <vector>

#include "engine/vec3.hpp"

namespace taplab::engine {

// Bins points into cells of side >= cell_min; x and y periodic with periods Lx and Ly (the
// engine's bases are square: one L for both), z bounded. Positions need not lie in [0, Lx) x
// [0, Ly): they are wrapped for binning only.
class CellGrid {
 public:
  void build(std::span<const Vec3> pos, double Lx, double Ly, double cell_min);
  void build(std::span<const Vec3> pos, double L, double cell_min) { build(pos, L, L, cell_min); }

  // Calls f(j, kx, ky) for every grain j and every periodic image of it (j's stored position plus
  // (kx Lx, ky Ly)) that may lie within `reach` of p along every axis. Candidates only: the caller
  // tests the distance. Each (j, image) is visited at most once.
  template <class F>
  void for_each_near(const Vec3& p, double reach, F&& f) const;
  // The same candidates cell by cell, in the same order: f(k0, k1, ox, oy) for each cell and
  // image, where the slots k in [k0, k1) hold grain item(k) at item_pos(k) (its stored position),
  // whose image is item_pos(k) + ((ox - item_wrap_x(k)) Lx, (oy - item_wrap_y(k)) Ly). For loops
  // that test every candidate without a branch (the slots are contiguous arrays).
  template <class F>
  void for_each_cell_near(const Vec3& p, double reach, F&& f) const;
  int item(int k) const { return items_[static_cast<std::size_t>(k)]; }
  const Vec3& item_pos(int k) const { return item_pos_[static_cast<std::size_t>(k)]; }
  std::int32_t item_wrap_x(int k) const { return item_wrap_x_[static_cast<std::size_t>(k)]; }
  std::int32_t item_wrap_y(int k) const { return item_wrap_y_[static_cast<std::size_t>(k)]; }

  // The grid never has more cells than this many per point (and 4096).
  static constexpr double kMaxCellsPerPoint = 64;

  double period_x() const { return Lx_; }
  double period_y() const { return Ly_; }

 private:
  double Lx_ = 0, Ly_ = 0, cell_x_ = 0, cell_y_ = 0, cell_z_ = 0, zmin_ = 0;
  int nx_ = 1, ny_ = 1, nz_ = 1;
  std::vector<int> cell_start_;  // CSR over cells
  std::vector<int> items_;       // grain indices, by cell
  std::vector<std::int32_t> wrap_x_, wrap_y_;  // floor(x / Lx), floor(y / Ly) of each grain
  // The same per slot of items_ (in cell order), with the stored positions.
  std::vector<Vec3> item_pos_;
  std::vector<std::int32_t> item_wrap_x_, item_wrap_y_;

  int cell_index(int cx, int cy, int cz) const { return (cz * ny_ + cy) * nx_ + cx; }
};

template <class F>
void CellGrid::for_each_near(const Vec3& p, double reach, F&& f) const {
  for_each_cell_near(p, reach, [&](int k0, int k1, int ox, int oy) {
    for (int k = k0; k < k1; ++k) {
      const int j = items_[static_cast<std::size_t>(k)];
      f(j, ox - wrap_x_[static_cast<std::size_t>(j)], oy - wrap_y_[static_cast<std::size_t>(j)]);
    }
  });
}

template <class F>
void CellGrid::for_each_cell_near(const Vec3& p, double reach, F&& f) const {
  const double px = p.x - Lx_ * std::floor(p.x / Lx_);
  const double py = p.y - Ly_ * std::floor(p.y / Ly_);
  const int pwx = static_cast<int>(std::floor(p.x / Lx_));
  const int pwy = static_cast<int>(std::floor(p.y / Ly_));
  int cx = std::min(nx_ - 1, static_cast<int>(px / cell_x_));
  int cy = std::min(ny_ - 1, static_cast<int>(py / cell_y_));
  const int mx = static_cast<int>(std::ceil(reach / cell_x_));
  const int my = static_cast<int>(std::ceil(reach / cell_y_));
  const int czlo = std::max(0, static_cast<int>(std::floor((p.z - reach - zmin_) / cell_z_)));
  const int czhi = std::min(nz_ - 1, static_cast<int>(std::floor((p.z + reach - zmin_) / cell_z_)));
  if (czlo > czhi) return;
  // When the reach spans the whole period, every image offset is enumerated explicitly.
  for (int dy = -my; dy <= my; ++dy) {
    const int ry = cy + dy;
    const int wy = static_cast<int>(std::floor(static_cast<double>(ry) / ny_));
    const int ccy = ry - wy * ny_;
    for (int dx = -mx; dx <= mx; ++dx) {
      const int rx = cx + dx;
      const int wx = static_cast<int>(std::floor(static_cast<double>(rx) / nx_));
      const int ccx = rx - wx * nx_;
      for (int cz = czlo; cz <= czhi; ++cz) {
        const int c = cell_index(ccx, ccy, cz);
        f(cell_start_[c], cell_start_[c + 1], wx + pwx, wy + pwy);
      }
    }
  }
}

// Half list of pairs (i, j) closer than the cutoff at build time. Mobile grains are [0, n_mobile),
// frozen grains [n_mobile, n). Pairs between two mobile grains have i < j; pairs with a frozen
// grain are kept apart, since only i feels them. Frozen-frozen pairs are never listed.
struct PairList {
  std::vector<int> start;          // CSR over i: entries start[i] .. start[i+1]
  std::vector<int> j;
  std::vector<std::int32_t> kx, ky;  // periodic image of j: x_j + (kx L, ky L)
  // Tangential spring per pair [cm] (only with shear history), one array per component: the
  // contact kernel reads and writes them in vector registers.
  std::vector<double> shear_x, shear_y, shear_z;
  bool has_shear() const { return !shear_x.empty(); }
  Vec3 shear(std::size_t k) const { return {shear_x[k], shear_y[k], shear_z[k]}; }
  void set_shear(std::size_t k, const Vec3& s) { shear_x[k] = s.x; shear_y[k] = s.y; shear_z[k] = s.z; }
  // The same entries for the pair loop, which runs over k without the CSR: i of each entry.
  std::vector<int> owner;
  // Mobile-mobile list only: for each mobile grain g, the entries in which g is j, in increasing
  // k (a transpose of the CSR), so that each grain sums its forces itself, in a fixed order.
  std::vector<int> in_start, in_k;
  std::size_t size() const { return j.size(); }
};

class NeighborList {
 public:
  // Rebuilds both lists from the positions; when `history` is set, the shear of every pair that
  // was listed before is carried over (a contact keeps its spring across rebuilds).
  void build(std::span<const Vec3> pos, int n_mobile, double L, double cutoff, double skin,
             bool history);

  // The list is stale once a mobile grain has moved more than half the skin since the last
  // build (|x - positions_at_build()[i]|^2 > half_skin2(), which the integrator tests as it moves
  // each grain), or when the grain is past built_count() (a list never built is stale).
  const Vec3* positions_at_build() const { return at_build_.data(); }
  std::size_t built_count() const { return at_build_.size(); }
  double half_skin2() const { return half_skin2_; }

  PairList mobile;  // mobile-mobile
  PairList frozen;  // mobile-frozen
  std::int64_t builds = 0;

 private:
  std::vector<Vec3> at_build_;
  double half_skin2_ = 0;
  CellGrid grid_;
};

}  // namespace taplab::engine
