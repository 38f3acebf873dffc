"""localgames from Python: the local Nash game solver, player selection, scenarios and runs.

Arrays are NumPy ``float64``; a C-contiguous ``float64`` input is read without a copy, any
other array-like is converted once. Invalid input raises ``ValueError`` whose message starts
with the field it names (``field `weights.r`: ...``), as the command line's messages do.
"""

from os import PathLike
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence, TypedDict, Union, final

from typing_extensions import Unpack

import numpy as np
import numpy.typing as npt

__version__: str
METHODS: list[str]
"""The selection methods: ``nn``, ``ce``, ``jacobian``, ``hessian``, ``bf``, ``cbf``, ``full``."""

__all__ = [
    "Game", "METHODS", "Run", "RunError", "Scenario", "Solution", "run", "scores", "select",
    "__version__",
]

_ArrayLike = npt.ArrayLike
_StrPath = Union[str, PathLike[str]]

class RunError(RuntimeError):
    """A run failed: the message is the coordinator's own, ``exit_code`` its exit status."""

    exit_code: Optional[int]

@final
class Solution:
    """The result of :meth:`Game.solve`.

    Passing it back as ``warm=`` solves in place: the same object (and the same arrays) is
    updated and returned, so a receding-horizon loop allocates nothing per tick.
    """

    states: npt.NDArray[np.float64]
    """States ``(n_players, T + 1, n)``; ``states[:, 0]`` is ``x0``."""
    controls: npt.NDArray[np.float64]
    """Controls ``(n_players, T, m)``; player 0 is the ego."""
    status: str
    """``converged``, ``max_iterations``, ``out_of_time``, ``line_search_stalled``, ``saddle``
    (``unsolved`` before the first solve)."""
    iterations: int
    """Newton iterations."""
    residual: float
    """Infinity norm of the stacked first-order conditions at the returned point."""
    initial_residual: float
    """The same norm at the warm start."""
    certified: bool
    """Whether the point is a certified local Nash equilibrium (status ``converged``:
    first-order conditions and every player's second-order check)."""
    elapsed: float
    """Wall-clock time of the solve inside Rust, seconds."""

    def shift(self) -> None:
        """Shift the controls one step in place (``u_k <- u_{k+1}``, the last repeated):
        the warm start of the next receding-horizon tick."""

@final
class Game:
    """A local Nash game (eq. ``costex``) of ``n_players`` robots of one model over
    ``horizon`` steps, solved by ``planner::Solver``, whose workspace is allocated here once
    and reused by every :meth:`solve`.

    Args:
        model: ``"double_integrator"``, ``"quadrotor"`` or ``"unicycle"``.
        n_players: players of the game (>= 1; player 0 is the ego).
        horizon: steps ``T`` (>= 1).
        dt: step, seconds (> 0).
        weights: ``{"q": [n], "qf": [n], "r": [m]}`` for every player, or a list of
            ``n_players`` such dicts (diagonal weights; ``r > 0``, ``q, qf >= 0``).
        mu: collision weight (>= 0).
        radius: repulsion radius ``R`` (> 0), metres.
        limits: optional, the keys of a scenario's ``[limits]``: ``control_min`` and
            ``control_max`` (``m`` each), ``speed_max``, ``game_speed_limit`` (default
            ``True``), ``min_separation``: hard constraints of the game.
        settings: optional, the keys of a scenario's ``[solver]`` (``planner::Settings``:
            ``tolerance``, ``max_newton_iterations``, ...); unknown keys are an error.

    Raises:
        ValueError: naming the invalid field.
    """

    model: str
    n_players: int
    horizon: int
    dt: float
    state_dim: int
    control_dim: int

    def __new__(
        cls,
        model: str,
        n_players: int,
        horizon: int,
        dt: float,
        weights: Union[Mapping[str, _ArrayLike], Sequence[Mapping[str, _ArrayLike]]],
        mu: float,
        radius: float,
        limits: Optional[Mapping[str, Any]] = None,
        settings: Optional[Mapping[str, Any]] = None,
    ) -> Game: ...
    def solve(
        self,
        x0: _ArrayLike,
        goals: _ArrayLike,
        warm: Union[Solution, _ArrayLike, None] = None,
    ) -> Solution:
        """Solve from the joint initial state ``x0`` ``(n_players, n)`` toward ``goals``
        (``(n_players, n)`` goal states, or ``(n_players, pos_dim)`` positions at rest).

        ``warm``: ``None`` starts from zero controls (rest, hover); a :class:`Solution`
        (of this game's size) is the warm start and is updated in place and returned; an
        array ``(n_players, T, m)`` is copied into a new solution. Non-convergence is a
        status, not an exception.
        """
    def step(self, x: _ArrayLike, u: _ArrayLike) -> npt.NDArray[np.float64]:
        """One step ``f(x, u)`` of the model for one robot."""

class _SelectOptions(TypedDict, total=False):
    """The keyword options of :func:`select` and :func:`scores`."""

    controls: Optional[_ArrayLike]
    """``(N, m)``: the robots' last applied controls (default zeros)."""
    prev_states: Optional[_ArrayLike]
    """``(N, n)``: the states one tick earlier (cost evolution; ``None`` on the first tick)."""
    scenario: Optional[Scenario]
    """Where the options below default from (its model, dt, ``[cost]``, kappa, comm_radius)."""
    model: Optional[str]
    dt: Optional[float]
    mu: Optional[float]
    radius: Optional[float]
    kappa: Optional[float]
    comm_radius: Optional[float]
    """Candidates are the other robots within this distance (default: all)."""

