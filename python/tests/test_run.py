"""run() starts the real processes: its log.bin is byte-identical to the command line's;
Run.open, Run.summary, Run.to_pandas (the export's columns and values); Scenario; errors."""

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

import localgames as lg
from conftest import GRID3X3, SCHEMES, TICKS, cli_run


@pytest.mark.parametrize("method", SCHEMES)
def test_log_is_byte_identical_to_the_cli(py_runs, bin_dir, tmp_path, method):
    run = py_runs[method]
    cli = cli_run(bin_dir, tmp_path / "cli", method)
    ours = (Path(run.dir) / "log.bin").read_bytes()
    assert len(ours) > 1000
    assert ours == (cli / "log.bin").read_bytes()


def test_full_game_and_another_seed(bin_dir, tmp_path):
    run = lg.run(str(GRID3X3), method="full", seed=3, max_ticks=TICKS, out=tmp_path / "py", bin_dir=bin_dir)
    cli = cli_run(bin_dir, tmp_path / "cli", "full", players=2, seed=3)
    assert (Path(run.dir) / "log.bin").read_bytes() == (cli / "log.bin").read_bytes()
    assert run.summary["players"] == 8 and run.summary["seed"] == 3


def test_a_changed_run_differs(py_runs):
    """The byte comparison can fail: two methods give different logs."""
    a = (Path(py_runs["nn"].dir) / "log.bin").read_bytes()
    b = (Path(py_runs["cbf"].dir) / "log.bin").read_bytes()
    assert a != b


def test_summary_and_arrays(py_runs):
    run = py_runs["cbf"]
    s = run.summary
    assert s["robots"] == 9 and s["ticks"] == TICKS == run.n_ticks
    assert s["method"] == "cbf" and s["players"] == 2
    assert run.states.shape == (TICKS, 9, 4) and run.controls.shape == (TICKS, 9, 2)
    assert not run.truncated and run.dt == 0.1
    np.testing.assert_array_equal(run.states[0], run.scenario.starts())
    again = lg.Run.open(run.dir)
    np.testing.assert_array_equal(again.states, run.states)


def test_plans_are_the_agents_and_start_with_the_applied_control(py_runs):
    run = py_runs["cbf"]
    plans = run.plans
    horizon = run.scenario.game().horizon
    assert plans.shape == (run.n_ticks, 9, horizon, 2)
    checked = 0
    for k in range(run.n_ticks):
        for r in range(9):
            a = run.agent(k, r)
            assert len(a["plan"]) in (0, horizon * 2)
            if a["plan"]:
                np.testing.assert_array_equal(plans[k, r].ravel(), a["plan"])
                if a["filter"] == "off" and not a["clipped"]:
                    np.testing.assert_array_equal(plans[k, r, 0], run.controls[k, r])
                    checked += 1
            else:
                assert np.isnan(plans[k, r]).all()
    assert checked > 50


def test_to_pandas_equals_the_export(py_runs, bin_dir, tmp_path):
    run = py_runs["ce"]
    df = run.to_pandas()
    csv = tmp_path / "t.csv"
    jsonl = tmp_path / "t.jsonl"
    for fmt, out in (("csv", csv), ("jsonl", jsonl)):
        subprocess.run([str(bin_dir / "coordinator"), "export", str(run.dir), "--format", fmt, "--out", str(out)],
                       check=True, stdout=subprocess.DEVNULL)
    header = csv.read_text().splitlines()[0].split(",")
    assert list(df.columns) == header
    # A record per (tick, robot), then each robot's final state (status "end").
    assert len(df) == (TICKS + 1) * 9
    assert list(df.status[-9:]) == ["end"] * 9 and df.ux[-9:].isna().all()
    records = [json.loads(line) for line in jsonl.read_text().splitlines()]
    assert len(records) == len(df)
    for row, rec in zip(df.to_dict("records"), records):
        # JSON lines carry the agent's plan as well.
        assert sorted(rec) == sorted(header + ["plan"])
        for col in header:
            if rec[col] is None:  # JSON's NaN
                assert np.isnan(row[col]), col
            else:
                assert row[col] == rec[col], col


def test_default_out_is_the_cli_default(bin_dir, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sc = lg.Scenario.load(GRID3X3)
    run = lg.run(sc, method="nn", players=1, max_ticks=2, bin_dir=bin_dir)
    assert Path(run.dir) == tmp_path / "runs" / "grid3x3-nn-p1-s1"
    assert (Path(run.dir) / "log.bin").is_file()


@pytest.mark.parametrize("kwargs,field", [
    (dict(method="closest"), "method"),
    (dict(players=0), "planning.players"),
    (dict(max_ticks=0), "sim.max_ticks"),
])
def test_bad_run_names_the_field(bin_dir, tmp_path, kwargs, field):
    with pytest.raises(ValueError, match=f"field `{field}`"):
        lg.run(GRID3X3, out=tmp_path / "r", bin_dir=bin_dir, **kwargs)
    assert not (tmp_path / "r").exists()


def test_failed_run_raises_the_cli_message(bin_dir, tmp_path):
    with pytest.raises(lg.RunError, match="agent executable not found at /nonexistent") as e:
        lg.run(GRID3X3, max_ticks=2, out=tmp_path / "r", bin_dir=bin_dir, args=["--agent-bin", "/nonexistent"])
    assert e.value.exit_code == 1


def test_missing_things_raise_oserror(tmp_path):
    with pytest.raises(OSError, match="no coordinator executable"):
        lg.run(GRID3X3, bin_dir=tmp_path)
    with pytest.raises(OSError):
        lg.Run.open(tmp_path)
    with pytest.raises(OSError):
        lg.Scenario.load(tmp_path / "missing.toml")


def test_scenario(tmp_path):
    sc = lg.Scenario.load(GRID3X3)
    assert (sc.name, sc.n_robots, sc.model, sc.method, sc.players) == ("grid3x3", 9, "double_integrator", "cbf", 2)
    assert sc.starts().shape == (9, 4) and sc.goals().shape == (9, 4)
    assert sorted(map(tuple, sc.goals()[:, :2])) == sorted(map(tuple, np.round(sc.starts()[:, :2])))
    other = sc.with_overrides(method="nn", players=3, seed=2)
    assert (other.method, other.players, other.seed) == ("nn", 3, 2)
    back = lg.Scenario.parse(sc.to_toml())
    np.testing.assert_array_equal(back.goals(), sc.goals())
    game = sc.game()
    assert game.n_players == 3 and game.horizon == sc.horizon
    sol = game.solve(sc.starts()[:3], sc.goals()[:3])
    assert sol.certified
    bad = tmp_path / "bad.toml"
    bad.write_text(GRID3X3.read_text().replace("radius = 0.6", "radius = -0.6"))
    with pytest.raises(ValueError, match="field `cost.radius`"):
        lg.Scenario.load(bad)
    with pytest.raises(ValueError, match="field `planning.players`"):
        sc.with_overrides(players=0)
