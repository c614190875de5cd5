#include "engine/protocol.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <sstream>
#include <stdexcept>
#include <string>

namespace taplab::engine {

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// Points in the periodic square [0, L)^2 binned for nearest-distance queries.
class Disks2D {
 public:
  Disks2D(double side, double cell) : L_(side) {
    n_ = std::max(1, static_cast<int>(std::floor(side / cell)));
    cell_ = side / n_;
    bins_.resize(static_cast<std::size_t>(n_) * n_);
  }
  void add(double x, double y) {
    x = wrap(x); y = wrap(y);
    pts_.push_back({x, y, 0});
    bins_[bin(x, y)].push_back(static_cast<int>(pts_.size()) - 1);
  }
  // Smallest squared distance from (x, y) to any point (minimum image), looking `reach` cells out.
  double min_dist2(double x, double y, int reach = 2) const {
    x = wrap(x); y = wrap(y);
    const int cx = std::min(n_ - 1, static_cast<int>(x / cell_));
    const int cy = std::min(n_ - 1, static_cast<int>(y / cell_));
    double best = std::numeric_limits<double>::infinity();
    for (int dy = -reach; dy <= reach; ++dy)
      for (int dx = -reach; dx <= reach; ++dx) {
        const int bx = ((cx + dx) % n_ + n_) % n_, by = ((cy + dy) % n_ + n_) % n_;
        for (int k : bins_[static_cast<std::size_t>(by) * n_ + bx]) {
          const double ddx = image(pts_[k].x - x), ddy = image(pts_[k].y - y);
          best = std::min(best, ddx * ddx + ddy * ddy);
        }
      }
    return best;
  }
  // Every periodic image of every point within `radius` of point i (i's own images included,
  // i itself not), as (index, offset from i). All images, not only the nearest: on a base
  // narrower than 2 radius, a triangle of the floor may use a farther image of a grain.
  struct Image {
    int k;
    double dx, dy;
  };
  std::vector<Image> near(int i, double radius) const {
    std::vector<Image> out;
    const int reach = static_cast<int>(std::ceil(radius / cell_));
    const double x = pts_[i].x, y = pts_[i].y;
    const int cx = std::min(n_ - 1, static_cast<int>(x / cell_));
    const int cy = std::min(n_ - 1, static_cast<int>(y / cell_));
    for (int dy = -reach; dy <= reach; ++dy)
      for (int dx = -reach; dx <= reach; ++dx) {
        // Bin cx + dx is bin bx of the image wx periods over: each (point, image) once.
        const int wx = static_cast<int>(std::floor(static_cast<double>(cx + dx) / n_));
        const int wy = static_cast<int>(std::floor(static_cast<double>(cy + dy) / n_));
        const int bx = cx + dx - wx * n_, by = cy + dy - wy * n_;
        for (int k : bins_[static_cast<std::size_t>(by) * n_ + bx]) {
          if (k == i && wx == 0 && wy == 0) continue;
          const double ddx = pts_[k].x + wx * L_ - x, ddy = pts_[k].y + wy * L_ - y;
          if (ddx * ddx + ddy * ddy < radius * radius) out.push_back({k, ddx, ddy});
        }
      }
    std::sort(out.begin(), out.end(), [](const Image& a, const Image& b) {
      if (a.k != b.k) return a.k < b.k;
      return a.dx != b.dx ? a.dx < b.dx : a.dy < b.dy;
    });
    return out;
  }
  const std::vector<Vec3>& points() const { return pts_; }
  double wrap(double u) const { return u - L_ * std::floor(u / L_); }
  double image(double du) const { return du - L_ * std::round(du / L_); }

 private:
  std::size_t bin(double x, double y) const {
    const int cx = std::min(n_ - 1, static_cast<int>(x / cell_));
    const int cy = std::min(n_ - 1, static_cast<int>(y / cell_));
    return static_cast<std::size_t>(cy) * n_ + cx;
  }
  double L_, cell_;
  int n_;
  std::vector<Vec3> pts_;
  std::vector<std::vector<int>> bins_;
};

// Circumcentre of the triangle (a, b, c) in the plane, or false when degenerate.
bool circumcentre(double ax, double ay, double bx, double by, double cx, double cy, double& ox,
                  double& oy) {
  const double d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by));
  if (std::abs(d) < 1e-14) return false;
  const double a2 = ax * ax + ay * ay, b2 = bx * bx + by * by, c2 = cx * cx + cy * cy;
  ox = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d;
  oy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d;
  return true;
}

