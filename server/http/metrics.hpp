// Counters behind GET /metrics (Prometheus text format). Thread-safe.
#pragma once

#include <atomic>
#include <cstdint>
#include <map>
#include <mutex>
#include <string>
#include <utility>

namespace taplab::server {

class Metrics {
 public:
  void http_request(const std::string& route, int code);
  void tap_finished(std::int64_t particle_steps, double wall_seconds);
  void checkpoint_written(double seconds, std::size_t bytes);
  // A WAL checkpoint of the daemon's own thread: its wall time and the WAL's frames then.
  void wal_checkpointed(double seconds, int log_frames);

  // Text exposition; `queue` lines (queue depth, jobs by status) are appended by the caller.
  std::string render() const;

 private:
  mutable std::mutex mu_;
  std::map<std::pair<std::string, int>, std::int64_t> http_;
  std::int64_t taps_ = 0, particle_steps_ = 0, checkpoints_ = 0, checkpoint_bytes_ = 0;
  double tap_seconds_ = 0, checkpoint_seconds_ = 0;
  double recent_rate_ = 0;  // particle-steps per second of the last finished tap
  std::int64_t wal_checkpoints_ = 0;
  double wal_seconds_ = 0;
  int wal_frames_ = 0;
};

}  // namespace taplab::server