def select(
    method: str, states: _ArrayLike, ego: int, p: int, **options: Unpack[_SelectOptions]
) -> tuple[npt.NDArray[np.uint32], npt.NDArray[np.float64], int]:
    """The ``p`` most significant other robots for robot ``ego``, as the agent selects them.

    ``states`` ``(N, n)`` are all robots' states; ``method`` is one of :data:`METHODS`; the
    options are :class:`_SelectOptions`. The candidates are every other robot within
    ``comm_radius``. Model, ``dt``, ``mu``, ``radius``, ``kappa`` and ``comm_radius`` come
    from the options, else from ``scenario``, else the shipped defaults (double integrator,
    0.1 s, 1000, 0.6 m, 5, none). An unknown option is a ``TypeError``.

    Returns ``(ids, scores, candidates)``: the selected ids, most significant first, their
    scores, and the number of candidates. ``full`` returns every candidate.
    """

def scores(
    method: str, states: _ArrayLike, ego: int, **options: Unpack[_SelectOptions]
) -> npt.NDArray[np.float64]:
    """Every robot's score for ``ego`` under ``method`` (length ``N``; NaN for the ego and
    for robots outside ``comm_radius``). Larger is more significant for ``ce``,
    ``jacobian``, ``hessian``; smaller for the others."""

@final
class Scenario:
    """A scenario file, validated as ``coordinator run`` validates it."""

    path: Optional[Path]
    name: str
    seed: int
    n_robots: int
    model: str
    dt: float
    method: str
    players: int
    horizon: int
    max_ticks: int
    state_dim: int
    control_dim: int
    cost: dict[str, Any]
    """``[cost]``: ``q``, ``qf``, ``r``, ``mu``, ``radius``."""

    @staticmethod
    def load(path: _StrPath) -> Scenario:
        """Read and validate a file. ``OSError`` if unreadable, ``ValueError`` naming the
        file and the field if invalid."""
    @staticmethod
    def parse(text: str, source: str = "<string>") -> Scenario:
        """Parse and validate TOML text."""
    def with_overrides(
        self,
        *,
        method: Optional[str] = None,
        players: Optional[int] = None,
        seed: Optional[int] = None,
        max_ticks: Optional[int] = None,
    ) -> Scenario:
        """The scenario with the command line's overrides applied and validated."""
    def starts(self) -> npt.NDArray[np.float64]:
        """Start states ``(N, n)`` as a run resolves them (grid jitter drawn from the seed)."""
    def goals(self) -> npt.NDArray[np.float64]:
        """Goal states ``(N, n)`` as a run resolves them (permutation drawn from the seed)."""
    def to_toml(self) -> str:
        """The resolved scenario as TOML."""
    def game(self, players: Optional[int] = None) -> Game:
        """The agent's game of ``players + 1`` robots (default the scenario's ``p``): model,
        horizon, weights, collision cost, ``[limits]`` and ``[solver]``."""

@final
class Run:
    """A run directory, its ``log.bin`` read at open (``runlog::RunLog``)."""

    dir: Path
    n_robots: int
    n_ticks: int
    dt: float
    truncated: bool
    """Whether the log has no end record (the run crashed)."""
    summary: dict[str, Any]
    """``summary.json``."""
    scenario: Scenario
    """The resolved scenario of the log's header."""
    states: npt.NDArray[np.float64]
    """True states at the start of every tick, ``(ticks, N, n)``."""
    controls: npt.NDArray[np.float64]
    """Controls applied over every tick, ``(ticks, N, m)``."""
    plans: npt.NDArray[np.float64]
    """Every agent's planned controls ``u_k..u_{k+T-1}`` of every tick, ``(ticks, N, T, m)``;
    NaN where none was logged (a fallback, or a run with ``--no-plans``)."""

    @staticmethod
    def open(dir: _StrPath) -> Run: ...
    def agent(self, tick: int, robot: int) -> dict[str, Any]:
        """What robot ``robot``'s agent logged at tick ``tick``: ``status``, ``iterations``,
        ``residual``, ``selected`` (ids, most significant first), ``scores``, ``candidates``,
        ``warm_started``, ``filter``, ``filter_change``, ``clipped``, ``plan`` (its planned
        controls, step-major; empty when none was logged)."""
    def to_pandas(self) -> Any:
        """The records of ``coordinator export`` as a ``pandas.DataFrame``, the same columns in
        the same order: ``tick``, ``time``, ``robot``, the state and control names,
        ``status``, ``iterations``, ``residual``, ``selected`` (a list of ids, as in the JSON
        lines export), ``filter``, ``filter_change``, ``clipped``."""

def run(
    scenario: Union[Scenario, _StrPath],
    *,
    method: Optional[str] = None,
    players: Optional[int] = None,
    seed: Optional[int] = None,
    out: Optional[_StrPath] = None,
    max_ticks: Optional[int] = None,
    force: bool = False,
    bin_dir: Optional[_StrPath] = None,
    args: Optional[Sequence[str]] = None,
) -> Run:
    """Run a scenario with the real processes: ``coordinator run SCENARIO --quiet`` with the
    given overrides (and extra ``args``), one ``agent`` process per robot; returns the run.

    The binaries are looked for in ``bin_dir``, else ``$LOCALGAMES_BIN_DIR``, else the
    release build of the repository the wheel was built from, else ``PATH``. ``out``
    defaults to the command line's ``runs/<name>-<method>-p<p>-s<seed>``. Overrides are
    validated before anything starts (``ValueError`` naming the field); a failed run raises
    :class:`RunError` with the coordinator's message (``ValueError`` for its usage errors).
    """