// Calls f(x, y) at the circumcentre of every triple of points (periodic images included) pairwise
// closer than `span`; each triple at least once, from the image of its lowest-numbered point.
template <class F>
void for_each_vertex(const Disks2D& disks, double span, F&& f) {
  const auto& p = disks.points();
  for (int i = 0; i < static_cast<int>(p.size()); ++i) {
    const auto nb = disks.near(i, span);
    for (std::size_t a = 0; a < nb.size(); ++a)
      for (std::size_t b = a + 1; b < nb.size(); ++b) {
        if (nb[a].k < i || nb[b].k < i) continue;
        const double jx = nb[a].dx, jy = nb[a].dy, kx = nb[b].dx, ky = nb[b].dy;
        if ((jx - kx) * (jx - kx) + (jy - ky) * (jy - ky) >= span * span) continue;
        double ox, oy;
        if (circumcentre(0, 0, jx, jy, kx, ky, ox, oy)) f(p[i].x + ox, p[i].y + oy);
      }
  }
}

}  // namespace

std::vector<Vec3> make_rough_floor(double side, double d, Random& rng) {
  const double tol = 1e-3 * d;  // floor grains may overlap by at most this much
  const double min2 = (d - tol) * (d - tol);
  Disks2D disks(side, d);
  // Random sequential addition until many attempts in a row fail.
  int failures = 0;
  const int max_failures = 2000 + static_cast<int>(50 * side * side / (d * d));
  while (failures < max_failures) {
    const double x = rng.uniform(0, side), y = rng.uniform(0, side);
    if (disks.min_dist2(x, y) >= d * d) { disks.add(x, y); failures = 0; }
    else ++failures;
  }
  // Fill what random addition missed: first a scan on a fine grid, then every Voronoi vertex
  // (where the distance to the nearest centre is largest) that still leaves room for a grain.
  const int grid = static_cast<int>(std::ceil(side / (0.1 * d)));
  for (int gy = 0; gy < grid; ++gy)
    for (int gx = 0; gx < grid; ++gx) {
      const double x = (gx + 0.5) * side / grid, y = (gy + 0.5) * side / grid;
      if (disks.min_dist2(x, y) >= d * d) disks.add(x, y);
    }
  for (int pass = 0; pass < 100; ++pass) {
    std::vector<std::pair<double, double>> holes;
    for_each_vertex(disks, 2.5 * d, [&](double x, double y) {
      if (disks.min_dist2(x, y, 3) >= min2) holes.emplace_back(x, y);
    });
    if (holes.empty()) break;
    int added = 0;
    for (const auto& [x, y] : holes)
      if (disks.min_dist2(x, y, 3) >= min2) { disks.add(x, y); ++added; }
    if (added == 0) break;
  }
  std::vector<Vec3> floor;
  floor.reserve(disks.points().size());
  for (const auto& p : disks.points()) floor.push_back({p.x, p.y, 0.5 * d});
  return floor;
}

double largest_floor_gap(std::span<const Vec3> floor, double side, double d) {
  Disks2D disks(side, d);
  for (const auto& p : floor) disks.add(p.x, p.y);
  double largest2 = 0;
  for_each_vertex(disks, 2.5 * d, [&](double x, double y) {
    largest2 = std::max(largest2, disks.min_dist2(x, y, 3));
  });
  // A hole larger than the vertex search spans is seen by a coarse scan.
  const int grid = static_cast<int>(std::ceil(side / (0.25 * d)));
  for (int gy = 0; gy < grid; ++gy)
    for (int gx = 0; gx < grid; ++gx) {
      const double x = (gx + 0.5) * side / grid, y = (gy + 0.5) * side / grid;
      const double m2 = disks.min_dist2(x, y, 3);
      if (m2 > 1.2 * 1.2 * d * d) largest2 = std::max(largest2, m2);
    }
  return std::sqrt(largest2);
}

