// taplab_bench: side-by-side benchmark of the engine against LAMMPS's gran/hooke/history.
//
//   taplab_bench prepare SCENE OUT_DIR
//       Builds the named scene's starting configuration with the engine (floor + pack from seed 1)
//       and writes, in OUT_DIR:
//         SCENE.state  the taplab state this program reads back (mobile x v w, floor x; %.17g)
//         SCENE.data   the same configuration as a LAMMPS data file (atom_style sphere)
//         SCENE.in     a LAMMPS input script doing the same physics (see write_lammps_input)
//   taplab_bench run SCENE STEPS [--dir DIR] [--dump FILE] [--drag A] [--threads N] [--isa ISA]
//       Reads DIR/SCENE.state (DIR defaults to "."), runs STEPS steps of the engine on it (drag
//       coefficient A [g/s], default the scene's: 1000, or 5000 for lifted_1600; 0 switches the
//       fluid off, drag and lift, for diagnosis), and
//       prints the wall time of the stepping loop, particle-steps per second (STEPS x mobile
//       grains / wall seconds) and the final translational and rotational kinetic energy and mean
//       height of the mobile grains. --dump writes the final mobile state for `compare`.
//       --threads N shares every step among N threads; --isa forces the contact kernel's
//       instruction set. Neither changes a bit of the result: the printed state_hash (FNV-1a of
//       every mobile grain's x, v, w) is the same for every choice.
//   taplab_bench lockstep SCENE STEPS [--dir DIR] [--copies N]
//       N (2) independent copies of the `run` 1-thread job, one per thread, each copy built and
//       stepped by its own thread, all meeting at two barriers after every step, as the members
//       of a shared step meet: the work of N full runs in the pattern of an N-thread run, with no
//       data shared. Prints the wall time and whether every copy ended with the 1-thread run's
//       state hash. N x (1-thread time) / this time is the speed-up a split step could reach on
//       the cores the host gives to N threads of one process that meet every step.
//   taplab_bench compare SCENE TAPLAB_DUMP LAMMPS_DUMP
//       Reads the two final states (the one `run --dump` writes, and the LAMMPS `write_dump` the
//       input script writes, -var dump FILE) and prints the energies, the mean heights and the
//       per-grain position and velocity differences.
//   taplab_bench scenes
//       Lists the scenes and their derived parameters.
//   taplab_bench restitution
//       Measures the engine's restitution of a head-on collision with a frozen grain and between
//       two mobile grains (no gravity, no drag), next to the analytic values.
//
// The physics of both codes (PHYSICS.md §2): linear spring-dashpot with shear history, k_n =
// 1.962e8 dyn/cm, k_t = 2/7 k_n, gamma_n from e = 0.8 for two mobile grains (LAMMPS's gamma_n is
// the same number: a damping per unit effective mass, 1/s), gamma_t = 0, mu = 0.5, gravity 981
// cm/s^2 along -z, a constant drag -A (v - V) with A = 1000 g/s and V = 0 on every mobile grain
// (lifted_1600: A = 5000 g/s and V = 1 cm/s upward, which carries the whole bed up off the
// floor; LAMMPS: fix viscous A and fix addforce A V), dt = t_c/50, skin 0.1 d. Floor grains are
// frozen, and a contact with a frozen grain has m_eff = m of the mobile grain: in LAMMPS that
// needs `fix freeze` on the floor group (the pair style takes m_eff = m only for grains of the
// group of a fix freeze; leaving them out of fix nve/sphere alone gives m_eff = m/2).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/contact_kernel.hpp"
#include "engine/protocol.hpp"
#include "engine/scene.hpp"
#include "engine/simulation.hpp"
#include "engine/thread_team.hpp"

namespace eng = taplab::engine;
using eng::Vec3;

