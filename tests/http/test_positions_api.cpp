// GET /v1/jobs/{id}/positions: the stored positions after a tap as extended XYZ, a LAMMPS dump
// and CSV, read back by the project's own readers (api/formats) to the stored bits, the dump's
// wrapped coordinates and image flags against the unwrapped ones, `taplab analyze` on both
// formats, every stored tap as a trajectory, the parameters' errors, and LAMMPS's own read_dump.
#include "api/formats/packing.hpp"
#include "api/formats/positions.hpp"
#include "api/scene_json.hpp"
#include "server/cli/analyze.hpp"
#include "tests/http/helpers.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace taplab::server::test {
namespace {

using api::formats::Packing;
using api::formats::read_frames;
using api::formats::read_packing;

class Positions : public ServiceTest {};
TAPLAB_ON_EVERY_BACKEND(Positions);

constexpr int kTaps = 3;
constexpr double kSide = 4.0;  // tiny_scene's base [cm]

std::string positions_path(std::int64_t job, const std::string& query) {
  return "/v1/jobs/" + std::to_string(job) + "/positions?" + query;
}

// Every grain's wrapped x and y in [0, L), image flags that give the unwrapped coordinates back
// to the rounding of one subtraction, z as stored, ids from 1 in the store's order.
void expect_dump_is(const Packing& dump, const std::vector<engine::Vec3>& stored) {
  ASSERT_EQ(dump.positions.size(), stored.size());
  ASSERT_EQ(dump.image.size(), stored.size());
  ASSERT_EQ(dump.id.size(), stored.size());
  const double eps = std::numeric_limits<double>::epsilon();
  for (std::size_t i = 0; i < stored.size(); ++i) {
    const engine::Vec3& w = dump.positions[i];
    EXPECT_EQ(dump.id[i], static_cast<long long>(i + 1));
    for (const auto& [wrapped, image, unwrapped] :
         {std::tuple{w.x, dump.image[i][0], stored[i].x}, std::tuple{w.y, dump.image[i][1], stored[i].y}}) {
      EXPECT_GE(wrapped, 0.0) << "grain " << i;
      EXPECT_LT(wrapped, kSide) << "grain " << i;
      EXPECT_LE(std::abs(wrapped + image * kSide - unwrapped), eps * std::max(std::abs(unwrapped), kSide))
          << "grain " << i;
    }
    EXPECT_EQ(dump.image[i][2], 0);
    EXPECT_TRUE(same_bits(w.z, stored[i].z)) << "grain " << i;
  }
}

TEST(PositionsFormat, WrappingKeepsTheUnwrappedCoordinateAndStaysInThePeriod) {
  const double eps = std::numeric_limits<double>::epsilon();
  for (const double x : {0.0, -0.0, 1.5, 4.0, -4.0, -1e-300, -1e-17, 3.9999999999999996, 12.25, -7.75,
                         1e6 + 0.1, -1e6 - 0.3}) {
    const api::formats::Wrapped w = api::formats::wrap(x, kSide);
    EXPECT_GE(w.x, 0.0) << x;
    EXPECT_LT(w.x, kSide) << x;
    EXPECT_FALSE(std::signbit(w.x)) << x;
    EXPECT_LE(std::abs(w.x + w.image * kSide - x), eps * std::max(std::abs(x), kSide)) << x;
  }
  EXPECT_EQ(api::formats::wrap(-7.75, kSide).image, -2);
  EXPECT_EQ(api::formats::wrap(12.25, kSide).image, 3);
}

TEST_P(Positions, EveryFormatReadsBackToTheStoredPositions) {
  LiveService svc(serve_options(1), fresh_location());
  const int port = svc.port();
  const std::int64_t id = submit(port, tiny_scene(kTaps));
  ASSERT_EQ(wait_ended(port, id, 120), "done");
  const auto opened = store::open_store(svc.db());
  const double radius = 0.5 * api::parse_scene(opened->job(id).value().scene_resolved).grains.diameter;
  std::vector<std::vector<engine::Vec3>> stored;
  for (int tap = 0; tap <= kTaps; ++tap) stored.push_back(opened->positions(id, 0, tap).value());
  ASSERT_EQ(stored[2].size(), 40u);

  // Extended XYZ, the default: the count, the cell, the stored bits, the radius.
  const Reply xyz = http_get(port, positions_path(id, "tap=2"));
  ASSERT_EQ(xyz.status, 200) << xyz.body;
  EXPECT_EQ(xyz.header("Content-Type"), "text/plain");
  EXPECT_EQ(xyz.header("Content-Disposition"),
            "attachment; filename=\"job-" + std::to_string(id) + "-r0-tap2.xyz\"");
  EXPECT_EQ(xyz.body.rfind("40\nLattice=\"4 0 0 0 4 0 0 0 ", 0), 0u) << xyz.body.substr(0, 200);
  EXPECT_NE(xyz.body.find("pbc=\"T T F\""), std::string::npos);
  EXPECT_NE(xyz.body.find("Properties=species:S:1:pos:R:3:radius:R:1"), std::string::npos);
  EXPECT_NE(xyz.body.find(" tap=2"), std::string::npos);
  const Packing from_xyz = read_packing(xyz.body);
  EXPECT_EQ(from_xyz.format, "extxyz");
  EXPECT_TRUE(same_points(from_xyz.positions, stored[2]));
  ASSERT_TRUE(from_xyz.lattice);
  EXPECT_EQ(from_xyz.lattice->x_lo, 0.0);
  EXPECT_EQ(from_xyz.lattice->x_hi, kSide);
  EXPECT_EQ(from_xyz.lattice->y_hi, kSide);
  EXPECT_EQ(from_xyz.lattice->z_lo, 0.0);
  double top = 0;
  for (const auto& x : stored[2]) top = std::max(top, x.z + radius);
  EXPECT_EQ(from_xyz.lattice->z_hi, top);  // the highest grain's top: the cell holds every grain
  ASSERT_EQ(from_xyz.radius.size(), 40u);
  for (double r : from_xyz.radius) EXPECT_TRUE(same_bits(r, radius));

  // CSV: grain,x,y,z, the stored bits.
  const Reply csv = http_get(port, positions_path(id, "tap=2&format=csv&realization=0"));
  ASSERT_EQ(csv.status, 200) << csv.body;
  EXPECT_EQ(csv.header("Content-Type"), "text/csv");
  EXPECT_EQ(csv.body.rfind("grain,x,y,z\n0,", 0), 0u);
  EXPECT_EQ(std::count(csv.body.begin(), csv.body.end(), '\n'), 41);
  EXPECT_TRUE(same_points(read_packing(csv.body).positions, stored[2]));

  // The LAMMPS dump: the tap as TIMESTEP, the same cell, wrapped positions with image flags.
  const Reply lammps = http_get(port, positions_path(id, "tap=2&format=lammps"));
  ASSERT_EQ(lammps.status, 200) << lammps.body;
  EXPECT_EQ(lammps.header("Content-Type"), "text/plain");
  EXPECT_NE(lammps.header("Content-Disposition").find(".dump\""), std::string::npos);
  EXPECT_NE(lammps.body.find("ITEM: BOX BOUNDS pp pp ff\n0 4\n0 4\n"), std::string::npos);
  EXPECT_NE(lammps.body.find("ITEM: ATOMS id type x y z ix iy iz radius\n"), std::string::npos);
  const Packing dump = read_packing(lammps.body);
  EXPECT_EQ(dump.timestep, 2);
  ASSERT_TRUE(dump.lattice);
  EXPECT_EQ(dump.lattice->z_lo, from_xyz.lattice->z_lo);
  EXPECT_EQ(dump.lattice->z_hi, from_xyz.lattice->z_hi);
  expect_dump_is(dump, stored[2]);

  // `taplab analyze` finds the same packing in both: the same Voronoi Phi and cells.
  analyze::Options o;
  o.observe = {"voronoi"};
  const analyze::Result a_xyz = analyze::analyze(from_xyz, o), a_dump = analyze::analyze(dump, o);
  const double phi = a_xyz.report.at("voronoi").at("phi").get<double>();
  EXPECT_GT(phi, 0.3);
  EXPECT_NEAR(a_dump.report.at("voronoi").at("phi").get<double>(), phi, 1e-12 * phi);
  ASSERT_EQ(a_dump.values.size(), a_xyz.values.size());
  for (std::size_t i = 0; i < a_xyz.values.at(0).size(); ++i)
    EXPECT_NEAR(a_dump.values[0][i], a_xyz.values[0][i], 1e-9 * a_xyz.values[0][i]) << i;

  // Every stored tap, as trajectories: a frame per tap in order, each the stored bits.
  const Reply all_xyz = http_get(port, positions_path(id, "taps=all"));
  ASSERT_EQ(all_xyz.status, 200) << all_xyz.body;
  EXPECT_EQ(all_xyz.header("Content-Disposition"),
            "attachment; filename=\"job-" + std::to_string(id) + "-r0.xyz\"");
  const std::vector<Packing> xyz_frames = read_frames(all_xyz.body);
  ASSERT_EQ(xyz_frames.size(), static_cast<std::size_t>(kTaps + 1));
  for (int tap = 0; tap <= kTaps; ++tap) {
    EXPECT_TRUE(same_points(xyz_frames[tap].positions, stored[tap])) << "tap " << tap;
    EXPECT_NE(all_xyz.body.find(" tap=" + std::to_string(tap) + "\n"), std::string::npos);
  }
  const Reply all_dump = http_get(port, positions_path(id, "taps=all&format=lammps"));
  ASSERT_EQ(all_dump.status, 200);
  const std::vector<Packing> dump_frames = read_frames(all_dump.body);
  ASSERT_EQ(dump_frames.size(), static_cast<std::size_t>(kTaps + 1));
  int wrapped = 0;  // grains outside the base, whose image flags are not 0
  for (int tap = 0; tap <= kTaps; ++tap) {
    EXPECT_EQ(dump_frames[tap].timestep, tap);
    expect_dump_is(dump_frames[tap], stored[tap]);
    for (const auto& image : dump_frames[tap].image) wrapped += image[0] != 0 || image[1] != 0;
  }
  EXPECT_GT(wrapped, 0) << "no grain of this run left the base: the wrapping went untested";
  const Reply all_csv = http_get(port, positions_path(id, "taps=all&format=csv"));
  ASSERT_EQ(all_csv.status, 200);
  EXPECT_EQ(all_csv.body.rfind("tap,grain,x,y,z\n0,0,", 0), 0u);
  EXPECT_EQ(std::count(all_csv.body.begin(), all_csv.body.end(), '\n'), 1 + 40 * (kTaps + 1));
  EXPECT_NE(all_csv.body.find("\n3,39,"), std::string::npos);
  // The header once; a reader that takes them all gets every tap's grains in order.
  const Packing csv_all = read_packing(all_csv.body);
  ASSERT_EQ(csv_all.positions.size(), 40u * (kTaps + 1));
  EXPECT_TRUE(same_points({csv_all.positions.end() - 40, csv_all.positions.end()}, stored[kTaps]));
}

TEST_P(Positions, BadParametersAreNamedAndMissingJobsAndTapsAre404) {
  LiveService svc(serve_options(1), fresh_location());
  const int port = svc.port();
  const std::int64_t id = submit(port, tiny_scene(1));
  ASSERT_EQ(wait_ended(port, id, 120), "done");
  for (const auto& [query, names] : std::vector<std::pair<std::string, std::string>>{
           {"", "tap is required"},
           {"tap=x", "tap must be a whole number"},
           {"tap=-1", "tap must be in [0, 1]"},
           {"tap=2", "tap must be in [0, 1]"},
           {"tap=1&taps=all", "tap and taps=all"},
           {"taps=some", "taps must be 'all'"},
           {"tap=0&format=pdb", "format must be one of xyz, lammps, csv"},
           {"tap=0&realization=1", "realization must be in [0, 1)"},
           {"tap=0&realization=r", "realization must be a whole number"}}) {
    const Reply r = http_get(port, positions_path(id, query));
    EXPECT_EQ(r.status, 400) << query << ": " << r.body;
    EXPECT_EQ(r.doc.value("error", ""), "bad parameter") << query;
    EXPECT_NE(r.doc.value("detail", "").find(names), std::string::npos) << query << ": " << r.body;
  }
  const Reply unknown = http_get(port, positions_path(id + 1000, "tap=0"));
  EXPECT_EQ(unknown.status, 404);
  EXPECT_EQ(unknown.doc.value("error", ""), "no such job");

  // A job no worker has run yet: its taps are not stored (404, as other routes answer a tap
  // without results).
  LiveService idle(serve_options(0), fresh_location());
  const std::int64_t queued = submit(idle.port(), tiny_scene(2));
  for (const std::string query : {"tap=1", "taps=all&format=lammps"}) {
    const Reply r = http_get(idle.port(), positions_path(queued, query));
    EXPECT_EQ(r.status, 404) << query << ": " << r.body;
    EXPECT_EQ(r.doc.value("error", ""), "no positions") << query;
    EXPECT_NE(r.doc.value("detail", "").find("realization 0 of job " + std::to_string(queued)),
              std::string::npos) << r.body;
  }
}

// The LAMMPS executable on PATH (Debian's lammps package installs `lmp`), or "".
std::string lammps_binary() {
  const char* path = std::getenv("PATH");
  std::stringstream dirs(path ? path : "");
  for (std::string dir; std::getline(dirs, dir, ':');) {
    const std::filesystem::path p = std::filesystem::path(dir) / "lmp";
    if (!dir.empty() && access(p.c_str(), X_OK) == 0) return p.string();
  }
  return "";
}

// LAMMPS's own read_dump takes the dump: its atoms, written back by LAMMPS with their image
// flags, are the stored grains.
TEST_P(Positions, LammpsReadsTheDump) {
  const std::string lmp = lammps_binary();
  if (lmp.empty()) GTEST_SKIP() << "no lmp (LAMMPS) on PATH";
  LiveService svc(serve_options(1), fresh_location());
  const int port = svc.port();
  const std::int64_t id = submit(port, tiny_scene(2));
  ASSERT_EQ(wait_ended(port, id, 120), "done");
  const Reply dump = http_get(port, positions_path(id, "tap=2&format=lammps"));
  ASSERT_EQ(dump.status, 200) << dump.body;
  const std::vector<engine::Vec3> stored = store::open_store(svc.db())->positions(id, 0, 2).value();
  const TempDir& dir = svc.dir();
  write_text(dir.file("positions.dump"), dump.body);
  const Packing ours = read_packing(dump.body);
  write_text(dir.file("in.read"),
             "units cgs\natom_style sphere\nboundary p p f\n"
             "region box block 0 4 0 4 " + std::to_string(ours.lattice->z_lo) + " " +
                 std::to_string(ours.lattice->z_hi) + "\ncreate_box 1 box\n"
             "read_dump " + dir.file("positions.dump") + " 2 x y z ix iy iz box yes add keep\n"
             "print \"atoms read: $(count(all))\"\n"
             "write_dump all custom " + dir.file("back.dump") +
                 " id x y z ix iy iz modify sort id format float %.17g\n");
  Child run({lmp, "-in", dir.file("in.read"), "-log", "none"}, dir.file("lammps.out"));
  const auto status = run.wait_exit(120);
  ASSERT_TRUE(status && WIFEXITED(*status) && WEXITSTATUS(*status) == 0) << run.log();
  EXPECT_NE(run.log().find("atoms read: 40"), std::string::npos) << run.log();
  const Packing back = read_packing(read_text(dir.file("back.dump")));
  ASSERT_EQ(back.positions.size(), stored.size());
  ASSERT_EQ(back.lattice->x_hi, kSide);
  expect_dump_is(back, stored);
}

}  // namespace
}  // namespace taplab::server::test