std::vector<Vec3> make_dense_pack(int count, double side, double d, std::span<const Vec3> floor,
                                  Random& rng, double fraction, double tolerance, int max_sweeps) {
  if (count < 1 || !(side > 0) || !(d > 0) || !(fraction > 0 && fraction < 0.74))
    throw std::invalid_argument("make_dense_pack: needs count >= 1, side, d > 0, 0 < fraction < 0.74");
  const double height = count * (std::numbers::pi / 6 * d * d * d) / (fraction * side * side);
  std::vector<Vec3> x;
  x.reserve(static_cast<std::size_t>(count) + floor.size());
  for (int i = 0; i < count; ++i)
    x.push_back({rng.uniform(0, side), rng.uniform(0, side), d + rng.uniform(0, height)});
  x.insert(x.end(), floor.begin(), floor.end());
  CellGrid grid;
  const double d2 = d * d;
  for (int sweep = 0; sweep < max_sweeps; ++sweep) {
    grid.build(x, side, d);
    double worst = 0;
    // Gauss-Seidel: a correction is applied at once, so later pairs of the sweep see it.
    for (int i = 0; i < count; ++i)
      grid.for_each_near(x[i], d, [&](int j, std::int32_t kx, std::int32_t ky) {
        if (j <= i) return;  // each pair once (floor grains come after the mobile ones)
        const Vec3 delta{x[j].x + kx * side - x[i].x, x[j].y + ky * side - x[i].y, x[j].z - x[i].z};
        const double r2 = norm2(delta);
        if (!(r2 < d2) || r2 == 0) return;
        const double r = std::sqrt(r2), overlap = d - r;
        worst = std::max(worst, overlap);
        const Vec3 u = delta * (1.01 * overlap / r);  // a little more than the overlap: converges
        if (j < count) {
          x[i] = x[i] - u * 0.5;
          x[j] = x[j] + u * 0.5;
          x[j].z = std::max(x[j].z, d);
        } else {
          x[i] = x[i] - u;
        }
        x[i].z = std::max(x[i].z, d);
      });
    if (worst <= tolerance * d) {
      x.resize(static_cast<std::size_t>(count));
      for (Vec3& p : x) {  // back into the base [0, side)^2
        p.x -= side * std::floor(p.x / side);
        p.y -= side * std::floor(p.y / side);
      }
      return x;
    }
  }
  throw std::runtime_error("make_dense_pack: overlaps still above " + std::to_string(tolerance) +
                           " d after " + std::to_string(max_sweeps) + " sweeps");
}

std::vector<Vec3> make_loose_column(int count, double side, double d, double z0,
                                    double fraction, Random& rng) {
  const double grain_volume = std::numbers::pi / 6 * d * d * d;
  double height = count * grain_volume / (fraction * side * side) + d;
  std::vector<Vec3> out;
  out.reserve(count);
  // A cell grid (periodic in x, y) for the overlap test; cell side >= d.
  const int nxy = std::max(1, static_cast<int>(std::floor(side / d)));
  const double cxy = side / nxy;
  std::vector<std::vector<int>> cells;
  int nz = 0;
  auto rebin = [&]() {
    nz = static_cast<int>(std::ceil(height / d)) + 2;
    cells.assign(static_cast<std::size_t>(nxy) * nxy * nz, {});
    for (int k = 0; k < static_cast<int>(out.size()); ++k) {
      const auto& p = out[k];
      const int cx = std::min(nxy - 1, static_cast<int>(p.x / cxy));
      const int cy = std::min(nxy - 1, static_cast<int>(p.y / cxy));
      const int cz = std::min(nz - 1, static_cast<int>((p.z - z0) / d));
      cells[(static_cast<std::size_t>(cz) * nxy + cy) * nxy + cx].push_back(k);
    }
  };
  rebin();
  int failures = 0;
  while (static_cast<int>(out.size()) < count) {
    const Vec3 p{rng.uniform(0, side), rng.uniform(0, side),
                 z0 + 0.5 * d + rng.uniform(0, height - d)};
    const int cx = std::min(nxy - 1, static_cast<int>(p.x / cxy));
    const int cy = std::min(nxy - 1, static_cast<int>(p.y / cxy));
    const int cz = std::min(nz - 1, static_cast<int>((p.z - z0) / d));
    bool free = true;
    for (int dz = -1; dz <= 1 && free; ++dz) {
      const int zz = cz + dz;
      if (zz < 0 || zz >= nz) continue;
      for (int dy = -1; dy <= 1 && free; ++dy)
        for (int dx = -1; dx <= 1 && free; ++dx) {
          const int bx = ((cx + dx) % nxy + nxy) % nxy, by = ((cy + dy) % nxy + nxy) % nxy;
          for (int k : cells[(static_cast<std::size_t>(zz) * nxy + by) * nxy + bx]) {
            double ddx = out[k].x - p.x, ddy = out[k].y - p.y;
            ddx -= side * std::round(ddx / side);
            ddy -= side * std::round(ddy / side);
            const double ddz = out[k].z - p.z;
            if (ddx * ddx + ddy * ddy + ddz * ddz < d * d) { free = false; break; }
          }
        }
    }
    if (free) {
      out.push_back(p);
      cells[(static_cast<std::size_t>(cz) * nxy + cy) * nxy + cx].push_back(
          static_cast<int>(out.size()) - 1);
      failures = 0;
    } else if (++failures > 10000) {
      height *= 1.1;  // too dense to place more: loosen the column
      rebin();
      failures = 0;
    }
  }
  return out;
}