namespace {

constexpr const char* kStateMagic = "taplab-bench-state 1";
constexpr double kDragA = 1000.0;  // [g/s] constant drag coefficient in both codes

struct BenchScene {
  std::string name;
  std::string description;
  int count;
  double side;
  bool settled;  // true: the dry pour settled to rest; false: the loose column as generated
  double drag = kDragA;         // A [g/s]: the fluid's force on a grain is -A (v - V)
  double fluid_velocity = 0.0;  // V [cm/s] along +z
};

const std::vector<BenchScene>& bench_scenes() {
  static const std::vector<BenchScene> scenes = {
      {"bed_1600", "1600 grains, L = 10 cm, the settled bed of the engine's dry pour (seed 1)",
       1600, 10.0, true},
      {"bed_6400", "6400 grains, L = 20 cm, the settled bed of the engine's dry pour (seed 1)",
       6400, 20.0, true},
      {"pour_1600", "1600 grains, L = 10 cm, the loose column (make_loose_column, seed 1), released at rest",
       1600, 10.0, false},
      // A pulse at speed: A V = 5000 dyn against a weight of 981 dyn, so within a few drag times
      // (m/A = 0.2 ms, ~60 steps) the contacts that carried the weight open and the whole bed
      // rises at V - m g / A = 0.80 cm/s. The grains move together, so the listed pairs stay
      // listed, but only ~23 % of them touch (those that hold the bed jammed sideways in its
      // periodic box), against ~60 % at rest.
      {"lifted_1600", "bed_1600's bed lifted by the fluid: A = 5000 g/s, V = 1 cm/s upward",
       1600, 10.0, true, 5000.0, 1.0},
      // The same on bed_6400's bed: four times the pairs, more than a branch predictor can learn
      // (a grain pass that branched on each pair's touch flag ran 1.4x slower here than on the
      // 1600-grain beds, whose few thousand pairs it learned).
      {"lifted_6400", "bed_6400's bed lifted by the fluid: A = 5000 g/s, V = 1 cm/s upward",
       6400, 20.0, true, 5000.0, 1.0},
  };
  return scenes;
}

const BenchScene& find_scene(const std::string& name) {
  for (const auto& s : bench_scenes())
    if (s.name == name) return s;
  std::string known;
  for (const auto& s : bench_scenes()) known += " " + s.name;
  throw std::runtime_error("unknown scene '" + name + "'; known:" + known);
}

// The engine scene of a bench scene: the paper's parameters, constant drag A (the scene's unless
// given). The fluid velocity is the Simulation's, set by the caller (b.fluid_velocity).
eng::Scene engine_scene(const BenchScene& b, double drag) {
  eng::Scene sc;
  sc.seed = 1;
  sc.grains.count = b.count;
  sc.box.side = b.side;
  sc.effects = {"gravity", "contact", "friction", "fluid_drag"};
  sc.fluid.gamma = drag;
  sc.fluid.local_fraction = eng::LocalFraction::none;  // Phi_l = 0: A = gamma for every grain
  return sc;
}
eng::Scene engine_scene(const BenchScene& b) { return engine_scene(b, b.drag); }

struct Config {
  std::vector<Vec3> x, v, w;  // mobile grains (x unwrapped)
  std::vector<Vec3> floor;
};

std::string fmt(double a) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", a);
  return buf;
}

std::string fmt3(const Vec3& a) { return fmt(a.x) + " " + fmt(a.y) + " " + fmt(a.z); }

// Wraps u into [0, L), returning the image count.
int wrap(double& u, double L) {
  int k = static_cast<int>(std::floor(u / L));
  u -= k * L;
  if (u >= L) { u -= L; ++k; }
  if (u < 0) { u += L; --k; }
  return k;
}

double box_top(const Config& c) {
  double top = 0;
  for (const auto& p : c.x) top = std::max(top, p.z);
  for (const auto& p : c.floor) top = std::max(top, p.z);
  return std::max(100.0, 2.0 * top);  // a high, fixed top: no grain reaches it
}

void write_state(const std::filesystem::path& file, const BenchScene& b, const eng::Model& md,
                 const Config& c) {
  std::ofstream out(file);
  out << kStateMagic << '\n';
  out << "scene " << b.name << '\n';
  out << "side " << fmt(md.side) << '\n';
  out << "diameter " << fmt(md.diameter) << '\n';
  out << "mass " << fmt(md.mass) << '\n';
  out << "dt " << fmt(md.dt) << '\n';
  out << "mobile " << c.x.size() << '\n';
  out << "floor " << c.floor.size() << '\n';
  out << "# mobile: x y z vx vy vz wx wy wz (x, y unwrapped)\n";
  for (std::size_t i = 0; i < c.x.size(); ++i)
    out << fmt3(c.x[i]) << ' ' << fmt3(c.v[i]) << ' ' << fmt3(c.w[i]) << '\n';
  out << "# floor: x y z\n";
  for (const auto& p : c.floor) out << fmt3(p) << '\n';
  if (!out) throw std::runtime_error("cannot write " + file.string());
}

