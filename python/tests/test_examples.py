"""The examples run: the 3x3 figure (one seed) and the Python-versus-Rust solve benchmark
(a short one)."""

import subprocess
import sys

from conftest import REPO

EXAMPLES = REPO / "python" / "examples"


def test_fig2_3x3_draws_the_figure(bin_dir, tmp_path, monkeypatch):
    monkeypatch.setenv("LOCALGAMES_BIN_DIR", str(bin_dir))
    out = tmp_path / "fig.svg"
    text = subprocess.run(
        [sys.executable, str(EXAMPLES / "fig2_3x3.py"), "--runs", "1", "--out", str(out),
         "--dir", str(tmp_path / "runs")],
        check=True, capture_output=True, text=True,
    ).stdout
    assert "full      p=all" in text and out.read_text().lstrip().startswith("<?xml")
    assert len(list((tmp_path / "runs").iterdir())) == 6 * 4 + 1


def test_bench_solve_compares_both_sides(game_stdio):
    text = subprocess.run(
        [sys.executable, str(EXAMPLES / "bench_solve.py"), "--ticks", "6", "--reps", "2",
         "--rounds", "1", "--rust-bin", str(game_stdio)],
        check=True, capture_output=True, text=True,
    ).stdout
    assert "10 solves per side" in text
    assert "Rust    median" in text and "Python  median" in text and "ratio" in text
