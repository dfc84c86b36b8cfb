#!/usr/bin/env bash
# Side-by-side `cuniform bench` of two binaries (e.g. the last release and this build),
# interleaved round by round on one thread so both see the same machine load.
#
#   tools/compare-bench.sh OLD_BINARY NEW_BINARY [ROUNDS] [-- extra bench flags]
#
# Prints each round's median step time and, at the end, the median over rounds and the ratio
# new / old of the medians and of the minima.
set -euo pipefail
old=${1:?old binary}
new=${2:?new binary}
rounds=${3:-10}
shift $(( $# >= 3 ? 3 : $# ))
[ "${1:-}" = "--" ] && shift
flags=("$@")
[ ${#flags[@]} -gt 0 ] || flags=(--controller mppi --samples 5000 --steps 15 --iters 300)
tmp=$(mktemp -d)
for r in $(seq 1 "$rounds"); do
    for b in old new; do
        bin=$old; [ $b = new ] && bin=$new
        RAYON_NUM_THREADS=1 "$bin" bench "${flags[@]}" --json \
            | python3 -c 'import json,sys; print(json.load(sys.stdin)["median_ms"])' >> "$tmp/$b"
    done
    echo "round $r: old $(tail -1 "$tmp/old") ms, new $(tail -1 "$tmp/new") ms"
done
python3 - "$tmp" <<'PY'
import statistics, sys
d = sys.argv[1]
old = [float(x) for x in open(d + "/old")]
new = [float(x) for x in open(d + "/new")]
mo, mn = statistics.median(old), statistics.median(new)
print(f"median over rounds: old {mo:.4f} ms, new {mn:.4f} ms, new/old {mn / mo:.3f}")
print(f"minimum: old {min(old):.4f} ms, new {min(new):.4f} ms, new/old {min(new) / min(old):.3f}")
PY
echo "load: $(cut -d' ' -f1-3 /proc/loadavg)"
