// `taplab analyze` (its readers are tested in tests/api/test_formats.cpp): the per-grain CSV (a
// simple-cubic packing has every Voronoi cell a^3; header and row order exact), the contact
// analysis of a lattice, series of frames, and errors that name the line.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <numbers>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/random.hpp"
#include "server/cli/analyze.hpp"
#include "tests/common/input_error.hpp"

using namespace taplab::server::analyze;
using taplab::engine::Vec3;
using nlohmann::json;

namespace {

std::string shortest(double v) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, r.ptr);
}

// Simple cubic of spacing a, n x n x layers, sites at origin + (i + 1/2, j + 1/2, k + 1/2) a, in a
// scrambled (but fixed) order so that input order is not lattice order.
std::vector<Vec3> simple_cubic(int n, int layers, double a, Vec3 origin) {
  std::vector<Vec3> x;
  for (int k = 0; k < layers; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i)
        x.push_back({origin.x + (i + 0.5) * a, origin.y + (j + 0.5) * a, origin.z + (k + 0.5) * a});
  std::vector<Vec3> scrambled;
  const std::size_t m = x.size();
  for (std::size_t s = 0; s < m; ++s) scrambled.push_back(x[(s * 7 + 3) % m]);  // 7 coprime to m
  return scrambled;
}

std::string plain_text(const std::vector<Vec3>& x) {
  std::string t = "# a simple-cubic packing\n";
  for (const auto& p : x) t += shortest(p.x) + " " + shortest(p.y) + " " + shortest(p.z) + "\n";
  return t;
}

std::vector<std::vector<std::string>> csv_rows(const std::string& csv) {
  std::vector<std::vector<std::string>> rows;
  std::istringstream in(csv);
  std::string line;
  while (std::getline(in, line)) {
    std::vector<std::string> cells;
    std::size_t i = 0;
    for (;;) {
      const std::size_t c = line.find(',', i);
      cells.push_back(line.substr(i, c == std::string::npos ? std::string::npos : c - i));
      if (c == std::string::npos) break;
      i = c + 1;
    }
    rows.push_back(cells);
  }
  return rows;
}

using taplab::test::input_error;

Options observe(std::vector<std::string> names, std::optional<Box> box = std::nullopt) {
  Options o;
  o.observe = std::move(names);
  o.box = box;
  return o;
}

struct TempFile {
  std::filesystem::path path;
  explicit TempFile(const std::string& name, const std::string& text = "")
      : path(std::filesystem::temp_directory_path() /
             ("taplab-test-analyze-" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()) +
              "-" + name)) {
    if (!text.empty()) std::ofstream(path, std::ios::binary) << text;
  }
  ~TempFile() { std::filesystem::remove(path); }
};

// Runs the command with stdout and stderr captured.
int run(const std::vector<std::string>& args, std::string& out, std::string& err) {
  std::ostringstream o, e;
  auto* old_out = std::cout.rdbuf(o.rdbuf());
  auto* old_err = std::cerr.rdbuf(e.rdbuf());
  int rc = -1;
  try {
    rc = analyze_command(args);
  } catch (...) {
    std::cout.rdbuf(old_out);
    std::cerr.rdbuf(old_err);
    throw;
  }
  std::cout.rdbuf(old_out);
  std::cerr.rdbuf(old_err);
  out = o.str();
  err = e.str();
  return rc;
}

}  // namespace

// --- reading ---------------------------------------------------------------------------------

TEST(ReadPacking, AnalyzesOwnPerGrainCsvReadsBackExactly) {
  const auto x = simple_cubic(3, 2, 1.1, {0.25, -0.5, 0.0});
  const Packing p = read_packing(plain_text(x));
  const Box box{0.25, 3.55, -0.5, 2.8, 0, 2.2};
  const Result r = analyze(p, observe({"voronoi"}, box));
  const Packing back = read_packing(per_grain_csv(p, r));
  EXPECT_EQ(back.format, "csv");
  EXPECT_EQ(back.positions, p.positions);  // the shortest round trip: the same bits
  const Result again = analyze(back, observe({"voronoi"}, box));
  ASSERT_EQ(again.values.size(), r.values.size());
  EXPECT_EQ(again.values, r.values);
}

TEST(ParseObservables, KnownNamesInRegistryOrder) {
  EXPECT_EQ(parse_observables("forces,voronoi"), (std::vector<std::string>{"voronoi", "forces"}));
  EXPECT_EQ(parse_observables("gr,gr"), (std::vector<std::string>{"gr"}));
  try {
    parse_observables("voronoi,rdf");
    FAIL() << "no error";
  } catch (const std::invalid_argument& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("unknown observable 'rdf'"), std::string::npos) << what;
    EXPECT_NE(what.find("known: voronoi, gr, forces"), std::string::npos) << what;
  }
  EXPECT_THROW(parse_observables("voronoi,"), std::invalid_argument);
}

// --- analysis ------------------------------------------------------------------------------------

TEST(Analyze, SimpleCubicCellsAreACubeEachInTheCsv) {
  const double a = 1.3;
  const int n = 4, layers = 3;
  const Vec3 origin{-2.0, 0.7, 5.0};
  const auto x = simple_cubic(n, layers, a, origin);
  const Packing p = read_packing(plain_text(x));
  const Box box{origin.x, origin.x + n * a, origin.y, origin.y + n * a, origin.z, origin.z + layers * a};
  const Result r = analyze(p, observe({"voronoi"}, box));
  const std::string csv = per_grain_csv(p, r);
  const auto rows = csv_rows(csv);
  ASSERT_EQ(rows.size(), x.size() + 1);
  EXPECT_EQ(csv.substr(0, csv.find('\n')), "id,x,y,z,voronoi_volume");
  for (std::size_t i = 0; i < x.size(); ++i) {
    const auto& row = rows[i + 1];
    ASSERT_EQ(row.size(), 5u);
    EXPECT_EQ(row[0], std::to_string(i));
    // Input order and the coordinates as read, exactly.
    EXPECT_EQ(std::stod(row[1]), x[i].x);
    EXPECT_EQ(std::stod(row[2]), x[i].y);
    EXPECT_EQ(std::stod(row[3]), x[i].z);
    EXPECT_NEAR(std::stod(row[4]), a * a * a, 1e-9 * a * a * a) << "grain " << i;
  }
  const auto& v = r.report.at("voronoi");
  EXPECT_NEAR(v.at("mean").get<double>(), a * a * a, 1e-9);
  EXPECT_NEAR(v.at("sigma").get<double>(), 0, 1e-9);
  EXPECT_NEAR(v.at("sum_of_cells").get<double>(), v.at("box_volume").get<double>(), 1e-9);
  EXPECT_EQ(r.report.at("input").at("grains").get<int>(), n * n * layers);
  EXPECT_EQ(r.report.at("box").at("side").get<double>(), n * a);
}

