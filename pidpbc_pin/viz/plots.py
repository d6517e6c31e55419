"""Matplotlib figures of a closed-loop trajectory, in the style of Romero et al. 2018.

The paper shows, for each gain sweep of its Sec. 6 example, the positions ``q(t)`` (Figs. 3,
6, 9), the velocities ``qdot(t)`` (Figs. 4, 7, 10) and the input ``u(t)`` together with the
nonlinear gain ``K(q_u)`` of eq. (15) [bark0] (Figs. 5, 8, 11). The functions here draw the same
quantities for any robot, one axes per coordinate, unactuated coordinates ``q_u`` first:

- :func:`plot_positions`, :func:`plot_velocities`, :func:`plot_input`,
  :func:`plot_lyapunov` (``H_d`` and ``U`` of eq. (30) [uequhd], which must not increase),
- :func:`plot_trajectory` (all of them in one figure),
- :func:`plot_sweep` (several trajectories overlaid, e.g. a sweep of ``k_a``),
- :func:`save_figure` (one call to write PNG, PDF or SVG).

Each returns a :class:`matplotlib.figure.Figure` built without ``pyplot``: nothing is
registered in pyplot's global figure list, no GUI backend is needed (rendering uses Agg), and
``plt.show()`` is never called. In a Jupyter notebook the figure shows once when it is the
value of a cell.

Each also draws on axes of the caller's own figure: ``axes=`` (a sequence, or an array as
``plt.subplots`` returns, of as many :class:`matplotlib.axes.Axes` as the plot has panels,
in the order its docstring gives) for the multi-panel plots, ``ax=`` for the one-panel
:func:`plot_lyapunov` and :func:`plot_basin`. Nothing else of that figure is touched (no
layout engine, no figure legend, no title unless ``title=`` is given); the function then
returns the figure holding those axes::

    fig, (a, b) = plt.subplots(1, 2)
    plot_lyapunov(traj, ax=a)
    plot_sweep([traj1, traj2], quantity="lyapunov", axes=[b])

A trajectory is any object with the fields of :class:`pidpbc_pin.simulation.Trajectory`:
``t (N,)``, ``q, v (N, n)``, ``u, tau (N, m)``, ``K (N, m, m)``, ``det_K (N,)``, ``H_d, U
(N,)``, ``q_star (N, n)`` and ``coordinate_names``; the joint kinds (revolute or prismatic,
which fix the units) come from ``traj.controller.robot`` when it is there.
"""

from __future__ import annotations

import itertools
import math
import os
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .. import validation
from .._files import atomic_write, check_output_path
from .._lazy import lazy_type
from ..analysis.basin import BASIN_OUTCOMES, BasinMap
from ..analysis.region import RegionEstimate
from ..errors import ConfigurationError
from ..protocols import FloatArray, IntArray, TrajectoryLike
from ..robot import Robot

# matplotlib is imported by the first figure drawn
if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure, FigureBase, SubFigure
else:
    Axes = lazy_type("matplotlib.axes", "Axes")
    Figure = lazy_type("matplotlib.figure", "Figure")
    FigureBase = lazy_type("matplotlib.figure", "FigureBase")
    SubFigure = lazy_type("matplotlib.figure", "SubFigure")

__all__ = [
    "plot_basin",
    "plot_input",
    "plot_lyapunov",
    "plot_positions",
    "plot_sweep",
    "plot_trajectory",
    "plot_velocities",
    "save_figure",
]

_ANGULAR = {"revolute", "continuous"}
_DEG = 180.0 / math.pi
#: The ``quantity`` of :func:`plot_sweep` ("all": the first three side by side).
_QUANTITIES = ("positions", "velocities", "input", "lyapunov", "all")


def _figure(width: float, height: float) -> Figure:
    """A pyplot-free Figure [inches] with constrained layout, shown by notebooks.

    Inside an IPython kernel a bare ``Figure`` is made to render as an image: IPython
    registers its figure formatter only once pyplot has been imported, and figures made
    without pyplot would otherwise show as ``<Figure size ...>``. A formatter the user chose
    (svg, retina...) is left alone.
    """
    from matplotlib.figure import Figure

    shell = getattr(sys.modules.get("IPython"), "get_ipython", lambda: None)()
    if shell is not None and hasattr(shell, "kernel"):
        formatters = shell.display_formatter.formatters
        mimes = ("image/png", "image/svg+xml", "image/jpeg", "application/pdf")
        if not any(Figure in getattr(formatters.get(m), "type_printers", ()) for m in mimes):
            from IPython.core.pylabtools import select_figure_formats

            select_figure_formats(shell, {"png"})
    return Figure(figsize=(width, height), layout="constrained")


def _panels(
    axes: object, count: int, what: str, size: tuple[float, float], arg: str = "axes"
) -> tuple[Figure, list[Axes], bool]:
    """The root Figure, ``count`` Axes to draw on and whether the Figure is this module's.

    With ``axes=None`` a new Figure of ``size`` [inches] holds ``count`` stacked Axes sharing
    t. Otherwise ``axes`` (an Axes when ``count == 1``, a sequence or an array of Axes, read
    in C order) must hold exactly ``count`` distinct matplotlib Axes.
    """
    if axes is None:
        fig = _figure(*size)
        return fig, _stack(fig, count), True
    from matplotlib.axes import Axes

    if isinstance(axes, Axes):
        axes = [axes]
    if isinstance(axes, (str, bytes)) or not isinstance(axes, (Sequence, np.ndarray)):
        raise ConfigurationError(
            f"{what}: {arg} must be {count} matplotlib Axes (a sequence or an array), got "
            f"{type(axes).__name__} {axes!r:.60}"
        )
    given: list[Any] = list(axes.ravel() if isinstance(axes, np.ndarray) else axes)
    if len(given) != count:
        raise ConfigurationError(
            f"{what} draws {count} panel{'s' if count != 1 else ''}; {arg} has {len(given)}"
        )
    for k, ax in enumerate(given):
        if not isinstance(ax, Axes):
            raise ConfigurationError(
                f"{what}: {arg}[{k}] must be a matplotlib Axes, got {type(ax).__name__} {ax!r:.60}"
            )
        if (j := given.index(ax)) < k:  # Axes compare by identity
            raise ConfigurationError(f"{what}: {arg}[{k}] is {arg}[{j}]; each panel needs its own")
    return given[0].figure.figure, given, False  # a SubFigure's figure is its root Figure


