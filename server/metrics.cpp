#include "server/metrics.hpp"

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

std::string Metrics::render() const {
  std::lock_guard lock(mu_);
  std::ostringstream out;
  out.precision(17);
  out << "# HELP taplab_taps_finished_total Taps finished by this daemon's workers.\n"
      << "# TYPE taplab_taps_finished_total counter\n"
      << "taplab_taps_finished_total " << taps_ << "\n"
      << "# HELP taplab_particle_steps_total Particle-steps integrated by this daemon's workers.\n"
      << "# TYPE taplab_particle_steps_total counter\n"
      << "taplab_particle_steps_total " << particle_steps_ << "\n"
      << "# HELP taplab_particle_steps_per_second Throughput of the most recently finished tap.\n"
      << "# TYPE taplab_particle_steps_per_second gauge\n"
      << "taplab_particle_steps_per_second " << recent_rate_ << "\n"
      << "# HELP taplab_tap_seconds_total Wall time spent in taps.\n"
      << "# TYPE taplab_tap_seconds_total counter\n"
      << "taplab_tap_seconds_total " << tap_seconds_ << "\n"
      << "# HELP taplab_checkpoints_total Checkpoints written.\n"
      << "# TYPE taplab_checkpoints_total counter\n"
      << "taplab_checkpoints_total " << checkpoints_ << "\n"
      << "# HELP taplab_checkpoint_seconds_total Wall time spent making and encoding checkpoints.\n"
      << "# TYPE taplab_checkpoint_seconds_total counter\n"
      << "taplab_checkpoint_seconds_total " << checkpoint_seconds_ << "\n"
      << "# HELP taplab_checkpoint_bytes_total Bytes of checkpoints written.\n"
      << "# TYPE taplab_checkpoint_bytes_total counter\n"
      << "taplab_checkpoint_bytes_total " << checkpoint_bytes_ << "\n"
      << "# HELP taplab_wal_checkpoints_total WAL checkpoints run by the daemon's checkpoint thread.\n"
      << "# TYPE taplab_wal_checkpoints_total counter\n"
      << "taplab_wal_checkpoints_total " << wal_checkpoints_ << "\n"
      << "# HELP taplab_wal_checkpoint_seconds_total Wall time of those checkpoints (off the workers' path).\n"
      << "# TYPE taplab_wal_checkpoint_seconds_total counter\n"
      << "taplab_wal_checkpoint_seconds_total " << wal_seconds_ << "\n"
      << "# HELP taplab_wal_frames Frames in the store's write-ahead log at the last checkpoint.\n"
      << "# TYPE taplab_wal_frames gauge\n"
      << "taplab_wal_frames " << wal_frames_ << "\n"
      << "# HELP taplab_http_requests_total HTTP requests by route and status code.\n"
      << "# TYPE taplab_http_requests_total counter\n";
  for (const auto& [key, n] : http_)
    out << "taplab_http_requests_total{route=\"" << key.first << "\",code=\"" << key.second
        << "\"} " << n << "\n";
  return out.str();
}

}  // namespace taplab::server
