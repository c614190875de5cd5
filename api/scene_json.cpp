#include "api/scene_json.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <climits>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <numbers>
#include <optional>
#include <set>
#include <span>
#include <type_traits>
#include <unordered_map>
#include <unordered_set>
#include <utility>

#include "engine/effects.hpp"
#include "engine/simulation.hpp"

#ifndef TAPLAB_SCENE_SCHEMA_PATH
#error "TAPLAB_SCENE_SCHEMA_PATH must be defined as the path of api/scene.schema.json"
#endif

namespace taplab::api {
namespace {

using engine::Scene;
using engine::Vec3;
using nlohmann::json;

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr std::size_t kMaxListed = 20;           // per-grain errors of one kind before a summary
constexpr std::size_t kMaxOverlapsCounted = 100000;  // overlapping pairs counted for the summary
constexpr double kOverlapTolerance = 1e-3;       // overlaps up to this fraction of d are accepted

// ---------------------------------------------------------------------------------------------
// Text

// Shortest text that reads back as the same double: echoes a user's value exactly.
std::string exact(double v) {
  char buf[32];
  auto r = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, r.ptr);
}

// Four significant digits: for derived quantities (overlaps, volumes) in messages.
std::string approx(double v) {
  char buf[32];
  auto r = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::general, 4);
  return std::string(buf, r.ptr);
}

std::string dumped(const json& v) {
  std::string s = v.dump(-1, ' ', false, json::error_handler_t::replace);
  if (s.size() > 60) s = s.substr(0, 57) + "...";
  return s;
}

// What a value is, for "got ..." in a type error.
std::string describe(const json& v) {
  switch (v.type()) {
    case json::value_t::null: return "null";
    case json::value_t::object: return "an object";
    case json::value_t::array: return "an array of " + std::to_string(v.size()) + " elements";
    case json::value_t::string: return "the string " + dumped(v);
    case json::value_t::number_float: return exact(v.get<double>());
    default: return dumped(v);
  }
}

// RFC 6901: '~' -> "~0", '/' -> "~1".
std::string escaped(std::string_view key) {
  std::string out;
  for (char c : key) {
    if (c == '~') out += "~0";
    else if (c == '/') out += "~1";
    else out += c;
  }
  return out;
}

std::string child(std::string_view base, std::string_view key) {
  return std::string(base) + "/" + escaped(key);
}
std::string child(std::string_view base, std::size_t index) {
  return std::string(base) + "/" + std::to_string(index);
}

// ---------------------------------------------------------------------------------------------
// Allowed ranges and enum names: the single table the reader, the writer and the checker share.

struct Range {
  double lo = -kInf;
  bool lo_open = false;
  double hi = kInf;
  bool hi_open = false;

  bool contains(double v) const {
    return (lo_open ? v > lo : v >= lo) && (hi_open ? v < hi : v <= hi);
  }
  // "in (0, 1]", "> 0", ">= 1"; integer bounds printed as integers.
  std::string text(bool integer) const {
    auto n = [&](double v) { return integer ? std::to_string(static_cast<long long>(v)) : exact(v); };
    const bool has_lo = std::isfinite(lo), has_hi = std::isfinite(hi);
    if (has_lo && has_hi)
      return std::string("in ") + (lo_open ? "(" : "[") + n(lo) + ", " + n(hi) + (hi_open ? ")" : "]");
    if (has_lo) return (lo_open ? "> " : ">= ") + n(lo);
    if (has_hi) return (hi_open ? "< " : "<= ") + n(hi);
    return "any finite number";
  }
};

constexpr Range kAnyNumber{};
constexpr Range kPositive{0.0, true};
constexpr Range kNonNegative{0.0, false};
constexpr Range kAtLeastOne{1.0, false};
constexpr Range closed(double lo, double hi) { return {lo, false, hi, false}; }
constexpr Range open_closed(double lo, double hi) { return {lo, true, hi, false}; }
constexpr Range open(double lo, double hi) { return {lo, true, hi, true}; }
constexpr Range kBins = closed(1, 10000);  // histogram bins of an observable

template <class E>
struct EnumName {
  E value;
  std::string_view name;
};

constexpr EnumName<engine::FloorType> kFloorTypes[] = {
    {engine::FloorType::rough, "rough"}, {engine::FloorType::flat, "flat"},
    {engine::FloorType::none, "none"}};
constexpr EnumName<engine::LocalFraction> kLocalFractions[] = {
    {engine::LocalFraction::exact, "exact"}, {engine::LocalFraction::centres, "centres"},
    {engine::LocalFraction::none, "none"}};
constexpr EnumName<engine::ProtocolType> kProtocolTypes[] = {
    {engine::ProtocolType::tap, "tap"}, {engine::ProtocolType::run, "run"}};
constexpr EnumName<engine::RestCriterion> kRestCriteria[] = {
    {engine::RestCriterion::energy, "energy"}, {engine::RestCriterion::strict, "strict"},
    {engine::RestCriterion::jammed, "jammed"}};

constexpr std::span<const EnumName<engine::FloorType>> names_of(engine::FloorType) { return kFloorTypes; }
constexpr std::span<const EnumName<engine::LocalFraction>> names_of(engine::LocalFraction) {
  return kLocalFractions;
}
constexpr std::span<const EnumName<engine::ProtocolType>> names_of(engine::ProtocolType) {
  return kProtocolTypes;
}
constexpr std::span<const EnumName<engine::RestCriterion>> names_of(engine::RestCriterion) {
  return kRestCriteria;
}
constexpr EnumName<engine::Preparation> kPreparations[] = {
    {engine::Preparation::dry_pour, "dry_pour"}, {engine::Preparation::sediment, "sediment"}};
constexpr std::span<const EnumName<engine::Preparation>> names_of(engine::Preparation) {
  return kPreparations;
}

// A field that names a contact law of the engine's registry (engine/contact/laws.hpp).
struct LawName {};

std::string one_of_laws() {
  std::string s = "one of ";
  for (std::size_t k = 0; k < engine::ContactLaws::size; ++k)
    s += (k == 0 ? "\"" : ", \"") + std::string(engine::ContactLaws::names[k]) + "\"";
  return s;
}

template <class E>
std::string one_of() {
  std::string s = "one of ";
  bool first = true;
  for (const auto& n : names_of(E{})) {
    s += (first ? "\"" : ", \"") + std::string(n.name) + "\"";
    first = false;
  }
  return s;
}

template <class E>
std::optional<std::string_view> name_of(E value) {
  for (const auto& n : names_of(E{}))
    if (n.value == value) return n.name;
  return std::nullopt;
}

