#include "engine/contact_kernel.hpp"

#include "engine/contact/laws.hpp"

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#endif

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>

namespace taplab::engine {

namespace {

// The grains of a block of pairs, gathered into lanes: dx = x_i - x_j (image of j), v = v_i - v_j,
// w = w_i + w_j. The gather is plain loads; the law then runs on contiguous lanes.
struct alignas(64) Lanes {
  static constexpr int kSize = 64;
  double dx[kSize], dy[kSize], dz[kSize];
  double vx[kSize], vy[kSize], vz[kSize];
  double wx[kSize], wy[kSize], wz[kSize];
  // Where the overlaps go when the caller keeps none (PairArrays::overlap null): the loop stays
  // the same, its stores land in this cache-resident block instead of a per-pair array.
  mutable double overlap_scratch[kSize];
};

// A block whose law runs on its touching pairs only, packed into the first lanes: which lanes of
// the block they are, their springs (the law reads and writes them here) and the law's results,
// from which the block's entries are then written.
struct alignas(64) Touching {
  double sx[Lanes::kSize], sy[Lanes::kSize], sz[Lanes::kSize];
  double fx[Lanes::kSize], fy[Lanes::kSize], fz[Lanes::kSize];
  double tx[Lanes::kSize], ty[Lanes::kSize], tz[Lanes::kSize];
  double overlap[Lanes::kSize];
  std::uint8_t lane[Lanes::kSize];
};

// The separations of pairs base + l0 .. base + n - 1 into lanes l0 .. n - 1.
[[gnu::always_inline]] inline void gather_positions(const GrainArrays& g, const PairArrays& a,
                                                    int base, int l0, int n, Lanes& b) {
  const double* __restrict x = g.x;
  for (int l = l0; l < n; ++l) {
    const int k = base + l;
    const int i3 = 3 * a.owner[k], j3 = 3 * a.j[k];
    b.dx[l] = x[i3] - x[j3] - a.kx[k] * a.period;
    b.dy[l] = x[i3 + 1] - x[j3 + 1] - a.ky[k] * a.period;
    b.dz[l] = x[i3 + 2] - x[j3 + 2];
  }
}

// The velocities of the pairs at lanes lane[t] (kAllLanes: lane t), t0 <= t < m, into lanes
// t0 .. m - 1: v_i - v_j and, with friction, w_i + w_j.
template <bool kFriction, bool kFrozen, bool kAllLanes>
[[gnu::always_inline]] inline void gather_motion(const GrainArrays& g, const PairArrays& a,
                                                 int base, const std::uint8_t* lane, int t0,
                                                 int m, Lanes& b) {
  const double* __restrict v = g.v;
  const double* __restrict w = g.w;
  for (int t = t0; t < m; ++t) {
    const int k = base + (kAllLanes ? t : lane[t]);
    const int i3 = 3 * a.owner[k], j3 = 3 * a.j[k];
    // A frozen partner neither moves nor turns.
    if constexpr (kFrozen) {
      b.vx[t] = v[i3]; b.vy[t] = v[i3 + 1]; b.vz[t] = v[i3 + 2];
    } else {
      b.vx[t] = v[i3] - v[j3]; b.vy[t] = v[i3 + 1] - v[j3 + 1]; b.vz[t] = v[i3 + 2] - v[j3 + 2];
    }
    if constexpr (kFriction) {
      if constexpr (kFrozen) {
        b.wx[t] = w[i3]; b.wy[t] = w[i3 + 1]; b.wz[t] = w[i3 + 2];
      } else {
        b.wx[t] = w[i3] + w[j3]; b.wy[t] = w[i3 + 1] + w[j3 + 1]; b.wz[t] = w[i3 + 2] + w[j3 + 2];
      }
    }
  }
}

// Bit l set when the pair in lane l (l0 <= l < n) touches, r^2 < d^2: the law's own test, the same
// operations in the same order, so a pair left out is one the law would give zeros.
[[gnu::always_inline]] inline std::uint64_t touching(const Lanes& b, int l0, int n, double d2) {
  std::uint64_t mask = 0;
  for (int l = l0; l < n; ++l) {
    const double r2 = b.dx[l] * b.dx[l] + b.dy[l] * b.dy[l] + b.dz[l] * b.dz[l];
    mask |= static_cast<std::uint64_t>(r2 < d2) << l;
  }
  return mask;
}

// Bytes 0/1 for the eight bits of an index: one 8-byte store writes eight pairs' touch flags.
constexpr struct EightFlags {
  std::uint64_t bytes[256] = {};
  constexpr EightFlags() {
    for (int m = 0; m < 256; ++m)
      for (int b = 0; b < 8; ++b)
        if (m >> b & 1) bytes[m] |= std::uint64_t{1} << (8 * b);
  }
} kEight;

// The touch flags of the block's n pairs from its mask (bit l: lane l touches).
[[gnu::always_inline]] inline void store_touch(std::uint64_t touch, int n, std::uint8_t* out) {
  int l = 0;
  if constexpr (std::endian::native == std::endian::little)
    for (; l + 8 <= n; l += 8) {
      const std::uint64_t bytes = kEight.bytes[touch >> l & 255];
      std::memcpy(out + l, &bytes, sizeof bytes);
    }
  for (; l < n; ++l) out[l] = static_cast<std::uint8_t>(touch >> l & 1);
}

// The block's entries l0 .. n - 1 from the packed results (lane l0's pair, if it touches, at
// packed lane t0): a touching pair gets its results, any other +0.0, what the law gives a pair
// apart.
template <bool kFriction, bool kAdvance>
[[gnu::always_inline]] inline void unpack_lanes(std::uint64_t touch, int l0, int t0, int n,
                                                const Touching& c, const PairArrays& a, int base) {
  for (int l = l0, t = t0; l < n; ++l) {
    const bool hit = touch >> l & 1;
    const int k = base + l;
    a.fx[k] = hit ? c.fx[t] : 0.0; a.fy[k] = hit ? c.fy[t] : 0.0; a.fz[k] = hit ? c.fz[t] : 0.0;
    if constexpr (kFriction) {
      a.tx[k] = hit ? c.tx[t] : 0.0; a.ty[k] = hit ? c.ty[t] : 0.0; a.tz[k] = hit ? c.tz[t] : 0.0;
    }
    if constexpr (kAdvance) {
      a.sx[k] = hit ? c.sx[t] : 0.0; a.sy[k] = hit ? c.sy[t] : 0.0; a.sz[k] = hit ? c.sz[t] : 0.0;
    }
    if (a.overlap) a.overlap[k] = hit ? c.overlap[t] : 0.0;
    t += hit;
  }
}

// What contact_blocks asks of an instruction set, for a block of n pairs at list entry `base`:
//   gather     every pair's grains into the lanes; returns which pairs touch (bit l: lane l);
//   positions  the separations only; returns which pairs touch (bit l: lane l);
//   motion     the velocities of the pairs at lanes lane[0 .. m) (kAllLanes: lanes 0 .. m - 1)
//              into lanes 0 .. m - 1;
//   unpack     the block's entries from the packed results of the touching pairs.
// Either way, with PairArrays::touch set, the block's touch flags are stored from the mask.
// Each is pure data movement or the same IEEE operations as the scalar code: no bit depends on
// which set runs.
struct Baseline {
  template <bool kFriction, bool kFrozen>
  [[gnu::noinline]] static std::uint64_t gather(const GrainArrays& g, const PairArrays& a,
                                                int base, int n, double d2, Lanes& b) {
    gather_positions(g, a, base, 0, n, b);
    gather_motion<kFriction, kFrozen, true>(g, a, base, nullptr, 0, n, b);
    return touching(b, 0, n, d2);
  }
  [[gnu::noinline]] static std::uint64_t positions(const GrainArrays& g, const PairArrays& a,
                                                   int base, int n, double d2, Lanes& b) {
    gather_positions(g, a, base, 0, n, b);
    return touching(b, 0, n, d2);
  }
  template <bool kFriction, bool kFrozen, bool kAllLanes>
  [[gnu::noinline]] static void motion(const GrainArrays& g, const PairArrays& a, int base,
                                       const std::uint8_t* lane, int m, Lanes& b) {
    gather_motion<kFriction, kFrozen, kAllLanes>(g, a, base, lane, 0, m, b);
  }
  template <bool kFriction, bool kAdvance>
  [[gnu::noinline]] static void unpack(std::uint64_t touch, int n, const Touching& c,
                                       const PairArrays& a, int base) {
    unpack_lanes<kFriction, kAdvance>(touch, 0, 0, n, c, a, base);
  }
};

#if defined(__x86_64__) && defined(__GNUC__)
// The same with AVX2, four pairs at a time. The gathers load each grain's (x, y, z) with one
// masked load (the fourth element is never read, so the last grain of an array is safe), form the
// differences as vectors and transpose them into the lanes, where the image shifts kx L, ky L of
// four pairs are subtracted at once: the same IEEE operations on the same operands as the scalar
// gather, (x_i - x_j) - kx L, and z_i - z_j. The scalar gather does it with ~30 scalar loads and
// stores per pair; this with 6 loads and ~2 stores.
[[gnu::always_inline, gnu::target("avx2")]] inline void transpose(__m256d r0, __m256d r1,
                                                                  __m256d r2, __m256d r3,
                                                                  __m256d& x, __m256d& y,
                                                                  __m256d& z) {
  const __m256d t0 = _mm256_unpacklo_pd(r0, r1);  // r0.x r1.x r0.z r1.z
  const __m256d t1 = _mm256_unpackhi_pd(r0, r1);  // r0.y r1.y  -    -
  const __m256d t2 = _mm256_unpacklo_pd(r2, r3);
  const __m256d t3 = _mm256_unpackhi_pd(r2, r3);
  x = _mm256_permute2f128_pd(t0, t2, 0x20);
  y = _mm256_permute2f128_pd(t1, t3, 0x20);
  z = _mm256_permute2f128_pd(t0, t2, 0x31);
}

[[gnu::always_inline, gnu::target("avx2")]] inline void store_transposed(
    __m256d r0, __m256d r1, __m256d r2, __m256d r3, double* ox, double* oy, double* oz) {
  __m256d x, y, z;
  transpose(r0, r1, r2, r3, x, y, z);
  _mm256_store_pd(ox, x);
  _mm256_store_pd(oy, y);
  _mm256_store_pd(oz, z);
}

// The separations of pairs base + l .. base + l + 3 from their (x_i - x_j) vectors, into lanes
// l .. l + 3 and into dx, dy, dz.
[[gnu::always_inline, gnu::target("avx2")]] inline void store_separations(
    const __m256d (&xij)[4], const PairArrays& a, int base, int l, Lanes& b, __m256d& dx,
    __m256d& dy, __m256d& dz) {
  transpose(xij[0], xij[1], xij[2], xij[3], dx, dy, dz);
  const __m256d L = _mm256_set1_pd(a.period);
  const __m128i* kx = reinterpret_cast<const __m128i*>(a.kx + base + l);
  const __m128i* ky = reinterpret_cast<const __m128i*>(a.ky + base + l);
  dx = _mm256_sub_pd(dx, _mm256_mul_pd(_mm256_cvtepi32_pd(_mm_loadu_si128(kx)), L));
  dy = _mm256_sub_pd(dy, _mm256_mul_pd(_mm256_cvtepi32_pd(_mm_loadu_si128(ky)), L));
  _mm256_store_pd(b.dx + l, dx);
  _mm256_store_pd(b.dy + l, dy);
  _mm256_store_pd(b.dz + l, dz);
}

// Which of four pairs touch (4 bits), by r^2 = (dx dx + dy dy) + dz dz < d^2 as touching() tests.
[[gnu::always_inline, gnu::target("avx2")]] inline int touching4(__m256d dx, __m256d dy,
                                                                 __m256d dz, double d2) {
  const __m256d r2 = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)),
                                   _mm256_mul_pd(dz, dz));
  return _mm256_movemask_pd(_mm256_cmp_pd(r2, _mm256_set1_pd(d2), _CMP_LT_OQ));
}

