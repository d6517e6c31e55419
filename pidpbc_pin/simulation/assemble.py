"""From the records of a run to the :class:`Trajectory` (diagnostics deferred)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import PidPbcError
from .closed_loop import ClosedLoop
from .trajectory import DIAGNOSTICS, Trajectory, limit_report

__all__ = ["assemble"]


def _commanded(loop: ClosedLoop, q: np.ndarray, v: np.ndarray, xi: np.ndarray,
               seg: np.ndarray) -> np.ndarray:
    """The controller's torque at every sample (continuous controller)."""
    N, m = len(q), loop.m
    tau = np.empty((N, m))
    controllers = loop.opts.controllers
    for k in range(N):
        try:
            tk, _ = controllers[seg[k]].control(q[k], v[k], xi[k])
        except (PidPbcError, np.linalg.LinAlgError):  # undefined at a stop sample
            tk = np.nan
        tau[k] = tk
    return tau


def _plant_signals(loop: ClosedLoop, t: np.ndarray, q: np.ndarray, v: np.ndarray,
                   tau: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    plant = loop.plant
    N = len(t)
    dist = None
    if plant.has_disturbance:
        dist = np.array([plant.disturbance(float(tk)) for tk in t]).reshape(N, loop.m)
    qdd = np.empty((N, loop.n))
    for k in range(N):
        ok = np.all(np.isfinite(tau[k]))
        qdd[k] = plant.acceleration(float(t[k]), q[k], v[k], tau[k]) if ok else np.nan
    return qdd, dist


def _deferred(controllers: tuple[Any, ...], q: np.ndarray, v: np.ndarray, xi: np.ndarray,
              tau: np.ndarray, seg: np.ndarray) -> Any:
    """The thunk that evaluates the controllers' diagnostics, segment by segment."""
    if not all(callable(getattr(c, "diagnostics", None)) for c in controllers):
        return None

    def evaluate() -> dict[str, Any]:
        N = len(q)
        out: dict[str, Any] = {}
        for i, c in enumerate(controllers):
            rows = np.flatnonzero(seg == i)
            if rows.size == 0:
                continue
            values = c.diagnostics(q[rows], v[rows], xi[rows], tau[rows])
            for name, val in values.items():
                if name not in DIAGNOSTICS or val is None:
                    continue
                val = np.asarray(val, dtype=float)
                if name not in out:
                    out[name] = np.full((N,) + val.shape[1:], np.nan)
                out[name][rows] = val
        return out

    return evaluate


def _limit_reports(loop: ClosedLoop, tau_cmd: np.ndarray, v: np.ndarray) -> dict[str, Any]:
    plant = loop.plant
    out: dict[str, Any] = {"torque_saturation": None, "velocity_limit": None}
    if plant.limits is not None:
        if loop.sampled:
            ticks = np.array(loop.ticks).reshape(len(loop.ticks), loop.m)
            out["torque_saturation"] = limit_report(ticks, plant.limits, "ticks")
        else:
            out["torque_saturation"] = limit_report(tau_cmd, plant.limits, "samples")
    vel = np.asarray(getattr(plant.robot, "velocity_limits", np.full(loop.n, np.inf)))
    if np.any(np.isfinite(vel)):
        out["velocity_limit"] = limit_report(v, vel, "samples")
    return out


def assemble(loop: ClosedLoop, status: str, message: str, wall: float) -> Trajectory:
    """The :class:`Trajectory` of a finished run."""
    r, n, o = loop.records, loop.n, loop.opts
    N = len(r.t)
    t = np.array(r.t, dtype=float)
    X = np.array(r.x).reshape(N, 2 * n)
    q, v = X[:, :n].copy(), X[:, n:].copy()
    xi = np.array(r.xi, dtype=float).reshape(N, loop.k)
    seg = np.array(r.seg, dtype=int)
    if loop.sampled:
        tau_cmd = np.array(r.tau, dtype=float).reshape(N, loop.m)
    else:
        tau_cmd = _commanded(loop, q, v, xi, seg)
    tau = np.array([loop.plant.saturate(row) for row in tau_cmd]).reshape(N, loop.m)
    qdd, dist = _plant_signals(loop, t, q, v, tau)
    q_star = np.array([o.controllers[i].q_star for i in seg], dtype=float).reshape(N, n)
    ctrl = o.ctrl
    thunk = _deferred(o.controllers, q, v, xi, tau, seg)
    diag = {name: None for name in DIAGNOSTICS}
    return Trajectory(
        t=t, q=q, v=v, qdd=qdd, tau=tau, q_star=q_star, **diag,
        dissipation=np.array(r.w, dtype=float) if o.record_dissipation else None,
        status=status, message=message, coordinate_names=tuple(ctrl.robot.coordinate_names),
        robot_name=str(getattr(ctrl.robot, "name", "")), setpoint_times=o.setpoint_times,
        control_period=o.control_period, form=str(getattr(ctrl, "form", "")),
        nfev=loop.monitor.nfev, wall_time=wall, controller=ctrl, xi=xi,
        tau_command=tau_cmd if loop.plant.limits is not None else None, disturbance=dist,
        plant_name=str(getattr(loop.plant.robot, "name", "")), engine="pinocchio",
        _deferred=thunk, **_limit_reports(loop, tau_cmd, v),
    )
