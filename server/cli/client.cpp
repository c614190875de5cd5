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
#include <cmath>
#include <vector>

#include <unistd.h>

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

// What a transport failure means for someone at a terminal (httplib's names are terse).
const char* transport_meaning(httplib::Error err) {
  switch (err) {
    case httplib::Error::Connection:
      return "could not connect: nothing is listening there, or the host cannot be reached";
    case httplib::Error::ConnectionTimeout: return "no answer to the connection within 5 s";
    case httplib::Error::BindIPAddress: return "could not bind the local address";
    case httplib::Error::Read: return "the connection broke while reading the answer";
    case httplib::Error::Write: return "the connection broke while sending the request";
    case httplib::Error::SSLConnection:
    case httplib::Error::SSLServerVerification: return "the TLS handshake failed";
    default: return "";
  }
}

// Prints the service's error body (or the transport error, the URL tried and what to do about
// it) and returns the exit code.
int report_failure(const httplib::Result& res, const std::string& server, const std::string& path) {
  if (!res) {
    const httplib::Error err = res.error();
    const std::string meaning = transport_meaning(err);
    std::cerr << "taplab: cannot reach the taplab service at " << server << path << ": "
              << httplib::to_string(err) << " error" << (meaning.empty() ? "" : " (" + meaning + ")")
              << '\n';
    if (err == httplib::Error::Connection || err == httplib::Error::ConnectionTimeout)
      std::cerr << "  hint: start one with `taplab serve`, or point the client at a running one with "
                   "--server URL or TAPLAB_SERVER (tried "
                << server << ")\n";
    else if (err == httplib::Error::Read || err == httplib::Error::Write)
      std::cerr << "  hint: the daemon may have stopped or restarted; see its log, then retry\n";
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
  if (!res || res->status != 201) return report_failure(res, server, "/v1/jobs");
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
    const int code = report_failure(res, server, "/v1/sweeps");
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
    if (!now || now->status != 200) return report_failure(now, server, "/v1/sweeps/" + std::to_string(id));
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
  if (!summary || summary->status != 200)
    return report_failure(summary, server, "/v1/sweeps/" + std::to_string(id) + "/summary");
  print_summary(json::parse(summary->body));
  return status == "done" ? 0 : 1;
}

namespace {

// A duration as a person reads it: "45 s", "3 min 20 s", "2 h 05 min".
std::string duration_text(double seconds) {
  if (!(seconds >= 0.0)) return "-";
  const long s = std::lround(seconds);
  char buf[48];
  if (seconds < 1.0) return "<1 s";
  if (s < 60) std::snprintf(buf, sizeof buf, "%ld s", s);
  else if (s < 3600) std::snprintf(buf, sizeof buf, "%ld min %02ld s", s / 60, s % 60);
  else std::snprintf(buf, sizeof buf, "%ld h %02ld min", s / 3600, (s % 3600) / 60);
  return buf;
}

// Where a queued job stands: 1 + the queued jobs older than it (workers claim tasks oldest job
// first), out of every queued job. Nullopt when the list cannot be read.
struct QueuePlace {
  int position = 0;
  int queued = 0;
};

std::optional<QueuePlace> queue_place(httplib::Client& cli, std::int64_t id) {
  QueuePlace place{1, 0};
  for (int offset = 0;;) {
    auto res = cli.Get(("/v1/jobs?status=queued&limit=1000&offset=" + std::to_string(offset)).c_str());
    if (!res || res->status != 200) return std::nullopt;
    const json page = json::parse(res->body, nullptr, false);
    if (page.is_discarded() || !page["jobs"].is_array()) return std::nullopt;
    for (const auto& j : page["jobs"]) {
      ++place.queued;
      if (j.value("id", std::int64_t{0}) < id) ++place.position;
    }
    offset += static_cast<int>(page["jobs"].size());
    if (page["jobs"].empty() || offset >= page.value("total", 0)) return place;
  }
}

// The time a job has left. Until a few records have come in while we watch, it is the
// prediction made at submission (cost.predicted.elapsed_seconds) scaled by the records still to
// come; from then on, the records still to come at the mean wall time per record seen so far.
class Eta {
 public:
  explicit Eta(const json& job) {
    const json& predicted = job["cost"]["predicted"];
    if (predicted.is_object() && predicted["elapsed_seconds"].is_number())
      predicted_seconds_ = predicted["elapsed_seconds"].get<double>();
  }

  void record_seen(int done, bool live) {
    if (live && !first_live_) {
      first_live_ = std::chrono::steady_clock::now();
      done_at_first_live_ = done;
    }
  }

  // "ETA 3 min 20 s (predicted)", or "" when nothing says.
  std::string text(int done, int total) const {
    if (total <= 0 || done >= total) return "";
    const int measured_records = first_live_ ? done - done_at_first_live_ : 0;
    if (measured_records >= kMeasuredAfter) {
      const double per_record =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - *first_live_).count() /
          measured_records;
      return "ETA " + duration_text(per_record * (total - done)) + " (measured)";
    }
    if (!predicted_seconds_) return "";
    return "ETA " + duration_text(*predicted_seconds_ * (1.0 - static_cast<double>(done) / total)) +
           " (predicted)";
  }

 private:
  static constexpr int kMeasuredAfter = 3;  // records seen arrive before the rate is trusted
  std::optional<double> predicted_seconds_;
  std::optional<std::chrono::steady_clock::time_point> first_live_;
  int done_at_first_live_ = 0;
};

}  // namespace

