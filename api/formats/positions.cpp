// The writers of positions.hpp.
#include "api/formats/positions.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>

#include "api/formats/text.hpp"
#include "engine/xyz.hpp"

namespace taplab::api::formats {

using detail::number;

Wrapped wrap(double x, double side) {
  const double periods = std::floor(x / side);
  if (!(std::abs(periods) < std::numeric_limits<int>::max()))
    throw std::invalid_argument("a coordinate " + number(x) + " is more periods from the box than an image flag holds");
  Wrapped w{x - periods * side, static_cast<int>(periods)};
  // x / side rounded up to a whole number, or x - periods * side rounded up to side: one period
  // over, either way.
  if (w.x >= side) w.x -= side, ++w.image;
  if (w.x < 0) w.x += side, --w.image;
  w.x += 0.0;  // -0 is 0
  return w;
}

std::string extxyz_frame(const PositionsFrame& f) {
  const engine::FrameCell cell = engine::frame_cell(f.positions, f.side, f.radius);
  const std::string r = number(f.radius);
  std::string out = std::to_string(f.positions.size()) + "\n" + engine::extxyz_cell(cell) +
                    " Properties=species:S:1:pos:R:3:radius:R:1 job=" + std::to_string(f.job) +
                    " realization=" + std::to_string(f.realization) + " tap=" + std::to_string(f.tap) +
                    "\n";
  for (const engine::Vec3& x : f.positions)
    out += "G " + number(x.x) + ' ' + number(x.y) + ' ' + number(x.z) + ' ' + r + '\n';
  return out;
}

std::string lammps_dump_frame(const PositionsFrame& f) {
  const engine::FrameCell cell = engine::frame_cell(f.positions, f.side, f.radius);
  const std::string l = number(f.side), r = number(f.radius);
  std::string out = "ITEM: TIMESTEP\n" + std::to_string(f.tap) + "\nITEM: NUMBER OF ATOMS\n" +
                    std::to_string(f.positions.size()) + "\nITEM: BOX BOUNDS pp pp ff\n0 " + l +
                    "\n0 " + l + "\n" + number(cell.z_lo) + ' ' + number(cell.z_hi) +
                    "\nITEM: ATOMS id type x y z ix iy iz radius\n";
  std::size_t id = 1;
  for (const engine::Vec3& x : f.positions) {
    const Wrapped wx = wrap(x.x, f.side), wy = wrap(x.y, f.side);
    out += std::to_string(id++) + " 1 " + number(wx.x) + ' ' + number(wy.x) + ' ' + number(x.z) +
           ' ' + std::to_string(wx.image) + ' ' + std::to_string(wy.image) + " 0 " + r + '\n';
  }
  return out;
}

std::string positions_csv_header(bool with_tap) {
  return with_tap ? "tap,grain,x,y,z\n" : "grain,x,y,z\n";
}

std::string positions_csv_rows(const PositionsFrame& f, bool with_tap) {
  const std::string tap = with_tap ? std::to_string(f.tap) + "," : "";
  std::string out;
  std::size_t grain = 0;
  for (const engine::Vec3& x : f.positions)
    out += tap + std::to_string(grain++) + ',' + number(x.x) + ',' + number(x.y) + ',' + number(x.z) + '\n';
  return out;
}

}  // namespace taplab::api::formats
