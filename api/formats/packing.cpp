// Which reader a file needs, and the frames of a trajectory.
#include "api/formats/packing.hpp"

#include <string>
#include <utility>

#include "api/formats/readers.hpp"
#include "api/formats/text.hpp"

namespace taplab::api::formats {

using namespace detail;

InputError::InputError(int line, const std::string& message)
    : std::runtime_error(line > 0 ? "line " + std::to_string(line) + ": " + message : message),
      line_(line),
      message_(message) {}

// --- reading -----------------------------------------------------------------------------------

Packing read_packing(std::string_view text, std::string_view timestep) {
  Packing p;
  if (text.substr(0, 3) == "\xef\xbb\xbf") text.remove_prefix(3);  // a UTF-8 byte-order mark
  const std::vector<Line> lines = split_lines(text);
  std::size_t k = 0;
  while (k < lines.size() && blank_or_comment(lines[k].text)) ++k;
  if (k == lines.size()) throw InputError(0, "the file holds no grains");
  if (starts_with_item(lines[k].text)) {
    read_lammps_dump(lines, k, p, timestep);
    return p;
  }
  if (!timestep.empty() && !is_lammps_data(lines)) {
    // A frame of an XYZ trajectory, by its index from 0, or the last.
    const std::optional<long long> index = chosen_frame(timestep);
    std::vector<Packing> frames = read_frames(text);
    if (index && (*index < 0 || *index >= static_cast<long long>(frames.size())))
      throw InputError(0, "no frame " + std::to_string(*index) + ": the file has " + std::to_string(frames.size()) +
                              " XYZ frame" + (frames.size() == 1 ? "" : "s") + ", numbered from 0");
    Packing chosen = std::move(frames[index ? static_cast<std::size_t>(*index) : frames.size() - 1]);
    chosen.notes.push_back("XYZ frame " + std::to_string(*chosen.timestep) + " of " + std::to_string(frames.size()));
    return chosen;
  }
  if (!timestep.empty())
    throw InputError(0, "--timestep chooses a frame of a LAMMPS dump or an XYZ trajectory; this file is a data file");
  if (is_lammps_data(lines)) {
    read_lammps_data(lines, p);
    return p;
  }
  if (is_csv_header(lines[k].text)) {
    read_csv(lines, k, p);
    return p;
  }

  const auto first = fields(lines[k].text);
  std::optional<long long> count;
  if (first.size() == 1) count = to_integer(first[0]);
  if (!count) {  // plain rows from here
    p.format = "plain";
    for (; k < lines.size(); ++k)
      if (!blank_or_comment(lines[k].text)) plain_row(lines[k].text, lines[k].number, p, true);
    return p;
  }
  const int count_line = lines[k].number;
  if (*count < 1 || *count > 100'000'000)
    throw InputError(count_line, "the grain count must be between 1 and 10^8, got " +
                                     std::to_string(*count));
  ++k;
  // The line after the count: an extended XYZ header, an XYZ comment, or already a row.
  std::vector<Column> cols;
  const Column *pos = nullptr, *radius = nullptr, *frozen = nullptr, *species = nullptr;
  bool extended = false;
  if (k < lines.size()) {
    const std::string l = lower(lines[k].text);
    if (l.find("properties=") != std::string::npos || l.find("lattice=") != std::string::npos) {
      extended = true;
      p.format = "extxyz";
      read_extxyz_header(lines[k].text, lines[k].number, p, cols, pos, radius, frozen, species);
      ++k;
    } else if (!blank_or_comment(lines[k].text) &&
               plain_row(lines[k].text, lines[k].number, p, false)) {
      p.format = "plain";
      ++k;
    } else {
      p.format = "xyz";
      ++k;  // the comment line
    }
  }
  for (; k < lines.size(); ++k) {
    const Line& l = lines[k];
    if (blank_or_comment(l.text)) continue;
    if (static_cast<long long>(p.positions.size()) == *count) {
      const auto f = fields(l.text);
      if (f.size() == 1 && to_integer(f[0]))
        throw InputError(l.number, "a second frame starts here; analyze reads one packing "
                                   "(keep one frame of the file)");
      throw InputError(l.number, "more rows than the count " + std::to_string(*count) +
                                     " on line " + std::to_string(count_line));
    }
    if (extended) extxyz_row(l.text, l.number, cols, *pos, radius, frozen, species, p);
    else plain_row(l.text, l.number, p, true, p.format == "xyz");
  }
  if (static_cast<long long>(p.positions.size()) != *count)
    throw InputError(count_line, "the count says " + std::to_string(*count) + " grains but " +
                                     std::to_string(p.positions.size()) + " row" +
                                     (p.positions.size() == 1 ? " follows" : "s follow"));
  return p;
}

std::vector<Packing> read_frames(std::string_view text) {
  if (text.substr(0, 3) == "\xef\xbb\xbf") text.remove_prefix(3);
  const std::vector<Line> lines = split_lines(text);
  std::size_t k = 0;
  while (k < lines.size() && blank_or_comment(lines[k].text)) ++k;
  if (k == lines.size()) throw InputError(0, "the file holds no grains");
  if (!starts_with_item(lines[k].text)) {
    // XYZ or extended XYZ frames (a trajectory as ASE or OVITO write it): a count line, a
    // comment or header line and that many rows, again and again. Each frame is read as
    // read_packing reads one file; its lines keep their numbers in the whole file.
    std::vector<Packing> frames;
    for (std::size_t i = k; i < lines.size();) {
      if (lines[i].text.find_first_not_of(" \t") == std::string_view::npos) {  // blank between frames
        ++i;
        continue;
      }
      const auto f = fields(lines[i].text);
      const long long count = f.size() == 1 ? to_integer(f[0]).value_or(0) : 0;
      const std::string which = "frame " + std::to_string(frames.size());
      if (count < 1 || count > 100'000'000)
        throw InputError(lines[i].number,
                         frames.empty() ? "--timestep all reads the frames of a LAMMPS text dump or an (extended) "
                                          "XYZ file, each frame opening with its grain count; this file is neither"
                                        : "expected the grain count that opens " + which + ", got " + quoted(lines[i].text));
      const std::size_t last = i + 1 + static_cast<std::size_t>(count);
      if (last >= lines.size())
        throw InputError(lines[i].number, which + ": the count says " + std::to_string(count) + " grains but " +
                                              std::to_string(lines.size() - std::min(lines.size(), i + 2)) +
                                              " lines follow");
      const char* b = lines[i].text.data();
      const std::string_view frame(b, static_cast<std::size_t>(lines[last].text.data() + lines[last].text.size() - b));
      const int offset = lines[i].number - 1;
      Packing p;
      try {
        p = read_packing(frame);
      } catch (const InputError& e) {
        throw InputError(e.line() > 0 ? e.line() + offset : lines[i].number, which + ": " + e.message());
      }
      for (int& l : p.line) l += offset;
      p.timestep = static_cast<long long>(frames.size());
      frames.push_back(std::move(p));
      i = last + 1;
    }
    frames.front().notes.push_back("XYZ frames, numbered from 0 (the file has no timesteps): " +
                                   std::to_string(frames.size()) + " frames");
    return frames;
  }
  const std::vector<std::size_t> starts = frame_starts(lines, k);
  if (starts.empty()) throw InputError(lines[k].number, "the dump has no ITEM: TIMESTEP");
  if (starts.front() != k)
    throw InputError(lines[k].number, "expected ITEM: TIMESTEP first, got " + quoted(lines[k].text));
  std::vector<Packing> frames(starts.size());
  for (std::size_t f = 0; f < starts.size(); ++f) read_dump_frame(lines, starts[f], frames[f], true);
  return frames;
}

// --- the observables ---------------------------------------------------------------------------


}  // namespace taplab::api::formats
