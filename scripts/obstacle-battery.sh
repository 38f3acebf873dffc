#!/usr/bin/env bash
# The obstacle battery of issue 27: generated corridors (gap 1.5-3 m, 5-15 robots each way),
# doorways and pillar rooms at several seeds, each with its obstacle-free twin
# (--no-obstacles), run with the shipped settings; prints one markdown table row per run
# (pairs and contacts in continuous time, robots at goal, stuck robots and the longest stop,
# time of the last arrival, and the twin's).
# Usage: scripts/obstacle-battery.sh BIN_DIR OUT_DIR [SEEDS]   (SEEDS default "1 2 3 4 5")
set -euo pipefail
bin=$1
out=$2
seeds=${3:-1 2 3 4 5}
mkdir -p "$out"
digest() {
    python3 - "$1/summary.json" "$2/summary.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1])); b = json.load(open(sys.argv[2]))
def last(x):
    t = [a['first_reached_tick'] for a in x['agents'] if a['first_reached_tick'] is not None]
    return max(t) * 0.1 if len(t) == x['robots'] else float('nan')
o = s.get('obstacles') or {}; st = s.get('stuck') or {}
print(f"| {s['robots']} | {s['continuous']['collisions']} | {o.get('contacts')} | "
      f"{o.get('min_clearance', float('nan')):.3f} | {s['goals_reached']}/{s['robots']} | "
      f"{st.get('robots')} | {st.get('longest_s', 0):.1f} | {last(s):.1f} | {last(b):.1f} |")
PY
}
case_() {
    local tag=$1
    shift
    for seed in $seeds; do
        for twin in "" --no-obstacles; do
            "$bin/coordinator" generate "$@" --seed "$seed" $twin --out "$out/$tag-s$seed$twin.toml" >/dev/null
            "$bin/coordinator" run "$out/$tag-s$seed$twin.toml" --quiet --agent-bin "$bin/agent" \
                --out "$out/$tag-s$seed$twin" --force >/dev/null 2>&1 || true
        done
        printf '| %s | %s ' "$tag" "$seed"
        digest "$out/$tag-s$seed" "$out/$tag-s$seed--no-obstacles"
    done
}
echo "| scene | seed | robots | pairs | contacts | min clearance (m) | at goal | stuck robots | longest stuck (s) | last at goal (s) | without obstacles (s) |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
for gap in ${GAPS:-1.5 2 3}; do
    for n in ${NS:-5 10 15}; do
        case_ "corridor-g$gap-n$n" corridor --n "$n" --gap "$gap"
    done
done
for n in ${DOOR_NS:-10 20}; do
    case_ "doorway-n$n" doorway --n "$n"
done
case_ pillars-n50 pillars --n 50
