// The pair contact law on blocks of pairs in structure-of-arrays form (PHYSICS.md §2): linear
// spring-dashpot normal force, tangential spring with shear history kept in the tangent plane,
// Coulomb cap. The caller gathers a block of pairs (separation, relative velocity, summed angular
// velocity, spring), the kernel evaluates every lane with the same branch-free arithmetic, and
// the caller scatters force, torque and spring back. Each lane is computed by the same IEEE
// operations in the same order whatever the vector width the CPU offers (no FMA contraction, no
// reassociation), so results are bit-identical across builds, CPUs and thread counts.
#pragma once

namespace taplab::engine {

// Constants of one pair list (m_eff differs between mobile-mobile and mobile-frozen pairs).
struct ContactParams {
  double diameter = 0;  // d [cm]: the grains touch when |dx| < d
  double radius = 0;    // R = d/2 [cm]: lever arm of both grains
  double kn = 0, kt = 0;            // [dyn/cm]
  double damp_n = 0, damp_t = 0;    // m_eff gamma_n, m_eff gamma_t [g/s]
  double mu = 0;                    // Coulomb friction coefficient
  double dt = 0;                    // [s]
};

// A block of pairs, one lane per pair. In: dx = x_i - x_j (image of j), v = v_i - v_j,
// w = w_i + w_j, s = the tangential spring. Out: f = force on i (the force on j is -f),
// t = torque on i (the torque on j is the same vector), s = the advanced spring (0 when the
// grains do not touch), overlap = d - |dx| (0 when they do not touch).
struct alignas(64) PairBlock {
  static constexpr int kLanes = 64;
  double dx[kLanes], dy[kLanes], dz[kLanes];
  double vx[kLanes], vy[kLanes], vz[kLanes];
  double wx[kLanes], wy[kLanes], wz[kLanes];
  double sx[kLanes], sy[kLanes], sz[kLanes];
  double fx[kLanes], fy[kLanes], fz[kLanes];
  double tx[kLanes], ty[kLanes], tz[kLanes];
  double overlap[kLanes];
};

// With friction, advancing the springs by one step (the integrator's force evaluation).
void contact_block_advance(const ContactParams& p, PairBlock& b, int lanes);
// With friction, springs read but not advanced (re-evaluating the forces of a given state: at the
// start of a tap). s is left as it was.
void contact_block_static(const ContactParams& p, PairBlock& b, int lanes);
// Without friction: normal force only; w, s and t are neither read nor written.
void contact_block_frictionless(const ContactParams& p, PairBlock& b, int lanes);

// The instruction set the block functions use: the widest the CPU has, unless set (tests compare
// them; every one gives the same bits). set_kernel_isa throws std::invalid_argument when the CPU
// lacks it. Process-wide; not to be changed while a simulation steps.
enum class KernelIsa { baseline, avx2, avx512 };
const char* kernel_isa_name(KernelIsa isa);
bool kernel_isa_available(KernelIsa isa);
KernelIsa kernel_isa();
void set_kernel_isa(KernelIsa isa);

}  // namespace taplab::engine