Config read_state(const std::filesystem::path& file, const BenchScene& b, const eng::Model& md) {
  std::ifstream in(file);
  if (!in) throw std::runtime_error("cannot read " + file.string() + " (run prepare first)");
  std::string line;
  std::getline(in, line);
  if (line != kStateMagic) throw std::runtime_error(file.string() + ": not a bench state file");
  std::map<std::string, std::string> header;
  for (int k = 0; k < 7 && std::getline(in, line); ++k) {
    std::istringstream ls(line);
    std::string key, value;
    ls >> key >> value;
    header[key] = value;
  }
  auto check = [&](const std::string& key, double expected) {
    const double got = std::strtod(header[key].c_str(), nullptr);
    if (std::abs(got - expected) > 1e-12 * std::abs(expected))
      throw std::runtime_error(file.string() + ": " + key + " " + header[key] +
                               " does not match the scene's " + fmt(expected));
  };
  if (header["scene"] != b.name)
    throw std::runtime_error(file.string() + " is scene " + header["scene"] + ", not " + b.name);
  check("side", md.side);
  check("diameter", md.diameter);
  check("mass", md.mass);
  check("dt", md.dt);
  const int nm = std::stoi(header["mobile"]), nf = std::stoi(header["floor"]);
  if (nm != b.count) throw std::runtime_error(file.string() + ": wrong number of mobile grains");
  Config c;
  auto next_data = [&]() {
    while (std::getline(in, line))
      if (!line.empty() && line[0] != '#') return true;
    throw std::runtime_error(file.string() + ": truncated");
  };
  for (int i = 0; i < nm; ++i) {
    next_data();
    std::istringstream ls(line);
    Vec3 x, v, w;
    ls >> x.x >> x.y >> x.z >> v.x >> v.y >> v.z >> w.x >> w.y >> w.z;
    if (!ls) throw std::runtime_error(file.string() + ": bad mobile line " + std::to_string(i));
    c.x.push_back(x); c.v.push_back(v); c.w.push_back(w);
  }
  for (int i = 0; i < nf; ++i) {
    next_data();
    std::istringstream ls(line);
    Vec3 x;
    ls >> x.x >> x.y >> x.z;
    if (!ls) throw std::runtime_error(file.string() + ": bad floor line " + std::to_string(i));
    c.floor.push_back(x);
  }
  return c;
}

// Atom ids: mobile grain i is i + 1 (type 1), floor grain k is n_mobile + k + 1 (type 2).
void write_lammps_data(const std::filesystem::path& file, const BenchScene& b,
                       const eng::Model& md, const Config& c) {
  const double L = md.side;
  const double density = md.mass / (std::acos(-1.0) / 6.0 * md.diameter * md.diameter *
                                    md.diameter);
  std::ofstream out(file);
  out << "LAMMPS data file: taplab bench scene " << b.name << " (" << b.description << ")\n\n";
  out << c.x.size() + c.floor.size() << " atoms\n2 atom types\n\n";
  out << "0 " << fmt(L) << " xlo xhi\n0 " << fmt(L) << " ylo yhi\n0 " << fmt(box_top(c))
      << " zlo zhi\n\n";
  out << "Atoms # sphere\n\n";
  int id = 0;
  for (const auto& p : c.x) {
    double x = p.x, y = p.y;
    const int ix = wrap(x, L), iy = wrap(y, L);
    out << ++id << " 1 " << fmt(md.diameter) << ' ' << fmt(density) << ' ' << fmt(x) << ' '
        << fmt(y) << ' ' << fmt(p.z) << ' ' << ix << ' ' << iy << " 0\n";
  }
  for (const auto& p : c.floor) {
    double x = p.x, y = p.y;
    const int ix = wrap(x, L), iy = wrap(y, L);
    out << ++id << " 2 " << fmt(md.diameter) << ' ' << fmt(density) << ' ' << fmt(x) << ' '
        << fmt(y) << ' ' << fmt(p.z) << ' ' << ix << ' ' << iy << " 0\n";
  }
  out << "\nVelocities\n\n";
  id = 0;
  for (std::size_t i = 0; i < c.x.size(); ++i)
    out << ++id << ' ' << fmt3(c.v[i]) << ' ' << fmt3(c.w[i]) << '\n';
  for (std::size_t k = 0; k < c.floor.size(); ++k) out << ++id << " 0 0 0 0 0 0\n";
  if (!out) throw std::runtime_error("cannot write " + file.string());
}

