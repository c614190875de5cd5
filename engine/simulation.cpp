#include "engine/simulation.hpp"

#include <algorithm>
#include <bit>
#include <chrono>
#include <cassert>
#include <cmath>
#include <numbers>
#include <sstream>

#include "engine/contact_kernel.hpp"
#include "engine/geometry.hpp"
#include "engine/thread_team.hpp"

namespace taplab::engine {

using std::numbers::pi;

Model derive_model(const Scene& sc) {
  Model m;
  m.diameter = sc.grains.diameter;
  m.radius = 0.5 * sc.grains.diameter;
  m.mass = sc.grains.mass;
  m.inertia = 0.1 * m.mass * m.diameter * m.diameter;  // solid sphere: 2/5 m R^2
  const std::optional<std::size_t> law = find_contact_law(sc.contact.law);
  if (!law) throw std::invalid_argument("no contact law is named \"" + sc.contact.law + "\"");
  m.law = *law;
  m.kn = sc.contact.normal_stiffness;
  m.kt = sc.contact.tangential_ratio * m.kn;
  m.mu = sc.contact.friction;
  LawModel lm;
  with_contact_law(m.law, [&]<class Law>() {
    lm = Law::derive({.kn = m.kn, .restitution = sc.contact.restitution, .mass = m.mass,
                      .diameter = m.diameter, .g = sc.gravity.acceleration});
  });
  m.gamma_n = lm.gamma_n;
  m.gamma_t = sc.contact.tangential_damping * m.gamma_n;
  m.collision_time = lm.collision_time;
  m.impact_speed = lm.impact_speed;
  m.dt = sc.integrator.dt_fraction * m.collision_time;
  m.g_unit = sc.gravity.acceleration;
  m.g = plan_step(sc).gravity ? sc.gravity.acceleration : 0.0;
  m.side = sc.box.side;
  m.skin = sc.integrator.skin * m.diameter;
  m.cutoff = m.diameter + m.skin;
  m.restitution_frozen = lm.restitution_frozen;
  return m;
}

namespace {

// Exact-drag coefficients (PHYSICS.md §3). For dv/dt = -lambda (v - V_f) + F(t)/m with F linear
// over the step, z = lambda dt:
//   x1 = x0 + v0 dt phi1 + V_f dt (1 - phi1) + F0 dt^2 phi2 / m
//   v1 = v0 e^-z + V_f (1 - e^-z) + F0 dt psi / m + F1 dt (phi1 - psi) / m
// phi1 = (1 - e^-z)/z, phi2 = (z - 1 + e^-z)/z^2, psi = (1 - e^-z (1 + z))/z^2. Exact for any
// z; at z = 0 it is velocity Verlet. Small z uses the series to avoid cancellation.
struct DragCoefficients {
  double decay, phi1, phi2, psi;
};

DragCoefficients exact_drag_coefficients(double z) {
  DragCoefficients c;
  if (z < 1e-3) {
    c.decay = std::exp(-z);
    c.phi1 = 1.0 - z / 2 + z * z / 6 - z * z * z / 24 + z * z * z * z / 120;
    c.phi2 = 0.5 - z / 6 + z * z / 24 - z * z * z / 120 + z * z * z * z / 720;
    c.psi = 0.5 - z / 3 + z * z / 8 - z * z * z / 30 + z * z * z * z / 144;
  } else {
    const double em1 = std::expm1(-z);  // e^-z - 1
    c.decay = 1.0 + em1;
    c.phi1 = -em1 / z;
    c.phi2 = (z + em1) / (z * z);
    c.psi = (-em1 - z * c.decay) / (z * z);
  }
  return c;
}

// The flat floor's contact with a grain at `overlap` > 0: the law's evaluation with n = z, as
// against a frozen grain (PHYSICS.md §1, §2; `c` is the frozen pairs' constants, m_eff = m). Adds
// the torque on the grain to `torque`; advances the spring (Springs::advance).
template <class Law, Springs kSprings>
Vec3 floor_contact(const LawConstants& c, double overlap, const Vec3& v, const Vec3& w, Vec3* shear,
                   Vec3& torque) {
  const Vec3 s = kSprings == Springs::none ? Vec3{} : *shear;
  const auto eval = [&]<bool kDampT>() {
    return evaluate_contact<Law, kSprings, kDampT>(c, true, overlap, 0.0, 0.0, 1.0, v.x, v.y, v.z,
                                                   w.x, w.y, w.z, s.x, s.y, s.z);
  };
  const ContactResult r = c.damp_t != 0 ? eval.template operator()<true>()
                                        : eval.template operator()<false>();
  if constexpr (kSprings != Springs::none) torque += Vec3{r.tx, r.ty, r.tz};
  if constexpr (kSprings == Springs::advance) *shear = Vec3{r.sx, r.sy, r.sz};
  return {r.fx, r.fy, r.fz};
}

}  // namespace

Simulation::Simulation(const Scene& scene, std::vector<Vec3> floor, std::vector<Vec3> x,
                       std::vector<Vec3> v, std::vector<Vec3> w)
    : scene_(scene), model_(derive_model(scene)) {
  // The step of the effects the scene lists, from their objects (engine/effects.hpp), and nothing
  // else: each switch below picks the compiled loop, each need what is allocated.
  const StepPlan plan = plan_step(scene);
  gravity_ = plan.gravity;
  contact_ = plan.contact;
  friction_ = plan.friction;
  drag_ = plan.drag;
  drag_on_ = drag_;
  needs_ = plan.needs;

  const int n_mobile = static_cast<int>(x.size());
  s_.n_mobile = n_mobile;
  s_.x = std::move(x);
  s_.x.insert(s_.x.end(), floor.begin(), floor.end());
  s_.v = v.empty() ? std::vector<Vec3>(n_mobile) : std::move(v);
  if (needs_.rotation) s_.w = w.empty() ? std::vector<Vec3>(n_mobile) : std::move(w);
  s_.f.assign(n_mobile, Vec3{});
  if (needs_.rotation) s_.t.assign(n_mobile, Vec3{});
  if (friction_ && scene.floor.type == FloorType::flat) s_.wall_shear.assign(n_mobile, Vec3{});
  order_.resize(n_mobile);
  for (int k = 0; k < n_mobile; ++k) order_[k] = k;
  rank_ = order_;

  for (ContactParams* p : {&contact_mobile_, &contact_frozen_}) {
    const double m_eff = p == &contact_mobile_ ? 0.5 * model_.mass : model_.mass;
    p->diameter = model_.diameter;
    p->radius = model_.radius;
    p->kn = model_.kn;
    p->kt = model_.kt;
    p->damp_n = m_eff * model_.gamma_n;
    p->damp_t = m_eff * model_.gamma_t;
    p->mu = model_.mu;
    p->dt = model_.dt;
  }

  switch (scene.floor.type) {
    case FloorType::rough: {
      floor_min_z_ = floor.empty() ? 0.0 : floor[0].z;
      for (const auto& p : floor) floor_min_z_ = std::min(floor_min_z_, p.z);
      break;
    }
    case FloorType::flat: floor_min_z_ = 0.0; break;
    case FloorType::none: floor_min_z_ = -scene.box.max_height; break;
  }
  restart_bookkeeping();
}

Simulation::~Simulation() = default;

void Simulation::set_drag_enabled(bool on) {
  const bool next = drag_ && on;
  if (next == drag_on_) return;
  wake_all();  // a sleeping grain would not feel the change
  drag_on_ = next;
  if (drag_on_) refresh_drag();
  invalidate_views();
}

void Simulation::restart_bookkeeping() {
  wake_all();  // before the renumbering: the flags are in the engine's numbering
  if (needs_.neighbors) {
    const std::vector<Spring> carried = springs();
    reorder_and_rebuild(carried, carried);
  }
  if (drag_on_) refresh_drag();
  compute_forces(/*advance_springs=*/false);
  invalidate_views();
}

// ---------------------------------------------------------------------------------------------
// The engine's numbering of the grains. The pair pass gathers both grains of every listed pair
// and the grain pass reads every pair of a grain: with the grains in an order along space, the
// partners of a grain lie within a few layers of it in memory (cache lines reused, the hardware's
// prefetch streams), and a thread's range of grains is a slab of the pack. The order depends on
// the positions and the caller's numbers alone, never on the order before: a pack resumed from a
// checkpoint is renumbered exactly as the uninterrupted run was.

namespace {

// Cell index of u in [0, n) for cells of width w, clamped to the ends; a NaN goes to cell 0
// (a non-finite state is check_sane's to report).
std::uint64_t cell_of(double u, double w, std::uint64_t n) {
  const double c = std::floor(u / w);
  if (!(c >= 0)) return 0;
  if (!(c < static_cast<double>(n))) return n - 1;
  return static_cast<std::uint64_t>(c);
}

// A per-grain array in the engine's order copied into the caller's: entry k goes to order[k];
// entries past the mobile grains (the floor's) keep their place; an array the scene does not keep
// (shorter than the mobile grains) is copied as it is (empty).
template <class T>
void to_caller_order(const std::vector<T>& in, std::vector<T>& out, std::span<const int> order) {
  out.resize(in.size());
  if (in.size() < order.size()) return;
  for (std::size_t k = 0; k < order.size(); ++k) out[static_cast<std::size_t>(order[k])] = in[k];
  std::copy(in.begin() + static_cast<std::ptrdiff_t>(order.size()), in.end(),
            out.begin() + static_cast<std::ptrdiff_t>(order.size()));
}

}  // namespace

void Simulation::reorder_and_rebuild(std::span<const Spring> user_springs,
                                     std::span<const Spring> fallback) {
  const int nm = s_.n_mobile;
  const double d = model_.diameter, L = model_.side;
  const std::uint64_t cells = static_cast<std::uint64_t>(std::max(1.0, std::floor(L / d)));
  const double cell = L / static_cast<double>(cells);
  double zmin = std::numeric_limits<double>::infinity();
  for (int k = 0; k < nm; ++k) zmin = std::min(zmin, s_.x[k].z);
  constexpr std::uint64_t kLayers = std::uint64_t{1} << 24;
  // Within a cell by position, and only grains at the very same place by the caller's number:
  // the order (hence every bit of what follows) does not depend on how the caller numbered them.
  struct Key {
    std::uint64_t cell;
    double x, y, z;
    int caller;
  };
  std::vector<Key> keyed(static_cast<std::size_t>(nm));
  for (int k = 0; k < nm; ++k) {
    const Vec3& p = s_.x[k];
    const double xw = p.x - L * std::floor(p.x / L), yw = p.y - L * std::floor(p.y / L);
    const std::uint64_t cz = cell_of(p.z - zmin, d, kLayers);
    // A non-finite coordinate (check_sane's to report) sorts last: the order stays strict.
    auto sortable = [](double u) { return std::isnan(u) ? std::numeric_limits<double>::infinity() : u; };
    keyed[k] = {(cz * cells + cell_of(yw, cell, cells)) * cells + cell_of(xw, cell, cells),
                sortable(xw), sortable(yw), sortable(p.z), order_[k]};
  }
  std::sort(keyed.begin(), keyed.end(), [](const Key& a, const Key& b) {
    if (a.cell != b.cell) return a.cell < b.cell;
    if (a.x != b.x) return a.x < b.x;
    if (a.y != b.y) return a.y < b.y;
    if (a.z != b.z) return a.z < b.z;
    return a.caller < b.caller;
  });
  bool same = true;
  for (int k = 0; k < nm && same; ++k) same = keyed[k].caller == order_[k];
  if (!same) {
    // src[k]: the engine index before of the grain that becomes engine index k.
    std::vector<int> src(static_cast<std::size_t>(nm));
    for (int k = 0; k < nm; ++k) src[k] = rank_[keyed[k].caller];
    auto permute = [&](auto& a) {
      if (a.size() < static_cast<std::size_t>(nm)) return;  // not kept by this scene
      std::vector<typename std::decay_t<decltype(a)>::value_type> old(a.begin(), a.begin() + nm);
      for (int k = 0; k < nm; ++k) a[k] = old[src[k]];
    };
    for (auto* a : {&s_.x, &s_.v, &s_.w, &s_.f, &s_.t, &s_.wall_shear, &x_at_refresh_}) permute(*a);
    for (auto* a : {&phi_local_, &drag_a_, &c_decay_, &c_x_v_, &c_x_f_, &c_x_flow_, &c_v_f0_,
                    &c_v_f1_, &c_v_flow_, &fluid_row_sum_})
      permute(*a);
    for (int k = 0; k < nm; ++k) {
      order_[k] = keyed[k].caller;
      rank_[order_[k]] = k;
    }
  }
  // A list built fresh (the old one speaks of the old numbers), then the springs placed by pair.
  for (PairList* pl : {&nlist_.mobile, &nlist_.frozen}) {
    pl->shear_x.clear(); pl->shear_y.clear(); pl->shear_z.clear();
  }
  rebuild_neighbors();
  invalidate_views();
  try {
    place_springs(user_springs);
  } catch (const std::runtime_error&) {
    place_springs(fallback);
    throw;
  }
}

// Places springs given in the caller's numbering, each on every listed image of its pair; all
// other springs are zero. A mobile pair (i, j), i < j, is (rank i, rank j) in the engine: if
// that puts j first, the pair is held the other way round and its spring is the negated vector
// (the spring is the displacement of i's contact point relative to j's, exactly odd under the
// exchange of i and j, PHYSICS.md §2). Every spring is located before any is written.
void Simulation::place_springs(std::span<const Spring> springs) {
  auto fail = [](const std::string& why) { throw std::runtime_error("restore: " + why); };
  const int nm = s_.n_mobile, n = s_.n();
  struct Slot {
    PairList* list;
    int first, last;  // the entries of the pair in the list: one per periodic image
    Vec3 shear;
  };
  std::vector<Slot> slots;
  slots.reserve(springs.size());
  for (std::size_t k = 0; k < springs.size(); ++k) {
    const Spring& sp = springs[k];
    auto which = [&] {
      return "spring " + std::to_string(k) + " (i = " + std::to_string(sp.i) +
             ", j = " + std::to_string(sp.j) + ")";
    };
    if (sp.i < 0 || sp.i >= nm)
      fail(which() + ": i is not a mobile grain (there are " + std::to_string(nm) + ")");
    if (sp.j < 0 || sp.j >= n || sp.j == sp.i || (sp.j < nm && sp.j < sp.i))
      fail(which() + ": j must be a mobile grain above i or a floor grain (grains 0.." +
           std::to_string(n - 1) + ", mobile 0.." + std::to_string(nm - 1) + ")");
    const Spring* prev = k > 0 ? &springs[k - 1] : nullptr;
    if (prev && (prev->i > sp.i || (prev->i == sp.i && prev->j >= sp.j)))
      fail(which() + ": the springs are not strictly ordered by (i, j)");
    int a = rank_[sp.i], b = sp.j;
    Vec3 shear = sp.shear;
    if (sp.j < nm) {
      b = rank_[sp.j];
      if (b < a) {
        std::swap(a, b);
        shear = -shear;
      }
    }
    PairList& pl = sp.j < nm ? nlist_.mobile : nlist_.frozen;
    const auto row = pl.j.begin();
    const auto lo = std::lower_bound(row + pl.start[a], row + pl.start[a + 1], b);
    const auto hi = std::upper_bound(lo, row + pl.start[a + 1], b);
    if (lo == hi)
      fail(which() + ": the pair is not in the neighbour list built from these positions (the "
           "grains are farther apart than the cutoff): the checkpoint does not match its state");
    slots.push_back({&pl, static_cast<int>(lo - row), static_cast<int>(hi - row), shear});
  }
  if (needs_.shear_history) {
    for (PairList* pl : {&nlist_.mobile, &nlist_.frozen})
      for (std::size_t k = 0; k < pl->size(); ++k) pl->set_shear(k, Vec3{});
  }
  for (const Slot& s : slots)
    for (int e = s.first; e < s.last; ++e) s.list->set_shear(e, s.shear);
}

void Simulation::invalidate_views() const {
  std::lock_guard lock(view_mu_);
  view_fresh_ = view_drag_fresh_ = false;
}

const State& Simulation::state() const {
  std::lock_guard lock(view_mu_);
  if (!view_fresh_) {
    view_.n_mobile = s_.n_mobile;
    view_.time = s_.time;
    for (auto [in, out] : {std::pair{&s_.x, &view_.x}, {&s_.v, &view_.v}, {&s_.w, &view_.w},
                           {&s_.f, &view_.f}, {&s_.t, &view_.t}, {&s_.wall_shear, &view_.wall_shear}})
      to_caller_order(*in, *out, order_);
    view_fresh_ = true;
  }
  return view_;
}

std::span<const double> Simulation::local_fractions() const {
  (void)drag_coefficients();
  return view_phi_;
}

std::span<const double> Simulation::drag_coefficients() const {
  std::lock_guard lock(view_mu_);
  if (!view_drag_fresh_) {
    to_caller_order(phi_local_, view_phi_, order_);
    to_caller_order(drag_a_, view_drag_, order_);
    view_drag_fresh_ = true;
  }
  return view_drag_;
}

void Simulation::set_velocity(int i, const Vec3& v) {
  if (i < 0 || i >= s_.n_mobile)
    throw std::out_of_range("set_velocity: grain " + std::to_string(i) + " is not a mobile grain");
  wake_all();
  s_.v[rank_[i]] = v;
  invalidate_views();
}

void Simulation::set_fluid_velocity(double v) {
  if (v != fluid_velocity_) wake_all();  // a sleeping grain would not feel the new flow
  fluid_velocity_ = v;
}

void Simulation::set_sleep(const SleepParams& p) {
  if (!(p.speed >= 0) || !std::isfinite(p.speed) || !(p.force >= 0) || !std::isfinite(p.force) ||
      !(p.wake >= 0) || !std::isfinite(p.wake) || p.steps < 1)
    throw std::invalid_argument("sleeping: speed, force and wake must be finite and >= 0, steps >= 1");
  if (p.speed == 0) {
    wake_all();
    sleep_ = SleepParams{};
    return;
  }
  sleep_ = p;
  const auto nm = static_cast<std::size_t>(s_.n_mobile);
  asleep_.resize(nm, 0);
  calm_steps_.resize(nm, 0);
  sleep_force_.resize(nm);
  group_.resize((nm + kGroup - 1) / kGroup, kAwake);
}

int Simulation::sleeping_grains() const {
  return static_cast<int>(std::count(asleep_.begin(), asleep_.end(), std::uint8_t{1}));
}

void Simulation::wake_all() {
  std::fill(asleep_.begin(), asleep_.end(), std::uint8_t{0});
  std::fill(calm_steps_.begin(), calm_steps_.end(), std::int64_t{0});
  std::fill(group_.begin(), group_.end(), kAwake);
  sleep_pending_ = false;
  asleep_count_ = skipped_count_ = 0;
}

void Simulation::find_quiet(int g0, int g1, int& asleep, int& skipped, int& newly) {
  asleep = skipped = newly = 0;
  const PairList& pm = nlist_.mobile;
  const bool listed = contact_ && pm.start.size() == static_cast<std::size_t>(s_.n_mobile) + 1 &&
                      pm.in_start.size() == pm.start.size();
  for (int a = g0; a < g1; a += kGroup) {
    const int b = std::min(g1, a + kGroup);
    bool quiet = true;
    for (int i = a; i < b; ++i) {
      asleep += asleep_[i];
      quiet = quiet && asleep_[i];
      if (!quiet || !listed) continue;
      for (int k = pm.start[i]; quiet && k < pm.start[i + 1]; ++k) quiet = asleep_[pm.j[k]];
      for (int e = pm.in_start[i]; quiet && e < pm.in_start[i + 1]; ++e)
        quiet = asleep_[pm.owner[pm.in_k[e]]];
    }
    std::uint8_t& g = group_[static_cast<std::size_t>(a / kGroup)];
    g = !quiet ? kAwake : g == kAwake ? kQuiet : kSkip;
    if (g == kSkip) skipped += b - a;
    else if (g == kQuiet) newly += b - a;
  }
}

namespace {

// True when every component is +0.0 bit for bit: a spring that was never stretched or was
// dropped. -0.0 counts as stretched so that a checkpoint keeps the sign of zero too.
bool zero_bits(const Vec3& a) {
  return std::bit_cast<std::uint64_t>(a.x) == 0 && std::bit_cast<std::uint64_t>(a.y) == 0 &&
         std::bit_cast<std::uint64_t>(a.z) == 0;
}

}  // namespace

std::vector<Spring> Simulation::springs() const {
  std::vector<Spring> out;
  if (!needs_.shear_history || nlist_.mobile.start.empty()) return out;  // no list built yet
  // In the engine's numbering; then each pair in the caller's, the lower number first (a pair
  // held the other way round has the negated spring, see place_springs), ordered by (i, j).
  // Whether a spring is kept is decided on the engine's bits, so that placing the result back
  // reproduces every bit, the sign of zero included.
  for (int a = 0; a < s_.n_mobile; ++a)
    for (const PairList* pl : {&nlist_.mobile, &nlist_.frozen})
      for (int k = pl->start[a]; k < pl->start[a + 1]; ++k) {
        if (k > pl->start[a] && pl->j[k] == pl->j[k - 1]) continue;  // another image of (a, b)
        const Vec3 shear = pl->shear(k);
        if (zero_bits(shear)) continue;
        const int i = order_[a];
        const int j = pl == &nlist_.mobile ? order_[pl->j[k]] : pl->j[k];
        if (j < i) out.push_back({j, i, -shear});
        else out.push_back({i, j, shear});
      }
  std::sort(out.begin(), out.end(),
            [](const Spring& p, const Spring& q) { return p.i != q.i ? p.i < q.i : p.j < q.j; });
  return out;
}

void Simulation::restore(double time, std::int64_t steps, std::span<const Vec3> wall_shear,
                         std::span<const Spring> springs) {
  auto fail = [](const std::string& why) { throw std::runtime_error("restore: " + why); };
  if (!std::isfinite(time) || time < 0)
    fail("the simulated time must be finite and >= 0, got " + std::to_string(time));
  if (steps < 0) fail("the step counter must be >= 0, got " + std::to_string(steps));
  if (wall_shear.size() != s_.wall_shear.size())
    fail(std::to_string(wall_shear.size()) + " flat-floor springs given, but the scene keeps " +
         std::to_string(s_.wall_shear.size()) +
         (s_.wall_shear.empty() ? " (it has no flat floor with friction)"
                                : " (one per mobile grain: flat floor with friction)"));
  if (!springs.empty() && !needs_.shear_history)
    fail(std::to_string(springs.size()) +
         " pair springs given, but the scene keeps no shear history (no friction effect)");

  // The pack renumbered and its list built fresh from the positions, the springs placed by pair
  // (on a failure the current springs are placed back: nothing is lost). Nobody sleeps in a
  // checkpoint (taps end with every grain awake).
  wake_all();
  if (needs_.neighbors) {
    const std::vector<Spring> current = this->springs();
    reorder_and_rebuild(springs, current);
  }
  for (int k = 0; k < static_cast<int>(s_.wall_shear.size()); ++k)
    s_.wall_shear[k] = wall_shear[order_[k]];
  s_.time = time;
  steps_ = steps;
  // As at the start of a tap: Phi_l and the forces refreshed without advancing the springs.
  if (drag_on_) refresh_drag();
  compute_forces(/*advance_springs=*/false);
  invalidate_views();
}

// ---------------------------------------------------------------------------------------------
// Fluid drag: A_i = gamma (1 - Phi_l)^(-exponent), Phi_l in a cube of side local_cube d.

void Simulation::refresh_drag() { refresh_drag(0, 1, 0, s_.n_mobile); }

// Phi_l of every mobile grain, shared by the team's members (each call of a member reaches the
// same barriers). The part of sphere j in the cube around i equals the part of sphere i in the
// cube around j (the cube and the sphere are symmetric under c -> -c), so each pair is computed
// once, in the row of its lower index, and counted for both:
//  A. member m, for its rows i: the pairs (i, j >= i) in the grid's order, their volumes, and
//     row[i] = the sum of the row in that order;
//  B. member m, for its grains g: column[g] = the volumes of the pairs (i < g, g) summed in
//     increasing i (the rows of all members, in order); Phi_l = (row + column) / cube.
// Neither sum depends on how the rows are split: the same bits for any number of members. In a
// step the rows are the member's grains of the grain pass, [g0, g1): the drag coefficients it
// writes are the ones it reads next, from its own cache.
void Simulation::refresh_drag(int member, int members, int g0, int g1) {
  const int nm = s_.n_mobile;
  const auto t_start = std::chrono::steady_clock::now();  // member 0 times the whole refresh
  if (member == 0) {
    phi_local_.resize(nm);
    drag_a_.resize(nm);
    c_decay_.resize(nm); c_x_v_.resize(nm); c_x_f_.resize(nm); c_x_flow_.resize(nm);
    c_v_f0_.resize(nm); c_v_f1_.resize(nm); c_v_flow_.resize(nm);
    fluid_rows_.resize(static_cast<std::size_t>(members));
    fluid_near_.resize(static_cast<std::size_t>(members));
    fluid_row_sum_.resize(nm);
    if (refreshes_by_motion()) x_at_refresh_.resize(nm);
  }
  const double half = 0.5 * scene_.fluid.local_cube * model_.diameter;
  const double r = model_.radius;
  const double reach = half + r;
  if (member == 0 && needs_.local_fraction) fluid_grid_.build(s_.x, model_.side, reach);
  barrier_if(members);  // the arrays are sized and the grid built
  if (needs_.local_fraction) {
    const double cube_volume = 8.0 * half * half * half;
    const double sphere_volume = 4.0 / 3.0 * pi * r * r * r;
    const double L = model_.side;
    const bool exact = scene_.fluid.local_fraction == LocalFraction::exact;
    // The rows are filled in a vector of this member's own: the members' vectors sit side by
    // side in fluid_rows_, and a push_back on one wrote the cache line that the others' pushes
    // wrote too (two threads each took as long for half the rows as one thread for all of them).
    std::vector<FluidPair> pairs;
    pairs.swap(fluid_rows_[member]);  // its buffer, kept from the last refresh
    pairs.clear();
    FluidCandidates& near = fluid_near_[member];
    // A sphere j adds to the cube around i if its centre lies within `inside` of i on every axis:
    // all of it (centres) or some of it (exact).
    const double inside = exact ? reach : half;
    const CellGrid& grid = fluid_grid_;
    for (int i = g0; i < g1; ++i) {
      const Vec3 p = s_.x[i];
      // The candidates j >= i (the rest are counted in the row of j) in the grid's order,
      // gathered without a branch: every one is written, and the count moves on if it is kept.
      std::size_t n = 0;
      grid.for_each_cell_near(p, reach, [&](int k0, int k1, int ox, int oy) {
        const auto span = static_cast<std::size_t>(k1 - k0);
        if (near.j.size() < n + span) {
          const std::size_t size = std::max(2 * near.j.size(), n + span + 64);
          near.j.resize(size);
          near.c.resize(size);
          near.volume.resize(size);
        }
        // A cell's slots are in increasing j: skip those below i.
        if (k0 == k1 || grid.item(k1 - 1) < i) return;
        for (int k = k0; k < k1; ++k) {
          const int j = grid.item(k);
          const Vec3& xj = grid.item_pos(k);
          const std::int32_t kx = ox - grid.item_wrap_x(k), ky = oy - grid.item_wrap_y(k);
          const Vec3 c{xj.x + kx * L - p.x, xj.y + ky * L - p.y, xj.z - p.z};
          near.j[n] = j;
          near.c[n] = c;
          n += static_cast<std::size_t>((j >= i) & (std::abs(c.x) < inside) &
                                        (std::abs(c.y) < inside) & (std::abs(c.z) < inside));
        }
      });
      if (exact) {
        sphere_cube_volumes(std::span(near.c).first(n), r, half, near.volume);
      } else {
        std::fill_n(near.volume.begin(), n, sphere_volume);
      }
      double row = 0;
      for (std::size_t e = 0; e < n; ++e) {
        const int j = near.j[e];
        const double v = near.volume[e];
        if (v == 0) continue;
        row += v;
        if (j != i && j < nm) pairs.push_back({j, v});  // frozen grains need no Phi_l
      }
      fluid_row_sum_[i] = row;
    }
    fluid_rows_[member].swap(pairs);
    barrier_if(members);
    // Column sums for this member's grains, from every member's rows in order.
    for (int g = g0; g < g1; ++g) phi_local_[g] = 0.0;
    for (int q = 0; q < members; ++q)
      for (const FluidPair& e : fluid_rows_[q])
        if (e.j >= g0 && e.j < g1) phi_local_[e.j] += e.volume;
    for (int g = g0; g < g1; ++g)
      phi_local_[g] = (fluid_row_sum_[g] + phi_local_[g]) / cube_volume;
  } else {
    for (int g = g0; g < g1; ++g) phi_local_[g] = 0.0;
  }
  update_drag_coefficients(g0, g1);
  if (refreshes_by_motion())  // x_at_refresh_ was sized with the arrays above
    std::copy(s_.x.begin() + g0, s_.x.begin() + g1, x_at_refresh_.begin() + g0);
  if (member == 0) {
    steps_since_refresh_ = 0;
    ++refreshes_;
  }
  barrier_if(members);
  if (member == 0)
    refresh_seconds_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
}

void Simulation::update_drag_coefficients(int g0, int g1) {
  const double dt = model_.dt, m = model_.mass;
  const double cap = scene_.fluid.max_local_fraction;
  for (int i = g0; i < g1; ++i) {
    if (needs_.local_fraction) {
      const double phi = std::min(phi_local_[i], cap);
      drag_a_[i] = scene_.fluid.gamma * std::exp(-scene_.fluid.exponent * std::log1p(-phi));
    } else {
      drag_a_[i] = scene_.fluid.gamma;
    }
    const DragCoefficients c = exact_drag_coefficients(drag_a_[i] / m * dt);
    c_decay_[i] = c.decay;
    c_x_v_[i] = dt * c.phi1;
    c_x_f_[i] = dt * dt * c.phi2 / m;
    c_x_flow_[i] = dt * (1.0 - c.phi1);
    c_v_f0_[i] = dt * c.psi / m;
    c_v_f1_[i] = dt * (c.phi1 - c.psi) / m;
    c_v_flow_[i] = 1.0 - c.decay;
  }
}

double Simulation::mean_drag_coefficient() const {
  if (drag_a_.empty()) return 0;
  double sum = 0;
  for (double a : drag_a_) sum += a;
  return sum / static_cast<double>(drag_a_.size());
}

// ---------------------------------------------------------------------------------------------
// Forces, in two passes that a team of threads shares (PHYSICS.md §2; ARCHITECTURE.md):
//  1. the pair pass: every listed pair's force, torque and spring, in blocks of 64 pairs
//     (contact_kernel.hpp), written to per-pair arrays; each member takes a range of pairs;
//  2. the grain pass: each grain sums gravity, its pairs as i (mobile then frozen list, in list
//     order), its pairs as j (the transpose, in list order) and the flat floor, and integrates.
// No sum depends on how the work is split: the same bits for any number of threads.

template <class Law, Springs kSprings, bool kFrozen>
void Simulation::pair_pass(PairList& pl, const ContactParams& p, PairForces& out, int k0, int k1,
                           double& max_overlap) {
  constexpr bool kFriction = kSprings != Springs::none;
  static_assert(sizeof(Vec3) == 3 * sizeof(double), "Vec3 arrays are read as double triples");
  GrainArrays g;
  g.x = &s_.x.data()->x;
  g.v = &s_.v.data()->x;
  g.w = kFriction ? &s_.w.data()->x : nullptr;
  PairArrays a;
  a.owner = pl.owner.data();
  a.j = pl.j.data();
  a.kx = pl.kx.data();
  a.ky = pl.ky.data();
  a.period = model_.side;
  if constexpr (kFriction) {
    a.sx = pl.shear_x.data(); a.sy = pl.shear_y.data(); a.sz = pl.shear_z.data();
    a.tx = out.tx.data(); a.ty = out.ty.data(); a.tz = out.tz.data();
  }
  a.fx = out.fx.data(); a.fy = out.fy.data(); a.fz = out.fz.data();
  a.touch = out.touch.data();
  max_overlap = std::max(max_overlap,
                         contact_pairs(contact_law_index<Law>(), kSprings, kFrozen, p, g, a, k0, k1));
}

// The pairs owned by grains [g0, g1): their entries of the mobile list, then of the frozen list.
template <class Law, Springs kSprings>
void Simulation::pair_range(int g0, int g1, double& max_overlap, bool skip) {
  if (!contact_) return;
  PairList& pm = nlist_.mobile;
  PairList& pf = nlist_.frozen;
  auto pairs_of = [&](int a, int b) {
    pair_pass<Law, kSprings, false>(pm, contact_mobile_, pair_m_, pm.start[a], pm.start[b], max_overlap);
    pair_pass<Law, kSprings, true>(pf, contact_frozen_, pair_f_, pf.start[a], pf.start[b], max_overlap);
  };
  if (skip) for_each_unskipped(g0, g1, pairs_of);
  else pairs_of(g0, g1);
}

// The estimated work of a grain in each phase, in rough CPU cycles (bed_6400, one thread,
// AVX-512): the pair pass, per listed pair the grain owns (the contact kernel); the grain pass and
// the half-step, a base per grain and per entry it sums (owned and transposed). Only the ratios
// matter, and the measured speeds correct what the estimate misses.
void Simulation::plan_shares() {
  constexpr double kPairCost = 17, kGrainCost = 20, kEntryCost = 3;
  const int members = threads();
  const int nm = s_.n_mobile;
  const auto n = static_cast<std::size_t>(nm) + 1;
  for (Split* sp : {&pair_split_, &grain_split_}) {
    if (sp->weight.size() != static_cast<std::size_t>(members))
      sp->weight.assign(static_cast<std::size_t>(members), 1.0 / members);
    if (members == 1) {
      sp->prefix.clear();
      sp->cut = {0, nm};
    } else {
      sp->prefix.resize(n);
      sp->prefix[0] = 0;
    }
  }
  if (members == 1) return;
  const PairList& pm = nlist_.mobile;
  const PairList& pf = nlist_.frozen;
  const bool listed = contact_ && pm.start.size() == n && pf.start.size() == n && pm.in_start.size() == n;
  for (int i = 0; i < nm; ++i) {
    const int owned = listed ? pm.start[i + 1] - pm.start[i] + pf.start[i + 1] - pf.start[i] : 0;
    const int transposed = listed ? pm.in_start[i + 1] - pm.in_start[i] : 0;
    // + 1: a grain without pairs still costs a little (and the prefix keeps growing)
    pair_split_.prefix[i + 1] = pair_split_.prefix[i] + kPairCost * owned + 1;
    grain_split_.prefix[i + 1] = grain_split_.prefix[i] + kGrainCost + kEntryCost * (owned + transposed);
  }
  ThreadTeam::cut_by_weight(pair_split_.prefix, pair_split_.weight, kCutAlign, pair_split_.cut);
  ThreadTeam::cut_by_weight(grain_split_.prefix, grain_split_.weight, kCutAlign, grain_split_.cut);
}

// Grain pass for grains [g0, g1): sums the forces and torques (gravity, pairs as i, pairs as j,
// the flat floor) and, with kIntegrate, finishes the step (second half of velocity Verlet, or of
// the exact drag integrator).
template <class Law, Springs kSprings, bool kFlat, bool kIntegrate, bool kDrag, bool kRotation>
void Simulation::grain_pass(int g0, int g1, double& max_overlap, bool& changed) {
  constexpr bool kFriction = kSprings != Springs::none;
  constexpr bool kAdvance = kSprings != Springs::fixed;
  const Model& md = model_;
  const LawConstants floor_law(contact_frozen_);
  const Vec3 weight{0, 0, -md.mass * md.g};
  const PairList& pm = nlist_.mobile;
  const PairList& pf = nlist_.frozen;
  const bool pairs = contact_;
  const double half_dt_m = 0.5 * md.dt / md.mass;
  const double half_dt_i = 0.5 * md.dt / md.inertia;
  const bool sleeping = kIntegrate && sleep_.speed > 0;
  const double sleep_v2 = sleep_.speed * sleep_.speed, sleep_f2 = sleep_.force * sleep_.force;
  const double wake2 = sleep_.wake * sleep_.wake, r2 = md.radius * md.radius;
  // The pair results as plain pointers, read once: the sums below then keep them in registers.
  // A pair that does not touch is skipped: its results are +0.0, and a sum that starts at +0.0 or
  // at the weight is never -0.0, so adding them would change no bit.
  struct Results {
    const double *fx, *fy, *fz, *tx, *ty, *tz;
    const std::uint8_t* touch;
    const int* start;
  };
  auto results = [&](const PairForces& o, const PairList& pl) {
    return Results{o.fx.data(), o.fy.data(), o.fz.data(), o.tx.data(), o.ty.data(),
                   o.tz.data(), o.touch.data(), pl.start.data()};
  };
  const Results rm = results(pair_m_, pm), rf = results(pair_f_, pf);
  const int* in_start = pm.in_start.data();
  const int* in_k = pm.in_k.data();
  // Which of a grain's n entries touch, as bits (entry q: bit q), gathered without a branch on
  // any flag; the sum then visits the set bits in order. A branch per entry instead would be
  // mispredicted for every pair whose flag the predictor has not learned: on bed_6400 at rest
  // (25 000 pairs) that made the whole step 1.4x slower, while on the 1600-grain beds the
  // predictor learned the flags. Measured against the plain sum over every entry (bench/README.md):
  // as fast on bed_6400 at rest, faster on bed_1600 at rest and on both lifted beds.
  auto touching_bits = [](int n, auto&& flag) {
    std::uint64_t bits = 0;
    for (int q = 0; q < n; ++q) bits |= std::uint64_t{flag(q)} << q;
    return bits;
  };
  for (int i = g0; i < g1; ++i) {
    Vec3 f = gravity_ ? weight : Vec3{};
    Vec3 t{};
    if (pairs) {
      // Pairs as i (the mobile, then the frozen list) add their results, pairs as j subtract the
      // force and add the torque, each list in its order.
      auto owned = [&](const Results& r) {
        const int k0 = r.start[i], n = r.start[i + 1] - k0;
        if (n > 64) {  // more entries than a mask holds (no monodisperse pack comes near)
          for (int k = k0; k < k0 + n; ++k) {
            if (!r.touch[k]) continue;
            f += Vec3{r.fx[k], r.fy[k], r.fz[k]};
            if constexpr (kFriction) t += Vec3{r.tx[k], r.ty[k], r.tz[k]};
          }
          return;
        }
        for (std::uint64_t b = touching_bits(n, [&](int q) { return r.touch[k0 + q]; }); b; b &= b - 1) {
          const int k = k0 + std::countr_zero(b);
          f += Vec3{r.fx[k], r.fy[k], r.fz[k]};
          if constexpr (kFriction) t += Vec3{r.tx[k], r.ty[k], r.tz[k]};
        }
      };
      owned(rm);
      owned(rf);
      const int e0 = in_start[i], n = in_start[i + 1] - e0;
      auto add_transposed = [&](int k) {
        f -= Vec3{rm.fx[k], rm.fy[k], rm.fz[k]};
        if constexpr (kFriction) t += Vec3{rm.tx[k], rm.ty[k], rm.tz[k]};
      };
      if (n > 64) {
        for (int e = e0; e < e0 + n; ++e)
          if (rm.touch[in_k[e]]) add_transposed(in_k[e]);
      } else {
        for (std::uint64_t b = touching_bits(n, [&](int q) { return rm.touch[in_k[e0 + q]]; }); b; b &= b - 1)
          add_transposed(in_k[e0 + std::countr_zero(b)]);
      }
    }
    if constexpr (kFlat) {
      const double overlap = md.radius - s_.x[i].z;
      if (overlap > 0) {
        max_overlap = std::max(max_overlap, overlap);
        f += floor_contact<Law, kSprings>(floor_law, overlap, s_.v[i], kFriction ? s_.w[i] : Vec3{},
                                          kFriction ? &s_.wall_shear[i] : nullptr, t);
      } else if constexpr (kFriction && kAdvance) {
        s_.wall_shear[i] = Vec3{};
      }
    }
    s_.f[i] = f;
    if (needs_.rotation) s_.t[i] = t;
    if constexpr (kIntegrate) {
      if (sleeping && asleep_[i]) {
        if (norm2(f - sleep_force_[i]) <= wake2) continue;  // stays put
        asleep_[i] = 0;  // woken: integrated from this step on, from rest
        calm_steps_[i] = 0;
        changed = true;
      }
      if constexpr (kDrag) s_.v[i] += f * c_v_f1_[i];
      else s_.v[i] += f * half_dt_m;
      if constexpr (kRotation) s_.w[i] += t * half_dt_i;
      if (sleeping) {
        bool calm = norm2(s_.v[i]) < sleep_v2 && norm2(f) < sleep_f2;
        if constexpr (kRotation) calm = calm && norm2(s_.w[i]) * r2 < sleep_v2;
        if (!calm) {
          calm_steps_[i] = 0;
        } else if (++calm_steps_[i] >= sleep_.steps) {
          asleep_[i] = 1;
          s_.v[i] = Vec3{};
          if constexpr (kRotation) s_.w[i] = Vec3{};
          sleep_force_[i] = f;
          changed = true;
        }
      }
    }
  }
}

template <class Law, Springs kSprings, bool kIntegrate, bool kDrag, bool kRotation>
void Simulation::grain_pass(int g0, int g1, double& max_overlap, bool& changed) {
  if (contact_ && scene_.floor.type == FloorType::flat)
    grain_pass<Law, kSprings, true, kIntegrate, kDrag, kRotation>(g0, g1, max_overlap, changed);
  else
    grain_pass<Law, kSprings, false, kIntegrate, kDrag, kRotation>(g0, g1, max_overlap, changed);
}

Springs Simulation::springs(bool advance_springs) const {
  if (!friction_) return Springs::none;
  return advance_springs ? Springs::advance : Springs::fixed;
}

void Simulation::rebuild_neighbors() {
  nlist_.build(s_.x, s_.n_mobile, model_.side, model_.cutoff, model_.skin, needs_.shear_history);
  pair_m_.resize(nlist_.mobile.size(), friction_);
  pair_f_.resize(nlist_.frozen.size(), friction_);
  // The entries are new: nothing is skipped until the groups are found again (run_steps).
  std::fill(group_.begin(), group_.end(), kAwake);
  plan_shares();
}

void Simulation::compute_forces(bool advance_springs) {
  const Springs mode = springs(advance_springs);
  double max_overlap = max_overlap_;
  const int nm = s_.n_mobile;
  bool changed = false;  // no sleeping outside a step
  with_contact_law(model_.law, [&]<class Law>() {
    auto passes = [&]<Springs kSprings>() {
      pair_range<Law, kSprings>(0, nm, max_overlap);
      grain_pass<Law, kSprings, false, false, false>(0, nm, max_overlap, changed);
    };
    switch (mode) {
      case Springs::none: passes.template operator()<Springs::none>(); break;
      case Springs::advance: passes.template operator()<Springs::advance>(); break;
      case Springs::fixed: passes.template operator()<Springs::fixed>(); break;
    }
  });
  max_overlap_ = max_overlap;
}

// ---------------------------------------------------------------------------------------------
// Integration: velocity Verlet, with the drag integrated exactly over the step.

template <bool kDrag, bool kRotation>
bool Simulation::integrate_first_half(int g0, int g1, bool& moved) {
  bool stale = false;  // some grain moved more than half the skin since the list was built
  const bool listed = needs_.neighbors;
  // Phi_l's own staleness, when the scene bounds it by a distance (a grain not yet seen by a
  // refresh counts as moved).
  const double refresh_distance = scene_.fluid.refresh_distance * model_.diameter;
  const bool watched = kDrag && refreshes_by_motion();
  const double refresh_d2 = refresh_distance * refresh_distance;
  bool far = false;
  const double dt = model_.dt;
  const double half_dt_m = 0.5 * dt / model_.mass;
  const double half_dt_i = 0.5 * dt / model_.inertia;
  const double vf = fluid_velocity_;
  const bool sleeping = sleep_.speed > 0;
  // Plain pointers, read once, so that the loop keeps them in registers (the stores to x and v
  // would otherwise make the compiler reload every array's address for every grain).
  Vec3* __restrict xs = s_.x.data();
  Vec3* __restrict vs = s_.v.data();
  const Vec3* __restrict fs = s_.f.data();
  Vec3* __restrict ws = kRotation ? s_.w.data() : nullptr;
  const Vec3* __restrict ts = kRotation ? s_.t.data() : nullptr;
  const std::uint8_t* __restrict asleep = asleep_.data();
  const double* __restrict cxv = c_x_v_.data();
  const double* __restrict cxf = c_x_f_.data();
  const double* __restrict cxflow = c_x_flow_.data();
  const double* __restrict cdecay = c_decay_.data();
  const double* __restrict cvf0 = c_v_f0_.data();
  const double* __restrict cvflow = c_v_flow_.data();
  const Vec3* __restrict at_build = nlist_.positions_at_build();
  const double half_skin2 = nlist_.half_skin2();
  const auto built = static_cast<int>(nlist_.built_count());  // a list never built has none
  const Vec3* __restrict at_refresh = x_at_refresh_.data();
  const auto refreshed = static_cast<int>(x_at_refresh_.size());
  for (int i = g0; i < g1; ++i) {
    if (sleeping && asleep[i]) continue;  // at rest, in place
    Vec3 x = xs[i];
    Vec3 v = vs[i];
    const Vec3 f = fs[i];
    if constexpr (kDrag) {
      x += v * cxv[i] + f * cxf[i];
      x.z += vf * cxflow[i];
      v = v * cdecay[i] + f * cvf0[i];
      v.z += vf * cvflow[i];
    } else {
      v += f * half_dt_m;
      x += v * dt;
    }
    xs[i] = x;
    vs[i] = v;
    if constexpr (kRotation) ws[i] += ts[i] * half_dt_i;
    stale |= listed && (i >= built || norm2(x - at_build[i]) > half_skin2);
    far |= watched && (i >= refreshed || norm2(x - at_refresh[i]) > refresh_d2);
  }
  moved |= far;
  return stale;
}

template <bool kDrag, bool kRotation>
void Simulation::run_steps(std::int64_t steps) {
  const Springs mode = springs(true);  // the step always advances the springs
  with_contact_law(model_.law, [&]<class Law>() {
    if (mode == Springs::none) run_steps<Law, Springs::none, kDrag, kRotation>(steps);
    else run_steps<Law, Springs::advance, kDrag, kRotation>(steps);
  });
}

template <class Law, Springs kSprings, bool kDrag, bool kRotation>
void Simulation::run_steps(std::int64_t steps) {
  const int members = team_ ? team_->size() : 1;
  const auto nmembers = static_cast<std::size_t>(members);
  member_.assign(nmembers, MemberSlot{});
  member_max_overlap_.assign(nmembers, 0.0);
  if (grain_split_.cut.size() != nmembers + 1 || grain_split_.cut.back() != s_.n_mobile) plan_shares();
  const bool refreshes = drag_on_ && needs_.local_fraction;
  const std::int64_t refresh_steps = scene_.fluid.refresh_steps;
  const std::int64_t since_at_start = steps_since_refresh_;
  const double dt = model_.dt;
  const bool timed = members > 1;
  using Clock = std::chrono::steady_clock;
  auto seconds_since = [](Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
  };
  // A step is: the first half-step (moving the grains, noting whether one went past half the
  // skin) | rebuild, Phi_l | the pair pass | the grain pass. The grain pass of a chunk runs the
  // next step's first half at once (the grains are in cache), so a step has two barriers.
  // Sleeping: every member keeps the same copies of whether the groups must be found anew, and
  // of the counts.
  const bool sleeping = sleep_.speed > 0;
  const bool pending_at_start = sleep_pending_;
  const int asleep_at_start = asleep_count_, skipped_at_start = skipped_count_;
  auto body = [&](int m) {
    std::int64_t since = since_at_start;  // every member keeps the same count
    bool pending = pending_at_start;
    int asleep_now = asleep_at_start, skipped_now = skipped_at_start;
    double max_overlap = max_overlap_;
    // This member's copies of the cuts and weights: every member updates them the same way.
    std::vector<int> pc = pair_split_.cut, gc = grain_split_.cut;
    std::vector<double> pw = pair_split_.weight, gw = grain_split_.weight;
    std::vector<double> seen_p(nmembers, 0.0), seen_g(nmembers, 0.0), busy(nmembers);
    double pair_busy = 0, grain_busy = 0;
    int in_window = 0;
    MemberSlot& me = member_[m];
    // New weights and cuts for one phase from every member's busy time since the last window.
    auto rebalance = [&](double MemberSlot::*busy_so_far, std::vector<double>& seen, const Split& sp,
                         std::vector<double>& weight, std::vector<int>& cut) {
      for (std::size_t q = 0; q < nmembers; ++q) {
        busy[q] = member_[q].*busy_so_far - seen[q];
        seen[q] = member_[q].*busy_so_far;
      }
      ThreadTeam::rebalance(sp.prefix, cut, busy, kBalanceStep, weight);
      ThreadTeam::cut_by_weight(sp.prefix, weight, kCutAlign, cut);
    };
    me.moved = false;
    me.stale = integrate_first_half<kDrag, kRotation>(gc[m], gc[m + 1], me.moved);
    barrier();
    for (std::int64_t s = 0; s < steps; ++s) {
      bool rebuild = false, moved = false, slept = false;
      for (int q = 0; q < members; ++q) {
        rebuild |= member_[q].stale;
        moved |= member_[q].moved;
        slept |= member_[q].slept;
      }
      // Phi_l every refresh_steps steps, and as soon as a grain has moved refresh_distance.
      const bool refresh = refreshes && (++since >= refresh_steps || moved);
      if (rebuild || refresh) {
        // Rare (a rebuild every few tens of steps while the pack moves): by member 0 alone, who
        // also estimates the work anew and cuts it by the present weights. Phi_l (every
        // refresh_steps, costly: exact sphere-cube volumes) is shared.
        if (rebuild) {
          if (m == 0) {
            pair_split_.weight = pw;
            grain_split_.weight = gw;
            rebuild_neighbors();  // every group back to kAwake
          }
          barrier();
          pc = pair_split_.cut;
          gc = grain_split_.cut;
          pending = sleeping;
          skipped_now = 0;
        }
        if (refresh) {
          refresh_drag(m, members, gc[m], gc[m + 1]);  // shared; ends at a barrier
          since = 0;
        }
      }
      // The quiet groups, after a grain fell asleep or woke (not in the step of a rebuild: its
      // pair pass computes every entry of the new lists once).
      if (sleeping && !rebuild && (slept || pending)) {
        find_quiet(gc[m], gc[m + 1], me.asleep, me.skipped, me.newly);
        barrier();
        int newly = 0;
        asleep_now = skipped_now = 0;
        for (int q = 0; q < members; ++q) {
          asleep_now += member_[q].asleep;
          skipped_now += member_[q].skipped;
          newly += member_[q].newly;
        }
        pending = newly > 0;  // groups quiet for the first time are skipped from the next step
      }
      const bool skipping = skipped_now > 0;
      if (m == 0) {
        sleeping_grain_steps_ += asleep_now;
        skipped_grain_steps_ += skipped_now;
      }
      Clock::time_point t0;
      if (timed) t0 = Clock::now();
      pair_range<Law, kSprings>(pc[m], pc[m + 1], max_overlap, skipping);
      if (timed) pair_busy += seconds_since(t0);
      barrier();
      if (timed) t0 = Clock::now();
      const bool last = s + 1 == steps;
      bool stale = false, moved_now = false, slept_now = false;
      for (int c0 = gc[m], g1 = gc[m + 1]; c0 < g1; c0 += kGrainChunk) {
        const int c1 = std::min(g1, c0 + kGrainChunk);
        if (skipping) {
          for_each_unskipped(c0, c1, [&](int a, int b) {
            grain_pass<Law, kSprings, true, kDrag, kRotation>(a, b, max_overlap, slept_now);
          });
        } else {
          grain_pass<Law, kSprings, true, kDrag, kRotation>(c0, c1, max_overlap, slept_now);
        }
        if (!last) stale |= integrate_first_half<kDrag, kRotation>(c0, c1, moved_now);
      }
      me.stale = stale;
      me.moved = moved_now;
      me.slept = slept_now;
      if (m == 0) {
        s_.time += dt;
        ++steps_;
      }
      const bool balance = timed && ++in_window == kBalanceWindow;
      if (timed) grain_busy += seconds_since(t0);
      if (balance) {
        me.pair_busy = pair_busy;
        me.grain_busy = grain_busy;
      }
      barrier();
      if (balance) {
        in_window = 0;
        rebalance(&MemberSlot::pair_busy, seen_p, pair_split_, pw, pc);
        rebalance(&MemberSlot::grain_busy, seen_g, grain_split_, gw, gc);
      }
    }
    member_max_overlap_[m] = max_overlap;
    if (m == 0) {
      // A grain that fell asleep or woke in the last step: the next run finds the groups first.
      bool slept = false;
      for (int q = 0; q < members; ++q) slept |= member_[q].slept;
      sleep_pending_ = sleeping && (pending || slept);
      asleep_count_ = asleep_now;
      skipped_count_ = skipped_now;
      steps_since_refresh_ = since;
      pair_split_.weight = pw;
      pair_split_.cut = pc;
      grain_split_.weight = gw;
      grain_split_.cut = gc;
    }
  };
  if (team_) team_->run(body);
  else body(0);
  for (double o : member_max_overlap_) max_overlap_ = std::max(max_overlap_, o);
}

void Simulation::barrier() {
  if (team_) team_->barrier();
}

void Simulation::barrier_if(int members) {
  if (members > 1) barrier();
}

void Simulation::run(std::int64_t steps) {
  if (steps <= 0) return;
  invalidate_views();
  const bool rot = needs_.rotation;
  if (drag_on_) {
    if (rot) run_steps<true, true>(steps); else run_steps<true, false>(steps);
  } else {
    if (rot) run_steps<false, true>(steps); else run_steps<false, false>(steps);
  }
}

void Simulation::set_threads(int threads) {
  if (threads < 1) throw std::invalid_argument("threads must be >= 1, got " + std::to_string(threads));
  if (threads == this->threads()) return;
  team_ = threads > 1 ? std::make_unique<ThreadTeam>(threads) : nullptr;
  plan_shares();
}

int Simulation::threads() const { return team_ ? team_->size() : 1; }

std::pair<std::vector<int>, std::vector<int>> Simulation::thread_cuts() const {
  return {pair_split_.cut, grain_split_.cut};
}

void Simulation::set_thread_weights(std::span<const double> pair_pass, std::span<const double> grain_pass) {
  const auto members = static_cast<std::size_t>(threads());
  for (std::span<const double> w : {pair_pass, grain_pass}) {
    if (w.size() != members)
      throw std::invalid_argument("thread weights: " + std::to_string(w.size()) + " given for " +
                                  std::to_string(members) + " threads");
    for (double x : w)
      if (!(x > 0) || !std::isfinite(x)) throw std::invalid_argument("thread weights must be positive and finite");
  }
  auto normalised = [](std::span<const double> w) {
    double sum = 0;
    for (double x : w) sum += x;
    std::vector<double> out(w.begin(), w.end());
    for (double& x : out) x /= sum;
    return out;
  };
  pair_split_.weight = normalised(pair_pass);
  grain_split_.weight = normalised(grain_pass);
  plan_shares();
}

// ---------------------------------------------------------------------------------------------
// Measurements.

double Simulation::kinetic_energy_per_grain() const {
  if (s_.n_mobile == 0) return 0;
  double sum = 0;
  for (int i = 0; i < s_.n_mobile; ++i) sum += norm2(s_.v[i]);
  return 0.5 * model_.mass * sum / s_.n_mobile / (model_.mass * model_.g_unit * model_.diameter);
}

double Simulation::rotational_energy_per_grain() const {
  if (s_.n_mobile == 0 || s_.w.empty()) return 0;
  double sum = 0;
  for (int i = 0; i < s_.n_mobile; ++i) sum += norm2(s_.w[i]);
  return 0.5 * model_.inertia * sum / s_.n_mobile /
         (model_.mass * model_.g_unit * model_.diameter);
}

double Simulation::max_speed() const {
  double m2 = 0;
  for (int i = 0; i < s_.n_mobile; ++i) m2 = std::max(m2, norm2(s_.v[i]));
  return std::sqrt(m2);
}

double Simulation::max_unbalanced_force() const {
  double m2 = 0;
  for (int i = 0; i < s_.n_mobile; ++i) m2 = std::max(m2, norm2(s_.f[i]));
  return std::sqrt(m2);
}

// Contacts per mobile grain in the engine's numbering, from the lists: a listed pair whose centres
// are closer than d (with j's image), and the flat floor under a grain.
std::vector<int> Simulation::engine_contact_counts() const {
  const int nm = s_.n_mobile;
  std::vector<int> contacts(static_cast<std::size_t>(nm), 0);
  if (!contact_) return contacts;
  const double d2 = model_.diameter * model_.diameter, L = model_.side;
  for (const PairList* pl : {&nlist_.mobile, &nlist_.frozen})
    for (std::size_t k = 0; k < pl->size(); ++k) {
      const int i = pl->owner[k], j = pl->j[k];
      const Vec3 xj{s_.x[j].x + pl->kx[k] * L, s_.x[j].y + pl->ky[k] * L, s_.x[j].z};
      if (norm2(s_.x[i] - xj) < d2) {
        ++contacts[static_cast<std::size_t>(i)];
        if (j < nm) ++contacts[static_cast<std::size_t>(j)];
      }
    }
  if (scene_.floor.type == FloorType::flat)
    for (int i = 0; i < nm; ++i)
      if (s_.x[i].z < model_.radius) ++contacts[static_cast<std::size_t>(i)];
  return contacts;
}

std::vector<int> Simulation::contact_counts() const {
  std::vector<int> out;
  to_caller_order(engine_contact_counts(), out, order_);
  return out;
}

std::vector<Simulation::Held> Simulation::grains_at_least(const std::vector<Vec3>& of, double bound,
                                                          std::size_t count_contacts_up_to) const {
  std::vector<Held> out;
  const int nm = s_.n_mobile;
  for (int i = 0; i < nm; ++i)
    if (const double m = std::sqrt(norm2(of[i])); m >= bound) out.push_back({i, m, -1});
  if (out.empty()) return out;
  const bool counted = out.size() <= count_contacts_up_to;
  const std::vector<int> contacts = counted ? engine_contact_counts() : std::vector<int>{};
  for (Held& u : out) {
    if (counted) u.contacts = contacts[static_cast<std::size_t>(u.grain)];
    u.grain = order_[static_cast<std::size_t>(u.grain)];  // the caller's number
  }
  std::sort(out.begin(), out.end(), [](const Held& a, const Held& b) {
    return a.value != b.value ? a.value > b.value : a.grain < b.grain;
  });
  return out;
}

std::vector<Simulation::Held> Simulation::unbalanced_grains(double bound,
                                                            std::size_t count_contacts_up_to) const {
  return grains_at_least(s_.f, bound, count_contacts_up_to);
}

std::vector<Simulation::Held> Simulation::fast_grains(double bound,
                                                      std::size_t count_contacts_up_to) const {
  return grains_at_least(s_.v, bound, count_contacts_up_to);
}

double Simulation::mean_vertical_velocity() const {
  if (s_.n_mobile == 0) return 0;
  double sum = 0;
  for (int i = 0; i < s_.n_mobile; ++i) sum += s_.v[i].z;
  return sum / s_.n_mobile;
}

Vec3 Simulation::total_momentum() const {
  Vec3 p{};
  for (int i = 0; i < s_.n_mobile; ++i) p += s_.v[i] * model_.mass;
  return p;
}

double Simulation::total_energy() const {
  const Model& md = model_;
  double e = 0;
  for (int i = 0; i < s_.n_mobile; ++i) {
    e += 0.5 * md.mass * norm2(s_.v[i]) + md.mass * md.g * s_.x[i].z;
    if (!s_.w.empty()) e += 0.5 * md.inertia * norm2(s_.w[i]);
  }
  if (!contact_) return e;
  const double L = md.side, d = md.diameter;
  const ElasticLaw law = md.elastic();
  auto springs = [&](const PairList& pl) {
    for (int i = 0; i < s_.n_mobile; ++i)
      for (int k = pl.start[i]; k < pl.start[i + 1]; ++k) {
        const int j = pl.j[k];
        const Vec3 dx{s_.x[i].x - s_.x[j].x - pl.kx[k] * L, s_.x[i].y - s_.x[j].y - pl.ky[k] * L,
                      s_.x[i].z - s_.x[j].z};
        const double r = norm(dx);
        if (r < d) {
          e += law.normal_energy(d - r);
          if (pl.has_shear()) e += law.tangential_energy(d - r, norm2(pl.shear(k)));
        }
      }
  };
  springs(nlist_.mobile);
  springs(nlist_.frozen);
  if (scene_.floor.type == FloorType::flat)
    for (int i = 0; i < s_.n_mobile; ++i) {
      const double overlap = md.radius - s_.x[i].z;
      if (overlap > 0) e += law.normal_energy(overlap);
      if (!s_.wall_shear.empty()) e += law.tangential_energy(overlap, norm2(s_.wall_shear[i]));
    }
  return e;
}

double Simulation::floor_top() const {
  switch (scene_.floor.type) {
    case FloorType::flat: return 0.0;
    case FloorType::rough: {
      if (s_.n() == s_.n_mobile) return 0.0;
      double top = s_.x[s_.n_mobile].z;
      for (int j = s_.n_mobile; j < s_.n(); ++j) top = std::max(top, s_.x[j].z);
      return top + model_.radius;
    }
    case FloorType::none: break;
  }
  if (s_.n_mobile == 0) return 0.0;
  double bottom = s_.x[0].z;
  for (int i = 0; i < s_.n_mobile; ++i) bottom = std::min(bottom, s_.x[i].z);
  return bottom - model_.radius;
}

double Simulation::pack_top() const {
  if (s_.n_mobile == 0) return floor_top();
  double top = s_.x[0].z;
  for (int i = 0; i < s_.n_mobile; ++i) top = std::max(top, s_.x[i].z);
  return top + model_.radius;
}

PhiResult Simulation::bulk_phi() const {
  PhiResult r;
  r.slab_lo = floor_top() + scene_.measure.slab_bottom * model_.diameter;
  r.slab_hi = pack_top() - scene_.measure.slab_top * model_.diameter;
  if (!(r.slab_hi > r.slab_lo)) {
    r.slab_hi = r.slab_lo;
    r.phi = 0;  // pack too thin for a bulk slab
    return r;
  }
  double volume = 0;
  for (int i = 0; i < s_.n(); ++i)
    volume += sphere_slab_volume(s_.x[i].z, model_.radius, r.slab_lo, r.slab_hi);
  r.phi = volume / (model_.side * model_.side * (r.slab_hi - r.slab_lo));
  return r;
}

void Simulation::check_sane(const std::string& context) const {
  const double zlo = floor_min_z_, zhi = scene_.box.max_height;
  for (int i = 0; i < s_.n_mobile; ++i) {
    const Vec3& x = s_.x[i];
    const Vec3& v = s_.v[i];
    const bool finite = std::isfinite(x.x) && std::isfinite(x.y) && std::isfinite(x.z) &&
                        std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z) &&
                        (s_.w.empty() || (std::isfinite(s_.w[i].x) && std::isfinite(s_.w[i].y) &&
                                          std::isfinite(s_.w[i].z)));
    if (!finite) {
      std::ostringstream why;
      why << context << ": grain " << order_[i] << " has a non-finite position or velocity at t = "
          << s_.time << " s (the timestep is too large for the scene's stiffness or drag?)";
      throw SimulationError(why.str());
    }
    if (x.z < zlo) {
      std::ostringstream why;
      why << context << ": grain " << order_[i] << " fell through the floor (z = " << x.z
          << " cm, below " << zlo << " cm) at t = " << s_.time << " s";
      throw SimulationError(why.str());
    }
    if (x.z > zhi) {
      std::ostringstream why;
      why << context << ": grain " << order_[i] << " left the domain (z = " << x.z << " cm above "
          << "box.max_height = " << zhi << " cm) at t = " << s_.time << " s";
      throw SimulationError(why.str());
    }
  }
}

}  // namespace taplab::engine
