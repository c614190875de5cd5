#include "server/jobs/stored_pack.hpp"

#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "api/scene_json.hpp"

namespace taplab::server {

namespace {

std::string number_text(double x) {
  std::string s = std::to_string(x);
  while (s.size() > 1 && s.back() == '0') s.pop_back();
  if (!s.empty() && s.back() == '.') s.pop_back();
  return s;
}

}  // namespace

void check_stored_pack(const engine::Scene& scene, const store::JobStore& st) {
  if (!scene.initial || !scene.initial->from) return;
  const engine::StoredPack& from = *scene.initial->from;
  const std::string name = "job " + std::to_string(from.job);
  std::vector<api::FieldError> errors;
  auto fail = [&](std::string pointer, std::string message) {
    errors.push_back({std::move(pointer), std::move(message)});
  };
  const std::optional<store::JobRow> job = st.job(from.job);
  if (!job) throw api::SceneErrors({{"/initial/from/job", "no " + name + " in this store"}});
  engine::Scene source;
  try {
    source = api::parse_scene(job->scene_resolved);
  } catch (const api::SceneErrors& e) {
    throw api::SceneErrors({{"/initial/from/job", name + "'s scene is not valid for this build: " + e.what()}});
  }
  if (source.protocol.type != engine::ProtocolType::tap)
    throw api::SceneErrors({{"/initial/from/job", name + " ran the \"run\" protocol: its stored states are not "
                                                  "packs at rest (start from a tap job)"}});
  if (source.grains.count != scene.grains.count)
    fail("/grains/count", "is " + std::to_string(scene.grains.count) + ", but " + name + "'s packs have " +
                              std::to_string(source.grains.count) + " grains");
  if (source.grains.diameter != scene.grains.diameter)
    fail("/grains/diameter", "is " + number_text(scene.grains.diameter) + " cm, but " + name + "'s grains have " +
                                 number_text(source.grains.diameter) + " cm");
  if (source.box.side != scene.box.side)
    fail("/box/side", "is " + number_text(scene.box.side) + " cm, but " + name + "'s packs are in a box of side " +
                          number_text(source.box.side) + " cm");
  if (source.floor.type != scene.floor.type)
    fail("/floor/type", std::string("must be the floor type of ") + name + "'s packs (each realization keeps "
                        "its floor)");
  if (source.realizations < scene.realizations)
    fail("/realizations", "is " + std::to_string(scene.realizations) + ", but " + name + " has " +
                              std::to_string(source.realizations) + " realization(s) to start from");
  if (from.tap > source.protocol.taps)
    fail("/initial/from/tap", "is " + std::to_string(from.tap) + ", but " + name + " records taps 0 to " +
                                  std::to_string(source.protocol.taps));
  if (!errors.empty()) throw api::SceneErrors(std::move(errors));

  const double height = scene.box.max_height;
  for (int r = 0; r < scene.realizations; ++r) {
    const auto positions = st.positions(from.job, r, from.tap);
    if (!positions)
      throw api::SceneErrors(
          {{"/initial/from/tap", name + " has no pack stored after tap " + std::to_string(from.tap) +
                                     " for realization " + std::to_string(r) + " (it is " + job->status +
                                     "; submit when that tap is recorded)"}});
    if (positions->size() != static_cast<std::size_t>(scene.grains.count))
      throw api::SceneErrors({{"/initial/from/job", name + "'s realization " + std::to_string(r) + " stored " +
                                                        std::to_string(positions->size()) + " positions, not " +
                                                        std::to_string(scene.grains.count)}});
    for (std::size_t i = 0; i < positions->size(); ++i)
      if (!((*positions)[i].z < height))
        throw api::SceneErrors(
            {{"/box/max_height", "is " + number_text(height) + " cm, but grain " + std::to_string(i) + " of " + name +
                                     "'s realization " + std::to_string(r) + " is at z = " +
                                     number_text((*positions)[i].z) + " cm"}});
    if (scene.floor.type == engine::FloorType::rough && !st.floor(from.job, r))
      throw api::SceneErrors({{"/initial/from/job", name + " has no floor stored for realization " +
                                                        std::to_string(r)}});
  }
}

engine::Scene with_stored_pack(const engine::Scene& scene, const store::JobStore& st, int realization) {
  if (!scene.initial || !scene.initial->from) return scene;
  const engine::StoredPack from = *scene.initial->from;
  const std::string what = "job " + std::to_string(from.job) + "'s realization " + std::to_string(realization);
  engine::Scene s = scene;
  auto positions = st.positions(from.job, realization, from.tap);
  if (!positions)
    throw std::runtime_error(what + " has no pack stored after tap " + std::to_string(from.tap) +
                             " (initial.from)");
  s.initial->from.reset();
  s.initial->positions = std::move(*positions);
  s.initial->velocities.clear();
  s.initial->angular_velocities.clear();
  if (s.floor.type == engine::FloorType::rough) {
    auto floor = st.floor(from.job, realization);
    if (!floor) throw std::runtime_error(what + " has no floor stored (initial.from)");
    s.floor.positions = std::move(*floor);
  }
  return s;
}

}  // namespace taplab::server
