#!/usr/bin/env bash
# The safety battery of issue 21: many scenes with the shipped settings, no per-scene tuning,
# one markdown table row per run (from its summary.json) and a final summary line.
# Heavy (hours on a 2-core machine): never run in CI; rerun parts with the variables below.
#
# Usage: scripts/safety-battery.sh [OUT_DIR]        (default runs/safety-battery)
#   writes OUT_DIR/scenes/*.toml (coordinator generate), OUT_DIR/runs/<tag>/ (one run each,
#   replaced with --force on a rerun) and <tag>.stdout/.stderr/.rc next to them.
# Environment (each a space-separated list; defaults = the whole battery):
#   FAMILIES  grid10 grid16 circle box quad4 quad3 kill5 qkill
#               grid10  scenarios/grid10x10.toml, run --seed S            (SEEDS 1..10)
#               grid16  scenarios/grid16x16.toml, run --seed S            (SEEDS 1..10)
#               circle  antipodal circle, neighbours 0.8 m apart, N in CIRCLE_N (16 32 64 128),
#                       jitter in CIRCLE_JITTER (0 0.02) m                (SEEDS 1)
#               box     random permutation in a box, N in BOX_N (50 100 200), density in
#                       BOX_DENSITY (0.5 1.0) robots/m^2                  (SEEDS 1..5)
#               quad4   4x4x4 quadrotor grid                               (SEEDS 1..3)
#               quad3   scenarios/grid3x3x3_safe.toml, run --seed S            (SEEDS 1..5)
#               kill5   scenarios/grid5x5_safe.toml, robot K killed at tick 5, K in KILL (0..24)
#                                                                          (SEEDS 1)
#               qkill   scenarios/grid3x3x3_safe.toml, robot K killed at tick 5, K in QKILL
#                       (0 4 13 22 26: corners, a face centre, the middle)  (SEEDS 1)
#   SEEDS     overrides the seeds of every family chosen
#   JOBS      runs at once (default 1: the runs' timings are only comparable one at a time)
#   C         the coordinator binary (default target/release/coordinator of this checkout)
#   DRY_RUN=1 only generates the scenes and prints the planned runs (tag, run arguments)
# Example: FAMILIES="circle box" CIRCLE_N=16 CIRCLE_JITTER=0 BOX_N=50 BOX_DENSITY=0.5 SEEDS=1 \
#          scripts/safety-battery.sh /tmp/battery
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-runs/safety-battery}
C=${C:-$root/target/release/coordinator}
families=${FAMILIES:-grid10 grid16 circle box quad4 quad3 kill5 qkill}
jobs_max=${JOBS:-1}
[ -x "$C" ] || { echo "safety-battery: $C not found: cargo build --release first" >&2; exit 1; }
case $jobs_max in '' | *[!0-9]* | 0) echo "safety-battery: JOBS must be a positive integer" >&2; exit 1 ;; esac
mkdir -p "$out/scenes" "$out/runs"
plan=$out/plan.txt
: > "$plan"

seeds() { echo "${SEEDS:-$1}"; }
gen() { "$C" generate "$@" > /dev/null; }
# One planned run: its tag, then the arguments of `coordinator run` after `run`.
add() { echo "$*" >> "$plan"; }

for family in $families; do
    case $family in
    grid10 | grid16)
        file=$root/scenarios/grid10x10.toml
        [ "$family" = grid16 ] && file=$root/scenarios/grid16x16.toml
        for s in $(seeds "$(seq 1 10)"); do add "$family-s$s $file --seed $s"; done ;;
    circle)
        for n in ${CIRCLE_N:-16 32 64 128}; do
            for j in ${CIRCLE_JITTER:-0 0.02}; do
                for s in $(seeds 1); do
                    f=$out/scenes/circle$n-j$j-s$s.toml
                    gen circle --n "$n" --spacing 0.8 --jitter "$j" --seed "$s" --out "$f"
                    add "circle$n-j$j-s$s $f --seed $s"
                done
            done
        done ;;
    box)
        for n in ${BOX_N:-50 100 200}; do
            for d in ${BOX_DENSITY:-0.5 1.0}; do
                for s in $(seeds "$(seq 1 5)"); do
                    f=$out/scenes/box$n-d$d-s$s.toml
                    gen box --n "$n" --density "$d" --seed "$s" --out "$f"
                    add "box$n-d$d-s$s $f --seed $s"
                done
            done
        done ;;
    quad4)
        for s in $(seeds "$(seq 1 3)"); do
            f=$out/scenes/quad4x4x4-s$s.toml
            gen grid --size 4x4x4 --model quadrotor --seed "$s" --out "$f"
            add "quad4-s$s $f --seed $s"
        done ;;
    quad3)
        for s in $(seeds "$(seq 1 5)"); do add "quad3-s$s $root/scenarios/grid3x3x3_safe.toml --seed $s"; done ;;
    qkill)
        for k in ${QKILL:-0 4 13 22 26}; do
            for s in $(seeds 1); do
                add "qkill-k$k-s$s $root/scenarios/grid3x3x3_safe.toml --seed $s --kill-agent $k --at-tick 5"
            done
        done ;;
    kill5)
        for k in ${KILL:-$(seq 0 24)}; do
            for s in $(seeds 1); do
                add "kill5-k$k-s$s $root/scenarios/grid5x5_safe.toml --seed $s --kill-agent $k --at-tick 5"
            done
        done ;;
    *) echo "safety-battery: unknown family $family (grid10 grid16 circle box quad4 quad3 kill5 qkill)" >&2; exit 1 ;;
    esac