# --------------------------------------------------------------------------- data access
@dataclass(frozen=True)
class _Layout:
    """Names, kinds and partition of the coordinates of a trajectory."""

    names: tuple[str, ...]
    kinds: tuple[str | None, ...]
    s: int
    m: int
    n: int

    def symbol(self, i: int, base: str = "q") -> str:
        """TeX symbol of coordinate i: q_u, q_{u,2}, q_a... (``base`` may be ``\\dot q``)."""
        group, k, count = ("u", i, self.s) if i < self.s else ("a", i - self.s, self.m)
        sub = group if count == 1 else f"{group},{k + 1}"
        return f"${base}_{{{sub}}}$"


def _array(traj: TrajectoryLike, field: str, ndim: int) -> FloatArray | None:
    value = getattr(traj, field, None)
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ConfigurationError(
            f"trajectory field {field!r} is not an array of numbers: {value!r:.60}"
        ) from exc
    if arr.ndim != ndim:
        raise ConfigurationError(
            f"trajectory field {field!r} has {arr.ndim} dimensions; expected {ndim}"
        )
    return arr


def _required(traj: TrajectoryLike, field: str, ndim: int) -> FloatArray:
    """``_array`` of a field the plot cannot do without."""
    arr = _array(traj, field, ndim)
    if arr is None:
        raise ConfigurationError(f"this plot needs the trajectory field {field!r}; it has none")
    return arr


def _layout(traj: TrajectoryLike, robot: Robot | None = None) -> _Layout:
    if robot is not None and not isinstance(robot, Robot):
        raise ConfigurationError(
            f"robot must be a pidpbc_pin.Robot or None, got {type(robot).__name__} {robot!r:.60}"
        )
    q, t = _array(traj, "q", 2), _array(traj, "t", 1)
    if q is None or t is None:
        raise ConfigurationError("a trajectory needs fields t (N,) and q (N, n)")
    if q.shape[0] != t.shape[0]:
        raise ConfigurationError(
            f"q has {q.shape[0]} rows; expected {t.shape[0]} (one per time in t)"
        )
    n = q.shape[1]
    if robot is None:
        robot = getattr(getattr(traj, "controller", None), "robot", None)
        robot = robot if isinstance(robot, Robot) else None
    names = tuple(getattr(traj, "coordinate_names", None) or ())
    kinds: tuple[str | None, ...] = (None,) * n
    if robot is not None:
        names = names or tuple(robot.coordinate_names)
        kinds = tuple(robot.joint_kinds) if len(robot.joint_kinds) == n else kinds
        m = int(robot.m)
    elif (u := _array(traj, "u", 2)) is not None or (u := _array(traj, "tau", 2)) is not None:
        m = u.shape[1]
    else:
        raise ConfigurationError(
            "cannot tell the actuated coordinates: the trajectory has no u or tau"
        )
    if not 0 < m < n:
        raise ConfigurationError(f"{m} actuated of {n} coordinates: expected 0 < m < n")
    if len(names) != n:
        names = tuple(f"q{i}" for i in range(n))
    return _Layout(names, kinds, n - m, m, n)


def _unit(layout: _Layout, i: int, angles: str, field: str) -> tuple[str, float]:
    """Unit and scale of coordinate i's position (``field="q"``), velocity (``"v"``) or
    generalised force (``"u"``); none when the joint kind is not known."""
    if layout.kinds[i] is None:
        return "", 1.0
    angular, per = layout.kinds[i] in _ANGULAR, "/s" if field == "v" else ""
    if field == "u":
        return ("[N m]" if angular else "[N]"), 1.0
    if angular and angles == "deg":
        return f"[deg{per}]", _DEG
    return f"[{'rad' if angular else 'm'}{per}]", 1.0


def _check_angles(angles: str) -> None:
    if angles not in ("rad", "deg"):
        raise ConfigurationError(f"angles must be 'rad' or 'deg', got {angles!r}")


@dataclass(frozen=True)
class _Item:
    traj: TrajectoryLike
    label: str | None
    color: str | tuple[float, ...] | None

    @property
    def t(self) -> FloatArray:
        """The sample times [s]."""
        return np.asarray(self.traj.t, dtype=float)


def _items(
    trajs: Sequence[TrajectoryLike], labels: Sequence[str] | None, robot: Robot | None = None
) -> tuple[list[_Item], _Layout]:
    if isinstance(trajs, (str, bytes)) or not isinstance(trajs, Iterable):
        raise ConfigurationError(
            f"trajs must be a sequence of trajectories, got {type(trajs).__name__} {trajs!r:.60}"
        )
    trajs = list(trajs)
    if not trajs:
        raise ConfigurationError("no trajectory to plot")
    if labels is not None:
        if isinstance(labels, (str, bytes)) or not isinstance(labels, Sequence):
            raise ConfigurationError(
                f"labels must be None or a sequence of strings, got {type(labels).__name__} "
                f"{labels!r:.60}"
            )
        if len(labels) != len(trajs):
            raise ConfigurationError(f"{len(labels)} labels for {len(trajs)} trajectories")
    layout = _layout(trajs[0], robot)
    for k, tr in enumerate(trajs[1:], start=1):
        if ((other := _layout(tr, robot)).s, other.m) != (layout.s, layout.m):
            raise ConfigurationError(
                f"trajectory {k} has (s, m) = ({other.s}, {other.m}); expected "
                f"({layout.s}, {layout.m}) like trajectory 0"
            )
    count = len(trajs)
    if count == 1:
        return [_Item(trajs[0], labels[0] if labels else None, None)], layout
    from matplotlib import colormaps

    cmap = colormaps["viridis" if count > 10 else "tab10"]
    colors = [cmap(k / (count - 1)) if count > 10 else cmap(k) for k in range(count)]
    names = [str(lb) for lb in labels] if labels is not None else [f"#{k}" for k in range(count)]
    for k, status in enumerate(getattr(tr, "status", "success") for tr in trajs):
        if isinstance(status, str) and status != "success":
            names[k] += f" ({status})"
    return [_Item(tr, lb, c) for tr, lb, c in zip(trajs, names, colors, strict=False)], layout