// The scene's fields, in one place. V is the Reader (JSON -> Scene), the Writer (Scene -> JSON)
// or the Checker (ranges on a Scene); S is Scene or const Scene.
template <class V, class S>
void visit_scene(V& v, S& s) {
  v.field("seed", s.seed);
  v.field("realizations", s.realizations, closed(1, 10000));
  v.object("grains", [&](V& w) {
    w.field("count", s.grains.count, closed(1, 10'000'000));
    w.field("diameter", s.grains.diameter, kPositive);
    w.field("mass", s.grains.mass, kPositive);
  });
  v.object("box", [&](V& w) {
    w.field("side", s.box.side, kPositive);
    w.field("max_height", s.box.max_height, kPositive);
  });
  v.object("floor", [&](V& w) {
    w.field("type", s.floor.type);
    w.field("positions", s.floor.positions);
  });
  v.field("effects", s.effects);
  v.object("contact", [&](V& w) {
    w.field("law", s.contact.law, LawName{});
    w.field("normal_stiffness", s.contact.normal_stiffness, kPositive);
    w.field("restitution", s.contact.restitution, open_closed(0, 1));
    w.field("friction", s.contact.friction, kNonNegative);
    w.field("tangential_ratio", s.contact.tangential_ratio, kNonNegative);
    w.field("tangential_damping", s.contact.tangential_damping, kNonNegative);
  });
  v.object("fluid", [&](V& w) {
    w.field("gamma", s.fluid.gamma, kNonNegative);
    w.field("exponent", s.fluid.exponent, kNonNegative);
    w.field("local_cube", s.fluid.local_cube, kPositive);
    w.field("local_fraction", s.fluid.local_fraction);
    w.field("max_local_fraction", s.fluid.max_local_fraction, open(0, 1));
    w.field("refresh_steps", s.fluid.refresh_steps, kAtLeastOne);
    w.field("refresh_distance", s.fluid.refresh_distance, kNonNegative);
  });
  v.object("gravity", [&](V& w) { w.field("acceleration", s.gravity.acceleration, kNonNegative); });
  v.object("protocol", [&](V& w) {
    w.field("type", s.protocol.type);
    w.field("taps", s.protocol.taps, closed(1, 1'000'000));
    w.field("pulse_duration", s.protocol.pulse_duration, kNonNegative);
    w.field("fluid_velocity", s.protocol.fluid_velocity, kAnyNumber);
    w.field("duration", s.protocol.duration, kNonNegative);
    w.field("rest_energy", s.protocol.rest_energy, kPositive);
    w.field("rest_includes_rotation", s.protocol.rest_includes_rotation);
    w.field("rest_criterion", s.protocol.rest_criterion);
    w.field("rest_speed", s.protocol.rest_speed, kPositive);
    w.field("rest_force", s.protocol.rest_force, kPositive);
    w.field("rest_rattler_contacts", s.protocol.rest_rattler_contacts, closed(1, 12));
    w.field("rest_max_rattlers", s.protocol.rest_max_rattlers, closed(0, 1));
    w.field("rest_rattler_speed", s.protocol.rest_rattler_speed, kNonNegative);
    w.field("min_settle_time", s.protocol.min_settle_time, kNonNegative);
    w.field("max_settle_time", s.protocol.max_settle_time, kPositive);
    w.field("rest_check_interval", s.protocol.rest_check_interval, kAtLeastOne);
    w.field("sleep_speed", s.protocol.sleep_speed, kNonNegative);
    w.field("sleep_force", s.protocol.sleep_force, kNonNegative);
    w.field("sleep_time", s.protocol.sleep_time, kPositive);
    w.field("wake_force", s.protocol.wake_force, kNonNegative);
    w.field("preparation", s.protocol.preparation);
    w.field("prepare_fraction", s.protocol.prepare_fraction, open_closed(0, 0.5));
    w.field("prepare_max_time", s.protocol.prepare_max_time, kPositive);
  });
  v.object("integrator", [&](V& w) {
    w.field("dt_fraction", s.integrator.dt_fraction, open_closed(0, 0.2));
    w.field("skin", s.integrator.skin, open_closed(0, 1));
  });
  v.object("measure", [&](V& w) {
    w.field("slab_bottom", s.measure.slab_bottom, kNonNegative);
    w.field("slab_top", s.measure.slab_top, kNonNegative);
  });
  v.optional_object("initial", s.initial, [&](V& w, auto& initial) {
    w.optional_object("from", initial.from, [&](V& x, auto& from) {
      x.field("job", from.job, kAtLeastOne);
      x.field("tap", from.tap, kNonNegative);
    });
    w.field("positions", initial.positions);
    w.field("velocities", initial.velocities);
    w.field("angular_velocities", initial.angular_velocities);
  });
  // Observables (docs/SCENE.md, `observe`): present = computed. The consistency checks (taps
  // against protocol.taps, distances against the box, grain indices) are in check_observe.
  v.object("observe", [&](V& w) {
    auto& o = s.observe;
    w.optional_object("voronoi", o.voronoi, [&](V& x, auto& e) {
      x.field("taps", e.taps);
      x.field("bins", e.bins, kBins);
      x.field("range", e.range);
    });
    w.optional_object("gr", o.gr, [&](V& x, auto& e) {
      x.field("taps", e.taps);
      x.field("r_max", e.r_max, kPositive);
      x.field("bins", e.bins, kBins);
    });
    w.optional_object("forces", o.forces, [&](V& x, auto& e) {
      x.field("taps", e.taps);
      x.field("slab", e.slab);
      x.field("bins", e.bins, kBins);
      x.field("range", e.range);
    });
    w.optional_object("displacements", o.displacements, [&](V& x, auto& e) {
      x.field("taps", e.taps);
      x.field("bins", e.bins, kBins);
      x.field("max", e.max, kPositive);
    });
    w.optional_object("heterogeneity", o.heterogeneity, [&](V& x, auto& e) {
      x.field("taps", e.taps);
      x.field("fractions", e.fractions, open_closed(0, 1));
      x.field("cutoff", e.cutoff, kPositive);
    });
    w.optional_object("correlations", o.correlations, [&](V& x, auto& e) {
      x.field("taps", e.taps);
      x.field("bins", e.bins, kBins);
      x.field("volume_range", e.volume_range);
      x.field("compression_range", e.compression_range);
    });
    w.optional_object("msd", o.msd, [&](V& x, auto& e) { x.field("waiting_taps", e.waiting_taps, kNonNegative); });
    w.optional_object("trajectories", o.trajectories, [&](V& x, auto& e) { x.field("grains", e.grains); });
  });
}

// ---------------------------------------------------------------------------------------------
// Collected errors

class Diagnostics {
 public:
  // A value that could not be read: the scene holds a default or a placeholder there, so checks
  // on it or below it are not reported a second time.
  void fail(std::string pointer, std::string message) {
    mark_failed(pointer);
    errors_.push_back({std::move(pointer), std::move(message)});
  }
  void mark_failed(const std::string& pointer) {
    failed_.insert(pointer);
    invalid_.insert(pointer);
  }
  // An error found on a read value (range, consistency). Dropped when the value was not read.
  void report(std::string pointer, std::string message) {
    if (suppressed(pointer)) return;
    invalid_.insert(pointer);
    errors_.push_back({std::move(pointer), std::move(message)});
  }
  // An error that says nothing about the validity of a value (summaries, duplicate keys).
  void note(std::string pointer, std::string message) {
    errors_.push_back({std::move(pointer), std::move(message)});
  }
  bool suppressed(std::string_view pointer) const { return covered(failed_, pointer); }
  // True when none of a check's inputs (nor any object holding one) is known to be bad: a
  // consistency check on a bad value would only repeat the error.
  bool usable(std::initializer_list<std::string_view> inputs) const {
    for (auto p : inputs)
      if (covered(invalid_, p)) return false;
    return true;
  }
  bool empty() const { return errors_.empty(); }
  std::vector<FieldError> take() { return std::move(errors_); }

 private:
  using PointerSet = std::set<std::string, std::less<>>;
  // The pointer itself or one of its ancestors is in the set.
  static bool covered(const PointerSet& set, std::string_view p) {
    if (set.empty()) return false;
    for (;;) {
      if (set.contains(p)) return true;
      auto slash = p.rfind('/');
      if (slash == std::string_view::npos) return false;
      p = p.substr(0, slash);
    }
  }

  std::vector<FieldError> errors_;
  PointerSet failed_;   // values not read from the document
  PointerSet invalid_;  // values not read or found out of range
};

// Per-grain errors of one kind: the first kMaxListed are listed, then one summary.
class CappedList {
 public:
  CappedList(Diagnostics& d, std::string summary_pointer, std::string what)
      : d_(d), summary_pointer_(std::move(summary_pointer)), what_(std::move(what)) {}
  void add(std::string pointer, std::string message) {
    if (d_.suppressed(pointer)) return;
    if (listed_ < kMaxListed) {
      d_.report(std::move(pointer), std::move(message));
      ++listed_;
    } else {
      ++hidden_;
    }
  }
  void finish(std::string_view remark = {}) {
    if (hidden_ == 0) return;
    d_.note(summary_pointer_, std::to_string(hidden_) + " more " + what_ + " not listed (only the first " +
                                  std::to_string(kMaxListed) + " are)" + std::string(remark));
  }

 private:
  Diagnostics& d_;
  std::string summary_pointer_, what_;
  std::size_t listed_ = 0, hidden_ = 0;
};

// ---------------------------------------------------------------------------------------------
// JSON -> Scene

class Reader {
 public:
  Reader(const json& object, std::string pointer, Diagnostics& d)
      : object_(object), pointer_(std::move(pointer)), d_(d) {}

  void field(const char* key, double& out, const Range&) {
    if (const json* v = take(key))
      if (auto x = number(*v, child(pointer_, key))) out = *x;
  }

  void field(const char* key, int& out, const Range& range) {
    const json* v = take(key);
    if (!v) return;
    const std::string p = child(pointer_, key);
    if (v->is_number_float()) {
      d_.fail(p, "must be an integer (no decimal point or exponent), got " + describe(*v));
    } else if (!v->is_number()) {
      d_.fail(p, "must be an integer, got " + describe(*v));
    } else {
      const bool fits = v->is_number_unsigned()
                            ? v->get<std::uint64_t>() <= static_cast<std::uint64_t>(INT_MAX)
                            : v->get<std::int64_t>() >= INT_MIN && v->get<std::int64_t>() <= INT_MAX;
      if (fits) {
        out = v->get<int>();
      } else {
        std::string bound = range.text(true);
        if (!std::isfinite(range.hi)) bound += " and <= " + std::to_string(INT_MAX);
        d_.fail(p, "must be " + bound + ", got " + describe(*v));
      }
    }
  }