TEST(Analyze, WallsAtThePackReplaceAFarBoxTop) {
  // Simple cubic, spacing a = d, under a box 100 a high (a simulation box far above its pack).
  const double a = 1.25;
  const int n = 3, layers = 4;
  const Vec3 origin{0, 0, 2 * a};
  const auto x = simple_cubic(n, layers, a, origin);
  const Packing p = read_packing(plain_text(x));
  Options o = observe({"voronoi"}, Box{0, n * a, 0, n * a, 0, 100 * a});
  o.diameter = a;
  o.walls = Walls{true, 0, 0};
  const Result r = analyze(p, o);
  // The walls: the lowest grain's bottom, d above the highest grain's centre.
  const auto& box = r.report.at("box");
  EXPECT_DOUBLE_EQ(box.at("z_lo").get<double>(), origin.z);
  EXPECT_DOUBLE_EQ(box.at("z_hi").get<double>(), origin.z + (layers - 0.5) * a + a);
  EXPECT_NE(box.at("z_source").get<std::string>().find("--walls pack"), std::string::npos);
  EXPECT_EQ(box.at("side").get<double>(), n * a);  // x and y from the box as given
  // So every cell is a^3 but the top layer's, which reaches the wall d above its centres.
  ASSERT_EQ(r.columns.at(0), "voronoi_volume");
  for (std::size_t i = 0; i < x.size(); ++i) {
    const bool top = x[i].z > origin.z + (layers - 1) * a;
    EXPECT_NEAR(r.values[0][i], (top ? 1.5 : 1.0) * a * a * a, 1e-9 * a * a * a) << "grain " << i;
  }
  // Walls given as numbers are the box's z extent, exactly.
  Options w = observe({"voronoi"}, Box{0, n * a, 0, n * a, 0, 100 * a});
  w.walls = Walls{false, origin.z - 0.5 * a, origin.z + layers * a};
  const Result rw = analyze(p, w);
  const Result rb = analyze(p, observe({"voronoi"}, Box{0, n * a, 0, n * a, origin.z - 0.5 * a, origin.z + layers * a}));
  EXPECT_EQ(rw.values, rb.values);
  EXPECT_EQ(rw.report.at("box").at("z_source"), "--walls");
  // Walls that cut the pack are refused like a box that does.
  Options cut = w;
  cut.walls = Walls{false, origin.z, origin.z + 2 * a};
  EXPECT_NE(std::string(input_error([&] { analyze(p, cut); }).what()).find("outside the box's walls"),
            std::string::npos);
}

TEST(Analyze, ARectangularBaseHoldingTheSquareOneTwiceGivesTheSameGrains) {
  // A jittered 4 x 4 x 4 packing on a square base of side 4, and the same packing twice over on a
  // 4 x 8 (or 8 x 4) base: a periodic copy side by side is the same infinite packing, so every
  // grain's Voronoi cell, contacts and compression are its original's; the contacts double, and
  // g(r) only moves by the finite-N density of its partners: rho = (P - 1)/V against (2P - 1)/(2V).
  taplab::engine::Random rng(11);
  std::vector<Vec3> x;
  for (int k = 0; k < 4; ++k)
    for (int j = 0; j < 4; ++j)
      for (int i = 0; i < 4; ++i)
        x.push_back({i + 0.5 + rng.uniform(-0.08, 0.08), j + 0.5 + rng.uniform(-0.08, 0.08),
                     k + 0.5 + rng.uniform(-0.08, 0.08)});
  const std::size_t n = x.size();
  Options o = observe({"voronoi", "gr", "forces"}, Box{0, 4, 0, 4, 0, 4});
  o.diameter = 1.02;  // some lattice neighbours touch
  o.slab = std::pair{0.8, 3.2};
  const Result one = analyze(read_packing(plain_text(x)), o);
  EXPECT_EQ(one.report.at("box").at("side").get<double>(), 4.0);
  for (int axis : {0, 1}) {
    std::vector<Vec3> twice;
    for (const Vec3& p : x) {
      twice.push_back(p);
      twice.push_back(axis == 0 ? Vec3{p.x + 4, p.y, p.z} : Vec3{p.x, p.y + 4, p.z});
    }
    Options o2 = o;
    o2.box = axis == 0 ? Box{0, 8, 0, 4, 0, 4} : Box{0, 4, 0, 8, 0, 4};
    const Result two = analyze(read_packing(plain_text(twice)), o2);
    const auto& box = two.report.at("box");
    EXPECT_EQ(box.at("side_x").get<double>(), axis == 0 ? 8.0 : 4.0);
    EXPECT_EQ(box.at("side_y").get<double>(), axis == 0 ? 4.0 : 8.0);
    EXPECT_FALSE(box.contains("side"));
    ASSERT_EQ(two.columns, one.columns);
    for (std::size_t c = 0; c < one.columns.size(); ++c)
      for (std::size_t i = 0; i < n; ++i)
        for (std::size_t copy : {2 * i, 2 * i + 1})
          ASSERT_NEAR(two.values[c][copy], one.values[c][i], 1e-9 * std::abs(one.values[c][i]))
              << one.columns[c] << " grain " << i << " copy " << copy << " axis " << axis;
    const auto& v1 = one.report.at("voronoi");
    const auto& v2 = two.report.at("voronoi");
    EXPECT_NEAR(v2.at("mean").get<double>(), v1.at("mean").get<double>(), 1e-12);
    EXPECT_NEAR(v2.at("sum_of_cells").get<double>(), 2 * 64.0, 1e-9);
    EXPECT_EQ(v2.at("box_volume").get<double>(), 2 * 64.0);
    const auto& f1 = one.report.at("forces");
    const auto& f2 = two.report.at("forces");
    EXPECT_GT(f1.at("contacts").get<int>(), 20);
    EXPECT_EQ(f2.at("contacts").get<int>(), 2 * f1.at("contacts").get<int>());
    const auto& g1 = one.report.at("gr");
    const auto& g2 = two.report.at("gr");
    ASSERT_EQ(g1.at("r_max").get<double>(), 2.0);  // half the shorter side
    ASSERT_EQ(g2.at("r_max").get<double>(), 2.0);
    const double P = g1.at("partners").get<double>();
    ASSERT_EQ(g2.at("partners").get<double>(), 2 * P);
    const auto a1 = g1.at("g").get<std::vector<double>>(), a2 = g2.at("g").get<std::vector<double>>();
    const auto p1 = g1.at("pairs").get<std::vector<double>>(), p2 = g2.at("pairs").get<std::vector<double>>();
    ASSERT_EQ(a1.size(), a2.size());
    int compared = 0;
    for (std::size_t b = 0; b < a1.size(); ++b) {
      EXPECT_EQ(p2[b], 2 * p1[b]) << "bin " << b;
      if (!std::isfinite(a1[b]) || a1[b] == 0) continue;
      EXPECT_NEAR(a2[b] / a1[b], 2 * (P - 1) / (2 * P - 1), 1e-12) << "bin " << b;
      ++compared;
    }
    EXPECT_GT(compared, 10);
  }
}

