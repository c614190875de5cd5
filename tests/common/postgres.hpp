// PostgreSQL for the tests: the URL of a running server, and a fresh database on it per test.
//
// postgres_server_url() finds the server, in this order:
//   1. TAPLAB_TEST_POSTGRES: the URL of a server someone runs (postgresql://user@host:port/db);
//   2. TAPLAB_TEST_POSTGRES_FILE: a file holding that URL, when the file exists -- ctest sets it
//      to the file the fixture test "postgres_server_start" writes (tests/CMakeLists.txt), so
//      that the many test processes of one ctest run share one server;
//   3. otherwise a private server for this process, started with tests/postgres-server.sh on
//      first use and stopped when the process exits.
// When no server can be had it throws, saying what is missing: a PostgreSQL test fails rather
// than passing silently. TAPLAB_SKIP_POSTGRES=1 is the one way to skip them (postgres_skipped()).
#pragma once

#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <pqxx/pqxx>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <system_error>
#include <utility>

namespace taplab::test {

// True when TAPLAB_SKIP_POSTGRES=1: the PostgreSQL tests skip (GTEST_SKIP) instead of failing.
inline bool postgres_skipped() {
  const char* skip = std::getenv("TAPLAB_SKIP_POSTGRES");
  return skip != nullptr && std::string(skip) == "1";
}
inline constexpr const char* kPostgresSkipReason =
    "TAPLAB_SKIP_POSTGRES=1: the PostgreSQL tests are skipped";

namespace postgres_detail {

inline std::string trim(std::string s) {
  const auto first = s.find_first_not_of(" \t\r\n");
  if (first == std::string::npos) return "";
  const auto last = s.find_last_not_of(" \t\r\n");
  return s.substr(first, last - first + 1);
}

inline std::string shell_quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) {
    if (c == '\'')
      out += "'\\''";
    else
      out += c;
  }
  return out + "'";
}

// Runs a shell command; its exit status, and stdout and stderr together in `output`.
inline int run(const std::string& command, std::string& output) {
  output.clear();
  FILE* pipe = ::popen((command + " 2>&1").c_str(), "r");
  if (pipe == nullptr) {
    output = "popen failed";
    return -1;
  }
  char buffer[4096];
  std::size_t n = 0;
  while ((n = std::fread(buffer, 1, sizeof buffer, pipe)) > 0) output.append(buffer, n);
  const int status = ::pclose(pipe);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

inline std::string script_path() {
#ifdef TAPLAB_SOURCE_DIR
  return std::string(TAPLAB_SOURCE_DIR) + "/tests/postgres-server.sh";
#else
  return "";
#endif
}

// A server of this process's own, stopped (and its directory removed) at exit.
class PrivateServer {
 public:
  PrivateServer() : owner_(::getpid()) {
    const std::string script = script_path();
    if (script.empty())
      throw std::runtime_error(
          "PostgreSQL for the tests: TAPLAB_TEST_POSTGRES and TAPLAB_TEST_POSTGRES_FILE are not "
          "set, and this test binary was built without TAPLAB_SOURCE_DIR, so it cannot find "
          "tests/postgres-server.sh to start a server of its own");
    if (!std::filesystem::exists(script))
      throw std::runtime_error("PostgreSQL for the tests: " + script + " is missing");
    std::string pattern = "/tmp/taplab-pgserver-XXXXXX";
    if (::mkdtemp(pattern.data()) == nullptr)
      throw std::runtime_error("PostgreSQL for the tests: mkdtemp " + pattern + " failed");
    dir_ = pattern;
    std::string output;
    const int status = run("bash " + shell_quote(script) + " start " + shell_quote(dir_), output);
    std::ifstream in(dir_ + "/url");
    std::getline(in, url_);
    url_ = trim(url_);
    if (status != 0 || url_.empty()) {
      std::string ignored;
      run("bash " + shell_quote(script) + " stop " + shell_quote(dir_), ignored);
      throw std::runtime_error(
          "PostgreSQL for the tests: could not start a server (" + script + " start exited with " +
          std::to_string(status) + "): " + trim(output) +
          "\nSet TAPLAB_TEST_POSTGRES to the URL of a running server, or TAPLAB_SKIP_POSTGRES=1 "
          "to skip the PostgreSQL tests.");
    }
  }
  ~PrivateServer() {
    if (::getpid() != owner_) return;  // a forked child does not own the server
    std::string output;
    if (run("bash " + shell_quote(script_path()) + " stop " + shell_quote(dir_), output) != 0)
      std::cerr << "PostgreSQL for the tests: stopping the server in " << dir_
                << " failed: " << output << "\n";
  }
  PrivateServer(const PrivateServer&) = delete;
  PrivateServer& operator=(const PrivateServer&) = delete;

  const std::string& url() const { return url_; }

 private:
  pid_t owner_;
  std::string dir_;
  std::string url_;
};

// The one private server of the process, started on first use; a failure to start is
// remembered (every later call throws the same error at once instead of trying again).
struct PrivateServerHolder {
  std::unique_ptr<PrivateServer> server;
  std::string error;
};
inline PrivateServerHolder& private_server() {
  static PrivateServerHolder holder = [] {
    PrivateServerHolder h;
    try {
      h.server = std::make_unique<PrivateServer>();
    } catch (const std::exception& e) {
      h.error = e.what();
    }
    return h;
  }();
  return holder;
}

}  // namespace postgres_detail

