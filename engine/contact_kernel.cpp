#include "engine/contact_kernel.hpp"

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#endif

#include <algorithm>
#include <bit>
#include <cstdint>
#include <cmath>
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

template <bool kFriction, bool kFrozen>
[[gnu::always_inline]] inline void gather(const GrainArrays& g, const PairArrays& a, int base,
                                          int n, Lanes& b) {
  const double* __restrict x = g.x;
  const double* __restrict v = g.v;
  const double* __restrict w = g.w;
  for (int l = 0; l < n; ++l) {
    const int k = base + l;
    const int i3 = 3 * a.owner[k], j3 = 3 * a.j[k];
    b.dx[l] = x[i3] - x[j3] - a.kx[k] * a.period;
    b.dy[l] = x[i3 + 1] - x[j3 + 1] - a.ky[k] * a.period;
    b.dz[l] = x[i3 + 2] - x[j3 + 2];
    // A frozen partner neither moves nor turns.
    if constexpr (kFrozen) {
      b.vx[l] = v[i3]; b.vy[l] = v[i3 + 1]; b.vz[l] = v[i3 + 2];
    } else {
      b.vx[l] = v[i3] - v[j3]; b.vy[l] = v[i3 + 1] - v[j3 + 1]; b.vz[l] = v[i3 + 2] - v[j3 + 2];
    }
    if constexpr (kFriction) {
      if constexpr (kFrozen) {
        b.wx[l] = w[i3]; b.wy[l] = w[i3 + 1]; b.wz[l] = w[i3 + 2];
      } else {
        b.wx[l] = w[i3] + w[j3]; b.wy[l] = w[i3 + 1] + w[j3 + 1]; b.wz[l] = w[i3 + 2] + w[j3 + 2];
      }
    }
  }
}

using GatherFn = void (*)(const GrainArrays&, const PairArrays&, int, int, Lanes&);

template <bool kFriction, bool kFrozen>
void gather_baseline(const GrainArrays& g, const PairArrays& a, int base, int n, Lanes& b) {
  gather<kFriction, kFrozen>(g, a, base, n, b);
}

#if defined(__x86_64__) && defined(__GNUC__)
// The same gather with AVX2, four pairs at a time: each grain's (x, y, z) comes in one masked
// load (the fourth element is never read, so the last grain of an array is safe), the
// differences are formed as vectors — the same IEEE operations on the same operands as the
// scalar gather: (x_i - x_j) - kx L, and for z (z_i - z_j) - 0, which is z_i - z_j exactly —
// and a 4x4 transpose puts them into the lanes. The scalar gather does it with ~30 scalar
// loads and stores per pair; this with 6 loads and ~2 stores.
[[gnu::always_inline, gnu::target("avx2")]] inline void store_transposed(
    __m256d r0, __m256d r1, __m256d r2, __m256d r3, double* ox, double* oy, double* oz) {
  const __m256d t0 = _mm256_unpacklo_pd(r0, r1);  // r0.x r1.x r0.z r1.z
  const __m256d t1 = _mm256_unpackhi_pd(r0, r1);  // r0.y r1.y  -    -
  const __m256d t2 = _mm256_unpacklo_pd(r2, r3);
  const __m256d t3 = _mm256_unpackhi_pd(r2, r3);
  _mm256_store_pd(ox, _mm256_permute2f128_pd(t0, t2, 0x20));
  _mm256_store_pd(oy, _mm256_permute2f128_pd(t1, t3, 0x20));
  _mm256_store_pd(oz, _mm256_permute2f128_pd(t0, t2, 0x31));
}