TEST(Analyze, ALammpsDumpOrDataFileGivesTheCellsOfTheSamePackingAsPlainRows) {
  const auto x = simple_cubic(3, 3, 1.0, {0, 0, 0});
  std::string dump = "ITEM: TIMESTEP\n42\nITEM: NUMBER OF ATOMS\n" + std::to_string(x.size()) +
                     "\nITEM: BOX BOUNDS pp pp ff\n0 3\n0 3\n0 3\nITEM: ATOMS id type x y z\n";
  for (std::size_t i = 0; i < x.size(); ++i)
    dump += std::to_string(i + 1) + " 1 " + shortest(x[i].x) + " " + shortest(x[i].y) + " " + shortest(x[i].z) + "\n";
  const Result from_dump = analyze(read_packing(dump), observe({"voronoi"}));  // the dump's box
  const Result from_rows = analyze(read_packing(plain_text(x)), observe({"voronoi"}, Box{0, 3, 0, 3, 0, 3}));
  EXPECT_EQ(from_dump.values, from_rows.values);
  for (double v : from_dump.values.at(0)) EXPECT_NEAR(v, 1.0, 1e-12);
  EXPECT_EQ(from_dump.report.at("input").at("format"), "lammps-dump");
  std::string data = "LAMMPS data file\n\n" + std::to_string(x.size()) +
                     " atoms\n\n0 3 xlo xhi\n0 3 ylo yhi\n0 3 zlo zhi\n\nAtoms # atomic\n\n";
  for (std::size_t i = 0; i < x.size(); ++i)
    data += std::to_string(i + 1) + " 1 " + shortest(x[i].x) + " " + shortest(x[i].y) + " " + shortest(x[i].z) + " 0 0 0\n";
  const Result from_data = analyze(read_packing(data), observe({"voronoi"}));  // the header's box
  EXPECT_EQ(from_data.values, from_rows.values);
}

TEST(Analyze, FrozenTypesAreGeneratorsButNeitherBulkNorContacts) {
  // A LAMMPS floor: the bottom layer of a simple-cubic pack of touching grains as type 2.
  const auto x = simple_cubic(3, 3, 1.0, {0, 0, 0});
  std::string data = "LAMMPS data file\n\n" + std::to_string(x.size()) +
                     " atoms\n\n0 3 xlo xhi\n0 3 ylo yhi\n0 3 zlo zhi\n\nAtoms # atomic\n\n";
  for (std::size_t i = 0; i < x.size(); ++i)
    data += std::to_string(i + 1) + (x[i].z < 1 ? " 2 " : " 1 ") + shortest(x[i].x) + " " + shortest(x[i].y) +
            " " + shortest(x[i].z) + "\n";
  const Packing p = read_packing(data);
  Options o = observe({"voronoi", "forces"});
  o.diameter = 1.01;
  const Result all = analyze(p, o);
  o.frozen_types = {"2"};
  const Result floor = analyze(p, o);
  EXPECT_EQ(floor.report.at("input").at("frozen").get<int>(), 9);
  EXPECT_EQ(floor.report.at("bulk").at("grains").get<int>(), 18);
  EXPECT_EQ(floor.values.at(0), all.values.at(0));  // every grain still a generator
  // 3 x 3 x 3 touching grains, periodic in x and y: 2 x 27 in-plane contacts and 2 x 9 vertical
  // ones; frozen-frozen pairs (the floor's own 18 in-plane) are none.
  EXPECT_EQ(all.report.at("forces").at("contacts").get<int>(), 54 + 18);
  EXPECT_EQ(floor.report.at("forces").at("contacts").get<int>(), 54 + 18 - 18);
  o.frozen_types = {"3"};
  EXPECT_NE(std::string(input_error([&] { analyze(p, o); }).what()).find("no grain has any of the types"),
            std::string::npos);
  o.box = Box{0, 3, 0, 3, 0, 3};
  EXPECT_NE(std::string(input_error([&] { analyze(read_packing(plain_text(x)), o); }).what()).find("no species or type column"),
            std::string::npos);
}

TEST(Analyze, UnwrappedCoordinatesAreWrappedAndReportedAsRead) {
  const double a = 1.0;
  auto x = simple_cubic(3, 2, a, {0, 0, 0});
  x[0].x += 3 * 3;  // three periods away
  x[1].y -= 3;
  const Packing p = read_packing(plain_text(x));
  const Result r = analyze(p, observe({"voronoi"}, Box{0, 3, 0, 3, 0, 2}));
  for (double v : r.values.at(0)) EXPECT_NEAR(v, 1.0, 1e-9);
  const auto rows = csv_rows(per_grain_csv(p, r));
  EXPECT_EQ(std::stod(rows[1][1]), x[0].x);
  EXPECT_EQ(std::stod(rows[2][2]), x[1].y);
  bool noted = false;
  for (const auto& note : r.report.at("notes")) noted |= note.get<std::string>().find("2 grains lie outside") == 0;
  EXPECT_TRUE(noted) << r.report.at("notes").dump();
}

TEST(Analyze, ContactsOfACompressedLattice) {
  // Simple cubic at spacing a with d = 1.01 a: every lattice neighbour is a contact of overlap
  // 0.01 a. Walls carry no contacts, so the bottom and top layers have 5, the middle one 6.
  const double a = 1.0, d = 1.01, kn = 1000;
  const int n = 4, layers = 3;
  const auto x = simple_cubic(n, layers, a, {0, 0, 0});
  const Packing p = read_packing(plain_text(x));
  Options o = observe({"forces", "voronoi", "gr"}, Box{0, n * a, 0, n * a, 0, layers * a});
  o.diameter = d;
  o.stiffness = kn;
  const Result r = analyze(p, o);
  EXPECT_EQ(r.columns, (std::vector<std::string>{"voronoi_volume", "compression", "coordination"}));
  const std::string csv = per_grain_csv(p, r);
  EXPECT_EQ(csv.substr(0, csv.find('\n')), "id,x,y,z,voronoi_volume,compression,coordination");
  const double f = kn * (d - a);
  for (std::size_t i = 0; i < x.size(); ++i) {
    const bool middle = std::abs(x[i].z - 1.5 * a) < 1e-9;
    EXPECT_EQ(r.values[2][i], middle ? 6 : 5) << i;
    EXPECT_NEAR(r.values[1][i], (middle ? 6 : 5) * f, 1e-9 * f) << i;
  }
  const auto& forces = r.report.at("forces");
  // 3 in-plane bonds per grain (x, y periodic) plus the 2 layers' vertical bonds.
  EXPECT_EQ(forces.at("contacts").get<int>(), n * n * layers * 2 + n * n * (layers - 1));
  EXPECT_NEAR(forces.at("mean_force").get<double>(), f, 1e-9 * f);
  EXPECT_NEAR(forces.at("coordination").at("mean").get<double>(), (5 + 6 + 5) / 3.0, 1e-12);
  // g(r): nothing closer than a, the first neighbours at a.
  const auto& gr = r.report.at("gr");
  const auto rr = gr.at("r").get<std::vector<double>>();
  const auto pairs = gr.at("pairs").get<std::vector<double>>();
  for (std::size_t b = 0; b < rr.size(); ++b)
    if (rr[b] < 0.95 * a) {
      EXPECT_EQ(pairs[b], 0) << rr[b];
    }
  double first = 0;
  for (std::size_t b = 0; b < rr.size(); ++b)
    if (std::abs(rr[b] - a) < 0.05 * a) first += pairs[b];
  EXPECT_EQ(first, n * n * (4 * layers + 2 * (layers - 1)));  // bonds counted from both ends
}

