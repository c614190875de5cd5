#include "server/cli/analyze.hpp"

#include <algorithm>
#include <climits>
#include <array>
#include <charconv>
#include <cmath>
#include <fstream>
#include <iostream>
#include <iterator>
#include <limits>
#include <map>
#include <numbers>
#include <numeric>
#include <set>
#include <sstream>
#include <tuple>

#include "api/formats/text.hpp"
#include "engine/neighbors.hpp"
#include "engine/scene.hpp"
#include "observables/contacts.hpp"
#include "observables/displacements.hpp"
#include "observables/heterogeneity.hpp"
#include "observables/histogram.hpp"
#include "observables/radial_distribution.hpp"
#include "observables/voronoi.hpp"

namespace taplab::server::analyze {

namespace {

using engine::Vec3;
using nlohmann::json;
using namespace api::formats::detail;  // number(), lower(), fields() ...

// Aste and Di Matteo's minimum Voronoi volume of monodisperse spheres, in units of d^3
// (PHYSICS.md §5), for the k-Gamma k reported beside the one from the sample minimum.
constexpr double kAsteVMin = 0.694;

// --- the packing's geometry --------------------------------------------------------------------

double wrap(double v, double lo, double period) {
  double w = v - lo;
  w -= period * std::floor(w / period);
  if (w >= period) w = 0;  // -tiny wraps to period in floating point
  return w;
}

std::string grain(const Packing& p, std::size_t i) {
  return "grain " + std::to_string(i) + " (line " + std::to_string(p.line[i]) + ")";
}

json histogram_json(const observables::Histogram& h) {
  return {{"edges", h.edges}, {"counts", h.counts}, {"density", h.density}, {"samples", h.samples}};
}

struct Moments {
  double mean = NAN, sigma = NAN, min = NAN, max = NAN;
};
Moments moments(const std::vector<double>& v) {
  Moments m;
  if (v.empty()) return m;
  double s = 0;
  for (double x : v) s += x;
  m.mean = s / v.size();
  double ss = 0;
  for (double x : v) ss += (x - m.mean) * (x - m.mean);
  m.sigma = v.size() > 1 ? std::sqrt(ss / (v.size() - 1)) : NAN;
  m.min = *std::min_element(v.begin(), v.end());
  m.max = *std::max_element(v.begin(), v.end());
  return m;
}

// Coincident generators always; with a known diameter also pairs closer than d/2, which no
// packing at rest has (DEM overlaps are ~1e-3 d). `pos` is wrapped into [0, lx) x [0, ly).
void check_separations(const Packing& p, const std::vector<Vec3>& pos, double lx, double ly,
                       double coincident, std::optional<double> too_close, double diameter) {
  const double reach = std::max(coincident, too_close.value_or(0.0));
  if (pos.size() < 2 || !(reach > 0)) return;
  const double height = [&] {
    double lo = pos[0].z, hi = pos[0].z;
    for (const auto& x : pos) lo = std::min(lo, x.z), hi = std::max(hi, x.z);
    return std::max(hi - lo, reach);
  }();
  const double spacing = std::cbrt(lx * ly * height / pos.size());
  engine::CellGrid grid;
  grid.build(pos, lx, ly, std::max(reach, std::min({spacing, lx, ly})));
  const double reach2 = reach * reach;
  for (std::size_t i = 0; i < pos.size(); ++i) {
    grid.for_each_near(pos[i], reach, [&](int j, int kx, int ky) {
      if (static_cast<std::size_t>(j) <= i) return;
      const Vec3 d{pos[j].x + kx * lx - pos[i].x, pos[j].y + ky * ly - pos[i].y,
                   pos[j].z - pos[i].z};
      const double r2 = engine::norm2(d);
      if (r2 >= reach2) return;
      const double r = std::sqrt(r2);
      // Close only through the periodicity: say so, the file's own coordinates are far apart.
      const double raw = engine::norm(p.positions[j] - p.positions[i]);
      const bool image = std::abs(raw - r) > 1e-9 * (raw + r);
      if (r < coincident)
        throw InputError(p.line[j], "grain " + std::to_string(j) + " coincides with " + grain(p, i) +
                                        (image ? " (x and y periodic)" : "") + ", distance " +
                                        number(r) + ": two Voronoi generators cannot share a point");
      if (too_close && r < *too_close)
        throw InputError(p.line[j], "grain " + std::to_string(j) + " and " + grain(p, i) + " are " + number(r) +
                                        " apart, less than d/2 = " + number(0.5 * diameter) +
                                        ": overlapping grains (check --diameter and the units)");
    });
  }
}

// The diameter: --diameter, else a radius column (one radius: the observables are for
// monodisperse packs), else the scene's d.
struct Diameter {
  double value = engine::GrainsSpec{}.diameter;
  std::string source = "default (the scene's d; pass --diameter)";
  bool known = false;
};
Diameter diameter_of(const Packing& packing, const Options& options) {
  Diameter d;
  d.known = options.diameter || !packing.radius.empty();
  if (options.diameter) {
    d.value = *options.diameter;
    d.source = "--diameter";
    if (!(d.value > 0 && std::isfinite(d.value))) throw InputError(0, "--diameter must be positive");
  } else if (!packing.radius.empty()) {
    const double r0 = packing.radius[0];
    for (std::size_t i = 1; i < packing.radius.size(); ++i)
      if (std::abs(packing.radius[i] - r0) > 1e-9 * r0)
        throw InputError(packing.line[i], "grain " + std::to_string(i) + " has radius " +
                                              number(packing.radius[i]) + ", " + grain(packing, 0) +
                                              " has " + number(r0) +
                                              ": the observables take one diameter (monodisperse "
                                              "packs); pass --diameter to choose it");
    d.value = 2 * r0;
    d.source = "radius column";
  }
  return d;
}

// Per grain, frozen or not: the file's frozen column, and the grains of the --frozen-type
// species/types. Empty when neither says anything.
std::vector<bool> frozen_of(const Packing& packing, const Options& options) {
  const std::size_t n = packing.positions.size();
  std::vector<bool> frozen = packing.frozen;
  if (!options.frozen_types.empty()) {
    if (packing.type.size() != n)
      throw InputError(0, "--frozen-type: the file has no species or type column to match");
    if (frozen.empty()) frozen.assign(n, false);
    std::size_t matched = 0;
    for (std::size_t i = 0; i < n; ++i)
      if (std::find(options.frozen_types.begin(), options.frozen_types.end(), packing.type[i]) !=
          options.frozen_types.end()) {
        frozen[i] = true;
        ++matched;
      }
    if (matched == 0) throw InputError(0, "--frozen-type: no grain has any of the types given");
  }
  return frozen;
}

}  // namespace
const std::vector<ObservableInfo>& known_observables() {
  static const std::vector<ObservableInfo> kObservables = {
      {"voronoi", "Voronoi volumes: mean, sigma, k-Gamma k, v_min, P(v), sigma P(v) collapse"},
      {"gr", "radial distribution function g(r) of the bulk grains"},
      {"forces", "normal contact forces: P(f/<f>), compression C_i, coordination"},
      {"displacements", "between the frames of a dump (--timestep all): P(dz), P(dh), alpha_2, cos alpha, MSD"},
      {"heterogeneity", "between the frames of a dump (--timestep all): xi_p, do the fastest grains cluster"},
  };
  return kObservables;
}

std::vector<std::string> parse_observables(std::string_view list) {
  std::string known;
  for (const auto& o : known_observables()) known += (known.empty() ? "" : ", ") + std::string(o.name);
  std::vector<bool> asked(known_observables().size(), false);
  std::size_t i = 0;
  for (;;) {
    const std::size_t c = list.find(',', i);
    std::string name = lower(list.substr(i, c == std::string_view::npos ? list.npos : c - i));
    name.erase(0, name.find_first_not_of(' '));
    name.erase(name.find_last_not_of(' ') + 1);
    const auto& reg = known_observables();
    const auto it = std::find_if(reg.begin(), reg.end(), [&](const ObservableInfo& o) { return name == o.name; });
    if (it == reg.end())
      throw std::invalid_argument(name.empty() ? "--observe: an empty name (known: " + known + ")"
                                               : "--observe: unknown observable '" + name +
                                                     "' (known: " + known + ")");
    asked[it - reg.begin()] = true;
    if (c == std::string_view::npos) break;
    i = c + 1;
  }
  std::vector<std::string> out;
  for (std::size_t k = 0; k < asked.size(); ++k)
    if (asked[k]) out.push_back(known_observables()[k].name);
  return out;
}

namespace {

// A packing made ready for the observables: mobile grains first, then frozen ones (the layout
// normal_contacts() expects), x and y wrapped into the box, and the bulk chosen.
struct Ready {
  std::size_t n = 0, n_mobile = 0;
  std::vector<Vec3> all;           // mobile first, then frozen; x and y wrapped
  std::vector<std::size_t> order;  // all[k] is the input's grain order[k]
  std::vector<int> bulk;           // indices into all
  double d = 0, lx = 0, ly = 0, shorter = 0, z_lo = 0, z_hi = 0;