template <bool kFriction, bool kFrozen>
[[gnu::noinline, gnu::target("avx2")]] void gather_avx2(const GrainArrays& g, const PairArrays& a,
                                                        int base, int n, Lanes& b) {
  const __m256i xyz = _mm256_setr_epi64x(-1, -1, -1, 0);
  const double* __restrict x = g.x;
  const double* __restrict v = g.v;
  const double* __restrict w = g.w;
  const double L = a.period;
  int l = 0;
  for (; l + 4 <= n; l += 4) {
    __m256d d[4], dv[4], dw[4];
    for (int u = 0; u < 4; ++u) {
      const int k = base + l + u;
      const int i3 = 3 * a.owner[k], j3 = 3 * a.j[k];
      const __m256d shift = _mm256_setr_pd(a.kx[k] * L, a.ky[k] * L, 0.0, 0.0);
      const __m256d xi = _mm256_maskload_pd(x + i3, xyz), xj = _mm256_maskload_pd(x + j3, xyz);
      d[u] = _mm256_sub_pd(_mm256_sub_pd(xi, xj), shift);
      const __m256d vi = _mm256_maskload_pd(v + i3, xyz);
      if constexpr (kFrozen) dv[u] = vi;
      else dv[u] = _mm256_sub_pd(vi, _mm256_maskload_pd(v + j3, xyz));
      if constexpr (kFriction) {
        const __m256d wi = _mm256_maskload_pd(w + i3, xyz);
        if constexpr (kFrozen) dw[u] = wi;
        else dw[u] = _mm256_add_pd(wi, _mm256_maskload_pd(w + j3, xyz));
      }
    }
    store_transposed(d[0], d[1], d[2], d[3], b.dx + l, b.dy + l, b.dz + l);
    store_transposed(dv[0], dv[1], dv[2], dv[3], b.vx + l, b.vy + l, b.vz + l);
    if constexpr (kFriction)
      store_transposed(dw[0], dw[1], dw[2], dw[3], b.wx + l, b.wy + l, b.wz + l);
  }
  if (l < n) {  // the last 1-3 pairs of a partial block, as the scalar gather does them
    Lanes tail;
    gather<kFriction, kFrozen>(g, a, base + l, n - l, tail);
    for (int u = 0; u < n - l; ++u) {
      b.dx[l + u] = tail.dx[u]; b.dy[l + u] = tail.dy[u]; b.dz[l + u] = tail.dz[u];
      b.vx[l + u] = tail.vx[u]; b.vy[l + u] = tail.vy[u]; b.vz[l + u] = tail.vz[u];
      if constexpr (kFriction) {
        b.wx[l + u] = tail.wx[u]; b.wy[l + u] = tail.wy[u]; b.wz[l + u] = tail.wz[u];
      }
    }
  }
}
#endif

