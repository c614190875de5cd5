// taplab_bench_voronoi: taplab's CGAL Voronoi volumes against voro++ on the same packing.
//
//   taplab_bench_voronoi [--runs R] [--scene NAME]... [--relax-steps K] [--cache DIR] [--margin M]
//
// For each scene it builds the packing (below), computes the Voronoi volume of every grain --
// floor grains included, as the service does -- with taplab's observables library
// (observables::voronoi_cells, the call behind the `voronoi` observable) and with voro++ on the
// same domain, compares the volumes grain by grain, then times both codes R times each (default
// 5), alternately, in this process, and prints every run, the medians and their ratio.
//
// The domain is the service's (server/jobs/observe.cpp): x and y periodic with period L, flat walls
// at z_lo = 0 (lower if a centre is below 0) and z_hi = d above the highest centre. taplab bounds
// z by the mirror images of the generators across both walls, which is the tessellation clipped
// by the planes z = z_lo and z = z_hi; voro++'s `container` with x and y periodic and z not
// periodic cuts every cell by the container's faces z = z_lo and z = z_hi: the same cells.
//
// Scenes (seed 1, d = 1 cm):
//   bed_1600     the engine's settled bed: the paper's scene (1600 grains, L = 10 cm, rough
//                floor), Realization::prepare(), i.e. the dry pour settled to rest (~30 s).
//   dense_50000  50 000 grains on L = 56 cm (the same depth as bed_1600: ~14 d), a quick dense
//                packing: the engine's rough floor (make_rough_floor), grains placed at random at
//                volume fraction 0.62 above it and pushed apart pair by pair until no two overlap
//                by more than 1e-3 d (a collective rearrangement; the top is free, so the pack
//                grows to a bulk fraction of ~0.60), then K steps of the engine (gravity,
//                contacts, friction, a constant drag; default K = 2000) to relax it.
//
// --margin M passes VoronoiOptions::margin (default: the library's, as the service uses it).
// --cache DIR keeps each packing in DIR/NAME.pack (every centre, %.17g) and reads it back on the
// next run instead of building it again (delete the file to rebuild).
//
// voro++'s speed depends on its grid of blocks; the program tries a few block densities on each
// scene and times voro++ with the fastest (the comparison is against voro++ at its best).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <numbers>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <voro++/voro++.hh>

#include "bench/bench_util.hpp"
#include "engine/protocol.hpp"
#include "engine/random.hpp"
#include "engine/scene.hpp"
#include "engine/simulation.hpp"
#include "observables/voronoi.hpp"

namespace eng = taplab::engine;
namespace obs = taplab::observables;
using eng::Vec3;

namespace {

using taplab::bench::Clock;
using taplab::bench::median;
using taplab::bench::seconds_since;

struct Packing {
  std::string name, description;
  std::vector<Vec3> grains;  // every centre: mobile grains (unwrapped) first, then the floor
  int n_mobile = 0;
  double side = 0, diameter = 1;
  double z_lo = 0, z_hi = 0;  // the service's Voronoi domain
  double build_seconds = 0;
  double max_overlap = 0;     // largest overlap / d of any two grains
  double phi = 0;             // the engine's bulk volume fraction (PHYSICS.md §4)
};

// The service's domain (server/jobs/observe.cpp, TapContext::volumes).
void set_domain(Packing& p) {
  double z_min = std::numeric_limits<double>::infinity(), z_max = -z_min;
  for (const auto& g : p.grains) {
    z_min = std::min(z_min, g.z);
    z_max = std::max(z_max, g.z);
  }
  p.z_lo = z_min >= 0 ? 0.0 : z_min - 0.5 * p.diameter;
  p.z_hi = z_max + p.diameter;
}

// Cell list over the grains, periodic in x and y, cells at least d wide; calls
// pair(i, j, delta) once for every pair closer than d (delta = x_j - x_i, minimum image).
class PairFinder {
 public:
  PairFinder(double side, double d, double z_lo, double z_hi)
      : side_(side), d_(d), z_lo_(z_lo) {
    nxy_ = std::max(1, static_cast<int>(std::floor(side / d)));
    nz_ = std::max(1, static_cast<int>(std::floor((z_hi - z_lo) / d)));
    cxy_ = side / nxy_;
    cz_ = (z_hi - z_lo) / nz_;
  }