def _switch_indices(traj: TrajectoryLike) -> IntArray:
    """Indices k such that the set point changes between samples k and k+1."""
    if (q_star := _array(traj, "q_star", 2)) is None:  # fewer than 2 samples: none either
        return np.zeros(0, dtype=int)
    return np.flatnonzero(np.any(np.diff(q_star, axis=0) != 0.0, axis=1))


def _draw_setpoints(ax: Axes, items: list[_Item], i: int, scale: float) -> None:
    """Dashed step lines of q*_i(t); one black line when every trajectory shares it."""
    stars = [(it, qs) for it in items if (qs := _array(it.traj, "q_star", 2)) is not None]
    if not stars:
        return
    t0, first = stars[0][0].t, stars[0][1]
    shared = all(np.array_equal(qs, first) and np.array_equal(it.traj.t, t0) for it, qs in stars)
    for it, qs in stars[:1] if shared else stars:
        ax.plot(
            it.t,
            qs[:, i] * scale,
            linestyle="--",
            linewidth=1.0,
            color="k" if shared else it.color,
            drawstyle="steps-post",
            label="set point" if shared else f"set point {it.label}",
            gid=f"q_star[{i}]",
        )


def _grid(axes: Sequence[Axes]) -> None:
    """A light grid in each axes, no margin on t, the t label under the last."""
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.margins(x=0)
    axes[-1].set_xlabel("t [s]")


def _legend(fig: FigureBase, ax: Axes, count: int, own: bool, below: bool = False) -> None:
    """One legend entry per trajectory of a sweep, from the first ``count`` lines of ``ax``
    (set points left out): above the figure when it is this module's (``own``; below it when
    a title takes the top), else inside ``ax`` (the caller's figure is left alone)."""
    lines = [ln for ln in ax.get_lines() if not (ln.get_gid() or "").startswith("q_star")]
    if not own:
        ax.legend(handles=lines[:count], fontsize="small")
        return
    fig.legend(
        handles=lines[:count],
        loc="outside lower center" if below else "outside upper center",
        ncols=min(count, 6),
        fontsize="small",
    )


# --------------------------------------------------------------------------- drawers
def _draw_coordinates(
    axes: Sequence[Axes], items: list[_Item], layout: _Layout, angles: str, field: str
) -> None:
    """One axes per coordinate: its positions (``field="q"``, with the set points dashed)
    or its velocities (``field="v"``)."""
    base = "q" if field == "q" else r"\dot q"
    for i, ax in enumerate(axes):
        unit, scale = _unit(layout, i, angles, field)
        symbol = layout.symbol(i, base)
        for it in items:
            x = _required(it.traj, field, 2)[:, i] * scale
            ax.plot(it.t, x, color=it.color, label=it.label or symbol, gid=f"{field}[{i}]")
        if field == "q":
            _draw_setpoints(ax, items, i, scale)
        ax.set_ylabel(f"{symbol} {layout.names[i]} {unit}".rstrip())
    axes[0].set_title("positions" if field == "q" else "velocities")


def _columns(
    axes: object, counts: Sequence[int], what: str, size: tuple[float, float]
) -> tuple[Figure, list[list[Axes]]]:
    """Columns of stacked Axes, ``counts[k]`` in column k: side by side on a new Figure of
    ``size`` [inches], or the caller's ``axes`` split in that order."""
    if axes is not None:
        fig, axs, _ = _panels(axes, sum(counts), what, (0.0, 0.0))
        starts = np.cumsum([0, *counts])
        return fig, [axs[a:b] for a, b in zip(starts[:-1], starts[1:], strict=True)]
    fig = _figure(*size)
    subs = fig.subfigures(1, len(counts), squeeze=False)[0]
    return fig, [_stack(sub, c) for sub, c in zip(subs, counts, strict=True)]


def _stack(fig: FigureBase, count: int) -> list[Axes]:
    """``count`` Axes stacked in one column of ``fig`` (a Figure or SubFigure), sharing t."""
    return list(fig.subplots(count, 1, sharex=True, squeeze=False)[:, 0])


def _draw_motion(
    groups: list[list[Axes]], items: list[_Item], layout: _Layout, angles: str, show_tau: bool
) -> None:
    """The columns positions, velocities and input of :func:`_columns`' ``groups``, with
    their grids and t labels (no legend, no title)."""
    _draw_coordinates(groups[0], items, layout, angles, "q")
    _draw_coordinates(groups[1], items, layout, angles, "v")
    _draw_input(groups[2], items, layout, show_tau)
    for group in groups:
        _grid(group)


def _gain_series(traj: TrajectoryLike, m: int) -> tuple[FloatArray, str]:
    """K(q_u(t)) for m = 1, det K(q_u(t)) for m > 1, with its axis label."""
    K = getattr(traj, "K", None)
    if m == 1 and K is not None:
        return np.asarray(K, dtype=float).reshape(len(K), -1)[:, 0], "$K(q_u)$"
    if (det := getattr(traj, "det_K", None)) is None:  # one of the two is there (_has_gain)
        det = np.linalg.det(np.asarray(K, dtype=float))
    return np.asarray(det, dtype=float).reshape(-1), r"$\det K(q_u)$"


def _has_gain(traj: TrajectoryLike) -> bool:
    return getattr(traj, "K", None) is not None or getattr(traj, "det_K", None) is not None


