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
from .protocol import SignalBatchLike, SupportsDiagnostics, SupportsSignalBatch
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
        batches: list[tuple[slice, SignalBatchLike]] = []
        controllers = self.loop.opts.controllers
        if all(callable(getattr(c, "signal_batch", None)) for c in controllers):
            for i, c in enumerate(controllers):
                rows = _rows(self.seg, i)
                if rows.stop > rows.start:
                    aux = None if self.aux is None else self.aux[rows]
                    batch = cast("SupportsSignalBatch", c).signal_batch(
                        self.q[rows], self.v[rows], self.xi[rows], aux, self.loop.opts.period
                    )
                    batches.append((rows, batch))
        return batches

    @functools.cached_property
    def commanded(self) -> np.ndarray:
        """The controller's torque at every sample (held values with sampled data)."""
        if self.held is not None:
            return self.held
        if self.batches:
            pieces = [(rows, batch.torque()) for rows, batch in self.batches]
            return _join(self.N, pieces, (self.loop.m,))
        return self._commanded_per_sample()

    def _commanded_per_sample(self) -> np.ndarray:
        tau = np.empty((self.N, self.loop.m))
        laws = [
            getattr(c, "control_unchecked", None) or c.control for c in self.loop.opts.controllers
        ]
        q, v, xi, seg = self.q, self.v, self.xi, self.seg
        for k in range(self.N):
            try:
                tk, _ = laws[seg[k]](q[k], v[k], xi[k])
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
        tau = self.applied
        plant = self.loop.plant
        ok = np.isfinite(tau).all(axis=1)
        batches = self.batches
        if batches and plant.robot is self.loop.opts.ctrl.robot:
            d = self.disturbance
            force = tau if d is None else tau + d
            extra = None if plant.D is None else -plant.D * self.v
            pieces = [
                (rows, batch.acceleration(force[rows], None if extra is None else extra[rows]))
                for rows, batch in batches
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
            if name in self._values:
                continue
            if name == "tau":
                self._values["tau"] = self.applied
            elif name == "qdd":
                self._values["qdd"] = self.acceleration
            else:
                self._values.update(self.diagnostics(names if part == "all" else (name,)))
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
        controllers = self.loop.opts.controllers
        if not all(callable(getattr(c, "diagnostics", None)) for c in controllers):
            return {name: None for name in DIAGNOSTICS}
        tau, parts = self.applied, []
        for i, c in enumerate(controllers):
            rows = _rows(self.seg, i)
            if rows.stop == rows.start:
                continue
            aux = None if self.aux is None else self.aux[rows]
            values = cast("SupportsDiagnostics", c).diagnostics(
                self.q[rows], self.v[rows], self.xi[rows], tau[rows], aux, self.loop.opts.period
            )
            parts.append((rows, values))
        out = _merge(self.N, parts)
        return {name: out.get(name) for name in DIAGNOSTICS}


#: Diagnostics computed from the same terms, evaluated together when one is read.
_TOGETHER = {
    "y_d": ("y_d", "K", "det_K"),
    "K": ("y_d", "K", "det_K"),
    "det_K": ("y_d", "K", "det_K"),
    "H_d": ("H_d", "U", "z1"),
    "U": ("H_d", "U", "z1"),
}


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
    o = loop.opts
    sig = _Signals(loop, qdd)
    n = loop.n
    set_points = np.array([c.q_star for c in o.controllers], dtype=float).reshape(-1, n)
    q_star = set_points[sig.seg]  # the set point of each sample's segment (N, n)
    ctrl = o.ctrl
    limited = loop.plant.limits is not None
    deferred: dict[str, Any] = {name: None for name in LAZY}  # evaluated on first access
    return Trajectory(
        t=sig.t,
        q=sig.q,
        v=sig.v,
        q_star=q_star,
        **deferred,
        dissipation=sig.w,
        status=status,
        message=message,
        coordinate_names=tuple(ctrl.robot.coordinate_names),
        robot_name=str(getattr(ctrl.robot, "name", "")),
        setpoint_times=o.setpoint_times,
        control_period=o.control_period,
        form=str(getattr(ctrl, "form", "")),
        nfev=loop.monitor.nfev,
        wall_time=wall,
        controller=ctrl,
        xi=sig.xi,
        tau_command=sig.commanded if limited else None,
        disturbance=sig.disturbance,
        plant_name=str(getattr(loop.plant.robot, "name", "")),
        engine="pinocchio",
        _deferred=sig.evaluate,
        **_limit_reports(loop, sig),
    )
