#include "engine/scene.hpp"

#include <algorithm>

namespace taplab::engine {

bool Scene::has_effect(const std::string& name) const {
  return std::find(effects.begin(), effects.end(), name) != effects.end();
}

bool TapSchedule::includes(int tap, int last) const {
  if (tap < 0 || tap > last) return false;
  switch (kind) {
    case Kind::all: return true;
    case Kind::last: return tap == last;
    case Kind::every: return every >= 1 && tap % every == 0;
    case Kind::list: return std::find(list.begin(), list.end(), tap) != list.end();
  }
  return false;
}

}  // namespace taplab::engine