  void bin(const std::vector<Vec3>& x) {
    head_.assign(static_cast<std::size_t>(nxy_) * nxy_ * nz_, -1);
    next_.assign(x.size(), -1);
    for (int i = 0; i < static_cast<int>(x.size()); ++i) {
      const int c = cell_of(x[i]);
      next_[i] = head_[c];
      head_[c] = i;
    }
  }

  template <class F> void for_each_pair(const std::vector<Vec3>& x, F&& pair) const {
    const double d2 = d_ * d_;
    for (int i = 0; i < static_cast<int>(x.size()); ++i) {
      const int cx = coord(wrap(x[i].x) / cxy_, nxy_), cy = coord(wrap(x[i].y) / cxy_, nxy_);
      const int cz = coord((x[i].z - z_lo_) / cz_, nz_);
      for (int dz = -1; dz <= 1; ++dz) {
        const int kz = cz + dz;
        if (kz < 0 || kz >= nz_) continue;
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) {
            // With fewer than 3 cells a neighbour cell repeats; visit each once.
            if (nxy_ < 3 && (dx > nxy_ - 2 || dy > nxy_ - 2)) continue;
            const int kx = (cx + dx + nxy_) % nxy_, ky = (cy + dy + nxy_) % nxy_;
            for (int j = head_[(static_cast<std::size_t>(kz) * nxy_ + ky) * nxy_ + kx]; j >= 0;
                 j = next_[j]) {
              if (j <= i) continue;
              Vec3 delta = x[j] - x[i];
              delta.x -= side_ * std::round(delta.x / side_);
              delta.y -= side_ * std::round(delta.y / side_);
              const double r2 = eng::norm2(delta);
              if (r2 < d2) pair(i, j, delta, r2);
            }
          }
      }
    }
  }

 private:
  double wrap(double u) const { return u - side_ * std::floor(u / side_); }
  static int coord(double u, int n) { return std::clamp(static_cast<int>(u), 0, n - 1); }
  int cell_of(const Vec3& p) const {
    const int cx = coord(wrap(p.x) / cxy_, nxy_), cy = coord(wrap(p.y) / cxy_, nxy_);
    const int cz = coord((p.z - z_lo_) / cz_, nz_);
    return (cz * nxy_ + cy) * nxy_ + cx;
  }

  double side_, d_, z_lo_;
  int nxy_ = 1, nz_ = 1;
  double cxy_ = 1, cz_ = 1;
  std::vector<int> head_, next_;
};

double max_overlap(const std::vector<Vec3>& x, double side, double d, double z_lo, double z_hi) {
  PairFinder pf(side, d, z_lo, z_hi);
  pf.bin(x);
  double worst = 0;
  pf.for_each_pair(x, [&](int, int, const Vec3&, double r2) {
    worst = std::max(worst, d - std::sqrt(r2));
  });
  return worst / d;
}

eng::Scene paper_scene(int count, double side) {
  eng::Scene sc;  // the paper's scene: rough floor, gravity, contact, friction, fluid drag
  sc.seed = 1;
  sc.grains.count = count;
  sc.box.side = side;
  return sc;
}

Packing settled_bed(int count, double side) {
  const auto t0 = Clock::now();
  const eng::Scene sc = paper_scene(count, side);
  eng::Realization real(sc, 0);
  const eng::TapRecord rec = real.prepare();
  Packing p;
  p.name = "bed_" + std::to_string(count);
  char buf[200];
  std::snprintf(buf, sizeof buf,
                "the engine's settled bed: %d grains + %zu floor, L = %g cm, dry pour from seed 1 "
                "settled to rest (%lld steps)",
                count, real.floor().size(), side, static_cast<long long>(rec.settle_steps));
  p.description = buf;
  p.grains = real.simulation().state().x;
  p.n_mobile = count;
  p.side = side;
  p.phi = rec.phi;
  p.build_seconds = seconds_since(t0);
  return p;
}

