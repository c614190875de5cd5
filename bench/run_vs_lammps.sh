#!/usr/bin/env bash
# Side-by-side benchmark of the taplab engine against LAMMPS's pair_style gran/hooke/history on
# the same grains, the same starting configuration and the same physics (bench/README.md).
#
#   bash bench/run_vs_lammps.sh
#
# Builds taplab_bench in Release, installs the Debian package lammps if `lmp` is missing,
# prepares the scenes (cached in bench/work/), checks the frozen-grain convention, runs both codes
# ALTERNATELY, single thread, RUNS times per bed — the two beds at rest (bed_1600, bed_6400) and
# bed_1600's bed lifted by the fluid (lifted_1600: A = 5000 g/s, V = 1 cm/s, where most listed
# pairs do not touch) — then taplab with 1 and THREADS_MAX (2) threads alternately (speed-up and a
# bit-identity check), and checks that the codes do the same physics, the lifted bed included.
# Output: bench/results/<date>-<machine>.txt (and the terminal).
#
# Knobs (environment): RUNS (5), STEPS_1600 (100000), STEPS_6400 (25000), STEPS_LIFTED (50000),
# CHECK_STEPS (1000), THREADS_MAX (2), TAPLAB_BENCH_BUILD (bench/build), TAPLAB_BENCH_WORK
# (bench/work), FORCE_PREPARE=1 to re-pour.
set -euo pipefail

BENCH_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
BUILD=${TAPLAB_BENCH_BUILD:-$BENCH_DIR/build}
. "$BENCH_DIR/common.sh"
WORK=${TAPLAB_BENCH_WORK:-$BENCH_DIR/work}
RUNS=${RUNS:-5}
STEPS_1600=${STEPS_1600:-100000}
STEPS_6400=${STEPS_6400:-25000}
STEPS_LIFTED=${STEPS_LIFTED:-50000}
CHECK_STEPS=${CHECK_STEPS:-1000}
export OMP_NUM_THREADS=1
export LC_ALL=C

mkdir -p "$WORK" "$BENCH_DIR/results"

# --- 1. Build (Release) -----------------------------------------------------------------------
bench_build taplab_bench "$WORK/build.log"

# --- 2. LAMMPS --------------------------------------------------------------------------------
if ! command -v lmp > /dev/null; then
  echo "installing lammps ..." >&2
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq lammps
fi

# --- 3. Scenes --------------------------------------------------------------------------------
for s in bed_1600 bed_6400 pour_1600 lifted_1600; do
  if [ "${FORCE_PREPARE:-0}" = 1 ] || [ ! -f "$WORK/$s.state" ] || [ ! -f "$WORK/$s.data" ] ||
     [ ! -f "$WORK/$s.in" ] || [ "$BIN" -nt "$WORK/$s.in" ]; then
    echo "preparing $s (the dry pour takes a few minutes for bed_6400) ..." >&2
    "$BIN" prepare "$s" "$WORK" > "$WORK/$s.prepare.txt"
  fi
done

# --- Output file ------------------------------------------------------------------------------
bench_results ""