def _input_panels(items: list[_Item], layout: _Layout) -> int:
    """Panels of the input plot: one per actuated coordinate, plus K (or det K) when any
    trajectory recorded it (a controller other than the PID-PBC records no u and no K)."""
    return layout.m + int(any(_has_gain(it.traj) for it in items))


def _draw_input(axes: Sequence[Axes], items: list[_Item], layout: _Layout, show_tau: bool) -> None:
    """One axes per actuated coordinate: u_j (tau_j for a controller that records no u,
    and also tau_j dotted with ``show_tau``), then K(q_u) or det K(q_u) when recorded."""
    no_u = all(_array(it.traj, "u", 2) is None for it in items)
    for j, ax in enumerate(axes[: layout.m]):
        sub = "" if layout.m == 1 else f"_{{{j + 1}}}"
        u_sym, tau_sym = f"$u{sub}$", rf"$\tau{sub}$"
        for it in items:
            u, tau = _array(it.traj, "u", 2), _array(it.traj, "tau", 2)
            x, name, symbol = (u, "u", u_sym) if u is not None else (tau, "tau", tau_sym)
            if x is None:
                raise ConfigurationError("the trajectory has neither u nor tau")
            ax.plot(it.t, x[:, j], color=it.color, label=it.label or symbol, gid=f"{name}[{j}]")
            if show_tau and u is not None and tau is not None:
                label = f"{tau_sym} {it.label}" if it.label else tau_sym
                ax.plot(it.t, tau[:, j], ":", color=it.color, label=label, gid=f"tau[{j}]")
        i = layout.s + j
        unit = _unit(layout, i, "rad", "u")[0]
        ax.set_ylabel(f"{tau_sym if no_u else u_sym} {layout.names[i]} {unit}".rstrip())
        if show_tau:
            ax.legend(fontsize="small")
    gains = [it for it in items if _has_gain(it.traj)]
    axes[0].set_title("input and nonlinear gain" if gains else "input")
    for it in gains:
        series, ylabel = _gain_series(it.traj, layout.m)
        axes[-1].plot(it.t, series, color=it.color, label=it.label or ylabel, gid="K")
        axes[-1].set_ylabel(ylabel)


def _rises(
    t: FloatArray, x: FloatArray, switches: IntArray, rtol: float, atol: float, who: str
) -> tuple[IntArray, str]:
    """The steps x[k] -> x[k+1] that increase by more than ``atol + rtol * max|x|`` (the
    indices k) and the verdict on ``who`` in words.

    Steps across a set-point switch are skipped: H_d and U are functions of q* and jump there.
    """
    tol = atol + rtol * float(np.max(np.abs(x[np.isfinite(x)]), initial=0.0))
    dx = np.diff(x)
    valid = np.isfinite(dx)
    valid[switches[switches < dx.size]] = False
    rising = np.flatnonzero(valid & (dx > tol))
    if rising.size == 0:
        rise = float(np.max(dx[valid], initial=0.0))
        return rising, f"{who} non-increasing (largest rise {rise:.2g} <= tolerance {tol:.2g})"
    k = rising[np.argmax(dx[rising])]
    return rising, (
        f"{who} INCREASES at {rising.size} steps: max rise {dx[k]:.3g} at t = {t[k + 1]:.3g} s "
        f"(tolerance {tol:.2g})"
    )


def _controller_lyapunov(traj: TrajectoryLike) -> FloatArray | None:
    """V(q, qdot) of the set point in force at each sample, from the controller's own
    ``lyapunov(q, v)`` (e.g. the LQR's quadratic one), for a trajectory without H_d and U;
    ``None`` when the controller has none."""
    ctrl: Any = getattr(traj, "controller", None)
    if getattr(ctrl, "lyapunov", None) is None or getattr(traj, "q_star", None) is None:
        return None
    q, v, q_star = (np.asarray(getattr(traj, f), dtype=float) for f in ("q", "v", "q_star"))
    out = np.empty(len(q))
    current = ctrl
    for k in range(len(q)):
        if not np.array_equal(q_star[k], current.q_star):
            current = ctrl.with_setpoint(q_star[k])
        out[k] = current.lyapunov(q[k], v[k])
    return out


def _lyapunov_series(traj: TrajectoryLike) -> list[tuple[str, FloatArray, str, str]]:
    """(field, values, line style, symbol) of the Lyapunov-type signals of a trajectory:
    H_d and U of the PID-PBC, else V of the controller's ``lyapunov``."""
    pidpbc = (("H_d", "-", "$H_d$"), ("U", "--", "$U$"))
    out = [(f, x, style, sym) for f, style, sym in pidpbc if (x := _array(traj, f, 1)) is not None]
    if not out and (v := _controller_lyapunov(traj)) is not None:
        out.append(("V", v, "-", "$V$"))
    return out


def _draw_lyapunov(
    ax: Axes, items: list[_Item], rtol: float = 1e-6, atol: float = 1e-9, sweep: bool = False
) -> None:
    """H_d and U (or V) of each trajectory, their rises marked, the set-point switches dotted;
    the verdict of :func:`_rises` annotated, but on a sweep (whose legend has two columns)."""
    notes = []
    only_v = True
    for it in items:
        t, switches = it.t, _switch_indices(it.traj)
        for field, x, style, symbol in _lyapunov_series(it.traj):
            only_v = only_v and field == "V"
            label = symbol if it.label is None else f"{symbol} {it.label}"
            ax.plot(t, x, linestyle=style, color=it.color, label=label, gid=field)
            who = symbol if it.label is None else f"{symbol} ({it.label})"
            rising, note = _rises(t, x, switches, rtol, atol, who)
            notes.append(note)
            if rising.size:
                marks: dict[str, Any] = {"label": f"{symbol} increases", "gid": f"{field}:increase"}
                ax.plot(t[rising + 1], x[rising + 1], "rx", **marks)
        for k in switches:
            ax.axvline(t[k + 1], color="0.5", linestyle=":", linewidth=1.0, gid="switch")
    if notes and not sweep:
        ax.text(
            0.99,
            0.97,
            "\n".join(notes),
            transform=ax.transAxes,
            ha="right",
            va="top",
            fontsize="small",
            color="red" if any("INCREASES" in n for n in notes) else "green",
            bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"},
            gid="lyapunov-check",
        )
    if only_v:  # a controller other than the PID-PBC, e.g. the LQR's (x - x*)^T P (x - x*)
        ax.set_ylabel("$V$")
        ax.set_title(r"Lyapunov function of the controller, $V$")
    else:
        ax.set_ylabel("$H_d$, $U$ [J]")
        ax.set_title(r"Lyapunov function: $\dot H_d = -\|y_d\|^2_{K_P} \leq 0$")
    ax.legend(fontsize="small", ncols=2 if sweep else 1)