  void field(const char* key, std::uint64_t& out) {
    const json* v = take(key);
    if (!v) return;
    const std::string p = child(pointer_, key);
    constexpr const char* kWhat = "must be an unsigned 64-bit integer (0 to 18446744073709551615, "
                                  "no decimal point or exponent), got ";
    if (v->is_number_unsigned()) out = v->get<std::uint64_t>();
    else if (v->is_number_integer() && v->get<std::int64_t>() >= 0) out = v->get<std::uint64_t>();
    else d_.fail(p, kWhat + describe(*v));
  }

  void field(const char* key, bool& out) {
    const json* v = take(key);
    if (!v) return;
    if (v->is_boolean()) out = v->get<bool>();
    else d_.fail(child(pointer_, key), "must be true or false, got " + describe(*v));
  }

  template <class E>
    requires std::is_enum_v<E>
  void field(const char* key, E& out) {
    const json* v = take(key);
    if (!v) return;
    if (v->is_string()) {
      const auto& text = v->get_ref<const std::string&>();
      for (const auto& n : names_of(E{}))
        if (n.name == text) {
          out = n.value;
          return;
        }
    }
    d_.fail(child(pointer_, key), "must be " + one_of<E>() + ", got " + describe(*v));
  }

  void field(const char* key, std::string& out, LawName) {
    const json* v = take(key);
    if (!v) return;
    if (v->is_string()) out = v->get<std::string>();  // the Checker knows the names
    else d_.fail(child(pointer_, key), "must be " + one_of_laws() + ", got " + describe(*v));
  }

  void field(const char* key, std::vector<std::string>& out) {
    const json* v = take(key);
    if (!v) return;
    const std::string p = child(pointer_, key);
    if (!v->is_array()) {
      d_.fail(p, "must be an array of effect names, got " + describe(*v));
      return;
    }
    out.clear();
    for (std::size_t i = 0; i < v->size(); ++i) {
      const json& e = (*v)[i];
      if (e.is_string()) {
        out.push_back(e.get<std::string>());
      } else {
        d_.fail(child(p, i), "must be a string (an effect name), got " + describe(e));
        out.emplace_back();  // placeholder keeps the indices of the others
      }
    }
  }

  void field(const char* key, std::vector<Vec3>& out) {
    const json* v = take(key);
    if (!v) return;
    const std::string p = child(pointer_, key);
    if (!v->is_array()) {
      d_.fail(p, "must be an array of [x, y, z] triples, got " + describe(*v));
      return;
    }
    out.clear();
    out.reserve(v->size());
    std::size_t listed = 0, hidden = 0;
    auto problem = [&](std::string pointer, std::string message) {
      if (listed < kMaxListed) {
        d_.fail(std::move(pointer), std::move(message));
        ++listed;
      } else {
        ++hidden;
      }
    };
    for (std::size_t i = 0; i < v->size(); ++i) {
      const json& e = (*v)[i];
      bool ok = e.is_array() && e.size() == 3;
      double c[3] = {kNaN, kNaN, kNaN};
      if (!ok) {
        problem(child(p, i), "must be an array of 3 numbers [x, y, z], got " + describe(e));
      } else {
        for (std::size_t k = 0; k < 3; ++k) {
          if (!e[k].is_number()) {
            problem(child(child(p, i), k), "must be a number, got " + describe(e[k]));
            ok = false;
          } else if (!std::isfinite(e[k].get<double>())) {
            problem(child(child(p, i), k), "must be a finite number, got " + describe(e[k]));
            ok = false;
          } else {
            c[k] = e[k].get<double>();
          }
        }
      }
      if (ok) {
        out.push_back({c[0], c[1], c[2]});
      } else {
        d_.mark_failed(child(p, i));
        out.push_back({kNaN, kNaN, kNaN});  // placeholder keeps the length and the indices
      }
    }
    if (hidden > 0)
      d_.note(p, std::to_string(hidden) + " more malformed entries not listed (only the first " +
                     std::to_string(kMaxListed) + " are)");
  }

  // A tap schedule: [n, ...], "all", "every K" or "last".
  void field(const char* key, engine::TapSchedule& out) {
    const json* v = take(key);
    if (!v) return;
    const std::string p = child(pointer_, key);
    constexpr const char* kWhat = "must be a list of tap numbers, \"all\", \"every K\" (K a positive integer) or "
                                  "\"last\", got ";
    if (v->is_string()) {
      const std::string& text = v->get_ref<const std::string&>();
      if (text == "all") {
        out = engine::TapSchedule::all_taps();
        return;
      }
      if (text == "last") {
        out = engine::TapSchedule::last_tap();
        return;
      }
      constexpr std::string_view kEvery = "every ";
      if (text.size() > kEvery.size() && std::string_view(text).substr(0, kEvery.size()) == kEvery) {
        const std::string_view digits = std::string_view(text).substr(kEvery.size());
        int k = 0;
        const auto [end, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), k);
        if (digits.front() >= '1' && digits.front() <= '9' && ec == std::errc{} &&
            end == digits.data() + digits.size()) {
          out = engine::TapSchedule::every_k(k);
          return;
        }
      }
      d_.fail(p, kWhat + describe(*v));
      return;
    }
    if (!v->is_array()) {
      d_.fail(p, kWhat + describe(*v));
      return;
    }
    std::vector<int> taps;
    for (std::size_t i = 0; i < v->size(); ++i) {
      const json& e = (*v)[i];
      if (auto n = integer(e, child(p, i), "a tap number"))
        taps.push_back(*n);
      else
        taps.push_back(-1);  // placeholder keeps the indices; its pointer is marked failed
    }
    out = engine::TapSchedule::taps(std::move(taps));
  }

  // [lo, hi]: two finite numbers.
  void field(const char* key, std::array<double, 2>& out) {
    const json* v = take(key);
    if (!v) return;
    if (auto pair = number_pair(*v, child(pointer_, key), "[lo, hi]")) out = *pair;
  }

  // "bulk" (nullopt) or [z_lo, z_hi].
  void field(const char* key, std::optional<std::array<double, 2>>& out) {
    const json* v = take(key);
    if (!v) return;
    if (v->is_string() && v->get_ref<const std::string&>() == "bulk") {
      out.reset();
      return;
    }
    if (auto pair = number_pair(*v, child(pointer_, key), "\"bulk\" or [z_lo, z_hi]")) out = *pair;
  }

  void field(const char* key, std::vector<double>& out, const Range&) {
    const json* v = take(key);
    if (!v) return;
    const std::string p = child(pointer_, key);
    if (!v->is_array()) {
      d_.fail(p, "must be an array of numbers, got " + describe(*v));
      return;
    }
    out.clear();
    for (std::size_t i = 0; i < v->size(); ++i) {
      auto x = number((*v)[i], child(p, i));
      out.push_back(x ? *x : kNaN);
    }
  }

  void field(const char* key, std::vector<int>& out) {
    const json* v = take(key);
    if (!v) return;
    const std::string p = child(pointer_, key);
    if (!v->is_array()) {
      d_.fail(p, "must be an array of grain indices, got " + describe(*v));
      return;
    }
    out.clear();
    for (std::size_t i = 0; i < v->size(); ++i) {
      auto n = integer((*v)[i], child(p, i), "a grain index");
      out.push_back(n ? *n : -1);
    }
  }

  template <class F>
  void object(const char* key, F&& fill) {
    const json* v = take(key);
    if (!v) return;
    const std::string p = child(pointer_, key);
    if (!v->is_object()) {
      d_.fail(p, "must be an object, got " + describe(*v));
      return;
    }
    Reader inner(*v, p, d_);
    fill(inner);
    inner.finish();
  }

  template <class T, class F>
  void optional_object(const char* key, std::optional<T>& out, F&& fill) {
    const json* v = take(key);
    if (!v) return;
    const std::string p = child(pointer_, key);
    if (!v->is_object()) {
      d_.fail(p, "must be an object, got " + describe(*v));
      return;
    }
    out.emplace();
    Reader inner(*v, p, d_);
    fill(inner, *out);
    inner.finish();
  }

  // Every key the visitor did not ask for is unknown.
  void finish() {
    for (auto it = object_.begin(); it != object_.end(); ++it)
      if (std::find(known_.begin(), known_.end(), it.key()) == known_.end())
        d_.fail(child(pointer_, it.key()), "unknown field");
  }

 private:
  const json* take(const char* key) {
    known_.emplace_back(key);
    auto it = object_.find(key);
    return it == object_.end() ? nullptr : &*it;
  }

  std::optional<double> number(const json& v, const std::string& pointer) {
    if (!v.is_number()) {
      d_.fail(pointer, "must be a number, got " + describe(v));
      return std::nullopt;
    }
    const double x = v.get<double>();
    if (!std::isfinite(x)) {
      d_.fail(pointer, "must be a finite number, got " + describe(v));
      return std::nullopt;
    }
    return x;
  }

  // An int written without a decimal point or exponent.
  std::optional<int> integer(const json& v, const std::string& pointer, const char* what) {
    if (v.is_number_float() || !v.is_number()) {
      d_.fail(pointer, std::string("must be an integer (") + what + "), got " + describe(v));
      return std::nullopt;
    }
    const bool fits = v.is_number_unsigned()
                          ? v.get<std::uint64_t>() <= static_cast<std::uint64_t>(INT_MAX)
                          : v.get<std::int64_t>() >= INT_MIN && v.get<std::int64_t>() <= INT_MAX;
    if (!fits) {
      d_.fail(pointer, std::string("must be ") + what + " that fits a 32-bit integer, got " + describe(v));
      return std::nullopt;
    }
    return v.get<int>();
  }

  std::optional<std::array<double, 2>> number_pair(const json& v, const std::string& pointer,
                                                   const char* form) {
    if (!v.is_array() || v.size() != 2) {
      d_.fail(pointer, std::string("must be ") + form + ", an array of 2 numbers, got " + describe(v));
      return std::nullopt;
    }
    auto lo = number(v[0], child(pointer, std::size_t{0}));
    auto hi = number(v[1], child(pointer, std::size_t{1}));
    if (!lo || !hi) {
      d_.mark_failed(pointer);
      return std::nullopt;
    }
    return std::array<double, 2>{*lo, *hi};
  }

  const json& object_;
  std::string pointer_;
  Diagnostics& d_;
  std::vector<std::string_view> known_;
};

