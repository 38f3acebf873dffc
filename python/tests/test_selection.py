"""select() equals the agents' selection on logged ticks, for every scheme; scores() agrees
with select(); bad input names the field."""

import numpy as np
import pytest

import localgames as lg
from conftest import SCHEMES


def tick_inputs(run, k):
    """What every agent saw at tick k: the states, the controls applied over tick k-1
    (zeros before the first), the states of tick k-1 (none before the first)."""
    states = run.states
    controls = run.controls
    last = controls[k - 1] if k > 0 else np.zeros_like(controls[0])
    prev = states[k - 1] if k > 0 else None
    return states[k], last, prev


@pytest.mark.parametrize("method", SCHEMES)
def test_selection_equals_the_agents(py_runs, method):
    run = py_runs[method]
    sc = run.scenario
    assert sc.method == method and run.n_ticks > 3
    checked = 0
    for k in range(run.n_ticks):
        states, last, prev = tick_inputs(run, k)
        for robot in range(run.n_robots):
            logged = run.agent(k, robot)
            ids, scores, candidates = lg.select(
                method, states, robot, sc.players, controls=last, prev_states=prev, scenario=sc
            )
            assert list(ids) == logged["selected"], (k, robot)
            assert scores.tolist() == logged["scores"], (k, robot)
            assert candidates == logged["candidates"], (k, robot)
            checked += 1
    assert checked == run.n_ticks * run.n_robots


@pytest.mark.parametrize("method", lg.METHODS)
def test_scores_agree_with_select(method):
    rng = np.random.default_rng(7)
    states = rng.uniform(-2, 2, size=(8, 4))
    controls = rng.uniform(-1, 1, size=(8, 2))
    prev = states - 0.1 * states[:, [2, 3, 2, 3]]
    ids, sel_scores, candidates = lg.select(method, states, 3, 3, controls=controls, prev_states=prev)
    all_scores = lg.scores(method, states, 3, controls=controls, prev_states=prev)
    assert np.isnan(all_scores[3]) and candidates == 7
    assert len(ids) == (7 if method == "full" else 3)
    np.testing.assert_array_equal(all_scores[ids], sel_scores)
    assert 3 not in ids


def test_comm_radius_limits_the_candidates():
    states = np.zeros((4, 4))
    states[:, 0] = [0.0, 1.0, 2.0, 5.0]
    ids, _, candidates = lg.select("nn", states, 0, 3, comm_radius=2.5)
    assert candidates == 2 and list(ids) == [1, 2]
    assert np.isnan(lg.scores("nn", states, 0, comm_radius=2.5)[3])


@pytest.mark.parametrize("kwargs,field", [
    (dict(method="closest"), "method"),
    (dict(p=0), "p"),
    (dict(ego=9), "ego"),
    (dict(states=np.zeros((4, 3))), "states"),
    (dict(controls=np.zeros((4, 3))), "controls"),
    (dict(prev_states=np.zeros((3, 4))), "prev_states"),
    (dict(mu=-1.0), "mu"),
    (dict(radius=0.0), "radius"),
    (dict(kappa=float("nan")), "kappa"),
    (dict(comm_radius=-1.0), "comm_radius"),
    (dict(model="boat"), "model"),
])
def test_bad_selection_names_the_field(kwargs, field):
    args = dict(method="cbf", states=np.zeros((4, 4)), ego=0, p=2)
    args.update(kwargs)
    with pytest.raises(ValueError, match=f"field `{field}`"):
        lg.select(args.pop("method"), args.pop("states"), args.pop("ego"), args.pop("p"), **args)


def test_unknown_keyword_is_a_type_error():
    with pytest.raises(TypeError, match="unexpected keyword argument 'kapa'"):
        lg.select("cbf", np.zeros((3, 4)), 0, 1, kapa=5.0)
    with pytest.raises(ValueError, match="field `scenario`"):
        lg.scores("cbf", np.zeros((3, 4)), 0, scenario="grid3x3.toml")
