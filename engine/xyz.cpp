#include "engine/xyz.hpp"

#include <algorithm>
#include <ostream>

namespace taplab::engine {

void write_extended_xyz(std::ostream& out, const Simulation& sim, const std::string& comment) {
  const State& s = sim.state();
  const Model& md = sim.model();
  const double height = std::max(sim.pack_top(), md.diameter);
  const auto old_precision = out.precision(17);
  out << s.n() << '\n';
  out << "Lattice=\"" << md.side << " 0 0 0 " << md.side << " 0 0 0 " << height << "\" "
      << "Properties=species:S:1:pos:R:3:velo:R:3:omega:R:3:radius:R:1:frozen:I:1 "
      << "pbc=\"T T F\" Time=" << s.time;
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
