// api/formats: every packing format read back as written (positions bit for bit, the box, radii,
// types, frozen flags, ids and images), a chosen frame of a trajectory, and errors that name the
// line.
#include "api/formats/packing.hpp"
#include "tests/common/input_error.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

using namespace taplab::api::formats;
using taplab::engine::Vec3;

namespace {

std::string shortest(double v) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, r.ptr);
}

using taplab::test::input_error;

// --- reading ---------------------------------------------------------------------------------

TEST(ReadPacking, PlainRowsWithCommentsAndCount) {
  const Packing p = read_packing(
      "# written by hand\n"
      "\n"
      "3\n"
      "0.5 1.5 2.5   # first\n"
      "  1e0\t2 3\n"
      "# between\n"
      "Fe -1 -2 -3\r\n");
  EXPECT_EQ(p.format, "plain");
  ASSERT_EQ(p.positions.size(), 3u);
  EXPECT_EQ(p.positions[0], (Vec3{0.5, 1.5, 2.5}));
  EXPECT_EQ(p.positions[1], (Vec3{1, 2, 3}));
  EXPECT_EQ(p.positions[2], (Vec3{-1, -2, -3}));
  EXPECT_EQ(p.line, (std::vector<int>{4, 5, 7}));
  EXPECT_TRUE(p.frozen.empty());
  EXPECT_TRUE(p.radius.empty());
  EXPECT_FALSE(p.lattice);
  // Without a count line.
  const Packing q = read_packing("1 2 3\n4 5 6\n");
  EXPECT_EQ(q.format, "plain");
  EXPECT_EQ(q.positions.size(), 2u);
  EXPECT_EQ(q.line, (std::vector<int>{1, 2}));
}

TEST(ReadPacking, XyzWithACommentLine) {
  const Packing p = read_packing("2\nsome comment, not a row\nC 0 0 1\nC 0 1 1\n");
  EXPECT_EQ(p.format, "xyz");
  // LAMMPS's dump xyz: the atom type, a number, in the species column.
  const Packing l = read_packing("2\n Atoms. Timestep: 1000\n1 0 0 1\n2 0 1 1.5\n");
  EXPECT_EQ(l.format, "xyz");
  ASSERT_EQ(l.positions.size(), 2u);
  EXPECT_EQ(l.positions[1], (Vec3{0, 1, 1.5}));
  // A comment that reads like a LAMMPS data header is still a comment.
  EXPECT_EQ(read_packing("2\n2 atoms\nC 0 0 1\nC 0 1 1\n").format, "xyz");
  ASSERT_EQ(p.positions.size(), 2u);
  EXPECT_EQ(p.positions[1], (Vec3{0, 1, 1}));
  EXPECT_EQ(p.line, (std::vector<int>{3, 4}));
}

TEST(ReadPacking, ExtendedXyzAsTheEngineWritesIt) {
  const Packing p = read_packing(
      "3\n"
      "Lattice=\"5 0 0 0 5 0 0 0 8.5\" "
      "Properties=species:S:1:pos:R:3:velo:R:3:omega:R:3:radius:R:1:frozen:I:1 "
      "pbc=\"T T F\" Time=10.5 Comment=\"taplab job 1 realization 0\"\n"
      "G 3.1 0.9 1.6 0 0 0 0 0 0 0.5 0\n"
      "G -0.2 5.6 7.9 0 0 0 0 0 0 0.5 0\n"
      "F 1 1 0.5 0 0 0 0 0 0 0.5 1\n");
  EXPECT_EQ(p.format, "extxyz");
  ASSERT_EQ(p.positions.size(), 3u);
  EXPECT_EQ(p.positions[1], (Vec3{-0.2, 5.6, 7.9}));
  EXPECT_EQ(p.frozen, (std::vector<bool>{false, false, true}));
  EXPECT_EQ(p.radius, (std::vector<double>{0.5, 0.5, 0.5}));
  ASSERT_TRUE(p.lattice);
  EXPECT_EQ(p.lattice->x_hi, 5);
  EXPECT_EQ(p.lattice->z_lo, 0);
  EXPECT_EQ(p.lattice->z_hi, 8.5);
  EXPECT_EQ(p.line, (std::vector<int>{3, 4, 5}));
}

