"""The game of planner's ``game_stdio`` example (``planner/examples/game_stdio.rs``), written
from Python: the spec on its stdin, its disturbance, the circle swap of the solve benchmark.
Shared by ``bench_solve.py`` and the bit-for-bit test (``python/tests/test_game.py``).
"""

import subprocess

import numpy as np

# The shipped scenarios' double-integrator weights (grid5x5.toml).
DI_WEIGHTS = dict(q=[1.0, 1.0, 0.1, 0.1], qf=[5.0, 5.0, 1.0, 1.0], r=[0.5, 0.5])


def circle(n_players: int, n: int, radius: float = 1.5, offset: float = 0.1):
    """Starts on a circle, goals at the antipodes (every pair coupled), at rest."""
    x0 = np.zeros((n_players, n))
    goals = np.zeros((n_players, n))
    for i in range(n_players):
        a = 2 * np.pi * i / n_players + offset
        x0[i, :2] = radius * np.cos(a), radius * np.sin(a)
        goals[i, :2] = -x0[i, :2]
    return x0, goals


def disturbance(k: int, n_players: int, n: int) -> np.ndarray:
    """game_stdio's disturbance after tick k: 0.01 * (((7k + 3i + s) mod 5) - 2)."""
    i = np.arange(n_players)[:, None]
    s = np.arange(n)[None, :]
    return 0.01 * ((7 * k + 3 * i + s) % 5 - 2.0)


def hexes(v) -> str:
    """The f64 bits of ``v``, as game_stdio reads and writes them."""
    bits = np.ascontiguousarray(v, dtype=np.float64).ravel().view(np.uint64)
    return " ".join(f"{b:016x}" for b in bits)


def spec(model, dt, n_players, horizon, ticks, weights, mu, radius, x0, goals, bounds=None) -> str:
    """game_stdio's stdin for this game."""
    lines = [
        f"model {model}", f"dt {hexes([dt])}", f"players {n_players}", f"horizon {horizon}",
        f"ticks {ticks}", f"mu {hexes([mu])}", f"radius {hexes([radius])}",
        f"q {hexes(weights['q'])}", f"qf {hexes(weights['qf'])}", f"r {hexes(weights['r'])}",
        f"x0 {hexes(x0)}", f"goals {hexes(goals)}",
    ]
    if bounds is not None:
        lines.append(f"bounds {hexes(bounds[0])} {hexes(bounds[1])}")
    return "\n".join(lines) + "\n"


def run_stdio(exe, text: str, *args: str) -> str:
    """game_stdio's stdout."""
    return subprocess.run([str(exe), *args], input=text, capture_output=True, text=True,
                          check=True).stdout


def receding_horizon(game, x0, goals, ticks, on_solve=None):
    """game_stdio's loop in Python: solve warm in place, next state = plan step 1 plus the
    disturbance, shift. ``on_solve(k, solution, ns)`` sees every solve and its wall time."""
    import time

    sol = None
    x = np.array(x0, dtype=np.float64)
    for k in range(ticks):
        t0 = time.perf_counter_ns()
        sol = game.solve(x, goals, warm=sol)
        ns = time.perf_counter_ns() - t0
        if on_solve is not None:
            on_solve(k, sol, ns)
        x = sol.states[:, 1, :] + disturbance(k, game.n_players, game.state_dim)
        sol.shift()
    return sol