// v_i - v_j and w_i + w_j of the pair at list entry k.
template <bool kFriction, bool kFrozen>
[[gnu::always_inline, gnu::target("avx2")]] inline void load_motion(const GrainArrays& g,
                                                                    const PairArrays& a, int k,
                                                                    __m256d& dv, __m256d& dw) {
  const __m256i xyz = _mm256_setr_epi64x(-1, -1, -1, 0);
  const int i3 = 3 * a.owner[k], j3 = 3 * a.j[k];
  const __m256d vi = _mm256_maskload_pd(g.v + i3, xyz);
  if constexpr (kFrozen) dv = vi;
  else dv = _mm256_sub_pd(vi, _mm256_maskload_pd(g.v + j3, xyz));
  if constexpr (kFriction) {
    const __m256d wi = _mm256_maskload_pd(g.w + i3, xyz);
    if constexpr (kFrozen) dw = wi;
    else dw = _mm256_add_pd(wi, _mm256_maskload_pd(g.w + j3, xyz));
  }
}

// x_i - x_j of the pair at list entry k (the image shift comes after the transpose).
[[gnu::always_inline, gnu::target("avx2")]] inline __m256d load_separation(const GrainArrays& g,
                                                                           const PairArrays& a,
                                                                           int k) {
  const __m256i xyz = _mm256_setr_epi64x(-1, -1, -1, 0);
  const int i3 = 3 * a.owner[k], j3 = 3 * a.j[k];
  return _mm256_sub_pd(_mm256_maskload_pd(g.x + i3, xyz), _mm256_maskload_pd(g.x + j3, xyz));
}