void write_lammps_input(const std::filesystem::path& file, const BenchScene& b,
                        const eng::Model& md) {
  std::ofstream out(file);
  out << "# LAMMPS input for the taplab bench scene " << b.name << ": " << b.description << "\n"
      << "# Written by `taplab_bench prepare`. Run from the directory holding " << b.name
      << ".data:\n"
      << "#   lmp -in " << b.name << ".in -var steps N [-var thermo_every K] [-var dump FILE] [-var drag A]\n"
      << "# The final state of the mobile grains goes to the dump FILE (default " << b.name
      << "-lammps-final.dump).\n"
      << "# Same physics as taplab_bench run (PHYSICS.md section 2):\n"
      << "#   k_n = " << fmt(md.kn) << " dyn/cm, k_t = 2/7 k_n, gamma_n = " << fmt(md.gamma_n)
      << " 1/s (per unit effective mass: LAMMPS's\n"
      << "#   normal damping force is m_eff gamma_n v_n, the same convention as taplab, so no "
         "conversion),\n"
      << "#   gamma_t = 0, mu = 0.5, dt = t_c/50 = " << fmt(md.dt) << " s, skin 0.1 d,\n"
      << "#   gravity 981 cm/s^2 along -z and a constant drag -A (v - V), A = " << fmt(b.drag)
      << " g/s, V = " << fmt(b.fluid_velocity) << " cm/s along +z, on the mobile grains\n"
      << "#   (fix viscous A, and fix addforce A V when V is not 0).\n"
      << "# The floor grains (type 2) are frozen with `fix freeze`: gran/hooke/history takes\n"
      << "# m_eff = m of the mobile grain only for the group of a fix freeze (e against the "
         "floor "
      << fmt(md.restitution_frozen) << ").\n"
      << "# Without it (floor merely left out of fix nve/sphere) m_eff = m/2, the mobile grain\n"
      << "# feels half the damping and e against the floor would be "
      << fmt(eng::restitution_for(0.5 * md.gamma_n, md.kn, md.mass)) << ".\n"
      << "variable        steps index 1000\n"
      << "variable        thermo_every index 0\n"
      << "variable        drag index " << fmt(b.drag) << "\n"
      << "variable        dump index " << b.name << "-lammps-final.dump\n"
      << "units           cgs\n"
      << "atom_style      sphere\n"
      << "dimension       3\n"
      << "boundary        p p f\n"
      << "newton          off\n"
      << "comm_modify     vel yes\n"
      << "read_data       " << b.name << ".data\n"
      << "group           mobile type 1\n"
      << "group           floor type 2\n"
      << "neighbor        " << fmt(md.skin) << " bin\n"
      << "neigh_modify    delay 0 every 1 check yes exclude group floor floor\n"
      << "pair_style      gran/hooke/history " << fmt(md.kn) << ' ' << fmt(md.kt) << ' '
      << fmt(md.gamma_n) << ' ' << fmt(md.gamma_t) << ' ' << fmt(md.mu) << " 0\n"
      << "pair_coeff      * *\n"
      << "timestep        " << fmt(md.dt) << '\n'
      << "fix             integrate mobile nve/sphere\n"
      << "fix             frozen floor freeze\n"
      << "fix             weight mobile gravity " << fmt(md.g) << " vector 0 0 -1\n"
      << "fix             drag mobile viscous ${drag}\n";
  // The fluid's push A V, a constant force on each mobile grain (it goes with the drag: -var drag
  // 0 switches both off, as taplab_bench run --drag 0 does).
  if (b.fluid_velocity != 0)
    out << "variable        lift equal ${drag}*" << fmt(b.fluid_velocity) << "\n"
        << "fix             lift mobile addforce 0 0 ${lift}\n";
  out
      << "compute         ke mobile ke\n"
      << "compute         erot mobile erotate/sphere\n"
      << "compute         zmean mobile reduce ave z\n"
      << "thermo_style    custom step c_ke c_erot c_zmean\n"
      << "thermo_modify   format float %.17g\n"
      << "thermo          ${thermo_every}\n"
      << "run             ${steps}\n"
      << "print           \"taplab-bench-lammps steps ${steps} ke_erg $(c_ke:%.17g) "
         "erot_erg $(c_erot:%.17g) mean_z $(c_zmean:%.17g)\"\n"
      << "write_dump      mobile custom ${dump} id x y z ix iy iz vx vy vz omegax omegay omegaz "
         "modify sort id format float %.17g\n";
  if (!out) throw std::runtime_error("cannot write " + file.string());
}