# --------------------------------------------------------------------------- public API
def plot_positions(
    traj: TrajectoryLike,
    *,
    angles: str = "rad",
    title: str | None = None,
    robot: Robot | None = None,
    axes: Sequence[Axes] | NDArray[np.object_] | None = None,
) -> Figure:
    """Positions q(t), one axes per coordinate, set points q*(t) dashed (Figs. 3, 6, 9).

    Args:
        traj: a :class:`~pidpbc_pin.simulation.Trajectory`.
        angles: unit of revolute coordinates, ``"rad"`` or ``"deg"``.
        title: figure title.
        robot: the Robot, for units, when the trajectory has no ``controller`` (e.g. loaded
            from a file); revolute coordinates are then in [rad], prismatic in [m].
        axes: the caller's matplotlib Axes to draw on, n of them (one per coordinate, in
            ``traj.coordinate_names`` order), as a sequence or an array as ``plt.subplots``
            returns (read in C order); default a new Figure.

    Returns:
        The :class:`matplotlib.figure.Figure` (new, or the root Figure holding ``axes``);
        axes ``i`` holds coordinate ``i`` of ``traj.coordinate_names`` (``q_u`` first): a
        solid line of q_i [rad] or [m] and a dashed one of q*_i, against t [s].

    Raises:
        ConfigurationError: a bad trajectory or unit, or ``axes`` not n distinct Axes.
    """
    return _plot("plot_positions", "positions", [traj], None, robot, axes, title, 1.0, angles)


def plot_velocities(
    traj: TrajectoryLike,
    *,
    angles: str = "rad",
    title: str | None = None,
    robot: Robot | None = None,
    axes: Sequence[Axes] | NDArray[np.object_] | None = None,
) -> Figure:
    """Velocities qdot(t) [rad/s] or [m/s], one axes per coordinate (Figs. 4, 7, 10).

    Args:
        traj: a :class:`~pidpbc_pin.simulation.Trajectory`.
        angles: unit of revolute coordinates, ``"rad"`` or ``"deg"``.
        title: figure title.
        robot: the Robot, for units, when the trajectory has no ``controller`` (e.g. loaded
            from a file); revolute coordinates are then in [rad], prismatic in [m].
        axes: the caller's matplotlib Axes to draw on, n of them (one per coordinate), as a
            sequence or an array (read in C order); default a new Figure.

    Returns:
        The :class:`matplotlib.figure.Figure` (new, or the root Figure holding ``axes``).

    Raises:
        ConfigurationError: a bad trajectory or unit, or ``axes`` not n distinct Axes.
    """
    return _plot("plot_velocities", "velocities", [traj], None, robot, axes, title, 1.0, angles)


def _plot(
    what: str,
    quantity: str,
    trajs: Sequence[TrajectoryLike],
    labels: Sequence[str] | None,
    robot: Robot | None,
    axes: object,
    title: str | None,
    margin: float,
    angles: str = "rad",
    show_tau: bool = False,
    rtol: float = 1e-6,
    atol: float = 1e-9,
) -> Figure:
    """The function ``what`` (a one-quantity plot, or :func:`plot_sweep` of one quantity):
    ``quantity`` (of :data:`_QUANTITIES`, not "all") of ``trajs`` on stacked axes, the
    caller's ``axes`` or those of a new Figure 7 in wide and ``margin`` + 1.8 in a row tall
    (n rows for the positions or velocities, m + 1 for the input, 2 for the Lyapunov
    functions), then a sweep's legend (:func:`_legend`) and the title."""
    _check_angles(angles)
    items, layout = _items(trajs, labels, robot)
    if what == "plot_lyapunov" and not _lyapunov_series(items[0].traj):
        raise ConfigurationError(
            "the trajectory has neither H_d nor U, and its controller no lyapunov(q, v)"
        )
    count = {"positions": layout.n, "velocities": layout.n, "lyapunov": 1}.get(quantity)
    rows = {"positions": layout.n, "velocities": layout.n, "input": layout.m + 1}.get(quantity, 2)
    arg = "ax" if what == "plot_lyapunov" else "axes"
    size = (7.0, margin + 1.8 * rows)
    fig, axs, own = _panels(axes, count or _input_panels(items, layout), what, size, arg)
    if quantity == "input":
        _draw_input(axs, items, layout, show_tau)
    elif quantity == "lyapunov":
        _draw_lyapunov(axs[0], items, rtol, atol, sweep=what == "plot_sweep")
    else:
        _draw_coordinates(axs, items, layout, angles, "q" if quantity == "positions" else "v")
    _grid(axs)
    if quantity != "lyapunov" and len(items) > 1:
        _legend(fig, axs[0], len(items), own)
    if title:
        fig.suptitle(title)
    return fig


