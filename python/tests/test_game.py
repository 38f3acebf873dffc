"""Game.solve against the Rust solve (planner's game_stdio example) bit for bit, the
in-place warm start, and errors naming the field."""

import numpy as np
import pytest

import localgames as lg
from game_spec import DI_WEIGHTS, circle, hexes, receding_horizon, run_stdio, spec

DI = DI_WEIGHTS


def rust_ticks(exe, text: str):
    lines = run_stdio(exe, text).splitlines()
    ticks = []
    for i in range(0, len(lines), 3):
        _, k, status, iters, residual = lines[i].split()
        ticks.append(dict(
            status=status, iterations=int(iters), residual=residual,
            u=lines[i + 1].split()[1:], x=lines[i + 2].split()[1:],
        ))
    return ticks


CASES = [
    # (model, players, horizon, ticks, weights, bounds)
    ("double_integrator", 5, 20, 8, DI, None),
    ("double_integrator", 3, 20, 5, DI, ([-1.0, -1.0], [1.0, 1.0])),
    ("unicycle", 2, 10, 3, dict(q=[1.0, 1.0, 0.0, 0.1], qf=[5.0, 5.0, 0.0, 1.0], r=[0.5, 0.5]), None),
    ("quadrotor", 2, 10, 2, dict(q=[1.0] * 3 + [0.1] * 9, qf=[5.0] * 3 + [1.0] * 9, r=[8.0] * 4), None),
]


@pytest.mark.parametrize("model,np_,t,ticks,weights,bounds", CASES, ids=[c[0] + f"-{c[1]}" for c in CASES])
def test_solve_equals_rust_bit_for_bit(game_stdio, model, np_, t, ticks, weights, bounds):
    dt, mu, radius = 0.1, 1000.0, 0.6
    limits = None if bounds is None else dict(control_min=bounds[0], control_max=bounds[1])
    game = lg.Game(model, np_, t, dt, weights, mu, radius, limits=limits)
    x0, goals = circle(np_, game.state_dim)
    if model == "quadrotor":
        x0[:, 2] = goals[:, 2] = 1.0
    expected = rust_ticks(game_stdio, spec(model, dt, np_, t, ticks, weights, mu, radius, x0, goals, bounds))
    assert len(expected) == ticks
    seen = []

    def check(k, sol, _ns):
        want = expected[k]
        assert (sol.status, sol.iterations) == (want["status"], want["iterations"]), k
        assert hexes([sol.residual]) == want["residual"], k
        assert hexes(sol.controls).split() == want["u"], f"controls differ at tick {k}"
        assert hexes(sol.states).split() == want["x"], f"states differ at tick {k}"
        seen.append(k)

    sol = receding_horizon(game, x0, goals, ticks, check)
    assert seen == list(range(ticks))
    assert sol.certified == (sol.status == "converged")


def test_reference_can_fail(game_stdio):
    """The comparison sees a one-ulp change of the input."""
    game = lg.Game("double_integrator", 2, 10, 0.1, DI, 1000.0, 0.6)
    x0, goals = circle(2, 4)
    want = rust_ticks(game_stdio, spec("double_integrator", 0.1, 2, 10, 1, DI, 1000.0, 0.6, x0, goals))[0]
    x0[0, 0] = np.nextafter(x0[0, 0], 10.0)
    sol = game.solve(x0, goals)
    assert hexes(sol.controls).split() != want["u"]


def test_warm_start_is_in_place():
    game = lg.Game("double_integrator", 3, 20, 0.1, DI, 1000.0, 0.6)
    x0, goals = circle(3, 4)
    sol = game.solve(x0, goals)
    controls, states = sol.controls, sol.states
    again = game.solve(x0, goals, warm=sol)
    assert again is sol and again.controls is controls and again.states is states
    assert sol.certified and sol.status == "converged"
    assert sol.controls.shape == (3, 20, 2) and sol.states.shape == (3, 21, 4)
    np.testing.assert_array_equal(sol.states[:, 0], x0)
    # An array warm start is copied, not written.
    u = np.array(sol.controls)
    copy = u.copy()
    other = game.solve(x0, goals[:, :2], warm=u)  # goals as positions
    np.testing.assert_array_equal(u, copy)
    assert other is not sol
    np.testing.assert_array_equal(other.controls, sol.controls)