int cmd_scenes() {
  for (const auto& b : bench_scenes()) {
    const eng::Model md = eng::derive_model(engine_scene(b));
    std::cout << b.name << ": " << b.description << "\n  dt " << fmt(md.dt) << " s, t_c "
              << fmt(md.collision_time) << " s, gamma_n " << fmt(md.gamma_n) << " 1/s, e_frozen "
              << fmt(md.restitution_frozen) << ", A " << b.drag << " g/s, V "
              << b.fluid_velocity << " cm/s\n";
  }
  return 0;
}

int cmd_prepare(const std::string& name, const std::filesystem::path& dir) {
  const BenchScene& b = find_scene(name);
  // The pour is dry whatever the scene's fluid, so scenes of the same grains and side start from
  // the same bed (lifted_1600 from bed_1600's, bit for bit).
  const eng::Scene sc = engine_scene(b, kDragA);
  std::filesystem::create_directories(dir);
  const auto t0 = std::chrono::steady_clock::now();
  eng::Realization real(sc, 0);
  eng::TapRecord rec;
  if (b.settled) rec = real.prepare();
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const eng::State& s = real.simulation().state();
  const eng::Model& md = real.simulation().model();
  Config c;
  c.x.assign(s.x.begin(), s.x.begin() + s.n_mobile);
  c.v = s.v;
  c.w = s.w.empty() ? std::vector<Vec3>(s.n_mobile) : s.w;
  c.floor.assign(s.x.begin() + s.n_mobile, s.x.end());
  write_state(dir / (name + ".state"), b, md, c);
  write_lammps_data(dir / (name + ".data"), b, md, c);
  write_lammps_input(dir / (name + ".in"), b, md);
  std::cout << "prepared " << name << ": " << c.x.size() << " mobile + " << c.floor.size()
            << " floor grains, dt " << fmt(md.dt) << " s, gamma_n " << fmt(md.gamma_n)
            << " 1/s, e_frozen " << fmt(md.restitution_frozen);
  if (b.settled)
    std::cout << ", poured for " << rec.settle_time << " s simulated (" << rec.settle_steps
              << " steps), phi " << rec.phi;
  std::cout << ", " << wall << " s wall\n";
  return 0;
}

struct Summary {
  double ke = 0, erot = 0, mean_z = 0;
};

Summary summarize(const std::vector<Vec3>& x, const std::vector<Vec3>& v,
                  const std::vector<Vec3>& w, const eng::Model& md) {
  Summary s;
  for (std::size_t i = 0; i < x.size(); ++i) {
    s.ke += 0.5 * md.mass * eng::norm2(v[i]);
    s.erot += 0.5 * md.inertia * eng::norm2(w[i]);
    s.mean_z += x[i].z;
  }
  s.mean_z /= static_cast<double>(x.size());
  return s;
}

// FNV-1a over the bits of every mobile grain's position, velocity and spin: equal hashes from
// runs with different thread counts or instruction sets mean the same bits.
std::uint64_t state_hash(const eng::State& s) {
  std::uint64_t h = 1469598103934665603ULL;
  for (const auto* a : {&s.x, &s.v, &s.w})
    for (int i = 0; i < s.n_mobile && i < static_cast<int>(a->size()); ++i)
      for (double c : {(*a)[i].x, (*a)[i].y, (*a)[i].z}) {
        std::uint64_t bits;
        std::memcpy(&bits, &c, sizeof bits);
        for (int k = 0; k < 8; ++k) { h ^= (bits >> (8 * k)) & 0xff; h *= 1099511628211ULL; }
      }
  return h;
}

