#include "engine/neighbors.hpp"

#include <algorithm>
#include <cassert>
#include <numeric>

namespace taplab::engine {

void CellGrid::build(std::span<const Vec3> pos, double Lx, double Ly, double cell_min) {
  assert(Lx > 0 && Ly > 0 && cell_min > 0);
  Lx_ = Lx;
  Ly_ = Ly;
  double zmin = 0, zmax = 0;
  if (!pos.empty()) {
    zmin = zmax = pos[0].z;
    for (const auto& p : pos) { zmin = std::min(zmin, p.z); zmax = std::max(zmax, p.z); }
  }
  zmin_ = zmin;
  // Cells of cell_min, unless that makes more than kMaxCellsPerPoint cells a point (a long thin
  // base, a short reach in a sparse set: a user's packing, never a scene): then larger cells,
  // which find the same candidates (the search reaches as many cells out as it needs).
  double cell = cell_min;
  const double limit = std::max(4096.0, kMaxCellsPerPoint * static_cast<double>(pos.size()));
  auto cells_of = [&](double c) {
    return std::max(1.0, std::floor(Lx / c)) * std::max(1.0, std::floor(Ly / c)) *
           (std::floor((zmax - zmin) / c) + 1);
  };
  while (!(cells_of(cell) <= limit)) cell *= 2;
  nx_ = std::max(1, static_cast<int>(std::floor(Lx / cell)));
  ny_ = std::max(1, static_cast<int>(std::floor(Ly / cell)));
  cell_x_ = Lx / nx_;
  cell_y_ = Ly / ny_;
  cell_z_ = cell;
  nz_ = std::max(1, static_cast<int>(std::floor((zmax - zmin) / cell)) + 1);
  const std::size_t ncell = static_cast<std::size_t>(nx_) * ny_ * nz_;
  cell_start_.assign(ncell + 1, 0);
  items_.resize(pos.size());
  wrap_x_.resize(pos.size());
  wrap_y_.resize(pos.size());
  std::vector<int> cell_of(pos.size());
  for (std::size_t i = 0; i < pos.size(); ++i) {
    const double fx = std::floor(pos[i].x / Lx), fy = std::floor(pos[i].y / Ly);
    wrap_x_[i] = static_cast<std::int32_t>(fx);
    wrap_y_[i] = static_cast<std::int32_t>(fy);
    const double wx = pos[i].x - Lx * fx, wy = pos[i].y - Ly * fy;
    const int cx = std::min(nx_ - 1, static_cast<int>(wx / cell_x_));
    const int cy = std::min(ny_ - 1, static_cast<int>(wy / cell_y_));
    const int cz = std::min(nz_ - 1, static_cast<int>((pos[i].z - zmin) / cell_z_));
    cell_of[i] = cell_index(cx, cy, cz);
    ++cell_start_[cell_of[i] + 1];
  }
  std::partial_sum(cell_start_.begin(), cell_start_.end(), cell_start_.begin());
  std::vector<int> fill(cell_start_.begin(), cell_start_.end() - 1);
  item_pos_.resize(pos.size());
  item_wrap_x_.resize(pos.size());
  item_wrap_y_.resize(pos.size());
  for (std::size_t i = 0; i < pos.size(); ++i) {
    const auto k = static_cast<std::size_t>(fill[cell_of[i]]++);
    items_[k] = static_cast<int>(i);
    item_pos_[k] = pos[i];
    item_wrap_x_[k] = wrap_x_[i];
    item_wrap_y_[k] = wrap_y_[i];
  }
}

namespace {

struct Entry {
  int j;
  std::int32_t kx, ky;
};

// Carries the shear of pairs present in `old` over to `fresh` (both sorted by j within each i).
void carry_history(const PairList& old, PairList& fresh, int n_mobile) {
  fresh.shear_x.assign(fresh.size(), 0.0);
  fresh.shear_y.assign(fresh.size(), 0.0);
  fresh.shear_z.assign(fresh.size(), 0.0);
  if (!old.has_shear() || old.start.size() != fresh.start.size()) return;
  for (int i = 0; i < n_mobile; ++i) {
    int a = old.start[i];
    const int a_end = old.start[i + 1];
    for (int b = fresh.start[i]; b < fresh.start[i + 1] && a < a_end; ++b) {
      while (a < a_end && old.j[a] < fresh.j[b]) ++a;
      if (a < a_end && old.j[a] == fresh.j[b]) fresh.set_shear(b, old.shear(a));
    }
  }
}

}  // namespace

void NeighborList::build(std::span<const Vec3> pos, int n_mobile, double L, double cutoff,
                         double skin, bool history) {
  grid_.build(pos, L, cutoff);
  const double cut2 = cutoff * cutoff;
  PairList next_mobile, next_frozen;
  next_mobile.start.assign(static_cast<std::size_t>(n_mobile) + 1, 0);
  next_frozen.start.assign(static_cast<std::size_t>(n_mobile) + 1, 0);
  std::vector<Entry> near_mobile, near_frozen;
  for (int i = 0; i < n_mobile; ++i) {
    near_mobile.clear();
    near_frozen.clear();
    const Vec3 p = pos[i];
    grid_.for_each_near(p, cutoff, [&](int j, std::int32_t kx, std::int32_t ky) {
      if (j == i || (j < n_mobile && j < i)) return;
      const Vec3 d{p.x - (pos[j].x + kx * L), p.y - (pos[j].y + ky * L), p.z - pos[j].z};
      if (norm2(d) >= cut2) return;
      (j < n_mobile ? near_mobile : near_frozen).push_back({j, kx, ky});
    });
    auto by_j = [](const Entry& a, const Entry& b) { return a.j < b.j; };
    std::sort(near_mobile.begin(), near_mobile.end(), by_j);
    std::sort(near_frozen.begin(), near_frozen.end(), by_j);
    for (const auto& e : near_mobile) {
      next_mobile.j.push_back(e.j); next_mobile.kx.push_back(e.kx); next_mobile.ky.push_back(e.ky);
    }
    for (const auto& e : near_frozen) {
      next_frozen.j.push_back(e.j); next_frozen.kx.push_back(e.kx); next_frozen.ky.push_back(e.ky);
    }
    next_mobile.start[i + 1] = static_cast<int>(next_mobile.j.size());
    next_frozen.start[i + 1] = static_cast<int>(next_frozen.j.size());
  }
  for (PairList* pl : {&next_mobile, &next_frozen}) {
    pl->owner.resize(pl->size());
    for (int i = 0; i < n_mobile; ++i)
      for (int k = pl->start[i]; k < pl->start[i + 1]; ++k) pl->owner[k] = i;
  }
  // Transpose of the mobile list by counting sort over j: stable, so each row is in k order.
  next_mobile.in_start.assign(static_cast<std::size_t>(n_mobile) + 1, 0);
  for (int jj : next_mobile.j) ++next_mobile.in_start[jj + 1];
  std::partial_sum(next_mobile.in_start.begin(), next_mobile.in_start.end(),
                   next_mobile.in_start.begin());
  next_mobile.in_k.resize(next_mobile.size());
  {
    std::vector<int> fill(next_mobile.in_start.begin(), next_mobile.in_start.end() - 1);
    for (std::size_t k = 0; k < next_mobile.size(); ++k)
      next_mobile.in_k[fill[next_mobile.j[k]]++] = static_cast<int>(k);
  }
  if (history) {
    carry_history(mobile, next_mobile, n_mobile);
    carry_history(frozen, next_frozen, n_mobile);
  }
  mobile = std::move(next_mobile);
  frozen = std::move(next_frozen);
  at_build_.assign(pos.begin(), pos.begin() + n_mobile);
  half_skin2_ = 0.25 * skin * skin;
  ++builds;
}

}  // namespace taplab::engine