def test_step_and_properties():
    game = lg.Game("double_integrator", 2, 5, 0.5, DI, 10.0, 0.6)
    assert (game.n_players, game.horizon, game.state_dim, game.control_dim) == (2, 5, 4, 2)
    np.testing.assert_allclose(game.step([0, 0, 1, 0], [0, 2]), [0.5, 0.25, 1.0, 1.0])


BAD_GAMES = [
    (dict(model="boat"), "model"),
    (dict(dt=0.0), "dt"),
    (dict(n_players=0), "n_players"),
    (dict(horizon=0), "horizon"),
    (dict(mu=-1.0), "mu"),
    (dict(radius=0.0), "radius"),
    (dict(weights=dict(q=[1, 1, 1], qf=[1] * 4, r=[1, 1])), "weights.q"),
    (dict(weights=dict(q=[1] * 4, qf=[1] * 4, r=[1, 0])), "weights.r"),
    (dict(weights=dict(q=[1] * 4, qf=[1] * 4)), "weights.r"),
    (dict(weights=dict(q=[1] * 4, qf=[1] * 4, r=[1, 1], s=1)), "weights"),
    (dict(weights=[DI]), "weights"),
    (dict(limits=dict(control_min=[-1, -1])), "limits.control_min"),
    (dict(limits=dict(speed=1.0)), "limits"),
    (dict(settings=dict(tolerance=-1.0)), "settings.tolerance"),
    (dict(settings=dict(tolerence=1e-6)), "settings"),
]


@pytest.mark.parametrize("change,field", BAD_GAMES, ids=[f for _, f in BAD_GAMES])
def test_bad_game_names_the_field(change, field):
    args = dict(model="double_integrator", n_players=2, horizon=10, dt=0.1, weights=DI, mu=1000.0, radius=0.6)
    args.update(change)
    with pytest.raises(ValueError, match=f"field `{field}`"):
        lg.Game(**args)


@pytest.mark.parametrize("x0,goals,warm,field", [
    (np.zeros((3, 4)), np.zeros((2, 4)), None, "x0"),
    (np.zeros((2, 4)), np.zeros((2, 3)), None, "goals"),
    (np.full((2, 4), np.nan), np.zeros((2, 4)), None, "x0"),
    (np.zeros((2, 4)), np.zeros((2, 4)), np.zeros((2, 9, 2)), "warm"),
])
def test_bad_solve_names_the_field(x0, goals, warm, field):
    game = lg.Game("double_integrator", 2, 10, 0.1, DI, 1000.0, 0.6)
    with pytest.raises(ValueError, match=f"field `{field}`"):
        game.solve(x0, goals, warm=warm)


def test_warm_solution_of_another_game_is_refused():
    small = lg.Game("double_integrator", 2, 10, 0.1, DI, 1000.0, 0.6)
    big = lg.Game("double_integrator", 3, 10, 0.1, DI, 1000.0, 0.6)
    x0, goals = circle(2, 4)
    sol = small.solve(x0, goals)
    x3, g3 = circle(3, 4)
    with pytest.raises(ValueError, match="field `warm`"):
        big.solve(x3, g3, warm=sol)


def test_views_of_the_solution_as_input():
    """x0 and goals may be views of the solution that the solve overwrites."""
    game = lg.Game("double_integrator", 1, 10, 0.1, DI, 1000.0, 0.6)
    sol = game.solve([[0.0, 0.0, 0.0, 0.0]], [[1.0, 1.0]])
    x1 = sol.states[:, 1].copy()
    again = game.solve(sol.states[:, 1], sol.states[:, -1, :2], warm=sol)
    assert again is sol
    np.testing.assert_array_equal(sol.states[:, 0], x1)