// ---------------------------------------------------------------------------------------------

Realization::Realization(const Scene& scene, int index) : scene_(scene), index_(index) {
  if (scene.initial && scene.initial->from)
    throw std::invalid_argument("initial.from names a stored job: the service resolves it into positions "
                                "and a floor for each realization before the engine runs the scene");
  const double d = scene.grains.diameter;
  Random floor_rng(scene.seed, 2 * static_cast<std::uint64_t>(index));
  Random pack_rng(scene.seed, 2 * static_cast<std::uint64_t>(index) + 1);
  if (scene.floor.type == FloorType::rough)
    floor_ = scene.floor.positions.empty() ? make_rough_floor(scene.box.side, d, floor_rng)
                                           : scene.floor.positions;
  double floor_top = 0;
  for (const auto& p : floor_) floor_top = std::max(floor_top, p.z + 0.5 * d);

  if (scene.initial) {
    sim_ = std::make_unique<Simulation>(scene, floor_, scene.initial->positions,
                                        scene.initial->velocities,
                                        scene.initial->angular_velocities);
  } else {
    const double z0 = floor_top + 0.01 * d;
    std::vector<Vec3> x = make_loose_column(scene.grains.count, scene.box.side, d, z0,
                                            scene.protocol.prepare_fraction, pack_rng);
    double top = z0;
    for (const auto& p : x) top = std::max(top, p.z);
    const double g = scene.gravity.acceleration;
    column_fall_time_ = g > 0 ? std::sqrt(2.0 * (top - z0) / g) : 0.0;
    sim_ = std::make_unique<Simulation>(scene, floor_, std::move(x));
  }
}

Realization::Realization(const Scene& scene, const Checkpoint& c)
    : scene_(scene), index_(c.realization) {
  auto fail = [](const std::string& why) {
    throw std::runtime_error("checkpoint does not fit the scene: " + why);
  };
  const std::size_t n = c.x.size();
  if (c.realization < 0 || c.tap < 0)
    fail("realization " + std::to_string(c.realization) + ", tap " + std::to_string(c.tap) +
         " (both must be >= 0)");
  if (scene.grains.count < 0 || n != static_cast<std::size_t>(scene.grains.count))
    fail("it holds " + std::to_string(n) + " mobile grains, the scene has grains.count = " +
         std::to_string(scene.grains.count));
  if (c.v.size() != n)
    fail(std::to_string(c.v.size()) + " velocities for " + std::to_string(n) + " grains");
  const bool rotation = plan_step(scene).needs.rotation;
  if (c.w.size() != (rotation ? n : 0))
    fail(std::to_string(c.w.size()) + " angular velocities for " + std::to_string(n) +
         " grains; the scene " +
         (rotation ? "simulates rotation (friction), so it needs one per grain"
                   : "does not simulate rotation (no friction), so it needs none"));
  switch (scene.floor.type) {
    case FloorType::rough:
      if (c.floor.empty()) fail("the scene has a rough floor but the checkpoint no floor grains");
      if (!scene.floor.positions.empty() && c.floor != scene.floor.positions)
        fail("its " + std::to_string(c.floor.size()) +
             " floor grains are not the scene's floor.positions (" +
             std::to_string(scene.floor.positions.size()) + " grains)");
      break;
    case FloorType::flat:
    case FloorType::none:
      if (!c.floor.empty())
        fail("it holds " + std::to_string(c.floor.size()) +
             " floor grains but the scene's floor is " +
             (scene.floor.type == FloorType::flat ? "flat" : "none"));
      break;
  }
  floor_ = c.floor;
  sim_ = std::make_unique<Simulation>(scene, floor_, c.x, c.v, c.w);
  try {
    sim_->restore(c.time, c.steps, c.wall_shear, c.springs);
  } catch (const std::runtime_error& e) {
    fail(e.what());
  }
}

