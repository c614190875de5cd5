// Tokens and owners (`taplab serve --auth`): SHA-256 against FIPS 180-4's examples, the token
// file's checks, and who may do what, against an in-process Service and the real daemon (SIGHUP).
#include "server/http/auth.hpp"
#include "tests/http/helpers.hpp"

namespace taplab::server::test {
namespace {

std::string hash_of(const std::string& token) { return to_hex(sha256(token)); }

json token_file(const std::vector<std::tuple<std::string, std::string, std::string>>& users) {
  json list = json::array();
  for (const auto& [user, token, role] : users)
    list.push_back({{"user", user}, {"token_sha256", hash_of(token)}, {"role", role}});
  return list;
}

Reply request(int port, const std::string& method, const std::string& path, const std::string& token,
              const std::string& body = "") {
  auto cli = client(port);
  httplib::Headers h;
  if (!token.empty()) h.emplace("Authorization", "Bearer " + token);
  httplib::Result res = method == "GET"    ? cli->Get(path.c_str(), h)
                        : method == "POST" ? cli->Post(path.c_str(), h, body, "application/json")
                                           : cli->Delete(path.c_str(), h);
  return to_reply(res);
}

TEST(AuthTokens, Sha256MatchesTheStandardsExamples) {
  EXPECT_EQ(hash_of(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(hash_of("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(hash_of("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"),
            "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
  EXPECT_EQ(hash_of(std::string(1000000, 'a')), "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
}

TEST(AuthTokens, TheTokenFileIsCheckedNamingTheEntry) {
  const std::string ok = token_file({{"alice", "t1", "user"}, {"root", "t2", "admin"}}).dump();
  const TokenFile f = TokenFile::parse(ok, "tokens.json");
  EXPECT_EQ(f.size(), 2u);
  EXPECT_EQ(f.authenticate("t1")->user, "alice");
  EXPECT_FALSE(f.authenticate("t1")->admin);
  EXPECT_TRUE(f.authenticate("t2")->admin);
  EXPECT_FALSE(f.authenticate("t3"));
  EXPECT_FALSE(f.authenticate(""));
  const std::string h = hash_of("x");
  for (const auto& [text, says] : std::vector<std::pair<std::string, std::string>>{
           {"{}", "must be a JSON list"},
           {"[1]", "entry 0 must be an object"},
           {R"([{"user": "", "token_sha256": ")" + h + R"("}])", "entry 0: user"},
           {R"([{"user": "a b", "token_sha256": ")" + h + R"("}])", "entry 0: user"},
           {R"([{"user": "a", "token_sha256": "abc"}])", "entry 0: token_sha256"},
           {R"([{"user": "a", "token_sha256": ")" + h + R"(", "role": "root"}])", "entry 0: role"},
           {R"([{"user": "a", "token": "x"}])", "unknown field token"},
           {R"([{"user": "a", "token_sha256": ")" + h + R"("}, {"user": "a", "token_sha256": ")" + h + R"("}])",
            "entry 1: user a is listed twice"},
           {"[", "not JSON"}}) {
    try {
      TokenFile::parse(text, "tokens.json");
      ADD_FAILURE() << text << " was accepted";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(says), std::string::npos) << text << ": " << e.what();
    }
  }
  EXPECT_EQ(bearer_token("Bearer abc"), std::optional<std::string_view>("abc"));
  EXPECT_FALSE(bearer_token("Basic abc"));
  EXPECT_FALSE(bearer_token("Bearer "));
}

// The tests of a daemon with --auth run on every backend (tests/http/helpers.hpp); the ones above
// read no store.
class Auth : public ServiceTest {};
TAPLAB_ON_EVERY_BACKEND(Auth);

struct AuthedService {
  TempDir dir;
  std::unique_ptr<LiveService> svc;
  explicit AuthedService(const std::string& location, bool public_read = false, int max_queued = 0,
                         double max_grain_taps = 0, int workers = 1) {
    const std::string file = dir.file("tokens.json");
    write_text(file, token_file({{"alice", "alice-token", "user"}, {"bob", "bob-token", "user"},
                                 {"root", "root-token", "admin"}})
                         .dump());
    ServeOptions o = serve_options(workers);
    o.auth_file = file;
    o.public_read = public_read;
    o.user_max_queued = max_queued;
    o.user_max_grain_taps = max_grain_taps;
    svc = std::make_unique<LiveService>(o, location);
  }
  int port() const { return svc->port(); }
};

TEST_P(Auth, EveryRequestButTheHealthCheckNeedsAToken) {
  AuthedService a(fresh_location());
  const int port = a.port();
  EXPECT_EQ(http_get(port, "/v1/health").status, 200);
  for (const std::string path : {"/v1/jobs", "/v1/jobs/1", "/metrics", "/", "/v1/sweeps", "/v1/openapi.yaml"}) {
    const Reply r = http_get(port, path);
    EXPECT_EQ(r.status, 401) << path;
    EXPECT_EQ(r.header("WWW-Authenticate"), "Bearer realm=\"taplab\"") << path;
  }
  const Reply none = http_post(port, "/v1/jobs", tiny_scene(1).dump());
  EXPECT_EQ(none.status, 401);
  EXPECT_EQ(none.doc.value("error", ""), "unauthorized");
  EXPECT_NE(none.doc.value("detail", "").find("TAPLAB_TOKEN"), std::string::npos);
  const Reply wrong = request(port, "POST", "/v1/jobs", "mallory", tiny_scene(1).dump());
  EXPECT_EQ(wrong.status, 401);
  EXPECT_NE(wrong.doc.value("detail", "").find("not one of this daemon's"), std::string::npos);
  EXPECT_EQ(request(port, "GET", "/v1/jobs", "alice-token").status, 200);
  EXPECT_EQ(http_get(port, "/v1/jobs").status, 401);
}

TEST_P(Auth, JobsAndSweepsHaveOwnersAndOnlyTheOwnerOrAnAdminCancels) {
  AuthedService a(fresh_location());
  const int port = a.port();
  const Reply job = request(port, "POST", "/v1/jobs", "alice-token", tiny_scene(300).dump());
  ASSERT_EQ(job.status, 201) << job.body;
  EXPECT_EQ(job.doc["owner"], "alice");
  const std::string id = job.doc["id"].dump();
  const Reply bobs = request(port, "POST", "/v1/jobs", "bob-token", tiny_scene(300).dump());
  ASSERT_EQ(bobs.status, 201);
  // ?owner= filters; the list shows each job's owner.
  const Reply mine = request(port, "GET", "/v1/jobs?owner=alice", "bob-token");
  ASSERT_EQ(mine.status, 200);
  EXPECT_EQ(mine.doc["total"], 1);
  EXPECT_EQ(mine.doc["jobs"][0]["owner"], "alice");
  EXPECT_EQ(request(port, "GET", "/v1/jobs?owner=carol", "bob-token").doc["total"], 0);
  // Bob may read alice's job but not cancel it; alice may; an admin may cancel bob's.
  EXPECT_EQ(request(port, "GET", "/v1/jobs/" + id, "bob-token").status, 200);
  const Reply denied = request(port, "DELETE", "/v1/jobs/" + id, "bob-token");
  EXPECT_EQ(denied.status, 403);
  EXPECT_EQ(denied.doc.value("error", ""), "forbidden");
  EXPECT_NE(denied.doc.value("detail", "").find("belongs to alice"), std::string::npos) << denied.body;
  EXPECT_EQ(request(port, "DELETE", "/v1/jobs/" + id, "alice-token").status, 202);
  EXPECT_EQ(request(port, "DELETE", "/v1/jobs/" + bobs.doc["id"].dump(), "root-token").status, 202);
  // Sweeps: the same rules, and every child is its owner's.
  const json body{{"scene", tiny_scene(300)}, {"axes", {{"/seed", {1, 2}}}}};
  const Reply sweep = request(port, "POST", "/v1/sweeps", "bob-token", body.dump());
  ASSERT_EQ(sweep.status, 201) << sweep.body;
  EXPECT_EQ(sweep.doc["owner"], "bob");
  for (const auto& j : sweep.doc["jobs"])
    EXPECT_EQ(request(port, "GET", "/v1/jobs/" + j["job"].dump(), "bob-token").doc["owner"], "bob");
  const std::string sid = sweep.doc["id"].dump();
  EXPECT_EQ(request(port, "DELETE", "/v1/sweeps/" + sid, "alice-token").status, 403);
  EXPECT_EQ(request(port, "DELETE", "/v1/sweeps/" + sid, "bob-token").status, 202);
}

// The positions are read as every other per-job result: any user's token reads any job's
// (only cancelling is the owner's), none is answered 401.
TEST_P(Auth, PositionsNeedATokenAsTheOtherReadsDo) {
  AuthedService a(fresh_location());
  const int port = a.port();
  const Reply job = request(port, "POST", "/v1/jobs", "alice-token", tiny_scene(1).dump());
  ASSERT_EQ(job.status, 201) << job.body;
  const std::string id = job.doc["id"].dump();
  ASSERT_TRUE(wait_until([&] { return request(port, "GET", "/v1/jobs/" + id, "alice-token").doc.value("status", "") == "done"; },
                         120, std::chrono::milliseconds(50)));
  const std::string path = "/v1/jobs/" + id + "/positions?tap=1&format=lammps";
  const Reply none = http_get(port, path);
  EXPECT_EQ(none.status, 401);
  EXPECT_EQ(none.header("WWW-Authenticate"), "Bearer realm=\"taplab\"");
  EXPECT_EQ(request(port, "GET", path, "mallory").status, 401);
  const Reply own = request(port, "GET", path, "alice-token");
  EXPECT_EQ(own.status, 200) << own.body;
  const Reply other = request(port, "GET", path, "bob-token");
  EXPECT_EQ(other.status, 200) << other.body;
  EXPECT_EQ(other.body, own.body);
  EXPECT_EQ(request(port, "GET", "/v1/jobs/" + id + "/positions?taps=all", "alice-token").status, 200);
}

TEST_P(Auth, PublicReadOpensTheReadsOnly) {
  AuthedService a(fresh_location(), /*public_read=*/true);
  const int port = a.port();
  EXPECT_EQ(http_get(port, "/v1/jobs").status, 200);
  EXPECT_EQ(http_post(port, "/v1/jobs", tiny_scene(1).dump()).status, 401);
  const Reply job = request(port, "POST", "/v1/jobs", "alice-token", tiny_scene(300).dump());
  ASSERT_EQ(job.status, 201);
  EXPECT_EQ(http_get(port, "/v1/jobs/" + job.doc["id"].dump()).status, 200);
  EXPECT_EQ(http_delete(port, "/v1/jobs/" + job.doc["id"].dump()).status, 401);
  EXPECT_EQ(request(port, "DELETE", "/v1/jobs/" + job.doc["id"].dump(), "alice-token").status, 202);
}

TEST_P(Auth, PerUserLimitsAnswer429AndSpareAdmins) {
  // No workers: what is submitted stays queued. At most 2 queued per user, 20 000 grain-taps a job.
  AuthedService a(fresh_location(), false, 2, 20000, /*workers=*/0);
  const int port = a.port();
  const std::string small = tiny_scene(100).dump();  // 40 grains x 100 taps x 1 = 4000
  EXPECT_EQ(request(port, "POST", "/v1/jobs", "alice-token", small).status, 201);
  EXPECT_EQ(request(port, "POST", "/v1/jobs", "alice-token", small).status, 201);
  const Reply third = request(port, "POST", "/v1/jobs", "alice-token", small);
  EXPECT_EQ(third.status, 429) << third.body;
  EXPECT_EQ(third.doc.value("error", ""), "over the user's limit");
  EXPECT_NE(third.doc.value("detail", "").find("alice has 2 job(s) queued"), std::string::npos) << third.body;
  EXPECT_EQ(request(port, "POST", "/v1/jobs", "bob-token", small).status, 201);  // per user
  // A sweep counts all its children, and is refused whole.
  const json sweep{{"scene", tiny_scene(100)}, {"axes", {{"/seed", {1, 2}}}}};
  EXPECT_EQ(request(port, "POST", "/v1/sweeps", "bob-token", sweep.dump()).status, 429);
  EXPECT_EQ(request(port, "GET", "/v1/jobs?owner=bob", "bob-token").doc["total"], 1);
  // Too large a job: 40 x 300 x 2 = 24 000 grain-taps.
  const Reply big = request(port, "POST", "/v1/jobs", "bob-token", tiny_scene(300, 2).dump());
  EXPECT_EQ(big.status, 429) << big.body;
  EXPECT_NE(big.doc.value("detail", "").find("--user-max-grain-taps"), std::string::npos) << big.body;
  // Admins are exempt from both.
  EXPECT_EQ(request(port, "POST", "/v1/jobs", "root-token", tiny_scene(300, 2).dump()).status, 201);
  for (int k = 0; k < 3; ++k) EXPECT_EQ(request(port, "POST", "/v1/jobs", "root-token", small).status, 201);
}

TEST_P(Auth, TheDaemonRereadsItsTokensOnSighupAndTheClientSendsTaplabToken) {
  TempDir dir;
  const std::string file = dir.file("tokens.json");
  // `taplab token add` prints the token once and keeps its hash.
  Child add({taplab_binary(), "token", "add", "alice", "--file", file}, dir.file("add.log"));
  ASSERT_TRUE(add.wait_exit(30).has_value());
  const std::string log = add.log();
  const std::string token = log.substr(0, log.find('\n'));
  ASSERT_EQ(token.size(), 64u) << log;
  const json stored = json::parse(read_text(file));
  ASSERT_EQ(stored.size(), 1u);
  EXPECT_EQ(stored[0]["token_sha256"], hash_of(token));
  EXPECT_EQ(read_text(file).find(token), std::string::npos);  // not in clear
  Child again({taplab_binary(), "token", "add", "alice", "--file", file}, dir.file("again.log"));
  const auto again_status = again.wait_exit(30);
  ASSERT_TRUE(again_status.has_value());
  EXPECT_EQ(WEXITSTATUS(*again_status), 2) << again.log();

  const int port = free_port();
  Child daemon({taplab_binary(), "serve", "--store", fresh_location(), "--port", std::to_string(port), "--auth", file},
               dir.file("daemon.log"));
  ASSERT_TRUE(wait_until([&] { return http_get(port, "/v1/health").status == 200; }, 20.0)) << daemon.log();
  EXPECT_EQ(request(port, "GET", "/v1/jobs", token).status, 200);
  // The client reads TAPLAB_TOKEN.
  ::setenv("TAPLAB_TOKEN", token.c_str(), 1);
  Child status({taplab_binary(), "status", "--server", "http://127.0.0.1:" + std::to_string(port)},
               dir.file("status.log"));
  const auto st = status.wait_exit(30);
  ::unsetenv("TAPLAB_TOKEN");
  ASSERT_TRUE(st.has_value());
  EXPECT_EQ(WEXITSTATUS(*st), 0) << status.log();
  // A new file: bob only. SIGHUP: alice's token stops working, bob's starts.
  write_text(file, token_file({{"bob", "bob-token", "user"}}).dump());
  daemon.signal(SIGHUP);
  EXPECT_TRUE(wait_until([&] { return request(port, "GET", "/v1/jobs", "bob-token").status == 200; }, 10.0))
      << daemon.log();
  EXPECT_EQ(request(port, "GET", "/v1/jobs", token).status, 401);
  // A broken file keeps the tokens the daemon had.
  write_text(file, "[{");
  daemon.signal(SIGHUP);
  EXPECT_TRUE(wait_until([&] { return daemon.log().find("the old tokens stay") != std::string::npos; }, 10.0))
      << daemon.log();
  EXPECT_EQ(request(port, "GET", "/v1/jobs", "bob-token").status, 200);
  daemon.signal(SIGTERM);
  EXPECT_TRUE(daemon.wait_exit(30).has_value());
}

}  // namespace
}  // namespace taplab::server::test
