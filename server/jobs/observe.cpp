#include "server/jobs/observe.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <numbers>
#include <optional>
#include <stdexcept>

#include "api/scene_json.hpp"
#include "observables/contacts.hpp"
#include "observables/diffusion.hpp"
#include "observables/displacements.hpp"
#include "observables/heterogeneity.hpp"
#include "observables/histogram.hpp"
#include "observables/radial_distribution.hpp"
#include "observables/voronoi.hpp"

namespace taplab::server {
namespace {

using engine::Scene;
using engine::Vec3;
using nlohmann::json;
using Ptr = json::json_pointer;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kSphere = std::numbers::pi / 6;  // V_0 / d^3
// Aste and Di Matteo's v_min for the k-Gamma of monodisperse spheres (PHYSICS.md §5) [d^3]: the
// smallest Voronoi cell of touching spheres, the regular dodecahedron around one.
constexpr double kAsteVmin = 0.694;

// ---------------------------------------------------------------------------------------------
// JSON numbers: NaN (and infinities) as null, whole counts as integers.

json num(double x) { return std::isfinite(x) ? json(x) : json(nullptr); }
json count(double n) { return json(static_cast<std::int64_t>(n)); }
double get(const json& j) { return j.is_number() ? j.get<double>() : kNaN; }
double get(const json& j, const Ptr& p) { return get(j.at(p)); }

json nums(std::span<const double> v) {
  json a = json::array();
  for (double x : v) a.push_back(num(x));
  return a;
}
json counts(std::span<const double> v) {
  json a = json::array();
  for (double x : v) a.push_back(count(x));
  return a;
}
std::vector<double> doubles(const json& a) {
  std::vector<double> v;
  v.reserve(a.size());
  for (const auto& x : a) v.push_back(get(x));
  return v;
}

// ---------------------------------------------------------------------------------------------
// Central moments, mergeable: n, mean and the sums of (x - mean)^k, k = 2, 3, 4 (Terriberry's
// one-pass update; Pebay's pairwise merge).

struct Moments {
  double n = 0, mean = 0, m2 = 0, m3 = 0, m4 = 0;

  void add(double x) {
    const double n1 = n;
    n += 1;
    const double delta = x - mean, delta_n = delta / n, delta_n2 = delta_n * delta_n;
    const double term1 = delta * delta_n * n1;
    mean += delta_n;
    m4 += term1 * delta_n2 * (n * n - 3 * n + 3) + 6 * delta_n2 * m2 - 4 * delta_n * m3;
    m3 += term1 * delta_n * (n - 2) - 3 * delta_n * m2;
    m2 += term1;
  }
  void merge(const Moments& b) {
    if (b.n == 0) return;
    if (n == 0) {
      *this = b;
      return;
    }
    const double na = n, nb = b.n, nn = na + nb;
    const double delta = b.mean - mean, d2 = delta * delta;
    Moments r;
    r.n = nn;
    r.mean = mean + delta * nb / nn;
    r.m2 = m2 + b.m2 + d2 * na * nb / nn;
    r.m3 = m3 + b.m3 + delta * d2 * na * nb * (na - nb) / (nn * nn) + 3 * delta * (na * b.m2 - nb * m2) / nn;
    r.m4 = m4 + b.m4 + d2 * d2 * na * nb * (na * na - na * nb + nb * nb) / (nn * nn * nn) +
           6 * d2 * (na * na * b.m2 + nb * nb * m2) / (nn * nn) + 4 * delta * (na * b.m3 - nb * m3) / nn;
    *this = r;
  }
  double average() const { return n > 0 ? mean : kNaN; }
  double sample_sd() const { return n > 1 ? std::sqrt(m2 / (n - 1)) : kNaN; }
  double standard_error() const { return n > 1 ? std::sqrt(m2 / (n - 1) / n) : kNaN; }
  // Population skewness m3/m2^(3/2) and excess kurtosis m4/(3 m2^2) - 1 (PHYSICS.md §5).
  double skewness() const { return n > 1 && m2 > 0 ? std::sqrt(n) * m3 / std::pow(m2, 1.5) : kNaN; }
  double excess_kurtosis() const { return n > 1 && m2 > 0 ? n * m4 / (3 * m2 * m2) - 1 : kNaN; }

  json to_json() const {
    return {{"n", count(n)}, {"mean", num(average())}, {"m2", num(m2)}, {"m3", num(m3)}, {"m4", num(m4)}};
  }
  static Moments from_json(const json& j) {
    Moments m;
    m.n = get(j.at("n"));
    if (m.n > 0) {
      m.mean = get(j.at("mean"));
      m.m2 = get(j.at("m2"));
      m.m3 = get(j.at("m3"));
      m.m4 = get(j.at("m4"));
    }
    return m;
  }
};

// Co-moments of (x, y) for a least-squares line y = a + b x, mergeable.
struct CoMoments {
  double n = 0, mx = 0, my = 0, cxx = 0, cxy = 0, cyy = 0;

