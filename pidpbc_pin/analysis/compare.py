"""Side by side: PID-PBC, the LQR baseline and any other controller on the same scenarios.

:func:`compare` answers the question the paper's conclusion asks (compare transients and
estimated domains of attraction): for each controller one row of

* the transient of nominal runs from rest (settling time, overshoot, peak torque, final
  error), on the nominal model, over a horizon long enough for that controller (from its own
  decay rate, see :func:`horizon`) unless the scenarios fix one;
* the certified region (:func:`~pidpbc_pin.region_of_attraction`: the share of the domain's
  samples, at rest, inside the certified sub-level set);
* the simulated basin (:func:`~pidpbc_pin.basin_map`: the share of a grid that converges);
* the success rate of a robustness sweep: the same nominal starts on plants that are not
  the model (+-20 % on every mass and length of a bundled model through
  ``pp.load_model(name, **params)``, else every link's mass and inertia scaled), with
  seeded sensor noise on a sampled-data loop, and with the torque saturated, each from the
  engine's plant options (``plant=``, ``feedback=Feedback(control_period=...,
  measurement_noise=...)``, ``torque_limits=``).

Every run is seeded and deterministic: the same call gives the same table.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from .. import _progress, validation
from .._lazy import LazyModule
from ..batch import BatchResult, simulate_many
from ..errors import ConfigurationError, PidPbcError
from ..models import MODELS, load_model, urdf_path
from ..protocols import RobotLike, TrajectoryLike
from ..reports import Result, Table
from ..robot import Robot
from ..simulation import (
    CONVERGENCE_Q_TOL,
    CONVERGENCE_V_TOL,
    SETTLE_FRACTION,
    Controller,
    Feedback,
    Solver,
    Trajectory,
)
from ._types import DomainLike, GridLike, NoiseLike
from .basin import BasinMap, basin_map
from .region import RegionEstimate, region_of_attraction

if TYPE_CHECKING:
    import pandas as pd
else:
    pd = LazyModule("pandas", hint="pip install 'pidpbc_pin[pandas]'")

#: The keywords of one robustness run's ``simulate`` call (``plant=``, ``torque_limits=``...).
_Options = dict[str, object]


__all__ = [
    "HORIZON_CAP",
    "HORIZON_GAIN",
    "ROBUST_KINDS",
    "Comparison",
    "ComparisonRow",
    "Scenarios",
    "compare",
    "horizon",
    "mismatched_plants",
]

_log = logging.getLogger(__name__)

#: The kinds of robustness runs, in the order of the table's columns.
ROBUST_KINDS = ("model", "noise", "saturation")

#: Allowance for the transient of the slowest mode over its pure exponential decay in
#: :func:`horizon`: the error may grow to this many times the initial error before it
#: decays (non-normal modes, overshoot), so c = ln(HORIZON_GAIN e_0 / tol).
HORIZON_GAIN = 10.0
#: Default longest horizon of :func:`horizon` [s] (``Scenarios.max_t_final``).
HORIZON_CAP = 120.0

#: The velocity tolerance of a run per unit of its position tolerance [1/s]: the ratio of
#: the trajectory's defaults (``CONVERGENCE_V_TOL / CONVERGENCE_Q_TOL``).
_V_PER_Q = CONVERGENCE_V_TOL / CONVERGENCE_Q_TOL


def _number(
    name: str, value: object, *, high: float = math.inf, open_low: bool = True, unit: str = ""
) -> None:
    """Refuse ``Scenarios.<name>`` unless a number in (0, high), [0, high) if not ``open_low``."""
    val = validation.real(f"Scenarios.{name}", value, f"a number {unit}")
    if not ((val > 0 if open_low else val >= 0) and val < high and math.isfinite(val)):
        bracket = "(" if open_low else "["
        raise ConfigurationError(
            f"Scenarios.{name} must be in {bracket}0, {high:g}) {unit}, got {value!r}"
        )


@dataclass(frozen=True)
class Scenarios:
    """What :func:`compare` runs (every field checked on construction).

    Attributes:
        q0: nominal initial configurations from rest [rad]/[m]: given as an array-like
            (k, n) or (n,), kept as a read-only (k, n) array.
        t_final: duration of the nominal and robustness runs [s]: with ``horizon="auto"``
            the shortest, each controller running for :func:`horizon` (at least this, at
            most ``max_t_final``); with ``horizon="fixed"`` exactly this for every one.
        grid: the basin map's grid (as for :func:`~pidpbc_pin.basin_map`), or ``None``
            (no basin column).
        basin_t_final: duration of the basin runs [s] (default: each controller's horizon).
        domain: configuration box of the certified region (``None``: the robot's default).
        region_samples: samples of :func:`~pidpbc_pin.region_of_attraction`.
        mass_length: relative model error of the robustness sweep, in [0, 1): two plants,
            every mass and length times (1 - e) and times (1 + e); 0 disables.
        plants: explicit mismatched plants (Robots with the same joints) instead.
        noise: std (q, qdot) of the sensor noise [rad]/[m], [rad/s]/[m/s] of the noisy
            runs (a number or a pair), or ``None`` (none).
        control_period: sampling period of the noisy runs [s].
        saturation: torque limit of the saturated runs as a fraction, in (0, 1], of the
            smallest nominal peak torque of the controllers compared (the same limit for
            all), or ``None`` (none).
        tolerance: convergence tolerance of the nominal and basin runs [rad]/[m]: a nominal
            run converged when ``Trajectory.is_converged(q_tol=tolerance, v_tol=10 *
            tolerance)`` (1/s times the position tolerance, the ratio of the trajectory's
            defaults): it reached the end, and |q - q*| and |qdot| stayed within them over
            the last 10 % of the run.
        robust_tolerance: convergence tolerance of the robustness runs [rad]/[m] (the same
            test with this tolerance).
        seed: seed of the region samples and the noise: an int >= 0, a
            ``numpy.random.Generator`` or a ``numpy.random.SeedSequence``, stored as the int
            it stands for (:func:`~pidpbc_pin.validation.seed`; a Generator is drawn from
            once, when the Scenarios is made).
        n_jobs: worker processes of the batches (``simulate_many``).
        horizon: ``"auto"`` (default) or ``"fixed"``, see ``t_final``.
        max_t_final: the longest horizon ``"auto"`` gives [s] (default :data:`HORIZON_CAP`).
    """

    q0: np.ndarray
    t_final: float = 10.0
    grid: GridLike | None = None
    basin_t_final: float | None = None
    domain: DomainLike = None
    region_samples: int = 512
    mass_length: float = 0.2
    plants: Sequence[Robot] | None = None
    noise: NoiseLike | None = (1e-3, 1e-2)
    control_period: float = 0.005
    saturation: float | None = 0.75
    tolerance: float = 1e-3
    robust_tolerance: float = 0.05
    seed: int = 0
    n_jobs: int = 1
    horizon: str = "auto"
    max_t_final: float = HORIZON_CAP

    def __post_init__(self) -> None:
        try:
            q0 = np.array(self.q0, dtype=float)
        except (TypeError, ValueError, OverflowError) as exc:
            raise ConfigurationError(
                f"Scenarios.q0 must be configurations (k, n) or (n,), got {self.q0!r:.60}"
            ) from exc
        q0 = q0[None, :] if q0.ndim == 1 else q0
        if q0.ndim != 2 or q0.size == 0 or not np.all(np.isfinite(q0)):
            raise ConfigurationError(
                f"Scenarios.q0 must be finite configurations (k, n) or (n,), got shape "
                f"{np.shape(self.q0)}"
            )
        q0.setflags(write=False)
        object.__setattr__(self, "q0", q0)
        _number("t_final", self.t_final, unit="[s]")
        if not isinstance(self.horizon, str) or self.horizon not in ("auto", "fixed"):
            raise ConfigurationError(
                f"Scenarios.horizon must be 'auto' or 'fixed', got {self.horizon!r:.40}"
            )
        _number("max_t_final", self.max_t_final, unit="[s]")
        if self.max_t_final < self.t_final:
            raise ConfigurationError(
                f"Scenarios.max_t_final ({self.max_t_final:g} s) must be at least t_final "
                f"({self.t_final:g} s)"
            )
        if self.basin_t_final is not None:
            _number("basin_t_final", self.basin_t_final, unit="[s]")
        validation.samples(self.region_samples, "Scenarios.region_samples")
        _number("mass_length", self.mass_length, high=1.0, open_low=False)
        _number("control_period", self.control_period, high=self.t_final, unit="[s]")
        if self.saturation is not None:
            _number("saturation", self.saturation, high=1.0 + 1e-12)
        _number("tolerance", self.tolerance, unit="[rad]/[m]")
        _number("robust_tolerance", self.robust_tolerance, unit="[rad]/[m]")
        # an int, a Generator (drawn from once, here) or a SeedSequence: stored as the int
        # it stands for, so that the scenarios (and a comparison's to_dict) replay exactly
        object.__setattr__(self, "seed", validation.seed(self.seed, "Scenarios.seed"))
        if validation.integer("Scenarios.n_jobs", self.n_jobs) == 0:
            raise ConfigurationError("Scenarios.n_jobs must be a nonzero integer, got 0")
        if self.noise is not None:
            try:
                std = np.array(self.noise, dtype=float).reshape(-1)
            except (TypeError, ValueError, OverflowError):
                std = np.full(1, np.nan)  # refused below
            if std.size not in (1, 2) or not np.all(np.isfinite(std)) or np.any(std < 0):
                raise ConfigurationError(
                    "Scenarios.noise must be one or two finite stds >= 0 (std_q, std_qdot), got "
                    f"{self.noise!r:.60}"
                )
        if self.plants is not None and (
            isinstance(self.plants, (str, bytes, Mapping)) or not isinstance(self.plants, Sequence)
        ):
            raise ConfigurationError(
                f"Scenarios.plants must be a sequence of Robots, got {self.plants!r:.60}"
            )


# ---------------------------------------------------------------------------- plants
def _scale_xml(xml: str, factor: float) -> str:
    """Every link's mass and inertia tensor in a URDF scaled by ``factor``."""

    def scale(match: re.Match[str]) -> str:
        return f'{match.group(1)}="{float(match.group(2)) * factor!r}"'

    def tag(match: re.Match[str]) -> str:  # a <mass value> or an <inertia i..>
        return re.sub(r'\b(value|i[xyz]{2})\s*=\s*"([^"]+)"', scale, match.group(0))

    return re.sub(r"<(?:mass|inertia)\b[^>]*>", tag, xml)


def mismatched_plants(robot: Robot, error: float) -> list[tuple[str, Robot]]:
    """Two plants with a relative model error ``error``: (label, Robot) pairs.

    For a bundled model loaded with its default parameters every parameter whose name
    says mass or length (not a rail's half-length) is multiplied by (1 - error), then by
    (1 + error), through ``pp.load_model(name, **params)``: the masses, the inertias that
    follow from them, the lengths and the equilibrium torques all change. For any other
    robot every link's mass and inertia tensor in its URDF is scaled instead (lengths kept).
    """
    if not error:
        return []
    name, xml = robot.name, robot.urdf_xml
    if xml is None:
        raise ConfigurationError(
            f"robot {name!r} has no URDF text to scale: give Scenarios(plants=[...])"
        )
    bundled = name in MODELS and xml == urdf_path(name).read_text(encoding="utf-8")
    out = []
    for factor in (1.0 - error, 1.0 + error):
        if bundled:
            params = {
                f.name: cast(float, f.default) * factor
                for f in fields(MODELS[name].params_type)
                if "mass" in f.name or ("length" in f.name and "half" not in f.name)
            }
            plant = load_model(name, **params)
        else:
            plant = Robot.from_urdf(
                _scale_xml(xml, factor),
                actuated=list(robot.actuated_joints),
                gravity=robot.gravity,
                springs={j: (sp.stiffness, sp.rest) for j, sp in robot.springs.items()} or None,
                package_dirs=list(robot.package_dirs),
                name=name,
            )
        out.append((f"model x{factor:g}", plant))
    return out


# ---------------------------------------------------------------------------- result
@dataclass(frozen=True)
class ComparisonRow:
    """One controller's row of a :class:`Comparison` (see :func:`compare`).

    Attributes:
        label: the controller's name in the table.
        settling_time: largest 2 % settling time of the converged nominal runs [s].
        overshoot: largest overshoot of a displaced coordinate past q*, relative to its
            initial displacement, over the converged nominal runs [%].
        peak_torque: max |tau_i| over the converged nominal runs (m,) [N]/[N m]. (These
            three are NaN when no nominal run converged.)
        final_error: max |q(t_final) - q*| over all the nominal runs [rad]/[m] (NaN when
            every run raised).
        nominal_converged: nominal runs that converged, of ``nominal_runs``.
        region_fraction: the certified region's share of the domain (NaN: no certificate).
        basin_fraction: the basin map's converged share (NaN: no grid).
        robust_success: converged share of all robustness runs (NaN: none).
        robust_by_kind: converged share per kind of :data:`ROBUST_KINDS` present.
        robust_runs: number of robustness runs.
        t_final: the horizon of this controller's nominal and robustness runs [s].
        decay_rate: the decay rate its horizon comes from, -max Re of ``ctrl.poles()``
            [1/s] (NaN: not used or not available).
        notes: why a column is missing, and where the horizon comes from.
    """

    label: str
    settling_time: float
    overshoot: float
    peak_torque: np.ndarray
    final_error: float
    nominal_converged: int
    nominal_runs: int
    region_fraction: float = math.nan
    basin_fraction: float = math.nan
    robust_success: float = math.nan
    robust_by_kind: dict[str, float] = field(default_factory=dict)
    robust_runs: int = 0
    t_final: float = math.nan
    decay_rate: float = math.nan
    notes: tuple[str, ...] = ()


_COLUMNS = (
    ("nominal", "nominal", "{}"),
    ("settling [s]", "settling_time", "{:.3g}"),
    ("overshoot [%]", "overshoot", "{:.3g}"),
    ("peak |tau|", "peak", "{:.4g}"),
    ("final error", "final_error", "{:.2e}"),
    ("certified", "region_fraction", "{:.1%}"),
    ("basin", "basin_fraction", "{:.1%}"),
    ("robust", "robust_success", "{:.0%}"),
    ("horizon [s]", "t_final", "{:.3g}"),
)


def _entries(row: ComparisonRow) -> dict[str, object]:
    """A row's fields but its label, by name (``overshoot`` as ``overshoot_pct``)."""
    return {
        ("overshoot_pct" if f.name == "overshoot" else f.name): getattr(row, f.name)
        for f in fields(row)[1:]
    }


@dataclass(frozen=True, repr=False, eq=False)
class Comparison(Result):
    """Result of :func:`compare`: one :class:`ComparisonRow` per controller.

    Attributes:
        rows: the rows, in the order of the controllers.
        scenarios: the :class:`Scenarios` run.
        basins: label -> :class:`~pidpbc_pin.analysis.basin.BasinMap` (when a grid was given).
        regions: label -> :class:`~pidpbc_pin.RegionEstimate` (when certified).
        robust_labels: the robustness runs' labels, in order.
        robust_outcomes: label -> per-run outcome (True converged) of those runs.
        robot_name, coordinate_names: the controllers' robot and its coordinate order.

    Summaries, ``to_dict`` and ``to_json`` come from :class:`~pidpbc_pin.reports.Result`;
    ``to_dict`` is a table keyed by label: ``{label: row}``, each row opening with the
    :data:`~pidpbc_pin.reports.SHARED_KEYS`.
    """

    _css = "pidpbc-compare"

    rows: tuple[ComparisonRow, ...]
    scenarios: Scenarios
    basins: dict[str, BasinMap] = field(default_factory=dict)
    regions: dict[str, RegionEstimate] = field(default_factory=dict)
    robust_labels: tuple[str, ...] = ()
    robust_outcomes: dict[str, tuple[bool, ...]] = field(default_factory=dict)
    robot_name: str = ""
    coordinate_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if (
            not isinstance(self.rows, (tuple, list))
            or not all(isinstance(r, ComparisonRow) for r in self.rows)
            or not isinstance(self.scenarios, Scenarios)
        ):
            raise ConfigurationError(
                "Comparison is made by pp.compare(controllers, scenarios); got rows "
                f"{self.rows!r:.40} and scenarios {self.scenarios!r:.40}"
            )

    def __getitem__(self, label: str) -> ComparisonRow:
        for r in self.rows:
            if r.label == label:
                return r
        raise ConfigurationError(
            f"no controller {label!r:.40}; the labels are "
            + ", ".join(repr(r.label) for r in self.rows)
        )

    def _cell(self, row: ComparisonRow, attr: str, fmt: str) -> str:
        if attr == "nominal":
            return f"{row.nominal_converged}/{row.nominal_runs}"
        val = float(np.max(row.peak_torque)) if attr == "peak" else float(getattr(row, attr))
        return "-" if math.isnan(val) else fmt.format(val)

    def to_pandas(self) -> pd.DataFrame:
        """A ``pandas.DataFrame``, one row per controller (index ``controller``)."""
        recs = []
        for r in self.rows:
            rec = {"controller": r.label, **_entries(r)}
            rec["nominal_converged"] = f"{r.nominal_converged}/{r.nominal_runs}"
            for key in ("peak_torque", "nominal_runs", "robust_by_kind", "notes"):
                del rec[key]
            rec.update({f"peak_tau[{j}]": float(v) for j, v in enumerate(r.peak_torque)})
            recs.append(rec | {f"robust[{k}]": v for k, v in r.robust_by_kind.items()})
        return pd.DataFrame(recs).set_index("controller")

    # ------------------------------------------------------------------ Result hooks
    def _arrange(self, head: dict[str, object], content: dict[str, object]) -> dict[str, object]:
        """``{label: {**head, **row}}``: the shared keys in every controller's row."""
        return {label: {**head, **cast(dict[str, object], row)} for label, row in content.items()}

    def _content(self) -> dict[str, object]:
        """One entry per controller, under its label."""
        return {r.label: _entries(r) for r in self.rows}

    def _table(self) -> Table:
        head = ("controller", *(c[0] for c in _COLUMNS))
        body = tuple((r.label, *(self._cell(r, a, f) for _, a, f in _COLUMNS)) for r in self.rows)
        return Table(head, body)

    def _footer(self) -> list[str]:
        sc = self.scenarios
        kinds = ", ".join(sorted({k for r in self.rows for k in r.robust_by_kind}))
        span = (
            f"{sc.t_final:g} s (fixed)"
            if sc.horizon == "fixed"
            else f"each controller's horizon (c / decay rate, at least {sc.t_final:g} s, "
            f"at most {sc.max_t_final:g} s)"
        )
        lines = [
            f"nominal: {sc.q0.shape[0]} start(s) from rest, {span}, converged "
            f"within {sc.tolerance:g}; robust: {kinds or 'none'}, converged within "
            f"{sc.robust_tolerance:g} (seed {sc.seed})"
        ]
        for r in self.rows:
            if r.robust_by_kind:
                lines.append(
                    f"{r.label}: robust "
                    + ", ".join(f"{k} {v:.0%}" for k, v in r.robust_by_kind.items())
                )
            lines += [f"{r.label}: {n}" for n in r.notes]
        return lines

    def _repr_items(self) -> list[str]:
        return [r.label for r in self.rows]


# ---------------------------------------------------------------------------- the runs
def _overshoot(traj: TrajectoryLike, q_star: np.ndarray) -> float:
    """Largest overshoot past q* of the coordinates displaced at t = 0 [%]."""
    d0 = traj.q[0] - q_star
    moved = np.abs(d0) > 1e-9
    # (q* - q)/d0 = -(q - q*) sign(d0)/|d0|: how far past q* per unit of initial displacement
    past = (q_star[moved] - traj.q[:, moved]) / d0[moved]
    return float(100.0 * np.max(past, initial=0.0))  # 0 when none moved or none went past


def horizon(
    ctrl: Controller,
    q0: np.ndarray,
    tolerance: float = CONVERGENCE_Q_TOL,
    t_min: float = 10.0,
    t_max: float = HORIZON_CAP,
) -> tuple[float, float, str]:
    """A run length long enough for ``ctrl`` to converge from ``q0``: (t [s], decay [1/s],
    where it comes from).

    With the decay rate :math:`\\lambda = -\\max \\mathrm{Re}` of the linearised closed
    loop's poles (``ctrl.poles()``, as ``PIDPBC`` and ``LQR`` have) and the largest initial
    error :math:`e_0 = \\max_{k,i} |q_{0,k,i} - q^\\star_i|`, the slowest mode is down to
    ``tolerance`` after :math:`c/\\lambda` with :math:`c = \\ln(g\\, e_0 / \\mathrm{tol})`,
    :math:`g` = :data:`HORIZON_GAIN` allowing for the transient; the run must also stay
    within the tolerance over its last :data:`~pidpbc_pin.simulation.SETTLE_FRACTION`, so

    .. math::

        t = \\min\\Big(t_{max},\\ \\max\\big(t_{min},\\
            \\frac{\\ln(g\\, e_0/\\mathrm{tol})}{(1 - 0.1)\\,\\lambda}\\big)\\Big).

    A controller without ``poles()`` gets ``t_min``; one whose rightmost pole is not in the
    open left half plane (no decay) gets ``t_max``. A linearisation says nothing about
    starts far from q*: the horizon is a length to wait, not a promise to converge.
    """
    q_star = np.asarray(ctrl.q_star, dtype=float)
    e0 = float(np.max(np.abs(np.asarray(q0, dtype=float) - q_star), initial=0.0))
    poles_of = getattr(ctrl, "poles", None)
    if not callable(poles_of):
        return t_min, math.nan, f"no poles(): {t_min:g} s"
    try:
        poles = np.asarray(poles_of(), dtype=complex)
    except (PidPbcError, np.linalg.LinAlgError) as exc:
        return t_min, math.nan, f"no linearisation ({exc}): {t_min:g} s"
    decay = float(-np.max(poles.real)) if poles.size else math.nan
    if not (math.isfinite(decay) and decay > 0):
        return t_max, decay, f"decay rate {decay:.3g} 1/s (no decay): the cap, {t_max:g} s"
    c = math.log(HORIZON_GAIN * max(e0, tolerance) / tolerance)
    t = c / ((1.0 - SETTLE_FRACTION) * decay)
    out = min(t_max, max(t_min, t))
    how = "the cap" if out == t_max < t else "t_final" if out == t_min > t else "c / decay"
    return out, decay, f"decay rate {decay:.3g} 1/s, c = {c:.3g}: {how}, {out:.3g} s"


def _batch(
    ctrl: Controller,
    sc: Scenarios,
    q0s: np.ndarray,
    t_final: float,
    n_out: int,
    tol: float,
    **kw: Any,
) -> tuple[BatchResult, list[Trajectory | None], list[bool]]:
    """``simulate_many`` keeping the trajectories, and whether each run converged
    (``Trajectory.is_converged`` with ``tol`` on |q - q*| and 10/s times it on |qdot|)."""
    solver = Solver(n_out=n_out)
    runs = simulate_many(
        ctrl, q0s, t_final=t_final, solver=solver, n_jobs=sc.n_jobs, keep_trajectories=True, **kw
    )
    trajs = list(runs.trajectories or ())
    ok = [t is not None and bool(t.is_converged(q_tol=tol, v_tol=_V_PER_Q * tol)) for t in trajs]
    return runs, trajs, ok


def _nominal(label: str, ctrl: Controller, sc: Scenarios, t_final: float) -> ComparisonRow:
    """The row of ``ctrl`` with its nominal-run columns filled."""
    runs, every, ok = _batch(ctrl, sc, sc.q0, t_final, 1001, sc.tolerance)
    good = np.array(ok, dtype=bool)
    err = np.abs(runs.final_error).max(axis=1)
    q_star = np.asarray(ctrl.q_star, dtype=float)
    trajs = [t for t, g in zip(every, good, strict=True) if g and t is not None]
    # without a converged run no transient is measured: only the final error says what
    # happened (NaN when every run raised, inf when some converged and others raised)
    some, nan = bool(good.any()), math.nan
    final = float(np.nanmax(err)) if np.any(np.isfinite(err)) else (math.inf if some else nan)
    return ComparisonRow(
        label=label,
        settling_time=float(np.max(runs.settling_time[good])) if some else nan,
        overshoot=max((_overshoot(t, q_star) for t in trajs), default=nan),
        peak_torque=np.max(runs.peak_torque[good], axis=0) if some else np.full(ctrl.robot.m, nan),
        final_error=final,
        nominal_converged=int(good.sum()),
        nominal_runs=len(good),
    )


def _perturbations(
    robot: RobotLike, sc: Scenarios, limit: np.ndarray | None
) -> list[tuple[str, str, _Options]]:
    """(kind, label, simulate keywords) of each robustness run per nominal start."""
    if sc.plants is not None:
        plants = [(str(i), plant) for i, plant in enumerate(sc.plants)]
    elif sc.mass_length and not isinstance(robot, Robot):
        raise ConfigurationError(
            f"the robustness sweep scales the model of a pidpbc_pin.Robot; the controllers' "
            f"robot is a {type(robot).__name__}: give Scenarios(plants=[...]) or mass_length=0"
        )
    else:
        plants = mismatched_plants(robot, sc.mass_length) if isinstance(robot, Robot) else []
    out: list[tuple[str, str, _Options]] = [
        ("model", f"plant {label}", {"plant": plant}) for label, plant in plants
    ]
    if sc.noise is not None and np.any(np.asarray(sc.noise, dtype=float) > 0):
        noise = sc.noise if np.ndim(sc.noise) == 0 else tuple(np.ravel(sc.noise).tolist())
        feedback = Feedback(control_period=sc.control_period, measurement_noise=noise)
        out.append(("noise", f"noise {noise}", {"feedback": feedback}))
    if limit is not None:
        label = "torque limit " + np.array2string(limit, precision=4)
        out.append(("saturation", label, {"torque_limits": limit}))
    return out


def _robust(
    ctrl: Controller, sc: Scenarios, perts: list[tuple[str, str, _Options]], t_final: float
) -> tuple[list[str], list[str], list[bool]]:
    runs_of = [(i, kind, label, kw) for i in range(len(sc.q0)) for kind, label, kw in perts]
    if not runs_of:
        return [], [], []
    seeds = np.random.SeedSequence(sc.seed).spawn(len(runs_of))
    options = [  # the noisy runs get a seed each
        {**kw, "seed": int(s.generate_state(1)[0])} if "feedback" in kw else dict(kw)
        for (*_, kw), s in zip(runs_of, seeds, strict=True)
    ]
    q0s = sc.q0[[i for i, *_ in runs_of]]
    *_, ok = _batch(ctrl, sc, q0s, t_final, 101, sc.robust_tolerance, options=options)
    return [r[1] for r in runs_of], [f"q0[{i}], {label}" for i, _, label, _ in runs_of], ok


def _labels(controllers: Sequence[Controller], labels: object) -> list[str]:
    if labels is None:  # class names (without spaces), numbered from the second on
        names = [type(c).__name__ for c in controllers]
        return [
            f"{x} {names[:i].count(x) + 1}" if x in names[:i] else x for i, x in enumerate(names)
        ]
    if (
        isinstance(labels, str)
        or not isinstance(labels, Sequence)
        or not all(isinstance(x, str) for x in labels)
        or not len(set(labels)) == len(labels) == len(controllers)
    ):
        raise ConfigurationError(
            f"labels must be {len(controllers)} distinct strings, one per controller, got "
            f"{labels!r:.80}"
        )
    return list(labels)


def compare(
    controllers: Sequence[Controller],
    scenarios: Scenarios | Mapping[str, Any],
    labels: Sequence[str] | None = None,
    *,
    progress: bool = False,
) -> Comparison:
    """Compare controllers of one robot on the same scenarios: one table.

    For each controller (a :class:`~pidpbc_pin.PIDPBC`, an :class:`~pidpbc_pin.LQR`, any
    controller of the engine's protocol with ``robot`` and ``q_star``):

    * **nominal runs** from rest at each ``scenarios.q0`` for the controller's own horizon
      (:func:`horizon`: long enough for its slowest linear mode to decay below
      ``tolerance``, at least ``t_final``, at most ``max_t_final``; ``horizon="fixed"``:
      ``t_final`` for all; the table's ``horizon [s]`` column states it): how many
      converged (``Trajectory.is_converged`` within ``tolerance``, settled over the last
      10 %), and over those the largest 2 % settling time
      (``Trajectory.settling_time()``), the largest overshoot past q* of a displaced
      coordinate relative to its initial displacement and the peak |tau| per actuator; the
      largest final error :math:`\\|q(t_{final}) - q^\\star\\|_\\infty` over all of them;
    * the **certified region**'s share of the domain (``region_of_attraction(ctrl,
      domain).fraction``; NaN with a note for a controller without a certificate);
    * the **basin fraction** on ``scenarios.grid`` (:func:`~pidpbc_pin.basin_map`);
    * the **robustness success rate**: the nominal starts on the mismatched plants
      (:func:`mismatched_plants`), with sensor noise on a sampled-data loop, and with the
      torque clipped to ``saturation`` times the smallest nominal peak torque of all
      controllers (one limit for all), over the same horizon; a run succeeds when it
      converged within ``robust_tolerance``.

    Args:
        controllers: the controllers, all of the same robot (same coordinates).
        scenarios: a :class:`Scenarios` (or a dict of its fields).
        labels: names in the table (default: the class names, numbered when repeated).
        progress: a tqdm bar on stderr counting the stages (per controller: nominal runs,
            certified region, basin map when there is a grid, robustness runs).

    Returns:
        A :class:`Comparison` (text, HTML in Jupyter, ``to_pandas()``, ``to_dict()``, and
        the basin maps and regions for :func:`~pidpbc_pin.viz.plots.plot_basin`).

    Raises:
        ConfigurationError: no controllers, controllers of different robots, bad labels
            or scenarios (and what the runs' own validation refuses).
    """
    if isinstance(scenarios, Mapping):
        scenarios = Scenarios(**scenarios)
    if not isinstance(scenarios, Scenarios):
        raise ConfigurationError(
            f"scenarios must be a pp.Scenarios (or a dict of its fields), got {scenarios!r:.60}"
        )
    if (
        isinstance(controllers, (str, bytes, Mapping))
        or not isinstance(controllers, Sequence)
        or not controllers
    ):
        raise ConfigurationError(
            f"controllers must be a non-empty list of controllers, got {controllers!r:.60}"
        )
    for i, c in enumerate(controllers):
        robot = getattr(c, "robot", None)
        if robot is None or not hasattr(c, "q_star") or not hasattr(robot, "coordinate_names"):
            raise ConfigurationError(
                f"controllers[{i}] must be a controller with .robot and .q_star, got "
                f"{type(c).__name__}"
            )
        names = tuple(controllers[0].robot.coordinate_names)  # checked at i = 0
        if tuple(robot.coordinate_names) != names:
            raise ConfigurationError(
                f"controllers[{i}] has coordinates {robot.coordinate_names}; the first has "
                f"{names}: compare controllers of one robot"
            )
    if scenarios.q0.shape[1] != len(names):
        raise ConfigurationError(
            f"Scenarios.q0 has {scenarios.q0.shape[1]} coordinates; the robot has "
            f"{len(names)}: {names}"
        )
    stages = len(controllers) * (3 if scenarios.grid is None else 4)
    with _progress.bar(progress, "compare", total=stages, unit="stage"):
        return _run(list(controllers), scenarios, _labels(controllers, labels))


def _run(controllers: list[Controller], sc: Scenarios, labels: list[str]) -> Comparison:
    if sc.horizon == "fixed":
        spans = [(sc.t_final, math.nan, f"fixed, {sc.t_final:g} s") for _ in controllers]
    else:
        spans = [horizon(c, sc.q0, sc.tolerance, sc.t_final, sc.max_t_final) for c in controllers]
    nominals = []
    for label, c, span in zip(labels, controllers, spans, strict=True):
        _progress.note(f"{label}: nominal runs")
        nominals.append(_nominal(label, c, sc, span[0]))
        _progress.advance()
    limit = None
    if sc.saturation is not None:
        limit = sc.saturation * np.nanmin([n.peak_torque for n in nominals], axis=0)
        limit = np.where(np.isfinite(limit) & (limit > 0), limit, np.inf)
    perts = _perturbations(controllers[0].robot, sc, limit)
    rows: list[ComparisonRow] = []
    regions: dict[str, RegionEstimate] = {}
    basins: dict[str, BasinMap] = {}
    outcomes: dict[str, tuple[bool, ...]] = {}
    for label, ctrl, nominal, span in zip(labels, controllers, nominals, spans, strict=True):
        t_final, decay, how = span
        notes = [] if sc.horizon == "fixed" else [f"horizon: {how}"]
        _progress.note(f"{label}: certified region")
        try:
            regions[label] = region_of_attraction(
                ctrl, sc.domain, samples=sc.region_samples, seed=sc.seed
            )
        except PidPbcError as exc:
            notes.append(f"no certified region: {exc}")
        _progress.advance()
        if sc.grid is not None:
            _progress.note(f"{label}: basin map")
            basins[label] = basin_map(
                ctrl, sc.grid, sc.basin_t_final or t_final, tolerance=sc.tolerance, n_jobs=sc.n_jobs
            )
            _progress.advance()
        _progress.note(f"{label}: robustness runs")
        kinds, run_labels, ok = _robust(ctrl, sc, perts, t_final)
        _progress.advance()
        outcomes[label] = tuple(ok)
        fraction = float(regions[label].fraction) if label in regions else math.nan
        kind_of, ok_of = np.array(kinds), np.array(ok, dtype=bool)
        _log.info("compare: %s done (region %.3g, robust runs %d)", label, fraction, len(ok))
        row = replace(
            nominal,
            region_fraction=fraction,
            basin_fraction=basins[label].fraction if label in basins else math.nan,
            robust_success=float(np.mean(ok)) if ok else math.nan,
            robust_by_kind={
                k: float(ok_of[kind_of == k].mean()) for k in ROBUST_KINDS if k in kinds
            },
            robust_runs=len(ok),
            t_final=t_final,
            decay_rate=decay,
            notes=tuple(notes),
        )
        rows.append(row)
    return Comparison(
        rows=tuple(rows),
        scenarios=sc,
        basins=basins,
        regions=regions,
        robust_labels=tuple(run_labels),
        robust_outcomes=outcomes,
        robot_name=str(controllers[0].robot.name),
        coordinate_names=tuple(controllers[0].robot.coordinate_names),
    )