  std::vector<double> to_input_order(const std::vector<double>& v) const {
    std::vector<double> out(n);
    for (std::size_t k = 0; k < n; ++k) out[order[k]] = v[k];
    return out;
  }
};

void voronoi_report(const Ready& ready, const Options& options, std::vector<std::string>& notes,
                    Result& result) {
  const std::vector<Vec3>& all = ready.all;
  const std::vector<int>& bulk = ready.bulk;
  const std::size_t n = ready.n;
  const double d = ready.d, lx = ready.lx, ly = ready.ly, z_lo = ready.z_lo, z_hi = ready.z_hi;
  json& r = result.report;
  observables::VoronoiOptions vo;
  vo.margin_at_least = 1.0 * d;  // the library's floor (1 d), in this packing's length unit
  const auto cells = observables::voronoi_cells(all, lx, ly, z_lo, z_hi, vo);
  std::vector<double> bulk_v;
  for (int k : bulk) bulk_v.push_back(cells.volumes[k]);
  double sum = 0;
  for (double v : cells.volumes) sum += v;
  json j = {{"grains", bulk_v.size()},
            {"generators", n},
            {"sum_of_cells", sum},
            {"box_volume", lx * ly * (z_hi - z_lo)},
            {"tessellation",
             {{"attempts", cells.attempts}, {"margin_xy", cells.margin_xy},
              {"margin_z", cells.margin_z}, {"points", cells.points}}}};
  if (bulk_v.size() >= 2) {
    const auto st = observables::voronoi_stats(bulk_v, options.bins);
    const double v_aste = kAsteVMin * d * d * d;
    j["mean"] = st.mean;
    j["sigma"] = st.sigma;
    j["skewness"] = st.skewness;
    j["v_min"] = st.v_min;
    j["k"] = st.k;
    j["k_moments"] = st.k_moments;
    j["v_min_moments"] = st.v_min_moments;
    j["k_aste"] = {{"v_min", v_aste},
                   {"k", st.sigma > 0 ? (st.mean - v_aste) * (st.mean - v_aste) / (st.sigma * st.sigma)
                                      : NAN}};
    j["free_volume_mean"] = st.mean - std::numbers::pi * d * d * d / 6;
    j["phi"] = std::numbers::pi * d * d * d / 6 / st.mean;  // the bulk's volume fraction
    j["p_v"] = histogram_json(st.p_v);
    j["collapsed"] = histogram_json(st.collapsed);
  } else {
    notes.push_back("voronoi: fewer than 2 bulk grains, no statistics");
  }
  r["voronoi"] = std::move(j);
  result.columns.push_back("voronoi_volume");
  result.values.push_back(ready.to_input_order(cells.volumes));
}

void gr_report(const Ready& ready, Result& result) {
  const std::vector<Vec3>& all = ready.all;
  const std::vector<int>& bulk = ready.bulk;
  const double d = ready.d, lx = ready.lx, ly = ready.ly, shorter = ready.shorter;
  const double z_lo = ready.z_lo, z_hi = ready.z_hi;
  json& r = result.report;
  const double r_max = std::min(4.0 * d, 0.5 * shorter);
  const int bins = static_cast<int>(std::clamp(std::lround(r_max / (0.05 * d)), 20L, 2000L));
  const auto g = observables::radial_distribution(all, bulk, lx, ly, z_lo, z_hi, r_max, bins);
  r["gr"] = {{"r", g.r},
             {"g", g.g},
             {"edges", g.edges},
             {"pairs", g.pairs},
             {"r_max", r_max},
             {"bins", bins},
             {"bulk_grains", g.bulk_grains},
             {"partners", g.partners},
             {"density", g.density},
             {"normalisation", "exact sphere-in-slab shells, partners: every grain in the box"}};
}

void forces_report(const Ready& ready, const Options& options, std::vector<std::string>& notes,
                   Result& result) {
  const std::vector<Vec3>& all = ready.all;
  const std::vector<int>& bulk = ready.bulk;
  const std::size_t n = ready.n, n_mobile = ready.n_mobile;
  const double d = ready.d, lx = ready.lx, ly = ready.ly, shorter = ready.shorter;
  json& r = result.report;
  const double kn = options.stiffness.value_or(engine::ContactSpec{}.normal_stiffness);
  if (!(kn > 0 && std::isfinite(kn))) throw InputError(0, "--stiffness must be positive");
  if (!options.stiffness)
    notes.push_back("forces: k_n = " + number(kn) + " assumed (the scene's; --stiffness KN)");
  if (shorter < 2 * d)
    throw InputError(0, "forces: the base side " + number(shorter) + " is less than 2 diameters (d = " +
                            number(d) + "): a pair could touch through two images");
  const auto contacts = observables::normal_contacts(all, static_cast<int>(n_mobile), lx, ly, d, kn);
  const double lo = options.slab ? options.slab->first : -INFINITY;
  const double hi = options.slab ? options.slab->second : INFINITY;
  const auto fd = observables::forces_in_slab(contacts, lo, hi, options.bins);
  const std::vector<double> c = observables::compression(contacts, n);
  std::vector<double> z(n, 0.0);
  double max_overlap = 0;
  for (const auto& k : contacts) {
    z[k.i] += 1;
    z[k.j] += 1;
    max_overlap = std::max(max_overlap, k.overlap);
  }
  std::vector<double> bulk_c, bulk_z;
  std::size_t rattlers = 0;
  for (int k : bulk) {
    bulk_c.push_back(c[k]);
    bulk_z.push_back(z[k]);
    rattlers += z[k] == 0;
  }
  const Moments mc = moments(bulk_c), mz = moments(bulk_z);
  json j = {{"stiffness", kn},
            {"diameter", d},
            {"contacts", contacts.size()},
            {"max_overlap", max_overlap},
            {"slab", options.slab ? json{{"z_lo", lo}, {"z_hi", hi}} : json("whole box")},
            {"in_slab", fd.contacts},
            {"mean_force", fd.mean_force},
            {"p", histogram_json(fd.p)},
            {"compression",
             {{"grains", bulk_c.size()}, {"mean", mc.mean}, {"sigma", mc.sigma}, {"min", mc.min},
              {"max", mc.max},
              {"histogram", bulk_c.empty() ? json(nullptr)
                                           : histogram_json(observables::histogram(bulk_c, options.bins))}}},
            {"coordination", {{"mean", mz.mean}, {"rattlers", rattlers}}}};
  if (contacts.empty()) notes.push_back("forces: no two grains closer than d = " + number(d));
  r["forces"] = std::move(j);
  result.columns.push_back("compression");
  result.values.push_back(ready.to_input_order(c));
  result.columns.push_back("coordination");
  result.values.push_back(ready.to_input_order(z));
}

// The box: --box, else the file's; the walls from --walls (or at the pack, as the service places
// them). `z_source` says where the walls came from when not from the box.
Box box_of(const Packing& packing, const Options& options, double d, std::string& z_source) {
  if (!options.box && !packing.lattice)
    throw InputError(0, "no box: " + std::string(packing.format == "extxyz"        ? "the header has no Lattice=, "
                                                 : packing.format == "lammps-dump" ? "the dump has no ITEM: BOX BOUNDS, "
                                                 : packing.format == "lammps-data" ? "the data file's header has no xlo xhi ylo yhi zlo zhi, "
                                                                                   : "plain files carry none, ") +
                            "pass --box XMIN XMAX YMIN YMAX ZMIN ZMAX");
  Box box = options.box ? *options.box : *packing.lattice;
  if (options.walls && options.walls->pack) {
    // As the service places them: at the lowest grain's bottom and a radius above the highest
    // grain's top.
    double lo = packing.positions[0].z, hi = lo;
    for (const Vec3& x : packing.positions) {
      lo = std::min(lo, x.z);
      hi = std::max(hi, x.z);
    }
    box.z_lo = lo - 0.5 * d;
    box.z_hi = hi + d;
    z_source = "--walls pack: the lowest grain's bottom, d above the highest grain's centre";
  } else if (options.walls) {
    box.z_lo = options.walls->z_lo;
    box.z_hi = options.walls->z_hi;
    z_source = "--walls";
  }
  for (auto [lo, hi, axis] : {std::tuple{box.x_lo, box.x_hi, "x"}, std::tuple{box.y_lo, box.y_hi, "y"},
                              std::tuple{box.z_lo, box.z_hi, "z"}})
    if (!(std::isfinite(lo) && std::isfinite(hi) && lo < hi))
      throw InputError(0, std::string("the box is empty in ") + axis + ": [" + number(lo) + ", " +
                              number(hi) + "]");
  return box;
}

// An observable refusing this packing is a problem with the input, not with the arguments.
template <class F>
void guarded(const char* name, F&& f) {
  try {
    f();
  } catch (const std::invalid_argument& e) {
    // The library's messages may already start with the observable's name.
    std::string what = e.what();
    const std::string prefix = std::string(name) + ": ";
    if (what.rfind(prefix, 0) == 0) what.erase(0, prefix.size());
    throw InputError(0, prefix + what);
  }
}

}  // namespace

Result analyze(const Packing& packing, const Options& options) {
  const std::size_t n = packing.positions.size();
  if (n == 0) throw InputError(0, "the file holds no grains");
  const auto wants = [&](const char* name) {
    return std::find(options.observe.begin(), options.observe.end(), name) != options.observe.end();
  };
  if (options.observe.empty()) throw InputError(0, "nothing to observe");
  for (const char* between : {"displacements", "heterogeneity"})
    if (wants(between))
      throw InputError(0, std::string(between) + " are between frames: give a LAMMPS dump of several frames "
                          "with --timestep all");
  std::vector<std::string> notes = packing.notes;

  const Diameter dia = diameter_of(packing, options);
  const double d = dia.value;
  const std::string d_source = dia.source;
  const bool d_known = dia.known;
  if (!d_known) notes.push_back("no diameter given: d = " + number(d) + " assumed (--diameter D)");

  std::string z_source;  // where the walls come from, when not from the box
  const Box box = box_of(packing, options, d, z_source);
  // The base: periods lx and ly (a rectangle; a square one is the case lx = ly).
  const double lx = box.x_hi - box.x_lo, ly = box.y_hi - box.y_lo;
  const double shorter = std::min(lx, ly), z_lo = box.z_lo, z_hi = box.z_hi;
  if (!std::isfinite(lx) || !std::isfinite(ly) || !std::isfinite(z_hi - z_lo))
    throw InputError(0, "the box's extents overflow: " + number(lx) + " x " + number(ly) + " x " +
                            number(z_hi - z_lo));

  if (options.slab) {
    const auto [lo, hi] = *options.slab;
    if (!(std::isfinite(lo) && std::isfinite(hi) && lo < hi))
      throw InputError(0, "the slab must have ZLO < ZHI");
    if (lo < z_lo || hi > z_hi)
      throw InputError(0, "the slab [" + number(lo) + ", " + number(hi) + "] is not inside the box [" +
                              number(z_lo) + ", " + number(z_hi) + "] in z");
  }
  if (!(options.bins >= 1)) throw InputError(0, "bins must be at least 1");


  // Frozen grains: the file's frozen column, and the grains of the --frozen-type species/types.
  const std::vector<bool> frozen = frozen_of(packing, options);
  // Mobile grains first, then frozen ones (the layout normal_contacts() expects), x and y wrapped.
  std::vector<std::size_t> order;
  for (std::size_t i = 0; i < n; ++i)
    if (frozen.empty() || !frozen[i]) order.push_back(i);
  const std::size_t n_mobile = order.size();
  for (std::size_t i = 0; i < n; ++i)
    if (!frozen.empty() && frozen[i]) order.push_back(i);
  std::vector<Vec3> all(n);
  std::vector<Vec3> wrapped_in(n);  // input order
  std::size_t wrapped = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3& x = packing.positions[i];
    if (x.z < z_lo || x.z > z_hi)
      throw InputError(packing.line[i], "grain " + std::to_string(i) + " has z = " + number(x.z) +
                                            ", outside the box's walls [" + number(z_lo) + ", " +
                                            number(z_hi) + "]");
    // Unwrapped positions a few periods out are normal (trajectories); 2^20 periods out, the
    // wrapped position has lost 20 bits: most likely a wrong box or column.
    for (auto [v, lo, period, axis] : {std::tuple{x.x, box.x_lo, lx, "x"}, std::tuple{x.y, box.y_lo, ly, "y"}})
      if (std::abs(v - lo) > 0x1p20 * period)
        throw InputError(packing.line[i], "grain " + std::to_string(i) + " has " + axis + " = " + number(v) +
                                              ", more than 2^20 periods (" + number(period) +
                                              ") from the box: check the box and the columns");
    if (x.x < box.x_lo || x.x >= box.x_hi || x.y < box.y_lo || x.y >= box.y_hi) ++wrapped;
    wrapped_in[i] = {wrap(x.x, box.x_lo, lx), wrap(x.y, box.y_lo, ly), x.z};
  }
  for (std::size_t k = 0; k < n; ++k) all[k] = wrapped_in[order[k]];
  if (wrapped)
    notes.push_back(std::to_string(wrapped) + " grain" + (wrapped == 1 ? " lies" : "s lie") +
                    " outside the box in x or y: wrapped into it (x and y are periodic)");

