"""From the records of a run to the :class:`Trajectory` (its signals deferred, see
:data:`~pidpbc_pin.simulation.trajectory.LAZY`)."""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import Any, cast

import numpy as np

from ..errors import PidPbcError
from ..protocols import FloatArray, IntArray
from .closed_loop import ClosedLoop
from .protocol import SignalBatchLike
from .trajectory import DIAGNOSTICS, LAZY, Trajectory, limit_report

__all__ = ["assemble"]


class _Signals:
    """tau, qdd and the controller's diagnostics at the recorded samples, each computed
    once, when first asked for.

    A controller with ``signal_batch`` (:class:`~pidpbc_pin.simulation.protocol.
    SupportsSignalBatch`) gives all of them, segment by segment, from one pass of its
    Pinocchio calls a sample; else tau is its law called per sample, qdd the plant's
    acceleration per sample and the diagnostics come from ``diagnostics`` (or are ``None``).
    """

    def __init__(self, loop: ClosedLoop, qdd: FloatArray | None = None) -> None:
        # the records: states in the loop's layout (x = (q, v, xi, aux, w)), held xi and tau
        self.t, X, self.seg, xi_held, tau = loop.records.arrays()
        self.loop, self.N, n = loop, self.t.shape[0], loop.n
        self.q, self.v = X[:, :n].copy(), X[:, n : 2 * n].copy()
        self.xi = (xi_held if loop.sampled else X[:, loop.i_xi : loop.i_aux]).copy()
        self.aux = X[:, loop.i_aux : loop.i_w].copy() if loop.n_aux else None
        self.w = X[:, loop.i_w].copy() if loop.opts.record_dissipation else None
        self.held = tau.copy() if loop.sampled else None
        self._values: dict[str, FloatArray | None] = {} if qdd is None else {"qdd": qdd}

    @functools.cached_property
    def batches(self) -> list[tuple[slice, SignalBatchLike]]:
        """(rows, signal batch) of each segment; empty unless every controller has one.

        A segment's samples are consecutive, so its rows are a slice: the batch reads views
        of the recorded states."""
        return cast("list[tuple[slice, SignalBatchLike]]", self._segments("signal_batch") or [])

    def _segments(self, method: str, *more: str) -> list[tuple[slice, Any]] | None:
        """(rows, ``c.method(q, v, xi, *more, aux, period)``) of each segment with samples, the
        arrays read at its rows (``more``: names of further ones, e.g. ``"applied"``); None
        unless every controller has ``method``
        (:class:`~pidpbc_pin.simulation.protocol.SupportsSignalBatch`,
        :class:`~pidpbc_pin.simulation.protocol.SupportsDiagnostics`)."""
        controllers = self.loop.opts.controllers
        if not all(callable(getattr(c, method, None)) for c in controllers):
            return None
        parts = []
        for i, c in enumerate(controllers):
            rows = _rows(self.seg, i)
            if rows.stop > rows.start:
                args = [getattr(self, name)[rows] for name in ("q", "v", "xi", *more)]
                aux = None if self.aux is None else self.aux[rows]
                parts.append((rows, getattr(c, method)(*args, aux, self.loop.opts.period)))
        return parts

    @functools.cached_property
    def commanded(self) -> np.ndarray:
        """The controller's torque at every sample (held values with sampled data)."""
        if self.held is not None:
            return self.held
        if self.batches:
            pieces = [(rows, batch.torque()) for rows, batch in self.batches]
            return _join(self.N, pieces, (self.loop.m,))
        tau = np.empty((self.N, self.loop.m))
        laws = [
            getattr(c, "control_unchecked", None) or c.control for c in self.loop.opts.controllers
        ]
        for k in range(self.N):
            try:
                tk, _ = laws[self.seg[k]](self.q[k], self.v[k], self.xi[k])
            except (PidPbcError, np.linalg.LinAlgError):  # undefined at a stop sample
                tk = np.nan
            tau[k] = tk
        return tau

    @functools.cached_property
    def disturbance(self) -> np.ndarray | None:
        """The disturbance torque at every sample, or None."""
        plant = self.loop.plant
        if not plant.has_disturbance:
            return None
        return np.array([plant.disturbance(float(tk)) for tk in self.t]).reshape(self.N, -1)

    @functools.cached_property
    def applied(self) -> np.ndarray:
        """The torque applied to the plant (the commanded one, clipped to the limits)."""
        return self.loop.plant.saturate(self.commanded)

    @functools.cached_property
    def acceleration(self) -> np.ndarray:
        """qdd at every sample: the plant's forward dynamics under the applied torque (NaN
        where it is undefined); from the signal batches when the plant is the model."""
        tau, plant = self.applied, self.loop.plant
        ok = np.isfinite(tau).all(axis=1)
        if self.batches and plant.robot is self.loop.opts.ctrl.robot:
            d = self.disturbance
            force = tau if d is None else tau + d
            extra = None if plant.D is None else -plant.D * self.v
            pieces = [
                (rows, batch.acceleration(force[rows], None if extra is None else extra[rows]))
                for rows, batch in self.batches
            ]
            qdd = _join(self.N, pieces, (self.loop.n,))
            qdd[~ok] = np.nan
        else:
            qdd = np.full((self.N, self.loop.n), np.nan)
            for k in np.flatnonzero(ok):
                qdd[k] = plant.acceleration(float(self.t[k]), self.q[k], self.v[k], tau[k])
        return qdd

    def evaluate(self, part: str = "all") -> dict[str, FloatArray | None]:
        """The deferred field ``part`` of :data:`LAZY` (with any computed alongside), or
        every one of them (``"all"``)."""
        names = LAZY if part == "all" else (part,)
        for name in names:
            if name in self._values:  # computed, or given (MuJoCo's qdd)
                continue
            if name in ("tau", "qdd"):
                self._values[name] = self.applied if name == "tau" else self.acceleration
            else:
                self._values.update(self.diagnostics(names))
        return {name: self._values.get(name) for name in LAZY if name in self._values}

    def diagnostics(self, names: Sequence[str]) -> dict[str, FloatArray | None]:
        """The diagnostics ``names`` (``None`` for a controller that gives none), with those
        that come at no extra cost alongside them (:data:`_TOGETHER`: y_d with K and det_K,
        H_d with U and z1), which the trajectory keeps too."""
        names = [name for name in names if name in DIAGNOSTICS]
        batches = self.batches
        if batches:
            wanted = list(dict.fromkeys(x for name in names for x in _TOGETHER.get(name, (name,))))
            tau = self.applied if "u" in wanted else None
            parts = [
                (rows, batch.values(wanted, None if tau is None else tau[rows]))
                for rows, batch in batches
            ]
            merged = _merge(self.N, parts)
            return {name: merged.get(name) for name in wanted}
        given = self._segments("diagnostics", "applied")
        out = {} if given is None else _merge(self.N, given)
        return {name: out.get(name) for name in DIAGNOSTICS}