TEST(ReadPacking, ExtendedXyzColumnsInAnyOrderWithOriginAndLogicalFrozen) {
  const Packing p = read_packing(
      "2\n"
      "properties=id:I:1:frozen:L:1:pos:R:3 Origin=\"-1 -2 -3\" Lattice=\"2 0 0 0 2 0 0 0 4\"\n"
      "7 T 0 -1 -2\n"
      "8 F 0.5 -1.5 0\n");
  ASSERT_EQ(p.positions.size(), 2u);
  EXPECT_EQ(p.positions[0], (Vec3{0, -1, -2}));
  EXPECT_EQ(p.frozen, (std::vector<bool>{true, false}));
  ASSERT_TRUE(p.lattice);
  EXPECT_EQ(p.lattice->x_lo, -1);
  EXPECT_EQ(p.lattice->x_hi, 1);
  EXPECT_EQ(p.lattice->z_lo, -3);
  EXPECT_EQ(p.lattice->z_hi, 1);
}

// The three grains (ids 3, 1, 2; types 1, 1, 2; radius 0.5) and the box [0, 5] x [-1, 7] x
// [0, 20] that the LAMMPS dump and data file tests below both write, read in file order.
static void expect_the_three_lammps_grains(const Packing& p, const char* format, std::vector<int> lines) {
  EXPECT_EQ(p.format, format);
  EXPECT_EQ(p.type, (std::vector<std::string>{"1", "1", "2"}));
  ASSERT_EQ(p.positions.size(), 3u);
  EXPECT_EQ(p.positions[0], (Vec3{3.1, 0.9, 1.6}));  // file order, not id order
  EXPECT_EQ(p.positions[1], (Vec3{-0.2, 5.6, 7.9}));
  EXPECT_EQ(p.positions[2], (Vec3{1, 1, 0.5}));
  EXPECT_EQ(p.radius, (std::vector<double>{0.5, 0.5, 0.5}));
  EXPECT_EQ(p.line, lines);
  ASSERT_TRUE(p.lattice);
  EXPECT_EQ(p.lattice->x_lo, 0);
  EXPECT_EQ(p.lattice->x_hi, 5);
  EXPECT_EQ(p.lattice->y_lo, -1);
  EXPECT_EQ(p.lattice->y_hi, 7);
  EXPECT_EQ(p.lattice->z_lo, 0);
  EXPECT_EQ(p.lattice->z_hi, 20);
}

// A LAMMPS text dump as `dump custom ... id type x y z radius` writes it (items in the manual's
// order, with an optional UNITS item, which is skipped).
TEST(ReadPacking, LammpsDumpWithItsBoxAndRadii) {
  const Packing p = read_packing(
      "ITEM: UNITS\n"
      "cgs\n"
      "ITEM: TIMESTEP\n"
      "1000\n"
      "ITEM: NUMBER OF ATOMS\n"
      "3\n"
      "ITEM: BOX BOUNDS pp pp ff\n"
      "0.0000000000000000e+00 5.0000000000000000e+00\n"
      "-1.0 7.0\n"
      "0 20\n"
      "ITEM: ATOMS id type x y z radius vx\n"
      "3 1 3.1 0.9 1.6 0.5 0.1\n"
      "1 1 -0.2 5.6 7.9 0.5 0\n"
      "2 2 1 1 0.5 0.5 -2\n");
  expect_the_three_lammps_grains(p, "lammps-dump", {12, 13, 14});
}

