#!/usr/bin/env bash
# Side-by-side throughput of rigd's DEM engine and LIGGGHTS 3.8.0 on the LIGGGHTS peer case:
# same settled bed, materials, model, dt 3.76e-6 s, static bed and column collapse, 1 and 2
# threads/ranks, interleaved in one run so both see the same load (docs/benchmarks.md).
#
#   PEER_DIR=<liggghts-peer dir> sim-twin/bench/compare.sh [REPS]          (default 3)
#
# Needs: apt-get install -y liggghts openmpi-bin; cargo build --release -p rig-daemon; the peer
# bench folder (run.sh, in.bench): PEER_DIR, default ../shared/bench/liggghts-peer beside the
# repository.
# Env: N=10000 STEPS=5000 FLOW=5000 RELAX=1000 PEER_DIR=<liggghts-peer dir> BED=<data file>
#      RIGD=target/release/rigd WORK=/tmp/dempeer/run
# Every run also prints its CPU efficiency cpu/(threads*wall): below ~0.9 the box was shared
# and the figure is a lower bound. Output: one line per run, then min / median / max per key,
# then the paired ratio rigd / LIGGGHTS per repetition (same rep and thread count).
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/../.." && pwd)"
REPS="${1:-3}"
N="${N:-10000}"; STEPS="${STEPS:-5000}"; FLOW="${FLOW:-5000}"; RELAX="${RELAX:-1000}"
PEER_DIR="${PEER_DIR:-$ROOT/../shared/bench/liggghts-peer}"
[ -f "$PEER_DIR/in.bench" ] || { echo "compare.sh: no LIGGGHTS peer bench at $PEER_DIR (no in.bench): set PEER_DIR to its folder" >&2; exit 1; }
WORK="${WORK:-/tmp/dempeer/run}"
BED="${BED:-$WORK/bed_$N.data}"
RIGD="${RIGD:-$ROOT/target/release/rigd}"
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_btl="self,vader" OMPI_MCA_btl_vader_single_copy_mechanism=none
mkdir -p "$WORK"
command -v liggghts >/dev/null || { echo "liggghts not found: apt-get install -y liggghts openmpi-bin" >&2; exit 1; }
[ -x "$RIGD" ] || { echo "$RIGD missing: cargo build --release -p rig-daemon" >&2; exit 1; }
if [ ! -s "$BED" ]; then
  echo "# no bed at $BED: settling with the peer script (takes minutes)"
  WORK="$WORK" NPS=1 REPS=1 bash "$PEER_DIR/run.sh" "$N" >/dev/null
fi
RES="$WORK/compare_$(date -u +%Y%m%dT%H%M%SZ).txt"
echo "# compare N=$N relax=$RELAX static=$STEPS flow=$FLOW reps=$REPS host=$(hostname) cores=$(nproc) load=$(cut -d' ' -f1-3 /proc/loadavg)"
eff() { awk -v np="$2" '{printf "%.2f", ($2+$3)/(np*$1)}' "$1"; }
for rep in $(seq 1 "$REPS"); do
  for T in 1 2; do
    # LIGGGHTS
    LOG="$WORK/cmp_lig_np${T}_r${rep}.log"
    if [ "$T" = 1 ]; then L=(liggghts); else L=(mpirun -np 2 --bind-to core liggghts); fi
    ( cd "$WORK" && /usr/bin/time -f "%e %U %S" -o "$LOG.time" "${L[@]}" -in "$PEER_DIR/in.bench" -var DIR "$PEER_DIR" -var N "$N" \
        -var DATA "$BED" -var RELAX "$RELAX" -var STEPS "$STEPS" -var FLOW "$FLOW" -var COH 0 -var CED 0 -log "$LOG" -screen /dev/null )
    ts=$(grep '^Loop time of' "$LOG" | sed -n 2p | awk '{print $4}'); tf=$(grep '^Loop time of' "$LOG" | sed -n 3p | awk '{print $4}')
    e=$(eff "$LOG.time" "$T")
    awk -v n="$N" -v s="$STEPS" -v f="$FLOW" -v ts="$ts" -v tf="$tf" -v T="$T" -v e="$e" 'BEGIN{
      printf "liggghts_pts_per_s_%dcore_N%d=%.4g eff=%s\n", T, n, n*s/ts, e;
      printf "liggghts_pts_per_s_%dcore_N%d_flow=%.4g eff=%s\n", T, n, n*f/tf, e }' | tee -a "$RES"
    # rigd
    OUT="$WORK/cmp_rigd_t${T}_r${rep}.txt"
    /usr/bin/time -f "%e %U %S" -o "$OUT.time" "$RIGD" sim bench --threads "$T" --bed "$BED" --relax "$RELAX" --steps "$STEPS" --flow "$FLOW" > "$OUT"
    e=$(eff "$OUT.time" "$T")
    grep '^#' "$OUT" | sed 's/^/  /' >&2 || true
    grep '^rigd_' "$OUT" | sed "s/\$/ eff=$e/" | tee -a "$RES"
  done
done
echo "# summary (min / median / max over $REPS runs; eff = cpu/(threads*wall), < 0.9 means a shared box)"
sed 's/ eff=.*//' "$RES" | awk -F= '{v[$1]=v[$1]" "$2} END{for(k in v) print k, v[k]}' | sort | while read -r key vals; do
  echo "$vals" | tr ' ' '\n' | grep -v '^$' | sort -g | awk -v k="$key" '{a[NR]=$1} END{m=(NR%2)?a[(NR+1)/2]:(a[NR/2]+a[NR/2+1])/2; printf "%s min=%.3g median=%.3g max=%.3g n=%d\n", k, a[1], m, a[NR], NR}'
done
# paired ratios: each rigd figure over the LIGGGHTS figure of the same repetition and thread count
# (run just before it), which cancels most of the slow drift of a shared VM's speed
echo "# paired ratio rigd / LIGGGHTS per repetition (min / median / max)"
sed 's/ eff=.*//' "$RES" | awk -F= '
  /^liggghts_/ { k=$1; sub("liggghts_pts_per_s_", "", k); sub("core", "thread", k); lig[k]=$2; next }
  /^rigd_/     { k=$1; sub("rigd_pts_per_s_", "", k); if (k in lig) print k, $2/lig[k] }' |
  sort -k1,1 -k2g | awk '{v[$1]=v[$1]" "$2} END{for(k in v){n=split(v[k],a," "); m=(n%2)?a[(n+1)/2]:(a[n/2]+a[n/2+1])/2; printf "ratio_%s min=%.3f median=%.3f max=%.3f n=%d\n", k, a[1], m, a[n], n}}' | sort
