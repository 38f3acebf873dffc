"""The 3x3 figure (the paper's Fig. 2, EXPERIMENTS.md's ``grid3x3-min-distance``) from Python:
mean minimum distance / R versus p for the six selection schemes, with the full 9-player
game as a line, over seeds ``1..=--runs`` of ``scenarios/grid3x3.toml``.

Every run is ``localgames.run`` (the real coordinator and agent processes, the same
``log.bin`` as ``coordinator sweep``'s runs); the figure is drawn with matplotlib. The full
figure is 500 runs (about 6 minutes on 2 cores); ``--runs 2`` is a quick look.

    python3 python/examples/fig2_3x3.py [--runs 20] [--out fig2_3x3.svg] [--dir runs-fig2]
"""

import argparse
from pathlib import Path

import numpy as np

import localgames as lg

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "scenarios" / "grid3x3.toml"
SCHEMES = ["nn", "ce", "jacobian", "hessian", "bf", "cbf"]
PLAYERS = [1, 2, 3, 4]


def metric(run: lg.Run) -> float:
    """The paper's metric: the minimum pairwise distance over the run divided by R."""
    return run.summary["min_distance_normalized"]


def sweep(runs: int, root: Path) -> dict:
    """Mean and standard error of the metric per (method, p); the full game under p = None."""
    jobs = [(m, p) for m in SCHEMES for p in PLAYERS] + [("full", None)]
    out = {}
    for method, p in jobs:
        values = []
        for seed in range(1, runs + 1):
            name = f"{method}-p{p or 'all'}-s{seed}"
            run = lg.run(SCENARIO, method=method, players=p or 1, seed=seed,
                         out=root / name, force=True)
            values.append(metric(run))
        v = np.array(values)
        out[method, p] = (v.mean(), v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else 0.0)
        print(f"{method:9s} p={p or 'all':>3}  mean min d/R {v.mean():.3f}  ({len(v)} runs)")
    return out


def plot(results: dict, out: Path, runs: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for method in SCHEMES:
        mean = [results[method, p][0] for p in PLAYERS]
        sem = [results[method, p][1] for p in PLAYERS]
        ax.errorbar(PLAYERS, mean, yerr=sem, marker="o", capsize=3, label=method)
    full, full_sem = results["full", None]
    ax.axhline(full, color="black", linestyle="--", label="full game")
    ax.axhspan(full - full_sem, full + full_sem, color="black", alpha=0.08)
    ax.set_xlabel("p (other players per local game)")
    ax.set_ylabel("mean min distance / R")
    ax.set_xticks(PLAYERS)
    ax.set_title(f"3x3 grid, {runs} seeds")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out)
    print(f"wrote {out}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20, help="seeds 1..=RUNS per (method, p)")
    ap.add_argument("--out", type=Path, default=Path("fig2_3x3.svg"))
    ap.add_argument("--dir", type=Path, default=Path("runs-fig2"), help="the run directories")
    args = ap.parse_args()
    plot(sweep(args.runs, args.dir), args.out, args.runs)


if __name__ == "__main__":
    main()
