#include "server/http/metrics.hpp"

#include <sstream>

namespace taplab::server {

void Metrics::http_request(const std::string& route, int code) {
  std::lock_guard lock(mu_);
  ++http_[{route, code}];
}

void Metrics::tap_finished(std::int64_t particle_steps, double wall_seconds) {
  std::lock_guard lock(mu_);
  ++taps_;
  particle_steps_ += particle_steps;
  tap_seconds_ += wall_seconds;
  if (wall_seconds > 0) recent_rate_ = particle_steps / wall_seconds;
}

void Metrics::checkpoint_written(double seconds, std::size_t bytes) {
  std::lock_guard lock(mu_);
  ++checkpoints_;
  checkpoint_seconds_ += seconds;
  checkpoint_bytes_ += static_cast<std::int64_t>(bytes);
}

void Metrics::wal_checkpointed(double seconds, int log_frames) {
  std::lock_guard lock(mu_);
  ++wal_checkpoints_;
  wal_seconds_ += seconds;
  wal_frames_ = log_frames;
}

namespace {

// One metric in the text exposition: its HELP and TYPE lines and its value.
template <class T>
void metric(std::ostringstream& out, const char* name, const char* type, const char* help, T value) {
  out << "# HELP " << name << " " << help << "\n"
      << "# TYPE " << name << " " << type << "\n"
      << name << " " << value << "\n";
}

}  // namespace

std::string Metrics::render() const {
  std::lock_guard lock(mu_);
  std::ostringstream out;
  out.precision(17);
  metric(out, "taplab_taps_finished_total", "counter", "Taps finished by this daemon's workers.", taps_);
  metric(out, "taplab_particle_steps_total", "counter",
         "Particle-steps integrated by this daemon's workers.", particle_steps_);
  metric(out, "taplab_particle_steps_per_second", "gauge", "Throughput of the most recently finished tap.",
         recent_rate_);
  metric(out, "taplab_tap_seconds_total", "counter", "Wall time spent in taps.", tap_seconds_);
  metric(out, "taplab_checkpoints_total", "counter", "Checkpoints written.", checkpoints_);
  metric(out, "taplab_checkpoint_seconds_total", "counter",
         "Wall time spent making and encoding checkpoints.", checkpoint_seconds_);
  metric(out, "taplab_checkpoint_bytes_total", "counter", "Bytes of checkpoints written.", checkpoint_bytes_);
  metric(out, "taplab_wal_checkpoints_total", "counter",
         "WAL checkpoints by the daemon's checkpoint thread that found new frames to copy.", wal_checkpoints_);
  metric(out, "taplab_wal_checkpoint_seconds_total", "counter",
         "Wall time of those checkpoints (off the workers' path).", wal_seconds_);
  metric(out, "taplab_wal_frames", "gauge", "Frames in the store's write-ahead log at the last checkpoint.",
         wal_frames_);
  out << "# HELP taplab_http_requests_total HTTP requests by route and status code.\n"
      << "# TYPE taplab_http_requests_total counter\n";
  for (const auto& [key, n] : http_)
    out << "taplab_http_requests_total{route=\"" << key.first << "\",code=\"" << key.second
        << "\"} " << n << "\n";
  return out.str();
}

}  // namespace taplab::server
