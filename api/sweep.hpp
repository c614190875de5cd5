// The wire format of a sweep (POST /v1/sweeps, docs/API.md "Sweeps"): a base scene and its axes --
// scene fields by JSON pointer, each with a list of values -- expanded into the product of the
// axes, one child scene per point, each validated as a scene before anything is created.
#pragma once

#include <cstddef>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "api/scene_json.hpp"
#include "engine/scene.hpp"

namespace taplab::api {

// At most this many children (points) in one sweep, and listed errors in one answer.
inline constexpr std::size_t kMaxSweepChildren = 1000;
inline constexpr std::size_t kMaxSweepErrors = 50;

struct SweepAxis {
  std::string pointer;                 // RFC 6901, into the scene ("/protocol/fluid_velocity")
  std::vector<nlohmann::json> values;  // distinct, at least one
};

struct SweepChild {
  nlohmann::json point;    // {"pointer": value} for every axis
  nlohmann::json given;    // the base scene with the point's values set: the child's scene as given
  engine::Scene scene;     // resolved
};

struct Sweep {
  nlohmann::json base;                // the base scene as given
  std::vector<SweepAxis> axes;        // ordered by pointer (JSON objects have no order)
  std::vector<SweepChild> children;   // the product, the first axis varying slowest
};

// One problem of a sweep: the field (a pointer into the request body for the request's own
// fields, into the child's scene for a scene error), and, for a scene error, the child and the
// axis it concerns (none when the error does not lie under, or above, any axis: the base scene's).
struct SweepError {
  std::string field;
  std::string message;
  std::optional<std::string> axis;
  std::optional<std::size_t> child;
  nlohmann::json point;  // the child's axis values (null without a child)
};

struct SweepErrors : std::runtime_error {
  std::vector<SweepError> errors;
  std::size_t unlisted = 0;  // errors beyond kMaxSweepErrors, counted but not listed
  explicit SweepErrors(std::vector<SweepError> errors, std::size_t unlisted = 0);
};

// Reads and expands a request body {"scene": {...}, "axes": {"pointer": [values], ...}}. Throws
// SweepErrors listing every problem: the body's own (fields "/scene", "/axes/<pointer>": not an
// object, an axis that is not a JSON pointer into the scene or has no values, repeated values,
// more than kMaxSweepChildren points, unknown fields), then every child's scene errors, each
// naming the child and its axis. A base-scene error that every child shares is listed once.
Sweep parse_sweep(const nlohmann::json& body);

// A scene error of child `child` as a SweepError, attributed to the axis whose pointer the
// field lies under (or above), if any.
SweepError child_error(const Sweep& sweep, std::size_t child, const FieldError& error);

// The SweepErrors for a list of problems, keeping the first kMaxSweepErrors and dropping
// unattributed repeats (the same field and message in another child).
SweepErrors sweep_errors(std::vector<SweepError> errors);

}  // namespace taplab::api
