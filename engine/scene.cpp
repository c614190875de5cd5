#include "engine/scene.hpp"

#include <algorithm>

namespace taplab::engine {

bool Scene::has_effect(const std::string& name) const {
  return std::find(effects.begin(), effects.end(), name) != effects.end();
}

}  // namespace taplab::engine