  if (d_known && d > shorter)
    throw InputError(0, "grains of diameter " + number(d) + " overlap their own periodic images: the base is " +
                            number(lx) + " x " + number(ly) + " (check --box, --diameter and the units)");
  // Coincident: closer than 1e-9 of the mean spacing, or of the box's smallest extent when the
  // grains are sparse in it.
  const double spacing = std::cbrt(lx * ly * (z_hi - z_lo) / n);
  const double scale = std::min({spacing, shorter, z_hi - z_lo});
  check_separations(packing, wrapped_in, lx, ly, 1e-9 * scale,
                    d_known ? std::optional<double>(0.5 * d) : std::nullopt, d);

  // The bulk: mobile grains, within the slab when one is given.
  std::vector<int> bulk;  // indices into `all`
  for (std::size_t k = 0; k < n_mobile; ++k)
    if (!options.slab || (all[k].z >= options.slab->first && all[k].z <= options.slab->second))
      bulk.push_back(static_cast<int>(k));
  const std::string bulk_rule =
      std::string(frozen.empty() ? "all grains" : "grains not frozen") +
      (options.slab ? " with " + number(options.slab->first) + " <= z <= " + number(options.slab->second)
                    : "");
  if (!options.slab)
    notes.push_back("statistics over all " + std::string(frozen.empty() ? "" : "mobile ") +
                    "grains: pass --slab ZLO ZHI to keep only the bulk (the paper leaves out 2 d at "
                    "the floor and at the top)");