// Random points at volume fraction kFraction above the floor, then overlaps removed by moving
// the two grains of every overlapping pair apart along their line of centres (the floor grains
// stay put), sweeping the pairs until the largest overlap is below kTolerance d: a dense random
// packing without gravity, then `relax_steps` steps of the engine.
Packing dense_pack(int count, double side, int relax_steps) {
  const auto t0 = Clock::now();
  const double d = 1.0;
  eng::Scene sc = paper_scene(count, side);
  sc.fluid.local_fraction = eng::LocalFraction::none;  // the relaxation only needs some damping
  eng::Random floor_rng(sc.seed, 0), pack_rng(sc.seed, 1);
  const std::vector<Vec3> floor = eng::make_rough_floor(side, d, floor_rng);
  const int nf = static_cast<int>(floor.size());

  // Started at 0.62, the pack loosens to a bulk fraction of ~0.60 (the settled bed's ~0.59).
  constexpr double kFraction = 0.62, kTolerance = 1e-3;
  const std::vector<Vec3> mobile = eng::make_dense_pack(count, side, d, floor, pack_rng, kFraction, kTolerance);
  Packing p;
  if (relax_steps > 0) {
    eng::Simulation sim(sc, floor, mobile);
    sim.set_fluid_velocity(0.0);
    sim.run(relax_steps);
    sim.check_sane("dense_pack relaxation");
    p.grains = sim.state().x;
    p.phi = sim.bulk_phi().phi;
  } else {
    p.grains = mobile;
    p.grains.insert(p.grains.end(), floor.begin(), floor.end());
    eng::Simulation sim(sc, floor, mobile);
    p.phi = sim.bulk_phi().phi;
  }
  p.name = "dense_" + std::to_string(count);
  char buf[300];
  std::snprintf(buf, sizeof buf,
                "%d grains + %d floor, L = %g cm: random at fraction %.2f above the rough floor, "
                "overlaps pushed apart pair by pair to %.0e d (engine::make_dense_pack), then %d "
                "engine steps",
                count, nf, side, kFraction, kTolerance, relax_steps);
  p.description = buf;
  p.n_mobile = count;
  p.side = side;
  p.build_seconds = seconds_since(t0);
  return p;
}

// ---- the packing cache: a header line per field, then "x y z" per grain -----------------------

constexpr const char* kPackMagic = "taplab-bench-voronoi-pack 1";

void write_pack(const std::filesystem::path& file, const Packing& p) {
  std::ofstream out(file);
  char buf[100];
  out << kPackMagic << '\n' << p.name << '\n' << p.description << '\n';
  std::snprintf(buf, sizeof buf, "%.17g %.17g %.17g %.17g", p.side, p.diameter, p.phi,
                p.build_seconds);
  out << buf << '\n' << p.n_mobile << ' ' << p.grains.size() << '\n';
  for (const auto& g : p.grains) {
    std::snprintf(buf, sizeof buf, "%.17g %.17g %.17g", g.x, g.y, g.z);
    out << buf << '\n';
  }
  if (!out) throw std::runtime_error("cannot write " + file.string());
}

std::optional<Packing> read_pack(const std::filesystem::path& file, const std::string& name) {
  std::ifstream in(file);
  if (!in) return std::nullopt;
  Packing p;
  std::string line;
  std::size_t count = 0;
  if (!std::getline(in, line) || line != kPackMagic || !std::getline(in, p.name) ||
      p.name != name || !std::getline(in, p.description) ||
      !(in >> p.side >> p.diameter >> p.phi >> p.build_seconds >> p.n_mobile >> count))
    throw std::runtime_error(file.string() + ": not a cached " + name + " packing");
  p.grains.resize(count);
  for (auto& g : p.grains)
    if (!(in >> g.x >> g.y >> g.z)) throw std::runtime_error(file.string() + ": truncated");
  p.description += " [read from " + file.string() + "]";
  return p;
}

// ---- voro++ --------------------------------------------------------------------------------

struct VoroGrid {
  int nx = 1, ny = 1, nz = 1;
};

// Blocks of voro++'s container for about `per_block` generators each.
VoroGrid voro_grid(const Packing& p, double per_block) {
  const double H = p.z_hi - p.z_lo;
  const double blocks = p.grains.size() / per_block;
  const double edge = std::cbrt(p.side * p.side * H / blocks);
  VoroGrid g;
  g.nx = g.ny = std::max(1, static_cast<int>(std::lround(p.side / edge)));
  g.nz = std::max(1, static_cast<int>(std::lround(H / edge)));
  return g;
}