  void add(double x, double y) {
    n += 1;
    const double dx = x - mx;
    mx += dx / n;
    const double dy = y - my;
    my += dy / n;
    cxx += dx * (x - mx);
    cxy += dx * (y - my);
    cyy += dy * (y - my);
  }
  void merge(const CoMoments& b) {
    if (b.n == 0) return;
    if (n == 0) {
      *this = b;
      return;
    }
    const double nn = n + b.n, dx = b.mx - mx, dy = b.my - my, f = n * b.n / nn;
    CoMoments r;
    r.n = nn;
    r.mx = mx + dx * b.n / nn;
    r.my = my + dy * b.n / nn;
    r.cxx = cxx + b.cxx + dx * dx * f;
    r.cxy = cxy + b.cxy + dx * dy * f;
    r.cyy = cyy + b.cyy + dy * dy * f;
    *this = r;
  }
  json to_json() const {
    return {{"n", count(n)}, {"mean_x", num(n > 0 ? mx : kNaN)}, {"mean_y", num(n > 0 ? my : kNaN)},
            {"cxx", num(cxx)},  {"cxy", num(cxy)},                  {"cyy", num(cyy)}};
  }
  static CoMoments from_json(const json& j) {
    CoMoments c;
    c.n = get(j.at("n"));
    if (c.n > 0) {
      c.mx = get(j.at("mean_x"));
      c.my = get(j.at("mean_y"));
      c.cxx = get(j.at("cxx"));
      c.cxy = get(j.at("cxy"));
      c.cyy = get(j.at("cyy"));
    }
    return c;
  }
};

// ---------------------------------------------------------------------------------------------
// Histograms and binned means on ranges the scene fixes. The edges and the bin of a value are
// those of observables::histogram / binned_mean: [edges[b], edges[b+1]), the last bin closed.

struct Bins {
  double lo, hi, width;
  int n;
  Bins(double lo_, double hi_, int n_) : lo(lo_), hi(hi_), width((hi_ - lo_) / n_), n(n_) {}
  int of(double x) const {
    if (!std::isfinite(x) || x < lo || x > hi) return -1;
    return std::clamp(static_cast<int>((x - lo) / width), 0, n - 1);
  }
};

// {edges, counts, density, samples, below, above, undefined}: values below lo, above hi and not
// finite (NaN: undefined for that grain) are counted apart; density = counts / (samples width).
json histogram_json(std::span<const double> values, int bins, double lo, double hi) {
  const observables::Histogram h = observables::histogram(values, bins, std::pair{lo, hi});
  double below = 0, above = 0, undefined = 0;
  for (double v : values) {
    if (!std::isfinite(v)) ++undefined;
    else if (v < lo) ++below;
    else if (v > hi) ++above;
  }
  return {{"edges", nums(h.edges)}, {"counts", counts(h.counts)}, {"samples", count(double(h.samples))},
          {"below", count(below)},  {"above", count(above)},      {"undefined", count(undefined)}};
}

// {edges, centre, count, mean, m2}: per bin of x, the mean of y and the sum of squares about it
// (pairs with x outside the range or non-finite, or y non-finite, are left out).
json binned_json(std::span<const double> x, std::span<const double> y, int bins, double lo, double hi) {
  const observables::Histogram edges = observables::histogram({}, bins, std::pair{lo, hi});
  const Bins b(lo, hi, bins);
  std::vector<Moments> m(bins);
  for (std::size_t i = 0; i < x.size(); ++i) {
    const int k = b.of(x[i]);
    if (k >= 0 && std::isfinite(y[i])) m[k].add(y[i]);
  }
  json j = {{"edges", nums(edges.edges)}};
  std::vector<double> centre(bins), n(bins), mean(bins), m2(bins);
  for (int k = 0; k < bins; ++k) {
    centre[k] = 0.5 * (edges.edges[k] + edges.edges[k + 1]);
    n[k] = m[k].n;
    mean[k] = m[k].average();
    m2[k] = m[k].m2;
  }
  j["centre"] = nums(centre);
  j["count"] = counts(n);
  j["mean"] = nums(mean);
  j["m2"] = nums(m2);
  return j;
}

// ---------------------------------------------------------------------------------------------
// What a result says about pooling. Members not named are derived (recomputed after pooling).

struct PoolSpec {
  std::vector<std::string> same;              // equal in every result (copied)
  std::vector<std::string> histogram;         // histogram_json objects: counts add
  std::vector<std::string> binned;            // binned_json objects: per bin moments merge
  std::vector<std::string> moments;           // Moments objects merge
  std::vector<std::string> moments_array;     // arrays of Moments objects merge elementwise
  std::vector<std::string> comoments;         // CoMoments objects merge
  std::vector<std::string> sum;               // numbers or arrays of numbers add
  std::vector<std::string> min, max;          // smallest, largest (null ignored)
  std::vector<std::string> collect;           // per result: become arrays in input order
  std::vector<std::string> realization_mean;  // derived scalars: mean and standard error over results