  Result result;
  json& r = result.report;
  r["input"] = {{"format", packing.format},
                {"grains", n},
                {"mobile", n_mobile},
                {"frozen", n - n_mobile},
                {"radius_column", !packing.radius.empty()}};
  r["box"] = {{"x_lo", box.x_lo}, {"x_hi", box.x_hi}, {"y_lo", box.y_lo}, {"y_hi", box.y_hi},
              {"z_lo", z_lo},     {"z_hi", z_hi},     {"side_x", lx},     {"side_y", ly},
              {"source", options.box                        ? "--box"
                         : packing.format == "lammps-dump" ? "BOX BOUNDS"
                         : packing.format == "lammps-data" ? "the data file's header"
                                                           : "Lattice="},
              {"periodic", "x y"}, {"walls", "z"}};
  if (!z_source.empty()) r["box"]["z_source"] = z_source;
  if (lx == ly) r["box"]["side"] = lx;  // a square base's one period
  r["diameter"] = {{"value", d}, {"source", d_source}};
  r["bulk"] = {{"grains", bulk.size()}, {"rule", bulk_rule}};
  if (options.slab) r["bulk"]["slab"] = {{"z_lo", options.slab->first}, {"z_hi", options.slab->second}};
  r["observe"] = options.observe;

  Ready g;
  g.n = n;
  g.n_mobile = n_mobile;
  g.all = std::move(all);
  g.order = std::move(order);
  g.bulk = std::move(bulk);
  g.d = d;
  g.lx = lx;
  g.ly = ly;
  g.shorter = shorter;
  g.z_lo = z_lo;
  g.z_hi = z_hi;
  if (wants("voronoi")) guarded("voronoi", [&] { voronoi_report(g, options, notes, result); });
  if (wants("gr")) guarded("gr", [&] { gr_report(g, result); });
  if (wants("forces")) guarded("forces", [&] { forces_report(g, options, notes, result); });

