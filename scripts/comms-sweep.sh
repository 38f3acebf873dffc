#!/usr/bin/env bash
# Issue 14, item 3: how the selection schemes degrade when the agents know the others only
# from lossy broadcasts. 5x5 grid, p = 2, 20 seeds; global mode (the reference) and
# `[comms] mode = "broadcast"` (delay 0, unlimited radius) with drop 0, 10 and 30 %.
# Usage: scripts/comms-sweep.sh [OUT_DIR]   (env: C = coordinator binary, METHODS, RUNS, JOBS;
#        DELAYS="1 2" adds variants delay<d>: broadcast, drop 0, delay_ticks = d)
# Writes OUT_DIR/<variant>/ (a `coordinator sweep` directory each) and prints the table of
# EXPERIMENTS.md ("Decentralized information") from their results.csv.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-sweeps/comms}
C=${C:-$root/target/release/coordinator}
methods=${METHODS:-nn,ce,jacobian,hessian,bf,cbf}
runs=${RUNS:-20}
jobs=${JOBS:-2}
mkdir -p "$out/scenarios"
for v in global drop0 drop10 drop30; do
    f="$out/scenarios/grid5x5_$v.toml"
    sed "s/^name = \"grid5x5\"/name = \"grid5x5_$v\"/" "$root/scenarios/grid5x5.toml" > "$f"
    case $v in
        global) ;;
        drop0) printf '\n[comms]\nmode = "broadcast"\ndrop = 0.0\n' >> "$f" ;;
        drop10) printf '\n[comms]\nmode = "broadcast"\ndrop = 0.1\n' >> "$f" ;;
        drop30) printf '\n[comms]\nmode = "broadcast"\ndrop = 0.3\n' >> "$f" ;;
    esac
    "$C" sweep "$f" --methods "$methods" --players 2 --runs "$runs" --jobs "$jobs" \
        --no-plot --quiet --out "$out/$v"
done
for d in ${DELAYS:-}; do
    f="$out/scenarios/grid5x5_delay$d.toml"
    sed "s/^name = \"grid5x5\"/name = \"grid5x5_delay$d\"/" "$root/scenarios/grid5x5.toml" > "$f"
    printf '\n[comms]\nmode = "broadcast"\ndelay_ticks = %s\n' "$d" >> "$f"
    "$C" sweep "$f" --methods "$methods" --players 2 --runs "$runs" --jobs "$jobs" \
        --no-plot --quiet --out "$out/delay$d"
done
python3 "$root/scripts/comms-table.py" "$out"
