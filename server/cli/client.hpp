// `taplab submit | status | cancel`: the command-line client of the service.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

namespace taplab::server {

inline constexpr const char* kDefaultServer = "http://127.0.0.1:8080";

int submit_command(const std::string& scene_path, const std::string& server, bool follow);
int status_command(std::optional<std::int64_t> job, const std::string& server);
int cancel_command(std::int64_t job, const std::string& server);
// Follows a job's event stream to its end with a progress bar, then prints its Phi(n).
int follow_command(std::int64_t job, const std::string& server);

}  // namespace taplab::server