def plot_input(
    traj: TrajectoryLike,
    *,
    show_tau: bool = False,
    title: str | None = None,
    robot: Robot | None = None,
    axes: Sequence[Axes] | NDArray[np.object_] | None = None,
) -> Figure:
    """Input u(t) and the nonlinear gain K(q_u(t)) of eq. (15) [bark0] (Figs. 5, 8, 11).

    One axes per actuated coordinate with u_j [N] (prismatic) or [N m] (revolute), then one
    with K(q_u) when m = 1, or det K(q_u) when m > 1 (the well-posedness condition A5 asks
    that it never vanishes). A trajectory without K (e.g. of an LQR) has no gain panel.

    Args:
        traj: a :class:`~pidpbc_pin.simulation.Trajectory`.
        show_tau: also draw the applied generalised force tau (dotted), which differs from u
            by the cancelled potential term of eq. (4) [utau].
        title: figure title.
        robot: the Robot, for units, when the trajectory has no ``controller`` (e.g. loaded
            from a file); revolute coordinates are then in [rad], prismatic in [m].
        axes: the caller's matplotlib Axes to draw on: m of them, plus one for K when the
            trajectory recorded K or det K, as a sequence or an array (read in C order);
            default a new Figure.

    Returns:
        The :class:`matplotlib.figure.Figure` (new, or the root Figure holding ``axes``).

    Raises:
        ConfigurationError: a bad trajectory, or ``axes`` of the wrong count.
    """
    return _plot("plot_input", "input", [traj], None, robot, axes, title, 1.0, show_tau=show_tau)


def plot_lyapunov(
    traj: TrajectoryLike,
    *,
    rtol: float = 1e-6,
    atol: float = 1e-9,
    title: str | None = None,
    robot: Robot | None = None,
    ax: Axes | None = None,
) -> Figure:
    """H_d(t) and U(t) [J], which the theory says never increase (eqs. (29) [dotu], (30) [uequhd]).

    For a controller without them (e.g. :class:`~pidpbc_pin.LQR`), V(t) of its own
    ``lyapunov(q, v)`` at the set point in force, checked the same way.

    Steps where either increases by more than ``atol + rtol * max|H|`` are marked with red
    crosses and reported in a red annotation; otherwise a green one states the largest rise
    found. Set-point switches (where q* and so H_d change) are drawn as dotted vertical lines
    and steps across them are not checked.

    Args:
        traj: a :class:`~pidpbc_pin.simulation.Trajectory` with fields ``H_d`` and ``U``.
        rtol: relative tolerance of the monotonicity check [-].
        atol: absolute tolerance of the monotonicity check [J].
        title: figure title.
        robot: the Robot, for units, when the trajectory has no ``controller`` (e.g. loaded
            from a file); revolute coordinates are then in [rad], prismatic in [m].
        ax: the caller's matplotlib Axes to draw on; default a new Figure.

    Returns:
        The :class:`matplotlib.figure.Figure` (new, or the root Figure holding ``ax``).

    Raises:
        ConfigurationError: no Lyapunov-type signal, a bad tolerance, or ``ax`` not Axes.
    """
    rtol = validation.number("rtol", rtol, low=0.0)
    atol = validation.number("atol", atol, low=0.0)
    # 3.6 in tall: no margin
    return _plot(
        "plot_lyapunov", "lyapunov", [traj], None, robot, ax, title, 0.0, rtol=rtol, atol=atol
    )


def plot_trajectory(
    traj: TrajectoryLike,
    *,
    angles: str = "rad",
    show_tau: bool = False,
    lyapunov: bool = True,
    title: str | None = None,
    robot: Robot | None = None,
    axes: Sequence[Axes] | NDArray[np.object_] | None = None,
) -> Figure:
    """Everything in one figure: positions, velocities, input and K, and H_d, U.

    Args:
        traj: a :class:`~pidpbc_pin.simulation.Trajectory`.
        angles: unit of revolute coordinates, ``"rad"`` or ``"deg"``.
        show_tau: also draw tau beside u.
        lyapunov: add the column of :func:`plot_lyapunov` (when the trajectory has H_d or U).
        title: figure title; defaults to the robot name (on a new Figure only).
        robot: the Robot, for units, when the trajectory has no ``controller``.
        axes: the caller's matplotlib Axes to draw on, in the order n positions, n
            velocities, the panels of :func:`plot_input` (m, plus one for K when recorded),
            then one for H_d and U when ``lyapunov`` and the trajectory has them; a sequence
            or an array (read in C order). Default a new Figure of side-by-side columns.

    Returns:
        The :class:`matplotlib.figure.Figure` (new, or the root Figure holding ``axes``).

    Raises:
        ConfigurationError: a bad trajectory or unit, or ``axes`` of the wrong count.
    """
    _check_angles(angles)
    items, layout = _items([traj], None, robot)
    has_lyap = validation.flag("lyapunov", lyapunov) and bool(_lyapunov_series(traj))
    counts = [layout.n, layout.n, _input_panels(items, layout)] + ([1] if has_lyap else [])
    size = (4.2 * len(counts), 1.0 + 1.7 * max(layout.n, layout.m + 1))
    fig, groups = _columns(axes, counts, "plot_trajectory", size)
    if has_lyap:
        _draw_lyapunov(groups[3][0], items)
    _draw_motion(groups, items, layout, angles, show_tau)
    name = getattr(traj, "robot_name", None) if axes is None else None
    if title or name:
        fig.suptitle(title or str(name))
    return fig


