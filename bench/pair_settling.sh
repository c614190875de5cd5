#!/usr/bin/env bash
# Pairs the taps of taplab_settling result files (bench/run_settling.sh) with the strict
# criterion's on the same bed and tap, across files: runs of other sessions or of other criteria
# tap the same prepared beds (bench/work/beds) and every tap is reproducible bit for bit, so a
# criterion measured later pairs with strict measured earlier.
#
#   bash bench/pair_settling.sh RESULT_FILE...
#
# Per criterion: the taps (beds), the median and mean steps per tap and the median and mean work
# (steps of the whole pack's work, sleeping grains skipped; files before sleeping count every
# step), Phi - strict
# for every tap paired (mean +- standard error, the largest |difference|), and Phi after the
# last tap that both have on a bed for all taps 1..T (T = the largest tap any bed has under
# both), mean +- standard error over those beds.
set -euo pipefail
[ $# -ge 1 ] || { echo "usage: bench/pair_settling.sh RESULT_FILE..." >&2; exit 2; }
export LC_ALL=C
# A tap row: bed, criterion, tap, phi, pulse, sink, tail, steps, ... ; "work" (the last column of
# files with sleeping) is the share of the steps' grain work done.
awk '
  FNR == 1 { has_work = 0 }
  $1 == "bed" && $NF == "work" { has_work = 1 }
  $1 ~ /^[0-9]+$/ && $3 ~ /^[0-9]+$/ && $4 ~ /^0\.[0-9]+$/ {
    bed = $1; crit = $2; tap = $3 + 0
    key = crit SUBSEP bed SUBSEP tap
    if (key in phi) next  # the same tap in two files: the same bits, counted once
    phi[key] = $4; steps[key] = $8
    share = has_work ? $NF : 1
    work[key] = $8 * share
    crits[crit] = 1; beds[bed] = 1
    if (tap > maxtap[crit SUBSEP bed]) maxtap[crit SUBSEP bed] = tap
  }
  function median(a, n,   i, j, t) {
    for (i = 2; i <= n; ++i) for (j = i; j > 1 && a[j - 1] > a[j]; --j) { t = a[j]; a[j] = a[j - 1]; a[j - 1] = t }
    return n % 2 ? a[(n + 1) / 2] : (a[n / 2] + a[n / 2 + 1]) / 2
  }
  END {
    printf "%-13s %-12s %-10s %-10s %-10s %-10s %-42s %s\n", "crit", "taps (beds)", "median", "mean", "work med", "work mean", "every tap - strict: mean +- se (n), largest", "phi(T) - strict by bed: mean +- se (beds, T)"
    for (c in crits) {
      n = 0; delete s; delete w; ssum = 0; wsum = 0
      for (key in phi) {
        split(key, k, SUBSEP)
        if (k[1] != c) continue
        s[++n] = steps[key]; w[n] = work[key]; ssum += steps[key]; wsum += work[key]
      }
      nbeds = 0
      for (b in beds) if ((c SUBSEP b) in maxtap) ++nbeds
      ms = median(s, n); mw = median(w, n)
      # every tap paired with strict
      m = 0; sum = 0; sum2 = 0; big = 0
      if (c != "strict")
        for (key in phi) {
          split(key, k, SUBSEP)
          if (k[1] != c) continue
          ref = "strict" SUBSEP k[2] SUBSEP k[3]
          if (!(ref in phi)) continue
          dd = phi[key] - phi[ref]; ++m; sum += dd; sum2 += dd * dd
          if ((dd < 0 ? -dd : dd) > big) big = dd < 0 ? -dd : dd
        }
      pt = "-"
      if (m > 0) {
        mean = sum / m; se = m > 1 ? sqrt((sum2 - m * mean * mean) / (m - 1) / m) : 0
        pt = sprintf("%+.2e +- %.1e (%d), %.1e", mean, se, m, big)
      }
      # phi after the last tap T on the beds where both have taps 1..T
      T = 0
      for (b in beds) if ((c SUBSEP b) in maxtap && ("strict" SUBSEP b) in maxtap) {
        t = maxtap[c SUBSEP b] < maxtap["strict" SUBSEP b] ? maxtap[c SUBSEP b] : maxtap["strict" SUBSEP b]
        if (t > T) T = t
      }
      fb = 0; fsum = 0; fsum2 = 0
      if (c != "strict" && T > 0)
        for (b in beds) {
          a = c SUBSEP b SUBSEP T; r = "strict" SUBSEP b SUBSEP T
          if (!(a in phi) || !(r in phi)) continue
          dd = phi[a] - phi[r]; ++fb; fsum += dd; fsum2 += dd * dd
        }
      ft = "-"
      if (fb > 0) {
        mean = fsum / fb; se = fb > 1 ? sqrt((fsum2 - fb * mean * mean) / (fb - 1) / fb) : 0
        ft = sprintf("%+.2e +- %.1e (%d beds, T = %d)", mean, se, fb, T)
      }
      printf "%-13s %-12s %-10.0f %-10.0f %-10.0f %-10.0f %-42s %s\n", c, n " (" nbeds ")", ms, ssum / n, mw, wsum / n, pt, ft
    }
  }' "$@"
