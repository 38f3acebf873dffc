#!/usr/bin/env python3
"""For runs with a killed robot: which live robots missed their goal, and what holds them off:
the dead robot closer to that goal than the filter's safety.radius (physically blocked: no
robot may stop there), or closer than the game's repulsion radius cost.radius (held off by the
collision penalty of eq. costex), or neither.

Usage: scripts/kill-blocked.py RUN_DIR...   (needs `coordinator export` on PATH or $C)
"""
import csv, math, os, subprocess, sys, tempfile, tomllib

C = os.environ.get("C", os.path.join(os.path.dirname(__file__), "..", "target", "release", "coordinator"))

for run in sys.argv[1:]:
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "t.csv")
        subprocess.run([C, "export", run, "--out", out], capture_output=True, check=True)
        rows = list(csv.DictReader(open(out)))
    sc = tomllib.load(open(os.path.join(run, "scenario.toml"), "rb"))
    goals = sc["robots"]["goal"]
    radius = sc["cost"]["radius"]
    safety = sc.get("safety", {}).get("radius", 0.25)
    tol = sc.get("sim", {}).get("goal_tolerance", 0.1)
    last = max(int(r["tick"]) for r in rows)
    fin = {int(r["robot"]): r for r in rows if int(r["tick"]) == last}
    dead = sorted({int(r["robot"]) for r in rows if r["status"] == "dead"})
    missed = []
    for i, r in sorted(fin.items()):
        if i in dead:
            continue
        d = math.hypot(float(r["x"]) - goals[i][0], float(r["y"]) - goals[i][1])
        if d > tol:
            block = min(
                (math.hypot(float(fin[k]["x"]) - goals[i][0], float(fin[k]["y"]) - goals[i][1]), k)
                for k in dead
            ) if dead else (math.inf, None)
            missed.append(f"robot {i} {d:.2f} m short, dead robot {block[1]} {block[0]:.2f} m from its goal"
                          + (" (physically blocked)" if block[0] < safety
                             else " (held off by cost.radius)" if block[0] < radius else " (not blocked)"))
    print(f"{os.path.basename(run.rstrip('/'))}: dead {dead}; " + ("; ".join(missed) if missed else "every live robot at its goal"))