  r["notes"] = notes;
  return result;
}

namespace {

// The per-grain table's rows: `lead`, the grain's id (the file's id column with `file_ids`, else
// its row from 0), x, y, z and the result's columns.
void append_per_grain_rows(std::string& out, const Packing& p, const Result& result, const std::string& lead,
                           bool file_ids) {
  for (std::size_t i = 0; i < p.positions.size(); ++i) {
    const Vec3& x = p.positions[i];
    out += lead + std::to_string(file_ids ? p.id[i] : static_cast<long long>(i)) + ',' + number(x.x) + ',' +
           number(x.y) + ',' + number(x.z);
    for (const auto& v : result.values) out += ',' + number(v[i]);
    out += '\n';
  }
}

}  // namespace

namespace {

std::string name_of_frame(const std::vector<Packing>& frames, std::size_t f) {
  return (frames[f].format == "lammps-dump" ? "the frame at timestep " : "frame ") +
         std::to_string(frames[f].timestep.value_or(static_cast<long long>(f)));
}

// The grains followed across frames: row[f][i] is grain i's row in frame f. By the dump's id
// column (the grains in every frame, ranked by id, so that the rows' order in the file changes
// nothing; `partial` counts the ids left out), or by row in an XYZ trajectory, which has no ids.
struct Matching {
  std::size_t n = 0;
  std::size_t partial = 0;
  std::vector<std::vector<std::size_t>> row;
};
Matching match_grains(const std::vector<Packing>& frames) {
  const auto frame_name = [&](std::size_t f) { return name_of_frame(frames, f); };
  const Packing& first = frames.front();
  Matching m;
  std::size_t& n = m.n;
  std::size_t& partial = m.partial;
  std::vector<std::vector<std::size_t>>& row = m.row;
  n = first.positions.size();
  row.resize(frames.size());
  if (first.id.empty() && first.format != "lammps-dump") {
    // An XYZ trajectory has no ids: its rows keep their grains (as ASE and OVITO write them).
    for (std::size_t f = 0; f < frames.size(); ++f) {
      if (frames[f].positions.size() != n)
        throw InputError(0, frame_name(f) + " has " + std::to_string(frames[f].positions.size()) +
                                " grains, the first " + std::to_string(n) +
                                ": an XYZ trajectory's grains are matched by row, so every frame needs the same "
                                "grains (a LAMMPS dump with an id column can differ)");
      row[f].resize(n);
      std::iota(row[f].begin(), row[f].end(), std::size_t{0});
    }
  } else {
    std::vector<std::map<long long, std::size_t>> rows_of(frames.size());  // id -> row, per frame
    for (std::size_t f = 0; f < frames.size(); ++f) {
      const Packing& p = frames[f];
      if (p.id.size() != p.positions.size())
        throw InputError(0, f == 0 ? "displacements match grains by the dump's id column (a dump's rows come in "
                                     "any order); ITEM: ATOMS has none"
                                   : frame_name(f) + " has no id column");
      for (std::size_t k = 0; k < p.id.size(); ++k)
        if (!rows_of[f].emplace(p.id[k], k).second)
          throw InputError(p.line[k], "id " + std::to_string(p.id[k]) + " appears twice in " + frame_name(f));
    }
    std::vector<long long> common;  // in increasing id
    std::set<long long> seen;
    for (const auto& ids : rows_of)
      for (const auto& [id, k] : ids) seen.insert(id);
    for (const auto& row : rows_of.front()) {
      const long long id = row.first;  // a structured binding cannot be captured before C++20 in clang 14
      if (std::all_of(rows_of.begin(), rows_of.end(), [&](const auto& ids) { return ids.count(id) > 0; }))
        common.push_back(id);
    }
    n = common.size();
    partial = seen.size() - n;
    if (n == 0) throw InputError(0, "no id is in every frame: no grain to follow");
    for (std::size_t f = 0; f < frames.size(); ++f) {
      row[f].resize(n);
      for (std::size_t i = 0; i < n; ++i) row[f][i] = rows_of[f].at(common[i]);
    }
  }
  return m;
}

// Unwrapped positions in units of d, per frame, grain i in the first frame's order: by the dump's
// image flags when every frame has them, else the nearest image of the frame before. `base` gets
// each frame's periods [d].
std::vector<std::vector<Vec3>> unwrapped(const std::vector<Packing>& frames, const Matching& m,
                                         double d, bool images, const Options& options,
                                         std::vector<std::pair<double, double>>& base) {
  const auto frame_name = [&](std::size_t f) { return name_of_frame(frames, f); };
  const std::size_t n = m.n;
  const auto& row = m.row;
  std::vector<std::vector<Vec3>> u(frames.size(), std::vector<Vec3>(n));
  base.assign(frames.size(), {});
  for (std::size_t f = 0; f < frames.size(); ++f) {
    const Packing& p = frames[f];
    if (!options.box && !p.lattice) throw InputError(0, frame_name(f) + " has no box: pass --box");
    const Box box = options.box ? *options.box : *p.lattice;
    const double lx = box.x_hi - box.x_lo, ly = box.y_hi - box.y_lo, lz = box.z_hi - box.z_lo;
    base[f] = {lx / d, ly / d};
    if (!(lx > 0 && ly > 0 && std::isfinite(lx) && std::isfinite(ly)))
      throw InputError(0, frame_name(f) + ": the box is empty or not finite in x or y");
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t k = row[f][i];
      Vec3 x = p.positions[k];
      if (images) {
        x.x += p.image[k][0] * lx;
        x.y += p.image[k][1] * ly;
        x.z += p.image[k][2] * lz;
      } else if (f > 0) {  // the nearest image of the grain's position in the frame before
        const Vec3& prev = u[f - 1][i];
        x.x -= lx * std::round((x.x - prev.x * d) / lx);
        x.y -= ly * std::round((x.y - prev.y * d) / ly);
      }
      u[f][i] = x * (1.0 / d);
    }
  }
  return u;
}