TEST(ReadPacking, LammpsDumpScaledOrUnwrappedCoordinatesAndDiameters) {
  // dump atom's default: scaled coordinates (x = lo + xs (hi - lo)).
  const Packing s = read_packing(
      "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS pp pp fm\n"
      "-2 2\n0 8\n1 3\nITEM: ATOMS id type xs ys zs\n1 1 0.25 0.5 0.5\n2 1 1 0 0\n");
  ASSERT_EQ(s.positions.size(), 2u);
  EXPECT_EQ(s.positions[0], (Vec3{-1, 4, 2}));
  EXPECT_EQ(s.positions[1], (Vec3{2, 0, 1}));
  EXPECT_TRUE(s.radius.empty());
  // Unwrapped ones (xu yu zu) are taken over wrapped ones, a diameter column is halved.
  const Packing u = read_packing(
      "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS pp pp ff\n"
      "0 2\n0 2\n0 2\nITEM: ATOMS id xu yu zu diameter\n1 5.5 -0.5 1 0.8\n");
  EXPECT_EQ(u.positions[0], (Vec3{5.5, -0.5, 1}));
  EXPECT_EQ(u.radius, (std::vector<double>{0.4}));
}

TEST(ReadPacking, LammpsDumpOfSeveralFramesReadsTheChosenOne) {
  auto frame = [](int step, double z) {
    return "ITEM: TIMESTEP\n" + std::to_string(step) +
           "\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS pp pp ff\n0 2\n0 2\n0 4\nITEM: ATOMS id x y z\n1 1 1 " +
           shortest(z) + "\n";
  };
  const std::string dump = frame(0, 3.5) + frame(500, 2.5) + frame(1000, 1.5);
  EXPECT_EQ(read_packing(dump, "last").positions.at(0).z, 1.5);
  EXPECT_EQ(read_packing(dump, "500").positions.at(0).z, 2.5);
  EXPECT_EQ(read_packing(dump, "0").positions.at(0).z, 3.5);
  const std::string missing = input_error([&] { read_packing(dump, "700"); }).what();
  EXPECT_NE(missing.find("no frame at timestep 700 (the dump has 0, 500, 1000)"), std::string::npos) << missing;
  const std::string one = input_error([&] { read_packing(dump); }).what();
  EXPECT_NE(one.find("--timestep"), std::string::npos) << one;
  EXPECT_THROW(read_packing(dump, "soon"), std::invalid_argument);
  const std::string plain = input_error([&] { read_packing("1 1 1\n", "last"); }).what();
  EXPECT_NE(plain.find("this file is neither"), std::string::npos) << plain;
}

TEST(ReadPacking, LammpsDumpErrorsNameTheLine) {
  const std::string head = "ITEM: TIMESTEP\n5\nITEM: NUMBER OF ATOMS\n2\n";
  const std::string box = "ITEM: BOX BOUNDS pp pp ff\n0 2\n0 2\n0 2\n";
  const std::string atoms = "ITEM: ATOMS id x y z\n1 0.5 0.5 0.5\n2 1.5 1.5 1.5\n";
  struct Case {
    std::string text;
    int line;
    const char* says;
  };
  const Case cases[] = {
      {head + box + atoms + head + box + atoms, 12, "a second frame starts here"},
      {head + "ITEM: BOX BOUNDS xy xz yz pp pp ff\n0 2 0\n0 2 0\n0 2 0\n" + atoms, 5, "triclinic"},
      {head + "ITEM: BOX BOUNDS ff pp ff\n0 2\n0 2\n0 2\n" + atoms, 5, "x and y periodic"},
      {head + box + "ITEM: ATOMS id type q\n1 1 0\n2 1 0\n", 9, "no x y z columns"},
      {head + box + "ITEM: ATOMS id x y z\n1 0.5 0.5 0.5\n", 4, "but 1 row follows"},
      {head + box + "ITEM: ATOMS id x y z\n1 0.5 0.5\n2 1 1 1\n", 10, "the row has 3"},
      {head + box + "ITEM: ATOMS id x y z\n1 0.5 nan 0.5\n2 1 1 1\n", 10, "not finite"},
      {"ITEM: TIMESTEP\n5\n" + box + atoms, 7, "ATOMS before ITEM: NUMBER OF ATOMS"},
      {head + box + atoms + "3 1 1 1\n", 12, "more rows than the NUMBER OF ATOMS, 2"},
  };
  for (const auto& c : cases) {
    const InputError e = input_error([&] { read_packing(c.text); });
    EXPECT_EQ(e.line(), c.line) << c.says << ": " << e.what();
    EXPECT_NE(std::string(e.what()).find(c.says), std::string::npos) << e.what();
  }
}

