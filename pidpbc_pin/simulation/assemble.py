"""From the records of a run to the :class:`Trajectory` (its signals deferred, see
:data:`~pidpbc_pin.simulation.trajectory.LAZY`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import PidPbcError
from .closed_loop import ClosedLoop
from .trajectory import DIAGNOSTICS, LAZY, Trajectory, limit_report

__all__ = ["assemble"]


class _Signals:
    """tau, qdd and the controller's diagnostics at the recorded samples, computed once."""

    def __init__(self, loop: ClosedLoop) -> None:
        r, n = loop.records, loop.n
        N = len(r.t)
        self.loop, self.N = loop, N
        self.t = np.array(r.t, dtype=float)
        X = np.array(r.x).reshape(N, 2 * n)
        self.q, self.v = X[:, :n].copy(), X[:, n:].copy()
        self.xi = np.array(r.xi, dtype=float).reshape(N, loop.k)
        self.seg = np.array(r.seg, dtype=int)
        self.aux = np.array(r.aux, dtype=float).reshape(N, loop.n_aux) if loop.n_aux else None
        self.held = np.array(r.tau, dtype=float).reshape(N, loop.m) if loop.sampled else None
        self._cmd: np.ndarray | None = None
        self._tq: dict[str, np.ndarray] | None = None

    def commanded(self) -> np.ndarray:
        """The controller's torque at every sample (held values with sampled data)."""
        if self._cmd is None:
            if self.held is not None:
                self._cmd = self.held
            else:
                tau = np.empty((self.N, self.loop.m))
                laws = [
                    getattr(c, "control_unchecked", None) or c.control
                    for c in self.loop.opts.controllers
                ]
                q, v, xi, seg = self.q, self.v, self.xi, self.seg
                for k in range(self.N):
                    try:
                        tk, _ = laws[seg[k]](q[k], v[k], xi[k])
                    except (PidPbcError, np.linalg.LinAlgError):  # undefined at a stop sample
                        tk = np.nan
                    tau[k] = tk
                self._cmd = tau
        return self._cmd

    def disturbance(self) -> np.ndarray | None:
        plant = self.loop.plant
        if not plant.has_disturbance:
            return None
        return np.array([plant.disturbance(float(tk)) for tk in self.t]).reshape(self.N, -1)

    def evaluate(self, part: str = "all") -> dict[str, Any]:
        """tau and qdd (``part="signals"``), plus the diagnostics (``"all"``)."""
        if self._tq is None:
            plant = self.loop.plant
            tau = plant.saturate(self.commanded())
            qdd = np.full((self.N, self.loop.n), np.nan)
            ok = np.all(np.isfinite(tau), axis=1)
            accel = self.loop.pinocchio_acceleration() or plant.acceleration
            for k in np.flatnonzero(ok):
                qdd[k] = accel(float(self.t[k]), self.q[k], self.v[k], tau[k])
            self._tq = {"tau": tau, "qdd": qdd}
        if part == "signals":
            return dict(self._tq)
        return {**self._tq, **self.diagnostics(self._tq["tau"])}

    def diagnostics(self, tau: np.ndarray) -> dict[str, Any]:
        controllers = self.loop.opts.controllers
        out: dict[str, Any] = {}
        if not all(callable(getattr(c, "diagnostics", None)) for c in controllers):
            return out
        for i, c in enumerate(controllers):
            rows = np.flatnonzero(self.seg == i)
            if rows.size == 0:
                continue
            aux = None if self.aux is None else self.aux[rows]
            values = c.diagnostics(
                self.q[rows], self.v[rows], self.xi[rows], tau[rows], aux, self.loop.opts.period
            )
            for name, val in values.items():
                if name not in DIAGNOSTICS or val is None:
                    continue
                val = np.asarray(val, dtype=float)
                if name not in out:
                    out[name] = np.full((self.N,) + val.shape[1:], np.nan)
                out[name][rows] = val
        return out


def _limit_reports(loop: ClosedLoop, sig: _Signals) -> dict[str, Any]:
    plant = loop.plant
    out: dict[str, Any] = {"torque_saturation": None, "velocity_limit": None}
    if plant.limits is not None:
        if loop.sampled:
            ticks = np.array(loop.ticks).reshape(len(loop.ticks), loop.m)
            out["torque_saturation"] = limit_report(ticks, plant.limits, "ticks")
        else:
            out["torque_saturation"] = limit_report(sig.commanded(), plant.limits, "samples")
    vel = np.asarray(getattr(plant.robot, "velocity_limits", np.full(loop.n, np.inf)))
    if np.any(np.isfinite(vel)):
        out["velocity_limit"] = limit_report(sig.v, vel, "samples")
    return out


def assemble(loop: ClosedLoop, status: str, message: str, wall: float) -> Trajectory:
    """The :class:`Trajectory` of a finished run."""
    o = loop.opts
    sig = _Signals(loop)
    N, n = sig.N, loop.n
    q_star = np.array([o.controllers[i].q_star for i in sig.seg], dtype=float).reshape(N, n)
    ctrl = o.ctrl
    limited = loop.plant.limits is not None
    deferred: dict[str, Any] = {name: None for name in LAZY}  # evaluated on first access
    return Trajectory(
        t=sig.t,
        q=sig.q,
        v=sig.v,
        q_star=q_star,
        **deferred,
        dissipation=np.array(loop.records.w, dtype=float) if o.record_dissipation else None,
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
        tau_command=sig.commanded() if limited else None,
        disturbance=sig.disturbance(),
        plant_name=str(getattr(loop.plant.robot, "name", "")),
        engine="pinocchio",
        _deferred=sig.evaluate,
        **_limit_reports(loop, sig),
    )
