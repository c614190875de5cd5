// `taplab run`: one tap-protocol job in this process, recorded in the SQLite store.
#pragma once

#include <optional>
#include <string>

namespace taplab::server {

struct RunOptions {
  std::string db = "taplab.db";
  std::optional<std::string> dump;  // final state as extended XYZ
  int threads = 1;                  // realizations run side by side
};

// Returns the process exit code: 0 done, 1 the simulation failed, 2 the scene is invalid.
int run_command(const std::string& scene_path, const RunOptions& options);

// `taplab validate`: prints every problem of the scene; 0 when valid, 2 otherwise.
int validate_command(const std::string& scene_path);

}  // namespace taplab::server
