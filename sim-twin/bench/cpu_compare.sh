#!/usr/bin/env bash
# Per-CPU-second throughput of rigd's DEM engine and LIGGGHTS 3.8.0 on the liggghts-peer case,
# for a SHARED machine where wall-clock figures (compare.sh) are meaningless: each code runs
# three times (RELAX untimed steps, then 0/STEPS static, then STEPS static + FLOW flow steps)
# and the CPU seconds (user + sys, all threads/ranks) of the differences give the CPU cost of
# the static and of the flow phase, set-up and file reading excluded. Lower bound on the
# throughput an idle machine would show; the ratio is what matters. Only THREADS=1 gives a fair
# ratio: with 2 ranks/threads on a shared box each code burns CPU waiting for a descheduled
# partner (MPI busy-polls, rayon spins briefly before sleeping), LIGGGHTS far more, so its
# 2-rank per-CPU figure collapses (measured: ratios 2-6x, meaningless); use compare.sh on an
# idle machine for 2 threads.
#
#   sim-twin/bench/cpu_compare.sh [THREADS] [STEPS] [FLOW] [REPS]     (defaults 1 1000 1000 3)
#
# Needs what compare.sh needs (liggghts, openmpi-bin, target/release/rigd, PEER_DIR: the
# LIGGGHTS peer bench folder, default ../shared/bench/liggghts-peer beside the repository).
# Prints one line per repetition and the median ratio rigd/LIGGGHTS per phase.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/../.." && pwd)"
T="${1:-1}"; S="${2:-1000}"; F="${3:-1000}"; REPS="${4:-3}"; R="${RELAX:-200}"; N="${N:-10000}"
PEER_DIR="${PEER_DIR:-$ROOT/../shared/bench/liggghts-peer}"
[ -f "$PEER_DIR/in.bench" ] || { echo "cpu_compare.sh: no LIGGGHTS peer bench at $PEER_DIR (no in.bench): set PEER_DIR to its folder" >&2; exit 1; }
BED="${BED:-/tmp/dempeer/run/bed_$N.data}"
RIGD="${RIGD:-$ROOT/target/release/rigd}"
W="$(mktemp -d /tmp/cpu_compare.XXXXXX)"
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_btl="self,vader" OMPI_MCA_btl_vader_single_copy_mechanism=none
command -v liggghts >/dev/null || { echo "liggghts not found: apt-get install -y liggghts openmpi-bin" >&2; exit 1; }
[ -x "$RIGD" ] || { echo "$RIGD missing: cargo build --release -p rig-daemon" >&2; exit 1; }
[ -s "$BED" ] || { echo "no bed at $BED: run compare.sh once (it settles one)" >&2; exit 1; }
cpu() { awk '{print $2+$3}' "$1"; }
lig() {
  if [ "$T" = 1 ]; then L=(liggghts); else L=(mpirun -np "$T" --bind-to core liggghts); fi
  ( cd "$W" && /usr/bin/time -f "%e %U %S" -o "$W/l.time" "${L[@]}" -in "$PEER_DIR/in.bench" -var DIR "$PEER_DIR" -var N "$N" \
      -var DATA "$BED" -var RELAX "$R" -var STEPS "$1" -var FLOW "$2" -var COH 0 -var CED 0 -log "$W/l.log" -screen /dev/null )
  cpu "$W/l.time"; }
rig() {
  /usr/bin/time -f "%e %U %S" -o "$W/r.time" "$RIGD" sim bench --threads "$T" --bed "$BED" --relax "$R" --steps "$1" --flow "$2" > "$W/r.out"
  cpu "$W/r.time"; }
echo "# cpu_compare N=$N threads=$T relax=$R static=$S flow=$F reps=$REPS load=$(cut -d' ' -f1-3 /proc/loadavg)"
for rep in $(seq 1 "$REPS"); do
  l0=$(lig 0 0); r0=$(rig 0 0); l1=$(lig "$S" 0); r1=$(rig "$S" 0); l2=$(lig "$S" "$F"); r2=$(rig "$S" "$F")
  awk -v n="$N" -v s="$S" -v f="$F" -v l0="$l0" -v l1="$l1" -v l2="$l2" -v r0="$r0" -v r1="$r1" -v r2="$r2" -v T="$T" 'BEGIN{
    ls=n*s/(l1-l0); lf=n*f/(l2-l1); rs=n*s/(r1-r0); rf=n*f/(r2-r1);
    printf "T=%d per-CPU-s pts: liggghts static %.3e flow %.3e | rigd static %.3e flow %.3e | ratio_static=%.2f ratio_flow=%.2f\n", T, ls, lf, rs, rf, rs/ls, rf/lf }'
done | tee "$W/res.txt"
for k in ratio_static ratio_flow; do
  grep -o "$k=[0-9.]*" "$W/res.txt" | cut -d= -f2 | sort -g | awk -v k="$k" '{a[NR]=$1} END{m=(NR%2)?a[(NR+1)/2]:(a[NR/2]+a[NR/2+1])/2; printf "%s median=%.2f min=%.2f max=%.2f n=%d\n", k, m, a[1], a[NR], NR}'
done
rm -rf "$W"