TEST(Analyze, FrozenGrainsAreGeneratorsButNotBulk) {
  // Extended XYZ with the bottom layer frozen: all cells are a^3, statistics over the others.
  const double a = 1.0;
  const auto x = simple_cubic(3, 3, a, {0, 0, 0});
  std::string t = std::to_string(x.size()) +
                  "\nLattice=\"3 0 0 0 3 0 0 0 3\" Properties=species:S:1:pos:R:3:frozen:I:1 pbc=\"T T F\"\n";
  int frozen = 0;
  for (const auto& p : x) {
    const bool f = p.z < a;
    frozen += f;
    t += std::string(f ? "F " : "G ") + shortest(p.x) + " " + shortest(p.y) + " " + shortest(p.z) +
         (f ? " 1\n" : " 0\n");
  }
  const Packing p = read_packing(t);
  Options o = observe({"voronoi", "forces"});
  o.diameter = 1.001;
  const Result r = analyze(p, o);
  EXPECT_EQ(r.report.at("box").at("source"), "Lattice=");
  EXPECT_EQ(r.report.at("input").at("frozen").get<int>(), frozen);
  EXPECT_EQ(r.report.at("voronoi").at("grains").get<int>(), 27 - frozen);
  EXPECT_EQ(r.report.at("voronoi").at("generators").get<int>(), 27);
  for (double v : r.values.at(0)) EXPECT_NEAR(v, 1.0, 1e-9);
  // A frozen grain's coordination counts its mobile partners only: 1 (the grain above).
  for (std::size_t i = 0; i < x.size(); ++i)
    if (x[i].z < a) {
      EXPECT_EQ(r.values.at(2)[i], 1) << i;
    }
}

TEST(Analyze, TheSlabSelectsTheBulkAndTheContacts) {
  const auto x = simple_cubic(4, 5, 1.0, {0, 0, 0});
  const Packing p = read_packing(plain_text(x));
  Options o = observe({"voronoi", "forces"}, Box{0, 4, 0, 4, 0, 5});
  o.diameter = 1.01;
  o.slab = std::pair{1.2, 3.8};  // layers at z = 1.5, 2.5, 3.5
  const Result r = analyze(p, o);
  EXPECT_EQ(r.report.at("bulk").at("grains").get<int>(), 48);
  EXPECT_EQ(r.report.at("voronoi").at("grains").get<int>(), 48);
  // Contact points strictly inside: the in-plane ones of 3 layers, vertical ones at z = 2, 3.
  EXPECT_EQ(r.report.at("forces").at("in_slab").get<int>(), 3 * 32 + 2 * 16);
}

TEST(Analyze, ErrorsAboutThePacking) {
  const auto x = simple_cubic(2, 2, 1.0, {0, 0, 0});
  const Packing p = read_packing(plain_text(x));
  // No box.
  EXPECT_NE(std::string(input_error([&] { analyze(p, observe({"voronoi"})); }).what()).find("no box"),
            std::string::npos);
  // Boxes and grains that cannot make a periodic packing, each refused with a reason.
  auto refused = [&](const Packing& q, const Options& o, const char* because) {
    const std::string what = input_error([&] { analyze(q, o); }).what();
    EXPECT_NE(what.find(because), std::string::npos) << what;
  };
  refused(p, observe({"gr"}, Box{-1e308, 1e308, 0, 2, 0, 2}), "the box's extents overflow");
  {
    Options o = observe({"voronoi"}, Box{0, 2, 0, 2, 0, 2});
    o.diameter = 2.5;  // wider than the base: each grain would overlap its own image
    refused(p, o, "overlap their own periodic images");
  }
  {
    auto far = x;
    far[3].x = 1e300;
    refused(read_packing(plain_text(far)), observe({"voronoi"}, Box{0, 2, 0, 2, 0, 2}), "more than 2^20 periods");
  }
  // Grains that leave most of the box empty: too sparse on average (mean spacing 17 > 4 x 2), or
  // not on average but with 998 empty above them (the cells would need images without end).
  refused(p, observe({"voronoi"}, Box{0, 2, 0, 2, 0, 1e4}), "voronoi: 8 generator(s) are too sparse");
  refused(p, observe({"voronoi"}, Box{0, 2, 0, 2, 0, 1e3}), "leave so much of the box empty");
  // A grain outside the walls: its line (the comment is line 1, grain i is line i + 2).
  const InputError z = input_error([&] { analyze(p, observe({"voronoi"}, Box{0, 2, 0, 2, 0, 1.4})); });
  std::size_t high = 0;
  while (x[high].z < 1.4) ++high;
  EXPECT_EQ(z.line(), static_cast<int>(high) + 2);
  EXPECT_NE(std::string(z.what()).find("outside the box's walls [0, 1.4]"), std::string::npos) << z.what();
  // Coincident generators, also through the periodic image.
  const Packing twice = read_packing("0.5 0.5 0.5\n1.5 0.5 0.5\n2.5 0.5 0.5\n");
  const InputError c = input_error([&] { analyze(twice, observe({"voronoi"}, Box{0, 2, 0, 2, 0, 1})); });
  EXPECT_EQ(c.line(), 3);
  EXPECT_NE(std::string(c.what()).find("coincides with grain 0 (line 1) (x and y periodic)"),
            std::string::npos) << c.what();
  // Overlaps deeper than d/2 once the diameter is known.
  const Packing close = read_packing("0.5 0.5 0.5\n0.5 0.5 0.9\n");
  Options o = observe({"voronoi"}, Box{0, 2, 0, 2, 0, 1});
  EXPECT_NO_THROW(analyze(close, o));
  o.diameter = 1.0;
  const InputError ov = input_error([&] { analyze(close, o); });
  EXPECT_EQ(ov.line(), 2);
  EXPECT_NE(std::string(ov.what()).find("overlapping"), std::string::npos) << ov.what();
  // Radii that differ.
  const Packing poly = read_packing("2\nProperties=pos:R:3:radius:R:1\n0.5 0.5 0.5 0.5\n1.5 0.5 0.5 0.4\n");
  const InputError rad = input_error([&] { analyze(poly, observe({"voronoi"}, Box{0, 2, 0, 2, 0, 1})); });
  EXPECT_EQ(rad.line(), 4);
  EXPECT_NE(std::string(rad.what()).find("monodisperse"), std::string::npos) << rad.what();
  // Contacts need a base of at least two diameters.
  Options f = observe({"forces"}, Box{0, 2, 0, 2, 0, 2});
  f.diameter = 1.5;
  EXPECT_NE(std::string(input_error([&] { analyze(p, f); }).what()).find("less than 2 diameters"),
            std::string::npos);
  // A slab outside the box.
  Options s = observe({"voronoi"}, Box{0, 2, 0, 2, 0, 2});
  s.slab = std::pair{1.0, 3.0};
  EXPECT_NE(std::string(input_error([&] { analyze(p, s); }).what()).find("slab"), std::string::npos);
}

// --- the command ---------------------------------------------------------------------------------

// --- a dump's frames in turn --------------------------------------------------------------------

struct DumpRow {
  long long id;
  Vec3 x;
  std::array<int, 3> image{};
};