// drag < 0: the scene's A.
int cmd_run(const std::string& name, long long steps, const std::filesystem::path& dir,
            const std::string& dump, double drag, int threads) {
  const BenchScene& b = find_scene(name);
  if (drag < 0) drag = b.drag;
  const eng::Scene sc = engine_scene(b, drag);
  const eng::Model md0 = eng::derive_model(sc);
  Config c = read_state(dir / (name + ".state"), b, md0);
  eng::Simulation sim(sc, c.floor, c.x, c.v, c.w);
  sim.set_fluid_velocity(b.fluid_velocity);
  sim.set_threads(threads);
  const std::int64_t builds0 = sim.neighbor_builds();
  const std::clock_t cpu0 = std::clock();
  const auto t0 = std::chrono::steady_clock::now();
  sim.run(steps);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double cpu = static_cast<double>(std::clock() - cpu0) / CLOCKS_PER_SEC;
  sim.check_sane("bench run");
  const eng::State& s = sim.state();
  const std::vector<Vec3> x(s.x.begin(), s.x.begin() + s.n_mobile);
  const Summary sum = summarize(x, s.v, s.w, sim.model());
  const double rate = static_cast<double>(steps) * s.n_mobile / wall;
  std::printf(
      "taplab-bench-run scene %s steps %lld mobile %d floor %d drag %g fluid_velocity %g "
      "seconds %.6f cpu_seconds %.6f particle_steps_per_s %.6e neighbor_builds %lld "
      "max_overlap_d %.3e ke_erg %.17g erot_erg %.17g mean_z %.17g threads %d isa %s "
      "state_hash %016llx\n",
      name.c_str(), steps, s.n_mobile, s.n() - s.n_mobile, drag, sim.fluid_velocity(), wall,
      cpu, rate,
      static_cast<long long>(sim.neighbor_builds() - builds0), sim.max_overlap(), sum.ke,
      sum.erot, sum.mean_z, sim.threads(), eng::kernel_isa_name(eng::kernel_isa()),
      static_cast<unsigned long long>(state_hash(s)));
  if (!dump.empty()) {
    std::ofstream out(dump);
    out << "# taplab-bench final state: id x y z vx vy vz wx wy wz (unwrapped)\n";
    for (int i = 0; i < s.n_mobile; ++i)
      out << i + 1 << ' ' << fmt3(s.x[i]) << ' ' << fmt3(s.v[i]) << ' ' << fmt3(s.w[i]) << '\n';
    if (!out) throw std::runtime_error("cannot write " + dump);
  }
  return 0;
}

struct Dumped {
  std::vector<Vec3> x, v, w;
};

Dumped read_taplab_dump(const std::string& file, int n) {
  std::ifstream in(file);
  if (!in) throw std::runtime_error("cannot read " + file);
  Dumped d;
  d.x.resize(n); d.v.resize(n); d.w.resize(n);
  std::string line;
  int count = 0;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ls(line);
    int id;
    Vec3 x, v, w;
    ls >> id >> x.x >> x.y >> x.z >> v.x >> v.y >> v.z >> w.x >> w.y >> w.z;
    if (!ls || id < 1 || id > n) throw std::runtime_error(file + ": bad line: " + line);
    d.x[id - 1] = x; d.v[id - 1] = v; d.w[id - 1] = w;
    ++count;
  }
  if (count != n) throw std::runtime_error(file + ": expected " + std::to_string(n) + " grains");
  return d;
}

// A LAMMPS custom dump: "ITEM: ATOMS id x y z ix iy iz vx vy vz omegax omegay omegaz".
Dumped read_lammps_dump(const std::string& file, int n, double L) {
  std::ifstream in(file);
  if (!in) throw std::runtime_error("cannot read " + file);
  Dumped d;
  d.x.resize(n); d.v.resize(n); d.w.resize(n);
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("ITEM: ATOMS", 0) == 0) break;
  if (line != "ITEM: ATOMS id x y z ix iy iz vx vy vz omegax omegay omegaz")
    throw std::runtime_error(file + ": unexpected dump columns: " + line);
  int count = 0;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    std::istringstream ls(line);
    int id, ix, iy, iz;
    Vec3 x, v, w;
    ls >> id >> x.x >> x.y >> x.z >> ix >> iy >> iz >> v.x >> v.y >> v.z >> w.x >> w.y >> w.z;
    if (!ls || id < 1 || id > n) throw std::runtime_error(file + ": bad line: " + line);
    x.x += ix * L;
    x.y += iy * L;
    d.x[id - 1] = x; d.v[id - 1] = v; d.w[id - 1] = w;
    ++count;
  }
  if (count != n) throw std::runtime_error(file + ": expected " + std::to_string(n) + " grains");
  return d;
}