done

total=$(wc -l < "$plan")
if [ "${DRY_RUN:-0}" = 1 ]; then cat "$plan"; echo "safety-battery: $total runs planned" >&2; exit 0; fi
# Runs one planned line; never fails (its exit code goes to <tag>.rc), so that one bad run
# does not stop the battery.
run_one() {
    local tag=$1 file=$2
    shift 2
    local dir=$out/runs/$tag rc=0 t0=$SECONDS
    "$C" run "$file" --quiet --force --out "$dir" "$@" > "$dir.stdout" 2> "$dir.stderr" || rc=$?
    echo "$rc" > "$dir.rc"
    echo "safety-battery: $tag: exit $rc, $((SECONDS - t0)) s" >&2
}
i=0
while read -r line; do
    i=$((i + 1))
    echo "safety-battery: [$i/$total] ${line%% *}" >&2
    # shellcheck disable=SC2086 # the plan's words are the arguments
    if [ "$jobs_max" -eq 1 ]; then run_one $line; else
        while [ "$(jobs -rp | wc -l)" -ge "$jobs_max" ]; do wait -n || true; done
        run_one $line &
    fi
done < "$plan"
wait

python3 - "$out" "$plan" <<'PY'
import json, os, sys

out, plan = sys.argv[1], sys.argv[2]
tags = [line.split()[0] for line in open(plan) if line.strip()]
print("| run | robots | goals | ticks | end | colliding pairs | min dist (m) | max_iterations % "
      "| line_search_stalled % | filter infeasible | wall (s) | exit |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|")
tot = dict(runs=0, failed=0, colliding_runs=0, pairs=0, all_reached=0, agent_ticks=0,
           max_it=0, stalled=0, infeasible=0, filtered=0, wall=0.0)
worst = float("inf")
for tag in tags:
    d = os.path.join(out, "runs", tag)
    rc = open(d + ".rc").read().strip() if os.path.exists(d + ".rc") else "?"
    tot["runs"] += 1
    try:
        s = json.load(open(os.path.join(d, "summary.json")))
    except (OSError, ValueError):
        tot["failed"] += 1
        print(f"| {tag} | | | | no summary.json | | | | | | | {rc} |")
        continue
    if rc != "0":
        tot["failed"] += 1
    c = s.get("continuous") or {}
    pairs = c.get("collisions", s["collisions"])
    dmin = c.get("min_distance", s["min_distance"])
    st = s.get("statuses", {})
    ticks_all = sum(st.values()) or 1
    mi, ls = st.get("max_iterations", 0), st.get("line_search_stalled", 0)
    f = s.get("filter")
    infeasible = "-" if f is None else str(f["infeasible"])
    if f is not None:
        tot["infeasible"] += f["infeasible"]
        tot["filtered"] += f["unchanged"] + f["modified"] + f["infeasible"]
    tot["colliding_runs"] += pairs > 0
    tot["pairs"] += pairs
    tot["all_reached"] += bool(s["all_reached"])
    tot["agent_ticks"] += ticks_all
    tot["max_it"] += mi
    tot["stalled"] += ls
    tot["wall"] += s["wall_time_s"]
    worst = min(worst, dmin)
    print(f"| {tag} | {s['robots']} | {s['goals_reached']}/{s['robots']} | {s['ticks']} "
          f"| {s['end_reason']} | {pairs} | {dmin:.3f} | {100 * mi / ticks_all:.2f} "
          f"| {100 * ls / ticks_all:.2f} | {infeasible} | {s['wall_time_s']:.1f} | {rc} |")
at = tot["agent_ticks"] or 1
print(f"\n**{tot['runs']} runs**: {tot['colliding_runs']} with collisions "
      f"({tot['pairs']} colliding pairs in continuous time), {tot['all_reached']} with every goal "
      f"reached, worst min distance {worst:.3f} m, max_iterations {100 * tot['max_it'] / at:.2f} % "
      f"and line_search_stalled {100 * tot['stalled'] / at:.2f} % of {tot['agent_ticks']} "
      f"agent-ticks, filter infeasible {tot['infeasible']} of {tot['filtered']}, "
      f"{tot['failed']} failed (exit != 0 or no summary), {tot['wall']:.0f} s of runs.")
PY