// One frame of a LAMMPS text dump, the rows in the order given, on a 4 x 4 base.
std::string dump_frame(long long step, const std::vector<DumpRow>& rows, bool images) {
  std::string t = "ITEM: TIMESTEP\n" + std::to_string(step) + "\nITEM: NUMBER OF ATOMS\n" +
                  std::to_string(rows.size()) + "\nITEM: BOX BOUNDS pp pp ff\n0 4\n0 4\n0 8\nITEM: ATOMS id x y z" +
                  (images ? " ix iy iz" : "") + "\n";
  for (const auto& r : rows) {
    t += std::to_string(r.id) + " " + shortest(r.x.x) + " " + shortest(r.x.y) + " " + shortest(r.x.z);
    if (images)
      for (int a : r.image) t += " " + std::to_string(a);
    t += "\n";
  }
  return t;
}

// Grains on straight lines at constant speed, written wrapped into the box, rows shuffled from
// frame to frame: frame f has grain i at start_i + f v_i.
std::string straight_lines(int frames, Vec3 v, bool images) {
  const double L = 4;
  std::string dump;
  for (int f = 0; f < frames; ++f) {
    std::vector<DumpRow> rows;
    for (int i = 0; i < 6; ++i) {
      const Vec3 start{0.5 + 0.6 * i, 0.3 + 0.55 * i, 1.0 + 0.9 * i};
      const Vec3 at = start + v * f * (1.0 + 0.1 * i);  // every grain its own speed, same direction
      const int ix = static_cast<int>(std::floor(at.x / L)), iy = static_cast<int>(std::floor(at.y / L));
      rows.push_back({100 + i, {at.x - ix * L, at.y - iy * L, at.z}, {ix, iy, 0}});
    }
    std::rotate(rows.begin(), rows.begin() + f % 6, rows.end());  // another row order each frame
    dump += dump_frame(1000 * f, rows, images);
  }
  return dump;
}

TEST(AnalyzeSeries, StraightLinesAcrossThePeriodicBoundary) {
  Options o = observe({"displacements"});
  o.diameter = 0.5;
  for (const bool images : {false, true}) {
    // 1.3 per frame in x: less than half the period, so the nearest image unwraps it too.
    const Vec3 v{1.3, -0.4, 0.1};
    const auto frames = read_frames(straight_lines(4, v, images));
    ASSERT_EQ(frames.size(), 4u);
    EXPECT_EQ(frames[3].timestep, 3000);
    const json r = analyze_series(frames, o);
    const auto& d = r.at("between_frames");
    EXPECT_EQ(d.at("unwrapping").get<std::string>().find("image flags") != std::string::npos, images);
    ASSERT_EQ(d.at("steps").size(), 3u);
    for (std::size_t k = 0; k < 3; ++k) {
      const auto& st = d.at("steps")[k];
      EXPECT_EQ(st.at("grains"), 6);
      // <dz> = v_z <1 + 0.1 i> / d, in units of d.
      EXPECT_NEAR(st.at("mean_dz").get<double>(), v.z * 1.25 / 0.5, 1e-12);
      // Straight lines: every grain's successive displacements are parallel.
      if (k == 0) EXPECT_FALSE(st.contains("mean_cos_alpha"));
      else EXPECT_NEAR(st.at("mean_cos_alpha").get<double>(), 1.0, 1e-12) << st.dump();
    }
    // MSD since the first frame grows as (frames)^2 for ballistic motion.
    const auto& since = d.at("since_first");
    const double m1 = since[0].at("msd").get<double>(), m3 = since[2].at("msd").get<double>();
    EXPECT_NEAR(m3 / m1, 9.0, 1e-9);
    double expected = 0;
    for (int i = 0; i < 6; ++i) expected += std::pow(1.0 + 0.1 * i, 2) * (v.x * v.x + v.y * v.y + v.z * v.z);
    EXPECT_NEAR(m1, expected / 6 / 0.25, 1e-9);
  }
  // 2.9 per frame: more than half the period. The image flags give it; the nearest image cannot.
  const Vec3 fast{2.9, 0, 0};
  const json with = analyze_series(read_frames(straight_lines(3, fast, true)), o);
  const double m = with.at("between_frames").at("since_first")[0].at("msd").get<double>();
  double expected = 0;
  for (int i = 0; i < 6; ++i) expected += std::pow(2.9 * (1.0 + 0.1 * i), 2);
  EXPECT_NEAR(m, expected / 6 / 0.25, 1e-9);
  const json without = analyze_series(read_frames(straight_lines(3, fast, false)), o);
  EXPECT_GT(std::abs(without.at("between_frames").at("since_first")[0].at("msd").get<double>() - m), 1.0);
}

TEST(AnalyzeSeries, EachFramesObservablesAndItsTimestep) {
  // A simple-cubic packing, then the same shifted by a whole cell: the same cells every frame.
  const double a = 1.0;
  std::vector<DumpRow> rows;
  long long id = 1;
  for (const auto& x : simple_cubic(4, 2, a, {0, 0, 0})) rows.push_back({id++, x});
  std::vector<DumpRow> moved = rows;
  for (auto& r : moved) r.x.x = std::fmod(r.x.x + a, 4.0);
  const std::string dump = dump_frame(0, rows, false) + dump_frame(10, moved, false);
  Options o = observe({"voronoi", "displacements"}, Box{0, 4, 0, 4, 0, 2});
  o.diameter = a;
  const json r = analyze_series(read_frames(dump), o);
  ASSERT_EQ(r.at("frames").size(), 2u);
  for (const auto& f : r.at("frames")) EXPECT_NEAR(f.at("voronoi").at("mean").get<double>(), 1.0, 1e-12);
  EXPECT_EQ(r.at("frames")[1].at("timestep"), 10);
  const auto& st = r.at("between_frames").at("steps")[0];
  EXPECT_EQ(st.at("from"), 0);
  EXPECT_EQ(st.at("to"), 10);
  EXPECT_NEAR(r.at("between_frames").at("since_first")[0].at("msd").get<double>(), 1.0, 1e-12);
  EXPECT_NEAR(st.at("mean_magnitude").get<double>(), 1.0, 1e-12);
  // The headline numbers side by side: Phi = (pi/6) d^3 over the cell a^3, the MSD from 0.
  const auto& series = r.at("series");
  EXPECT_EQ(series.at("timestep"), (json{0, 10}));
  for (const auto& phi : series.at("voronoi_phi")) EXPECT_NEAR(phi.get<double>(), std::numbers::pi / 6, 1e-12);
  EXPECT_EQ(series.at("msd").at(0), 0.0);
  EXPECT_NEAR(series.at("msd").at(1).get<double>(), 1.0, 1e-12);
  EXPECT_TRUE(series.at("mean_dz").at(0).is_null());
}

