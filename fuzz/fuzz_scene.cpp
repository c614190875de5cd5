// The scene parser and validator (api/scene_json.hpp) and the sweep parser (api/sweep.hpp) on any
// text. A clean refusal: SceneErrors from parse_scene, SweepErrors from parse_sweep (a text that
// nlohmann::json does not parse never reaches parse_sweep: the routes parse the body first). A
// finding: a crash, a sanitizer report, any other exception, or an accepted scene that breaks the
// documented invariants (validate_scene finds nothing; scene_to_json reads back to the same
// scene).
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "api/scene_json.hpp"
#include "api/sweep.hpp"
#include "fuzz/finding.hpp"

using namespace taplab;
using nlohmann::json;

namespace {

void check_scene(const engine::Scene& s, const char* entry) {
  if (const auto errors = api::validate_scene(s); !errors.empty())
    fuzz::finding(std::string(entry) + " accepted a scene validate_scene refuses: " +
                  errors.front().pointer + ": " + errors.front().message);
  const json written = api::scene_to_json(s);
  engine::Scene again;
  try {
    again = api::parse_scene(written.dump());
  } catch (const std::exception& e) {
    fuzz::finding(std::string("scene_to_json of a scene ") + entry + " accepted does not parse: " +
                  e.what() + "\n" + written.dump());
  }
  if (api::scene_to_json(again) != written)
    fuzz::finding("parse_scene(scene_to_json(s).dump()) != s:\n" + written.dump() + "\n" +
                  api::scene_to_json(again).dump());
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);

  try {
    check_scene(api::parse_scene(text), "parse_scene");
  } catch (const api::SceneErrors&) {
  } catch (const std::exception& e) {
    fuzz::unexpected("parse_scene", e);
  }

  json body;
  try {
    body = json::parse(text);
  } catch (const json::exception&) {  // not JSON (parse_error), or a number beyond a double (out_of_range)
    return 0;
  }
  try {
    check_scene(api::scene_from_json(body), "scene_from_json");
  } catch (const api::SceneErrors&) {
  } catch (const std::exception& e) {
    fuzz::unexpected("scene_from_json", e);
  }
  try {
    const api::Sweep sweep = api::parse_sweep(body);
    if (sweep.children.empty() || sweep.children.size() > api::kMaxSweepChildren)
      fuzz::finding("parse_sweep accepted " + std::to_string(sweep.children.size()) + " children");
    for (const auto& child : sweep.children) check_scene(child.scene, "parse_sweep");
  } catch (const api::SweepErrors&) {
  } catch (const std::exception& e) {
    fuzz::unexpected("parse_sweep", e);
  }
  return 0;
}
