#!/usr/bin/env bash
# Side-by-side throughput on the twin's scaled hopper (issue 15): rigd's engine (`rigd twin
# bench`) and LIGGGHTS 3.8.0 on the same case exported as a deck (`rigd twin export`, then
# `rigd twin bench --engine liggghts --deck`): the same charge (the lattice rigd fills), meshes,
# motion (vibration and turning wheel), materials, step and settling rule; 1 and 2
# threads/ranks, interleaved per repetition so both see the same load (docs/benchmarks.md).
#
#   sim-twin/bench/twin_compare.sh [REPS]            (default 2)
#
# Needs: apt-get install -y liggghts openmpi-bin; cargo build --release -p rig-daemon.
# Env: TREATMENT=58.33Hz/1.2mm SCALE=3 SHEAR=0.01 DURATION=1 (metering seconds; the 30 s wall
#      time is estimated from the run's cost per step) CHARGE=1000 (g) RIGD=target/release/rigd
#      WORK=/tmp/twin-compare NICE=10 (the niceness both engines run at)
# Output: one line per run (wall, CPU = user+sys of the run and its children, particle-steps
# per second of wall and of CPU, the 30 s estimate, load), then the paired ratio rigd/LIGGGHTS
# of each repetition and thread count. CPU efficiency cpu/(threads*wall) below ~0.9 means the
# machine was shared: the wall figures are then lower bounds and the CPU ones the fairer.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/../.." && pwd)"
REPS="${1:-2}"
TREATMENT="${TREATMENT:-58.33Hz/1.2mm}"
SCALE="${SCALE:-3}"; SHEAR="${SHEAR:-0.01}"; DURATION="${DURATION:-1}"; CHARGE="${CHARGE:-1000}"
NICE="${NICE:-10}"
RIGD="${RIGD:-$ROOT/target/release/rigd}"
WORK="${WORK:-/tmp/twin-compare}"
command -v liggghts >/dev/null || { echo "liggghts not found: apt-get install -y liggghts openmpi-bin" >&2; exit 1; }
[ -x "$RIGD" ] || { echo "$RIGD missing: cargo build --release -p rig-daemon" >&2; exit 1; }
mkdir -p "$WORK"
CASE=(--treatment "$TREATMENT" --scale "$SCALE" --shear-factor "$SHEAR" --duration-s "$DURATION" --charge-g "$CHARGE")
DECK="$WORK/deck"
rm -rf "$DECK"
"$RIGD" twin export --engine liggghts --out "$DECK" "${CASE[@]}" >/dev/null
RES="$WORK/compare_$(date -u +%Y%m%dT%H%M%SZ).txt"
echo "# twin_compare $(date -u +%FT%TZ) host=$(hostname) cores=$(nproc) treatment=$TREATMENT k=$SCALE G=x$SHEAR charge=${CHARGE}g metering=${DURATION}s reps=$REPS nice=$NICE commit=$(git -C "$ROOT" rev-parse --short HEAD 2>/dev/null || echo unknown)" | tee "$RES"
one() { # one ENGINE T REP
  local engine=$1 t=$2 rep=$3 out="$WORK/run_${1}_t${2}_r${3}.txt" load
  load=$(cut -d' ' -f1-3 /proc/loadavg)
  if [ "$engine" = liggghts ]; then
    nice -n "$NICE" "$RIGD" twin bench --engine liggghts --deck "$DECK" --threads "$t" "${CASE[@]}" > "$out"
  else
    nice -n "$NICE" "$RIGD" twin bench --threads "$t" "${CASE[@]}" > "$out"
  fi
  awk -F= -v e="$engine" -v t="$t" -v r="$rep" -v load="$load" '
    /_wall_s_/ {w=$2} /_cpu_s_/ {c=$2} /_pts_per_s_/ {p=$2} /_wall_30s_estimate_s_/ {e30=$2} /^steps=/ {s=$2}
    END { printf "%s threads=%d rep=%d wall_s=%.1f cpu_s=%.1f eff=%.2f pts_per_wall_s=%.4g pts_per_cpu_s=%.4g wall_30s_estimate_s=%.0f steps=%d load=\"%s\"\n",
          e, t, r, w, c, c/(t*w), p, p*w/c, e30, s, load }' "$out" | tee -a "$RES"
}
for rep in $(seq 1 "$REPS"); do
  for T in 1 2; do
    one liggghts "$T" "$rep"
    one rigd "$T" "$rep"
  done
done
echo "# paired ratio rigd / LIGGGHTS (same repetition and thread count): particle-steps per wall second, per CPU second"
awk '
  { for (i = 2; i <= NF; i++) { split($i, kv, "="); v[kv[1]] = kv[2] }
    k = v["threads"] " " v["rep"]
    if ($1 == "liggghts") { lw[k] = v["pts_per_wall_s"]; lc[k] = v["pts_per_cpu_s"] }
    else if ($1 == "rigd" && (k in lw)) printf "ratio threads=%s rep=%s wall=%.2f cpu=%.2f\n", v["threads"], v["rep"], v["pts_per_wall_s"] / lw[k], v["pts_per_cpu_s"] / lc[k] }
' "$RES" | tee -a "$RES"
echo "# results in $RES"
