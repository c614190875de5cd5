// taplab: the command line.
#include <cstdlib>
#include <functional>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include "server/cli/analyze.hpp"
#include "server/cli/client.hpp"
#include "server/jobs/run_job.hpp"
#include "server/jobs/worker_command.hpp"
#include "server/http/service.hpp"

namespace {

const char* kUsage =
    "usage: (taplab --version prints the version; taplab COMMAND --help one command's usage)\n"
    "  taplab run SCENE.json [--db FILE] [--dump FINAL.xyz [--dump-every N]] [--threads N]\n"
    "      run a tap-protocol job in this process; one progress line per tap on stderr,\n"
    "      a JSON summary on stdout; --dump: realization 0's final state as extended XYZ;\n"
    "      --dump-every N: that file a trajectory instead, a frame after tap 0, every N-th\n"
    "      tap and the last (each frame as --dump writes one, as it comes); --threads N\n"
    "      (default 1): up to N realizations side by side, one per thread, and threads\n"
    "      beyond the realizations' number share their steps (N = 2 with one realization:\n"
    "      two threads step it; the same bits either way)\n"
    "  taplab validate SCENE.json\n"
    "      check a scene; prints every problem with its JSON pointer, exit 2 if any\n"
    "  taplab analyze PACKING --observe voronoi,gr,forces [--box XMIN XMAX YMIN YMAX ZMIN ZMAX]\n"
    "               [--slab ZLO ZHI] [--per-grain OUT.csv] [--diameter D] [--stiffness KN]\n"
    "               [--bins N] [--frozen-type T[,T...]] [--timestep T|last|all]\n"
    "               [--walls pack | --walls ZMIN ZMAX] [--series-only]\n"
    "      the service's analyses on a packing you bring (PACKING -: standard input): `x y z`\n"
    "      rows, extended XYZ, a CSV whose header names x, y, z (as --per-grain writes; radius\n"
    "      or diameter, type, frozen columns honoured), or a LAMMPS text dump or data file\n"
    "      (whose box is the box unless --box is given); x and y periodic (any rectangular\n"
    "      base), flat walls at ZMIN and ZMAX; JSON on stdout, exit 2 for a bad file (with its\n"
    "      line); --frozen-type: grains of these species/types (a LAMMPS floor's type) are\n"
    "      generators, not bulk, and their pairs are no contacts; --timestep: the frame of a\n"
    "      many-frame LAMMPS dump or XYZ trajectory (all: each frame in turn, and --observe\n"
    "      displacements or heterogeneity between them; --series-only: the frames' numbers in\n"
    "      arrays, without each frame's report); --walls: the z walls instead of\n"
    "      the box's (pack: at the lowest grain's bottom and d above the highest grain's\n"
    "      centre, as the service places them)\n"
    "  taplab serve [--store FILE|URL] [--bind 127.0.0.1] [--port 8080] [--workers W]\n"
    "               [--threads-per-worker T] [--checkpoint-every K] [--lease SECONDS]\n"
    "               [--auth tokens.json [--public-read] [--user-max-queued N]\n"
    "               [--user-max-grain-taps X]] [--insecure-bind] [--max-queued N]\n"
    "      the HTTP service: a job queue and W workers (0: none; `taplab worker`s run the tasks);\n"
    "      --store: an SQLite file (default taplab.db; --db is the same) or a shared PostgreSQL\n"
    "      store, postgresql://user@host/db; --auth: every request needs a token of the file\n"
    "      (SIGHUP re-reads it), jobs have owners; --max-queued: queued jobs past which a\n"
    "      submission is refused with 503 (default 1000)\n"
    "  taplab worker --store URL [--workers W] [--threads T] [--checkpoint-every K]\n"
    "                [--lease SECONDS] [--exit-when-idle]\n"
    "      runs the queue's tasks on this host (W side by side, T threads sharing each one's\n"
    "      steps) next to a daemon elsewhere on the same store; SIGTERM checkpoints and releases\n"
    "      them; --exit-when-idle: exit once nothing is left to claim (a batch job's worker)\n"
    "  taplab health [--server URL]\n"
    "      exit 0 when the daemon answers GET /v1/health with 200 (a container's health check)\n"
    "  taplab token add USER [--admin] --file tokens.json\n"
    "      prints a new token once and appends its SHA-256 to the file\n"
    "  taplab submit SCENE.json [--server URL] [--follow]\n"
    "      queues a job; --follow follows it as watch does\n"
    "  taplab watch ID [--server URL]\n"
    "      follows a job to its end, then prints Phi(n): while queued, its position in the\n"
    "      queue (1 + the queued jobs older than it); while running, a progress line per tap\n"
    "      with an ETA, first cost.predicted scaled by the records left (predicted), then the\n"
    "      mean wall time per record seen so far once 3 have come in (measured)\n"
    "  taplab sweep SWEEP.json [--server URL] [--follow]\n"
    "      a sweep {\"scene\": {...}, \"axes\": {\"/protocol/fluid_velocity\": [...], ...}}: one\n"
    "      job per point of the axes' product; --follow prints a line per child as it moves,\n"
    "      then the fits and the power laws across V\n"
    "  taplab status [ID] [--server URL] [--json]\n"
    "      every job (the latest 100), or one job and its realizations, as a table: ID STATE\n"
    "      TAPS (done/total, all realizations) OWNER CREATED (UTC) ETA (the daemon's, or ~ the\n"
    "      prediction); --json: the service's JSON instead (one job without its scene)\n"
    "  taplab cancel ID [--server URL]\n"
    "      asks the daemon to cancel a job (its owner or an admin, under --auth)\n"
    "  (the client commands -- submit, watch, sweep, status, cancel, health -- talk to --server,\n"
    "  else $TAPLAB_SERVER, else " "http://127.0.0.1:8080" "; the token, if the daemon wants one,\n"
    "  is $TAPLAB_TOKEN; when no daemon answers they say the URL they tried and exit 1)\n";

// The usage's block of one command: its lines from "  taplab COMMAND" to the next command.
int command_help(const std::string& command) {
  const std::string usage = kUsage, head = "  taplab " + command;
  std::size_t at = 0;
  std::string out;
  while ((at = usage.find(head, at)) != std::string::npos) {
    const std::size_t after = at + head.size();
    if (after < usage.size() && usage[after] != ' ' && usage[after] != '\n') {
      at = after;  // "taplab run" is not "taplab runner"
      continue;
    }
    std::size_t end = usage.find("\n  taplab ", after);
    end = end == std::string::npos ? usage.size() : end + 1;
    out += usage.substr(at, end - at);
    at = end;
  }
  if (out.empty()) {
    std::cerr << "taplab: no command " << command << "\n" << kUsage;
    return 2;
  }
  std::cout << "usage:\n" << out;
  return 0;
}

int usage_error(const std::string& why) {
  std::cerr << "taplab: " << why << "\n" << kUsage;
  return 2;
}

// Minimal flag parser: --name VALUE options and bare positionals, with clear errors.
struct Args {
  std::map<std::string, std::string> options;
  std::vector<std::string> positional;
  std::vector<std::string> switches;
};

Args parse(const std::vector<std::string>& args, const std::vector<std::string>& valued,
           const std::vector<std::string>& flags) {
  Args out;
  for (std::size_t k = 0; k < args.size(); ++k) {
    const std::string& a = args[k];
    if (a.rfind("--", 0) == 0) {
      if (std::find(flags.begin(), flags.end(), a) != flags.end()) {
        out.switches.push_back(a);
      } else if (std::find(valued.begin(), valued.end(), a) != valued.end()) {
        if (k + 1 >= args.size()) throw std::invalid_argument(a + " needs a value");
        out.options[a] = args[++k];
      } else {
        throw std::invalid_argument("unknown option " + a);
      }
    } else {
      out.positional.push_back(a);
    }
  }
  return out;
}

long whole_number(const std::string& flag, const std::string& v, long lo, long hi) {
  std::size_t used = 0;
  long n = 0;
  try {
    n = std::stol(v, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used == 0 || used != v.size() || n < lo || n > hi)
    throw std::invalid_argument(flag + " needs a whole number in [" + std::to_string(lo) + ", " +
                                std::to_string(hi) + "], got '" + v + "'");
  return n;
}

int dispatch(const std::string& cmd, const std::vector<std::string>& rest) {
  using namespace taplab::server;
  if (cmd == "validate") {
    const Args a = parse(rest, {}, {});
    if (a.positional.size() != 1) return usage_error("validate takes one scene file");
    return validate_command(a.positional[0]);
  }
  if (cmd == "run") {
    const Args a = parse(rest, {"--db", "--dump", "--dump-every", "--threads"}, {});
    if (a.positional.size() != 1) return usage_error("run takes one scene file");
    RunOptions opt;
    if (a.options.count("--db")) opt.db = a.options.at("--db");
    if (a.options.count("--dump")) opt.dump = a.options.at("--dump");
    if (a.options.count("--dump-every")) {
      if (!opt.dump) return usage_error("--dump-every N needs --dump FILE (the trajectory's file)");
      opt.dump_every = static_cast<int>(whole_number("--dump-every", a.options.at("--dump-every"), 1, 1000000000));
    }
    if (a.options.count("--threads"))
      opt.threads = static_cast<int>(whole_number("--threads", a.options.at("--threads"), 1, 1024));
    return run_command(a.positional[0], opt);
  }
  if (cmd == "analyze") return analyze::analyze_command(rest);
  if (cmd == "token") {
    if (rest.empty() || rest[0] != "add") return usage_error("token takes: add USER [--admin] --file FILE");
    const Args a = parse({rest.begin() + 1, rest.end()}, {"--file"}, {"--admin"});
    if (a.positional.size() != 1) return usage_error("token add takes one user name");
    if (!a.options.count("--file")) return usage_error("token add needs --file tokens.json");
    return token_add_command(a.positional[0], !a.switches.empty(), a.options.at("--file"));
  }
  if (cmd == "serve") {
    const Args a = parse(rest, {"--db", "--store", "--bind", "--port", "--workers", "--threads-per-worker",
                                "--checkpoint-every", "--lease", "--auth", "--user-max-queued",
                                "--user-max-grain-taps", "--max-queued"},
                         {"--insecure-bind", "--public-read"});
    if (!a.positional.empty()) return usage_error("serve takes no positional arguments");
    ServeOptions opt;
    if (a.options.count("--db") && a.options.count("--store"))
      return usage_error("give --store or --db (the same option), not both");
    if (a.options.count("--db")) opt.db = a.options.at("--db");
    if (a.options.count("--store")) opt.db = a.options.at("--store");
    if (a.options.count("--bind")) opt.bind = a.options.at("--bind");
    auto has = [&](const char* flag) {
      return std::find(a.switches.begin(), a.switches.end(), flag) != a.switches.end();
    };
    opt.insecure_bind = has("--insecure-bind");
    opt.public_read = has("--public-read");
    if (a.options.count("--auth")) opt.auth_file = a.options.at("--auth");
    if (a.options.count("--user-max-queued"))
      opt.user_max_queued =
          static_cast<int>(whole_number("--user-max-queued", a.options.at("--user-max-queued"), 1, 1000000));
    if (a.options.count("--user-max-grain-taps"))
      opt.user_max_grain_taps = static_cast<double>(
          whole_number("--user-max-grain-taps", a.options.at("--user-max-grain-taps"), 1, LONG_MAX));
    if ((opt.public_read || opt.user_max_queued > 0 || opt.user_max_grain_taps > 0) && opt.auth_file.empty())
      return usage_error("--public-read and the --user-max-* limits need --auth");
    if (a.options.count("--port"))
      opt.port = static_cast<int>(whole_number("--port", a.options.at("--port"), 0, 65535));
    if (a.options.count("--max-queued"))
      opt.max_queued_jobs =
          static_cast<int>(whole_number("--max-queued", a.options.at("--max-queued"), 1, 10000000));
    if (a.options.count("--workers"))
      opt.workers = static_cast<int>(whole_number("--workers", a.options.at("--workers"), 0, 256));
    if (a.options.count("--threads-per-worker"))
      opt.threads_per_worker = static_cast<int>(
          whole_number("--threads-per-worker", a.options.at("--threads-per-worker"), 1, 256));
    if (a.options.count("--checkpoint-every"))
      opt.checkpoint_every = static_cast<int>(
          whole_number("--checkpoint-every", a.options.at("--checkpoint-every"), 1, 1000000));
    if (a.options.count("--lease"))
      opt.lease_seconds = static_cast<double>(
          whole_number("--lease", a.options.at("--lease"), 2, 86400));
    return serve_command(opt);
  }
  if (cmd == "worker") {
    const Args a = parse(rest, {"--store", "--workers", "--threads", "--checkpoint-every", "--lease"},
                         {"--exit-when-idle"});
    if (!a.positional.empty()) return usage_error("worker takes no positional arguments");
    if (!a.options.count("--store")) return usage_error("worker needs --store (the queue's store)");
    WorkerCommandOptions opt;
    opt.store = a.options.at("--store");
    opt.exit_when_idle = !a.switches.empty();
    if (a.options.count("--workers"))
      opt.workers = static_cast<int>(whole_number("--workers", a.options.at("--workers"), 1, 256));
    if (a.options.count("--threads"))
      opt.threads = static_cast<int>(whole_number("--threads", a.options.at("--threads"), 1, 256));
    if (a.options.count("--checkpoint-every"))
      opt.checkpoint_every = static_cast<int>(
          whole_number("--checkpoint-every", a.options.at("--checkpoint-every"), 1, 1000000));
    if (a.options.count("--lease"))
      opt.lease_seconds = static_cast<double>(whole_number("--lease", a.options.at("--lease"), 2, 86400));
    return worker_command(opt);
  }
  if (cmd == "submit" || cmd == "watch" || cmd == "sweep" || cmd == "status" || cmd == "cancel" ||
      cmd == "health") {
    const bool follows = cmd == "submit" || cmd == "sweep";
    const Args a = parse(rest, {"--server"}, follows            ? std::vector<std::string>{"--follow"}
                                             : cmd == "status" ? std::vector<std::string>{"--json"}
                                                               : std::vector<std::string>{});
    const char* from_env = std::getenv("TAPLAB_SERVER");
    const std::string server = a.options.count("--server")       ? a.options.at("--server")
                               : from_env && *from_env != '\0' ? std::string(from_env)
                                                               : kDefaultServer;
    if (cmd == "health") {
      if (!a.positional.empty()) return usage_error("health takes no positional arguments");
      return health_command(server);
    }
    if (cmd == "submit") {
      if (a.positional.size() != 1) return usage_error("submit takes one scene file");
      return submit_command(a.positional[0], server, !a.switches.empty());
    }
    if (cmd == "sweep") {
      if (a.positional.size() != 1) return usage_error("sweep takes one sweep file");
      return sweep_command(a.positional[0], server, !a.switches.empty());
    }
    if (cmd == "status") {
      if (a.positional.size() > 1) return usage_error("status takes at most one job id");
      std::optional<std::int64_t> id;
      if (!a.positional.empty()) id = whole_number("job id", a.positional[0], 1, INT64_MAX);
      return status_command(id, server, !a.switches.empty());
    }
    if (cmd == "watch") {
      if (a.positional.size() != 1) return usage_error("watch takes one job id");
      return follow_command(whole_number("job id", a.positional[0], 1, INT64_MAX), server);
    }
    if (a.positional.size() != 1) return usage_error("cancel takes one job id");
    return cancel_command(whole_number("job id", a.positional[0], 1, INT64_MAX), server);
  }
  return usage_error("unknown command " + cmd);
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  if (args.empty()) {
    std::cerr << kUsage;
    return 2;
  }
  if (args[0] == "--help" || args[0] == "-h" || args[0] == "help") {
    if (args.size() > 1) return command_help(args[1]);
    std::cout << kUsage;
    return 0;
  }
  if (args[0] == "--version" || args[0] == "version") {
    std::cout << "taplab " << TAPLAB_VERSION << '\n';
    return 0;
  }
  // `taplab COMMAND --help` (or -h), wherever the flag is among the command's arguments.
  for (std::size_t k = 1; k < args.size(); ++k)
    if (args[k] == "--help" || args[k] == "-h") return command_help(args[0]);
  try {
    return dispatch(args[0], {args.begin() + 1, args.end()});
  } catch (const std::invalid_argument& e) {
    return usage_error(e.what());
  } catch (const std::exception& e) {
    std::cerr << "taplab: " << e.what() << '\n';
    return 1;
  }
}
