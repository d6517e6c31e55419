"""Simulated basins of attraction: a grid of initial conditions run through the closed loop.

:func:`basin_map` runs every initial state of a grid through :func:`~pidpbc_pin.simulate_many`
and sorts the runs into three outcomes, with a stated criterion:

* ``"converged"``: the run reached ``t_final`` and
  :math:`\\|q(t_{final}) - q^\\star\\|_\\infty \\le` ``tolerance`` [rad]/[m];
* ``"unsettled"``: the run reached ``t_final`` farther than ``tolerance`` from q* but
  closer than it started, :math:`\\|q(t_{final}) - q^\\star\\|_\\infty \\le
  \\|q(0) - q^\\star\\|_\\infty`: too slow for ``t_final``, or resting near q*;
* ``"diverged"``: the state blew up (status ``"diverged"`` or ``"nan"``), or the run ended
  farther from q* than it started (it went away, e.g. the pendulum fell);
* ``"stopped"``: a stop event ended it before ``t_final``: the control law became singular
  (``"singular_gain"``, A5 fails along the motion), the integrator failed, or the run raised
  (``"error"``: e.g. a law already singular at the start).

This is the *simulated* basin, evidence on finitely many runs of finite length; the
*certified* region of :func:`~pidpbc_pin.region_of_attraction` is a sub-level set of a
Lyapunov function, and every one of its states should be ``"converged"`` on a map
(:func:`pidpbc_pin.viz.plots.plot_basin` draws both, and another controller's map, on one figure).
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .. import validation
from .._lazy import LazyModule, lazy_type
from ..batch import Backend, simulate_many
from ..errors import ActuationError, ConfigurationError
from ..reports import Result
from ..simulation import Controller
from ..simulation.options import given, set_field
from ._types import GridLike, fields_of
from .region import RegionEstimate

#: the plots, for the deprecated :meth:`BasinMap.plot` only (removed next release): loaded
#: on its first call, never by the analysis itself
_deprecated_plots = LazyModule("pidpbc_pin.viz.plots")

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure, SubFigure
else:
    pd = LazyModule("pandas", hint="pip install 'pidpbc_pin[pandas]'")
    Axes = lazy_type("matplotlib.axes", "Axes")
    Figure = lazy_type("matplotlib.figure", "Figure")
    SubFigure = lazy_type("matplotlib.figure", "SubFigure")

__all__ = ["BASIN_OUTCOMES", "MAX_GRID_POINTS", "BasinMap", "basin_map"]

_log = logging.getLogger(__name__)

#: The outcomes of a map's points, in this order.
BASIN_OUTCOMES = ("converged", "unsettled", "diverged", "stopped")
#: Largest number of initial states of one map (checked before anything runs).
MAX_GRID_POINTS = 100_000
#: Default convergence tolerance on max |q(t_final) - q*| [rad]/[m].
BASIN_TOLERANCE = 1e-3
_SYMBOL = {"converged": "o", "unsettled": "u", "diverged": "x", "stopped": "s"}
_BLOWUP = ("diverged", "nan")


def _outcome(status: str, error: float, tolerance: float, start: float) -> str:
    """The outcome of a run of ``status`` ending ``error`` from q*, started ``start`` from
    it (both max-norms [rad]/[m])."""
    if status != "success":
        return "diverged" if status in _BLOWUP else "stopped"
    return "converged" if error <= tolerance else "unsettled" if error <= start else "diverged"


def _as_array(x: object, what: str, *shape: int | None) -> np.ndarray:
    """``x`` as a new float array of ``shape`` (``None``: any length on that axis)."""
    try:
        arr = np.array(x, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ConfigurationError(f"{what} must be a sequence of numbers, got {x!r:.80}") from exc
    fit = tuple(j if k is None else k for k, j in zip(shape, arr.shape, strict=False))
    if arr.ndim != len(shape) or arr.shape != fit:
        want = ", ".join("N" if k is None else str(k) for k in shape) + "," * (len(shape) == 1)
        raise ConfigurationError(f"{what} has shape {arr.shape}; expected ({want})")
    return arr


# ---------------------------------------------------------------------------- result
@dataclass(frozen=True, repr=False, eq=False)
class BasinMap(Result):
    """Result of :func:`basin_map`: the outcome of every initial state of a grid.

    Attributes:
        controller: description of the controller.
        q_star: its equilibrium (n,).
        q0, v0: the initial states (N, n) [rad]/[m], [rad/s]/[m/s].
        outcome: (N,) tuple of :data:`BASIN_OUTCOMES`.
        status: (N,) tuple of the simulations' statuses (``BatchResult.status``).
        error: (N,) :math:`\\|q(t_{final}) - q^\\star\\|_\\infty` (NaN for a run that raised).
        t_final: duration of each run [s]; tolerance: the convergence tolerance [rad]/[m].
        axes: the coordinates the grid varies (1 or 2 names), ``()`` for an explicit array.
        values: the grid values along each axis (same order as ``axes``).
        coordinate_names: the coordinate order.
        elapsed: wall-clock time of the batch [s].
        messages: (N,) the simulations' messages.
        robot_name: the controller's robot.

    Summaries, ``to_dict`` (without the points; ``to_pandas`` has them) and ``to_json``
    come from :class:`~pidpbc_pin.reports.Result`.
    """

    _css = "pidpbc-basin"

    controller: str
    q_star: np.ndarray
    q0: np.ndarray
    v0: np.ndarray
    outcome: tuple[str, ...]
    status: tuple[str, ...]
    error: np.ndarray
    t_final: float
    tolerance: float
    axes: tuple[str, ...] = ()
    values: tuple[np.ndarray, ...] = ()
    coordinate_names: tuple[str, ...] = ()
    elapsed: float = float("nan")
    messages: tuple[str, ...] = field(default=())
    robot_name: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.controller, str):
            raise ConfigurationError(
                f"BasinMap.controller must be a str (BasinMap is made by pp.basin_map), got "
                f"{self.controller!r:.60}"
            )
        N, n = _as_array(self.q0, "BasinMap.q0", None, None).shape
        for key, shape in (("q0", (N, n)), ("v0", (N, n)), ("error", (N,)), ("q_star", (n,))):
            arr = _as_array(getattr(self, key), f"BasinMap.{key}", *shape)
            arr.setflags(write=False)
            object.__setattr__(self, key, arr)
        for name in ("outcome", "status"):
            v = getattr(self, name)
            if not isinstance(v, (tuple, list)) or sum(isinstance(x, str) for x in v) != N:
                raise ConfigurationError(f"BasinMap.{name} must be {N} strings, got {v!r:.60}")
            object.__setattr__(self, name, tuple(v))
        bad = [x for x in self.outcome if x not in BASIN_OUTCOMES]
        if bad:
            raise ConfigurationError(
                f"BasinMap.outcome has {bad[0]!r}; accepted: {', '.join(BASIN_OUTCOMES)}"
            )
        for name in ("t_final", "tolerance"):
            validation.positive(f"BasinMap.{name}", getattr(self, name))

    # ------------------------------------------------------------------ queries
    def __len__(self) -> int:
        return len(self.outcome)

    @property
    def converged(self) -> np.ndarray:
        """Boolean mask (N,) of the converged points."""
        return np.array([o == "converged" for o in self.outcome], dtype=bool)

    @property
    def fraction(self) -> float:
        """Fraction of the points that converged."""
        return float(np.mean(self.converged)) if len(self) else float("nan")

    def counts(self) -> dict[str, int]:
        """Number of points of each outcome (every outcome listed, zeros included)."""
        return {o: self.outcome.count(o) for o in BASIN_OUTCOMES}

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of the grid, (len(values[0]),) or (len(values[0]), len(values[1])); (N,)
        for an explicit array."""
        return tuple(len(v) for v in self.values) if self.axes else (len(self),)

    def grid(self, what: str = "outcome") -> np.ndarray:
        """``outcome`` (as indices into :data:`BASIN_OUTCOMES`) or ``error`` reshaped to
        :attr:`shape`; axis k runs over ``values[k]``."""
        if what not in ("outcome", "error"):
            raise ConfigurationError(f"grid(what) takes 'outcome' or 'error', got {what!r}")
        codes = [BASIN_OUTCOMES.index(o) for o in self.outcome] if what == "outcome" else None
        return np.asarray(self.error if codes is None else codes).reshape(self.shape)

    # ------------------------------------------------------------------ export
    def to_pandas(self) -> pd.DataFrame:
        """A ``pandas.DataFrame``, one row per point: ``q0[joint]``, ``v0[joint]``,
        ``outcome``, ``status``, ``error``."""
        names = self.coordinate_names or tuple(f"q{i}" for i in range(self.q0.shape[1]))
        cols: dict[str, object] = {
            f"{key}[{lab}]": arr[:, j]
            for key, arr in (("q0", self.q0), ("v0", self.v0))
            for j, lab in enumerate(names)
        }
        cols.update(outcome=list(self.outcome), status=list(self.status), error=self.error)
        return pd.DataFrame(cols, index=pd.RangeIndex(len(self), name="point"))

    def _content(self) -> dict[str, object]:
        return {
            **fields_of(self, "controller", "q_star"),
            "points": len(self),
            **fields_of(self, "shape", "axes", "values"),
            "counts": self.counts(),
            **fields_of(self, "fraction", "t_final", "tolerance", "elapsed"),
        }

    # ------------------------------------------------------------------ display
    def criterion(self) -> str:
        """The convergence criterion in words."""
        return (
            f"converged: reached t_final = {self.t_final:g} s with max |q - q*| <= "
            f"{self.tolerance:g} [rad]/[m]"
        )

    def _pre(self) -> list[str]:
        """The grid drawn in characters (o converged, u unsettled, x diverged, s stopped),
        for grids of at most 60 points a side."""
        if not self.axes or max(self.shape) > 60:
            return []
        sym = np.vectorize(lambda k: _SYMBOL[BASIN_OUTCOMES[k]])(self.grid())
        if len(self.axes) == 1:
            return [f"  {self.axes[0]}: " + "".join(sym)]
        return [
            f"  rows {self.axes[1]} (top: {self.values[1][-1]:.3g}), columns "
            f"{self.axes[0]} ({self.values[0][0]:.3g} .. {self.values[0][-1]:.3g}):",
            *("    " + "".join(col) for col in sym.T[::-1]),
        ]

    def _title(self) -> str:
        return f"Basin map of {self.controller}"

    def _lines(self) -> list[str]:
        over = (
            " x ".join(f"{a} ({len(v)})" for a, v in zip(self.axes, self.values, strict=True))
            if self.axes
            else "an explicit array of initial states"
        )
        counts = ", ".join(f"{k} {v}" for k, v in self.counts().items())
        return [
            f"  {len(self)} initial states over {over}",
            f"  {counts}: {self.fraction:.1%} converged",
            f"  {self.criterion()}",
        ]

    def _repr_items(self) -> list[str]:
        return [self.controller, f"points={len(self)}", f"fraction={self.fraction:.3g}"]

    def plot(
        self,
        region: RegionEstimate | None = None,
        others: Sequence[BasinMap] = (),
        labels: Sequence[str] | None = None,
        ax: Axes | None = None,
        resolution: int = 25,
    ) -> Figure | SubFigure:
        """Deprecated: draw the map with :func:`pidpbc_pin.viz.plots.plot_basin` (same
        arguments). The viz sits above the analysis (a result does not import its plots), so
        this shortcut is kept for one release only, behind a ``DeprecationWarning``."""
        warnings.warn(
            "BasinMap.plot() is deprecated and will be removed in the next release: use "
            "pidpbc_pin.viz.plots.plot_basin(basin, ...)",
            DeprecationWarning,
            stacklevel=2,
        )
        return _deprecated_plots.plot_basin(
            self, region=region, others=others, labels=labels, ax=ax, resolution=resolution
        )


