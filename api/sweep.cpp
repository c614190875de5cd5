#include "api/sweep.hpp"

#include <set>
#include <tuple>
#include <utility>

namespace taplab::api {

using nlohmann::json;

namespace {

// "/axes/<pointer>" with the pointer escaped as a key (RFC 6901: ~ -> ~0, / -> ~1).
std::string axis_field(const std::string& pointer) {
  std::string key;
  for (const char c : pointer) {
    if (c == '~') key += "~0";
    else if (c == '/') key += "~1";
    else key += c;
  }
  return "/axes/" + key;
}

bool under(const std::string& field, const std::string& pointer) {
  return field == pointer || field.rfind(pointer + "/", 0) == 0 || pointer.rfind(field + "/", 0) == 0 ||
         (field.empty() && !pointer.empty());
}

std::string what_of(const std::vector<SweepError>& errors) {
  std::string s = "invalid sweep";
  for (const auto& e : errors) {
    s += "; ";
    if (e.child) s += "child " + std::to_string(*e.child) + " ";
    s += e.field + ": " + e.message;
  }
  return s;
}

}  // namespace

SweepErrors::SweepErrors(std::vector<SweepError> e, std::size_t unlisted_count)
    : std::runtime_error(what_of(e)), errors(std::move(e)), unlisted(unlisted_count) {}

SweepError child_error(const Sweep& sweep, std::size_t child, const FieldError& error) {
  SweepError e{error.pointer, error.message, std::nullopt, child, sweep.children.at(child).point};
  for (const auto& axis : sweep.axes)
    if (under(error.pointer, axis.pointer)) {
      e.axis = axis.pointer;
      break;
    }
  return e;
}

SweepErrors sweep_errors(std::vector<SweepError> errors) {
  std::vector<SweepError> kept;
  std::set<std::pair<std::string, std::string>> shared;  // unattributed (field, message) seen
  std::size_t unlisted = 0;
  for (auto& e : errors) {
    if (!e.axis && e.child && !shared.insert({e.field, e.message}).second) continue;
    if (kept.size() < kMaxSweepErrors) kept.push_back(std::move(e));
    else ++unlisted;
  }
  return SweepErrors(std::move(kept), unlisted);
}

Sweep parse_sweep(const json& body) {
  std::vector<SweepError> errors;
  auto fail = [&](std::string field, std::string message) {
    errors.push_back({std::move(field), std::move(message), std::nullopt, std::nullopt, nullptr});
  };
  if (!body.is_object()) throw SweepErrors({{"", "must be an object {\"scene\": {...}, \"axes\": {...}}",
                                             std::nullopt, std::nullopt, nullptr}});
  for (auto it = body.begin(); it != body.end(); ++it)
    if (it.key() != "scene" && it.key() != "axes") fail("/" + it.key(), "unknown field (a sweep has scene and axes)");
  Sweep sweep;
  const auto scene_it = body.find("scene");
  if (scene_it == body.end()) fail("/scene", "is required: the base scene every child starts from");
  else if (!scene_it->is_object()) fail("/scene", "must be an object (a scene), got " + std::string(scene_it->type_name()));
  else sweep.base = *scene_it;
  const auto axes_it = body.find("axes");
  if (axes_it == body.end()) fail("/axes", "is required: {\"pointer\": [values, ...], ...}");
  else if (!axes_it->is_object()) fail("/axes", "must be an object {\"pointer\": [values, ...]}, got " +
                                                    std::string(axes_it->type_name()));
  else if (axes_it->empty()) fail("/axes", "must name at least one scene field");
  else {
    double points = 1;
    for (auto it = axes_it->begin(); it != axes_it->end(); ++it) {
      const std::string& pointer = it.key();
      const std::string field = axis_field(pointer);
      bool ok = true;
      if (pointer.empty() || pointer.front() != '/') {
        fail(field, "must be a JSON pointer into the scene, starting with '/' (e.g. \"/protocol/fluid_velocity\")");
        ok = false;
      } else {
        try {
          const json::json_pointer p(pointer);
          (void)p;
        } catch (const json::exception& e) {
          fail(field, std::string("is not a valid JSON pointer: ") + e.what());
          ok = false;
        }
      }
      if (!it->is_array() || it->empty()) {
        fail(field, "must be a non-empty array of values");
        ok = false;
      } else {
        for (std::size_t a = 0; a < it->size(); ++a)
          for (std::size_t b = 0; b < a; ++b)
            if ((*it)[a] == (*it)[b]) {
              fail(field + "/" + std::to_string(a), "repeats value " + std::to_string(b) + " (" + (*it)[a].dump() + ")");
              ok = false;
            }
        points *= static_cast<double>(it->size());
      }
      for (const auto& other : sweep.axes)
        if (ok && (pointer.rfind(other.pointer + "/", 0) == 0 || other.pointer.rfind(pointer + "/", 0) == 0)) {
          fail(field, "overlaps axis " + other.pointer + " (one sets a field inside the other)");
          ok = false;
        }
      if (ok) sweep.axes.push_back({pointer, std::vector<json>(it->begin(), it->end())});
    }
    if (points > static_cast<double>(kMaxSweepChildren))
      fail("/axes", "expand into " + std::to_string(static_cast<long long>(points)) + " children; at most " +
                        std::to_string(kMaxSweepChildren) + " in one sweep");
  }
  if (!errors.empty()) throw SweepErrors(std::move(errors));

  // The product, the first axis slowest.
  std::size_t total = 1;
  for (const auto& a : sweep.axes) total *= a.values.size();
  std::vector<SweepError> child_errors;
  for (std::size_t k = 0; k < total; ++k) {
    SweepChild child;
    child.point = json::object();
    child.given = sweep.base;
    std::size_t rest = k, stride = total;
    bool set = true;
    for (const auto& a : sweep.axes) {
      stride /= a.values.size();
      const json& value = a.values[rest / stride];
      rest %= stride;
      child.point[a.pointer] = value;
      try {
        child.given[json::json_pointer(a.pointer)] = value;
      } catch (const json::exception& e) {
        child_errors.push_back({a.pointer, std::string("cannot be set in the base scene: ") + e.what(), a.pointer, k,
                                child.point});
        set = false;
      }
    }
    sweep.children.push_back(std::move(child));
    if (!set) continue;
    try {
      sweep.children.back().scene = scene_from_json(sweep.children.back().given);
    } catch (const SceneErrors& e) {
      for (const auto& fe : e.errors) child_errors.push_back(child_error(sweep, k, fe));
    }
  }
  if (!child_errors.empty()) throw sweep_errors(std::move(child_errors));
  return sweep;
}

}  // namespace taplab::api