// Unpacking four lanes: for the mask of which of them touch, the permutation of 32-bit halves
// (two per double) that takes each touching lane's results from its packed place, and the lanes
// to keep (the others become +0.0). One load, permute, and and store per array and four lanes.
constexpr struct FourLanes {
  alignas(32) std::int32_t unpack[16][8] = {};
  alignas(32) std::int64_t keep[16][4] = {};
  int count[16] = {};
  constexpr FourLanes() {
    for (int mask = 0; mask < 16; ++mask)
      for (int u = 0; u < 4; ++u)
        if (mask >> u & 1) {
          const int r = count[mask]++;
          unpack[mask][2 * u] = 2 * r;
          unpack[mask][2 * u + 1] = 2 * r + 1;
          keep[mask][u] = -1;
        }
  }
} kFour;

[[gnu::always_inline, gnu::target("avx2")]] inline void unpack4(const double* packed, double* out,
                                                                __m256i halves, __m256d keep) {
  const __m256d v = _mm256_castps_pd(
      _mm256_permutevar8x32_ps(_mm256_castpd_ps(_mm256_loadu_pd(packed)), halves));
  _mm256_storeu_pd(out, _mm256_and_pd(v, keep));
}

struct Avx2 {
  template <bool kFriction, bool kFrozen>
  [[gnu::noinline, gnu::target("avx2")]] static std::uint64_t gather(const GrainArrays& g,
                                                                     const PairArrays& a,
                                                                     int base, int n, double d2,
                                                                     Lanes& b) {
    std::uint64_t mask = 0;
    int l = 0;
    for (; l + 4 <= n; l += 4) {
      __m256d xij[4], dv[4], dw[4];
      for (int u = 0; u < 4; ++u) {
        xij[u] = load_separation(g, a, base + l + u);
        load_motion<kFriction, kFrozen>(g, a, base + l + u, dv[u], dw[u]);
      }
      __m256d dx, dy, dz;
      store_separations(xij, a, base, l, b, dx, dy, dz);
      mask |= static_cast<std::uint64_t>(touching4(dx, dy, dz, d2)) << l;
      store_transposed(dv[0], dv[1], dv[2], dv[3], b.vx + l, b.vy + l, b.vz + l);
      if constexpr (kFriction)
        store_transposed(dw[0], dw[1], dw[2], dw[3], b.wx + l, b.wy + l, b.wz + l);
    }
    // The last 1-3 pairs of a partial block, as the scalar gather does them.
    gather_positions(g, a, base, l, n, b);
    gather_motion<kFriction, kFrozen, true>(g, a, base, nullptr, l, n, b);
    return mask | touching(b, l, n, d2);
  }