// The contact law for n gathered lanes, the pairs base .. base + n - 1 of the list, written
// without branches so that the compiler evaluates it in vector registers: every value is computed
// for every pair and the cases are selects. Divisions and square roots whose result a pair does
// not use get a harmless operand (1) instead of 0.
template <ContactLaw kLaw, bool kDampT>
[[gnu::always_inline]] inline std::int64_t contact_lanes(
    const ContactParams& p, int n, const double* __restrict dxa, const double* __restrict dya,
    const double* __restrict dza, const double* __restrict vxa, const double* __restrict vya,
    const double* __restrict vza, const double* __restrict wxa, const double* __restrict wya,
    const double* __restrict wza, double* __restrict sx_io, double* __restrict sy_io,
    double* __restrict sz_io, double* __restrict fx, double* __restrict fy,
    double* __restrict fz, double* __restrict tx, double* __restrict ty, double* __restrict tz,
    double* __restrict ov) {
  constexpr bool kFriction = kLaw != ContactLaw::frictionless;
  constexpr bool kAdvance = kLaw == ContactLaw::advance;
  const double d = p.diameter, d2 = d * d, R = p.radius;
  const double kn = p.kn, kt = p.kt, damp_n = p.damp_n, damp_t = p.damp_t, dt = p.dt;
  const double mu2 = p.mu * p.mu;
  const double neg_inv_kt = kt > 0 ? -1.0 / kt : 0.0;
  // The largest overlap, as the bit pattern of a non-negative double (ordered like its value):
  // an integer maximum, which vectorises where a floating-point one would not.
  std::int64_t largest = 0;
  for (int k = 0; k < n; ++k) {
    const double dx = dxa[k], dy = dya[k], dz = dza[k];
    const double r2 = dx * dx + dy * dy + dz * dz;
    const bool touch = r2 < d2;
    const double r = std::sqrt(r2);
    const double inv_r = 1.0 / (touch ? r : 1.0);  // both operands computed: a select, no branch
    const double nx = dx * inv_r, ny = dy * inv_r, nz = dz * inv_r;
    const double overlap = d - r;
    // Relative velocity of the contact point: v_i - v_j - R (w_i + w_j) x n.
    double vcx = vxa[k], vcy = vya[k], vcz = vza[k];
    if constexpr (kFriction) {
      const double wx = wxa[k], wy = wya[k], wz = wza[k];
      vcx -= R * (wy * nz - wz * ny);
      vcy -= R * (wz * nx - wx * nz);
      vcz -= R * (wx * ny - wy * nx);
    }
    const double vn = vcx * nx + vcy * ny + vcz * nz;
    const double fn = kn * overlap - damp_n * vn;  // along n
    const double ov_k = touch ? overlap : 0.0;
    ov[k] = ov_k;
    const std::int64_t ov_bits = std::bit_cast<std::int64_t>(ov_k);
    largest = ov_bits > largest ? ov_bits : largest;
    if constexpr (!kFriction) {
      fx[k] = touch ? fn * nx : 0.0;
      fy[k] = touch ? fn * ny : 0.0;
      fz[k] = touch ? fn * nz : 0.0;
    } else {
      const double vtx = vcx - vn * nx, vty = vcy - vn * ny, vtz = vcz - vn * nz;
      double sx = sx_io[k], sy = sy_io[k], sz = sz_io[k];
      if constexpr (kAdvance) {
        sx += vtx * dt;
        sy += vty * dt;
        sz += vtz * dt;
        // Keep the spring in the tangent plane with its length (the contact frame rotates):
        // remove the normal part sn, then stretch by sqrt(1 + q), q = sn^2 / |s_t|^2. The frame
        // turns ~1e-5 rad a step, so q is tiny and 1 + q/2 is sqrt(1 + q) to double precision
        // (the next term, q^2/8, is below 2e-17 for q < 1e-8).
        const double sn = sx * nx + sy * ny + sz * nz;
        sx -= sn * nx;
        sy -= sn * ny;
        sz -= sn * nz;
        const double proj2 = sx * sx + sy * sy + sz * sz;
        const double q_any = sn * sn / (proj2 > 0 ? proj2 : 1.0);
        const double q = proj2 > 0 ? q_any : 0.0;
        const double root = std::sqrt(1.0 + q);
        const double stretch = q < 1e-8 ? 1.0 + 0.5 * q : root;
        sx *= stretch;
        sy *= stretch;
        sz *= stretch;
      }
      double ftx = -kt * sx, fty = -kt * sy, ftz = -kt * sz;
      if constexpr (kDampT) {  // Silbert's model has gamma_t = 0
        ftx -= damp_t * vtx;
        fty -= damp_t * vty;
        ftz -= damp_t * vtz;
      }
      // Coulomb cap |F_t| <= mu |F_n|, compared squared.
      const double ft2 = ftx * ftx + fty * fty + ftz * ftz;
      const double cap2 = mu2 * (fn * fn);
      const bool slide = ft2 > cap2;
      const double cap_scale = std::sqrt(cap2 / (slide ? ft2 : 1.0));
      const double scale = slide ? cap_scale : 1.0;
      ftx *= scale;
      fty *= scale;
      ftz *= scale;
      if constexpr (kAdvance) {
        // A sliding contact's spring is reset to the length consistent with the capped force.
        double cx = ftx, cy = fty, cz = ftz;
        if constexpr (kDampT) {
          cx += damp_t * vtx;
          cy += damp_t * vty;
          cz += damp_t * vtz;
        }
        cx *= neg_inv_kt;
        cy *= neg_inv_kt;
        cz *= neg_inv_kt;
        sx_io[k] = touch ? (slide ? cx : sx) : 0.0;
        sy_io[k] = touch ? (slide ? cy : sy) : 0.0;
        sz_io[k] = touch ? (slide ? cz : sz) : 0.0;
      }
      fx[k] = touch ? fn * nx + ftx : 0.0;
      fy[k] = touch ? fn * ny + fty : 0.0;
      fz[k] = touch ? fn * nz + ftz : 0.0;
      // Torque on i: -R n x F_t (the same vector on j: both lever arms point inward).
      tx[k] = touch ? -R * (ny * ftz - nz * fty) : 0.0;
      ty[k] = touch ? -R * (nz * ftx - nx * ftz) : 0.0;
      tz[k] = touch ? -R * (nx * fty - ny * ftx) : 0.0;
    }
  }
  return largest;
}

// The lanes of block b are the pairs base .. base + n - 1 of the list (restrict: the lane
// arrays, the springs and the outputs never overlap, which lets the loop run in vector registers).
template <ContactLaw kLaw, bool kDampT>
[[gnu::always_inline]] inline std::int64_t contact_lanes(const ContactParams& p, const Lanes& b,
                                                         const PairArrays& a, int base, int n) {
  return contact_lanes<kLaw, kDampT>(p, n, b.dx, b.dy, b.dz, b.vx, b.vy, b.vz, b.wx, b.wy, b.wz,
                              a.sx + base, a.sy + base, a.sz + base, a.fx + base, a.fy + base,
                              a.fz + base, a.tx + base, a.ty + base, a.tz + base,
                              a.overlap ? a.overlap + base : b.overlap_scratch);
}