def plot_sweep(
    trajs: Sequence[TrajectoryLike],
    labels: Sequence[str] | None = None,
    *,
    quantity: str = "all",
    angles: str = "rad",
    title: str | None = None,
    robot: Robot | None = None,
    axes: Sequence[Axes] | NDArray[np.object_] | None = None,
) -> Figure:
    """Overlay several trajectories, e.g. a gain sweep as in Figs. 3-11 of the paper.

    Args:
        trajs: trajectories of the same robot (same s and m).
        labels: one legend entry per trajectory, e.g. ``["k_a = 10", "k_a = 50"]``.
        quantity: ``"positions"``, ``"velocities"``, ``"input"``, ``"lyapunov"``, or
            ``"all"`` for positions, velocities and input side by side in one figure.
        angles: unit of revolute coordinates, ``"rad"`` or ``"deg"``.
        title: figure title.
        robot: the Robot, for units, when the trajectory has no ``controller`` (e.g. loaded
            from a file); revolute coordinates are then in [rad], prismatic in [m].
        axes: the caller's matplotlib Axes to draw on, as many as the quantity has panels:
            n for positions or velocities, those of :func:`plot_input` for the input, one
            for ``"lyapunov"``, and for ``"all"`` the three groups in that order; a sequence
            or an array (read in C order). The legend then goes in the first Axes. Default a
            new Figure.

    Returns:
        One :class:`matplotlib.figure.Figure` (new, or the root Figure holding ``axes``);
        each axes holds one line per trajectory, in the order given, plus the dashed set
        point (one black line when every trajectory shares it).

    Raises:
        ConfigurationError: trajectories of different robots, bad labels, an unknown
            quantity or unit, or ``axes`` of the wrong count.
    """
    _check_angles(angles)
    if quantity not in _QUANTITIES:
        raise ConfigurationError(f"quantity must be one of {_QUANTITIES}, got {quantity!r}")
    if quantity != "all":
        return _plot("plot_sweep", quantity, trajs, labels, robot, axes, title, 1.4, angles)
    items, layout = _items(trajs, labels, robot)
    counts = [layout.n, layout.n, _input_panels(items, layout)]
    size = (12.6, 1.4 + 1.7 * max(layout.n, layout.m + 1))
    fig, groups = _columns(axes, counts, "plot_sweep", size)
    _draw_motion(groups, items, layout, angles, False)
    _legend(fig, groups[0][0], len(items), axes is None, below=bool(title))
    if title:
        fig.suptitle(title)
    return fig


def save_figure(
    fig: Figure, path: str | os.PathLike[str], *, dpi: float = 150, **kwargs: Any
) -> str:
    """Write a figure to ``path`` (format from the suffix: .png, .pdf, .svg...).

    Creates missing parent folders. The image is ``figsize * dpi`` pixels, e.g. 7 x 3.6 in
    at 150 dpi gives 1050 x 540 px; pass ``bbox_inches="tight"`` to crop instead. The file
    is written to a temporary name beside ``path`` and renamed when complete, so an
    interrupted save never leaves a truncated image (:func:`pidpbc_pin._files.atomic_write`).

    Args:
        fig: a Figure from one of the ``plot_*`` functions (or any matplotlib Figure).
        path: file to write; a name without suffix gets matplotlib's default format's.
        dpi: resolution [dots per inch].
        **kwargs: passed to :meth:`matplotlib.figure.Figure.savefig`.

    Returns:
        The path written, as a string.

    Raises:
        ConfigurationError: ``fig`` is not a figure, ``path`` is empty, a folder, in a
            folder that cannot be created or written, or names an unknown format.
    """
    if not hasattr(fig, "savefig") or not hasattr(fig, "canvas"):
        raise ConfigurationError(
            f"fig must be a matplotlib Figure, got {type(fig).__name__} {fig!r:.60}"
        )
    dpi = _check_dpi(dpi)
    path = check_output_path(path, "path", create_parents=True)
    fmt = kwargs.pop("format", None) or os.path.splitext(path)[1][1:].lower()
    if not fmt:
        import matplotlib

        fmt = str(matplotlib.rcParams["savefig.format"])
        path = f"{path}.{fmt}"
    supported = fig.canvas.get_supported_filetypes()
    if fmt not in supported:
        raise ConfigurationError(
            f"path = {path!r}: unknown figure format {fmt!r}; accepted: "
            + ", ".join(sorted(supported))
        )
    with atomic_write(path, "wb", argument="path") as f:
        fig.savefig(f, dpi=dpi, format=fmt, **kwargs)
    return path


def _check_dpi(dpi: object) -> float:
    if isinstance(dpi, bool) or not isinstance(dpi, (int, float, np.integer, np.floating)):
        raise ConfigurationError(f"dpi must be a positive number, got {type(dpi).__name__} {dpi!r}")
    if not 1 <= dpi <= 10_000:  # also refuses NaN
        raise ConfigurationError(f"dpi must be in [1, 10000], got {dpi!r}")
    return float(dpi)


# --------------------------------------------------------------------------- basin maps
_BASIN_STYLE = {
    "converged": ("o", "tab:green"),
    "unsettled": ("^", "tab:olive"),
    "diverged": ("x", "tab:red"),
    "stopped": ("s", "tab:orange"),
}
_OTHER_COLOURS = ("tab:blue", "tab:purple", "tab:brown", "tab:gray")


def _check_basin(basin: object, what: str) -> None:
    if not isinstance(basin, BasinMap):
        raise ConfigurationError(
            f"{what} must be a BasinMap (from pp.basin_map), got {type(basin).__name__} "
            f"{basin!r:.60}"
        )
    if not basin.axes:
        raise ConfigurationError(
            f"{what} was made from an explicit array of states; plot_basin draws maps over a "
            "grid {joint: values} of one or two coordinates"
        )


def _region_slice(
    region: RegionEstimate, basin: BasinMap, resolution: int
) -> tuple[list[FloatArray], NDArray[np.bool_]]:
    """The at-rest slice of a RegionEstimate over the span of the map's axes (the other
    coordinates at q*): the axis values and the membership (bool array)."""
    idx = [list(basin.coordinate_names).index(a) for a in basin.axes]
    spans = [np.linspace(v.min(), v.max(), resolution) for v in basin.values]
    inside = np.zeros([resolution] * len(spans), dtype=bool)
    q = np.array(basin.q_star, dtype=float)
    for k in np.ndindex(inside.shape):
        q[idx] = [span[j] for span, j in zip(spans, k, strict=True)]
        inside[k] = region.contains(q)  # at rest
    return spans, inside


