// taplab_bench_memory: the engine's memory per grain.
//
//   taplab_bench_memory SCENE [--taps K]        SCENE: bed_1600 | bed_6400
//
// Builds the bench scene's realization as the service does (the default scene with the bed's
// grain count and side, seed 1, realization 0: Realization(scene, 0) then prepare(), the dry pour
// settled to rest), optionally taps it K times (default 0), and reports the heap bytes it holds,
// counted exactly: this program replaces the global operator new and delete and keeps a running
// total of the bytes malloc gave out (malloc_usable_size: what the allocator really holds, not
// just what was asked). Reported:
//   held      the bytes allocated since just before the Realization was constructed and not freed
//             once it is at rest: the Simulation (state arrays, neighbour list, cell grids, drag
//             coefficients, springs) and the floor -- the memory a realization costs while a
//             worker runs it
//   peak      the largest total during the construction, the pour and the taps, above the same
//             starting point (transients included)
//   state     the part of `held` in the State's own arrays (x, v, w, f, t, wall_shear: their
//             capacities x 24 bytes), for comparison
// each also per mobile grain, and the process's peak resident set (VmHWM) and resident set before
// the realization (VmRSS) from /proc/self/status, which include the program and its libraries.
#include <malloc.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <new>
#include <stdexcept>
#include <string>

#include "engine/protocol.hpp"
#include "engine/scene.hpp"

namespace {

std::atomic<long long> g_live{0}, g_peak{0};

void count_in(void* p) {
  if (!p) return;
  const long long now = g_live.fetch_add(static_cast<long long>(malloc_usable_size(p))) +
                        static_cast<long long>(malloc_usable_size(p));
  long long peak = g_peak.load();
  while (now > peak && !g_peak.compare_exchange_weak(peak, now)) {
  }
}

void count_out(void* p) {
  if (p) g_live.fetch_sub(static_cast<long long>(malloc_usable_size(p)));
}

void* allocate(std::size_t n) {
  void* p = std::malloc(n ? n : 1);
  if (!p) throw std::bad_alloc();
  count_in(p);
  return p;
}

void* allocate_aligned(std::size_t n, std::align_val_t al) {
  const std::size_t a = static_cast<std::size_t>(al);
  void* p = std::aligned_alloc(a, (n + a - 1) / a * a);
  if (!p) throw std::bad_alloc();
  count_in(p);
  return p;
}

void release(void* p) noexcept {
  count_out(p);
  std::free(p);
}

}  // namespace

void* operator new(std::size_t n) { return allocate(n); }
void* operator new[](std::size_t n) { return allocate(n); }
void* operator new(std::size_t n, std::align_val_t al) { return allocate_aligned(n, al); }
void* operator new[](std::size_t n, std::align_val_t al) { return allocate_aligned(n, al); }
void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  try { return allocate(n); } catch (...) { return nullptr; }
}
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept {
  try { return allocate(n); } catch (...) { return nullptr; }
}
void operator delete(void* p) noexcept { release(p); }
void operator delete[](void* p) noexcept { release(p); }
void operator delete(void* p, std::size_t) noexcept { release(p); }
void operator delete[](void* p, std::size_t) noexcept { release(p); }
void operator delete(void* p, std::align_val_t) noexcept { release(p); }
void operator delete[](void* p, std::align_val_t) noexcept { release(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { release(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { release(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { release(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { release(p); }

namespace {

namespace eng = taplab::engine;

// A field of /proc/self/status in kB ("VmRSS", "VmHWM"), -1 if absent.
long long status_kb(const std::string& key) {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind(key + ":", 0) == 0) return std::atoll(line.c_str() + key.size() + 1);
  return -1;
}

template <class V> long long capacity_bytes(const V& v) {
  return static_cast<long long>(v.capacity() * sizeof(typename V::value_type));
}

int usage() {
  std::fprintf(stderr, "usage: taplab_bench_memory bed_1600|bed_6400 [--taps K]\n");
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) return usage();
  const std::string name = argv[1];
  int taps = 0;
  for (int k = 2; k < argc; ++k) {
    const std::string a = argv[k];
    if (a == "--taps" && k + 1 < argc) taps = std::atoi(argv[++k]);
    else return usage();
  }
  eng::Scene scene;  // the default scene (the paper's), seed 1
  if (name == "bed_1600") {
    scene.grains.count = 1600;
    scene.box.side = 10.0;
  } else if (name == "bed_6400") {
    scene.grains.count = 6400;
    scene.box.side = 20.0;
  } else {
    return usage();
  }
  try {
    const long long rss0 = status_kb("VmRSS");
    const long long live0 = g_live.load();
    g_peak.store(live0);
    const auto t0 = std::chrono::steady_clock::now();
    eng::Realization real(scene, 0);
    const eng::TapRecord rec = real.prepare();
    for (int n = 1; n <= taps; ++n) real.tap(n);
    const double wall =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const long long held = g_live.load() - live0, peak = g_peak.load() - live0;
    const eng::State& s = real.simulation().state();
    const long long state = capacity_bytes(s.x) + capacity_bytes(s.v) + capacity_bytes(s.w) +
                            capacity_bytes(s.f) + capacity_bytes(s.t) +
                            capacity_bytes(s.wall_shear);
    const int mobile = s.n_mobile, all = s.n();
    std::printf("%s: %d mobile + %d floor grains, L = %g cm, prepared (phi %.4f) and tapped %d "
                "time(s) in %.1f s\n",
                name.c_str(), mobile, all - mobile, scene.box.side, rec.phi, taps, wall);
    std::printf("  held at rest: %lld bytes = %.1f bytes per mobile grain (%.1f per grain, floor "
                "included)\n",
                held, static_cast<double>(held) / mobile, static_cast<double>(held) / all);
    std::printf("  peak during:  %lld bytes = %.1f bytes per mobile grain\n", peak,
                static_cast<double>(peak) / mobile);
    std::printf("  state arrays: %lld bytes = %.1f bytes per mobile grain (x, v, w, f, t, "
                "wall_shear capacities)\n",
                state, static_cast<double>(state) / mobile);
    std::printf("  neighbour-list builds: %lld\n",
                static_cast<long long>(real.simulation().neighbor_builds()));
    std::printf("  process: VmRSS before %lld kB, VmHWM %lld kB, VmRSS now %lld kB\n", rss0,
                status_kb("VmHWM"), status_kb("VmRSS"));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "taplab_bench_memory: %s\n", e.what());
    return 1;
  }
  return 0;
}