TEST(AnalyzeSeries, HeterogeneityOfAClusterOfFastGrainsOnARectangularBase) {
  // A 6 x 4 x 2 simple-cubic lattice of spacing d = 1 on a 6 x 4 base: 120 neighbour pairs
  // closer than 1.2 d (96 in the layers, 24 between them). Between the frames a 2 x 2 block of
  // the lower layer rises by 0.10, 0.09, 0.08, 0.07 d and one grain far from it by 0.05 d.
  std::vector<DumpRow> before, after;
  long long id = 1;
  for (int k = 0; k < 2; ++k)
    for (int j = 0; j < 4; ++j)
      for (int i = 0; i < 6; ++i) {
        const Vec3 x{i + 0.5, j + 0.5, k + 0.5};
        double rise = 1e-4 * static_cast<double>(id);  // slow, all different
        if (k == 0 && i < 2 && j < 2) rise = 0.10 - 0.01 * (2 * j + i);
        if (k == 1 && i == 4 && j == 2) rise = 0.05;
        before.push_back({id, x});
        after.push_back({id, x + Vec3{0, 0, rise}});
        ++id;
      }
  std::string dump = dump_frame(0, before, false) + dump_frame(1, after, false);
  // The dump_frame box is 4 x 4: put this one's 6 x 4 base in.
  for (std::size_t at = 0; (at = dump.find("BOX BOUNDS pp pp ff\n0 4\n", at)) != std::string::npos;)
    dump.replace(at, 24, "BOX BOUNDS pp pp ff\n0 6\n");
  Options o = observe({"heterogeneity"});
  o.diameter = 1.0;
  const json r = analyze_series(read_frames(dump), o);
  const auto& xi = r.at("between_frames").at("steps").at(0).at("xi");
  ASSERT_EQ(xi.size(), 4u);  // p = 1, 2, 5, 10 %
  for (const auto& e : xi) {
    const double p = e.at("p").get<double>();
    // n_p = max(2, round(48 p)): 2, 2, 2, 5. The two fastest are neighbours (1 pair); the five
    // fastest are the block (4 pairs) and the far grain.
    const int n_p = p < 0.1 ? 2 : 5, s_p = p < 0.1 ? 1 : 4;
    EXPECT_EQ(e.at("n"), 48);
    EXPECT_EQ(e.at("n_p"), n_p) << p;
    EXPECT_EQ(e.at("s_p"), s_p) << p;
    EXPECT_EQ(e.at("s_total"), 120);
    const double s_random = 120.0 * n_p * (n_p - 1) / (48.0 * 47.0);
    EXPECT_NEAR(e.at("xi").get<double>(), (s_p - s_random) / s_random, 1e-12) << p;
  }
  EXPECT_FALSE(r.at("between_frames").contains("since_first"));  // displacements were not asked
}

TEST(AnalyzeSeries, AnExtendedXyzTrajectoryMatchesGrainsByRow) {
  // Three frames as ASE or OVITO write them: count, header, rows in a fixed grain order; the
  // grains on straight lines, wrapped into a 4 x 4 base.
  std::string traj;
  for (int f = 0; f < 3; ++f) {
    traj += "3\nLattice=\"4 0 0 0 4 0 0 0 8\" Properties=species:S:1:pos:R:3 pbc=\"T T F\"\n";
    for (int i = 0; i < 3; ++i) {
      const double x = std::fmod(0.5 + i + 1.5 * f * (1 + i), 4.0);
      traj += "C " + shortest(x) + " " + shortest(1.0 + i) + " " + shortest(2.0 + 0.25 * f) + "\n";
    }
    if (f == 0) traj += "\n";  // a blank line between frames is allowed
  }
  const auto frames = read_frames(traj);
  ASSERT_EQ(frames.size(), 3u);
  EXPECT_EQ(frames[2].timestep, 2);           // frames numbered from 0
  EXPECT_EQ(frames[1].line.at(0), 9);         // line numbers of the whole file
  Options o = observe({"displacements"});
  o.diameter = 1.0;
  const json r = analyze_series(frames, o);
  const auto& b = r.at("between_frames");
  EXPECT_NE(b.at("matching").get<std::string>().find("row order"), std::string::npos);
  for (const auto& st : b.at("steps")) EXPECT_NEAR(st.at("mean_dz").get<double>(), 0.25, 1e-12);
  EXPECT_NEAR(b.at("steps")[1].at("mean_cos_alpha").get<double>(), 1.0, 1e-12);
  // One frame of it, by index or the last; an index beyond it is refused with the count.
  EXPECT_EQ(read_packing(traj, "1").positions.at(0), frames[1].positions.at(0));
  EXPECT_EQ(read_packing(traj, "last").positions.at(2), frames[2].positions.at(2));
  EXPECT_NE(std::string(input_error([&] { read_packing(traj, "3"); }).what()).find("3 XYZ frames"), std::string::npos);
  // A frame cut short is named, with the line of its count.
  const InputError cut = input_error([&] { read_frames(traj + "3\ncomment\nC 0 0 1\n"); });
  EXPECT_NE(std::string(cut.what()).find("frame 3: the count says 3 grains"), std::string::npos) << cut.what();
  EXPECT_EQ(cut.line(), 17);
}

TEST(AnalyzeSeries, ADumpsRowOrderDoesNotMatter) {
  // The same motion written with the rows in another order in every frame gives the same bits.
  const Vec3 v{0.7, 0.2, -0.1};
  const std::string shuffled = straight_lines(4, v, true);
  std::string sorted;
  for (const Packing& p : read_frames(shuffled)) {
    std::vector<DumpRow> rows;
    for (std::size_t k = 0; k < p.positions.size(); ++k) rows.push_back({p.id[k], p.positions[k], p.image[k]});
    std::sort(rows.begin(), rows.end(), [](const DumpRow& a, const DumpRow& b) { return a.id > b.id; });
    sorted += dump_frame(*p.timestep, rows, true);
  }
  Options o = observe({"displacements", "heterogeneity"});
  o.diameter = 0.5;
  const json a = analyze_series(read_frames(shuffled), o).at("between_frames");
  EXPECT_EQ(a.dump(), analyze_series(read_frames(sorted), o).at("between_frames").dump());
  // Not two empty answers: every frame step of the six grains, with the motion in it.
  ASSERT_EQ(a.at("steps").size(), 3u);
  for (const auto& st : a.at("steps")) {
    EXPECT_EQ(st.at("grains"), 6);
    EXPECT_NEAR(st.at("mean_dz").get<double>(), v.z * 1.25 / 0.5, 1e-12);
    EXPECT_TRUE(st.contains("xi")) << st.dump();
  }
  ASSERT_EQ(a.at("since_first").size(), 3u);
  EXPECT_GT(a.at("since_first")[0].at("msd").get<double>(), 0.0);
}

// A run that inserts and removes grains: the grains in every frame are followed, with the same
// numbers as a trajectory of those grains alone, and the others are counted as left out.
TEST(AnalyzeSeries, FollowsTheGrainsInEveryFrame) {
  const Vec3 v{0.3, -0.2, 0.1};
  const std::vector<Packing> lines = read_frames(straight_lines(4, v, true));
  std::string kept, changing;
  for (std::size_t f = 0; f < lines.size(); ++f) {
    const Packing& p = lines[f];
    std::vector<DumpRow> rows;
    for (std::size_t k = 0; k < p.positions.size(); ++k) rows.push_back({p.id[k], p.positions[k], p.image[k]});
    kept += dump_frame(*p.timestep, rows, true);
    // id 1000 is there at first and then removed; id 2000 is inserted in frame 1, 3000 in frame 2
    rows.insert(rows.begin(), DumpRow{f == 0 ? 1000 : 2000 + static_cast<long long>(f), {0.5, 0.5, 7.0}, {0, 0, 0}});
    changing += dump_frame(*p.timestep, rows, true);
  }
  Options o = observe({"displacements", "heterogeneity"});
  o.diameter = 0.5;
  const nlohmann::json a = analyze_series(read_frames(kept), o).at("between_frames");
  const nlohmann::json b = analyze_series(read_frames(changing), o).at("between_frames");
  EXPECT_EQ(a.at("steps").dump(), b.at("steps").dump());
  EXPECT_EQ(a.at("grains"), b.at("grains"));
  EXPECT_FALSE(a.contains("left_out"));
  EXPECT_EQ(b.at("left_out").at("grains"), static_cast<int>(lines.size()));  // 1000, 2001, 2002, ...
}

