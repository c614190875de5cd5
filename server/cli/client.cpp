#include "server/cli/client.hpp"

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <map>
#include <optional>
#include <sstream>
#include <thread>
#include <chrono>

#include <httplib.h>
#include <nlohmann/json.hpp>

namespace taplab::server {

namespace {

using nlohmann::json;

std::unique_ptr<httplib::Client> connect(const std::string& server) {
  auto cli = std::make_unique<httplib::Client>(server);
  if (const char* token = std::getenv("TAPLAB_TOKEN"); token && *token) cli->set_bearer_token_auth(token);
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

// The file a request's body is read from; nullopt, saying why on stderr, when it cannot be read.
std::optional<std::string> read_request(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    std::cerr << "taplab: cannot read " << path << '\n';
    return std::nullopt;
  }
  std::ostringstream body;
  body << in.rdbuf();
  return body.str();
}

std::string bar(double fraction, int width = 30) {
  const int full = static_cast<int>(fraction * width + 0.5);
  return "[" + std::string(std::max(0, std::min(width, full)), '#') +
         std::string(std::max(0, width - full), '.') + "]";
}

}  // namespace

int submit_command(const std::string& scene_path, const std::string& server, bool follow) {
  const auto body = read_request(scene_path);
  if (!body) return 2;
  auto cli = connect(server);
  auto res = cli->Post("/v1/jobs", *body, "application/json");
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

namespace {

std::string point_text(const json& point) {
  std::string s;
  for (auto it = point.begin(); it != point.end(); ++it) s += (s.empty() ? "" : " ") + it.key() + "=" + it->dump();
  return s;
}

std::string value_text(const json& ve, const char* format) {
  if (!ve.is_object() || !ve["value"].is_number()) return "-";
  char buf[96];
  std::snprintf(buf, sizeof buf, format, ve["value"].get<double>());
  std::string s = buf;
  if (ve["error"].is_number()) {
    std::snprintf(buf, sizeof buf, format, ve["error"].get<double>());
    s += "±" + std::string(buf);
  }
  return s;
}

void print_summary(const json& summary) {
  std::printf("# sweep %lld: per point the fit phi(n) = phi_inf - (phi_inf - phi_0) exp(-(n/tau)^c), and D\n",
              summary["sweep"].get<long long>());
  std::printf("# %-5s %-6s %-16s %-22s %-22s %-22s %-18s %s\n", "child", "job", "phi(last)", "phi_inf", "tau [taps]",
              "c", "D [d^2/tap]", "point");
  for (const auto& p : summary["points"]) {
    const json& fit = p["fit"];
    const bool ok = fit.is_object() && fit.value("converged", false);
    const json none;
    const json& par = ok ? fit["parameters"] : none;
    json d = nullptr;
    if (p["diffusion"].is_object())
      d = {{"value", p["diffusion"]["D"]}, {"error", p["diffusion"]["standard_error"]}};
    std::printf("  %-5d %-6lld %-16s %-22s %-22s %-22s %-18s %s%s\n", p["child"].get<int>(),
                p["job"].get<long long>(), value_text(p.value("phi_last", json()), "%.5f").c_str(),
                ok ? value_text(par["phi_inf"], "%.5f").c_str() : "-", ok ? value_text(par["tau"], "%.4g").c_str() : "-",
                ok ? value_text(par["c"], "%.3f").c_str() : "-", value_text(d, "%.3g").c_str(),
                point_text(p["point"]).c_str(),
                p["status"] != "done" ? ("  (" + p["status"].get<std::string>() + ")").c_str()
                : (!ok && fit.is_object()) ? ("  (fit: " + fit.value("message", std::string()) + ")").c_str() : "");
  }
  for (const auto& law : summary["power_laws"]) {
    const std::string held = point_text(law["axes_held"]);
    std::printf("# across V, holding %s:\n", held.empty() ? "nothing else" : held.c_str());
    if (law["tau"].is_object())
      std::printf("#   tau = a V^-beta: beta = %s (%d points)\n", value_text(law["tau"]["beta"], "%.3f").c_str(),
                  law["tau"]["points"].get<int>());
    else std::printf("#   tau(V): %s\n", law.value("tau_note", std::string()).c_str());
    if (law["diffusion"].is_object())
      std::printf("#   D = b V^beta: beta = %s (%d points)\n", value_text(law["diffusion"]["beta"], "%.3f").c_str(),
                  law["diffusion"]["points"].get<int>());
    else std::printf("#   D(V): %s\n", law.value("diffusion_note", std::string()).c_str());
  }
}

}  // namespace

int sweep_command(const std::string& path, const std::string& server, bool follow) {
  const auto body = read_request(path);
  if (!body) return 2;
  auto cli = connect(server);
  auto res = cli->Post("/v1/sweeps", *body, "application/json");
  if (!res || res->status != 201) {
    const int code = report_failure(res, server);
    if (res) try {
        for (const auto& e : json::parse(res->body).value("errors", json::array()))
          if (e["child"].is_number())
            std::cerr << "  child " << e["child"] << " (" << point_text(e["point"]) << ")"
                      << (e["axis"].is_string() ? ", axis " + e["axis"].get<std::string>() : std::string()) << ": "
                      << e.value("field", "") << ": " << e.value("detail", "") << '\n';
      } catch (const std::exception&) {
      }
    return code;
  }
  json sweep = json::parse(res->body);
  const std::int64_t id = sweep.at("id");
  const json& pred = sweep["prediction"];
  std::cerr << "submitted sweep " << id << ": " << sweep["children"] << " jobs";
  if (pred.is_object() && pred["core_hours"].is_number()) {
    char line[160];
    std::snprintf(line, sizeof line, "; predicted %.3g core-hours, %.3g h elapsed with %d worker(s)",
                  pred["core_hours"].get<double>(), pred["elapsed_seconds"].get<double>() / 3600.0,
                  pred["workers"].get<int>());
    std::cerr << line;
  }
  std::cerr << '\n';
  for (const auto& j : sweep["jobs"])
    std::cerr << "  child " << j["child"] << ": job " << j["job"] << "  " << point_text(j["point"]) << '\n';
  if (!follow) {
    std::cout << res->body;
    return 0;
  }
  std::map<std::int64_t, std::string> last;  // per job: its last line
  std::string status = sweep.value("status", "");
  for (;;) {
    auto now = cli->Get(("/v1/sweeps/" + std::to_string(id)).c_str());
    if (!now || now->status != 200) return report_failure(now, server);
    sweep = json::parse(now->body);
    status = sweep.value("status", "");
    for (const auto& j : sweep["jobs"]) {
      const json& p = j["progress"];
      char line[400];
      std::snprintf(line, sizeof line, "sweep %lld child %d job %lld %-9s %5.1f%% (%d/%d records)  %s%s",
                    static_cast<long long>(id), j["child"].get<int>(), j["job"].get<long long>(),
                    j["status"].get<std::string>().c_str(), 100.0 * p["fraction"].get<double>(),
                    p["records_done"].get<int>(), p["records_total"].get<int>(), point_text(j["point"]).c_str(),
                    j["error"].is_string() ? (": " + j["error"].get<std::string>()).c_str() : "");
      std::string& seen = last[j["job"].get<std::int64_t>()];
      if (seen != line) {
        seen = line;
        std::cerr << line << '\n';
      }
    }
    if (status == "done" || status == "failed" || status == "cancelled") break;
    std::this_thread::sleep_for(std::chrono::seconds(2));
  }
  std::cerr << "sweep " << id << " " << status << '\n';
  auto summary = cli->Get(("/v1/sweeps/" + std::to_string(id) + "/summary").c_str());
  if (!summary || summary->status != 200) return report_failure(summary, server);
  print_summary(json::parse(summary->body));
  return status == "done" ? 0 : 1;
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

int health_command(const std::string& server) {
  auto cli = connect(server);
  cli->set_read_timeout(10);
  auto res = cli->Get("/v1/health");
  if (!res || res->status != 200) return report_failure(res, server);
  std::cout << res->body << (res->body.empty() || res->body.back() != '\n' ? "\n" : "");
  return 0;
}

}  // namespace taplab::server
