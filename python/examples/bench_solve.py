"""A warm 5-player double-integrator solve called from Python and from Rust, side by side.

The same receding-horizon loop on both sides (``game_spec.receding_horizon`` here, planner's
``planner/examples/game_stdio.rs --bench`` in Rust): 5 robots on a circle of 1.5 m swapping
to the antipodes, the shipped weights, mu = 1000, R = 0.6 m, T = 20, dt = 0.1; every tick
solved warm from the previous solution shifted, the next state the plan's step 1 plus a
fixed disturbance. The two sides solve the same problems bit for bit (the test suite checks
it), so the difference is the cost of the call from Python: converting and copying ``x0`` and
the goals, the in-place solution, the GIL released around the solve (printed on its own:
the wall time of each call minus the solver's own clock, ``Solution.elapsed``). The warm solves (every
tick but the first of each loop) are timed; the rounds alternate Rust and Python.

    python3 python/examples/bench_solve.py [--ticks 60] [--reps 10] [--rounds 3]
"""

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

import localgames as lg
from game_spec import DI_WEIGHTS, circle, receding_horizon, run_stdio, spec

REPO = Path(__file__).resolve().parents[2]


def rust_exe(given):
    if given:
        return Path(given)
    cargo = shutil.which("cargo") or sys.exit("no cargo: pass --rust-bin")
    subprocess.run([cargo, "build", "--release", "-q", "-p", "planner", "--example", "game_stdio"],
                   cwd=REPO, check=True, env={**os.environ, "CARGO_BUILD_JOBS": "1"})
    return REPO / "target" / "release" / "examples" / "game_stdio"


def python_times(ticks, reps, overhead):
    """The wall times of the warm solves called from Python; appends to ``overhead`` what
    each call cost beyond the solve itself (the wall time minus the solver's own clock)."""
    game = lg.Game("double_integrator", 5, 20, 0.1, DI_WEIGHTS, 1000.0, 0.6)
    x0, goals = circle(5, 4)
    out = []

    def record(k, sol, ns):
        if k > 0:
            out.append(ns)
            overhead.append(ns - sol.elapsed * 1e9)

    for _ in range(reps):
        receding_horizon(game, x0, goals, ticks, record)
    return out


def stats(ns):
    a = np.array(ns, dtype=np.float64) / 1e3
    return np.median(a), np.percentile(a, 99)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=60)
    ap.add_argument("--reps", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--rust-bin", help="planner's game_stdio example [default: build it]")
    args = ap.parse_args()
    exe = rust_exe(args.rust_bin)
    x0, goals = circle(5, 4)
    text = spec("double_integrator", 0.1, 5, 20, args.ticks, DI_WEIGHTS, 1000.0, 0.6, x0, goals)
    rust, py, overhead = [], [], []
    for _ in range(args.rounds):
        out = run_stdio(exe, text, "--bench", str(args.reps))
        rust.extend(int(v) for v in out.split())
        py.extend(python_times(args.ticks, args.reps, overhead))
    (rm, r99), (pm, p99) = stats(rust), stats(py)
    load = os.getloadavg()
    print(f"warm 5-player double-integrator solve, {len(rust)} solves per side, "
          f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print(f"  Rust    median {rm:8.1f} us   p99 {r99:8.1f} us")
    print(f"  Python  median {pm:8.1f} us   p99 {p99:8.1f} us")
    print(f"  ratio   median {pm / rm:8.3f}      p99 {p99 / r99:8.3f}")
    om, o99 = stats(overhead)
    print(f"  the call from Python beyond the solve: median {om:.2f} us, p99 {o99:.2f} us")


if __name__ == "__main__":
    main()
