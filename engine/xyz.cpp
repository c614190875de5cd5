#include "engine/xyz.hpp"

#include <algorithm>
#include <charconv>
#include <ostream>

namespace taplab::engine {

namespace {

std::string shortest(double v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);  // reads back as the same double
  return std::string(buf, r.ptr);
}

}  // namespace

FrameCell frame_cell(std::span<const Vec3> mobile, double side, double radius) {
  FrameCell c{side, 0.0, 0.0};
  double top = c.z_lo;
  for (const Vec3& x : mobile) {
    c.z_lo = std::min(c.z_lo, x.z - radius);
    top = std::max(top, x.z + radius);
  }
  c.z_hi = std::max(top, c.z_lo + 2 * radius);
  return c;
}

std::string extxyz_cell(const FrameCell& c) {
  const std::string l = shortest(c.side);
  std::string out = "Lattice=\"" + l + " 0 0 0 " + l + " 0 0 0 " + shortest(c.z_hi - c.z_lo) + "\"";
  if (c.z_lo != 0) out += " Origin=\"0 0 " + shortest(c.z_lo) + "\"";
  return out + " pbc=\"T T F\"";
}

void write_extended_xyz(std::ostream& out, const Simulation& sim, const std::string& comment) {
  const State& s = sim.state();
  const Model& md = sim.model();
  const FrameCell cell =
      frame_cell(std::span<const Vec3>(s.x.data(), static_cast<std::size_t>(s.n_mobile)), md.side,
                 md.radius);
  const auto old_precision = out.precision(17);
  out << s.n() << '\n';
  out << extxyz_cell(cell) << " "
      << "Properties=species:S:1:pos:R:3:velo:R:3:omega:R:3:radius:R:1:frozen:I:1 "
      << "Time=" << s.time;
  if (!comment.empty()) out << " Comment=\"" << comment << '"';
  out << '\n';
  for (int i = 0; i < s.n(); ++i) {
    const bool mobile = i < s.n_mobile;
    const Vec3 x = s.x[i];
    const Vec3 v = mobile ? s.v[i] : Vec3{};
    const Vec3 w = mobile && !s.w.empty() ? s.w[i] : Vec3{};
    out << (mobile ? "G" : "F") << ' ' << x.x << ' ' << x.y << ' ' << x.z << ' ' << v.x << ' '
        << v.y << ' ' << v.z << ' ' << w.x << ' ' << w.y << ' ' << w.z << ' ' << md.radius << ' '
        << (mobile ? 0 : 1) << '\n';
  }
  out.precision(old_precision);
}

}  // namespace taplab::engine