// The base URL of a running PostgreSQL server (a database to connect to for CREATE DATABASE),
// as the header's comment says. Throws std::runtime_error, naming what is missing, when there is
// none to be had.
inline std::string postgres_server_url() {
  if (const char* url = std::getenv("TAPLAB_TEST_POSTGRES"); url != nullptr && *url != '\0')
    return url;
  if (const char* file = std::getenv("TAPLAB_TEST_POSTGRES_FILE"); file != nullptr && *file != '\0') {
    std::error_code ec;
    if (std::filesystem::exists(file, ec)) {
      std::ifstream in(file);
      std::stringstream text;
      text << in.rdbuf();
      const std::string url = postgres_detail::trim(text.str());
      if (url.empty())
        throw std::runtime_error(std::string("PostgreSQL for the tests: ") + file +
                                 " (TAPLAB_TEST_POSTGRES_FILE) is empty");
      return url;
    }
  }
  postgres_detail::PrivateServerHolder& holder = postgres_detail::private_server();
  if (!holder.server) throw std::runtime_error(holder.error);
  return holder.server->url();
}

// `url` with its database (the path) replaced by `database`; the query string stays.
inline std::string postgres_url_with_database(const std::string& url, const std::string& database) {
  const auto scheme = url.find("://");
  if (scheme == std::string::npos)
    throw std::runtime_error("PostgreSQL for the tests: '" + url +
                             "' is not a postgresql:// URL");
  const auto authority_end = url.find_first_of("/?#", scheme + 3);
  if (authority_end == std::string::npos) return url + "/" + database;
  const auto path_end = url.find_first_of("?#", authority_end);
  return url.substr(0, authority_end) + "/" + database +
         (path_end == std::string::npos ? "" : url.substr(path_end));
}

// A fresh, empty database on the test server, dropped (WITH (FORCE): whoever is still connected
// is disconnected) when the object goes. Its name is unique across processes and runs: the pid,
// a counter of this process and random bits.
class TestDatabase {
 public:
  TestDatabase() : TestDatabase(postgres_server_url()) {}
  explicit TestDatabase(std::string server_url) : server_url_(std::move(server_url)) {
    static std::atomic<unsigned> counter{0};
    std::random_device random;
    char bits[9];
    std::snprintf(bits, sizeof bits, "%08x", static_cast<unsigned>(random()));
    name_ = "taplab_test_" + std::to_string(::getpid()) + "_" + std::to_string(counter++) + "_" +
            bits;
    url_ = postgres_url_with_database(server_url_, name_);
    try {
      pqxx::connection c(server_url_);
      pqxx::nontransaction tx(c);
      // FILE_COPY (PostgreSQL 15+) copies the small template's files: ~5 ms instead of ~50 ms
      // for the default WAL_LOG, which writes every page of the template to the WAL.
      tx.exec("CREATE DATABASE " + tx.quote_name(name_) +
              (c.server_version() >= 150000 ? " STRATEGY FILE_COPY" : ""));
    } catch (const std::exception& e) {
      throw std::runtime_error("PostgreSQL for the tests: cannot create database " + name_ +
                               " on " + server_url_ + ": " + e.what());
    }
  }
  ~TestDatabase() {
    try {
      pqxx::connection c(server_url_);
      pqxx::nontransaction tx(c);
      tx.exec("DROP DATABASE IF EXISTS " + tx.quote_name(name_) +
              (c.server_version() >= 130000 ? " WITH (FORCE)" : ""));
    } catch (const std::exception& e) {
      std::cerr << "PostgreSQL for the tests: cannot drop database " << name_ << " on "
                << server_url_ << ": " << e.what() << "\n";
    }
  }
  TestDatabase(const TestDatabase&) = delete;
  TestDatabase& operator=(const TestDatabase&) = delete;

  // The URL of this database (the server's URL with the database replaced).
  const std::string& url() const { return url_; }
  const std::string& name() const { return name_; }
  const std::string& server_url() const { return server_url_; }

 private:
  std::string server_url_;
  std::string name_;
  std::string url_;
};

}  // namespace taplab::test