// Every CPU runs the same lane loop; the widest instruction set it has computes more pairs at a
// time: 8 with AVX-512, 4 with AVX2, 2 with the x86-64 baseline (SSE2). Same operations per pair,
// so the same bits on every CPU (tests/engine/test_contact_kernel.cpp compares them). Each
// instruction set has its own copy of the lane loop, a function never inlined elsewhere.
#if defined(__x86_64__) && defined(__GNUC__)
#define TAPLAB_KERNEL_ISAS 1
#endif

using LanesFn = std::int64_t (*)(const ContactParams&, const Lanes&, const PairArrays&, int, int);

struct Kernels {
  LanesFn advance, advance_damped, fixed, fixed_damped, frictionless;
  GatherFn gather[2][2];  // [friction][frozen partner]
};

#define TAPLAB_KERNELS(suffix, attributes)                                                       \
  attributes std::int64_t advance_##suffix(const ContactParams& p, const Lanes& b, const PairArrays& a, \
                                   int base, int n) {                                           \
    return contact_lanes<ContactLaw::advance, false>(p, b, a, base, n);                                \
  }                                                                                             \
  attributes std::int64_t advance_damped_##suffix(const ContactParams& p, const Lanes& b,               \
                                          const PairArrays& a, int base, int n) {               \
    return contact_lanes<ContactLaw::advance, true>(p, b, a, base, n);                                 \
  }                                                                                             \
  attributes std::int64_t fixed_##suffix(const ContactParams& p, const Lanes& b, const PairArrays& a,   \
                                 int base, int n) {                                             \
    return contact_lanes<ContactLaw::fixed, false>(p, b, a, base, n);                                  \
  }                                                                                             \
  attributes std::int64_t fixed_damped_##suffix(const ContactParams& p, const Lanes& b,                 \
                                        const PairArrays& a, int base, int n) {                 \
    return contact_lanes<ContactLaw::fixed, true>(p, b, a, base, n);                                   \
  }                                                                                             \
  attributes std::int64_t frictionless_##suffix(const ContactParams& p, const Lanes& b,                 \
                                        const PairArrays& a, int base, int n) {                 \
    return contact_lanes<ContactLaw::frictionless, false>(p, b, a, base, n);                           \
  }                                                                                             \
  constexpr Kernels kernels_##suffix = {                                                        \
      advance_##suffix, advance_damped_##suffix, fixed_##suffix, fixed_damped_##suffix,         \
      frictionless_##suffix,                                                                    \
      {{gather_fn<false, false>, gather_fn<false, true>}, {gather_fn<true, false>, gather_fn<true, true>}}};

#define gather_fn gather_baseline
TAPLAB_KERNELS(baseline, __attribute__((noinline)))
#undef gather_fn
#ifdef TAPLAB_KERNEL_ISAS
#define gather_fn gather_avx2
TAPLAB_KERNELS(avx2, __attribute__((noinline, target("avx2"))))
TAPLAB_KERNELS(avx512, __attribute__((noinline, target("avx512f"))))
#undef gather_fn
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

Kernels kernels_for(KernelIsa isa) {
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
  Kernels fn = kernels_for(isa);
};

Active& active() {
  static Active a;
  return a;
}

std::int64_t contact_blocks(GatherFn gather_block, LanesFn lanes, const ContactParams& p,
                            const GrainArrays& g, const PairArrays& a, int k0, int k1) {
  Lanes b;
  std::int64_t largest = 0;
  for (int base = k0; base < k1; base += Lanes::kSize) {
    const int n = std::min(Lanes::kSize, k1 - base);
    gather_block(g, a, base, n, b);
    largest = std::max(largest, lanes(p, b, a, base, n));
  }
  return largest;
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
  active().fn = kernels_for(isa);
}

double contact_pairs(ContactLaw law, bool frozen, const ContactParams& p, const GrainArrays& g,
                     const PairArrays& pairs, int k0, int k1) {
  if (k1 <= k0) return 0.0;
  const Kernels& fn = active().fn;
  const bool damped = p.damp_t != 0;
  LanesFn lanes = fn.frictionless;
  if (law == ContactLaw::advance) lanes = damped ? fn.advance_damped : fn.advance;
  if (law == ContactLaw::fixed) lanes = damped ? fn.fixed_damped : fn.fixed;
  const GatherFn gather_block = fn.gather[law != ContactLaw::frictionless][frozen];
  const std::int64_t largest = contact_blocks(gather_block, lanes, p, g, pairs, k0, k1);
  // The overlaps are >= 0 (non-finite states are check_sane's to report): their bit patterns
  // order like their values.
  return std::bit_cast<double>(largest);
}

}  // namespace taplab::engine