// A LAMMPS data file as write_data writes it, atom style sphere (id type diameter density x y z)
// with image flags, and the sections around Atoms skipped.
TEST(ReadPacking, LammpsDataFileWithItsBoxAndDiameters) {
  const Packing p = read_packing(
      "LAMMPS data file via write_data, timestep = 0\n"
      "\n"
      "3 atoms\n"
      "2 atom types\n"
      "\n"
      "0 5 xlo xhi\n"
      "-1 7 ylo yhi\n"
      "0 20 zlo zhi\n"
      "\n"
      "Masses\n"
      "\n"
      "1 1\n"
      "2 1\n"
      "\n"
      "Atoms # sphere\n"
      "\n"
      "3 1 1 1.9 3.1 0.9 1.6 0 0 0\n"
      "1 1 1 1.9 -0.2 5.6 7.9 -1 0 0\n"
      "2 2 1 1.9 1 1 0.5 0 0 0\n"
      "\n"
      "Velocities\n"
      "\n"
      "3 0 0 0 0 0 0\n1 0 0 0 0 0 0\n2 0 0 0 0 0 0\n");
  expect_the_three_lammps_grains(p, "lammps-data", {17, 18, 19});
  // Atomic rows without the style comment; an unknown style and a wrong count are refused.
  const std::string head = "comment\n2 atoms\n0 2 xlo xhi\n0 2 ylo yhi\n0 2 zlo zhi\n";
  const Packing a = read_packing(head + "Atoms\n\n1 1 0.5 0.5 0.5\n2 1 1.5 1.5 1.5\n");
  EXPECT_EQ(a.positions[1], (Vec3{1.5, 1.5, 1.5}));
  EXPECT_TRUE(a.radius.empty());
  const std::string style = input_error([&] { read_packing(head + "Atoms # dipole\n\n1 1 0 0.5 0.5 0.5 0 0 1\n"); }).what();
  EXPECT_NE(style.find("atom style 'dipole'"), std::string::npos) << style;
  const InputError rows = input_error([&] { read_packing(head + "Atoms # atomic\n\n1 1 0.5 0.5 0.5\n"); });
  EXPECT_EQ(rows.line(), 6);
  EXPECT_NE(std::string(rows.what()).find("the header says 2 atoms"), std::string::npos) << rows.what();
  const std::string tilt = input_error([&] { read_packing(head + "0.5 0 0 xy xz yz\nAtoms\n\n1 1 0 0 0\n2 1 1 1 1\n"); }).what();
  EXPECT_NE(tilt.find("triclinic"), std::string::npos) << tilt;
}

TEST(ReadPacking, CsvByItsHeaderNames) {
  // Columns in any order and case, quoted names and fields, a nameless index column (pandas),
  // blanks around the commas, comments and blank lines, a byte-order mark, CRLF.
  const Packing p = read_packing(
      "\xef\xbb\xbf,\"Z\",y, X ,diameter,type,frozen,voronoi_volume\r\n"
      "# a comment\r\n"
      "0, 3, 2, 1, 0.5, \"floor\", 1, 0.7\r\n"
      "\r\n"
      "1,6,5,4,1.5,bulk,false,0.8\r\n");
  EXPECT_EQ(p.format, "csv");
  ASSERT_EQ(p.positions.size(), 2u);
  EXPECT_EQ(p.positions[0], (Vec3{1, 2, 3}));
  EXPECT_EQ(p.positions[1], (Vec3{4, 5, 6}));
  EXPECT_EQ(p.line, (std::vector<int>{3, 5}));
  EXPECT_EQ(p.radius, (std::vector<double>{0.25, 0.75}));
  EXPECT_EQ(p.type, (std::vector<std::string>{"floor", "bulk"}));
  EXPECT_EQ(p.frozen, (std::vector<bool>{true, false}));
  ASSERT_EQ(p.notes.size(), 1u);
  EXPECT_EQ(p.notes[0], "CSV columns not used: (unnamed), voronoi_volume");
  // A radius column, and an id column, which needs no note.
  const Packing r = read_packing("id,x,y,z,radius\n0,1,2,3,0.5\n");
  EXPECT_EQ(r.radius, (std::vector<double>{0.5}));
  EXPECT_TRUE(r.notes.empty());
  EXPECT_TRUE(r.type.empty());
  EXPECT_TRUE(r.frozen.empty());
  // A byte-order mark before plain rows.
  EXPECT_EQ(read_packing("\xef\xbb\xbf" "1 2 3\n").positions.at(0), (Vec3{1, 2, 3}));
}

