#!/usr/bin/env bash
# Issue 23, item 2: the cost of `coordinator run --live` in lockstep, measured side by side.
# Interleaved runs of one scenario: plain, --live with no client, --live with a headless
# client subscribed to every channel (tests/examples/live_client.rs, at nice CLIENT_NICE so
# that the viewer's own CPU is not counted against the coordinator unless asked: default 0).
# Per run: process wall time, summary wall_time_s, the tick loop from timings.bin
# (tests/examples/tick_loop.rs), and whether log.bin equals the plain run's; then medians.
# Usage: scripts/live-overhead.sh [RUNS] [SCENARIO]   (default 9 scenarios/grid5x5.toml; say
#        the load: `uptime` is printed before and after). Needs
#        cargo build --release -p lab -p agent && cargo build --release -p localgames-tests --examples
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
runs=${1:-9}
scenario=${2:-$root/scenarios/grid5x5.toml}
C=${C:-$root/target/release/coordinator}
CL=$root/target/release/examples/live_client
TL=$root/target/release/examples/tick_loop
port=${PORT:-8799}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
uptime
for i in $(seq 1 "$runs"); do
    for mode in plain live client; do
        extra=()
        [ "$mode" != plain ] && extra=(--live "127.0.0.1:$port")
        cpid=""
        if [ "$mode" = client ]; then
            nice -n "${CLIENT_NICE:-0}" "$CL" "127.0.0.1:$port" > "$tmp/client.txt" 2>&1 &
            cpid=$!
        fi
        s=$(date +%s.%N)
        "$C" run "$scenario" --quiet --out "$tmp/$mode" --force "${extra[@]}" > /dev/null 2> "$tmp/$mode.err"
        e=$(date +%s.%N)
        [ -n "$cpid" ] && wait "$cpid"
        w=$(python3 -c "import json; print(round(json.load(open('$tmp/$mode/summary.json'))['wall_time_s'], 3))")
        t=$("$TL" "$tmp/$mode" | awk '{print $6}')
        same=""
        if [ "$mode" != plain ]; then
            cmp -s "$tmp/plain/log.bin" "$tmp/$mode/log.bin" && same=log=same || same=log=DIFFERS
        fi
        echo "$i $mode $(python3 -c "print(f'{$e - $s:.3f}')") $w $t $same"
    done
done | tee "$tmp/rows.txt"
uptime
python3 - "$tmp/rows.txt" <<'PY'
import statistics as st, sys
rows = [l.split() for l in open(sys.argv[1]) if l.split()]
for col, name in [(2, "process wall"), (3, "summary wall"), (4, "tick loop")]:
    m = {k: st.median(float(r[col]) for r in rows if r[1] == k) for k in ("plain", "live", "client")}
    print(f"{name:13s} median plain {m['plain']:.3f} s, --live {m['live']:.3f} s "
          f"({100 * (m['live'] / m['plain'] - 1):+.1f} %), --live + client {m['client']:.3f} s "
          f"({100 * (m['client'] / m['plain'] - 1):+.1f} %)")
print(len(rows) // 3, "runs per mode;", sum("DIFFERS" in " ".join(r) for r in rows), "log.bin differing from the plain run's")
PY