# ---------------------------------------------------------------------------- the grid
def _axis_values(name: str, values: object) -> np.ndarray:
    """One axis of a grid: a non-empty 1-D sequence of finite numbers (text, a dict or a
    scalar fail NumPy's conversion or the shape)."""
    arr = _as_array(values, f"grid[{name!r}]", None)
    if arr.size < 1 or not np.all(np.isfinite(arr)):
        raise ConfigurationError(
            f"grid[{name!r}] must be a sequence of numbers [rad]/[m] (1-D, not empty, no "
            f"non-finite values), got {values!r:.80}"
        )
    return arr


def grid_states(
    ctrl: Controller, grid: GridLike
) -> tuple[np.ndarray, tuple[str, ...], tuple[np.ndarray, ...]]:
    """The initial configurations (N, n) of a grid, its axes and values.

    ``grid`` is a dict ``{joint: values}`` over one or two coordinates (the others at q*;
    with two, the first axis varies slowest: point k is ``(values0[k // n1], values1[k %
    n1])``), or an explicit (N, n) array of configurations.
    """
    robot = ctrl.robot
    names = tuple(robot.coordinate_names)
    q_star = np.asarray(ctrl.q_star, dtype=float)
    if isinstance(grid, Mapping):
        if not 1 <= len(grid) <= 2:
            raise ConfigurationError(
                f"grid must name one or two coordinates, got {len(grid)}: {list(grid)!r:.80}"
            )
        for key in grid:
            if not isinstance(key, str) or key not in names:
                raise ActuationError(f"grid names unknown coordinate {key!r:.40}", names)
        axes, values = tuple(grid), tuple(_axis_values(k, v) for k, v in grid.items())
        count = math.prod(len(v) for v in values)
        if count > MAX_GRID_POINTS:
            raise ConfigurationError(
                f"grid has {count} points; at most {MAX_GRID_POINTS} are allowed"
            )
        mesh = np.meshgrid(*values, indexing="ij")
        q0 = np.tile(q_star, (count, 1))
        for key, m in zip(axes, mesh, strict=True):
            q0[:, names.index(key)] = m.reshape(-1)
        return q0, axes, values
    if isinstance(grid, (str, bytes)) or grid is None or np.isscalar(grid):
        raise ConfigurationError(
            f"grid must be a dict {{joint: values}} over one or two of {names} or an (N, "
            f"{robot.n}) array of configurations, got {grid!r:.80}"
        )
    q0 = _as_array(grid, "grid", None, robot.n)
    if not (1 <= q0.shape[0] <= MAX_GRID_POINTS and np.all(np.isfinite(q0))):
        raise ConfigurationError(
            f"grid has {q0.shape[0]} configurations; expected 1 to {MAX_GRID_POINTS}, no "
            "non-finite entries"
        )
    return q0, (), ()