  [[gnu::noinline, gnu::target("avx2")]] static std::uint64_t positions(const GrainArrays& g,
                                                                        const PairArrays& a,
                                                                        int base, int n,
                                                                        double d2, Lanes& b) {
    std::uint64_t mask = 0;
    int l = 0;
    for (; l + 4 <= n; l += 4) {
      __m256d xij[4];
      for (int u = 0; u < 4; ++u) xij[u] = load_separation(g, a, base + l + u);
      __m256d dx, dy, dz;
      store_separations(xij, a, base, l, b, dx, dy, dz);
      mask |= static_cast<std::uint64_t>(touching4(dx, dy, dz, d2)) << l;
    }
    gather_positions(g, a, base, l, n, b);
    return mask | touching(b, l, n, d2);
  }

  template <bool kFriction, bool kFrozen, bool kAllLanes>
  [[gnu::noinline, gnu::target("avx2")]] static void motion(const GrainArrays& g,
                                                            const PairArrays& a, int base,
                                                            const std::uint8_t* lane, int m,
                                                            Lanes& b) {
    int t = 0;
    for (; t + 4 <= m; t += 4) {
      __m256d dv[4], dw[4];
      for (int u = 0; u < 4; ++u)
        load_motion<kFriction, kFrozen>(g, a, base + (kAllLanes ? t + u : lane[t + u]), dv[u],
                                        dw[u]);
      store_transposed(dv[0], dv[1], dv[2], dv[3], b.vx + t, b.vy + t, b.vz + t);
      if constexpr (kFriction)
        store_transposed(dw[0], dw[1], dw[2], dw[3], b.wx + t, b.wy + t, b.wz + t);
    }
    gather_motion<kFriction, kFrozen, kAllLanes>(g, a, base, lane, t, m, b);
  }