std::vector<Vec3> Realization::mobile_positions() const {
  const State& s = sim_->state();
  return {s.x.begin(), s.x.begin() + s.n_mobile};
}

void Realization::poll(const std::string& context) {
  sim_->check_sane(context);
  if (cancelled_ && cancelled_()) throw Cancelled();
}

bool Realization::at_rest() {
  const Simulation& sim = *sim_;
  const Model& md = sim.model();
  const ProtocolSpec& p = scene_.protocol;
  rest_excused_ = 0;
  double energy = sim.kinetic_energy_per_grain();
  if (p.rest_includes_rotation) energy += sim.rotational_energy_per_grain();
  if (!(energy < p.rest_energy)) return false;
  if (p.rest_criterion == RestCriterion::energy) return true;
  const double speed_unit = std::sqrt(md.g_unit * md.diameter);
  const double speed_bound = p.rest_speed * speed_unit;
  // jammed with rest_rattler_speed: rattlers may be faster than rest_speed, up to that bound.
  const bool rattlers_move =
      p.rest_criterion == RestCriterion::jammed && p.rest_rattler_speed > 0;
  const double fastest = sim.max_speed();
  if (!(fastest < (rattlers_move ? p.rest_rattler_speed * speed_unit : speed_bound))) return false;
  const bool slow = fastest < speed_bound;
  const double bound = p.rest_force * md.mass * md.g_unit;
  if (slow && sim.max_unbalanced_force() < bound) return true;
  if (p.rest_criterion == RestCriterion::strict) return false;
  // jammed: every grain above the force bound (or, with rest_rattler_speed, the speed bound)
  // must be a rattler (fewer than rest_rattler_contacts contacts), and there may be only a few of
  // them. A pack that still floats above its contacts has many grains without contacts, and does
  // not pass.
  const auto allowed =
      static_cast<std::size_t>(std::floor(p.rest_max_rattlers * scene_.grains.count));
  auto held = sim.unbalanced_grains(bound, allowed);  // contacts counted only if few
  if (held.size() > allowed) return false;
  if (!slow) {
    const auto fast = sim.fast_grains(speed_bound, allowed);
    if (fast.size() > allowed) return false;
    for (const auto& u : fast)
      if (std::none_of(held.begin(), held.end(), [&](const auto& h) { return h.grain == u.grain; }))
        held.push_back(u);
    if (held.size() > allowed) return false;
  }
  for (const auto& u : held)
    if (u.contacts >= p.rest_rattler_contacts) return false;
  rest_excused_ = static_cast<int>(held.size());
  return true;
}

