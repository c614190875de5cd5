// The contact law over a range of a pair list (PHYSICS.md §2; the law's evaluation is
// contact/law.hpp, the laws contact/laws.hpp): normal spring-dashpot, tangential spring with
// shear history kept in the tangent plane, Coulomb cap. The loop is
// branch-free arithmetic, so the compiler runs it in vector registers, loading the grains of each
// pair with gathers. Each pair is computed by the same IEEE operations in the same order whatever
// the vector width the CPU offers (no FMA contraction, no reassociation), so the results are
// bit-identical across CPUs and thread counts. A pair that does not touch costs little: a block of
// pairs where fewer than half touch runs the law on its touching pairs only, which changes no bit
// either (contact_kernel.cpp).
#pragma once

#include <cstddef>
#include <cstdint>

#include "engine/contact/law.hpp"

namespace taplab::engine {

// The grains' state, as arrays of (x, y, z) triples: x [cm], v [cm/s], w [1/s] (w only with
// friction). A frozen partner's velocities are zero and not read.
struct GrainArrays {
  const double* x = nullptr;
  const double* v = nullptr;
  const double* w = nullptr;
};

// One pair list, structure of arrays. Entry k is the pair (owner[k], j[k]) with j's image shifted
// by (kx[k] period, ky[k] period). In/out: the spring s (friction). Out: f = force on the owner (the
// force on j is -f), t = torque on the owner (the torque on j is the same vector), overlap =
// d - |dx| (optional: null writes none); all three 0, and the spring 0, for a pair that does not
// touch. touch (optional: null writes none): 1 for a pair that touches (r^2 < d^2), 0 for one that
// does not, whose results are all +0.0, so that a sum over the pairs may skip it and keep its
// bits.
struct PairArrays {
  const int* owner = nullptr;
  const int* j = nullptr;
  const std::int32_t* kx = nullptr;
  const std::int32_t* ky = nullptr;
  double period = 0;
  double *sx = nullptr, *sy = nullptr, *sz = nullptr;
  double *fx = nullptr, *fy = nullptr, *fz = nullptr;
  double *tx = nullptr, *ty = nullptr, *tz = nullptr;
  double* overlap = nullptr;
  std::uint8_t* touch = nullptr;
};

// Evaluates entries [k0, k1) of the list under the contact law at registry index `law`
// (contact/laws.hpp); `frozen`: every j is a frozen grain. Returns the largest overlap in the range
// (0 if none touch). The law and the spring mode pick the kernel once per call, never per pair.
double contact_pairs(std::size_t law, Springs springs, bool frozen, const ContactParams& p,
                     const GrainArrays& g, const PairArrays& pairs, int k0, int k1);

// The instruction set the kernel uses: the widest the CPU has, unless set (tests compare them;
// every one gives the same bits). set_kernel_isa throws std::invalid_argument when the CPU lacks
// it. Process-wide; not to be changed while a simulation steps.
enum class KernelIsa { baseline, avx2, avx512 };
const char* kernel_isa_name(KernelIsa isa);
bool kernel_isa_available(KernelIsa isa);
KernelIsa kernel_isa();
void set_kernel_isa(KernelIsa isa);

}  // namespace taplab::engine