int cmd_compare(const std::string& name, const std::string& ours, const std::string& theirs) {
  const BenchScene& b = find_scene(name);
  const eng::Model md = eng::derive_model(engine_scene(b));
  const Dumped a = read_taplab_dump(ours, b.count);
  const Dumped l = read_lammps_dump(theirs, b.count, md.side);
  const Summary sa = summarize(a.x, a.v, a.w, md), sl = summarize(l.x, l.v, l.w, md);
  double max_dx = 0, sum_dx2 = 0, max_dv = 0, sum_dv2 = 0, sum_v2 = 0;
  for (int i = 0; i < b.count; ++i) {
    const double dx2 = eng::norm2(a.x[i] - l.x[i]), dv2 = eng::norm2(a.v[i] - l.v[i]);
    max_dx = std::max(max_dx, std::sqrt(dx2));
    max_dv = std::max(max_dv, std::sqrt(dv2));
    sum_dx2 += dx2;
    sum_dv2 += dv2;
    sum_v2 += eng::norm2(l.v[i]);
  }
  auto rel = [](double p, double q) { return q != 0 ? (p - q) / std::abs(q) : p - q; };
  std::printf("  quantity                 taplab                  LAMMPS                  "
              "taplab-LAMMPS      relative\n");
  std::printf("  kinetic energy [erg]     %-23.16g %-23.16g %-18.6e %.3e\n", sa.ke, sl.ke,
              sa.ke - sl.ke, rel(sa.ke, sl.ke));
  std::printf("  rotational energy [erg]  %-23.16g %-23.16g %-18.6e %.3e\n", sa.erot, sl.erot,
              sa.erot - sl.erot, rel(sa.erot, sl.erot));
  std::printf("  mean height [cm]         %-23.16g %-23.16g %-18.6e %.3e\n", sa.mean_z, sl.mean_z,
              sa.mean_z - sl.mean_z, rel(sa.mean_z, sl.mean_z));
  std::printf("  per grain: position difference max %.3e cm, rms %.3e cm; velocity difference "
              "max %.3e cm/s, rms %.3e cm/s (rms speed %.3e cm/s)\n",
              max_dx, std::sqrt(sum_dx2 / b.count), max_dv, std::sqrt(sum_dv2 / b.count),
              std::sqrt(sum_v2 / b.count));
  return 0;
}

// A head-on collision at 10 cm/s, no gravity, no drag: a mobile grain onto a frozen one, and two
// mobile grains. The same collision in LAMMPS is in run_vs_lammps.sh (the frozen-grain check).
int cmd_restitution() {
  eng::Scene sc = engine_scene(find_scene("bed_1600"));
  sc.effects = {"contact", "friction"};
  sc.grains.count = 1;
  const double v0 = 10.0, gap = 1e-3;
  eng::Simulation frozen(sc, {{5, 5, 0.5}}, {{5, 5, 1.5 + gap}}, {{0, 0, -v0}});
  frozen.run(400);
  sc.grains.count = 2;
  eng::Simulation pair(sc, {}, {{5, 5, 5}, {5, 5, 6 + 2 * gap}}, {{0, 0, v0 / 2}, {0, 0, -v0 / 2}});
  pair.run(400);
  const eng::Model& md = frozen.model();
  std::printf("taplab-bench-restitution frozen_measured %.17g frozen_analytic %.17g "
              "mobile_measured %.17g mobile_analytic %.17g\n",
              frozen.state().v[0].z / v0, md.restitution_frozen,
              (pair.state().v[1].z - pair.state().v[0].z) / v0,
              eng::restitution_for(md.gamma_n, md.kn, 0.5 * md.mass));
  return 0;
}

