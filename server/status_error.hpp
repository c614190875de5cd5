// An error that knows how the service answers it: an HTTP status, a short reason and, as what(),
// the detail (naming the job, the parameter, the tap). Thrown anywhere under a route (the
// figures and the comparison throw it too) and turned into {"error", "detail"} with that status
// in one place, the service's exception handler (server/http/service.cpp).
#pragma once

#include <stdexcept>
#include <string>
#include <utility>

namespace taplab::server {

class StatusError : public std::runtime_error {
 public:
  StatusError(int status, std::string error, const std::string& detail)
      : std::runtime_error(detail), status_(status), error_(std::move(error)) {}
  int status() const { return status_; }
  const std::string& error() const { return error_; }

 private:
  int status_;
  std::string error_;
};

}  // namespace taplab::server