  json to_json() const {
    json j = json::object();
    auto put = [&](const char* key, const std::vector<std::string>& v) {
      if (!v.empty()) j[key] = v;
    };
    put("same", same);
    put("histogram", histogram);
    put("binned", binned);
    put("moments", moments);
    put("moments_array", moments_array);
    put("comoments", comoments);
    put("sum", sum);
    put("min", min);
    put("max", max);
    put("collect", collect);
    put("realization_mean", realization_mean);
    return j;
  }
};

std::vector<std::string> list_of(const json& spec, const char* key) {
  return spec.contains(key) ? spec.at(key).get<std::vector<std::string>>() : std::vector<std::string>{};
}

// ---------------------------------------------------------------------------------------------
// Derived members: the single code path for one result and for a pooled one.

void derive_histogram(json& h) {
  const std::vector<double> edges = doubles(h.at("edges"));
  const std::vector<double> c = doubles(h.at("counts"));
  const double samples = get(h.at("samples"));
  std::vector<double> density(c.size(), 0.0);
  for (std::size_t k = 0; k < c.size(); ++k) {
    const double width = edges[k + 1] - edges[k];
    if (samples > 0 && width > 0) density[k] = c[k] / (samples * width);
  }
  h["density"] = nums(density);
}

void derive_binned(json& b) {
  const std::vector<double> n = doubles(b.at("count")), m2 = doubles(b.at("m2"));
  std::vector<double> se(n.size(), kNaN);
  for (std::size_t k = 0; k < n.size(); ++k)
    if (n[k] > 1) se[k] = std::sqrt(m2[k] / (n[k] - 1) / n[k]);
  b["standard_error"] = nums(se);
}

json line_fit(const CoMoments& c) {
  const double slope = c.n > 1 && c.cxx > 0 ? c.cxy / c.cxx : kNaN;
  return {{"slope", num(slope)}, {"intercept", num(c.n > 0 ? c.my - slope * c.mx : kNaN)}};
}

void derive_voronoi(json& j) {
  const Moments m = Moments::from_json(j.at("moments"));
  const double mean = m.average(), sigma = m.sample_sd(), skew = m.skewness();
  const double vmin = get(j.at("min"));
  j["mean"] = num(mean);
  j["sigma"] = num(sigma);
  j["skewness"] = num(skew);
  auto k_of = [&](double v0) { return sigma > 0 ? (mean - v0) * (mean - v0) / (sigma * sigma) : kNaN; };
  j["k"] = {{"sample_min", num(k_of(vmin))},
            {"aste", num(k_of(kAsteVmin))},
            {"moments", num(skew > 0 ? 4 / (skew * skew) : kNaN)},
            {"v_min_moments", num(skew > 0 ? mean - 2 * sigma / skew : kNaN)}};
  j["phi_voronoi"] = num(mean > 0 ? kSphere / mean : kNaN);
  // The collapse sigma_v P(v) against (v - <v>)/sigma_v: the axes of P(v) rescaled.
  json x = json::array(), y = json::array();
  if (sigma > 0) {
    const std::vector<double> edges = doubles(j.at("p_v").at("edges"));
    const std::vector<double> density = doubles(j.at("p_v").at("density"));
    for (std::size_t k = 0; k < density.size(); ++k) {
      x.push_back(num((0.5 * (edges[k] + edges[k + 1]) - mean) / sigma));
      y.push_back(num(sigma * density[k]));
    }
  }
  j["collapse"] = {{"x", x}, {"y", y}};
}

void derive_gr(json& j) {
  const std::vector<double> pairs = doubles(j.at("pairs")), ideal = doubles(j.at("ideal"));
  std::vector<double> g(pairs.size(), kNaN);
  for (std::size_t k = 0; k < g.size(); ++k)
    if (ideal[k] > 0) g[k] = pairs[k] / ideal[k];
  j["g"] = nums(g);
  const double volume = get(j.at("slab_volume"));
  j["density"] = num(volume > 0 ? get(j.at("partners")) / volume : kNaN);
}

void derive_forces(json& j) {
  const Moments m = Moments::from_json(j.at("force_moments"));
  j["mean_force"] = num(m.average());
  j["mean_force_dyn"] = num(m.average() * get(j.at("weight_dyn")));
  const double bulk = get(j.at("coordination_grains"));
  j["coordination"] = num(bulk > 0 ? get(j.at("coordination_contacts")) / bulk : kNaN);
}

void derive_displacements(json& j) {
  const Moments h = Moments::from_json(j.at("moments_h")), z = Moments::from_json(j.at("moments_z"));
  j["alpha2"] = {{"h", num(h.excess_kurtosis())}, {"z", num(z.excess_kurtosis())}};
  j["mean_dz"] = num(z.average());
  j["mean_magnitude"] = num(Moments::from_json(j.at("moments_magnitude")).average());
}

void derive_heterogeneity(json& j) {
  for (auto& e : j.at("fractions")) {
    const double s_p = get(e.at("s_p")), s_random = get(e.at("s_random"));
    e["xi"] = num(s_random > 0 ? (s_p - s_random) / s_random : kNaN);
  }
}

void derive_correlations(json& j) {
  for (auto& [name, fit] : j.at("fits").items()) {
    const json line = line_fit(CoMoments::from_json(fit.at("comoments")));
    fit["slope"] = line.at("slope");
    fit["intercept"] = line.at("intercept");
  }
}

void derive_msd(json& j) {
  json a_h = json::array(), a_z = json::array();
  for (const auto& m : j.at("moments_h")) a_h.push_back(num(Moments::from_json(m).excess_kurtosis()));
  for (const auto& m : j.at("moments_z")) a_z.push_back(num(Moments::from_json(m).excess_kurtosis()));
  j["alpha2"] = {{"h", a_h}, {"z", a_z}};
  const Moments d = Moments::from_json(j.at("diffusion").at("d_moments"));
  j["diffusion"]["D"] = num(d.average());
  j["diffusion"]["standard_error"] = num(d.standard_error());
}

void derive(std::string_view name, json& j) {
  const json& spec = j.at("pooling");
  for (const auto& p : list_of(spec, "histogram")) derive_histogram(j.at(Ptr(p)));
  for (const auto& p : list_of(spec, "binned")) derive_binned(j.at(Ptr(p)));
  if (name == "voronoi") derive_voronoi(j);
  else if (name == "gr") derive_gr(j);
  else if (name == "forces") derive_forces(j);
  else if (name == "displacements") derive_displacements(j);
  else if (name == "heterogeneity") derive_heterogeneity(j);
  else if (name == "correlations") derive_correlations(j);
  else if (name == "msd") derive_msd(j);
}

// ---------------------------------------------------------------------------------------------
// The pack: slab and bulk grains, exactly as the engine's bulk_phi.

struct Pack {
  double d = 0, r = 0, side = 0;
  double floor_top = 0, pack_top = 0, slab_lo = 0, slab_hi = 0;
  bool slab_empty = true;
  std::vector<int> bulk;  // mobile grains with slab_lo <= z <= slab_hi
};

Pack pack_of(const Scene& scene, std::span<const Vec3> all, int n_mobile) {
  if (n_mobile < 0 || static_cast<std::size_t>(n_mobile) > all.size())
    throw std::invalid_argument("n_mobile outside [0, number of grains]");
  Pack p;
  p.d = scene.grains.diameter;
  p.r = 0.5 * p.d;
  p.side = scene.box.side;
  const int n = static_cast<int>(all.size());
  switch (scene.floor.type) {
    case engine::FloorType::flat: p.floor_top = 0.0; break;
    case engine::FloorType::rough:
      if (n == n_mobile) {
        p.floor_top = 0.0;
      } else {
        double top = all[n_mobile].z;
        for (int j = n_mobile; j < n; ++j) top = std::max(top, all[j].z);
        p.floor_top = top + p.r;
      }
      break;
    case engine::FloorType::none:
      if (n_mobile == 0) {
        p.floor_top = 0.0;
      } else {
        double bottom = all[0].z;
        for (int i = 0; i < n_mobile; ++i) bottom = std::min(bottom, all[i].z);
        p.floor_top = bottom - p.r;
      }
      break;
  }
  if (n_mobile == 0) {
    p.pack_top = p.floor_top;
  } else {
    double top = all[0].z;
    for (int i = 0; i < n_mobile; ++i) top = std::max(top, all[i].z);
    p.pack_top = top + p.r;
  }
  p.slab_lo = p.floor_top + scene.measure.slab_bottom * p.d;
  p.slab_hi = p.pack_top - scene.measure.slab_top * p.d;
  p.slab_empty = !(p.slab_hi > p.slab_lo);
  if (p.slab_empty) {
    p.slab_hi = p.slab_lo;
    return p;
  }
  for (int i = 0; i < n_mobile; ++i)
    if (all[i].z >= p.slab_lo && all[i].z <= p.slab_hi) p.bulk.push_back(i);
  return p;
}

json bulk_json(const Pack& p) {
  return {{"slab", {p.slab_lo, p.slab_hi}}, {"grains", p.bulk.size()}};
}

// The scene's resolved entry for one observable (its parameters as the scene says them).
json parameters_of(const Scene& scene, std::string_view name) {
  Scene only;
  only.observe = scene.observe;
  return api::scene_to_json(only).at("observe").at(std::string(name));
}

json header(std::string_view name, int tap, const Scene& scene) {
  return {{"observable", name}, {"tap", tap}, {"parameters", parameters_of(scene, name)}};
}

// ---------------------------------------------------------------------------------------------
// One tap: shared intermediate results, computed on first use.

class TapContext {
 public:
  TapContext(const Scene& scene, int tap, std::span<const Vec3> all, int n_mobile,
             std::span<const Vec3> previous, const engine::Model& model, std::span<const Vec3> before_previous)
      : scene_(scene), tap_(tap), all_(all), n_mobile_(n_mobile), previous_(previous),
        before_previous_(before_previous), model_(model), pack_(pack_of(scene, all, n_mobile)) {
    weight_ = model.mass * model.g_unit;
  }

