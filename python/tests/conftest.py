"""Shared fixtures: the repository, the binaries, the Rust reference program, runs.

Under ``CI=true`` (``.ci/run``) a missing binary or tool fails the test instead of skipping
it, so the suite cannot pass without its checks.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
# The helpers shared with the examples (game_spec.py).
sys.path.insert(0, str(REPO / "python" / "examples"))
RELEASE = REPO / "target" / "release"
GRID3X3 = REPO / "scenarios" / "grid3x3.toml"
# Every selection scheme of the paper (the full game is tested in test_run.py).
SCHEMES = ["nn", "ce", "jacobian", "hessian", "bf", "cbf"]
# Short runs: 3x3 robots, 12 ticks (the robots interact from the first ticks on).
TICKS = 12


def need(condition: bool, what: str) -> None:
    """Skip (outside CI) or fail (under CI) unless ``condition``."""
    if condition:
        return
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI: {what}")
    pytest.skip(what)


@pytest.fixture(scope="session")
def bin_dir() -> Path:
    """The directory of the release ``coordinator`` and ``agent``."""
    d = Path(os.environ.get("LOCALGAMES_BIN_DIR", RELEASE))
    need(
        (d / "coordinator").is_file() and (d / "agent").is_file(),
        f"no coordinator and agent in {d} (cargo build --release)",
    )
    return d


@pytest.fixture(scope="session")
def game_stdio() -> Path:
    """The Rust reference program ``planner/examples/game_stdio.rs``, built in release."""
    exe = RELEASE / "examples" / "game_stdio"
    cargo = shutil.which("cargo")
    need(cargo is not None or exe.is_file(), "no cargo to build planner's game_stdio example")
    if cargo is not None:
        subprocess.run(
            [cargo, "build", "--release", "-q", "-p", "planner", "--example", "game_stdio"],
            cwd=REPO,
            check=True,
            env={**os.environ, "CARGO_BUILD_JOBS": os.environ.get("CARGO_BUILD_JOBS", "1")},
        )
    return exe


def cli_run(bin_dir: Path, out: Path, method: str, players: int = 2, seed: int = 1) -> Path:
    """``coordinator run grid3x3.toml`` from the command line."""
    subprocess.run(
        [
            str(bin_dir / "coordinator"), "run", str(GRID3X3), "--quiet",
            "--method", method, "--players", str(players), "--seed", str(seed),
            "--max-ticks", str(TICKS), "--out", str(out),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    return out


@pytest.fixture(scope="session")
def py_runs(bin_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """One run started from Python per scheme (grid3x3, p = 2, seed 1)."""
    import localgames as lg

    root = tmp_path_factory.mktemp("py-runs")
    return {
        m: lg.run(GRID3X3, method=m, players=2, seed=1, max_ticks=TICKS,
                  out=root / m, bin_dir=bin_dir)
        for m in SCHEMES
    }