  template <bool kFriction, bool kAdvance>
  [[gnu::noinline, gnu::target("avx2")]] static void unpack(std::uint64_t touch, int n,
                                                            const Touching& c,
                                                            const PairArrays& a, int base) {
    int l = 0, t = 0;
    // Reads packed lanes t .. t + 3 (t <= l <= 60: inside the arrays; those past the block's
    // last touching pair are zeroed by `keep`).
    for (; l + 4 <= n; l += 4) {
      const int mask = static_cast<int>(touch >> l & 15);
      const int k = base + l;
      if (mask == 0) {  // four pairs apart, the common case in a lifted bed: zeros, nothing to read
        const __m256d zero = _mm256_setzero_pd();
        for (double* out : {a.fx, a.fy, a.fz}) _mm256_storeu_pd(out + k, zero);
        if constexpr (kFriction)
          for (double* out : {a.tx, a.ty, a.tz}) _mm256_storeu_pd(out + k, zero);
        if constexpr (kAdvance)
          for (double* out : {a.sx, a.sy, a.sz}) _mm256_storeu_pd(out + k, zero);
        if (a.overlap) _mm256_storeu_pd(a.overlap + k, zero);
        continue;
      }
      const __m256i halves =
          _mm256_load_si256(reinterpret_cast<const __m256i*>(kFour.unpack[mask]));
      const __m256d keep = _mm256_castsi256_pd(
          _mm256_load_si256(reinterpret_cast<const __m256i*>(kFour.keep[mask])));
      unpack4(c.fx + t, a.fx + k, halves, keep);
      unpack4(c.fy + t, a.fy + k, halves, keep);
      unpack4(c.fz + t, a.fz + k, halves, keep);
      if constexpr (kFriction) {
        unpack4(c.tx + t, a.tx + k, halves, keep);
        unpack4(c.ty + t, a.ty + k, halves, keep);
        unpack4(c.tz + t, a.tz + k, halves, keep);
      }
      if constexpr (kAdvance) {
        unpack4(c.sx + t, a.sx + k, halves, keep);
        unpack4(c.sy + t, a.sy + k, halves, keep);
        unpack4(c.sz + t, a.sz + k, halves, keep);
      }
      if (a.overlap) unpack4(c.overlap + t, a.overlap + k, halves, keep);
      t += kFour.count[mask];
    }
    unpack_lanes<kFriction, kAdvance>(touch, l, t, n, c, a, base);  // the last 1-3 lanes
  }
};
#endif