int cmd_lockstep(const std::string& name, long long steps, const std::filesystem::path& dir, int copies) {
  const BenchScene& b = find_scene(name);
  const eng::Scene sc = engine_scene(b);
  const eng::Model md0 = eng::derive_model(sc);
  std::vector<std::unique_ptr<eng::Simulation>> sims(static_cast<std::size_t>(copies));
  eng::ThreadTeam team(copies);
  // Each copy is read and built by the thread that steps it, so its memory is first touched there.
  team.run([&](int m) {
    const Config c = read_state(dir / (name + ".state"), b, md0);
    auto sim = std::make_unique<eng::Simulation>(sc, c.floor, c.x, c.v, c.w);
    sim->set_fluid_velocity(b.fluid_velocity);
    sims[static_cast<std::size_t>(m)] = std::move(sim);
  });
  const auto t0 = std::chrono::steady_clock::now();
  team.run([&](int m) {
    eng::Simulation& sim = *sims[static_cast<std::size_t>(m)];
    for (long long k = 0; k < steps; ++k) {
      sim.step();
      team.barrier();
      team.barrier();
    }
  });
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const std::uint64_t h = state_hash(sims[0]->state());
  bool same = true;
  for (const auto& sim : sims) same = same && state_hash(sim->state()) == h;
  std::printf("taplab-bench-lockstep scene %s steps %lld copies %d seconds %.6f state_hash %016llx "
              "copies_agree %s\n",
              name.c_str(), steps, copies, wall, static_cast<unsigned long long>(h), same ? "yes" : "no");
  return same ? 0 : 1;
}

void usage() {
  std::cerr << "usage: taplab_bench scenes\n"
               "       taplab_bench restitution\n"
               "       taplab_bench prepare SCENE OUT_DIR\n"
               "       taplab_bench run SCENE STEPS [--dir DIR] [--dump FILE] [--drag A] [--threads N] [--isa baseline|avx2|avx512]\n"
               "       taplab_bench lockstep SCENE STEPS [--dir DIR] [--copies N]\n"
               "       taplab_bench compare SCENE TAPLAB_DUMP LAMMPS_DUMP\n";
}

}  // namespace

int main(int argc, char** argv) {
  try {
    const std::vector<std::string> args(argv + 1, argv + argc);
    if (args.size() == 1 && args[0] == "scenes") return cmd_scenes();
    if (args.size() == 1 && args[0] == "restitution") return cmd_restitution();
    if (args.size() == 3 && args[0] == "prepare") return cmd_prepare(args[1], args[2]);
    if (args.size() >= 3 && args[0] == "run") {
      const long long steps = std::stoll(args[2]);
      if (steps < 0) throw std::runtime_error("STEPS must be >= 0");
      std::filesystem::path dir = ".";
      std::string dump;
      double drag = -1;  // the scene's
      int threads = 1;
      for (std::size_t k = 3; k < args.size(); ++k) {
        if (args[k] == "--dir" && k + 1 < args.size()) dir = args[++k];
        else if (args[k] == "--dump" && k + 1 < args.size()) dump = args[++k];
        else if (args[k] == "--drag" && k + 1 < args.size()) {
          drag = std::stod(args[++k]);
          if (!(drag >= 0)) throw std::runtime_error("--drag must be >= 0");
        }
        else if (args[k] == "--threads" && k + 1 < args.size()) threads = std::stoi(args[++k]);
        else if (args[k] == "--isa" && k + 1 < args.size()) {
          const std::string isa = args[++k];
          bool known = false;
          for (auto i : {eng::KernelIsa::baseline, eng::KernelIsa::avx2, eng::KernelIsa::avx512})
            if (isa == eng::kernel_isa_name(i)) { eng::set_kernel_isa(i); known = true; }
          if (!known) throw std::runtime_error("--isa must be baseline, avx2 or avx512");
        }
        else { usage(); return 2; }
      }
      return cmd_run(args[1], steps, dir, dump, drag, threads);
    }
    if (args.size() >= 3 && args[0] == "lockstep") {
      const long long steps = std::stoll(args[2]);
      if (steps < 0) throw std::runtime_error("STEPS must be >= 0");
      std::filesystem::path dir = ".";
      int copies = 2;
      for (std::size_t k = 3; k < args.size(); ++k) {
        if (args[k] == "--dir" && k + 1 < args.size()) dir = args[++k];
        else if (args[k] == "--copies" && k + 1 < args.size()) copies = std::stoi(args[++k]);
        else { usage(); return 2; }
      }
      if (copies < 1 || copies > 256) throw std::runtime_error("--copies must be 1 .. 256");
      return cmd_lockstep(args[1], steps, dir, copies);
    }
    if (args.size() == 4 && args[0] == "compare") return cmd_compare(args[1], args[2], args[3]);
    usage();
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "taplab_bench: " << e.what() << '\n';
    return 1;
  }
}