// xi_p at each of the service's fractions, from the grains' positions at the later frame
// (wrapped by PeriodicNeighbors) and the magnitudes of their displacements since the frame before,
// as the service takes a tap's.
json xi_json(const std::vector<Vec3>& u_f, const std::vector<Vec3>& delta,
             const std::vector<int>& grains, const engine::HeterogeneityObserve& xi_spec,
             std::pair<double, double> base, const std::string& frame) {
  std::vector<Vec3> pos;
  std::vector<double> mag;
  for (int i : grains) {
    pos.push_back(u_f[static_cast<std::size_t>(i)]);
    mag.push_back(engine::norm(delta[static_cast<std::size_t>(i)]));
  }
  json xs = json::array();
  for (double frac : xi_spec.fractions) {
    observables::Heterogeneity h;
    try {
      h = observables::heterogeneity(pos, mag, frac, xi_spec.cutoff, base.first, base.second);
    } catch (const std::invalid_argument& e) {  // a base narrower than twice the cutoff
      throw InputError(0, frame + ": heterogeneity: " + e.what());
    }
    xs.push_back({{"p", frac}, {"n", h.n}, {"n_p", h.n_p}, {"s_p", h.s_p}, {"s_total", h.s_total},
                  {"s_random", h.s_random}, {"xi", std::isfinite(h.xi) ? json(h.xi) : json(nullptr)}});
  }
  return xs;
}

// Since the first frame: the total displacement's alpha_2 and the mean square displacement.
json since_first_json(const std::vector<Packing>& frames, const std::vector<std::vector<Vec3>>& u,
                      const std::vector<int>& bulk0) {
  json since = json::array();
  for (std::size_t f = 1; f < frames.size(); ++f) {
    json e{{"timestep", frames[f].timestep.value_or(-1)}, {"grains", bulk0.size()}};
    if (bulk0.size() >= 2) {
      const observables::DisplacementKurtosis k = observables::displacement_kurtosis(u[0], u[f], bulk0);
      double h2 = 0, z2 = 0;
      for (int i : bulk0) {
        const Vec3 t = u[f][static_cast<std::size_t>(i)] - u[0][static_cast<std::size_t>(i)];
        h2 += t.x * t.x + t.y * t.y;
        z2 += t.z * t.z;
      }
      const double m = static_cast<double>(bulk0.size());
      e["alpha2"] = {{"h", k.h}, {"z", k.z}};
      e["msd"] = (h2 + z2) / m;
      e["msd_h"] = h2 / m;
      e["msd_z"] = z2 / m;
    }
    since.push_back(std::move(e));
  }
  return since;
}

}  // namespace