// Every grain's cell volume with voro++: a container on [0, L)^2 x [z_lo, z_hi], periodic in x
// and y, walls at its z faces. A generator voro++ cannot place, or whose cell it cannot compute,
// leaves NaN (reported as a disagreement).
std::vector<double> voro_volumes(const Packing& p, const VoroGrid& g) {
  voro::container con(0.0, p.side, 0.0, p.side, p.z_lo, p.z_hi, g.nx, g.ny, g.nz, true, true,
                      false, 8);
  for (int i = 0; i < static_cast<int>(p.grains.size()); ++i) {
    const Vec3& q = p.grains[i];
    con.put(i, q.x, q.y, q.z);  // x and y are remapped into the periodic box
  }
  std::vector<double> v(p.grains.size(), std::numeric_limits<double>::quiet_NaN());
  voro::c_loop_all loop(con);
  voro::voronoicell cell;
  if (loop.start()) do {
      if (con.compute_cell(cell, loop)) v[loop.pid()] = cell.volume();
    } while (loop.inc());
  return v;
}

// ---- the comparison ------------------------------------------------------------------------

struct Result {
  std::string scene;
  std::size_t generators = 0;
  double cgal = 0, voro = 0, max_rel = 0;
  bool all_computed = true;
};

Result compare(const Packing& p, int runs, const obs::VoronoiOptions& vopt) {
  const double box = p.side * p.side * (p.z_hi - p.z_lo);
  std::printf("%s: %s\n", p.name.c_str(), p.description.c_str());
  std::printf("  built in %.1f s; %zu generators; largest overlap %.2e d; bulk phi %.4f\n",
              p.build_seconds, p.grains.size(), p.max_overlap, p.phi);
  std::printf("  domain: [0, %g)^2 periodic x [%.6f, %.6f] cm, walls in z; box volume %.6f cm^3\n",
              p.side, p.z_lo, p.z_hi, box);

  // voro++ at its best block density (the faster of two timed passes each).
  VoroGrid best;
  double best_t = std::numeric_limits<double>::infinity(), best_per_block = 0;
  std::printf("  voro++ block density (best of two passes each):");
  for (double per_block : {2.0, 4.0, 6.0, 10.0}) {
    const VoroGrid g = voro_grid(p, per_block);
    double t = std::numeric_limits<double>::infinity();
    for (int pass = 0; pass < 2; ++pass) {
      const auto t0 = Clock::now();
      (void)voro_volumes(p, g);
      t = std::min(t, seconds_since(t0));
    }
    std::printf(" %g/block (%dx%dx%d) %.4f s;", per_block, g.nx, g.ny, g.nz, t);
    if (t < best_t) { best_t = t; best = g; best_per_block = per_block; }
  }
  std::printf(" using %g/block\n", best_per_block);

  // Agreement, on the first results of each. This is taplab's first call on the scene: its
  // memory is fresh from the system, which the timed calls after it reuse (voronoi.cpp keeps
  // CGAL's blocks per thread), so it is timed apart.
  auto t_first = Clock::now();
  const obs::VoronoiCells cg = obs::voronoi_cells(p.grains, p.side, p.z_lo, p.z_hi, vopt);
  const double first_cgal = seconds_since(t_first);
  const std::vector<double> vv = voro_volumes(p, best);
  double max_abs = 0, max_rel = 0, sum_cgal = 0, sum_voro = 0;
  std::size_t worst = 0, not_computed = 0;
  for (std::size_t i = 0; i < p.grains.size(); ++i) {
    sum_cgal += cg.volumes[i];
    sum_voro += vv[i];
    if (!std::isfinite(vv[i])) { ++not_computed; continue; }
    const double diff = std::abs(cg.volumes[i] - vv[i]);
    const double rel = diff / std::abs(vv[i]);
    max_abs = std::max(max_abs, diff);
    if (rel > max_rel) { max_rel = rel; worst = i; }
  }
  std::printf("  CGAL: %d tessellation(s), %zu points (generators + images), margins xy %.3f z %.3f, "
              "%d exactness round(s), %zu images added beyond the margins\n",
              cg.attempts, cg.points, cg.margin_xy, cg.margin_z, cg.rounds, cg.images_added);
  std::printf("  volumes: max |v_cgal - v_voro| %.3e cm^3, max relative %.3e (grain %zu: %.17g vs %.17g)%s\n",
              max_abs, max_rel, worst, cg.volumes[worst], vv[worst],
              not_computed ? " -- SOME CELLS NOT COMPUTED BY voro++" : "");
  std::printf("  sum of cells / box volume - 1: CGAL %.3e, voro++ %.3e\n", sum_cgal / box - 1,
              sum_voro / box - 1);
  std::printf("  first CGAL call (memory fresh from the system): %.6f s\n", first_cgal);
  std::printf("  agreement to 1e-12 relative: %s\n",
              max_rel <= 1e-12 && not_computed == 0 ? "yes" : "NO");

  // Timing: alternating, whole computation of every cell's volume in each code.
  std::vector<double> t_cgal, t_voro;
  std::printf("  run | CGAL (taplab) s | voro++ s\n");
  for (int r = 0; r < runs; ++r) {
    auto t0 = Clock::now();
    const obs::VoronoiCells c = obs::voronoi_cells(p.grains, p.side, p.z_lo, p.z_hi, vopt);
    t_cgal.push_back(seconds_since(t0));
    t0 = Clock::now();
    const std::vector<double> v = voro_volumes(p, best);
    t_voro.push_back(seconds_since(t0));
    if (c.volumes.size() != v.size()) throw std::logic_error("size mismatch");
    std::printf("  %-3d | %-15.6f | %.6f\n", r + 1, t_cgal.back(), t_voro.back());
  }
  const double mc = median(t_cgal), mv = median(t_voro);
  std::printf("  median: CGAL %.6f s, voro++ %.6f s, CGAL/voro++ = %.3f  (goal <= 1.5: %s)\n", mc,
              mv, mc / mv, mc / mv <= 1.5 ? "met" : "NOT met");
  std::printf("  per cell: CGAL %.3f us, voro++ %.3f us\n\n", 1e6 * mc / p.grains.size(),
              1e6 * mv / p.grains.size());
  return {p.name, p.grains.size(), mc, mv, max_rel, not_computed == 0};
}

