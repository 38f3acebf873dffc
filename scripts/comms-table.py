#!/usr/bin/env python3
"""The table of EXPERIMENTS.md "Decentralized information" from the results.csv of the
sweeps written by scripts/comms-sweep.sh (and of delay variants, directories delay1/delay2): per method and variant, over the runs (seeds),
mean +- std of the continuous-time colliding pairs and of the continuous-time min distance / R,
mean time to goal (runs where every robot arrived), mean goals reached, and failed runs."""
import csv
import statistics
import sys
from pathlib import Path

VARIANTS = [("global", "global"), ("drop0", "broadcast, drop 0"),
            ("drop10", "broadcast, drop 10 %"), ("drop30", "broadcast, drop 30 %"),
            ("delay1", "broadcast, delay 1 tick"), ("delay2", "broadcast, delay 2 ticks"),
            ("drop30p", "broadcast, drop 30 %, predict"),
            ("delay1p", "broadcast, delay 1 tick, predict"),
            ("delay2p", "broadcast, delay 2 ticks, predict")]


def ms(xs, fmt):
    if not xs:
        return "-"
    sd = statistics.stdev(xs) if len(xs) > 1 else 0.0
    return f"{format(statistics.mean(xs), fmt)} ± {format(sd, fmt)}"


def main():
    # Every directory given (default sweeps/comms) is searched for the variants' sweeps.
    outs = [Path(a) for a in sys.argv[1:]] or [Path("sweeps/comms")]
    rows = {}
    for out in outs:
        for v, _ in VARIANTS:
            p = out / v / "results.csv"
            if p.exists():
                for r in csv.DictReader(open(p)):
                    rows.setdefault((r["method"], v), []).append(r)
    methods = sorted({m for m, _ in rows}, key=lambda m: ["nn", "ce", "jacobian", "hessian", "bf", "cbf"].index(m)
                     if m in ["nn", "ce", "jacobian", "hessian", "bf", "cbf"] else 99)
    print("| method | comms | runs | collisions (ct pairs) | min d/R (ct) | time to goal s | goals reached | all reached |")
    print("|---|---|---|---|---|---|---|---|")
    for m in methods:
        for v, label in VARIANTS:
            rs = [r for r in rows.get((m, v), []) if r["status"] == "ok"]
            failed = len(rows.get((m, v), [])) - len(rs)
            if not rs and not failed:
                continue
            col = [float(r["ct_collisions"]) for r in rs]
            dmin = [float(r["ct_min_distance_normalized"]) for r in rs]
            ttg = [float(r["time_to_goal_s"]) for r in rs if r["time_to_goal_s"]]
            goals = [float(r["goals_reached"]) for r in rs]
            robots = rs[0]["robots"] if rs else "?"
            allr = sum(r["all_reached"] == "true" for r in rs)
            fail = f" ({failed} failed)" if failed else ""
            print(f"| {m} | {label} | {len(rs)}{fail} | {ms(col, '.2f')} | {ms(dmin, '.3f')} | "
                  f"{ms(ttg, '.2f')} | {statistics.mean(goals) if goals else 0:.2f} / {robots} | {allr} / {len(rs)} |")


if __name__ == "__main__":
    main()
