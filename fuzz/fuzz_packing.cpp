// The packing readers (api/formats/packing.hpp) on any text: read_packing with no timestep, with
// "last" and with "1", and read_frames. A clean refusal: InputError, and std::invalid_argument for
// a timestep that is neither a whole number nor "last". A finding: a crash, a sanitizer report,
// any other exception, or a packing whose per-grain columns disagree in length or whose positions
// are not finite.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "api/formats/packing.hpp"
#include "fuzz/finding.hpp"

using namespace taplab::api::formats;
using taplab::fuzz::finding;

namespace {

void check(const Packing& p, const char* entry) {
  const std::size_t n = p.positions.size();
  auto same = [&](std::size_t got, bool optional, const char* what) {
    if (got != n && !(optional && got == 0))
      finding(std::string(entry) + ": " + std::to_string(got) + " " + what + " for " +
              std::to_string(n) + " grains (" + p.format + ")");
  };
  same(p.line.size(), false, "line numbers");
  same(p.frozen.size(), true, "frozen flags");
  same(p.type.size(), true, "types");
  same(p.radius.size(), true, "radii");
  same(p.id.size(), true, "ids");
  same(p.image.size(), true, "images");
  for (std::size_t k = 0; k < n; ++k) {
    const auto& x = p.positions[k];
    if (!std::isfinite(x.x) || !std::isfinite(x.y) || !std::isfinite(x.z))
      finding(std::string(entry) + ": grain " + std::to_string(k) + " (line " +
              std::to_string(p.line[k]) + ") has a position that is not finite (" + p.format + ")");
  }
  for (std::size_t k = 0; k < p.radius.size(); ++k)
    if (!(std::isfinite(p.radius[k]) && p.radius[k] > 0))
      finding(std::string(entry) + ": radius " + std::to_string(k) + " is not a positive number");
  if (p.lattice) {
    const Box& b = *p.lattice;
    for (double v : {b.x_lo, b.x_hi, b.y_lo, b.y_hi, b.z_lo, b.z_hi})
      if (!std::isfinite(v)) finding(std::string(entry) + ": a box bound is not finite (" + p.format + ")");
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  for (const char* timestep : {"", "last", "1"}) {
    try {
      check(read_packing(text, timestep), "read_packing");
    } catch (const InputError&) {
    } catch (const std::invalid_argument&) {
    } catch (const std::exception& e) {
      taplab::fuzz::unexpected("read_packing", e);
    }
  }
  try {
    const auto frames = read_frames(text);
    if (frames.empty()) finding("read_frames returned no frame");
    for (const Packing& p : frames) check(p, "read_frames");
  } catch (const InputError&) {
  } catch (const std::exception& e) {
    taplab::fuzz::unexpected("read_frames", e);
  }
  return 0;
}
