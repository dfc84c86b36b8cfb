#!/usr/bin/env bash
# A car the project has never seen, end to end: `cuniform prepare` on its vehicle file, then
# CU-MPPI with the prepared bank to goal poses the paper does not use, 10 seeds each, and the
# same bank refused by another vehicle's config. Prints the prepare time and successes per goal.
#
#   tools/new-vehicle-check.sh VEHICLE.toml OUT_DIR [GOAL ...]
#
# Goals are X,Y,YAW_DEG; the defaults are one ahead-left and one behind the start.
set -euo pipefail
vehicle=${1:?vehicle file}
out=${2:?output folder}
shift 2
goals=("$@")
[ ${#goals[@]} -gt 0 ] || goals=("5,3,90" "-3,0,180")
bin=${CUNIFORM:-target/release/cuniform}

start=$(date +%s.%N)
"$bin" prepare --config "$vehicle" --out "$out" --json > "$out.prepare.json"
end=$(date +%s.%N)
printf 'prepare: %.1f s (prepare.json total_s %s)\n' "$(echo "$end - $start" | bc)" \
    "$(grep -o '"total_s": [0-9.]*' "$out/prepare.json" | cut -d' ' -f2)"

for g in "${goals[@]}"; do
    ok=0
    for seed in $(seq 0 9); do
        r=$("$bin" run --config "$vehicle" --bank "$out/bank.cuntraj" --controller cu_mppi \
            --goal "$g" --goal-tolerance 0.3 --heading-tolerance 20 --time-limit 30 \
            --seed "$seed" --out "$out/run-${g//,/_}-$seed.png" --json)
        if echo "$r" | grep -q '"outcome":"success"'; then ok=$((ok + 1)); fi
    done
    echo "goal $g: $ok/10 successes"
done

# The same bank with the paper's car must be refused (exit 2, naming both vehicles).
if "$bin" run --config ks --bank "$out/bank.cuntraj" --controller cu_mppi --goal 2,0,0 \
    --out "$out/mismatch.png" 2> "$out/mismatch.err"; then
    echo "ERROR: the bank was accepted for another vehicle"; exit 1
else
    echo "other vehicle: refused ($(head -c 200 "$out/mismatch.err"))"
fi