// --per-grain with --timestep all: every frame's table one after the other, each frame's rows the
// same numbers as that frame analysed alone.
TEST(AnalyzeSeries, PerGrainTableOfEveryFrame) {
  const std::string dump = straight_lines(3, Vec3{0.3, -0.2, 0.1}, true);
  const TempFile in("frames.dump", dump);
  const TempFile table("frames.csv", "");
  std::string out, err;
  ASSERT_EQ(run({in.path.string(), "--observe", "voronoi", "--timestep", "all", "--diameter", "0.5", "--per-grain",
                 table.path.string()}, out, err), 0) << err;
  const nlohmann::json rep = nlohmann::json::parse(out);
  EXPECT_EQ(rep.at("per_grain").at("file"), table.path.string());
  EXPECT_EQ(rep.at("per_grain").at("columns"),
            nlohmann::json({"frame", "timestep", "id", "x", "y", "z", "voronoi_volume"}));
  std::ifstream t(table.path);
  std::string line;
  std::getline(t, line);
  EXPECT_EQ(line, "frame,timestep,id,x,y,z,voronoi_volume");
  const std::vector<Packing> frames = read_frames(dump);
  Options o = observe({"voronoi"});
  o.diameter = 0.5;
  for (std::size_t f = 0; f < frames.size(); ++f) {
    const Packing& p = frames[f];
    std::istringstream alone(per_grain_csv(p, analyze(p, o)));
    std::string a;
    std::getline(alone, a);  // its header
    for (std::size_t i = 0; i < p.positions.size(); ++i) {
      ASSERT_TRUE(std::getline(t, line));
      ASSERT_TRUE(std::getline(alone, a));
      // frame, timestep, the dump's id; then x, y, z and the volume as that frame alone has them
      const std::string lead = std::to_string(f) + "," + std::to_string(*p.timestep) + "," + std::to_string(p.id[i]) + ",";
      EXPECT_EQ(line.substr(0, lead.size()), lead);
      EXPECT_EQ(line.substr(lead.size()), a.substr(a.find(',') + 1));
    }
  }
  EXPECT_FALSE(std::getline(t, line));
}

TEST(AnalyzeSeries, RefusesWhatItCannotMatch) {
  const auto said = [](const std::function<void()>& f) { return std::string(input_error(f).what()); };
  const std::vector<DumpRow> two{{1, {1, 1, 1}}, {2, {3, 3, 1}}};
  const std::vector<DumpRow> other{{1, {1, 1, 1}}, {3, {3, 3, 1}}};
  const std::vector<DumpRow> twice{{1, {1, 1, 1}}, {1, {3, 3, 1}}};
  const Options o = observe({"displacements"});
  EXPECT_NE(said([&] { analyze_series(read_frames(dump_frame(0, two, false)), o); }).find("two frames or more"),
            std::string::npos);
  const std::vector<DumpRow> none{{3, {1, 1, 1}}, {4, {3, 3, 1}}};
  EXPECT_NE(said([&] { analyze_series(read_frames(dump_frame(0, two, false) + dump_frame(1, none, false)), o); })
                .find("no id is in every frame"),
            std::string::npos);
  EXPECT_NE(said([&] { analyze_series(read_frames(dump_frame(0, twice, false) + dump_frame(1, two, false)), o); })
                .find("appears twice"),
            std::string::npos);
  const std::string no_id =
      "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS pp pp ff\n0 4\n0 4\n0 8\nITEM: ATOMS x y z\n1 1 1\n";
  EXPECT_NE(said([&] { analyze_series(read_frames(no_id + no_id), o); }).find("id column"), std::string::npos);
  EXPECT_NE(said([&] { read_frames("1 1 1\n"); }).find("this file is neither"), std::string::npos);
  // One packing has no displacements.
  EXPECT_NE(said([&] { analyze(read_packing(dump_frame(0, two, false)), o); }).find("--timestep all"),
            std::string::npos);
  std::string out, err;
  const TempFile in("series.dump", dump_frame(0, two, false) + dump_frame(1, two, false));
  // From standard input, as from a pipe.
  std::istringstream piped(dump_frame(0, two, false) + dump_frame(1, two, false));
  auto* old_in = std::cin.rdbuf(piped.rdbuf());
  const int piped_rc = run({"-", "--observe", "displacements", "--timestep", "all"}, out, err);
  std::cin.rdbuf(old_in);
  ASSERT_EQ(piped_rc, 0) << err;
  EXPECT_EQ(nlohmann::json::parse(out).at("input").at("file"), "(standard input)");
  ASSERT_EQ(run({in.path.string(), "--observe", "displacements", "--timestep", "all"}, out, err), 0) << err;
  const auto report = nlohmann::json::parse(out);
  EXPECT_EQ(report.at("input").at("frames"), 2);
  // --series-only: the arrays and each step's numbers, without the frames' reports and histograms.
  ASSERT_EQ(run({in.path.string(), "--observe", "voronoi,displacements", "--timestep", "all", "--series-only",
                 "--box", "0", "4", "0", "4", "0", "8"},
                out, err),
            0)
      << err;
  const auto compact = nlohmann::json::parse(out);
  EXPECT_FALSE(compact.contains("frames"));
  EXPECT_EQ(compact.at("series").at("timestep"), (json{0, 1}));
  EXPECT_FALSE(compact.at("between_frames").at("steps")[0].contains("p_dz"));
  EXPECT_TRUE(compact.at("between_frames").at("steps")[0].contains("mean_dz"));
  EXPECT_THROW(run({in.path.string(), "--observe", "voronoi", "--series-only"}, out, err), std::invalid_argument);
  EXPECT_EQ(report.at("between_frames").at("steps")[0].at("mean_magnitude"), 0.0);
}