# ---------------------------------------------------------------------------- entry point
def basin_map(
    ctrl: Controller,
    grid: GridLike,
    t_final: float = 10.0,
    *,
    tolerance: float = BASIN_TOLERANCE,
    v0: ArrayLike | None = None,
    n_jobs: int = -1,
    backend: Backend = None,
    progress: bool = False,
    **kwargs: Any,
) -> BasinMap:
    """Simulated basin of attraction of a controller on a grid of initial states.

    Every initial state of ``grid`` (from rest unless ``v0`` is given) is run for ``t_final``
    seconds by :func:`~pidpbc_pin.simulate_many` and classified (module docstring):
    converged when the run reached ``t_final`` with
    :math:`\\|q(t_{final}) - q^\\star\\|_\\infty \\le` ``tolerance``, unsettled when it
    ended farther but closer than it started, diverged when it blew up or ended farther than
    it started, stopped when a stop event (a singular control law, A5 failing along the
    motion; a failed integrator; an error) ended it first.

    Args:
        ctrl: a controller of the engine's protocol with ``robot`` and ``q_star``
            (:class:`~pidpbc_pin.PIDPBC`, :class:`~pidpbc_pin.LQR`...).
        grid: ``{joint: values}`` over one or two coordinates [rad]/[m], the others at q*
            (the first axis varies slowest); or an explicit (N, n) array of configurations.
            At most :data:`MAX_GRID_POINTS` points.
        t_final: duration of every run [s].
        tolerance: convergence tolerance on max |q(t_final) - q*| [rad]/[m].
        v0: initial velocity (n,) of every run [rad/s]/[m/s]; default zero.
        n_jobs, backend: as for :func:`~pidpbc_pin.simulate_many`.
        progress: a tqdm bar on stderr counting the runs (``simulate_many``'s).
        kwargs: further ``simulate`` keywords common to every run (``plant=``,
            ``torque_limits=``, ``solver=Solver(rtol=...)``...); the solver's ``n_out``
            defaults to 51 (only the final state is used).

    Returns:
        A :class:`BasinMap`.

    Raises:
        ConfigurationError: a bad grid (unknown shape, too many points, non-finite
            values), ``t_final`` or ``tolerance``, or what ``simulate_many`` refuses.
        ActuationError: the grid names a coordinate the robot does not have.
    """
    robot = getattr(ctrl, "robot", None)
    if robot is None or not hasattr(robot, "coordinate_names") or not hasattr(ctrl, "q_star"):
        raise ConfigurationError(
            f"basin_map needs a controller with .robot and .q_star (PIDPBC, LQR...), got "
            f"{type(ctrl).__name__}"
        )
    t_final = validation.positive("t_final", t_final, unit="[s]")
    tolerance = validation.positive("tolerance", tolerance, unit="[rad]/[m]")
    q0, axes, values = grid_states(ctrl, grid)
    v0 = None if v0 is None else np.array(robot.check_vector(v0, "v0"))
    if not given(kwargs, "n_out"):
        kwargs = set_field(kwargs, "n_out", 51)
    runs = simulate_many(
        ctrl,
        q0,
        v0,
        t_final=t_final,
        n_jobs=n_jobs,
        backend=backend,
        progress=progress,
        **kwargs,
    )
    err = np.abs(runs.final_error).max(axis=1)
    start = np.abs(runs.q0 - np.asarray(ctrl.q_star, dtype=float)).max(axis=1)
    outcome = tuple(
        _outcome(s, float(e), tolerance, float(d))
        for s, e, d in zip(runs.status, err, start, strict=True)
    )
    result = BasinMap(
        controller=f"{type(ctrl).__name__}({robot.name!r})",
        q_star=np.asarray(ctrl.q_star, dtype=float),
        q0=runs.q0,
        v0=runs.v0,
        outcome=outcome,
        status=runs.status,
        error=err,
        t_final=t_final,
        tolerance=tolerance,
        axes=axes,
        values=values,
        coordinate_names=tuple(robot.coordinate_names),
        elapsed=runs.elapsed,
        messages=runs.message,
        robot_name=robot.name,
    )
    _log.info(
        "basin_map: %d points, %.1f %% converged within %g in %g s: %s",
        len(result),
        100.0 * result.fraction,
        tolerance,
        t_final,
        result.counts(),
    )
    return result
