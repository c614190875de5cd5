// The contact-law registry: one row per law, keyed by the name a scene gives in contact.law.
// Everything that depends on the law (the pair kernel, the flat floor, energies, the observables'
// forces, the derived damping, collision time and dt) reaches it through this list, so a new law
// is its header and a row here.
#pragma once

#include <array>
#include <cstddef>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>

#include "engine/contact/hertz.hpp"
#include "engine/contact/linear.hpp"

namespace taplab::engine {

template <class... Law>
struct LawList {
  static constexpr std::size_t size = sizeof...(Law);
  static constexpr std::array<std::string_view, size> names{Law::kName...};
};

using ContactLaws = LawList<Linear, Hertz>;

namespace detail {
template <class F, class... Law>
void visit_law(std::size_t index, F& f, LawList<Law...>) {
  std::size_t k = 0;
  const bool found = ((k++ == index ? (f.template operator()<Law>(), true) : false) || ...);
  if (!found) throw std::invalid_argument("no contact law has index " + std::to_string(index));
}
template <class L, class... Law>
constexpr std::size_t index_in(LawList<Law...>) {
  std::size_t k = 0, at = sizeof...(Law);
  ((std::is_same_v<L, Law> ? (at = k, ++k) : ++k), ...);
  return at;
}
}  // namespace detail

// Calls f.template operator()<Law>() for the law at `index` (a template lambda:
// []<class Law>() { ... }); throws std::invalid_argument for an index outside the registry.
template <class F>
void with_contact_law(std::size_t index, F&& f) {
  detail::visit_law(index, f, ContactLaws{});
}

// The registry index of Law.
template <class Law>
constexpr std::size_t contact_law_index() {
  constexpr std::size_t at = detail::index_in<Law>(ContactLaws{});
  static_assert(at < ContactLaws::size, "a law missing from the registry");
  return at;
}

// The index of a law in the registry (what Model::law holds), by its name in a scene.
inline std::optional<std::size_t> find_contact_law(std::string_view name) {
  for (std::size_t k = 0; k < ContactLaws::size; ++k)
    if (ContactLaws::names[k] == name) return k;
  return std::nullopt;
}

// A scene's law with its stiffnesses, for the code outside the pair loop (energies, the
// observables' contact forces): dispatches on the law at every call.
struct ElasticLaw {
  std::size_t law = 0;   // registry index
  double kn = 0, kt = 0;  // [dyn/cm]
  double diameter = 0;    // d [cm]
  // The elastic normal force at `overlap` [dyn] (what a contact at rest carries).
  double normal_force(double overlap) const {
    double f = 0;
    with_contact_law(law, [&]<class Law>() { f = Law::normal_force(kn, diameter, overlap); });
    return f;
  }
  // The elastic energy of the normal spring and of a tangential spring |s|^2 = shear2 [erg].
  double normal_energy(double overlap) const {
    double e = 0;
    with_contact_law(law, [&]<class Law>() { e = Law::normal_energy(kn, diameter, overlap); });
    return e;
  }
  double tangential_energy(double overlap, double shear2) const {
    double e = 0;
    with_contact_law(law, [&]<class Law>() { e = Law::tangential_energy(kt, diameter, overlap, shear2); });
    return e;
  }
};

}  // namespace taplab::engine
