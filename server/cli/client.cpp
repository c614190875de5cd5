#include "server/cli/client.hpp"

#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <sstream>

#include <httplib.h>
#include <nlohmann/json.hpp>

namespace taplab::server {

namespace {

using nlohmann::json;

std::unique_ptr<httplib::Client> connect(const std::string& server) {
  auto cli = std::make_unique<httplib::Client>(server);
  cli->set_connection_timeout(5);
  cli->set_read_timeout(60);
  return cli;
}

// Prints the service's error body (or the transport error) and returns the exit code.
int report_failure(const httplib::Result& res, const std::string& server) {
  if (!res) {
    std::cerr << "taplab: cannot reach " << server << ": " << httplib::to_string(res.error())
              << '\n';
    return 1;
  }
  try {
    const json body = json::parse(res->body);
    std::cerr << "taplab: " << res->status << " " << body.value("error", "") << ": "
              << body.value("detail", "") << '\n';
    if (body.contains("errors"))
      for (const auto& e : body["errors"])
        std::cerr << "  " << e.value("field", "") << ": " << e.value("detail", "") << '\n';
  } catch (const std::exception&) {
    std::cerr << "taplab: " << res->status << " " << res->body << '\n';
  }
  return res->status == 422 || res->status == 400 ? 2 : 1;
}

std::string bar(double fraction, int width = 30) {
  const int full = static_cast<int>(fraction * width + 0.5);
  return "[" + std::string(std::max(0, std::min(width, full)), '#') +
         std::string(std::max(0, width - full), '.') + "]";
}

}  // namespace

int submit_command(const std::string& scene_path, const std::string& server, bool follow) {
  std::ifstream in(scene_path, std::ios::binary);
  if (!in) {
    std::cerr << "taplab: cannot read " << scene_path << '\n';
    return 2;
  }
  std::ostringstream body;
  body << in.rdbuf();
  auto cli = connect(server);
  auto res = cli->Post("/v1/jobs", body.str(), "application/json");
  if (!res || res->status != 201) return report_failure(res, server);
  const json job = json::parse(res->body);
  const std::int64_t id = job.at("id");
  std::cerr << "submitted job " << id << " (" << job.value("grains", 0) << " grains, "
            << job.value("realizations", 0) << " realization(s), " << job.value("taps", 0)
            << " taps)\n";
  if (!follow) {
    std::cout << res->body;
    return 0;
  }
  return follow_command(id, server);
}

int follow_command(std::int64_t id, const std::string& server) {
  auto cli = connect(server);
  cli->set_read_timeout(24 * 3600);
  const auto job_res = cli->Get(("/v1/jobs/" + std::to_string(id)).c_str());
  if (!job_res || job_res->status != 200) return report_failure(job_res, server);
  const json job = json::parse(job_res->body);
  const int total = job["progress"].value("records_total", 1);
  std::map<int, int> last_tap;
  int seen = 0;
  std::string status = job.value("status", "");
  std::string error;
  std::string buffer;
  const bool tty = isatty(2);
  auto on_event = [&](const std::string& event, const json& data) {
    if (event == "tap") {
      ++seen;
      char line[200];
      std::snprintf(line, sizeof line, "%s %3.0f%%  r%d tap %d  phi = %.5f  settle %.3f s",
                    bar(static_cast<double>(seen) / total).c_str(), 100.0 * seen / total,
                    data.value("realization", 0), data.value("tap", 0), data.value("phi", 0.0),
                    data.value("settle_time", 0.0));
      std::cerr << (tty ? "\r" : "") << line << (tty ? "   " : "\n") << std::flush;
    } else if (event == "status") {
      status = data.value("status", status);
      if (data.contains("error")) error = data["error"].get<std::string>();
    }
  };
  auto res = cli->Get(("/v1/jobs/" + std::to_string(id) + "/events").c_str(),
                      [&](const char* data, std::size_t n) {
                        buffer.append(data, n);
                        std::size_t end;
                        while ((end = buffer.find("\n\n")) != std::string::npos) {
                          std::string event = "message", payload;
                          std::istringstream lines(buffer.substr(0, end));
                          for (std::string l; std::getline(lines, l);) {
                            if (l.rfind("event: ", 0) == 0) event = l.substr(7);
                            else if (l.rfind("data: ", 0) == 0) payload += l.substr(6);
                          }
                          buffer.erase(0, end + 2);
                          try {
                            on_event(event, json::parse(payload));
                          } catch (const std::exception&) {
                          }
                        }
                        return true;
                      });
  if (tty) std::cerr << '\n';
  if (!res) return report_failure(res, server);
  std::cerr << "job " << id << " " << status << (error.empty() ? "" : ": " + error) << '\n';
  const auto phi = cli->Get(("/v1/jobs/" + std::to_string(id) + "/phi").c_str());
  if (!phi || phi->status != 200) return report_failure(phi, server);
  const json p = json::parse(phi->body);
  const auto& mean = p["mean"];
  std::printf("# job %lld: bulk volume fraction after each tap (tap 0 = prepared pack)\n",
              static_cast<long long>(id));
  std::printf("# tap  phi_mean   std_error  realizations\n");
  for (std::size_t k = 0; k < mean["tap"].size(); ++k) {
    const auto& se = mean["standard_error"][k];
    std::printf("%5d  %.6f  %s  %d\n", mean["tap"][k].get<int>(), mean["phi"][k].get<double>(),
                se.is_null() ? "    -    " : (std::to_string(se.get<double>()).substr(0, 9)).c_str(),
                mean["count"][k].get<int>());
  }
  return status == "done" ? 0 : 1;
}

int status_command(std::optional<std::int64_t> job, const std::string& server) {
  auto cli = connect(server);
  if (job) {
    auto res = cli->Get(("/v1/jobs/" + std::to_string(*job)).c_str());
    if (!res || res->status != 200) return report_failure(res, server);
    json j = json::parse(res->body);
    j.erase("scene");
    std::cout << j.dump(2) << '\n';
    return 0;
  }
  auto res = cli->Get("/v1/jobs?limit=100");
  if (!res || res->status != 200) return report_failure(res, server);
  const json list = json::parse(res->body);
  std::printf("%6s  %-9s  %8s  %6s  %5s  %s\n", "job", "status", "progress", "grains", "taps",
              "created");
  for (const auto& j : list["jobs"])
    std::printf("%6lld  %-9s  %7.1f%%  %6d  %5d  %s\n", j["id"].get<long long>(),
                j["status"].get<std::string>().c_str(),
                100.0 * j["progress"]["fraction"].get<double>(), j["grains"].get<int>(),
                j["taps"].get<int>(), j["timings"]["created"].get<std::string>().c_str());
  return 0;
}

int cancel_command(std::int64_t job, const std::string& server) {
  auto cli = connect(server);
  auto res = cli->Delete(("/v1/jobs/" + std::to_string(job)).c_str());
  if (!res || res->status != 202) return report_failure(res, server);
  std::cerr << "job " << job << ": cancellation requested\n";
  return 0;
}

}  // namespace taplab::server
