// taplab: the command line. `taplab run scene.json`, `taplab validate scene.json`.
#include <cstdlib>
#include <iostream>
#include <string>
#include <vector>

#include "server/run_job.hpp"

namespace {

const char* kUsage =
    "usage:\n"
    "  taplab run SCENE.json [--db FILE] [--dump FINAL.xyz] [--threads N]\n"
    "      run a tap-protocol job; one progress line per tap on stderr, a JSON summary on stdout\n"
    "  taplab validate SCENE.json\n"
    "      check a scene; prints every problem with its JSON pointer, exit 2 if any\n";

int usage_error(const std::string& why) {
  std::cerr << "taplab: " << why << "\n" << kUsage;
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  if (args.empty() || args[0] == "--help" || args[0] == "-h" || args[0] == "help") {
    std::cout << kUsage;
    return args.empty() ? 2 : 0;
  }
  const std::string cmd = args[0];
  if (cmd == "validate") {
    if (args.size() != 2) return usage_error("validate takes one scene file");
    return taplab::server::validate_command(args[1]);
  }
  if (cmd == "run") {
    taplab::server::RunOptions opt;
    std::string scene;
    for (std::size_t k = 1; k < args.size(); ++k) {
      const std::string& a = args[k];
      auto value = [&](const char* flag) -> std::string {
        if (k + 1 >= args.size()) throw std::invalid_argument(std::string(flag) + " needs a value");
        return args[++k];
      };
      try {
        if (a == "--db") opt.db = value("--db");
        else if (a == "--dump") opt.dump = value("--dump");
        else if (a == "--threads") {
          const std::string v = value("--threads");
          std::size_t used = 0;
          opt.threads = std::stoi(v, &used);
          if (used != v.size() || opt.threads < 1) throw std::invalid_argument("bad");
        } else if (!a.empty() && a[0] == '-') return usage_error("unknown option " + a);
        else if (scene.empty()) scene = a;
        else return usage_error("more than one scene file given");
      } catch (const std::invalid_argument& e) {
        return usage_error(a == "--threads" ? "--threads needs a whole number >= 1" : e.what());
      } catch (const std::out_of_range&) {
        return usage_error("--threads out of range");
      }
    }
    if (scene.empty()) return usage_error("run needs a scene file");
    try {
      return taplab::server::run_command(scene, opt);
    } catch (const std::exception& e) {
      std::cerr << "taplab: " << e.what() << '\n';
      return 1;
    }
  }
  return usage_error("unknown command " + cmd);
}
