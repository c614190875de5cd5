// The wire format of a scene: JSON (CGS units, field names as in docs/SCENE.md and
// api/scene.schema.json) <-> engine::Scene, and the validation of a scene before any step runs.
// Every problem is reported with the JSON pointer of the field it concerns, all at once.
#pragma once

#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/scene.hpp"

namespace taplab::api {

struct FieldError {
  std::string pointer;  // RFC 6901 JSON pointer of the offending field, e.g. "/contact/restitution";
                        // "" for the document as a whole
  std::string message;  // e.g. "must be in (0, 1], got 1.5"
};

// Thrown by parse_scene / scene_from_json. what() lists every error as "pointer: message".
struct SceneErrors : std::runtime_error {
  std::vector<FieldError> errors;
  explicit SceneErrors(std::vector<FieldError> errors);
};

// Parses the text, validates everything and returns the resolved scene (omitted fields keep the
// defaults of engine/scene.hpp). Throws SceneErrors listing every problem found. Malformed JSON
// gives one error with pointer "" and the parser's message (with its position). Duplicate keys,
// which a JSON parser would silently resolve to the last one, are errors too.
engine::Scene parse_scene(std::string_view json_text);

// The same from an already parsed document.
engine::Scene scene_from_json(const nlohmann::json& j);

// The fully resolved scene, every field present. "initial" is present only when the scene has
// one (its absence means "prepare the pack"). parse_scene(scene_to_json(s).dump()) == s exactly.
nlohmann::json scene_to_json(const engine::Scene& s);

// Range and consistency checks on an already built scene (parse_scene runs them; code that builds
// scenes directly calls this). Empty = valid. Lists of per-grain errors are capped at 20 entries
// of each kind plus one summary error.
std::vector<FieldError> validate_scene(const engine::Scene& s);

// Absolute path of api/scene.schema.json in the source tree (a build-time constant).
std::string_view scene_schema_path();

}  // namespace taplab::api