// Steps until the pack is at rest (PHYSICS.md §4). Rest is checked only after `min_time`, and
// only once the pack has started to sink: right after a pulse the grains reverse from rising to
// sinking and their speeds pass through zero, which a naive check would take for rest. A pack that
// was never lifted does not sink; it is checked once a pulse duration has passed.
Realization::SettleResult Realization::settle(const std::string& context, double min_time,
                                              double max_time, bool sinking_from_start) {
  Simulation& sim = *sim_;
  const int interval = scene_.protocol.rest_check_interval;
  const double t0 = sim.time();
  const double unlifted_after = std::max(min_time, scene_.protocol.pulse_duration);
  bool sinking = sinking_from_start;
  // The bulk has stopped sinking once, after it sank, its mean vertical velocity is back above
  // this (a hundredth of the strict speed bound: 3e-4 cm/s with the defaults).
  const double stopped = -0.01 * scene_.protocol.rest_speed *
                         std::sqrt(sim.model().g_unit * sim.model().diameter);
  SettleResult r;
  r.sink_steps = -1;
  // Sleeping grains, for this settling only (the pulse wakes them all).
  const ProtocolSpec& p = scene_.protocol;
  const bool sleeps = p.sleep_speed > 0;
  const std::int64_t slept_before = sim.sleeping_grain_steps();
  if (sleeps) {
    const Model& md = sim.model();
    Simulation::SleepParams sp;
    sp.speed = p.sleep_speed * std::sqrt(md.g_unit * md.diameter);
    sp.force = p.sleep_force * md.mass * md.g_unit;
    sp.wake = p.wake_force * md.mass * md.g_unit;
    sp.steps = std::max<std::int64_t>(1, std::llround(p.sleep_time / md.dt));
    sim.set_sleep(sp);
  }
  for (;;) {
    sim.run(interval);
    r.steps += interval;
    poll(context);
    const double elapsed = sim.time() - t0;
    const double vz = sim.mean_vertical_velocity();
    if (vz < 0) sinking = true;
    if (sinking && r.sink_steps < 0 && vz > stopped) r.sink_steps = r.steps;
    const bool rest = elapsed >= min_time && (sinking || elapsed >= unlifted_after) && at_rest();
    if (settle_watch_) settle_watch_(r.steps, sinking, r.sink_steps >= 0, rest);
    if (rest) break;
    if (elapsed > max_time) {
      std::ostringstream why;
      why << context << ": not at rest after " << max_time << " s (kinetic energy per grain "
          << sim.kinetic_energy_per_grain() << " m g d, largest speed " << sim.max_speed()
          << " cm/s, largest unbalanced force " << sim.max_unbalanced_force() / (sim.model().mass * sim.model().g_unit)
          << " m g, mean vertical velocity " << sim.mean_vertical_velocity() << " cm/s)";
      if (scene_.protocol.rest_criterion != RestCriterion::energy) {
        // Which grains hold the tap: a few rattlers creeping into place against the drag, or the
        // pack? The scene's answer is a longer max_settle_time or a larger rest_force.
        const double m_g = sim.model().mass * sim.model().g_unit;
        const auto held = sim.unbalanced_grains(scene_.protocol.rest_force * m_g);
        int loose = 0;
        for (const auto& u : held) loose += u.contacts < 3;
        why << "; " << held.size() << " grain(s) above the strict force bound ("
            << scene_.protocol.rest_force << " m g)";
        for (std::size_t k = 0; k < held.size() && k < 3; ++k)
          why << (k == 0 ? ": " : ", ") << "grain " << held[k].grain << " " << held[k].value / m_g
              << " m g with " << held[k].contacts << " contact(s)";
        if (held.size() > 3) why << ", ...";
        if (!held.empty() && loose == static_cast<int>(held.size()))
          why << "; all have fewer than 3 contacts: rattlers still rolling into place (allow more "
                 "time with protocol.max_settle_time, or a larger protocol.rest_force"
              << (scene_.protocol.rest_criterion == RestCriterion::strict
                      ? ", or the rest criterion \"jammed\", which excuses rattlers)"
                      : ", or a larger protocol.rest_max_rattlers)");
      // Jammed: which grains are still too fast, and how many of them rattlers.
      const auto fast =
          scene_.protocol.rest_criterion == RestCriterion::jammed
              ? sim.fast_grains(scene_.protocol.rest_speed * std::sqrt(sim.model().g_unit * sim.model().diameter))
              : std::vector<Simulation::Held>{};
      if (!fast.empty()) {
        int loose_fast = 0;
        for (const auto& u : fast) loose_fast += u.contacts < scene_.protocol.rest_rattler_contacts;
        why << "; " << fast.size() << " grain(s) above the speed bound (" << scene_.protocol.rest_speed
            << " sqrt(g d)), " << loose_fast << " of them rattlers"
            << (scene_.protocol.rest_rattler_speed > 0 ? "" : " (protocol.rest_rattler_speed can excuse them)");
      }
      }
      throw SimulationError(why.str());
    }
  }
  r.time = sim.time() - t0;
  if (r.sink_steps < 0) r.sink_steps = r.steps;
  r.rattlers = rest_excused_;
  if (sleeps) {
    r.sleeping = static_cast<double>(sim.sleeping_grain_steps() - slept_before) / static_cast<double>(r.steps);
    r.sleeping_at_rest = sim.sleeping_grains();
    sim.set_sleep({});  // every grain awake again, at rest
  }
  return r;
}