int follow_command(std::int64_t id, const std::string& server) {
  auto cli = connect(server);
  cli->set_read_timeout(24 * 3600);
  const std::string path = "/v1/jobs/" + std::to_string(id);
  auto job_res = cli->Get(path.c_str());
  if (!job_res || job_res->status != 200) return report_failure(job_res, server, path);
  json job = json::parse(job_res->body);
  const bool tty = isatty(2);
  // In the queue: its place, a line each time it changes, until a worker claims it.
  std::string last_place;
  while (job.value("status", "") == "queued") {
    const auto place = queue_place(*cli, id);
    const std::string line =
        "job " + std::to_string(id) + " queued" +
        (place ? ": position " + std::to_string(place->position) + " of " + std::to_string(place->queued) +
                     " in the queue (" + std::to_string(place->position - 1) + " ahead)"
               : std::string());
    if (line != last_place) {
      std::cerr << (tty && !last_place.empty() ? "\r" : "") << line << (tty ? "   " : "\n") << std::flush;
      last_place = line;
    }
    std::this_thread::sleep_for(std::chrono::seconds(1));
    job_res = cli->Get(path.c_str());
    if (!job_res || job_res->status != 200) return report_failure(job_res, server, path);
    job = json::parse(job_res->body);
  }
  if (tty && !last_place.empty()) std::cerr << '\n';
  const int total = job["progress"].value("records_total", 1);
  const int backlog = job["progress"].value("records_done", 0);  // the stream replays these first
  Eta eta(job);
  int seen = 0;
  std::string status = job.value("status", "");
  std::string error;
  std::string buffer;
  bool announced = false;  // the "running" line, once, whether the job ran before we looked or not
  auto announce_running = [&](int done) {
    if (announced) return;
    announced = true;
    const std::string left = eta.text(done, total);
    std::cerr << "job " << id << " running" << (left.empty() ? "" : ": " + left) << '\n';
  };
  if (status == "running") announce_running(backlog);
  auto on_event = [&](const std::string& event, const json& data) {
    if (event == "tap") {
      ++seen;
      eta.record_seen(seen, seen > backlog);
      char line[200];
      std::snprintf(line, sizeof line, "%s %3.0f%%  r%d tap %d  phi = %.5f  settle %.3f s",
                    bar(static_cast<double>(seen) / total).c_str(), 100.0 * seen / total,
                    data.value("realization", 0), data.value("tap", 0), data.value("phi", 0.0),
                    data.value("settle_time", 0.0));
      const std::string left = eta.text(seen, total);
      std::cerr << (tty ? "\r" : "") << line << (left.empty() ? "" : "  " + left) << (tty ? "   " : "\n")
                << std::flush;
    } else if (event == "status") {
      status = data.value("status", status);
      if (status == "running" && seen == 0) announce_running(0);
      if (data.contains("error")) error = data["error"].get<std::string>();
    }
  };
  auto res = cli->Get((path + "/events").c_str(),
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
  if (!res) return report_failure(res, server, path + "/events");
  std::cerr << "job " << id << " " << status << (error.empty() ? "" : ": " + error) << '\n';
  const auto phi = cli->Get((path + "/phi").c_str());
  if (!phi || phi->status != 200) return report_failure(phi, server, path + "/phi");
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

namespace {

// One row of `taplab status`: id, state, taps done/total (all realizations, tap 0 not counted),
// owner, created (UTC, to the second) and the time left.
std::vector<std::string> status_row(const json& j) {
  int done = 0, planned = 0;
  for (const auto& r : j["progress"].value("realizations", json::array())) {
    done += r.value("taps_done", 0);
    planned += r.value("taps_total", 0);
  }
  std::string created = j["timings"].value("created", std::string("-"));
  if (created.size() >= 19) created = created.substr(0, 10) + " " + created.substr(11, 8);
  std::string eta = "-";
  const std::string state = j.value("status", "");
  if (state == "running") {
    const json& server_eta = j["timings"]["eta_seconds"];
    const json& predicted = j["cost"]["predicted"];
    if (server_eta.is_number()) eta = duration_text(server_eta.get<double>());
    else if (predicted.is_object() && predicted["elapsed_seconds"].is_number())
      eta = "~" + duration_text(predicted["elapsed_seconds"].get<double>() *
                                (1.0 - j["progress"].value("fraction", 0.0)));
  } else if (state == "queued") {
    const json& predicted = j["cost"]["predicted"];
    if (predicted.is_object() && predicted["elapsed_seconds"].is_number())
      eta = "~" + duration_text(predicted["elapsed_seconds"].get<double>()) + " once started";
  }
  return {std::to_string(j.value("id", std::int64_t{0})), state,
          std::to_string(done) + "/" + std::to_string(planned),
          j["owner"].is_string() ? j["owner"].get<std::string>() : "-", created, eta};
}

// Columns as wide as their widest cell, two spaces apart; the id right-aligned.
void print_table(const std::vector<std::vector<std::string>>& rows) {
  std::vector<std::size_t> width;
  for (const auto& row : rows)
    for (std::size_t c = 0; c < row.size(); ++c) {
      if (width.size() <= c) width.push_back(0);
      width[c] = std::max(width[c], row[c].size());
    }
  for (const auto& row : rows) {
    std::string line;
    for (std::size_t c = 0; c < row.size(); ++c) {
      const std::string pad(width[c] - row[c].size(), ' ');
      if (c > 0) line += "  ";
      line += c == 0 ? pad + row[c] : c + 1 == row.size() ? row[c] : row[c] + pad;
    }
    std::cout << line << '\n';
  }
}

const std::vector<std::string> kStatusHeader{"ID", "STATE", "TAPS", "OWNER", "CREATED", "ETA"};

}  // namespace

int status_command(std::optional<std::int64_t> job, const std::string& server, bool as_json) {
  auto cli = connect(server);
  if (job) {
    const std::string path = "/v1/jobs/" + std::to_string(*job);
    auto res = cli->Get(path.c_str());
    if (!res || res->status != 200) return report_failure(res, server, path);
    json j = json::parse(res->body);
    if (as_json) {
      j.erase("scene");
      std::cout << j.dump(2) << '\n';
      return 0;
    }
    print_table({kStatusHeader, status_row(j)});
    for (const auto& r : j["progress"].value("realizations", json::array()))
      std::cout << "  realization " << r.value("realization", 0) << ": " << r.value("status", "") << ", "
                << r.value("taps_done", 0) << "/" << r.value("taps_total", 0) << " taps, "
                << r.value("attempts", 0) << " attempt(s)\n";
    if (j["error"].is_string()) std::cout << "  error: " << j["error"].get<std::string>() << '\n';
    return 0;
  }
  const std::string path = "/v1/jobs?limit=100";
  auto res = cli->Get(path.c_str());
  if (!res || res->status != 200) return report_failure(res, server, path);
  const json list = json::parse(res->body);
  if (as_json) {
    std::cout << list.dump(2) << '\n';
    return 0;
  }
  std::vector<std::vector<std::string>> rows{kStatusHeader};
  for (const auto& j : list["jobs"]) rows.push_back(status_row(j));
  print_table(rows);
  if (list.value("total", 0) > static_cast<int>(list["jobs"].size()))
    std::cout << "(the latest " << list["jobs"].size() << " of " << list["total"] << " jobs)\n";
  return 0;
}

int cancel_command(std::int64_t job, const std::string& server) {
  auto cli = connect(server);
  auto res = cli->Delete(("/v1/jobs/" + std::to_string(job)).c_str());
  if (!res || res->status != 202) return report_failure(res, server, "/v1/jobs/" + std::to_string(job));
  std::cerr << "job " << job << ": cancellation requested\n";
  return 0;
}

int health_command(const std::string& server) {
  auto cli = connect(server);
  cli->set_read_timeout(10);
  auto res = cli->Get("/v1/health");
  if (!res || res->status != 200) return report_failure(res, server, "/v1/health");
  std::cout << res->body << (res->body.empty() || res->body.back() != '\n' ? "\n" : "");
  return 0;
}

}  // namespace taplab::server