  const Pack& pack() const { return pack_; }
  int tap() const { return tap_; }
  const Scene& scene() const { return scene_; }
  std::span<const Vec3> all() const { return all_; }
  int n_mobile() const { return n_mobile_; }
  double weight() const { return weight_; }

  // Voronoi volumes of every grain [cm^3], and the domain.
  const std::vector<double>& volumes() {
    if (!volumes_) {
      double z_min = std::numeric_limits<double>::infinity(), z_max = -z_min;
      for (const auto& p : all_) {
        z_min = std::min(z_min, p.z);
        z_max = std::max(z_max, p.z);
      }
      if (all_.empty()) throw std::invalid_argument("voronoi: no grains");
      z_lo_ = z_min >= 0 ? 0.0 : z_min - pack_.r;
      z_hi_ = z_max + pack_.d;
      volumes_ = observables::voronoi_volumes(all_, pack_.side, z_lo_, z_hi_);
    }
    return *volumes_;
  }
  double z_lo() const { return z_lo_; }
  double z_hi() const { return z_hi_; }

  const std::vector<observables::Contact>& contacts() {
    if (!contacts_) contacts_ = observables::normal_contacts(all_, n_mobile_, pack_.side, pack_.d, model_.elastic());
    return *contacts_;
  }
  // C_i [dyn] of every grain.
  const std::vector<double>& compression() {
    if (!compression_) compression_ = observables::compression(contacts(), all_.size());
    return *compression_;
  }

  // Delta_i = r_i(n) - r_i(n-1) [cm] of every mobile grain.
  const std::vector<Vec3>& displacements() {
    if (!displacements_) {
      if (previous_.size() != static_cast<std::size_t>(n_mobile_))
        throw std::invalid_argument("the positions after tap " + std::to_string(tap_ - 1) + " are needed (" +
                                    std::to_string(n_mobile_) + " mobile grains), got " +
                                    std::to_string(previous_.size()));
      displacements_.emplace(static_cast<std::size_t>(n_mobile_));
      for (int i = 0; i < n_mobile_; ++i) (*displacements_)[i] = all_[i] - previous_[i];
    }
    return *displacements_;
  }
  bool has_before_previous() const {
    return before_previous_.size() == static_cast<std::size_t>(n_mobile_) && n_mobile_ > 0;
  }
  std::span<const Vec3> before_previous() const { return before_previous_; }
  std::span<const Vec3> previous() const { return previous_; }

