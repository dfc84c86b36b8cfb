#!/usr/bin/env bash
# The speed figures of the README's "Speed" section, in one run: the full MPPI step (noise,
# rollouts + cost, weights and update) at K = 5000, T = 15 on one thread for every SIMD path
# and every noise generator, CU-MPPI 2500 + 2500 x 15 with the shipped neural bank, and the
# 1 -> 2 thread speedup at K = 5000, 20 000 and 80 000. Prints one line per run (median and
# p99 wall ms, ns per sample-step and its parts) and the machine's load.
#
#   cargo build --release && tools/bench-speed.sh [ITERS]
#
# CUNIFORM_BIN=path/to/cuniform times another build (e.g. an earlier commit's, for rounds
# interleaved with this one).
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${CUNIFORM_BIN:-target/release/cuniform}
iters=${1:-300}
[[ -x $bin ]] || { echo "build first: cargo build --release" >&2; exit 2; }
line() {
    python3 -c '
import json, sys
r = json.load(sys.stdin)
p = r["parts"]
fused = " fused" if r["fused"] else ""
fused += ", noise in rollout" if r.get("noise_in_rollout") else ""
print("%-44s median %.3f ms  p99 %.3f ms  %.2f ns/sample-step (noise %.2f, rollout+cost %.2f, "
      "update %.2f, select %.2f)  simd %s%s, %s, %d thr, %d rollouts, bank %s" % (
          sys.argv[1], r["median_ms"], r["p99_ms"], r["ns_per_sample_step"], p["noise"],
          p["rollout_cost"], p["update"], p["select"], r["simd"], fused, r["noise_rng"],
          r["threads"], r["rollouts_per_step"], r["bank"]))' "$1"
}
echo "commit $(git rev-parse --short HEAD 2>/dev/null || echo '?'); $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2); load $(cut -d' ' -f1-3 /proc/loadavg)"
# Noise generators: the default xoshiro, Philox (`--fast-noise`) and ARS (`--noise-rng ars`;
# builds before ARS print "not available").
noises=("" "--fast-noise" "--noise-rng ars")
name() { case "$1" in "") echo xoshiro ;; --fast-noise) echo philox ;; *) echo "${1##* }" ;; esac; }
for simd in avx512 avx2 scalar reference; do
    for noise in "${noises[@]}"; do
        if RAYON_NUM_THREADS=1 $bin bench --controller mppi --samples 5000 --steps 15 \
            --iters "$iters" --simd $simd $noise --json >/tmp/bench.$$ 2>/dev/null; then
            line "mppi K=5000 1 thread $simd $(name "$noise")" </tmp/bench.$$
        else
            echo "mppi $simd $(name "$noise"): not available on this CPU or build"
        fi
    done
done
for noise in "${noises[@]}"; do
    if RAYON_NUM_THREADS=1 $bin bench --controller cu_mppi --samples 2500 --cu-samples 2500 \
        --bank neural --bank-size 100000 --iters "$iters" $noise --json >/tmp/bench.$$ 2>/dev/null; then
        line "cu_mppi 2500+2500 neural 1 thread $(name "$noise")" </tmp/bench.$$
    else
        echo "cu_mppi $(name "$noise"): not available in this build"
    fi
done
for k in 5000 20000 80000; do
    for t in 1 2; do
        RAYON_NUM_THREADS=$t $bin bench --controller mppi --samples $k --steps 15 \
            --iters $((iters * 5000 / k + 20)) --fast-noise --json >/tmp/bench.$$
        line "mppi K=$k $t threads philox" </tmp/bench.$$
    done
done
rm -f /tmp/bench.$$
echo "load at the end $(cut -d' ' -f1-3 /proc/loadavg)"