// ---------------------------------------------------------------------------------------------
// Scene -> JSON

class Writer {
 public:
  explicit Writer(json& out) : out_(out) {}

  void field(const char* key, const double& v, const Range&) { out_[key] = v; }
  void field(const char* key, const int& v, const Range&) { out_[key] = v; }
  void field(const char* key, const std::uint64_t& v) { out_[key] = v; }
  void field(const char* key, const bool& v) { out_[key] = v; }
  template <class E>
    requires std::is_enum_v<E>
  void field(const char* key, const E& v) {
    if (auto name = name_of(v)) out_[key] = std::string(*name);
    else out_[key] = static_cast<std::underlying_type_t<E>>(v);  // not a valid scene: parse rejects it
  }
  void field(const char* key, const std::vector<std::string>& v) { out_[key] = v; }
  void field(const char* key, const std::string& v, LawName) { out_[key] = v; }
  void field(const char* key, const std::vector<Vec3>& v) {
    json list = json::array();
    for (const auto& p : v) list.push_back(json::array({p.x, p.y, p.z}));
    out_[key] = std::move(list);
  }
  void field(const char* key, const engine::TapSchedule& t) {
    using Kind = engine::TapSchedule::Kind;
    switch (t.kind) {
      case Kind::all: out_[key] = "all"; return;
      case Kind::last: out_[key] = "last"; return;
      case Kind::every: out_[key] = "every " + std::to_string(t.every); return;
      case Kind::list: out_[key] = t.list; return;
    }
    out_[key] = static_cast<int>(t.kind);  // not a valid scene: parse rejects it
  }
  void field(const char* key, const std::array<double, 2>& v) { out_[key] = json::array({v[0], v[1]}); }
  void field(const char* key, const std::optional<std::array<double, 2>>& v) {
    if (v) field(key, *v);
    else out_[key] = "bulk";
  }
  void field(const char* key, const std::vector<double>& v, const Range&) { out_[key] = v; }
  void field(const char* key, const std::vector<int>& v) { out_[key] = v; }
  template <class F>
  void object(const char* key, F&& fill) {
    json inner = json::object();
    Writer w(inner);
    fill(w);
    out_[key] = std::move(inner);
  }
  template <class T, class F>
  void optional_object(const char* key, const std::optional<T>& v, F&& fill) {
    if (!v) return;
    json inner = json::object();
    Writer w(inner);
    fill(w, *v);
    out_[key] = std::move(inner);
  }

 private:
  json& out_;
};

// ---------------------------------------------------------------------------------------------
// Ranges on a built scene

class Checker {
 public:
  Checker(Diagnostics& d, std::string pointer) : d_(d), pointer_(std::move(pointer)) {}

  void field(const char* key, const double& v, const Range& range) {
    if (!std::isfinite(v)) d_.report(child(pointer_, key), "must be a finite number, got " + exact(v));
    else if (!range.contains(v))
      d_.report(child(pointer_, key), "must be " + range.text(false) + ", got " + exact(v));
  }
  void field(const char* key, const int& v, const Range& range) {
    if (!range.contains(v))
      d_.report(child(pointer_, key), "must be " + range.text(true) + ", got " + std::to_string(v));
  }
  void field(const char*, const std::uint64_t&) {}
  void field(const char*, const bool&) {}
  template <class E>
    requires std::is_enum_v<E>
  void field(const char* key, const E& v) {
    if (!name_of(v))
      d_.report(child(pointer_, key),
                "must be " + one_of<E>() + ", got the value " +
                    std::to_string(static_cast<long long>(static_cast<std::underlying_type_t<E>>(v))));
  }
  void field(const char*, const std::vector<std::string>&) {}  // see check_effects
  void field(const char* key, const std::string& v, LawName) {
    if (!engine::find_contact_law(v))
      d_.report(child(pointer_, key), "must be " + one_of_laws() + ", got the string \"" + v + "\"");
  }
  void field(const char* key, const engine::TapSchedule& t) {
    using Kind = engine::TapSchedule::Kind;
    const std::string p = child(pointer_, key);
    switch (t.kind) {
      case Kind::all:
      case Kind::last: return;
      case Kind::every:
        if (t.every < 1) d_.report(p, "\"every K\" needs K >= 1, got " + std::to_string(t.every));
        return;
      case Kind::list: {
        if (t.list.empty()) d_.report(p, "must list at least one tap (leave the observable out to compute it never)");
        for (std::size_t i = 0; i < t.list.size(); ++i) {
          const std::string e = child(p, i);
          if (d_.suppressed(e)) continue;
          if (t.list[i] < 0) {
            d_.report(e, "must be a tap number >= 0 (0 is the prepared pack), got " + std::to_string(t.list[i]));
            continue;
          }
          for (std::size_t k = 0; k < i; ++k)
            if (t.list[k] == t.list[i] && !d_.suppressed(child(p, k))) {
              d_.report(e, "duplicate of " + child(p, k));
              break;
            }
        }
        return;
      }
    }
    d_.report(p, "must be a list of taps, \"all\", \"every K\" or \"last\", got the value " +
                     std::to_string(static_cast<int>(t.kind)));
  }
  // [lo, hi] ranges of histograms and bins: finite, 0 <= lo < hi.
  void field(const char* key, const std::array<double, 2>& v) {
    const std::string p = child(pointer_, key);
    if (!std::isfinite(v[0]) || !std::isfinite(v[1]) || !(v[0] >= 0) || !(v[1] > v[0]))
      d_.report(p, "must be [lo, hi] with 0 <= lo < hi, got [" + exact(v[0]) + ", " + exact(v[1]) + "]");
  }
  // A slab [z_lo, z_hi] in cm: finite, z_lo < z_hi (any height).
  void field(const char* key, const std::optional<std::array<double, 2>>& v) {
    if (!v) return;
    const auto& s = *v;
    if (!std::isfinite(s[0]) || !std::isfinite(s[1]) || !(s[1] > s[0]))
      d_.report(child(pointer_, key),
                "must be \"bulk\" or [z_lo, z_hi] with z_lo < z_hi, got [" + exact(s[0]) + ", " + exact(s[1]) + "]");
  }
  void field(const char* key, const std::vector<double>& v, const Range& each) {
    const std::string p = child(pointer_, key);
    if (v.empty()) d_.report(p, "must list at least one value");
    for (std::size_t i = 0; i < v.size(); ++i) {
      const std::string e = child(p, i);
      if (d_.suppressed(e)) continue;
      if (!std::isfinite(v[i]) || !each.contains(v[i])) {
        d_.report(e, "must be " + each.text(false) + ", got " + exact(v[i]));
        continue;
      }
      for (std::size_t k = 0; k < i; ++k)
        if (v[k] == v[i]) {
          d_.report(e, "duplicate of " + child(p, k));
          break;
        }
    }
  }
  // Grain indices: >= 0 and distinct here; below grains.count in check_observe.
  void field(const char* key, const std::vector<int>& v) {
    const std::string p = child(pointer_, key);
    if (v.empty()) d_.report(p, "must list at least one grain");
    for (std::size_t i = 0; i < v.size(); ++i) {
      const std::string e = child(p, i);
      if (d_.suppressed(e)) continue;
      if (v[i] < 0) {
        d_.report(e, "must be a grain index >= 0, got " + std::to_string(v[i]));
        continue;
      }
      for (std::size_t k = 0; k < i; ++k)
        if (v[k] == v[i] && !d_.suppressed(child(p, k))) {
          d_.report(e, "duplicate of " + child(p, k));
          break;
        }
    }
  }
  void field(const char* key, const std::vector<Vec3>& v) {
    const std::string p = child(pointer_, key);
    CappedList bad(d_, p, "non-finite entries");
    for (std::size_t i = 0; i < v.size(); ++i)
      if (!std::isfinite(v[i].x) || !std::isfinite(v[i].y) || !std::isfinite(v[i].z))
        bad.add(child(p, i), "must be finite, got [" + exact(v[i].x) + ", " + exact(v[i].y) + ", " +
                                 exact(v[i].z) + "]");
    bad.finish();
  }
  template <class F>
  void object(const char* key, F&& fill) {
    Checker inner(d_, child(pointer_, key));
    fill(inner);
  }
  template <class T, class F>
  void optional_object(const char* key, const std::optional<T>& v, F&& fill) {
    if (!v) return;
    Checker inner(d_, child(pointer_, key));
    fill(inner, *v);
  }