#: Diagnostics computed from the same terms, evaluated together when one is read.
_GAIN, _ENERGY = ("y_d", "K", "det_K"), ("H_d", "U", "z1")
_TOGETHER = {**dict.fromkeys(_GAIN, _GAIN), **dict.fromkeys(_ENERGY[:2], _ENERGY)}


def _rows(seg: IntArray, i: int) -> slice:
    """The rows of segment i, a slice (a run records its segments one after the other)."""
    return slice(int(np.searchsorted(seg, i, "left")), int(np.searchsorted(seg, i, "right")))


def _merge(
    N: int, parts: list[tuple[slice, Mapping[str, FloatArray | None]]]
) -> dict[str, FloatArray | None]:
    """Per-segment values (rows, {name: array or None}) into arrays over all N samples (NaN
    where no segment gave a value; ``None`` where none did)."""
    pieces: dict[str, list[tuple[slice, np.ndarray]]] = {}
    for rows, values in parts:
        for name, val in values.items():
            if name in DIAGNOSTICS:
                got = pieces.setdefault(name, [])
                if val is not None:
                    got.append((rows, np.asarray(val, dtype=float)))
    return {name: _join(N, p, p[0][1].shape[1:]) if p else None for name, p in pieces.items()}


def _join(N: int, pieces: list[tuple[slice, np.ndarray]], tail: tuple[int, ...]) -> np.ndarray:
    """Per-segment arrays (rows, values of shape (rows, *tail)) as one array over the N
    samples, NaN where none."""
    out = np.full((N, *tail), np.nan)
    for rows, val in pieces:
        out[rows] = val
    return out


def _limit_reports(loop: ClosedLoop, sig: _Signals) -> dict[str, Any]:
    """The torque saturation (at the ticks with sampled data, else at the samples) and the
    velocity limit reports of the run, or None where there are no limits."""
    plant = loop.plant
    out: dict[str, Any] = {"torque_saturation": None, "velocity_limit": None}
    if plant.limits is not None:
        ticks = np.array(loop.ticks).reshape(-1, loop.m)
        seen, where = (ticks, "ticks") if loop.sampled else (sig.commanded, "samples")
        out["torque_saturation"] = limit_report(seen, plant.limits, where)
    vel = np.asarray(getattr(plant.robot, "velocity_limits", np.full(loop.n, np.inf)))
    if np.any(np.isfinite(vel)):
        out["velocity_limit"] = limit_report(sig.v, vel, "samples")
    return out


def assemble(
    loop: ClosedLoop, status: str, message: str, wall: float, qdd: FloatArray | None = None
) -> Trajectory:
    """The :class:`Trajectory` of a finished run; ``qdd`` (N, n) the engine's own
    accelerations at the samples (MuJoCo's), else computed from the plant when asked for."""
    o, sig, ctrl = loop.opts, _Signals(loop, qdd), loop.opts.ctrl
    set_points = np.array([c.q_star for c in o.controllers], dtype=float).reshape(-1, loop.n)
    return Trajectory(
        t=sig.t,
        q=sig.q,
        v=sig.v,
        q_star=set_points[sig.seg],  # the set point of each sample's segment (N, n)
        **cast("dict[str, Any]", dict.fromkeys(LAZY)),  # deferred: evaluated on first access
        dissipation=sig.w,
        status=status,
        message=message,
        coordinate_names=tuple(ctrl.robot.coordinate_names),
        robot_name=str(getattr(ctrl.robot, "name", "")),
        setpoint_times=o.bounds[1:-1],
        control_period=o.period if o.period > 0 else None,
        form=str(getattr(ctrl, "form", "")),
        nfev=loop.monitor.nfev,
        wall_time=wall,
        controller=ctrl,
        xi=sig.xi,
        tau_command=None if loop.plant.limits is None else sig.commanded,
        disturbance=sig.disturbance,
        plant_name=str(getattr(loop.plant.robot, "name", "")),
        engine="pinocchio",
        _deferred=sig.evaluate,
        **_limit_reports(loop, sig),
    )