void print_summary(const std::vector<Result>& results) {
  std::printf("summary (medians; goal: CGAL/voro++ <= 1.5, volumes equal to 1e-12 relative)\n");
  std::printf("  %-12s %10s %12s %12s %12s %14s  %s\n", "scene", "generators", "CGAL s",
              "voro++ s", "CGAL/voro++", "max rel diff", "goal");
  for (const auto& r : results) {
    const bool met = r.cgal / r.voro <= 1.5 && r.max_rel <= 1e-12 && r.all_computed;
    std::printf("  %-12s %10zu %12.6f %12.6f %12.3f %14.3e  %s\n", r.scene.c_str(), r.generators,
                r.cgal, r.voro, r.cgal / r.voro, r.max_rel, met ? "met" : "NOT met");
  }
}

int usage() {
  std::fprintf(stderr,
               "usage: taplab_bench_voronoi [--runs R] [--scene bed_1600|dense_50000]... "
               "[--relax-steps K] [--cache DIR] [--margin M]\n");
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  int runs = 5, relax_steps = 2000;
  std::vector<std::string> scenes;
  std::string cache;
  obs::VoronoiOptions vopt;  // the service's call: the library's defaults
  std::vector<Result> results;
  for (int k = 1; k < argc; ++k) {
    const std::string a = argv[k];
    if (a == "--runs" && k + 1 < argc) runs = std::atoi(argv[++k]);
    else if (a == "--scene" && k + 1 < argc) scenes.push_back(argv[++k]);
    else if (a == "--relax-steps" && k + 1 < argc) relax_steps = std::atoi(argv[++k]);
    else if (a == "--cache" && k + 1 < argc) cache = argv[++k];
    else if (a == "--margin" && k + 1 < argc) vopt.margin = std::atof(argv[++k]);
    else return usage();
  }
  if (runs < 1) return usage();
  if (scenes.empty()) scenes = {"bed_1600", "dense_50000"};
  try {
    for (const auto& s : scenes) {
      if (s != "bed_1600" && s != "dense_50000") return usage();
      const std::filesystem::path file = std::filesystem::path(cache) / (s + ".pack");
      std::optional<Packing> cached;
      if (!cache.empty()) cached = read_pack(file, s);
      Packing p;
      if (cached) p = std::move(*cached);
      else if (s == "bed_1600") p = settled_bed(1600, 10.0);
      else p = dense_pack(50000, 56.0, relax_steps);
      if (!cache.empty() && !cached) {
        std::filesystem::create_directories(cache);
        write_pack(file, p);
      }
      set_domain(p);
      p.max_overlap = max_overlap(p.grains, p.side, p.diameter, p.z_lo, p.z_hi);
      results.push_back(compare(p, runs, vopt));
      std::fflush(stdout);
    }
    print_summary(results);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "taplab_bench_voronoi: %s\n", e.what());
    return 1;
  }
  return 0;
}
