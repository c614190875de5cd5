// One line per event on stderr, with a UTC timestamp; safe from any thread.
#pragma once

#include <string>

namespace taplab::server {

void log_line(const std::string& message);

}  // namespace taplab::server