TEST(ReadPacking, ErrorsNameTheLine) {
  struct Case {
    const char* text;
    int line;
    const char* says;
  };
  const Case cases[] = {
      {"0 0 0\n1 1 1\n# c\n2 2 zz\n", 4, "'zz' is not a number"},
      {"0 0 0\n1 1\n", 2, "got 2 fields"},
      {"0 0 0\n1 1 1 1\n", 2, "got 4 fields"},
      {"0 0 0\n1 nan 1\n", 2, "not finite"},
      {"3\n\n0 0 0\n1 1 1\n", 1, "the count says 3 grains but 2 rows follow"},
      {"1\ncomment\n0 0 0\n1 1 1\n", 4, "more rows than the count 1 on line 1"},
      {"1\nProperties=pos:R:3\n0 0 0\n1\nProperties=pos:R:3\n0 0 0\n", 4, "a second frame"},
      {"2\nProperties=species:S:1:pos:R:3\nA 0 0 0\nA 0 0\n", 4, "describes 4 fields, the row has 3"},
      {"1\nProperties=species:S:1:velo:R:3\nA 0 0 0\n", 2, "no pos column"},
      {"1\nProperties=pos:R:3:radius:R:1\n0 0 0 -1\n", 3, "radius must be positive"},
      {"1\nProperties=pos:R:3:frozen:I:1\n0 0 0 maybe\n", 3, "not an integer"},
      {"1\nProperties=pos:Q:3\n0 0 0\n", 2, "type 'Q'"},
      {"1\nLattice=\"1 0 0 0 1 0 0 0\" Properties=pos:R:3\n0 0 0\n", 2, "needs 9 numbers"},
      {"1\nLattice=\"1 1 0 0 1 0 0 0 1\" Properties=pos:R:3\n0 0 0\n", 2, "not an axis-aligned box"},
      {"1\nLattice=\"1 0 0 0 1 0 0 0 1\" pbc=\"T F F\" Properties=pos:R:3\n0 0 0\n", 2,
       "x and y periodic"},
      {"1\nLattice=\"1 0 0 0 1 0 0 0 1\" Comment=\"open\n0 0 0\n", 2, "never closes"},
      {"x,y,z\n0,0,0\n1,1\n", 3, "the header (line 1) has 3 columns, the row 2"},
      {"x,y,z\n0,,0\n", 2, "field 2 (y) '' is not a number"},
      {"# made by hand\nx,y,z,x\n0,0,0,0\n", 2, "names column 'x' twice"},
      {"x,y,z,radius,diameter\n0,0,0,1,2\n", 1, "both a radius and a diameter"},
      {"x,y,z,diameter\n0,0,0,0\n", 2, "diameter must be positive"},
      {"x,y,z,frozen\n0,0,0,maybe\n", 2, "frozen 'maybe' is not"},
      {"x,y,z\n", 1, "a header but no rows"},
      {"0,0,0\n1,1,1\n", 1, "comma-separated rows need a header row naming x, y and z"},
  };
  for (const auto& c : cases) {
    const InputError e = input_error([&] { read_packing(c.text); });
    EXPECT_EQ(e.line(), c.line) << c.text;
    EXPECT_NE(std::string(e.what()).find(c.says), std::string::npos) << e.what();
    EXPECT_EQ(std::string(e.what()).rfind("line " + std::to_string(c.line) + ": ", 0), 0u)
        << e.what();
  }
  EXPECT_NE(std::string(input_error([] { read_packing("# nothing\n\n"); }).what()).find("no grains"),
            std::string::npos);
}

}  // namespace