 private:
  Diagnostics& d_;
  std::string pointer_;
};

// ---------------------------------------------------------------------------------------------
// Consistency

bool finite(const Vec3& p) { return std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z); }

// x and y are periodic and may be given unwrapped (the engine keeps mobile positions unwrapped so
// that displacements count from them); they must stay within kMaxPeriods box sides of the origin
// so that the image counts the engine keeps as 32-bit integers cannot overflow.
constexpr double kMaxPeriods = 1e6;
bool within_periods(const Vec3& p, double side) {
  return std::abs(p.x) < kMaxPeriods * side && std::abs(p.y) < kMaxPeriods * side;
}
std::string far_out_text(double side) {
  return "x and y may be unwrapped but must lie within 1e6 box sides of the origin (|x|, |y| < " +
         approx(kMaxPeriods * side) + " cm)";
}

std::string triple(const Vec3& p) { return "[" + exact(p.x) + ", " + exact(p.y) + ", " + exact(p.z) + "]"; }

void check_effects(const Scene& s, Diagnostics& d) {
  std::string known;
  for (const auto& e : engine::effect_registry())
    known += (known.empty() ? "\"" : ", \"") + std::string(e.name) + "\"";
  for (std::size_t i = 0; i < s.effects.size(); ++i) {
    const std::string p = child("/effects", i);
    const std::string& name = s.effects[i];
    const auto* info = engine::find_effect(name);
    auto first = std::find(s.effects.begin(), s.effects.begin() + static_cast<std::ptrdiff_t>(i), name);
    if (!info) {
      d.report(p, "unknown effect \"" + name + "\"; the effects are " + known);
    } else if (first != s.effects.begin() + static_cast<std::ptrdiff_t>(i)) {
      d.report(p, "duplicate of /effects/" + std::to_string(first - s.effects.begin()));
    } else if (info->requires_effect && !s.has_effect(info->requires_effect)) {
      d.report(p, "\"" + name + "\" requires the effect \"" + info->requires_effect +
                      "\", which is not in the list");
    }
  }
}

// Centres binned in cells at least `reach` wide, periodic in x and y (period `side`), open in z.
// Only occupied cells are stored (a hash map), so building and querying cost O(N) however large
// the box is: the grid behind the O(N) overlap check.
class OverlapGrid {
 public:
  OverlapGrid(std::span<const Vec3> centres, std::span<const std::size_t> members, double side, double reach)
      : side_(side), reach_(reach) {
    const double cells = std::floor(side / reach);
    n_xy_ = static_cast<std::int64_t>(std::clamp(cells, 1.0, double(1 << 20)));
    h_xy_ = side / static_cast<double>(n_xy_);
    std::vector<std::uint32_t> cell_of_member(members.size());
    std::vector<std::uint32_t> counts;
    for (std::size_t k = 0; k < members.size(); ++k) {
      auto [it, added] = ids_.try_emplace(cell_of(centres[members[k]]), static_cast<std::uint32_t>(counts.size()));
      if (added) counts.push_back(0);
      cell_of_member[k] = it->second;
      ++counts[it->second];
    }
    start_.assign(counts.size() + 1, 0);
    for (std::size_t c = 0; c < counts.size(); ++c) start_[c + 1] = start_[c] + counts[c];
    order_.resize(members.size());
    std::vector<std::uint32_t> fill(start_.begin(), start_.end() - 1);
    for (std::size_t k = 0; k < members.size(); ++k) order_[fill[cell_of_member[k]]++] = members[k];
  }

  // visit(i) for every member in the 27 cells around p (each cell once, also when the periodic
  // direction has fewer than three cells).
  template <class F>
  void for_each_near(const Vec3& p, F&& visit) const {
    const Cell c = cell_of(p);
    const std::int64_t lo = n_xy_ >= 3 ? -1 : 0, hi = n_xy_ >= 2 ? 1 : 0;
    for (std::int64_t dz = -1; dz <= 1; ++dz)
      for (std::int64_t dy = lo; dy <= hi; ++dy)
        for (std::int64_t dx = lo; dx <= hi; ++dx) {
          const Cell n{wrap(c.x + dx), wrap(c.y + dy), c.z + dz};
          auto it = ids_.find(n);
          if (it == ids_.end()) continue;
          for (auto k = start_[it->second]; k < start_[it->second + 1]; ++k) visit(order_[k]);
        }
  }

 private:
  struct Cell {
    std::int64_t x, y, z;
    bool operator==(const Cell&) const = default;
  };
  struct CellHash {
    std::size_t operator()(const Cell& c) const noexcept {
      std::uint64_t h = static_cast<std::uint64_t>(c.x) * 0x9E3779B97F4A7C15ull;
      h ^= static_cast<std::uint64_t>(c.y) * 0xC2B2AE3D27D4EB4Full + (h << 6) + (h >> 2);
      h ^= static_cast<std::uint64_t>(c.z) * 0x165667B19E3779F9ull + (h << 6) + (h >> 2);
      return static_cast<std::size_t>(h);
    }
  };

  std::int64_t wrap(std::int64_t i) const { return ((i % n_xy_) + n_xy_) % n_xy_; }
  std::int64_t index_xy(double x) const {
    const double w = x - side_ * std::floor(x / side_);
    return std::clamp<std::int64_t>(static_cast<std::int64_t>(w / h_xy_), 0, n_xy_ - 1);
  }
  Cell cell_of(const Vec3& p) const {
    constexpr double kFar = 0x1p60;  // heights beyond this share a cell: absurd scenes stay finite
    const double z = std::clamp(std::floor(p.z / reach_), -kFar, kFar);
    return {index_xy(p.x), index_xy(p.y), static_cast<std::int64_t>(z)};
  }

  double side_, reach_, h_xy_;
  std::int64_t n_xy_;
  std::unordered_map<Cell, std::uint32_t, CellHash> ids_;
  std::vector<std::uint32_t> start_;
  std::vector<std::size_t> order_;
};

double min_image(double delta, double side) { return delta - side * std::round(delta / side); }

// Pairs of centres closer than `contact` (minimum image in x and y). With `b` == nullptr the pairs
// are within `a` (i < j); otherwise between a[j] and b[i]. found(j, i, distance) is called in
// increasing j, then increasing i. Non-finite centres are skipped. Returns false when counting
// stopped at kMaxOverlapsCounted.
template <class F>
bool scan_overlaps(std::span<const Vec3> a, const std::vector<Vec3>* b, double side, double contact, F&& found) {
  std::span<const Vec3> grid_centres = b ? std::span<const Vec3>(*b) : a;
  std::vector<std::size_t> members;
  for (std::size_t i = 0; i < grid_centres.size(); ++i)
    if (finite(grid_centres[i])) members.push_back(i);
  const OverlapGrid grid(grid_centres, members, side, contact);
  std::size_t count = 0;
  std::vector<std::pair<std::size_t, double>> near;
  for (std::size_t j = 0; j < a.size(); ++j) {
    if (!finite(a[j])) continue;
    near.clear();
    grid.for_each_near(a[j], [&](std::size_t i) {
      if (!b && i >= j) return;
      const Vec3& q = grid_centres[i];
      const double dx = min_image(a[j].x - q.x, side), dy = min_image(a[j].y - q.y, side);
      const double dz = a[j].z - q.z;
      const double r2 = dx * dx + dy * dy + dz * dz;
      if (r2 < contact * contact) near.emplace_back(i, std::sqrt(r2));
    });
    std::sort(near.begin(), near.end());
    for (const auto& [i, r] : near) {
      found(j, i, r);
      if (++count >= kMaxOverlapsCounted) return false;
    }
  }
  return true;
}

