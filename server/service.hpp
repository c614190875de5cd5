// `taplab serve`: the HTTP daemon. Routes are thin: they validate, read or write the store, and
// answer JSON; simulations run only in the worker pool.
#pragma once

#include <atomic>
#include <cstddef>
#include <memory>
#include <string>

#include "server/metrics.hpp"
#include "server/worker_pool.hpp"

namespace httplib {
class Server;
}

namespace taplab::server {

struct ServeOptions {
  std::string db = "taplab.db";
  std::string bind = "127.0.0.1";
  int port = 8080;                       // 0: an ephemeral port (tests)
  int workers = 1;
  int threads_per_worker = 1;
  int checkpoint_every = 5;
  double lease_seconds = 30.0;
  std::size_t max_body_bytes = 64u << 20;
  int max_queued_jobs = 1000;
  int http_threads = 16;                 // event streams hold one each
};

class Service {
 public:
  explicit Service(ServeOptions options);
  ~Service();

  // Binds the socket and starts the workers; returns the port. Requests are served by run().
  int start();
  void run();   // blocks until stop()
  void stop();  // stops accepting, lets running taps reach a checkpoint, stops the workers
  bool running() const;

 private:
  void routes();

  ServeOptions opt_;
  Metrics metrics_;
  std::unique_ptr<WorkerPool> workers_;
  std::unique_ptr<httplib::Server> http_;
  std::atomic<bool> stopping_{false};
  std::atomic<bool> serving_{false};
  int port_ = 0;
};

// `taplab serve ...` with signal handling (SIGTERM, SIGINT: clean stop). Returns the exit code.
int serve_command(const ServeOptions& options);

}  // namespace taplab::server