// Hostile files: every reader, fed damaged copies of valid files (bytes replaced, deleted,
// duplicated, lines cut), ends with a packing or an InputError (or invalid_argument for a bad
// --timestep), never another exception or a crash; so does analyzing what was read.
TEST(AnalyzeFuzz, DamagedFilesEndInAnInputError) {
  const std::vector<DumpRow> rows{{1, {0.5, 0.5, 0.5}}, {2, {1.5, 0.5, 0.5}}, {3, {0.5, 1.5, 1.5}}};
  const std::vector<std::string> valid = {
      dump_frame(0, rows, true) + dump_frame(5, rows, true),
      "id,x,y,z,diameter,type\n0,0.5,0.5,0.5,1,a\n1,1.5,0.5,0.5,1,b\n",
      "2\nLattice=\"2 0 0 0 2 0 0 0 2\" Properties=species:S:1:pos:R:3:radius:R:1\nC 0.5 0.5 0.5 0.5\nC 1.5 1.5 1.5 0.5\n"
      "2\nLattice=\"2 0 0 0 2 0 0 0 2\" Properties=species:S:1:pos:R:3:radius:R:1\nC 0.6 0.5 0.5 0.5\nC 1.5 1.4 1.5 0.5\n",
      "LAMMPS data\n\n2 atoms\n1 atom types\n0 2 xlo xhi\n0 2 ylo yhi\n0 2 zlo zhi\n\nAtoms # sphere\n\n"
      "1 1 1 1 0.5 0.5 0.5\n2 1 1 1 1.5 1.5 1.5\n",
      "# plain\n0.5 0.5 0.5\n1.5 1.5 1.5\n"};
  const std::string alphabet = "0123456789.-+eE ,\n\t#\"=:xyzITEM";
  taplab::engine::Random rng(2026);
  Options o = observe({"voronoi", "displacements"}, Box{0, 2, 0, 2, 0, 2});
  Options oh = observe({"displacements", "heterogeneity"}, Box{0, 8, 0, 8, 0, 2});  // a base for xi_p
  int read = 0, refused = 0;
  for (const std::string& base : valid)
    for (int trial = 0; trial < 1000; ++trial) {
      std::string t = base;
      const int edits = 1 + static_cast<int>(rng.next() % 4);
      for (int e = 0; e < edits && !t.empty(); ++e) {
        const std::size_t at = rng.next() % t.size();
        switch (rng.next() % 4) {
          case 0: t[at] = alphabet[rng.next() % alphabet.size()]; break;
          case 1: t.erase(at, 1 + rng.next() % 8); break;
          case 2: t.insert(at, t.substr(at, 1 + rng.next() % 16)); break;
          case 3: t.resize(at); break;
        }
      }
      for (const char* step : {"", "last", "all", "all-xi"}) {
        try {
          if (std::string(step) == "all") {
            std::ostringstream table;  // the per-grain table of every frame too
            (void)analyze_series(read_frames(t), o, &table);
          } else if (std::string(step) == "all-xi") {
            (void)analyze_series(read_frames(t), oh);
          } else {
            const Packing p = read_packing(t, step);
            Options one = observe({"voronoi", "gr", "forces"});
            if (!p.lattice) one.box = Box{0, 2, 0, 2, 0, 2};
            (void)analyze(p, one);
          }
          ++read;
        } catch (const InputError&) {
          ++refused;
        } catch (const std::invalid_argument& e) {
          ++refused;  // a --timestep this file cannot have
        } catch (const std::exception& e) {
          ADD_FAILURE() << "not an InputError: " << e.what() << "\n--- input:\n" << t;
        }
      }
    }
  EXPECT_GT(read, 0);
  EXPECT_GT(refused, 0);
}

TEST(AnalyzeCommand, PrintsTheReportAndWritesTheCsv) {
  const auto x = simple_cubic(3, 2, 2.0, {0, 0, 0});
  const TempFile in("sc.txt", plain_text(x));
  const TempFile csv("sc.csv");
  std::string out, err;
  const int rc = run({in.path.string(), "--observe", "voronoi", "--box", "0", "6", "0", "6", "0", "4",
                      "--per-grain", csv.path.string(), "--diameter", "2"},
                     out, err);
  ASSERT_EQ(rc, 0) << err;
  const auto report = nlohmann::json::parse(out);
  EXPECT_NEAR(report.at("voronoi").at("mean").get<double>(), 8.0, 1e-9);
  EXPECT_EQ(report.at("per_grain").at("columns"),
            (nlohmann::json{"id", "x", "y", "z", "voronoi_volume"}));
  std::ifstream f(csv.path);
  const std::string text{std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
  const auto rows = csv_rows(text);
  ASSERT_EQ(rows.size(), x.size() + 1);
  EXPECT_EQ(rows[0], (std::vector<std::string>{"id", "x", "y", "z", "voronoi_volume"}));
  for (std::size_t i = 0; i < x.size(); ++i) {
    EXPECT_EQ(rows[i + 1][0], std::to_string(i));
    EXPECT_EQ(std::stod(rows[i + 1][3]), x[i].z);
    EXPECT_NEAR(std::stod(rows[i + 1][4]), 8.0, 1e-9);
  }
  // The same grains under a box 50 high: --walls pack puts the walls back at the pack (bottom
  // layer's bottom, d above the top layer's centres), and --walls Z Z where they are given.
  for (const std::vector<std::string>& walls :
       {std::vector<std::string>{"--walls", "pack"}, std::vector<std::string>{"--walls", "0", "5"}}) {
    std::vector<std::string> args{in.path.string(), "--observe", "voronoi", "--box", "0", "6", "0", "6",
                                  "0", "50", "--diameter", "2"};
    args.insert(args.end(), walls.begin(), walls.end());
    ASSERT_EQ(run(args, out, err), 0) << err;
    const auto r = nlohmann::json::parse(out);
    EXPECT_EQ(r.at("box").at("z_lo").get<double>(), 0.0);
    EXPECT_EQ(r.at("box").at("z_hi").get<double>(), 5.0);
    EXPECT_NEAR(r.at("voronoi").at("mean").get<double>(), 10.0, 1e-9);  // 8 and 12 (top layer)
  }
}

TEST(AnalyzeCommand, BadFilesExitTwoWithTheLine) {
  const TempFile in("bad.txt", "0 0 0.5\n1 1 0.5\n1 1 x\n");
  std::string out, err;
  EXPECT_EQ(run({in.path.string(), "--observe", "voronoi", "--box", "0", "2", "0", "2", "0", "1"}, out, err), 2);
  EXPECT_NE(err.find(in.path.string() + ": line 3: "), std::string::npos) << err;
  EXPECT_TRUE(out.empty());
  EXPECT_EQ(run({"/nonexistent/packing.xyz", "--observe", "voronoi"}, out, err), 2);
  EXPECT_NE(err.find("cannot read"), std::string::npos);
}

TEST(AnalyzeCommand, BadArgumentsThrow) {
  std::string out, err;
  EXPECT_THROW(run({"p.xyz"}, out, err), std::invalid_argument);  // no --observe
  EXPECT_THROW(run({"p.xyz", "--observe", "voronoi,nope"}, out, err), std::invalid_argument);
  EXPECT_THROW(run({"p.xyz", "--observe", "gr", "--box", "0", "1", "0", "1", "0"}, out, err),
               std::invalid_argument);
  EXPECT_THROW(run({"p.xyz", "--observe", "gr", "--diameter", "-1"}, out, err), std::invalid_argument);
  EXPECT_THROW(run({"p.xyz", "--observe", "gr", "--frobnicate"}, out, err), std::invalid_argument);
  EXPECT_THROW(run({"a.xyz", "b.xyz", "--observe", "gr"}, out, err), std::invalid_argument);
  EXPECT_THROW(run({"p.xyz", "--observe", "gr", "--walls"}, out, err), std::invalid_argument);
  EXPECT_THROW(run({"p.xyz", "--observe", "gr", "--walls", "0"}, out, err), std::invalid_argument);
  EXPECT_THROW(run({"p.xyz", "--observe", "gr", "--walls", "low", "high"}, out, err), std::invalid_argument);
}