void check_overlaps(std::span<const Vec3> a, const std::vector<Vec3>* b, const char* a_pointer,
                    const char* b_pointer, const char* what, double side, double diameter, Diagnostics& d) {
  CappedList list(d, a_pointer, "overlapping pairs");
  const bool complete = scan_overlaps(a, b, side, diameter * (1 - kOverlapTolerance),
                                      [&](std::size_t j, std::size_t i, double r) {
                                        list.add(child(a_pointer, j),
                                                 "overlaps " + std::string(what) + child(b_pointer, i) + " by " +
                                                     approx((diameter - r) / diameter) + " d (centre distance " +
                                                     approx(r) + " cm, d = " + exact(diameter) + " cm)");
                                      });
  list.finish(complete ? "" : "; counting stopped at " + std::to_string(kMaxOverlapsCounted));
}

void check_geometry(const Scene& s, Diagnostics& d) {
  const double dia = s.grains.diameter, side = s.box.side, height = s.box.max_height;

  if (d.usable({"/box/side", "/grains/diameter", "/integrator/skin"})) {
    const double min_side = 2 * (1 + s.integrator.skin) * dia;
    if (!(side >= min_side))
      d.report("/box/side", "must be at least 2 (1 + skin) d = " + approx(min_side) +
                                " cm, so that a grain meets at most one periodic image of another within the "
                                "neighbour range, got " + exact(side));
  }

  // What the engine allocates grows with the base measured in diameters: a rough floor has about
  // (L/d)^2 grains, built by scanning 100 (L/d)^2 points, and the cell grids of the engine and of
  // this validator have (L/d)^2 columns. The bound keeps every scene that fits a machine (the
  // paper's base is 10 d) and refuses here what would exhaust the memory in the preparation.
  constexpr double kMaxSideDiameters = 1000;
  if (d.usable({"/box/side", "/grains/diameter"}) && !(side <= kMaxSideDiameters * dia))
    d.report("/box/side", "must be at most 1000 d = " + approx(kMaxSideDiameters * dia) +
                              " cm: the engine's cell grid and a rough floor (about (L/d)^2 grains) grow with "
                              "the base squared, got " + exact(side));
  // Heights in diameters: a column of 10^7 grains (the most a scene has) on the narrowest base is
  // far below this; beyond it a grain's position keeps fewer than 10 significant digits of d.
  constexpr double kMaxHeightDiameters = 1e6;
  if (d.usable({"/box/max_height", "/grains/diameter"}) && !(height <= kMaxHeightDiameters * dia))
    d.report("/box/max_height", "must be at most 1e6 d = " + approx(kMaxHeightDiameters * dia) +
                                    " cm, got " + exact(height));
  // The positions after every tap are stored: N x 24 bytes a tap and realization.
  constexpr double kMaxStoredBytes = 1099511627776.0;  // 1 TiB
  if (d.usable({"/grains/count", "/protocol/taps", "/realizations"})) {
    const double records = s.protocol.type == engine::ProtocolType::tap ? s.protocol.taps + 1.0 : 1.0;
    const double bytes = 24.0 * s.grains.count * records * s.realizations;
    if (!(bytes <= kMaxStoredBytes))
      d.report("/protocol/taps", "the positions of " + std::to_string(s.grains.count) + " grains after each of " +
                                     approx(records) + " records of " + std::to_string(s.realizations) +
                                     " realization(s) take " + approx(bytes / 1073741824.0) +
                                     " GiB, more than a job may store (1 TiB): fewer taps, grains or realizations");
  }

  if (d.usable({"/grains/count", "/grains/diameter", "/box/side", "/box/max_height"})) {
    const double grains_volume = s.grains.count * std::numbers::pi / 6 * dia * dia * dia;
    const double room = 0.74 * side * side * (height - dia);
    if (!(grains_volume <= room))
      d.report("/grains/count", std::to_string(s.grains.count) + " grains of diameter " + exact(dia) +
                                    " cm fill " + approx(grains_volume) +
                                    " cm^3, more than the box holds at the densest packing: 0.74 L^2 "
                                    "(max_height - d) = " + approx(room) + " cm^3");
  }

  const bool box_ok = d.usable({"/box/side", "/grains/diameter"});
  const bool rough = s.floor.type == engine::FloorType::rough;

  // Floor grains.
  if (!s.floor.positions.empty()) {
    if (!rough && d.usable({"/floor/type"}))
      d.report("/floor/positions", "explicit floor grains need floor.type \"rough\", but it is \"" +
                                       std::string(name_of(s.floor.type).value_or("?")) + "\"");
    if (box_ok) {
      CappedList outside(d, "/floor/positions", "floor grains too far out");
      for (std::size_t i = 0; i < s.floor.positions.size(); ++i) {
        const Vec3& p = s.floor.positions[i];
        if (finite(p) && !within_periods(p, side))
          outside.add(child("/floor/positions", i), far_out_text(side) + ", got " + triple(p));
      }
      outside.finish();
      check_overlaps(s.floor.positions, nullptr, "/floor/positions", "/floor/positions", "", side, dia, d);
    }
  }

  if (!s.initial) return;
  const auto& initial = *s.initial;
  const auto& positions = initial.positions;
  if (initial.from) {
    // The positions and the floor come from the stored pack: checked against that job when the
    // service resolves it (server/jobs/stored_pack.hpp), not here.
    if (initial.from->job < 1 && d.usable({"/initial/from/job"}))
      d.report("/initial/from/job", "is required: the id of the job whose stored pack to start from");
    for (const auto& [list, pointer] : {std::pair{&initial.positions, "/initial/positions"},
                                        std::pair{&initial.velocities, "/initial/velocities"},
                                        std::pair{&initial.angular_velocities, "/initial/angular_velocities"}})
      if (!list->empty())
        d.report(pointer, "must not be given with initial.from (the pack comes from the stored job)");
    if (!s.floor.positions.empty())
      d.report("/floor/positions", "must not be given with initial.from (each realization keeps the floor of "
                                   "the stored job's realization)");
    return;
  }

  if (d.usable({"/grains/count", "/initial/positions"}) &&
      positions.size() != static_cast<std::size_t>(s.grains.count))
    d.report("/initial/positions", "has " + std::to_string(positions.size()) +
                                       " entries but grains.count is " + std::to_string(s.grains.count) +
                                       " (one centre per mobile grain)");
  auto same_length = [&](const std::vector<Vec3>& list, const char* pointer) {
    if (!list.empty() && list.size() != positions.size() && d.usable({pointer, "/initial/positions"}))
      d.report(pointer, "has " + std::to_string(list.size()) + " entries but initial.positions has " +
                            std::to_string(positions.size()) + " (give one per grain, or [] for all zero)");
  };
  same_length(initial.velocities, "/initial/velocities");
  same_length(initial.angular_velocities, "/initial/angular_velocities");

  if (!box_ok || !d.usable({"/box/max_height", "/floor/type"})) return;

  // Heights: below box.max_height and not under the floor. The engine stops a job at once when a
  // grain is below the lowest floor centre (rough floor) or below z = 0 (flat floor); a grain
  // resting on the flat floor sits at d/2, accepted within the overlap tolerance.
  double z_min = 0;
  std::string z_reason;
  switch (s.floor.type) {
    case engine::FloorType::rough: {
      z_min = 0.5 * dia;
      z_reason = "not below the plane of the floor grains' centres, z = d/2";
      bool first = true;
      for (const auto& f : s.floor.positions) {
        if (!std::isfinite(f.z)) continue;
        if (first || f.z < z_min) z_min = f.z;
        first = false;
        z_reason = "not below the lowest floor grain's centre";
      }
      break;
    }
    case engine::FloorType::flat:
      z_min = 0.5 * dia * (1 - kOverlapTolerance);
      z_reason = "at least d/2 (1 - 1e-3) above the flat floor at z = 0";
      break;
    case engine::FloorType::none: break;
  }
  const bool has_floor = s.floor.type != engine::FloorType::none;
  CappedList outside(d, "/initial/positions", "grains outside the box");
  for (std::size_t i = 0; i < positions.size(); ++i) {
    const Vec3& p = positions[i];
    if (!finite(p)) continue;  // reported by the range check
    std::string problem;
    if (!within_periods(p, side)) problem = far_out_text(side);
    const bool z_ok = (has_floor ? p.z >= z_min : p.z > 0) && p.z < height;
    if (!z_ok) {
      if (!problem.empty()) problem += "; ";
      if (has_floor)
        problem += "z must be in [" + exact(z_min) + ", " + exact(height) + ") cm (" + z_reason +
                   ", and below box.max_height)";
      else
        problem += "z must be in (0, " + exact(height) + ") cm (below box.max_height)";
    }
    if (!problem.empty()) outside.add(child("/initial/positions", i), problem + ", got " + triple(p));
  }
  outside.finish();

  check_overlaps(positions, nullptr, "/initial/positions", "/initial/positions", "", side, dia, d);
  if (rough && !s.floor.positions.empty())
    check_overlaps(positions, &s.floor.positions, "/initial/positions", "/floor/positions", "floor grain ",
                   side, dia, d);
}