TapRecord Realization::record(int tap, double wall_seconds) const {
  const Simulation& sim = *sim_;
  TapRecord rec;
  rec.realization = index_;
  rec.tap = tap;
  const PhiResult phi = sim.bulk_phi();
  rec.phi = phi.phi;
  rec.slab_lo = phi.slab_lo;
  rec.slab_hi = phi.slab_hi;
  rec.kinetic_energy = sim.kinetic_energy_per_grain();
  rec.rotational_energy = sim.rotational_energy_per_grain();
  rec.max_overlap = sim.max_overlap();
  rec.wall_seconds = wall_seconds;
  rec.threads = sim.threads();
  return rec;
}

TapRecord Realization::prepare() {
  const auto t0 = Clock::now();
  Simulation& sim = *sim_;
  sim.reset_max_overlap();
  SettleResult settled;
  if (!scene_.initial) {
    const StepPlan plan = plan_step(scene_);
    if (scene_.gravity.acceleration <= 0 || !plan.gravity)
      throw SimulationError("preparation: pouring needs the gravity effect with g > 0");
    // A dry pour has no fluid; a sediment falls through the fluid at rest.
    const bool sediment = scene_.protocol.preparation == Preparation::sediment;
    if (sediment && !plan.drag)
      throw SimulationError("preparation: a sediment needs the effect fluid_drag");
    sim.set_drag_enabled(sediment);
    sim.set_fluid_velocity(0);
    sim.restart_bookkeeping();
    settled = settle("preparation", column_fall_time_, scene_.protocol.prepare_max_time, true);
    sim.set_drag_enabled(true);
  }
  sim.restart_bookkeeping();
  sim.check_sane("preparation");
  TapRecord rec = record(0, seconds_since(t0));
  settled.into(rec);  // a given pack: no settling (sink_steps -1)
  return rec;
}

TapRecord Realization::tap(int n) {
  const auto t0 = Clock::now();
  Simulation& sim = *sim_;
  const std::string context = "tap " + std::to_string(n);
  // A tap is a fluid pulse: the drag is on whatever came before, so that the tap depends only on
  // the state a checkpoint holds (prepare() leaves it on too).
  sim.set_drag_enabled(true);
  sim.reset_max_overlap();
  sim.restart_bookkeeping();
  const std::int64_t pulse_steps =
      static_cast<std::int64_t>(std::llround(scene_.protocol.pulse_duration / sim.model().dt));
  sim.set_fluid_velocity(scene_.protocol.fluid_velocity);
  const int interval = scene_.protocol.rest_check_interval;
  for (std::int64_t k = 0; k < pulse_steps; k += interval) {
    sim.run(std::min<std::int64_t>(interval, pulse_steps - k));
    poll(context);
  }
  sim.set_fluid_velocity(0);
  const SettleResult settled = settle(context, scene_.protocol.min_settle_time,
                                      scene_.protocol.max_settle_time, false);
  TapRecord rec = record(n, seconds_since(t0));
  rec.pulse_steps = pulse_steps;
  settled.into(rec);
  return rec;
}

TapRecord Realization::run_for_duration() {
  const auto t0 = Clock::now();
  Simulation& sim = *sim_;
  sim.reset_max_overlap();
  sim.set_fluid_velocity(scene_.protocol.fluid_velocity);
  const std::int64_t steps =
      static_cast<std::int64_t>(std::llround(scene_.protocol.duration / sim.model().dt));
  const int interval = scene_.protocol.rest_check_interval;
  for (std::int64_t k = 0; k < steps; k += interval) {
    sim.run(std::min<std::int64_t>(interval, steps - k));
    poll("run");
  }
  TapRecord rec = record(1, seconds_since(t0));
  rec.pulse_steps = steps;
  return rec;
}

}  // namespace taplab::engine