 private:
  const Scene& scene_;
  int tap_;
  std::span<const Vec3> all_;
  int n_mobile_;
  std::span<const Vec3> previous_, before_previous_;
  const engine::Model& model_;
  Pack pack_;
  double weight_ = 0;
  double z_lo_ = 0, z_hi_ = 0;
  std::optional<std::vector<double>> volumes_;
  std::optional<std::vector<observables::Contact>> contacts_;
  std::optional<std::vector<double>> compression_;
  std::optional<std::vector<Vec3>> displacements_;
};

// ---- voronoi

json voronoi_result(TapContext& c, std::vector<double>& per_grain) {
  const auto& spec = *c.scene().observe.voronoi;
  const Pack& p = c.pack();
  const double d3 = p.d * p.d * p.d;
  const std::vector<double>& vol = c.volumes();
  std::vector<double> v;
  v.reserve(p.bulk.size());
  Moments m;
  double lo = kNaN, hi = kNaN;
  for (int i : p.bulk) {
    const double x = vol[i] / d3;
    v.push_back(x);
    m.add(x);
    lo = std::isnan(lo) ? x : std::min(lo, x);
    hi = std::isnan(hi) ? x : std::max(hi, x);
  }
  double total = 0;
  for (double x : vol) total += x;
  json j = header("voronoi", c.tap(), c.scene());
  j["units"] = {{"v", "d^3"}, {"p_v.density", "1/d^3"}, {"bulk.slab", "cm"}, {"domain", "cm"}};
  j["bulk"] = bulk_json(p);
  j["domain"] = {{"side", p.side}, {"z_lo", c.z_lo()}, {"z_hi", c.z_hi()}};
  j["p_v"] = histogram_json(v, spec.bins, spec.range[0], spec.range[1]);
  j["moments"] = m.to_json();
  j["min"] = num(lo);
  j["max"] = num(hi);
  // The cells of every grain fill the box: this ratio is 1 up to rounding.
  j["volume_check"] = num(total / (p.side * p.side * (c.z_hi() - c.z_lo())));
  PoolSpec pool;
  pool.same = {"/parameters", "/units"};
  pool.histogram = {"/p_v"};
  pool.moments = {"/moments"};
  pool.sum = {"/bulk/grains"};
  pool.min = {"/min"};
  pool.max = {"/max"};
  pool.collect = {"/tap", "/bulk/slab", "/domain", "/volume_check"};
  pool.realization_mean = {"/mean", "/sigma", "/k/sample_min", "/k/aste", "/k/moments", "/phi_voronoi"};
  j["pooling"] = pool.to_json();
  per_grain.resize(static_cast<std::size_t>(c.n_mobile()));
  for (int i = 0; i < c.n_mobile(); ++i) per_grain[i] = vol[i] / d3;
  return j;
}

// ---- gr

json gr_result(TapContext& c) {
  const auto& spec = *c.scene().observe.gr;
  const Pack& p = c.pack();
  json j = header("gr", c.tap(), c.scene());
  j["units"] = {{"r", "d"}, {"density", "1/d^3"}, {"slab_volume", "d^3"}, {"bulk.slab", "cm"}};
  j["bulk"] = bulk_json(p);
  const double d3 = p.d * p.d * p.d;
  std::vector<double> edges(spec.bins + 1), r(spec.bins), pairs(spec.bins, 0.0), ideal(spec.bins, 0.0);
  double partners = 0, slab_volume = 0;
  if (!p.slab_empty) {
    const auto g = observables::radial_distribution(c.all(), p.bulk, p.side, p.slab_lo, p.slab_hi, spec.r_max * p.d,
                                                    spec.bins);
    for (int k = 0; k <= spec.bins; ++k) edges[k] = g.edges[k] / p.d;
    for (int k = 0; k < spec.bins; ++k) {
      r[k] = g.r[k] / p.d;
      pairs[k] = g.pairs[k];
      ideal[k] = g.ideal[k];
    }
    partners = static_cast<double>(g.partners);
    slab_volume = p.side * p.side * (p.slab_hi - p.slab_lo) / d3;
  } else {
    const observables::Histogram h = observables::histogram({}, spec.bins, std::pair{0.0, spec.r_max});
    edges = h.edges;
    for (int k = 0; k < spec.bins; ++k) r[k] = 0.5 * (edges[k] + edges[k + 1]);
  }
  j["edges"] = nums(edges);
  j["r"] = nums(r);
  j["pairs"] = counts(pairs);
  j["ideal"] = nums(ideal);
  j["partners"] = count(partners);
  j["slab_volume"] = num(slab_volume);
  PoolSpec pool;
  pool.same = {"/parameters", "/units", "/edges", "/r"};
  pool.sum = {"/bulk/grains", "/pairs", "/ideal", "/partners", "/slab_volume"};
  pool.collect = {"/tap", "/bulk/slab"};
  j["pooling"] = pool.to_json();
  return j;
}

// ---- forces

json forces_result(TapContext& c, std::vector<double>& per_grain) {
  const auto& spec = *c.scene().observe.forces;
  const Pack& p = c.pack();
  const double z_lo = spec.slab ? (*spec.slab)[0] : p.slab_lo;
  const double z_hi = spec.slab ? (*spec.slab)[1] : p.slab_hi;
  const auto& contacts = c.contacts();
  const double weight = c.weight();
  std::vector<double> f;
  Moments m;
  for (const auto& k : contacts)
    if (k.point.z > z_lo && k.point.z < z_hi) {
      f.push_back(k.force);
      m.add(k.force / weight);
    }
  const double mean = m.average() * weight;
  std::vector<double> reduced;
  reduced.reserve(f.size());
  for (double x : f) reduced.push_back(mean > 0 ? x / mean : kNaN);
  // Coordination of the bulk grains: contacts (with mobile or floor grains) per grain.
  std::vector<int> per(static_cast<std::size_t>(c.n_mobile()), 0);
  for (const auto& k : contacts) {
    ++per[k.i];
    if (k.j < c.n_mobile()) ++per[k.j];
  }
  double ends = 0;
  for (int i : p.bulk) ends += per[i];

  json j = header("forces", c.tap(), c.scene());
  j["units"] = {{"f", "<f>"}, {"mean_force", "m g"}, {"mean_force_dyn", "dyn"}, {"weight_dyn", "dyn"},
                {"slab", "cm"}, {"bulk.slab", "cm"}};
  j["bulk"] = bulk_json(p);
  j["slab"] = {z_lo, z_hi};
  j["weight_dyn"] = weight;
  j["contacts"] = contacts.size();
  j["p_f"] = histogram_json(reduced, spec.bins, spec.range[0], spec.range[1]);
  j["force_moments"] = m.to_json();
  j["coordination_contacts"] = count(ends);
  j["coordination_grains"] = p.bulk.size();
  PoolSpec pool;
  pool.same = {"/parameters", "/units", "/weight_dyn"};
  pool.histogram = {"/p_f"};
  pool.moments = {"/force_moments"};
  pool.sum = {"/bulk/grains", "/contacts", "/coordination_contacts", "/coordination_grains"};
  pool.collect = {"/tap", "/bulk/slab", "/slab"};
  pool.realization_mean = {"/mean_force", "/coordination"};
  j["pooling"] = pool.to_json();
  const auto& comp = c.compression();
  per_grain.resize(static_cast<std::size_t>(c.n_mobile()));
  for (int i = 0; i < c.n_mobile(); ++i) per_grain[i] = comp[i] / weight;
  return j;
}

// ---- displacements

json displacements_result(TapContext& c, std::vector<double>& per_grain) {
  const auto& spec = *c.scene().observe.displacements;
  const Pack& p = c.pack();
  const auto& delta = c.displacements();
  std::vector<double> dz, dh;
  Moments mz, mh, mm;
  for (int i : p.bulk) {
    const Vec3 u = delta[i] * (1.0 / p.d);
    dz.push_back(u.z);
    dh.push_back(std::abs(u.x));
    dh.push_back(std::abs(u.y));
    mz.add(u.z);
    mh.add(u.x);
    mh.add(u.y);
    mm.add(engine::norm(u));
  }
  // cos alpha between the displacement of the tap before and this one's (NaN for a zero one).
  std::vector<double> cos;
  if (c.has_before_previous()) {
    std::vector<Vec3> before, now;
    for (int i : p.bulk) {
      before.push_back(c.previous()[i] - c.before_previous()[i]);
      now.push_back(delta[i]);
    }
    cos = observables::cos_alpha(before, now);
  }
  json j = header("displacements", c.tap(), c.scene());
  j["units"] = {{"dz", "d"}, {"dh", "d"}, {"mean_dz", "d"}, {"mean_magnitude", "d"}, {"moments", "d"},
                {"bulk.slab", "cm"}};
  j["bulk"] = bulk_json(p);
  j["p_dz"] = histogram_json(dz, spec.bins, -spec.max, spec.max);
  j["p_dh"] = histogram_json(dh, spec.bins, 0.0, spec.max);
  j["p_cos_alpha"] = histogram_json(cos, spec.bins, -1.0, 1.0);
  j["cos_alpha_available"] = c.has_before_previous();
  j["moments_z"] = mz.to_json();
  j["moments_h"] = mh.to_json();
  j["moments_magnitude"] = mm.to_json();
  PoolSpec pool;
  pool.same = {"/parameters", "/units"};
  pool.histogram = {"/p_dz", "/p_dh", "/p_cos_alpha"};
  pool.moments = {"/moments_z", "/moments_h", "/moments_magnitude"};
  pool.sum = {"/bulk/grains"};
  pool.collect = {"/tap", "/bulk/slab", "/cos_alpha_available"};
  pool.realization_mean = {"/alpha2/h", "/alpha2/z", "/mean_dz", "/mean_magnitude"};
  j["pooling"] = pool.to_json();
  per_grain.resize(static_cast<std::size_t>(c.n_mobile()));
  for (int i = 0; i < c.n_mobile(); ++i) per_grain[i] = engine::norm(delta[i]) / p.d;
  return j;
}

// ---- heterogeneity

json heterogeneity_result(TapContext& c) {
  const auto& spec = *c.scene().observe.heterogeneity;
  const Pack& p = c.pack();
  const auto& delta = c.displacements();
  std::vector<Vec3> pos;
  std::vector<double> mag;
  for (int i : p.bulk) {
    pos.push_back(c.all()[i]);
    mag.push_back(engine::norm(delta[i]) / p.d);
  }
  json entries = json::array();
  PoolSpec pool;
  pool.same = {"/parameters", "/units"};
  pool.sum = {"/bulk/grains"};
  pool.collect = {"/tap", "/bulk/slab"};
  for (std::size_t k = 0; k < spec.fractions.size(); ++k) {
    const double frac = spec.fractions[k];
    json e = {{"p", frac}};
    if (pos.size() >= 2) {
      const auto h = observables::heterogeneity(pos, mag, frac, spec.cutoff * p.d, p.side);
      e["n"] = h.n;
      e["n_p"] = h.n_p;
      e["s_p"] = h.s_p;
      e["s_total"] = h.s_total;
      e["s_random"] = num(h.s_random);
    } else {  // fewer than two bulk grains: nothing to pair
      e["n"] = pos.size();
      e["n_p"] = 0;
      e["s_p"] = 0;
      e["s_total"] = 0;
      e["s_random"] = 0.0;
    }
    entries.push_back(e);
    const std::string at = "/fractions/" + std::to_string(k);
    pool.same.push_back(at + "/p");
    for (const char* key : {"/n", "/n_p", "/s_p", "/s_total", "/s_random"}) pool.sum.push_back(at + key);
    pool.realization_mean.push_back(at + "/xi");
  }
  json j = header("heterogeneity", c.tap(), c.scene());
  j["units"] = {{"cutoff", "d"}, {"bulk.slab", "cm"}};
  j["bulk"] = bulk_json(p);
  j["fractions"] = entries;
  j["pooling"] = pool.to_json();
  return j;
}

// ---- correlations

json correlations_result(TapContext& c) {
  const auto& spec = *c.scene().observe.correlations;
  const Pack& p = c.pack();
  const double d3 = p.d * p.d * p.d;
  const auto& vol = c.volumes();
  const auto& comp = c.compression();
  const auto& delta = c.displacements();
  std::vector<double> v, vf, cc, dr;
  CoMoments dr_vf, dr_c, c_v;
  for (int i : p.bulk) {
    const double vi = vol[i] / d3, ci = comp[i] / c.weight(), di = engine::norm(delta[i]) / p.d;
    v.push_back(vi);
    vf.push_back(vi - kSphere);
    cc.push_back(ci);
    dr.push_back(di);
    dr_vf.add(vi - kSphere, di);
    dr_c.add(ci, di);
    c_v.add(vi, ci);
  }
  const auto& vr = spec.volume_range;
  const auto& cr = spec.compression_range;
  json j = header("correlations", c.tap(), c.scene());
  j["units"] = {{"v", "d^3"}, {"free_volume", "d^3"}, {"displacement", "d"}, {"compression", "m g"},
                {"bulk.slab", "cm"}};
  j["bulk"] = bulk_json(p);
  j["displacement_vs_free_volume"] = binned_json(vf, dr, spec.bins, vr[0] - kSphere, vr[1] - kSphere);
  j["displacement_vs_compression"] = binned_json(cc, dr, spec.bins, cr[0], cr[1]);
  j["compression_vs_volume"] = binned_json(v, cc, spec.bins, vr[0], vr[1]);
  j["fits"] = {{"displacement_vs_free_volume", {{"comoments", dr_vf.to_json()}}},
               {"displacement_vs_compression", {{"comoments", dr_c.to_json()}}},
               {"compression_vs_volume", {{"comoments", c_v.to_json()}}}};
  PoolSpec pool;
  pool.same = {"/parameters", "/units"};
  for (const char* b : {"/displacement_vs_free_volume", "/displacement_vs_compression", "/compression_vs_volume"}) {
    pool.same.push_back(std::string(b) + "/edges");
    pool.same.push_back(std::string(b) + "/centre");
    pool.binned.push_back(b);
    pool.comoments.push_back(std::string("/fits") + b + "/comoments");
    pool.realization_mean.push_back(std::string("/fits") + b + "/slope");
  }
  pool.sum = {"/bulk/grains"};
  pool.collect = {"/tap", "/bulk/slab"};
  j["pooling"] = pool.to_json();
  return j;
}

// ---------------------------------------------------------------------------------------------
// Pooling

void require_same(const json& a, const json& b, const std::string& p) {
  if (a.at(Ptr(p)) != b.at(Ptr(p)))
    throw std::invalid_argument("the results differ at " + p + ": they cannot be pooled");
}

void add_into(json& into, const json& from, const std::string& what) {
  if (into.is_array()) {
    if (!from.is_array() || from.size() != into.size())
      throw std::invalid_argument("the results differ in the length of " + what);
    for (std::size_t k = 0; k < into.size(); ++k) add_into(into[k], from[k], what);
    return;
  }
  const double s = get(into) + get(from);
  into = (into.is_number_integer() || into.is_number_unsigned()) &&
                 (from.is_number_integer() || from.is_number_unsigned())
             ? json(into.get<std::int64_t>() + from.get<std::int64_t>())
             : num(s);
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// The schedule

std::vector<std::string> observables_due(const Scene& scene, int tap) {
  std::vector<std::string> due;
  if (scene.protocol.type != engine::ProtocolType::tap) return due;
  const auto& o = scene.observe;
  const int last = scene.protocol.taps;
  auto check = [&](const auto& spec, std::string_view name, bool needs_previous) {
    if (spec && spec->taps.includes(tap, last) && !(needs_previous && tap == 0)) due.emplace_back(name);
  };
  check(o.voronoi, "voronoi", false);
  check(o.gr, "gr", false);
  check(o.forces, "forces", false);
  check(o.displacements, "displacements", true);
  check(o.heterogeneity, "heterogeneity", true);
  check(o.correlations, "correlations", true);
  return due;
}

bool needs_previous_positions(const Scene& scene, int tap) {
  for (const auto& name : observables_due(scene, tap))
    if (name == "displacements" || name == "heterogeneity" || name == "correlations") return true;
  return false;
}

TapObservables compute_observables(const Scene& scene, int tap, std::span<const Vec3> all_grains, int n_mobile,
                                   std::span<const Vec3> previous_mobile, const engine::Model& model,
                                   std::span<const Vec3> before_previous_mobile) {
  TapObservables out;
  const std::vector<std::string> due = observables_due(scene, tap);
  if (due.empty()) return out;
  TapContext c(scene, tap, all_grains, n_mobile, previous_mobile, model, before_previous_mobile);
  for (const auto& name : due) {
    std::vector<double> per_grain;
    try {
      json j;
      if (name == "voronoi") j = voronoi_result(c, per_grain);
      else if (name == "gr") j = gr_result(c);
      else if (name == "forces") j = forces_result(c, per_grain);
      else if (name == "displacements") j = displacements_result(c, per_grain);
      else if (name == "heterogeneity") j = heterogeneity_result(c);
      else if (name == "correlations") j = correlations_result(c);
      derive(name, j);
      out.results.emplace_back(name, std::move(j));
      if (!per_grain.empty()) out.per_grain.emplace_back(name, std::move(per_grain));
    } catch (const std::exception& e) {
      out.results.emplace_back(name, json{{"observable", name}, {"tap", tap}, {"error", e.what()}});
    }
  }
  return out;
}

std::vector<store::ObservableInput> to_store(const TapObservables& observables) {
  std::vector<store::ObservableInput> inputs;
  for (const auto& [name, result] : observables.results) {
    store::ObservableInput in;
    in.name = name;
    in.json = result.dump(-1, ' ', false, json::error_handler_t::replace);
    for (const auto& [grain_name, values] : observables.per_grain)
      if (grain_name == name) in.per_grain = values;
    inputs.push_back(std::move(in));
  }
  return inputs;
}

// ---------------------------------------------------------------------------------------------
// On request, from the stored positions

namespace {

void require_consecutive(std::span<const std::vector<Vec3>> by_tap, const char* who) {
  if (by_tap.empty()) throw std::invalid_argument(std::string(who) + ": no positions given");
  for (const auto& p : by_tap)
    if (p.size() != by_tap.front().size())
      throw std::invalid_argument(std::string(who) + ": the taps have different numbers of grains");
}

}  // namespace

json msd_from_positions(const Scene& scene, std::span<const std::vector<Vec3>> mobile_by_tap, int first_tap,
                        std::span<const Vec3> floor) {
  if (!scene.observe.msd) throw std::invalid_argument("msd: the scene's observe has no msd");
  require_consecutive(mobile_by_tap, "msd");
  const int t_w = scene.observe.msd->waiting_taps;
  const int last = first_tap + static_cast<int>(mobile_by_tap.size()) - 1;
  if (t_w < first_tap || t_w >= last)
    throw std::invalid_argument("msd: needs the positions after tap t_w = " + std::to_string(t_w) +
                                " and at least one later tap; given taps " + std::to_string(first_tap) + " to " +
                                std::to_string(last));
  const std::size_t origin = static_cast<std::size_t>(t_w - first_tap);
  // Bulk grains at t_w: the slab of the pack then (the floor for a rough floor's top).
  std::vector<Vec3> all(mobile_by_tap[origin]);
  const int n_mobile = static_cast<int>(all.size());
  all.insert(all.end(), floor.begin(), floor.end());
  const Pack pack = pack_of(scene, all, n_mobile);
  const double d = pack.d, d2 = d * d;

  const int lags = last - t_w;
  std::vector<double> t(lags), n(lags), mean(lags), m2(lags);
  json moments_h = json::array(), moments_z = json::array();
  Moments d_moments;
  double sum_t2 = 0;
  for (int k = 1; k <= lags; ++k) sum_t2 += double(k) * k;
  std::vector<double> per_grain_fit(pack.bulk.size(), 0.0);
  for (int k = 1; k <= lags; ++k) {
    const auto& now = mobile_by_tap[origin + k];
    Moments r2, h, z;
    for (std::size_t g = 0; g < pack.bulk.size(); ++g) {
      const int i = pack.bulk[g];
      const Vec3 u = now[i] - mobile_by_tap[origin][i];
      const double s = engine::norm2(u) / d2;
      r2.add(s);
      h.add(u.x / d);
      h.add(u.y / d);
      z.add(u.z / d);
      per_grain_fit[g] += k * s;
    }
    t[k - 1] = k;
    n[k - 1] = r2.n;
    mean[k - 1] = r2.average();
    m2[k - 1] = r2.m2;
    moments_h.push_back(h.to_json());
    moments_z.push_back(z.to_json());
  }
  // D_i from <r_i^2(t)> = 6 D_i t by least squares through the origin; D = <D_i>.
  for (double s : per_grain_fit) d_moments.add(s / (6 * sum_t2));

  json j = {{"observable", "msd"}, {"parameters", parameters_of(scene, "msd")}};
  j["units"] = {{"t", "taps"}, {"r2", "d^2"}, {"D", "d^2/tap"}, {"moments", "d"}, {"bulk.slab", "cm"}};
  j["t_w"] = t_w;
  j["last_tap"] = last;
  j["bulk"] = bulk_json(pack);
  j["t"] = counts(t);
  j["r2"] = {{"count", counts(n)}, {"mean", nums(mean)}, {"m2", nums(m2)}};
  j["moments_h"] = moments_h;
  j["moments_z"] = moments_z;
  j["diffusion"] = {{"fit_lags", {1, lags}}, {"d_moments", d_moments.to_json()}};
  PoolSpec pool;
  pool.same = {"/parameters", "/units", "/t_w", "/last_tap", "/t", "/diffusion/fit_lags"};
  pool.binned = {"/r2"};
  pool.moments_array = {"/moments_h", "/moments_z"};
  pool.moments = {"/diffusion/d_moments"};
  pool.sum = {"/bulk/grains"};
  pool.collect = {"/bulk/slab"};
  pool.realization_mean = {"/diffusion/D"};
  j["pooling"] = pool.to_json();
  derive("msd", j);
  return j;
}

json trajectories_from_positions(const Scene& scene, std::span<const std::vector<Vec3>> mobile_by_tap,
                                 int first_tap) {
  if (!scene.observe.trajectories) throw std::invalid_argument("trajectories: the scene's observe has none");
  require_consecutive(mobile_by_tap, "trajectories");
  const double d = scene.grains.diameter;
  json grains = json::array();
  for (int i : scene.observe.trajectories->grains) {
    if (i < 0 || static_cast<std::size_t>(i) >= mobile_by_tap.front().size())
      throw std::invalid_argument("trajectories: grain " + std::to_string(i) + " is not in the positions");
    json path = json::array();
    Vec3 centre;
    for (const auto& p : mobile_by_tap) {
      path.push_back({p[i].x, p[i].y, p[i].z});
      centre += p[i];
    }
    centre *= 1.0 / static_cast<double>(mobile_by_tap.size());
    double s2 = 0;
    for (const auto& p : mobile_by_tap) s2 += engine::norm2(p[i] - centre);
    const double cage = std::sqrt(s2 / static_cast<double>(mobile_by_tap.size())) / d;
    const double net = engine::norm(mobile_by_tap.back()[i] - mobile_by_tap.front()[i]) / d;
    grains.push_back({{"grain", i}, {"positions", path}, {"cage_size", num(cage)}, {"net_displacement", num(net)}});
  }
  return {{"observable", "trajectories"},
          {"parameters", parameters_of(scene, "trajectories")},
          {"units", {{"positions", "cm"}, {"cage_size", "d"}, {"net_displacement", "d"}}},
          {"first_tap", first_tap},
          {"last_tap", first_tap + static_cast<int>(mobile_by_tap.size()) - 1},
          {"grains", grains}};
}

json pool_realizations(std::string_view name, std::span<const json> results) {
  if (name == "trajectories")
    throw std::invalid_argument("trajectories are per realization: there is nothing to pool");
  const bool known = std::find(kPerTapObservables.begin(), kPerTapObservables.end(), name) !=
                         kPerTapObservables.end() ||
                     name == "msd";
  if (!known) throw std::invalid_argument("pool: unknown observable \"" + std::string(name) + "\"");
  if (results.empty()) throw std::invalid_argument("pool: no results");
  std::vector<const json*> ok;
  json skipped = json::array();
  for (std::size_t k = 0; k < results.size(); ++k) {
    const json& r = results[k];
    if (r.contains("error")) skipped.push_back(k);
    else if (r.value("observable", "") != name)
      throw std::invalid_argument("pool: result " + std::to_string(k) + " is not a result of " + std::string(name));
    else ok.push_back(&r);
  }
  if (ok.empty())
    return {{"observable", name}, {"realizations", 0}, {"skipped", skipped}, {"error", "every result failed"}};

  const json& first = *ok.front();
  const json spec = first.at("pooling");
  for (const json* r : ok)
    if (r->at("pooling") != spec)
      throw std::invalid_argument("pool: the results differ in what they hold (their \"pooling\")");
  json out = first;
  for (const auto& p : list_of(spec, "same"))
    for (const json* r : ok) require_same(first, *r, p);

  for (const auto& p : list_of(spec, "histogram")) {
    json& h = out.at(Ptr(p));
    for (std::size_t k = 1; k < ok.size(); ++k) {
      const json& o = ok[k]->at(Ptr(p));
      if (o.at("edges") != h.at("edges"))
        throw std::invalid_argument("the results differ at " + p + "/edges: they cannot be pooled");
      for (const char* key : {"counts", "samples", "below", "above", "undefined"})
        add_into(h[key], o.at(key), p + "/" + key);
    }
  }
  for (const auto& p : list_of(spec, "binned")) {
    json& b = out.at(Ptr(p));
    const std::size_t bins = b.at("count").size();
    std::vector<Moments> m(bins);
    for (const json* r : ok) {
      const json& o = r->at(Ptr(p));
      if (o.at("count").size() != bins)
        throw std::invalid_argument("the results differ in the bins of " + p);
      for (std::size_t k = 0; k < bins; ++k) {
        Moments x;
        x.n = get(o.at("count")[k]);
        if (x.n > 0) {
          x.mean = get(o.at("mean")[k]);
          x.m2 = get(o.at("m2")[k]);
        }
        m[k].merge(x);
      }
    }
    std::vector<double> n(bins), mean(bins), m2(bins);
    for (std::size_t k = 0; k < bins; ++k) {
      n[k] = m[k].n;
      mean[k] = m[k].average();
      m2[k] = m[k].m2;
    }
    b["count"] = counts(n);
    b["mean"] = nums(mean);
    b["m2"] = nums(m2);
  }
  for (const auto& p : list_of(spec, "moments")) {
    Moments m;
    for (const json* r : ok) m.merge(Moments::from_json(r->at(Ptr(p))));
    out[Ptr(p)] = m.to_json();
  }
  for (const auto& p : list_of(spec, "moments_array")) {
    const std::size_t size = first.at(Ptr(p)).size();
    std::vector<Moments> m(size);
    for (const json* r : ok) {
      const json& a = r->at(Ptr(p));
      if (a.size() != size) throw std::invalid_argument("the results differ in the length of " + p);
      for (std::size_t k = 0; k < size; ++k) m[k].merge(Moments::from_json(a[k]));
    }
    json a = json::array();
    for (const auto& x : m) a.push_back(x.to_json());
    out[Ptr(p)] = a;
  }
  for (const auto& p : list_of(spec, "comoments")) {
    CoMoments m;
    for (const json* r : ok) m.merge(CoMoments::from_json(r->at(Ptr(p))));
    out[Ptr(p)] = m.to_json();
  }
  for (const auto& p : list_of(spec, "sum"))
    for (std::size_t k = 1; k < ok.size(); ++k) add_into(out.at(Ptr(p)), ok[k]->at(Ptr(p)), p);
  auto extreme = [&](const std::string& p, bool smallest) {
    double best = kNaN;
    for (const json* r : ok) {
      const double x = get(*r, Ptr(p));
      if (std::isnan(x)) continue;
      if (std::isnan(best) || (smallest ? x < best : x > best)) best = x;
    }
    out[Ptr(p)] = num(best);
  };
  for (const auto& p : list_of(spec, "min")) extreme(p, true);
  for (const auto& p : list_of(spec, "max")) extreme(p, false);
  for (const auto& p : list_of(spec, "collect")) {
    json a = json::array();
    for (const json* r : ok) a.push_back(r->at(Ptr(p)));
    out[Ptr(p)] = a;
  }
  json means = json::object();
  for (const auto& p : list_of(spec, "realization_mean")) {
    Moments m;
    for (const json* r : ok) {
      const double x = get(*r, Ptr(p));
      if (std::isfinite(x)) m.add(x);
    }
    means[p] = {{"mean", num(m.average())}, {"standard_error", num(m.standard_error())}, {"n", count(m.n)}};
  }
  out["realization_means"] = means;
  out["realizations"] = ok.size();
  out["skipped"] = skipped;
  derive(name, out);
  return out;
}

}  // namespace taplab::server
