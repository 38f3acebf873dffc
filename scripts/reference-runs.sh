#!/usr/bin/env bash
# Byte-identity check of a refactor: runs a fixed set of lockstep scenarios (every selection
# method, several seeds, quadrotors, injected faults) with the binaries in BIN_DIR and prints
# `sha256sum` of every log.bin, plus a hash of summary.json without its wall-clock fields.
# Usage: scripts/reference-runs.sh BIN_DIR OUT_DIR > hashes.txt
#        scripts/reference-runs.sh --compare OLD_BIN_DIR NEW_BIN_DIR OUT_DIR
# The second form runs both builds and exits 1 when any hash differs (a behaviour change).
set -euo pipefail
if [ "${1:-}" = "--compare" ]; then
    self=$0
    mkdir -p "$4"
    "$self" "$2" "$4/old" > "$4/old.txt"
    "$self" "$3" "$4/new" > "$4/new.txt"
    if diff "$4/old.txt" "$4/new.txt"; then
        echo "identical: $(wc -l < "$4/new.txt") runs"
    else
        echo "DIFFERENT (see above)"
        exit 1
    fi
    exit 0
fi
bin=$1
out=$2
root=$(cd "$(dirname "$0")/.." && pwd)
mkdir -p "$out"
run() {
    local tag=$1
    shift
    "$bin/coordinator" run "$@" --quiet --agent-bin "$bin/agent" --out "$out/$tag" >/dev/null
}
for m in nn ce jacobian hessian bf cbf full none; do
    for s in 1 2; do
        run "g3-$m-s$s" "$root/scenarios/grid3x3.toml" --method "$m" --seed "$s"
    done
done
run g3-cbf-p1-s3 "$root/scenarios/grid3x3.toml" --method cbf --players 1 --seed 3
run g3-nn-p3-s4 "$root/scenarios/grid3x3.toml" --method nn --players 3 --seed 4
run g5-cbf-p2 "$root/scenarios/grid5x5.toml" --method cbf --players 2
run g3x3x3-q "$root/scenarios/grid3x3x3.toml" --max-ticks 15
# The safety filters: the planar barrier and the quadrotor's backup set, with a kill.
run g5-safe "$root/scenarios/grid5x5_safe.toml" --max-ticks 40
run q-safe "$root/scenarios/grid3x3x3_safe.toml" --max-ticks 25
run q-safe-kill "$root/scenarios/grid3x3x3_safe.toml" --kill-agent 13 --at-tick 4 --max-ticks 20
run u5 "$root/scenarios/unicycle5x5.toml" --max-ticks 40
run g3-kill "$root/scenarios/grid3x3.toml" --kill-agent 4 --at-tick 5 --max-ticks 30
run q-kill "$root/scenarios/grid3x3x3.toml" --kill-agent 2 --at-tick 3 --max-ticks 10
run g3-slow "$root/scenarios/grid3x3.toml" --slow-agent 2 --slow-ms 400 --deadline-ms 150 --at-tick 3 --fault-ticks 2 --max-ticks 25
run g3-nan "$root/scenarios/grid3x3.toml" --nan-agent 1 --at-tick 4 --fault-ticks 3 --max-ticks 25
cd "$out"
for d in */; do
    d=${d%/}
    log=$(sha256sum "$d/log.bin" | cut -d' ' -f1)
    # summary.json minus the fields that depend on the wall clock or the run id.
    sum=$(python3 - "$d/summary.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
for k in ("latency", "tick_round_trip", "wall_time_s", "run_id", "realtime", "kept_realtime", "compute_cpu"):
    s.pop(k, None)
for a in s.get("agents", []):
    a.pop("latency", None)
    a.pop("compute_cpu", None)
for f in s.get("faults", []):
    for k in ("detection_ms", "detected_unix_ms", "detail"):
        f.pop(k, None)
print(json.dumps(s, sort_keys=True))
PY
)
    echo "$log  $(printf '%s' "$sum" | sha256sum | cut -d' ' -f1)  $d"
done