json analyze_series(const std::vector<Packing>& frames, const Options& options, std::ostream* per_grain) {
  if (frames.empty()) throw InputError(0, "the dump holds no frames");
  const auto asked = [&](const char* name) {
    return std::find(options.observe.begin(), options.observe.end(), name) != options.observe.end();
  };
  const bool displacements = asked("displacements"), heterogeneity = asked("heterogeneity");
  Options per_frame = options;
  std::erase_if(per_frame.observe, [](const std::string& o) { return o == "displacements" || o == "heterogeneity"; });
  const auto frame_name = [&](std::size_t f) { return name_of_frame(frames, f); };
  json out;
  out["input"] = {{"format", frames.front().format}, {"frames", frames.size()}};
  json& reports = out["frames"] = json::array();
  std::vector<std::string> columns;  // of the per-grain table, from the first frame
  for (std::size_t f = 0; f < frames.size(); ++f) {
    json rep;
    Result result;
    if (!per_frame.observe.empty()) {
      try {
        result = analyze(frames[f], per_frame);
      } catch (const InputError& e) {
        throw InputError(e.line(), frame_name(f) + ": " + e.message());
      }
      rep = std::move(result.report);
    }
    if (per_grain) {
      const Packing& p = frames[f];
      if (f == 0) {
        columns = {"frame", "timestep", "id", "x", "y", "z"};
        columns.insert(columns.end(), result.columns.begin(), result.columns.end());
        std::string header;
        for (const std::string& c : columns) header += (header.empty() ? "" : ",") + c;
        *per_grain << header << '\n';
      }
      const std::string lead = std::to_string(f) + ',' + std::to_string(p.timestep.value_or(static_cast<long long>(f))) + ',';
      std::string rows;
      append_per_grain_rows(rows, p, result, lead, p.id.size() == p.positions.size());
      *per_grain << rows;
    }
    rep["timestep"] = frames[f].timestep.value_or(-1);
    reports.push_back(std::move(rep));
  }
  if (per_grain) out["per_grain"] = {{"columns", columns}};
  // The frames' headline numbers side by side (Phi(n) of a run made elsewhere, and so on).
  json& series = out["series"];
  series["timestep"] = json::array();
  for (const json& rep : reports) series["timestep"].push_back(rep["timestep"]);
  const auto column = [&](const std::string& pointer) {  // one value per frame, null where none
    json c = json::array();
    const json::json_pointer at(pointer);
    for (const json& rep : reports) c.push_back(rep.contains(at) ? rep.at(at) : json(nullptr));
    return c;
  };
  if (asked("voronoi"))
    for (const char* key : {"phi", "mean", "sigma", "k"})
      series[std::string("voronoi_") + key] = column(std::string("/voronoi/") + key);
  if (asked("forces")) series["coordination"] = column("/forces/coordination/mean");
  if (!displacements && !heterogeneity) return out;

  // Grains matched by id: the grains in every frame (a run that inserts or removes grains keeps
  // the others), ranked by id so that the rows' order in the file changes nothing.
  const Packing& first = frames.front();
  if (frames.size() < 2)
    throw InputError(0, std::string(displacements ? "displacements" : "heterogeneity") +
                            " need two frames or more; the dump has one");
  const Matching matching = match_grains(frames);
  const std::size_t n = matching.n, partial = matching.partial;
  const auto& row = matching.row;
  const Diameter dia = diameter_of(first, options);
  const double d = dia.value;
  const std::vector<bool> frozen = frozen_of(first, options);
  const bool images = std::all_of(frames.begin(), frames.end(),
                                  [&](const Packing& p) { return p.image.size() == p.positions.size(); });
  std::vector<std::pair<double, double>> base;  // each frame's periods [d]
  const std::vector<std::vector<Vec3>> u = unwrapped(frames, matching, d, images, options, base);
  // The bulk at a frame: mobile grains, within the slab when one is given.
  const auto bulk_at = [&](std::size_t f) {
    std::vector<int> b;
    for (std::size_t i = 0; i < n; ++i) {
      if (!frozen.empty() && frozen[row[0][i]]) continue;  // frozen_of is per row of the first frame
      const double z = frames[f].positions[row[f][i]].z;
      if (options.slab && !(z >= options.slab->first && z <= options.slab->second)) continue;
      b.push_back(static_cast<int>(i));
    }
    return b;
  };
  json& dj = out["between_frames"];
  dj["observe"] = json::array();
  if (displacements) dj["observe"].push_back("displacements");
  if (heterogeneity) dj["observe"].push_back("heterogeneity");
  dj["units"] = {{"length", "d"}, {"d", d}, {"d_source", dia.source}};
  dj["matching"] = first.id.empty() ? "by row order (the file has no ids)" : "by the dump's id column";
  dj["grains"] = n;  // followed: in every frame
  if (partial > 0)
    dj["left_out"] = {{"grains", partial},
                      {"why", "in some frames only (inserted or removed during the run): not followed"}};
  dj["unwrapping"] = images ? "the dump's image flags ix iy iz"
                            : "the nearest image of the position in the frame before (assumes a grain moves "
                              "less than half a period between frames)";
  dj["bulk"] = std::string(frozen.empty() ? "all grains" : "grains not frozen") +
               (options.slab ? " with " + number(options.slab->first) + " <= z <= " + number(options.slab->second) +
                                   " at the later frame of each step (since_first: at the first frame)"
                             : "");
  json& steps = dj["steps"] = json::array();
  std::vector<Vec3> before_delta;  // the previous pair's displacements, all grains
  const engine::HeterogeneityObserve xi_spec;  // the service's fractions and cutoff
  if (heterogeneity) dj["xi"] = {{"fractions", xi_spec.fractions}, {"cutoff", xi_spec.cutoff}};
  for (std::size_t f = 1; f < frames.size(); ++f) {
    const std::vector<int> grains = bulk_at(f);
    json st{{"from", frames[f - 1].timestep.value_or(-1)}, {"to", frames[f].timestep.value_or(-1)},
            {"grains", grains.size()}};
    std::vector<Vec3> delta(n);
    for (std::size_t i = 0; i < n; ++i) delta[i] = u[f][i] - u[f - 1][i];
    if (heterogeneity && grains.size() >= 2) {
      // xi_p from the grains' positions at the later frame (wrapped by PeriodicNeighbors) and
      // the magnitudes of their displacements since the frame before, as the service takes a tap's.
      json xs = xi_json(u[f], delta, grains, xi_spec, base[f], frame_name(f));
      st["xi"] = std::move(xs);
    }
    if (!displacements) {
      steps.push_back(std::move(st));
      continue;
    }
    if (grains.size() >= 2) {
      const observables::DisplacementStats ds = observables::displacement_stats(u[f - 1], u[f], grains, options.bins);
      st["p_dz"] = histogram_json(ds.dz);
      st["p_dh"] = histogram_json(ds.dh);
      st["alpha2"] = {{"h", ds.alpha2.h}, {"z", ds.alpha2.z}};
      st["mean_dz"] = ds.mean_dz;
      st["mean_magnitude"] = ds.mean_magnitude;
      if (!before_delta.empty()) {
        std::vector<Vec3> a, b;
        for (int i : grains) {
          a.push_back(before_delta[static_cast<std::size_t>(i)]);
          b.push_back(delta[static_cast<std::size_t>(i)]);
        }
        const std::vector<double> cos = observables::cos_alpha(a, b);
        std::vector<double> defined;
        for (double c : cos)
          if (std::isfinite(c)) defined.push_back(c);
        st["mean_cos_alpha"] = defined.empty() ? json(nullptr) : json(moments(defined).mean);
        st["p_cos_alpha"] = histogram_json(observables::histogram(defined, options.bins, std::pair{-1.0, 1.0}));
      }
    } else {
      st["note"] = "fewer than 2 bulk grains: no statistics";
    }
    before_delta = std::move(delta);
    steps.push_back(std::move(st));
  }
  if (!displacements) return out;
  series["mean_dz"] = json::array({nullptr});  // per frame: since the frame before (none for the first)
  for (const json& st : steps) series["mean_dz"].push_back(st.value("mean_dz", json(nullptr)));
  // Since the first frame: the total displacement's alpha_2 and the mean square displacement.
  const json& since = dj["since_first"] = since_first_json(frames, u, bulk_at(0));
  series["msd"] = json::array({0.0});
  for (const json& e : since) series["msd"].push_back(e.value("msd", json(nullptr)));
  return out;
}

std::string per_grain_csv(const Packing& packing, const Result& result) {
  std::string out = "id,x,y,z";
  for (const auto& c : result.columns) out += "," + c;
  out += '\n';
  append_per_grain_rows(out, packing, result, "", false);
  return out;
}

// --- the command -------------------------------------------------------------------------------

namespace {

double flag_number(const std::string& flag, const std::string& v) {
  const auto d = to_double(v);
  if (!d || !std::isfinite(*d))
    throw std::invalid_argument(flag + " needs numbers, got '" + v + "'");
  return *d;
}

}  // namespace