// The contact law for n gathered lanes, the pairs base .. base + n - 1 of the list: the geometry
// of each pair, then its law's evaluation (contact/law.hpp), written without branches so that the
// compiler evaluates it in vector registers: every value is computed for every pair and the cases
// are selects. Returns the largest overlap (its bits) and sets touching_pairs to how many of the
// n pairs touch.
template <class Law, Springs kSprings, bool kDampT>
[[gnu::always_inline]] inline std::int64_t contact_lanes(
    const ContactParams& p, int n, const double* __restrict dxa, const double* __restrict dya,
    const double* __restrict dza, const double* __restrict vxa, const double* __restrict vya,
    const double* __restrict vza, const double* __restrict wxa, const double* __restrict wya,
    const double* __restrict wza, double* __restrict sx_io, double* __restrict sy_io,
    double* __restrict sz_io, double* __restrict fx, double* __restrict fy,
    double* __restrict fz, double* __restrict tx, double* __restrict ty, double* __restrict tz,
    double* __restrict ov, std::int64_t& touching_pairs) {
  constexpr bool kFriction = kSprings != Springs::none;
  constexpr bool kAdvance = kSprings == Springs::advance;
  const LawConstants c(p);
  const double d = p.diameter, d2 = d * d;
  // The largest overlap, as the bit pattern of a non-negative double (ordered like its value):
  // an integer maximum, which vectorises where a floating-point one would not.
  std::int64_t largest = 0, touching = 0;
  for (int k = 0; k < n; ++k) {
    const double dx = dxa[k], dy = dya[k], dz = dza[k];
    const double r2 = dx * dx + dy * dy + dz * dz;
    const bool touch = r2 < d2;
    const double r = std::sqrt(r2);
    const double inv_r = 1.0 / (touch ? r : 1.0);  // both operands computed: a select, no branch
    const double nx = dx * inv_r, ny = dy * inv_r, nz = dz * inv_r;
    const double overlap = d - r;
    const double ov_k = touch ? overlap : 0.0;
    ov[k] = ov_k;
    const std::int64_t ov_bits = std::bit_cast<std::int64_t>(ov_k);
    largest = ov_bits > largest ? ov_bits : largest;
    touching += touch;
    double wx = 0, wy = 0, wz = 0, sx = 0, sy = 0, sz = 0;
    if constexpr (kFriction) {
      wx = wxa[k]; wy = wya[k]; wz = wza[k];
      sx = sx_io[k]; sy = sy_io[k]; sz = sz_io[k];
    }
    const ContactResult res = evaluate_contact<Law, kSprings, kDampT>(
        c, touch, overlap, nx, ny, nz, vxa[k], vya[k], vza[k], wx, wy, wz, sx, sy, sz);
    fx[k] = res.fx;
    fy[k] = res.fy;
    fz[k] = res.fz;
    if constexpr (kFriction) {
      tx[k] = res.tx;
      ty[k] = res.ty;
      tz[k] = res.tz;
    }
    if constexpr (kAdvance) {
      sx_io[k] = res.sx;
      sy_io[k] = res.sy;
      sz_io[k] = res.sz;
    }
  }
  touching_pairs = touching;
  return largest;
}

// A block runs the law on every pair in place (dense) when at least this many eighths of its
// pairs touch, else on its touching pairs only. Chosen on the 1600-grain beds (bench/README.md):
// at rest ~60 % of the listed pairs touch and nearly every block has 50-75 % (dense); lifted by
// the fluid ~23 % do (sparse).
constexpr int kDenseEighths = 4;

