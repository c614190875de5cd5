// `taplab run`: one tap-protocol job in this process, recorded in the SQLite store.
#pragma once

#include <optional>
#include <string>

namespace taplab::server {

struct RunOptions {
  std::string db = "taplab.db";
  std::optional<std::string> dump;  // realization 0's final state as extended XYZ
  // With dump: a trajectory instead, a frame after tap 0, after every dump_every-th tap and
  // after the last (0: the final frame only).
  int dump_every = 0;
  int threads = 1;                  // realizations run side by side
};

// Returns the process exit code: 0 done, 1 the simulation failed, 2 the scene is invalid.
int run_command(const std::string& scene_path, const RunOptions& options);

// `taplab validate`: prints every problem of the scene; 0 when valid, 2 otherwise.
int validate_command(const std::string& scene_path);

}  // namespace taplab::server