def _scatter_outcomes(
    ax: Axes,
    grid: IntArray,
    x: FloatArray,
    y: FloatArray,
    prefix: str | None = None,
    legend: bool = True,
) -> None:
    """A marker per initial state of a map at (x, y), styled by its outcome
    (:data:`_BASIN_STYLE`). In the legend (when ``legend``) as the outcome's name, or as
    ``"prefix: outcome (count)"``."""
    for k, name in enumerate(BASIN_OUTCOMES):
        sel = grid == k
        if np.any(sel):
            marker, colour = _BASIN_STYLE[name]
            label = name if prefix is None else f"{prefix}: {name} ({int(sel.sum())})"
            ax.scatter(
                x[sel], y[sel], marker=marker, c=colour, s=22, label=label if legend else None
            )


def _draw_basin(
    ax: Axes,
    basin: BasinMap,
    others: Sequence[BasinMap],
    labels: list[str],
    region: RegionEstimate | None,
    resolution: int,
) -> None:
    """:func:`plot_basin` over one coordinate (a row of markers a map) or two."""
    ax.set_xlabel(basin.axes[0])
    if len(basin.axes) == 1:
        maps = [basin, *others]
        for row, bm in enumerate(maps):
            _scatter_outcomes(ax, bm.grid(), bm.values[0], np.full(bm.shape, row), legend=row == 0)
        if region is not None:
            spans, inside = _region_slice(region, basin, resolution)
            label = f"certified region at rest ({inside.mean():.0%})"
            ax.fill_between(
                spans[0], -0.4, len(maps) - 0.6, where=inside, color="k", alpha=0.12, label=label
            )
        ax.set_yticks(range(len(maps)), labels)
        ax.set_ylim(-0.6, len(maps) - 0.4)
        return
    xx, yy = np.meshgrid(*basin.values, indexing="ij")
    _scatter_outcomes(ax, basin.grid(), xx, yy, prefix=labels[0])
    for colour, name, other in zip(itertools.cycle(_OTHER_COLOURS), labels[1:], others):
        ox, oy = np.meshgrid(*other.values, indexing="ij")
        z = other.converged.reshape(other.shape).astype(float)
        if 0.0 < z.mean() < 1.0:
            ax.contour(ox, oy, z, levels=[0.5], colors=[colour], linewidths=2.0)
            what = "boundary of its converged points"
        else:
            what = "converged everywhere" if z.mean() == 1.0 else "converged nowhere"
        label = f"{name}: {what} ({other.fraction:.0%})"
        ax.plot([], [], color=colour, lw=2.0, label=label)  # the legend's entry
    if region is not None:
        spans, inside = _region_slice(region, basin, resolution)
        rx, ry = np.meshgrid(*spans, indexing="ij")
        if inside.any():
            ax.contourf(rx, ry, inside.astype(float), levels=[0.5, 1.5], colors=["k"], alpha=0.15)
            ax.contour(rx, ry, inside.astype(float), levels=[0.5], colors=["k"], linestyles="--")
        label = f"certified region at rest ({inside.mean():.0%} of this slice)"
        ax.plot([], [], "k--", label=label)
    ax.set_ylabel(basin.axes[1])


def plot_basin(
    basin: BasinMap,
    region: RegionEstimate | None = None,
    others: Sequence[BasinMap] = (),
    labels: Sequence[str] | None = None,
    ax: Axes | None = None,
    resolution: int = 25,
) -> Figure | SubFigure:
    """Draw a :class:`~pidpbc_pin.analysis.basin.BasinMap`, with a certified region and
    other controllers' maps on the same axes.

    Over a 2-D grid each initial state is a marker (green o converged, olive triangle
    unsettled, red x diverged, orange square stopped); each map of ``others`` is drawn as
    the boundary (contour) of its converged points; ``region`` (a
    :class:`~pidpbc_pin.RegionEstimate`) as its slice at rest (v = 0, the coordinates off
    the grid at q*), shaded inside a dashed line, evaluated by ``region.contains`` on a
    ``resolution`` x ``resolution`` grid spanning the map. Over a 1-D grid every map is one
    row of markers and the region a shaded band.

    Args:
        basin: the map (over a grid ``{joint: values}`` of one or two coordinates).
        region: a RegionEstimate of the same robot, or ``None``.
        others: further maps over the same coordinates (e.g. the LQR's).
        labels: legend names of ``basin`` and each of ``others``.
        ax: matplotlib axes to draw on; default a new Figure.
        resolution: points per axis of the region's slice, 2 to 400.

    Returns:
        The Figure (the one holding ``ax`` when it is given, which may be a SubFigure).

    Raises:
        ConfigurationError: not a BasinMap, maps over other coordinates, a bad region,
            labels or resolution.
    """
    _check_basin(basin, "basin")
    if not isinstance(others, (list, tuple)):
        raise ConfigurationError(f"others must be a list of BasinMap, got {others!r:.60}")
    for i, other in enumerate(others):
        _check_basin(other, f"others[{i}]")
        if other.axes != basin.axes:
            raise ConfigurationError(
                f"others[{i}] maps {other.axes}; expected the same coordinates {basin.axes}"
            )
    if region is not None and not callable(getattr(region, "contains", None)):
        raise ConfigurationError(f"region must be a RegionEstimate, got {region!r:.60}")
    if not 2 <= validation.integer("resolution", resolution) <= 400:
        raise ConfigurationError(f"resolution must be an integer in [2, 400], got {resolution!r}")
    names = [basin.controller] + [o.controller for o in others]
    if labels is not None:
        ok = isinstance(labels, (list, tuple)) and len(labels) == len(names)
        if not ok or not all(isinstance(x, str) for x in labels):
            raise ConfigurationError(
                f"labels must be {len(names)} strings (basin, then each of others), got "
                f"{labels!r:.80}"
            )
        names = list(labels)
    size = (6.4, 5.4 if len(basin.axes) == 2 else 2.4 + 0.5 * len(names))
    ax = _panels(ax, 1, "plot_basin", size, arg="ax")[1][0]
    _draw_basin(ax, basin, others, names, region, int(resolution))
    title = f"basin map, t_final = {basin.t_final:g} s, tolerance {basin.tolerance:g}"
    ax.set_title(title, fontsize="medium")
    ax.legend(fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.13), ncols=2)
    return ax.figure
