// `taplab submit | watch | sweep | status | cancel | health`: the command-line client of the service.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

namespace taplab::server {

inline constexpr const char* kDefaultServer = "http://127.0.0.1:8080";

int submit_command(const std::string& scene_path, const std::string& server, bool follow);
// Every job (the latest 100), or one, as an aligned table (ID STATE TAPS OWNER CREATED ETA);
// as_json: the service's JSON instead (the list as GET /v1/jobs gives it, a job without its scene).
int status_command(std::optional<std::int64_t> job, const std::string& server, bool as_json);
int cancel_command(std::int64_t job, const std::string& server);
// GET /v1/health: prints the body and exits 0 on 200, else says why and exits 1.
int health_command(const std::string& server);
// Submits a sweep (POST /v1/sweeps) and prints its id, its children and its predicted cost; with
// follow, one line per child each time its progress or status changes, until every child has
// ended, then the summary (fits per point, the power laws across V). Exit 0 when every child is
// done.
int sweep_command(const std::string& path, const std::string& server, bool follow);
// Follows a job to its end, then prints its Phi(n): while it is queued, its place in the queue
// (a line each time it changes); while it runs, a progress bar per tap record with the time left.
int follow_command(std::int64_t job, const std::string& server);

}  // namespace taplab::server