lammps_banner=$(lmp -h 2>/dev/null | grep -m1 "Simulator" | sed "s/^ *//" || true)
echo "taplab vs LAMMPS gran/hooke/history, $(date -u '+%F %H:%M UTC')"
echo
bench_machine
echo "  kernel:    taplab's contact kernel runs with $("$BIN" run bed_1600 0 --dir "$WORK" | awk '{for (k = 1; k < NF; ++k) if ($k == "isa") print $(k + 1)}') instructions (the widest this CPU has)"
echo "  LAMMPS:    $lammps_banner; Debian package lammps $(dpkg-query -W -f='${Version}' lammps 2>/dev/null || echo '?')"
echo "  load:      $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min) at start"
echo
echo "Both codes single thread (OMP_NUM_THREADS=1, LAMMPS serial: lmp -in). Rate = steps x mobile"
echo "grains / wall seconds of the stepping loop (LAMMPS: its 'Loop time'; setup excluded in both);"
echo "the cpu rate divides by the CPU seconds of the loop instead (robust to other load)."
echo "Physics: k_n 1.962e8 dyn/cm, k_t = 2/7 k_n, gamma_n from e = 0.8 (LAMMPS gamma_n is the same"
echo "number, 1/s per unit effective mass), gamma_t 0, mu 0.5, g 981, constant drag -A v with"
echo "A = 1000 g/s (taplab: fluid_drag, local_fraction none, V_f = 0; LAMMPS: fix viscous 1000),"
echo "dt = t_c/50, skin 0.1 d, floor grains frozen (LAMMPS: fix freeze + not integrated)."
echo "lifted_1600: bed_1600's bed in a fluid flowing up, drag -A (v - V) with A = 5000 g/s and"
echo "V = 1 cm/s (taplab: fluid_drag, V_f = 1; LAMMPS: fix viscous 5000 and fix addforce 0 0 5000),"
echo "which lifts the whole bed off the floor: most listed pairs then do not touch."
echo
"$BIN" scenes | sed 's/^/  /'
echo
for s in bed_1600 bed_6400; do sed 's/^/  /' "$WORK/$s.prepare.txt"; done
echo

# --- Frozen-grain convention ------------------------------------------------------------------
# A mobile grain hits a frozen one head-on at 10 cm/s (no gravity, no drag), in LAMMPS with and
# without fix freeze on the frozen grain, and in taplab.
cat > "$WORK/frozen_check.in" <<'EOF'
variable        freeze index yes
units           cgs
atom_style      sphere
atom_modify     map array
boundary        p p f
newton          off
comm_modify     vel yes
region          box block 0 10 0 10 0 10
create_box      2 box
create_atoms    2 single 5 5 0.5
create_atoms    1 single 5 5 1.501
set             type 1 diameter 1 density 1.9098593171027443
set             type 2 diameter 1 density 1.9098593171027443
group           mobile type 1
group           floor type 2
velocity        mobile set 0 0 -10
neighbor        0.1 bin
neigh_modify    delay 0 every 1 check yes
EOF
grep -E '^(pair_style|pair_coeff|timestep)' "$WORK/bed_1600.in" >> "$WORK/frozen_check.in"
cat >> "$WORK/frozen_check.in" <<'EOF'
fix             integrate mobile nve/sphere
if "${freeze} == yes" then "fix frozen floor freeze"
variable        vz equal vz[2]
thermo_style    custom step v_vz
thermo          0
run             400
print           "lammps-restitution freeze ${freeze} e $(v_vz/10:%.17g)"
EOF
echo "Frozen-grain convention (head-on collision with a frozen grain at 10 cm/s, no gravity/drag)"
e_freeze=$(cd "$WORK" && lmp -in frozen_check.in -var freeze yes -log none | awk '/^lammps-restitution/ {print $NF}')
e_nofreeze=$(cd "$WORK" && lmp -in frozen_check.in -var freeze no -log none | awk '/^lammps-restitution/ {print $NF}')
read -r _ _ e_taplab _ e_analytic _ e_mob _ e_mob_analytic < <("$BIN" restitution)
echo "  taplab measured e against a frozen grain:           $e_taplab (analytic, m_eff = m: $e_analytic)"
echo "  LAMMPS, frozen grain in a fix freeze group:          $e_freeze"
echo "  LAMMPS, frozen grain only left out of fix nve/sphere: $e_nofreeze  <- m_eff = m/2, not m"
echo "  (two mobile grains, taplab: measured $e_mob, analytic $e_mob_analytic)"
echo "  gran/hooke/history sets m_eff = m of the mobile grain only for grains in the group of a"
echo "  fix freeze, so the bench's LAMMPS input freezes the floor group with fix freeze."
echo