// The pairs [k0, k1) in blocks of Lanes::kSize. A pair that does not touch (r^2 >= d^2) gets +0.0
// for its force, torque, overlap and (advancing) spring from the law, so the law need not see it.
// Two ways through a block:
//  - dense: every pair's grains gathered, the law on every lane, its results stored in place (the
//    way for a bed at rest, where most listed pairs touch);
//  - sparse: the separations of every pair, which say which touch; the touching pairs packed into
//    the first lanes (their separations moved down, their velocities and springs gathered for
//    them only), the law on those lanes, and the block's entries written from its results, +0.0
//    for the others (the way for a bed the fluid has lifted, where most listed pairs are apart).
// Which way is the better one is known only after the separations, so each block goes the way
// the previous block of the range would have been better off (the first one dense): a dense block
// gathers everything at once and runs the law on every lane, which counts the touching pairs
// for the next block; a sparse one gathers the separations first, counts, and gathers the
// velocities of every pair after all if most touch. Every pair goes through the same operations
// whatever the way (the law is lane by lane), so the bits depend neither on the way nor on the
// other pairs of its block.
template <class Law, Springs kSprings, bool kDampT, bool kFrozen, class Isa>
[[gnu::always_inline]] inline std::int64_t contact_blocks(const ContactParams& p,
                                                          const GrainArrays& g,
                                                          const PairArrays& a, int k0, int k1) {
  constexpr bool kFriction = kSprings != Springs::none;
  constexpr bool kAdvance = kSprings == Springs::advance;
  const double d2 = p.diameter * p.diameter;
  Lanes b;
  Touching c{};  // Avx2::unpack reads packed lanes past the last touching pair (and drops them)
  std::int64_t largest = 0;
  bool sparse = false;
  for (int base = k0; base < k1; base += Lanes::kSize) {
    const int n = std::min(Lanes::kSize, k1 - base);
    std::uint64_t touch = 0;  // bit l: lane l's pair touches (known before the law when sparse)
    std::int64_t m = 0;       // how many of the block's pairs touch
    if (sparse) {
      touch = Isa::positions(g, a, base, n, d2, b);
      m = std::popcount(touch);
    } else {
      touch = Isa::template gather<kFriction, kFrozen>(g, a, base, n, d2, b);
    }
    if (!sparse || 8 * m >= kDenseEighths * n) {
      if (sparse) Isa::template motion<kFriction, kFrozen, true>(g, a, base, nullptr, n, b);
      largest = std::max(largest, contact_lanes<Law, kSprings, kDampT>(
                                      p, n, b.dx, b.dy, b.dz, b.vx, b.vy, b.vz, b.wx, b.wy, b.wz,
                                      a.sx + base, a.sy + base, a.sz + base, a.fx + base,
                                      a.fy + base, a.fz + base, a.tx + base, a.ty + base,
                                      a.tz + base,
                                      a.overlap ? a.overlap + base : b.overlap_scratch, m));
      if (a.touch) store_touch(touch, n, a.touch + base);
    } else {
      std::uint64_t rest = touch;
      for (int t = 0; t < m; ++t, rest &= rest - 1) {
        const int l = std::countr_zero(rest);  // >= t: moving lanes down overwrites none unread
        c.lane[t] = static_cast<std::uint8_t>(l);
        b.dx[t] = b.dx[l]; b.dy[t] = b.dy[l]; b.dz[t] = b.dz[l];
        if constexpr (kFriction) {
          c.sx[t] = a.sx[base + l]; c.sy[t] = a.sy[base + l]; c.sz[t] = a.sz[base + l];
        }
      }
      if (m > 0) {
        Isa::template motion<kFriction, kFrozen, false>(g, a, base, c.lane, m, b);
        // The law runs on whole vectors: the lanes up to the next multiple of 4 get a pair far
        // apart and at rest, whose results nobody reads and whose overlap, 0, leaves the largest
        // as it is.
        const int lanes = (m + 3) & ~3;
        for (int t = m; t < lanes; ++t) {
          b.dx[t] = 2 * p.diameter; b.dy[t] = 0; b.dz[t] = 0;
          b.vx[t] = 0; b.vy[t] = 0; b.vz[t] = 0;
          b.wx[t] = 0; b.wy[t] = 0; b.wz[t] = 0;
        }
        largest = std::max(largest, contact_lanes<Law, kSprings, kDampT>(
                                        p, lanes, b.dx, b.dy, b.dz, b.vx, b.vy, b.vz, b.wx, b.wy,
                                        b.wz, c.sx, c.sy, c.sz, c.fx, c.fy, c.fz, c.tx, c.ty,
                                        c.tz, c.overlap, m));
      }
      Isa::template unpack<kFriction, kAdvance>(touch, n, c, a, base);
      if (a.touch) store_touch(touch, n, a.touch + base);
    }
    sparse = 8 * m < kDenseEighths * n;
  }
  return largest;
}

// Every CPU runs the same lane loop; the widest instruction set it has computes more pairs at a
// time: 8 with AVX-512, 4 with AVX2, 2 with the x86-64 baseline (SSE2). Same operations per pair,
// so the same bits on every CPU (tests/engine/test_contact_kernel.cpp compares them). Each
// instruction set has its own copy of the block loop with the lane loop in it, a function never
// inlined elsewhere; AVX-512's gathers and unpacking are AVX2's.
#if defined(__x86_64__) && defined(__GNUC__)
#define TAPLAB_KERNEL_ISAS 1
#endif

using BlocksFn = std::int64_t (*)(const ContactParams&, const GrainArrays&, const PairArrays&, int,
                                  int);

struct Kernels {  // one law's, [frozen partner]
  BlocksFn advance[2], advance_damped[2], fixed[2], fixed_damped[2], frictionless[2];
};
// Every law's kernels, in registry order.
using LawKernels = std::array<Kernels, ContactLaws::size>;

