// Inputs the fuzz targets (fuzz/, scripts/fuzz.sh) once found a fault with, kept in
// fuzz/regressions/<target>/: each is now refused cleanly -- the error the API documents, naming
// what is wrong -- and whatever a reader does accept is a consistent packing.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "api/formats/packing.hpp"
#include "tests/common/input_error.hpp"

using namespace taplab::api::formats;
namespace fs = std::filesystem;

namespace {

// fuzz/regressions/<target>/<name> in the source tree (this file is tests/api/ of it).
fs::path regression(const std::string& target, const std::string& name) {
  return fs::path(__FILE__).parent_path().parent_path().parent_path() / "fuzz" / "regressions" / target / name;
}

std::string contents(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  EXPECT_TRUE(in) << "cannot read " << path;
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

// What the fuzz target checks of an accepted packing: one entry per grain in every per-grain
// column it has, finite positions, a finite box.
void expect_consistent(const Packing& p) {
  const std::size_t n = p.positions.size();
  EXPECT_EQ(p.line.size(), n);
  for (std::size_t size : {p.frozen.size(), p.type.size(), p.radius.size(), p.id.size(), p.image.size()})
    EXPECT_TRUE(size == 0 || size == n) << size << " entries for " << n << " grains (" << p.format << ")";
  for (const auto& x : p.positions)
    EXPECT_TRUE(std::isfinite(x.x) && std::isfinite(x.y) && std::isfinite(x.z));
  if (p.lattice) {
    for (double v : {p.lattice->x_lo, p.lattice->x_hi, p.lattice->y_lo, p.lattice->y_hi, p.lattice->z_lo,
                     p.lattice->z_hi})
      EXPECT_TRUE(std::isfinite(v));
  }
}

// Every way the fuzz target reads a file: a clean refusal or a consistent packing.
void expect_clean(const std::string& text) {
  for (const char* timestep : {"", "last", "1"}) {
    SCOPED_TRACE(std::string("timestep '") + timestep + "'");
    try {
      expect_consistent(read_packing(text, timestep));
    } catch (const InputError&) {
    } catch (const std::invalid_argument&) {
    }
  }
  try {
    for (const Packing& p : read_frames(text)) expect_consistent(p);
  } catch (const InputError&) {
  }
}

}  // namespace

// A dump frame whose TIMESTEP item is damaged runs into the next frame: two ATOMS sections, the
// first with a diameter column and the second without, once made one packing of 4 grains with 2
// radii (an out-of-bounds read for whatever indexed the radii by grain).
TEST(FuzzRegressions, DumpFrameWithTwoAtomsSectionsIsRefused) {
  const std::string text = contents(regression("packing", "dump-two-atoms-sections-in-one-frame.lammpstrj"));
  const InputError e = taplab::test::input_error([&] { read_packing(text); });
  EXPECT_NE(e.message().find("a second ITEM: ATOMS"), std::string::npos) << e.what();
  EXPECT_GT(e.line(), 0);
  expect_clean(text);
}

// An XYZ file whose rows have a species, or not, row by row (after a comment line, the species
// may be a number): once 2 grains with 1 type. Rows without a species now have the empty type,
// whether they come before the first species or after it, and a note says so.
TEST(FuzzRegressions, XyzRowsWithAndWithoutSpeciesHaveATypePerGrain) {
  const std::string text = contents(regression("packing", "xyz-rows-with-and-without-species.xyz"));
  const Packing p = read_packing(text);
  EXPECT_EQ(p.type, (std::vector<std::string>{"", "2"}));
  ASSERT_EQ(p.notes.size(), 1u);
  EXPECT_NE(p.notes[0].find("empty type"), std::string::npos);
  expect_clean(text);
  const Packing q = read_packing("A 0 0 0\n1 1 1\nB 2 2 2\n1 1 1\n");
  EXPECT_EQ(q.type, (std::vector<std::string>{"A", "", "B", ""}));
  EXPECT_EQ(q.notes.size(), 1u);
  // Rows that agree are read as before, with or without a species, and say nothing.
  EXPECT_EQ(read_packing("2\ncomment\nC 0 0 0\nO 1 1 1\n").type, (std::vector<std::string>{"C", "O"}));
  EXPECT_TRUE(read_packing("2\ncomment\n0 0 0\n1 1 1\n").type.empty());
  EXPECT_TRUE(read_packing("2\ncomment\n0 0 0\n1 1 1\n").notes.empty());
}

// Every file kept for the packing target, whatever it was kept for.
TEST(FuzzRegressions, EveryPackingRegressionIsReadCleanly) {
  const fs::path dir = regression("packing", "");
  ASSERT_TRUE(fs::is_directory(dir)) << dir;
  int files = 0;
  for (const auto& entry : fs::directory_iterator(dir)) {
    SCOPED_TRACE(entry.path().filename().string());
    expect_clean(contents(entry.path()));
    ++files;
  }
  EXPECT_GT(files, 0);
}