int analyze_command(const std::vector<std::string>& args) {
  std::optional<std::string> path, csv;
  std::string timestep;
  Options opt;
  bool observe_given = false, series_only = false;
  auto values = [&](std::size_t& k, const std::string& flag, std::size_t count, const char* names) {
    if (k + count >= args.size())
      throw std::invalid_argument(flag + " needs " + std::to_string(count) + " value" +
                                  (count == 1 ? "" : "s") + ": " + names);
    std::vector<std::string> v(args.begin() + k + 1, args.begin() + k + 1 + count);
    k += count;
    return v;
  };
  for (std::size_t k = 0; k < args.size(); ++k) {
    const std::string& a = args[k];
    if (a == "--observe") {
      opt.observe = parse_observables(values(k, a, 1, "LIST")[0]);
      observe_given = true;
    } else if (a == "--box") {
      const auto v = values(k, a, 6, "XMIN XMAX YMIN YMAX ZMIN ZMAX");
      opt.box = Box{flag_number(a, v[0]), flag_number(a, v[1]), flag_number(a, v[2]),
                    flag_number(a, v[3]), flag_number(a, v[4]), flag_number(a, v[5])};
    } else if (a == "--walls") {
      if (k + 1 < args.size() && args[k + 1] == "pack") {
        opt.walls = Walls{true, 0, 0};
        ++k;
      } else {
        const auto v = values(k, a, 2, "ZMIN ZMAX (or pack)");
        opt.walls = Walls{false, flag_number(a, v[0]), flag_number(a, v[1])};
      }
    } else if (a == "--slab") {
      const auto v = values(k, a, 2, "ZLO ZHI");
      opt.slab = std::pair{flag_number(a, v[0]), flag_number(a, v[1])};
    } else if (a == "--per-grain") {
      csv = values(k, a, 1, "OUT.csv")[0];
    } else if (a == "--diameter" || a == "--stiffness") {
      const double v = flag_number(a, values(k, a, 1, a == "--diameter" ? "D" : "KN")[0]);
      if (!(v > 0)) throw std::invalid_argument(a + " must be positive");
      (a == "--diameter" ? opt.diameter : opt.stiffness) = v;
    } else if (a == "--timestep") {
      timestep = values(k, a, 1, "T|last|all")[0];
      if (timestep.empty()) throw std::invalid_argument("--timestep needs a whole number, 'last' or 'all'");
    } else if (a == "--frozen-type") {
      const std::string list = values(k, a, 1, "T[,T...]")[0];
      for (std::size_t i = 0;;) {
        const std::size_t c = list.find(',', i);
        std::string t = list.substr(i, c == std::string::npos ? std::string::npos : c - i);
        if (t.empty()) throw std::invalid_argument("--frozen-type: an empty type in '" + list + "'");
        opt.frozen_types.push_back(std::move(t));
        if (c == std::string::npos) break;
        i = c + 1;
      }
    } else if (a == "--series-only") {
      series_only = true;
    } else if (a == "--bins") {
      const auto v = to_integer(values(k, a, 1, "N")[0]);
      if (!v || *v < 1 || *v > 100000) throw std::invalid_argument("--bins needs a whole number in [1, 100000]");
      opt.bins = static_cast<int>(*v);
    } else if (a.rfind("--", 0) == 0) {
      throw std::invalid_argument("unknown option " + a);
    } else if (path) {
      throw std::invalid_argument("analyze takes one packing file");
    } else {
      path = a;
    }
  }
  if (!path) throw std::invalid_argument("analyze takes one packing file");
  if (!observe_given) {
    std::string known;
    for (const auto& o : known_observables()) known += (known.empty() ? "" : ",") + std::string(o.name);
    throw std::invalid_argument("analyze needs --observe LIST (from " + known + ")");
  }

  // "-": the packing from standard input (a pipe: `zcat run.lammpstrj.gz | taplab analyze - ...`).
  std::string text;
  if (*path == "-") {
    text.assign(std::istreambuf_iterator<char>(std::cin), std::istreambuf_iterator<char>());
    path = "(standard input)";
  } else {
    std::ifstream in(*path, std::ios::binary);
    if (!in) {
      std::cerr << "taplab analyze: cannot read " << *path << '\n';
      return 2;
    }
    text.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  if (series_only && timestep != "all") throw std::invalid_argument("--series-only goes with --timestep all");
  if (timestep == "all") {
    // Every frame of a dump, and the displacements between them.
    json series;
    std::ofstream table;
    if (csv) {
      table.open(*csv, std::ios::binary);
      if (!table) {
        std::cerr << "taplab analyze: cannot write " << *csv << '\n';
        return 1;
      }
    }
    try {
      series = analyze_series(read_frames(text), opt, csv ? &table : nullptr);
    } catch (const InputError& e) {
      std::cerr << "taplab analyze: " << *path << ": " << e.what() << '\n';
      return 2;
    }
    if (csv) {
      table.close();
      if (!table) {
        std::cerr << "taplab analyze: cannot write " << *csv << '\n';
        return 1;
      }
      series["per_grain"]["file"] = *csv;
    }
    series["input"]["file"] = *path;
    if (!series["frames"].empty())
      for (const auto& note : series["frames"][0].value("notes", json::array()))
        std::cerr << "taplab analyze: note: " << note.get<std::string>() << '\n';
    if (series_only) {
      // The arrays alone, and each step's numbers without its histograms: thousands of frames.
      series.erase("frames");
      if (series.contains("between_frames"))
        for (auto& st : series["between_frames"]["steps"])
          for (const char* h : {"p_dz", "p_dh", "p_cos_alpha"}) st.erase(h);
    }
    std::cout << series.dump(2) << '\n';
    return 0;
  }
  Packing packing;
  Result result;
  try {
    packing = read_packing(text, timestep);
    result = analyze(packing, opt);
  } catch (const InputError& e) {
    std::cerr << "taplab analyze: " << *path << ": " << e.what() << '\n';
    return 2;
  }
  result.report["input"]["file"] = *path;
  if (csv) {
    std::ofstream out(*csv, std::ios::binary);
    out << per_grain_csv(packing, result);
    out.close();
    if (!out) {
      std::cerr << "taplab analyze: cannot write " << *csv << '\n';
      return 1;
    }
    std::vector<std::string> header = {"id", "x", "y", "z"};
    header.insert(header.end(), result.columns.begin(), result.columns.end());
    result.report["per_grain"] = {{"file", *csv}, {"columns", header}};
  }
  for (const auto& note : result.report["notes"]) std::cerr << "taplab analyze: note: " << note.get<std::string>() << '\n';
  std::cout << result.report.dump(2) << '\n';
  return 0;
}

}  // namespace taplab::server::analyze