# --- Timing -----------------------------------------------------------------------------------
# Wall rate = steps x mobile / wall seconds of the loop: the number asked for. On a machine that
# other jobs share, the CPU-time rate (steps x mobile / CPU seconds of the loop; LAMMPS: its loop
# time x its "% CPU use") is printed next to it: it is far less sensitive to being descheduled.
for s in bed_1600 bed_6400 lifted_1600; do
  case $s in
    bed_1600) steps=$STEPS_1600 ;;
    bed_6400) steps=$STEPS_6400 ;;
    lifted_1600) steps=$STEPS_LIFTED ;;
  esac
  mobile=$(awk '/^mobile/ {print $2; exit}' "$WORK/$s.state")
  echo "Timing: $s, $steps steps, $mobile mobile grains, $RUNS runs each, alternating taplab and LAMMPS, the order swapped every run"
  printf '  %-3s | %-8s %-11s %-6s %-11s %-3s | %-8s %-11s %-6s %-11s %-3s\n' run \
    taplab_s wall_p-s/s cpu% cpu_p-s/s nb lammps_s wall_p-s/s cpu% cpu_p-s/s nb
  for k in taplab.wall taplab.cpu lammps.wall lammps.cpu; do : > "$WORK/$s.$k"; done
  for i in $(seq 1 "$RUNS"); do
    log="$s.lammps-run$i.log"
    # Odd runs time taplab first, even runs LAMMPS first: the second of two back-to-back runs
    # can be served a few per cent differently on a shared host, and a fixed order would put
    # that into every ratio.
    if [ $((i % 2)) = 1 ]; then
      line=$("$BIN" run "$s" "$steps" --dir "$WORK")
      (cd "$WORK" && lmp -in "$s.in" -var steps "$steps" -var dump "$s-lammps-timing.dump" \
         -log "$log" -screen none)
    else
      (cd "$WORK" && lmp -in "$s.in" -var steps "$steps" -var dump "$s-lammps-timing.dump" \
         -log "$log" -screen none)
      line=$("$BIN" run "$s" "$steps" --dir "$WORK")
    fi
    t_s=$(field seconds <<< "$line")
    t_cpu=$(field cpu_seconds <<< "$line")
    t_nb=$(field neighbor_builds <<< "$line")
    rate "$steps" "$mobile" "$t_s" >> "$WORK/$s.taplab.wall"; echo >> "$WORK/$s.taplab.wall"
    rate "$steps" "$mobile" "$t_cpu" >> "$WORK/$s.taplab.cpu"; echo >> "$WORK/$s.taplab.cpu"
    l_s=$(awk '/^Loop time of/ {print $4}' "$WORK/$log")
    l_pct=$(awk '/% CPU use/ {sub("%", "", $1); print $1}' "$WORK/$log")
    l_cpu=$(awk -v t="$l_s" -v p="$l_pct" 'BEGIN {print t * p / 100}')
    l_nb=$(awk '/^Neighbor list builds/ {print $NF}' "$WORK/$log")
    rate "$steps" "$mobile" "$l_s" >> "$WORK/$s.lammps.wall"; echo >> "$WORK/$s.lammps.wall"
    rate "$steps" "$mobile" "$l_cpu" >> "$WORK/$s.lammps.cpu"; echo >> "$WORK/$s.lammps.cpu"
    printf '  %-3s | %-8.3f %-11s %-6s %-11s %-3s | %-8.3f %-11s %-6s %-11s %-3s\n' "$i" \
      "$t_s" "$(rate "$steps" "$mobile" "$t_s")" \
      "$(awk -v c="$t_cpu" -v t="$t_s" 'BEGIN {printf "%.0f", 100 * c / t}')" \
      "$(rate "$steps" "$mobile" "$t_cpu")" "$t_nb" \
      "$l_s" "$(rate "$steps" "$mobile" "$l_s")" "$(printf '%.0f' "$l_pct")" \
      "$(rate "$steps" "$mobile" "$l_cpu")" "$l_nb"
  done
  for k in wall cpu; do
    t_med=$(median < "$WORK/$s.taplab.$k")
    l_med=$(median < "$WORK/$s.lammps.$k")
    printf '  median %-4s particle-steps/s: taplab %s, LAMMPS %s, taplab/LAMMPS = %s\n' "$k" \
      "$t_med" "$l_med" "$(awk -v a="$t_med" -v b="$l_med" 'BEGIN {printf "%.3f", a / b}')"
  done
  # Each taplab run over the LAMMPS run beside it: robust to the host changing speed between runs
  # (the medians above can come from different phases).
  paste "$WORK/$s.taplab.wall" "$WORK/$s.lammps.wall" | awk '{printf "%.3f\n", $1 / $2}' > "$WORK/$s.ratio"
  printf '  median of the runs'"'"' own ratios (wall): taplab/LAMMPS = %s (range %s)\n' \
    "$(median < "$WORK/$s.ratio")" "$(span < "$WORK/$s.ratio")"
  echo "  LAMMPS timing breakdown (run 1, % of its loop time):"
  awk '/^MPI task timing breakdown/ {on = 1} on && /^$/ {exit} on {print "    " $0}' \
    "$WORK/$s.lammps-run1.log"
  echo "    $(grep -m1 '^Neighbor list builds' "$WORK/$s.lammps-run1.log");" \
    "$(grep -m1 '^Ave neighs/atom' "$WORK/$s.lammps-run1.log")"
  echo