void check_protocol(const Scene& s, Diagnostics& d) {
  const auto& p = s.protocol;
  if (p.type == engine::ProtocolType::tap) {
    // The rest bounds are in units of m g d, sqrt(g d) and m g: with g = 0 no tap ever settles.
    if (d.usable({"/protocol/type", "/gravity/acceleration"}) && !(s.gravity.acceleration > 0))
      d.report("/gravity/acceleration", "must be > 0 for the tap protocol (the rest bounds are in units of "
                                        "m g d, sqrt(g d) and m g), got " + exact(s.gravity.acceleration));
    // Without an initial state the pack is poured under gravity.
    if (!s.initial && d.usable({"/protocol/type", "/effects", "/initial"}) && !s.has_effect("gravity"))
      d.report("/effects", "must contain \"gravity\" for the tap protocol without an initial state: the pack is "
                           "prepared by pouring it under gravity");
    // A sediment settles through the fluid: without drag it would be a dry pour by another name.
    if (!s.initial && p.preparation == engine::Preparation::sediment &&
        d.usable({"/protocol/preparation", "/effects", "/initial"}) && !s.has_effect("fluid_drag"))
      d.report("/protocol/preparation", "\"sediment\" settles the column through the fluid: the effects must "
                                        "contain \"fluid_drag\" (or use \"dry_pour\")");
  }
  if (p.type == engine::ProtocolType::run && d.usable({"/protocol/type", "/protocol/duration"}) &&
      !(p.duration > 0))
    d.report("/protocol/duration", "must be > 0 when protocol.type is \"run\", got " + exact(p.duration));
  if (d.usable({"/protocol/min_settle_time", "/protocol/max_settle_time"}) &&
      !(p.max_settle_time > p.min_settle_time))
    d.report("/protocol/max_settle_time", "must be > protocol.min_settle_time = " + exact(p.min_settle_time) +
                                              " s, got " + exact(p.max_settle_time));
  // Rattlers excused from the speed bound: only the jammed criterion has rattlers, and a bound
  // at or under rest_speed would excuse nothing.
  if (p.rest_rattler_speed > 0 &&
      d.usable({"/protocol/rest_rattler_speed", "/protocol/rest_criterion", "/protocol/rest_speed"})) {
    if (p.rest_criterion != engine::RestCriterion::jammed)
      d.report("/protocol/rest_rattler_speed",
               "applies to the rest criterion \"jammed\" only (set it to 0 or leave it out), got " +
                   exact(p.rest_rattler_speed));
    else if (!(p.rest_rattler_speed > p.rest_speed))
      d.report("/protocol/rest_rattler_speed", "must be 0 (off) or > protocol.rest_speed = " +
                                                   exact(p.rest_speed) + ", got " +
                                                   exact(p.rest_rattler_speed));
  }
  // A sleeping grain is held still with its force up to sleep_force + wake_force: under the
  // strict bounds it must be at rest by them, or the tap could never end.
  if (p.sleep_speed > 0 && p.rest_criterion != engine::RestCriterion::energy) {
    if (d.usable({"/protocol/sleep_speed", "/protocol/rest_speed", "/protocol/rest_criterion"}) &&
        !(p.sleep_speed < p.rest_speed))
      d.report("/protocol/sleep_speed", "must be < protocol.rest_speed = " + exact(p.rest_speed) +
                                            " (a sleeping grain must be at rest by the speed bound), got " +
                                            exact(p.sleep_speed));
    if (d.usable({"/protocol/sleep_force", "/protocol/wake_force", "/protocol/rest_force",
                  "/protocol/rest_criterion"}) &&
        !(p.sleep_force + p.wake_force < p.rest_force))
      d.report("/protocol/sleep_force", "sleep_force + wake_force must be < protocol.rest_force = " +
                                            exact(p.rest_force) + " (a sleeping grain's force stays below their "
                                            "sum, and must pass the force bound), got " + exact(p.sleep_force) +
                                            " + " + exact(p.wake_force));
  }
}

// The observables against the rest of the scene: taps within the protocol, distances within half
// the box (the nearest periodic image), grains that exist.
void check_observe(const Scene& s, Diagnostics& d) {
  const auto& o = s.observe;
  if (o.empty()) return;
  if (s.protocol.type != engine::ProtocolType::tap && d.usable({"/protocol/type"}))
    d.report("/observe", "observables are measured at rest after each tap: they need protocol.type \"tap\"");
  const int last = s.protocol.taps;
  const bool taps_ok = d.usable({"/protocol/taps"});
  // needs_previous: the observable is made of displacements from the previous tap.
  auto check_taps = [&](const engine::TapSchedule& t, const std::string& p, bool needs_previous) {
    if (!taps_ok || !d.usable({p})) return;
    using Kind = engine::TapSchedule::Kind;
    if (t.kind == Kind::every && t.every > last)
      d.report(p, "\"every K\" needs K <= protocol.taps = " + std::to_string(last) + ", got K = " +
                      std::to_string(t.every));
    if (t.kind != Kind::list) return;
    for (std::size_t i = 0; i < t.list.size(); ++i) {
      const std::string e = child(p, i);
      if (!d.usable({e})) continue;
      if (t.list[i] > last)
        d.report(e, "tap " + std::to_string(t.list[i]) + " is beyond protocol.taps = " + std::to_string(last));
      else if (needs_previous && t.list[i] == 0)
        d.report(e, "tap 0 (the prepared pack) has no previous tap to take displacements from");
    }
  };
  const bool box_ok = d.usable({"/box/side", "/grains/diameter"});
  const double half_box = s.box.side / (2 * s.grains.diameter);  // [d]
  auto within_half_box = [&](double value, const std::string& p, const char* what) {
    if (box_ok && d.usable({p}) && !(value <= half_box))
      d.report(p, std::string("must be <= box.side / (2 d) = ") + approx(half_box) + " (" + what +
                      " at the nearest periodic image only), got " + exact(value));
  };
  if (o.voronoi) check_taps(o.voronoi->taps, "/observe/voronoi/taps", false);
  if (o.gr) {
    check_taps(o.gr->taps, "/observe/gr/taps", false);
    within_half_box(o.gr->r_max, "/observe/gr/r_max", "g(r) counts pairs");
  }
  if (o.forces) check_taps(o.forces->taps, "/observe/forces/taps", false);
  if (o.displacements) check_taps(o.displacements->taps, "/observe/displacements/taps", true);
  if (o.heterogeneity) {
    check_taps(o.heterogeneity->taps, "/observe/heterogeneity/taps", true);
    within_half_box(o.heterogeneity->cutoff, "/observe/heterogeneity/cutoff", "close pairs are counted");
  }
  if (o.correlations) check_taps(o.correlations->taps, "/observe/correlations/taps", true);
  if (o.msd && taps_ok && d.usable({"/observe/msd/waiting_taps"}) && !(o.msd->waiting_taps < last))
    d.report("/observe/msd/waiting_taps", "must be < protocol.taps = " + std::to_string(last) +
                                              " (at least one tap after the waiting time), got " +
                                              std::to_string(o.msd->waiting_taps));
  if (o.trajectories && d.usable({"/grains/count"})) {
    const auto& g = o.trajectories->grains;
    for (std::size_t i = 0; i < g.size(); ++i) {
      const std::string e = child("/observe/trajectories/grains", i);
      if (d.usable({e}) && g[i] >= s.grains.count)
        d.report(e, "grain " + std::to_string(g[i]) + " does not exist: grains.count is " +
                        std::to_string(s.grains.count) + " (indices 0 to count - 1)");
    }
  }
}

