#include "engine/contact_kernel.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace taplab::engine {

namespace {

// One lane of the contact law, written without branches so that the compiler evaluates a block
// in vector registers: every value is computed for every lane and the cases are selects. Divisions
// and square roots whose result a lane does not use get a harmless operand (1) instead of 0.
template <bool kFriction, bool kAdvance, bool kDampT>
[[gnu::always_inline]] inline void contact_lanes(const ContactParams& p, PairBlock& b,
                                                 int lanes) {
  const double d = p.diameter, d2 = d * d, R = p.radius;
  const double kn = p.kn, kt = p.kt, damp_n = p.damp_n, damp_t = p.damp_t, dt = p.dt;
  const double mu2 = p.mu * p.mu;
  const double neg_inv_kt = kt > 0 ? -1.0 / kt : 0.0;
  double* __restrict fx = b.fx; double* __restrict fy = b.fy; double* __restrict fz = b.fz;
  double* __restrict tx = b.tx; double* __restrict ty = b.ty; double* __restrict tz = b.tz;
  double* __restrict sx_io = b.sx; double* __restrict sy_io = b.sy; double* __restrict sz_io = b.sz;
  double* __restrict ov = b.overlap;
  const double* __restrict dxa = b.dx; const double* __restrict dya = b.dy;
  const double* __restrict dza = b.dz;
  const double* __restrict vxa = b.vx; const double* __restrict vya = b.vy;
  const double* __restrict vza = b.vz;
  const double* __restrict wxa = b.wx; const double* __restrict wya = b.wy;
  const double* __restrict wza = b.wz;
  for (int l = 0; l < lanes; ++l) {
    const double dx = dxa[l], dy = dya[l], dz = dza[l];
    const double r2 = dx * dx + dy * dy + dz * dz;
    const bool touch = r2 < d2;
    const double r = std::sqrt(r2);
    const double inv_r = 1.0 / (touch ? r : 1.0);  // both operands computed: a select, no branch
    const double nx = dx * inv_r, ny = dy * inv_r, nz = dz * inv_r;
    const double overlap = d - r;
    // Relative velocity of the contact point: v_i - v_j - R (w_i + w_j) x n.
    double vcx = vxa[l], vcy = vya[l], vcz = vza[l];
    if constexpr (kFriction) {
      const double wx = wxa[l], wy = wya[l], wz = wza[l];
      vcx -= R * (wy * nz - wz * ny);
      vcy -= R * (wz * nx - wx * nz);
      vcz -= R * (wx * ny - wy * nx);
    }
    const double vn = vcx * nx + vcy * ny + vcz * nz;
    const double fn = kn * overlap - damp_n * vn;  // along n
    if constexpr (!kFriction) {
      fx[l] = touch ? fn * nx : 0.0;
      fy[l] = touch ? fn * ny : 0.0;
      fz[l] = touch ? fn * nz : 0.0;
      ov[l] = touch ? overlap : 0.0;
    } else {
      const double vtx = vcx - vn * nx, vty = vcy - vn * ny, vtz = vcz - vn * nz;
      double sx = sx_io[l], sy = sy_io[l], sz = sz_io[l];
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
      // Coulomb cap |F_t| <= mu |F_n|, compared squared: no square root unless sliding.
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
        sx_io[l] = touch ? (slide ? cx : sx) : 0.0;
        sy_io[l] = touch ? (slide ? cy : sy) : 0.0;
        sz_io[l] = touch ? (slide ? cz : sz) : 0.0;
      }
      fx[l] = touch ? fn * nx + ftx : 0.0;
      fy[l] = touch ? fn * ny + fty : 0.0;
      fz[l] = touch ? fn * nz + ftz : 0.0;
      // Torque on i: -R n x F_t (the same vector on j: both lever arms point inward).
      tx[l] = touch ? -R * (ny * ftz - nz * fty) : 0.0;
      ty[l] = touch ? -R * (nz * ftx - nx * ftz) : 0.0;
      tz[l] = touch ? -R * (nx * fty - ny * ftx) : 0.0;
      ov[l] = touch ? overlap : 0.0;
    }
  }
}

}  // namespace

// Every CPU runs the same lanes; the widest instruction set it has computes more of them at a
// time: 8 with AVX-512, 4 with AVX2, 2 with the x86-64 baseline (SSE2). Same operations per lane,
// so the same bits on every CPU (tests/engine/test_contact_kernel.cpp compares them).
#if defined(__x86_64__) && defined(__GNUC__)
#define TAPLAB_KERNEL_ISAS 1
#define TAPLAB_TARGET(isa) __attribute__((target(isa)))
#else
#define TAPLAB_TARGET(isa)
#endif

namespace {

using BlockFn = void (*)(const ContactParams&, PairBlock&, int);

struct Kernels {
  BlockFn advance, fixed, frictionless;
};

template <bool kFriction, bool kAdvance>
[[gnu::always_inline]] inline void dispatch_damping(const ContactParams& p, PairBlock& b, int lanes) {
  if (p.damp_t != 0) contact_lanes<kFriction, kAdvance, true>(p, b, lanes);
  else contact_lanes<kFriction, kAdvance, false>(p, b, lanes);
}

void advance_baseline(const ContactParams& p, PairBlock& b, int n) { dispatch_damping<true, true>(p, b, n); }
void fixed_baseline(const ContactParams& p, PairBlock& b, int n) { dispatch_damping<true, false>(p, b, n); }
void frictionless_baseline(const ContactParams& p, PairBlock& b, int n) { contact_lanes<false, true, false>(p, b, n); }
#ifdef TAPLAB_KERNEL_ISAS
TAPLAB_TARGET("avx2") void advance_avx2(const ContactParams& p, PairBlock& b, int n) { dispatch_damping<true, true>(p, b, n); }
TAPLAB_TARGET("avx2") void fixed_avx2(const ContactParams& p, PairBlock& b, int n) { dispatch_damping<true, false>(p, b, n); }
TAPLAB_TARGET("avx2") void frictionless_avx2(const ContactParams& p, PairBlock& b, int n) { contact_lanes<false, true, false>(p, b, n); }
TAPLAB_TARGET("avx512f") void advance_avx512(const ContactParams& p, PairBlock& b, int n) { dispatch_damping<true, true>(p, b, n); }
TAPLAB_TARGET("avx512f") void fixed_avx512(const ContactParams& p, PairBlock& b, int n) { dispatch_damping<true, false>(p, b, n); }
TAPLAB_TARGET("avx512f") void frictionless_avx512(const ContactParams& p, PairBlock& b, int n) { contact_lanes<false, true, false>(p, b, n); }
#endif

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
    case KernelIsa::avx512: return {advance_avx512, fixed_avx512, frictionless_avx512};
    case KernelIsa::avx2: return {advance_avx2, fixed_avx2, frictionless_avx2};
#endif
    default: return {advance_baseline, fixed_baseline, frictionless_baseline};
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

void contact_block_advance(const ContactParams& p, PairBlock& b, int lanes) {
  active().fn.advance(p, b, lanes);
}

void contact_block_static(const ContactParams& p, PairBlock& b, int lanes) {
  active().fn.fixed(p, b, lanes);
}

void contact_block_frictionless(const ContactParams& p, PairBlock& b, int lanes) {
  active().fn.frictionless(p, b, lanes);
}

}  // namespace taplab::engine