#define TAPLAB_KERNELS(suffix, attributes, isa)                                                 \
  template <class Law, Springs kSprings, bool kDampT, bool kFrozen>                             \
  attributes std::int64_t blocks_##suffix(const ContactParams& p, const GrainArrays& g,         \
                                          const PairArrays& a, int k0, int k1) {                \
    return contact_blocks<Law, kSprings, kDampT, kFrozen, isa>(p, g, a, k0, k1);                \
  }                                                                                             \
  template <class Law>                                                                          \
  constexpr Kernels law_kernels_##suffix = {                                                    \
      {blocks_##suffix<Law, Springs::advance, false, false>,                                    \
       blocks_##suffix<Law, Springs::advance, false, true>},                                    \
      {blocks_##suffix<Law, Springs::advance, true, false>,                                     \
       blocks_##suffix<Law, Springs::advance, true, true>},                                     \
      {blocks_##suffix<Law, Springs::fixed, false, false>,                                      \
       blocks_##suffix<Law, Springs::fixed, false, true>},                                      \
      {blocks_##suffix<Law, Springs::fixed, true, false>,                                       \
       blocks_##suffix<Law, Springs::fixed, true, true>},                                       \
      {blocks_##suffix<Law, Springs::none, false, false>,                                       \
       blocks_##suffix<Law, Springs::none, false, true>}};                                      \
  template <class... Law>                                                                       \
  constexpr LawKernels every_law_##suffix(LawList<Law...>) {                                    \
    return {law_kernels_##suffix<Law>...};                                                      \
  }                                                                                             \
  constexpr LawKernels kernels_##suffix = every_law_##suffix(ContactLaws{});

TAPLAB_KERNELS(baseline, __attribute__((noinline)), Baseline)
#ifdef TAPLAB_KERNEL_ISAS
TAPLAB_KERNELS(avx2, __attribute__((noinline, target("avx2"))), Avx2)
TAPLAB_KERNELS(avx512, __attribute__((noinline, target("avx512f"))), Avx2)
#endif
#undef TAPLAB_KERNELS

bool isa_available(KernelIsa isa) {
  switch (isa) {
    case KernelIsa::baseline: return true;
#ifdef TAPLAB_KERNEL_ISAS
    case KernelIsa::avx2: return __builtin_cpu_supports("avx2");
    case KernelIsa::avx512: return __builtin_cpu_supports("avx512f");
#else
    case KernelIsa::avx2:
    case KernelIsa::avx512: return false;
#endif
  }
  return false;
}

const LawKernels& kernels_for(KernelIsa isa) {
  switch (isa) {
#ifdef TAPLAB_KERNEL_ISAS
    case KernelIsa::avx512: return kernels_avx512;
    case KernelIsa::avx2: return kernels_avx2;
#endif
    default: return kernels_baseline;
  }
}

KernelIsa widest_isa() {
  for (KernelIsa isa : {KernelIsa::avx512, KernelIsa::avx2})
    if (isa_available(isa)) return isa;
  return KernelIsa::baseline;
}

struct Active {
  KernelIsa isa = widest_isa();
  const LawKernels* fn = &kernels_for(isa);
};

Active& active() {
  static Active a;
  return a;
}

}  // namespace

const char* kernel_isa_name(KernelIsa isa) {
  switch (isa) {
    case KernelIsa::baseline: return "baseline";
    case KernelIsa::avx2: return "avx2";
    case KernelIsa::avx512: return "avx512";
  }
  return "?";
}

bool kernel_isa_available(KernelIsa isa) { return isa_available(isa); }
KernelIsa kernel_isa() { return active().isa; }

void set_kernel_isa(KernelIsa isa) {
  if (!isa_available(isa))
    throw std::invalid_argument(std::string("this CPU cannot run the ") + kernel_isa_name(isa) +
                                " contact kernel");
  active().isa = isa;
  active().fn = &kernels_for(isa);
}

double contact_pairs(std::size_t law, Springs springs, bool frozen, const ContactParams& p,
                     const GrainArrays& g, const PairArrays& pairs, int k0, int k1) {
  if (k1 <= k0) return 0.0;
  if (law >= ContactLaws::size) throw std::invalid_argument("contact_pairs: no such contact law");
  const Kernels& fn = (*active().fn)[law];
  const bool damped = p.damp_t != 0;
  const BlocksFn* blocks = fn.frictionless;
  if (springs == Springs::advance) blocks = damped ? fn.advance_damped : fn.advance;
  if (springs == Springs::fixed) blocks = damped ? fn.fixed_damped : fn.fixed;
  const std::int64_t largest = blocks[frozen](p, g, pairs, k0, k1);
  // The overlaps are >= 0 (non-finite states are check_sane's to report): their bit patterns
  // order like their values.
  return std::bit_cast<double>(largest);
}

}  // namespace taplab::engine