// The scales the engine derives from the inputs. Each input can be in range while their
// combination is not a number the engine can step with: a mass of 1e-300 g under the default k_n
// gives a collision time that is not finite, a diameter of 1e-300 cm an inertia that is 0 (the
// job was queued, then stopped at its first steps with a non-finite state). And a step count per
// tap beyond kMaxStepsPerPhase is a job that would never finish a tap.
void check_dynamics(const Scene& s, Diagnostics& d) {
  if (!d.usable({"/grains/mass", "/grains/diameter", "/contact/law", "/contact/normal_stiffness", "/contact/restitution",
                 "/contact/tangential_ratio", "/contact/tangential_damping", "/integrator/dt_fraction"}))
    return;
  const engine::Model m = engine::derive_model(s);
  const auto usable = [](double v) { return std::isnormal(v) && v > 0; };
  if (!(m.impact_speed > 0)) {  // an infinite one is the collision time's to report
    d.report("/contact/law", "the \"" + s.contact.law + "\" law states e and t_c at an impact speed of " +
                                 approx(m.impact_speed) + " cm/s here, not a positive number it can derive the damping "
                                 "and dt from (docs/SCENE.md, contact.law)");
    return;
  }
  if (!usable(m.collision_time) || !usable(m.dt)) {
    d.report("/contact/normal_stiffness",
             "k_n = " + exact(m.kn) + " dyn/cm with m = " + exact(m.mass) + " g gives a collision time t_c = " +
                 approx(m.collision_time) + " s and dt = " + approx(m.dt) +
                 " s: not a positive normal number the engine can step with (check the units of k_n and m)");
    return;
  }
  // A step must not move a grain more than half the skin: the neighbour list is checked once a
  // step, and a pair that closed more than the skin within one step is a contact it never lists.
  if (d.usable({"/integrator/skin"})) {
    const double margin = 0.5 * m.skin;
    const double fall = 0.5 * m.g * m.dt * m.dt;
    if (!(fall <= margin))
      d.report("/integrator/dt_fraction",
               "dt = " + approx(m.dt) + " s: a grain falling from rest moves g dt^2 / 2 = " + approx(fall) +
                   " cm in one step, more than half the skin (" + approx(margin) +
                   " cm), so contacts would be missed (are k_n and m on the grains' scale?)");
    const double drift = std::abs(s.protocol.fluid_velocity) * m.dt;
    if (s.has_effect("fluid_drag") && d.usable({"/protocol/fluid_velocity"}) && !(drift <= margin))
      d.report("/protocol/fluid_velocity", "|V| dt = " + approx(drift) + " cm: a grain carried at the fluid's "
                                           "velocity moves more than half the skin (" + approx(margin) +
                                           " cm) in one step of dt = " + approx(m.dt) + " s, so contacts would be missed");
  }
  // The pulse lasts round(pulse_duration / dt) steps: one that rounds to none would vanish.
  if (s.protocol.type == engine::ProtocolType::tap && d.usable({"/protocol/pulse_duration"}) &&
      s.protocol.pulse_duration > 0 && !(s.protocol.pulse_duration >= 0.5 * m.dt))
    d.report("/protocol/pulse_duration", "the pulse, " + exact(s.protocol.pulse_duration) +
                                             " s, is shorter than half a step of dt = " + approx(m.dt) +
                                             " s: it would last 0 steps (give 0 for taps without a pulse)");
  if (!usable(m.inertia))
    d.report("/grains/diameter", "the moment of inertia m d^2 / 10 = " + approx(m.inertia) + " g cm^2 (m = " +
                                     exact(m.mass) + " g, d = " + exact(m.diameter) +
                                     " cm) is not a positive normal number");
  if (!std::isfinite(m.gamma_n) || !std::isfinite(m.kn * m.diameter) || !std::isfinite(m.mass * m.g_unit))
    d.report("/grains/mass", "the contact and weight forces of these grains (k_n d = " + approx(m.kn * m.diameter) +
                                 " dyn, m g = " + approx(m.mass * m.g_unit) + " dyn) are not finite");
  constexpr double kMaxStepsPerPhase = 1e11;
  const auto steps_within = [&](double duration, const char* pointer, const char* what) {
    if (d.usable({pointer}) && !(duration / m.dt <= kMaxStepsPerPhase))
      d.report(pointer, std::string(what) + " " + exact(duration) + " s is " + approx(duration / m.dt) +
                            " steps of dt = " + approx(m.dt) + " s, more than " + approx(kMaxStepsPerPhase) +
                            " (a job that would not finish)");
  };
  if (s.protocol.type == engine::ProtocolType::tap) {
    steps_within(s.protocol.pulse_duration, "/protocol/pulse_duration", "the pulse");
    steps_within(s.protocol.max_settle_time, "/protocol/max_settle_time", "the settling cap");
  } else {
    steps_within(s.protocol.duration, "/protocol/duration", "the run");
  }
}

void check_scene(const Scene& s, Diagnostics& d) {
  Checker checker(d, "");
  visit_scene(checker, s);
  check_effects(s, d);
  check_protocol(s, d);
  check_geometry(s, d);
  check_dynamics(s, d);
  check_observe(s, d);
}

Scene build_scene(const json& j, Diagnostics& d) {
  if (!j.is_object()) {
    d.fail("", "a scene must be a JSON object, got " + describe(j));
    throw SceneErrors(d.take());
  }
  Scene s;
  Reader reader(j, "", d);
  visit_scene(reader, s);
  reader.finish();
  check_scene(s, d);
  if (!d.empty()) throw SceneErrors(d.take());
  return s;
}

// nlohmann::json keeps the last of two equal keys without a word; in a scene that is almost
// certainly a mistake, so the parse callback tracks the path and reports it.
class DuplicateKeys {
 public:
  explicit DuplicateKeys(Diagnostics& d) : d_(d) {}

  void on(json::parse_event_t event, const json& parsed) {
    switch (event) {
      case json::parse_event_t::object_start: frames_.emplace_back(true); break;
      case json::parse_event_t::array_start: frames_.emplace_back(false); break;
      case json::parse_event_t::key: {
        Frame& top = frames_.back();
        top.key = parsed.get<std::string>();
        if (!top.keys.insert(top.key).second)
          d_.note(pointer(), "duplicate key (a JSON parser keeps only one of the values)");
        break;
      }
      case json::parse_event_t::value: next_element(); break;
      case json::parse_event_t::object_end:
      case json::parse_event_t::array_end:
        frames_.pop_back();
        next_element();
        break;
    }
  }

 private:
  struct Frame {
    explicit Frame(bool is_object) : object(is_object) {}
    bool object;
    std::string key;          // object: the key being read
    std::size_t index = 0;    // array: the element being read
    std::unordered_set<std::string> keys;
  };
  void next_element() {
    if (!frames_.empty() && !frames_.back().object) ++frames_.back().index;
  }
  std::string pointer() const {
    std::string p;
    for (const auto& f : frames_) p = f.object ? child(p, f.key) : child(p, f.index);
    return p;
  }

  Diagnostics& d_;
  std::vector<Frame> frames_;
};

// "[json.exception.parse_error.101] parse error at ..." -> "parse error at ...".
std::string without_exception_id(std::string_view what) {
  if (!what.empty() && what.front() == '[') {
    auto close = what.find("] ");
    if (close != std::string_view::npos) what.remove_prefix(close + 2);
  }
  return std::string(what);
}

// nlohmann reports an overflowing number ("number overflow parsing '1e999'") without a position:
// find the quoted token in the text.
std::string with_position(std::string message, std::string_view text) {
  const auto open = message.find('\'');
  const auto close = message.rfind('\'');
  if (open == std::string::npos || close <= open + 1) return message;
  const auto at = text.find(std::string_view(message).substr(open + 1, close - open - 1));
  if (at == std::string_view::npos) return message;
  std::size_t line = 1, column = 1;
  for (std::size_t k = 0; k < at; ++k) {
    if (text[k] == '\n') {
      ++line;
      column = 1;
    } else {
      ++column;
    }
  }
  return message + " at line " + std::to_string(line) + ", column " + std::to_string(column);
}

std::string joined(const std::vector<FieldError>& errors) {
  std::string s;
  for (const auto& e : errors) {
    if (!s.empty()) s += "; ";
    s += e.pointer.empty() ? e.message : e.pointer + ": " + e.message;
  }
  return s;
}

}  // namespace

SceneErrors::SceneErrors(std::vector<FieldError> list)
    : std::runtime_error(joined(list)), errors(std::move(list)) {}

Scene parse_scene(std::string_view json_text) {
  Diagnostics d;
  json j;
  try {
    DuplicateKeys duplicates(d);
    j = json::parse(json_text.begin(), json_text.end(),
                    [&](int, json::parse_event_t event, json& parsed) {
                      duplicates.on(event, parsed);
                      return true;
                    });
  } catch (const json::parse_error& e) {
    throw SceneErrors({{"", without_exception_id(e.what())}});
  } catch (const json::exception& e) {  // out_of_range.406: a number too large for a double
    throw SceneErrors({{"", with_position(without_exception_id(e.what()), json_text)}});
  }
  return build_scene(j, d);
}

Scene scene_from_json(const json& j) {
  Diagnostics d;
  return build_scene(j, d);
}

json scene_to_json(const Scene& s) {
  json out = json::object();
  Writer writer(out);
  visit_scene(writer, s);
  return out;
}

std::vector<FieldError> validate_scene(const Scene& s) {
  Diagnostics d;
  check_scene(s, d);
  return d.take();
}

std::string_view scene_schema_path() { return TAPLAB_SCENE_SCHEMA_PATH; }

}  // namespace taplab::api