done

# --- Threads ----------------------------------------------------------------------------------
# taplab only: each step shared by 1 or 2 threads (LAMMPS stays serial above); bench/common.sh.
THREADS_MAX=${THREADS_MAX:-2}
bench_threads bed_6400 "$STEPS_6400"
bench_threads bed_1600 "$STEPS_1600"

# --- Physics cross-check ----------------------------------------------------------------------
echo "Physics cross-check: both codes $CHECK_STEPS steps from the same state (shear springs zero"
echo "at the start in both), final state compared grain by grain"
check() {  # scene drag label
  local s=$1 drag=$2
  (cd "$WORK" && "$BIN" run "$s" "$CHECK_STEPS" --dir . --drag "$drag" --dump "$s-check-taplab.dump" > /dev/null)
  (cd "$WORK" && lmp -in "$s.in" -var steps "$CHECK_STEPS" -var drag "$drag" -var dump "$s-check-lammps.dump" -log "$s-check.log" -screen none)
  echo "  $s, A = $drag g/s ($3):"
  (cd "$WORK" && "$BIN" compare "$s" "$s-check-taplab.dump" "$s-check-lammps.dump") | sed 's/^/  /'
}
check bed_1600 1000 "the benchmark's physics"
check bed_6400 1000 "the benchmark's physics"
check pour_1600 1000 "the loose column falling, mostly free fall"
check lifted_1600 5000 "the bed lifted by the fluid, V = 1 cm/s"
check bed_1600 0 "diagnostic: drag off"
echo "  With the drag on, the difference is the drag's time discretisation: taplab integrates -A v"
echo "  exactly over each step, LAMMPS's fix viscous adds -A v (at the half-step velocity) to the"
echo "  force, an O(A dt/m) = O(3e-3) relative error (1.6e-2 for the lifted bed's A = 5000 g/s, in"
echo "  the few hundred steps the bed takes to lift; then every grain rises at V - m g/A in both);"
echo "  with the drag off the codes agree to round-off."
echo
echo "load: $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min) at the end"
echo "Reproduce: bash bench/run_vs_lammps.sh   (RUNS=$RUNS STEPS_1600=$STEPS_1600 STEPS_6400=$STEPS_6400 STEPS_LIFTED=$STEPS_LIFTED CHECK_STEPS=$CHECK_STEPS)"
