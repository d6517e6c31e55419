"""Closed-loop simulation of a robot under the PID-PBC of Romero, Donaire, Ortega (2018).

:func:`simulate` integrates the robot's Pinocchio dynamics (eq. lagr, forward dynamics by
``pin.aba``) in closed loop with a :class:`~pidpbc_pin.controller.PIDPBC`, with scipy's
adaptive integrators (``scipy.integrate.DOP853`` by default), and returns a
:class:`Trajectory`. The state is

.. math::

    x = (q, \\dot q, z_1[, z_2]),

q in the paper's order ``(q_u, q_a)``, :math:`z_1` the PID integrator (eq. pidcon1) and
:math:`z_2` the state of the approximate differentiator (eq. appdif) when the controller uses
``derivative="filtered"``.

Set-point schedules, a sampled-data (zero-order hold) controller, and stop events for a
singular control law (A5 failing along the motion), divergence and non-finite values are
handled here; every stop is reported in :attr:`Trajectory.status` and
:attr:`Trajectory.message`, never as a silent garbage trajectory.
"""

from __future__ import annotations

import csv
import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.integrate import BDF, DOP853, LSODA, RK23, RK45, Radau
from scipy.optimize import brentq

from .errors import ConfigurationError, GainError, SimulationError

__all__ = ["STATUSES", "Trajectory", "simulate"]

#: Possible values of :attr:`Trajectory.status`.
STATUSES = ("success", "singular_gain", "diverged", "nan", "integration_failed")

_METHODS = {
    "DOP853": DOP853,
    "RK45": RK45,
    "RK23": RK23,
    "Radau": Radau,
    "BDF": BDF,
    "LSODA": LSODA,
}
_EPS = np.finfo(float).eps


# ---------------------------------------------------------------------------- Trajectory
@dataclass(repr=False, eq=False)
class Trajectory:
    """Result of :func:`simulate`: the closed-loop signals sampled at the times ``t``.

    Every array has one row per sample. At a set-point change the trajectory holds **two**
    samples at the same instant: the left limit (old set point, :math:`z_1` before its jump)
    and the right limit (new set point, :math:`z_1` after the jump); :meth:`segments` splits
    there. ``q``, ``v`` are continuous across the change; ``z1``, ``tau``, ``u``, ``H_d``,
    ``U`` and ``q_star`` jump.

    Attributes:
        t: sample times (N,) [s], non-decreasing.
        q: configuration (N, n) [m] or [rad], order ``coordinate_names``.
        v: velocity :math:`\\dot q` (N, n) [m/s] or [rad/s].
        qdd: acceleration :math:`\\ddot q` (N, n), from ``pin.aba`` with the applied tau.
        tau: actuated forces applied (N, m) [N] or [N m] (held values with a
            ``control_period``).
        u: the paper's input :math:`u = \\tau - \\nabla V_a(q_a)` (eq. utau), or
            :math:`u = \\tau` for the variant without cancellation (Prop. 4) (N, m).
        z1: PID integrator state (N, m) (eq. pidcon1).
        z2: filter state of eq. appdif (N, m), ``None`` for the exact derivative.
        y_d: the controller's output :math:`y_d = k_a \\dot q_a + (k_a - k_u)
            m_{aa}^{-1} m_{au} \\dot q_u` (eq. yd1) (N, m).
        K: nonlinear gain :math:`K(q_u)` of eq. bark0 (N, m, m).
        det_K: :math:`\\det K(q_u)` (N,).
        H_d: Lyapunov function :math:`H_d(q, \\dot q)` of the set point in force (eq. tilhd).
        U: storage function :math:`U(q, \\dot q, z_1)` of eq. u; along the continuous closed
            loop :math:`\\dot U = -|y_d|^2_{K_P}` (eq. dotu).
        q_star: set point in force at each sample (N, n).
        dissipation: :math:`\\int_0^t |y_d|^2_{K_P}\\, ds` integrated as an extra state
            (N,), when ``simulate(..., record_dissipation=True)``; else ``None``.
        status: one of :data:`STATUSES`.
        message: human-readable outcome, naming the time and state of any stop.
        coordinate_names: joint name of each column of q.
        robot_name: name of the robot.
        setpoint_times: instants [s] of the set-point changes applied.
        control_period: sampling period [s] of the sampled-data controller, or ``None``.
        form: ``"integrator"`` or ``"static"`` (see :func:`simulate`).
        nfev: number of evaluations of the closed-loop vector field.
        wall_time: wall-clock time of the integration [s].
        controller: the controller of the first set point (``None`` after :meth:`load_npz`).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    u: np.ndarray
    z1: np.ndarray
    z2: np.ndarray | None
    y_d: np.ndarray
    K: np.ndarray
    det_K: np.ndarray
    H_d: np.ndarray
    U: np.ndarray
    q_star: np.ndarray
    dissipation: np.ndarray | None = None
    status: str = "success"
    message: str = ""
    coordinate_names: tuple[str, ...] = ()
    robot_name: str = ""
    setpoint_times: tuple[float, ...] = ()
    control_period: float | None = None
    form: str = "integrator"
    nfev: int = 0
    wall_time: float = float("nan")
    controller: Any = field(default=None, compare=False)

    _ARRAYS = ("t", "q", "v", "qdd", "tau", "u", "z1", "z2", "y_d", "K", "det_K", "H_d", "U",
               "q_star", "dissipation")

    # ------------------------------------------------------------------ basics
    @property
    def success(self) -> bool:
        """True when the run reached ``t_final`` without a stop event."""
        return self.status == "success"

    @property
    def qdot(self) -> np.ndarray:
        """Alias of :attr:`v`, :math:`\\dot q` (N, n)."""
        return self.v

    @property
    def t_end(self) -> float:
        """Last sample time [s]: ``t_final`` on success, the stop time otherwise."""
        return float(self.t[-1])

    @property
    def real_time_factor(self) -> float:
        """Simulated time over wall-clock time of the integration (> 1: faster than real time)."""
        return self.t_end / self.wall_time if self.wall_time > 0 else float("inf")

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def __repr__(self) -> str:
        return (
            f"Trajectory({self.robot_name!r}, status={self.status!r}, N={len(self)}, "
            f"t=[{self.t[0]:.4g}, {self.t[-1]:.4g}] s, coordinates={list(self.coordinate_names)})"
        )

    def _index(self, coordinates: Iterable[str | int] | str | int | None) -> list[int]:
        n = self.q.shape[1]
        if coordinates is None:
            return list(range(n))
        if isinstance(coordinates, (str, int, np.integer)):
            coordinates = [coordinates]
        out = []
        for c in coordinates:
            if isinstance(c, (int, np.integer)):
                if not -n <= int(c) < n:
                    raise ConfigurationError(f"coordinate index {c} out of range for n = {n}")
                out.append(int(c) % n)
            elif c in self.coordinate_names:
                out.append(self.coordinate_names.index(c))
            else:
                raise ConfigurationError(
                    f"unknown coordinate {c!r}; coordinates are {list(self.coordinate_names)}"
                )
        return out

    # ------------------------------------------------------------------ analysis
    def final_error(self) -> np.ndarray:
        """Regulation error at the last sample, :math:`q(t_{end}) - q^\\star(t_{end})` (n,)."""
        return self.q[-1] - self.q_star[-1]

    def settling_time(
        self,
        band: float = 0.02,
        coordinates: Iterable[str | int] | str | int | None = None,
        absolute: float | Sequence[float] | None = None,
        reference: str = "initial",
    ) -> float:
        """Time after which every chosen coordinate stays within a band of its final set point.

        With :math:`e_i(t) = q_i(t) - q^\\star_i(t_{end})` the error with respect to the
        **final** set point, coordinate i is inside when :math:`|e_i(t)| \\le b_i`, where

        - ``absolute=None``: :math:`b_i = \\text{band}\\cdot|e_i(t_0)|`, relative to the
          initial error (``reference="initial"``), or to the largest error
          :math:`\\max_t |e_i(t)|` (``reference="peak"``; use it for a coordinate that
          starts near its set point and is then excited, e.g. the pendulum of a
          cart-pendulum after a cart set-point change). A coordinate whose initial error is
          exactly 0 uses its largest error also with ``reference="initial"`` (a band of
          zero width would never be entered);
        - ``absolute=b`` (a number [m]/[rad], or one per chosen coordinate): :math:`b_i = b`.

        The crossing of the band between two samples is located by linear interpolation.

        Returns:
            :math:`t_s - t_0` [s], measured from the first sample (use :meth:`segments` to
            measure from a set-point change); ``0.0`` if the coordinates never leave the
            band; ``inf`` if the last sample is outside the band (never settles); ``nan``
            if the trajectory has fewer than two samples.
        """
        if len(self) < 2:
            return float("nan")
        idx = self._index(coordinates)
        e = np.abs(self.q[:, idx] - self.q_star[-1, idx])
        if absolute is not None:
            b = np.broadcast_to(np.asarray(absolute, dtype=float), (len(idx),)).copy()
            if np.any(b <= 0) or not np.all(np.isfinite(b)):
                raise ConfigurationError(f"absolute band must be finite and > 0, got {absolute!r}")
        else:
            if not (math.isfinite(band) and band > 0):
                raise ConfigurationError(f"band must be finite and > 0, got {band!r}")
            if reference == "initial":
                ref = np.where(e[0] > 0, e[0], e.max(axis=0))
            elif reference == "peak":
                ref = e.max(axis=0)
            else:
                raise ConfigurationError(
                    f"reference must be 'initial' or 'peak', got {reference!r}"
                )
            b = band * ref
        t = self.t
        t_s = t[0]
        for j in range(len(idx)):
            outside = np.flatnonzero(e[:, j] > b[j])
            if outside.size == 0:
                continue
            k = int(outside[-1])
            if k == len(t) - 1:
                return float("inf")
            e0, e1 = e[k, j], e[k + 1, j]
            frac = (e0 - b[j]) / (e0 - e1) if e0 != e1 else 1.0
            t_s = max(t_s, t[k] + frac * (t[k + 1] - t[k]))
        return float(t_s - t[0])

    def segments(self) -> list[Trajectory]:
        """Split at the set-point changes: one :class:`Trajectory` per constant set point.

        Each keeps absolute times; its first sample is the right limit at the change.
        """
        cuts = [0] + [int(i) + 1 for i in np.flatnonzero(np.diff(self.t) == 0.0)] + [len(self)]
        return [self._slice(slice(a, b)) for a, b in zip(cuts[:-1], cuts[1:], strict=True) if b > a]

    def _slice(self, sl: slice) -> Trajectory:
        kw = {}
        for name in self._ARRAYS:
            arr = getattr(self, name)
            kw[name] = None if arr is None else arr[sl]
        t = kw["t"]
        inside = tuple(ts for ts in self.setpoint_times if t[0] < ts <= t[-1])
        return Trajectory(
            **kw,
            status=self.status,
            message=self.message,
            coordinate_names=self.coordinate_names,
            robot_name=self.robot_name,
            setpoint_times=inside,
            control_period=self.control_period,
            form=self.form,
            nfev=self.nfev,
            wall_time=self.wall_time,
            controller=self.controller,
        )

    def sample(self, t: float | Sequence[float] | np.ndarray) -> Trajectory:
        """The trajectory interpolated at times ``t`` [s] (scalar or array within the run).

        q and v use cubic Hermite interpolation with their recorded derivatives (v and qdd),
        the other signals linear interpolation, within each constant-set-point segment
        (right-continuous at a set-point change). ``q_star`` is the set point in force.
        """
        from scipy.interpolate import CubicHermiteSpline

        tq = np.atleast_1d(np.asarray(t, dtype=float))
        if tq.ndim != 1 or not np.all(np.isfinite(tq)):
            raise ConfigurationError(f"t must be finite times, got shape {tq.shape}")
        if tq.size and (tq.min() < self.t[0] or tq.max() > self.t[-1]):
            raise ConfigurationError(
                f"sample times must lie in [{self.t[0]:.6g}, {self.t[-1]:.6g}] s; got "
                f"[{tq.min():.6g}, {tq.max():.6g}]"
            )
        segs = self.segments()
        starts = np.array([s.t[0] for s in segs])
        which = np.clip(np.searchsorted(starts, tq, side="right") - 1, 0, len(segs) - 1)
        out: dict[str, np.ndarray | None] = {}
        for name in self._ARRAYS:
            arr = getattr(self, name)
            out[name] = None if arr is None else np.empty((tq.size,) + arr.shape[1:])
        out["t"] = tq.copy()
        for k, seg in enumerate(segs):
            mask = which == k
            if not np.any(mask):
                continue
            ts = seg.t
            x = tq[mask]
            for name in self._ARRAYS:
                if name == "t" or getattr(seg, name) is None:
                    continue
                arr = getattr(seg, name)
                dst = out[name]
                assert dst is not None
                if len(ts) == 1:
                    dst[mask] = arr[0]
                elif name == "q_star":
                    dst[mask] = arr[np.clip(np.searchsorted(ts, x, side="right") - 1, 0, None)]
                elif name in ("q", "v"):
                    deriv = seg.v if name == "q" else seg.qdd
                    dst[mask] = CubicHermiteSpline(ts, arr, deriv, axis=0)(x)
                else:
                    flat = arr.reshape(len(ts), -1)
                    cols = [np.interp(x, ts, flat[:, i]) for i in range(flat.shape[1])]
                    dst[mask] = np.stack(cols, axis=-1).reshape((x.size,) + arr.shape[1:])
        return Trajectory(
            **out,  # type: ignore[arg-type]
            status=self.status,
            message=self.message,
            coordinate_names=self.coordinate_names,
            robot_name=self.robot_name,
            setpoint_times=self.setpoint_times,
            control_period=self.control_period,
            form=self.form,
            nfev=self.nfev,
            wall_time=self.wall_time,
            controller=self.controller,
        )

    # ------------------------------------------------------------------ files
    def save_npz(self, path: str | os.PathLike[str]) -> None:
        """Write every array and the metadata to a compressed ``.npz`` file."""
        arrays = {n: getattr(self, n) for n in self._ARRAYS if getattr(self, n) is not None}
        meta = {
            "status": np.array(self.status),
            "message": np.array(self.message),
            "coordinate_names": np.array(self.coordinate_names, dtype=str),
            "robot_name": np.array(self.robot_name),
            "setpoint_times": np.array(self.setpoint_times, dtype=float),
            "control_period": np.array(
                np.nan if self.control_period is None else self.control_period
            ),
            "form": np.array(self.form),
            "nfev": np.array(self.nfev),
            "wall_time": np.array(self.wall_time),
        }
        np.savez_compressed(path, **arrays, **meta)

    @classmethod
    def load_npz(cls, path: str | os.PathLike[str]) -> Trajectory:
        """Read a file written by :meth:`save_npz` (the controller is not stored: ``None``)."""
        with np.load(path, allow_pickle=False) as f:
            kw: dict[str, Any] = {n: (f[n] if n in f else None) for n in cls._ARRAYS}
            cp = float(f["control_period"])
            return cls(
                **kw,
                status=str(f["status"]),
                message=str(f["message"]),
                coordinate_names=tuple(str(c) for c in f["coordinate_names"]),
                robot_name=str(f["robot_name"]),
                setpoint_times=tuple(float(x) for x in f["setpoint_times"]),
                control_period=None if math.isnan(cp) else cp,
                form=str(f["form"]),
                nfev=int(f["nfev"]),
                wall_time=float(f["wall_time"]),
                controller=None,
            )

    def columns(self) -> dict[str, np.ndarray]:
        """Flat named columns (the layout of :meth:`to_csv`)."""
        names = self.coordinate_names or tuple(f"q{i}" for i in range(self.q.shape[1]))
        act = names[len(names) - self.tau.shape[1]:]
        cols: dict[str, np.ndarray] = {"t": self.t}
        for key, arr, labels in (
            ("q", self.q, names), ("v", self.v, names), ("qdd", self.qdd, names),
            ("q_star", self.q_star, names), ("tau", self.tau, act), ("u", self.u, act),
            ("z1", self.z1, act), ("z2", self.z2, act), ("y_d", self.y_d, act),
        ):
            if arr is None:
                continue
            for i, lab in enumerate(labels):
                cols[f"{key}[{lab}]"] = arr[:, i]
        m = self.K.shape[1]
        for i in range(m):
            for j in range(m):
                cols[f"K[{i},{j}]"] = self.K[:, i, j]
        cols["det_K"] = self.det_K
        cols["H_d"] = self.H_d
        cols["U"] = self.U
        if self.dissipation is not None:
            cols["dissipation"] = self.dissipation
        return cols

    def to_csv(self, path: str | os.PathLike[str]) -> None:
        """Write the samples as CSV, one row per sample, header ``t, q[joint], ...``.

        Values are written with 17 significant digits (float64 round trip).
        """
        cols = self.columns()
        with open(path, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(cols)
            data = np.column_stack(list(cols.values()))
            for row in data:
                w.writerow([repr(float(x)) for x in row])


# ---------------------------------------------------------------------------- integration
class _NonFinite(Exception):
    """A non-finite torque at a controller tick (a point of the solution) stops the run."""

    def __init__(self, t: float, x: np.ndarray, what: str, status: str = "nan") -> None:
        super().__init__(what)
        self.t, self.x, self.what, self.status = t, x, what, status


@dataclass
class _Monitor:
    """Evaluation count of the vector field and its last non-finite evaluation.

    The vector field never raises: at a non-finite value it returns NaN, which makes the
    scipy integrator reject the step and retry with a smaller one (a trial point far from the
    solution can overflow harmlessly). Only when the integrator then gives up is the run
    stopped, as ``"nan"`` (or ``"singular_gain"``) if the last evaluations were non-finite.
    """

    nfev: int = 0
    bad_nfev: int = -(10**9)
    bad_t: float = float("nan")
    bad_x: np.ndarray | None = None
    bad_what: str = ""
    bad_status: str = "nan"

    def flag(self, t: float, x: np.ndarray, what: str, status: str = "nan") -> None:
        self.bad_nfev, self.bad_t, self.bad_x = self.nfev, t, np.array(x, dtype=float)
        self.bad_what, self.bad_status = what, status

    def flag_trial_state(self, t: float, x: np.ndarray, dim: int) -> None:
        """A non-finite trial state: a consequence of an earlier non-finite value of the same
        step attempt, whose cause is kept, or else an overflow of the trial state itself."""
        if self.recent(dim):
            self.bad_nfev = self.nfev
        else:
            self.flag(t, x, "the integrator's trial state")

    def recent(self, dim: int) -> bool:
        """The last non-finite value came within the last step attempt or so."""
        return self.nfev - self.bad_nfev <= 20 + 2 * dim


@dataclass
class _Stop:
    """Why and where a run stopped; (t_ok, x_ok) is the last point of the solution kept when
    (t, x) is a trial point of the integrator rather than a point of the solution."""

    status: str
    t: float
    x: np.ndarray
    detail: str
    t_ok: float | None = None
    x_ok: np.ndarray | None = None


def _fmt(x: np.ndarray) -> str:
    return np.array2string(np.asarray(x), precision=6, separator=", ", max_line_width=200)


def _integrate(
    fun: Callable[[float, np.ndarray], np.ndarray],
    t0: float,
    x0: np.ndarray,
    t1: float,
    t_out: np.ndarray,
    events: Sequence[Callable[[float, np.ndarray], float]],
    opts: dict[str, Any],
    first_step: float | None,
    progress: Callable[[float], None] | None,
    emit: Callable[[float, np.ndarray], None],
    monitor: _Monitor,
) -> tuple[_Stop | None, float, np.ndarray, float | None]:
    """Integrate x' = fun(t, x) from t0 to t1 with a scipy OdeSolver, sampling at t_out.

    ``t_out`` lies strictly inside (t0, t1); each sample is passed to ``emit(t, x)`` as soon
    as the step covering it is accepted. Event functions are positive inside the admissible
    region; a sign change (+ to -) between two accepted steps is located by Brent's method
    on the solver's dense output, as ``solve_ivp`` does, and stops the run.

    Returns (stop or None, t reached, x reached, last step size).
    """
    if t1 <= t0:
        return None, t0, x0, first_step
    fs = None if first_step is None else min(first_step, t1 - t0)
    solver_cls = opts["cls"]
    kw = {"rtol": opts["rtol"], "atol": opts["atol"]}
    if solver_cls is not LSODA:
        kw["max_step"] = opts["max_step"]
    if not np.all(np.isfinite(fun(t0, x0))):
        # non-finite at a point of the solution itself: nothing to retry
        return (_Stop(monitor.bad_status, t0, np.array(x0, dtype=float), monitor.bad_what),
                t0, x0, None)
    solver = solver_cls(fun, t0, x0, t1, first_step=fs, **kw)
    g_old = [ev(t0, x0) for ev in events]
    k_out = 0
    while True:
        if opts["budget"][0] <= 0:
            y = solver.y.copy()
            detail = (
                f"the step budget max_steps = {opts['max_steps']} is exhausted (the closed loop "
                "needs ever smaller steps: very fast or nearly singular motion)"
            )
            return _Stop("integration_failed", solver.t, y, detail), solver.t, y, None
        opts["budget"][0] -= 1
        msg = solver.step()
        if solver.status == "failed":
            y = np.array(solver.y, dtype=float)
            if monitor.recent(y.size) and monitor.bad_x is not None:
                stop = _Stop(monitor.bad_status, monitor.bad_t, monitor.bad_x, monitor.bad_what,
                             solver.t, y)
            else:
                stop = _Stop("integration_failed", solver.t, y, str(msg))
            return stop, solver.t, y, None
        t_old, t_new = solver.t_old, solver.t
        y_new = solver.y
        if not np.all(np.isfinite(y_new)):
            stop = _Stop("nan", t_new, np.array(y_new, dtype=float), "the integrated state",
                         t_old, None)
            return stop, t_old, y_new, None
        sol = solver.dense_output()
        g_new = [ev(t_new, y_new) for ev in events]
        t_stop, which = None, -1
        for i, (ga, gb) in enumerate(zip(g_old, g_new, strict=True)):
            if ga > 0 and gb <= 0:
                ev = events[i]
                if gb == 0:
                    root = t_new
                else:
                    root = brentq(lambda tt, ev=ev, sol=sol: ev(tt, sol(tt)), t_old, t_new,
                                  xtol=4 * _EPS, rtol=4 * _EPS)
                if t_stop is None or root < t_stop:
                    t_stop, which = root, i
        t_hi = t_new if t_stop is None else t_stop
        while k_out < t_out.size and t_out[k_out] <= t_hi:
            emit(float(t_out[k_out]), np.asarray(sol(t_out[k_out]), dtype=float))
            k_out += 1
        if t_stop is not None:
            x_stop = np.asarray(sol(t_stop), dtype=float)
            return _Stop(_EVENT_STATUS[which], t_stop, x_stop, ""), t_stop, x_stop, None
        g_old = g_new
        if progress is not None:
            progress(t_new)
        if solver.status == "finished":
            step = getattr(solver, "h_abs", None)
            return None, t_new, y_new.copy(), step


_EVENT_STATUS = ("singular_gain", "diverged")


def _as_vector(x: Any, size: int, what: str, names: Sequence[str] | None = None) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 1 or arr.shape[0] != size:
        extra = f" (coordinates {tuple(names)})" if names else ""
        raise ConfigurationError(f"{what} has shape {arr.shape}; expected ({size},){extra}")
    if not np.all(np.isfinite(arr)):
        bad = [int(i) for i in np.flatnonzero(~np.isfinite(arr))]
        which = ", ".join(names[i] for i in bad) if names else ", ".join(map(str, bad))
        raise ConfigurationError(f"{what} has non-finite entries (NaN or inf) at {which}")
    return arr.copy()


def _weight(KP: Any, m: int) -> np.ndarray:
    W = np.asarray(KP, dtype=float)
    if W.ndim == 0:
        return float(W) * np.eye(m)
    if W.ndim == 1:
        return np.diag(W)
    return W


def simulate(
    ctrl: Any,
    q0: Any,
    v0: Any = None,
    t_final: float = 10.0,
    setpoints: Iterable[tuple[float, Any]] = (),
    *,
    z1_0: Any = None,
    z2_0: Any = None,
    form: str = "integrator",
    control_period: float | None = None,
    t_eval: Any = None,
    n_out: int = 1001,
    method: str = "DOP853",
    rtol: float = 1e-9,
    atol: float = 1e-11,
    max_step: float = np.inf,
    det_threshold: float = 1e-3,
    max_state_norm: float = 1e4,
    max_steps: int | None = 1_000_000,
    record_dissipation: bool = False,
    progress: Callable[[float, float], None] | None = None,
) -> Trajectory:
    """Simulate the robot of ``ctrl`` in closed loop with the PID-PBC, from (q0, v0).

    The closed loop is eq. lagr with the actuated forces of the controller,

    .. math::

        M(q)\\ddot q + C(q,\\dot q)\\dot q + \\nabla V(q) = G\\,\\tau(q, \\dot q, z_1[, z_2]),
        \\qquad \\dot z_1 = y_d, \\qquad [\\dot z_2 = b (y_d - z_2)],

    with :math:`\\ddot q` from ``pin.aba`` and :math:`\\tau` from ``ctrl.torque`` (eqs. bark,
    bark0, bfS, or appdif for the filtered derivative).

    **Set-point changes.** The PID's equilibrium is fixed by the constant :math:`\\kappa` in
    the integrated form of the integrator (eq. z11),

    .. math::

        z_1 = k_a q_a + (k_a - k_u) V_N(q_u) + \\kappa,

    which eq. z10 sets to :math:`\\kappa = -k_a q_a^\\star - (k_a - k_u) V_N(q_u^\\star)` so
    that :math:`u = 0` exactly at :math:`q^\\star` (eq. uatequ). :math:`\\dot z_1 = y_d`
    vanishes at every rest configuration, so the integrator alone cannot move the
    equilibrium: a new set point :math:`q^\\star + \\Delta q^\\star` needs :math:`\\kappa`, hence
    :math:`z_1`, to jump by

    .. math::

        \\Delta z_1 = -k_a \\Delta q_a^\\star - (k_a - k_u)\\,[V_N(q_u^\\star + \\Delta q_u^\\star)
        - V_N(q_u^\\star)]

    (``ctrl.integrator_jump``). Without the jump the closed loop keeps regulating to the old
    :math:`q^\\star`. The run is integrated piecewise between changes and the jump applied at
    each; the trajectory then coincides with the static feedback ``form="static"``, where
    :math:`z_1` is replaced by eq. z11 with the :math:`\\kappa` of the set point in force.

    **Sampled data.** With ``control_period=T`` the controller runs at the instants
    :math:`t_k = kT` only: it measures :math:`(q, \\dot q)(t_k)`, updates its integrator by
    the trapezoidal (Tustin) rule :math:`z_{1,k} = z_{1,k-1} + \\tfrac T2 (y_{d,k-1} +
    y_{d,k})` (and the filter of eq. appdif by its Tustin discretisation), and holds
    :math:`\\tau_k` constant until :math:`t_{k+1}` (zero-order hold), as a digital controller
    on hardware does. A set-point change takes effect (jump of :math:`z_1`) at its instant;
    the held torque changes at the next tick. As T -> 0 the result converges to the
    continuous closed loop.

    **Stops.** The run stops, with :attr:`Trajectory.status` and a message naming the time
    and state, when

    - ``"singular_gain"``: :math:`\\det K(q_u)\\,\\mathrm{sign}(\\det K(q_u(0))) / |\\det
      K(q_u(0))|` falls to ``det_threshold``: the control law (eq. bark) is becoming
      singular because A5 fails along the motion (disable with ``det_threshold=0``);
    - ``"diverged"``: :math:`\\max(|q|_\\infty, |\\dot q|_\\infty)` reaches
      ``max_state_norm``;
    - ``"nan"``: the controller or the dynamics returned NaN or inf;
    - ``"integration_failed"``: the scipy integrator could not continue (step size too
      small).

    Args:
        ctrl: a :class:`~pidpbc_pin.controller.PIDPBC` (its set point is the initial one).
        q0: initial configuration (n,) [m]/[rad], order ``robot.coordinate_names``.
        v0: initial velocity (n,) [m/s]/[rad/s]; default zero.
        t_final: final time [s], > 0.
        setpoints: set-point changes ``[(t_1, q_star_1), (t_2, q_star_2), ...]`` with
            ``0 < t_1 < t_2 < ... < t_final`` [s]; each ``q_star`` is a full configuration
            (n,) or the actuated part (m,) only (the unactuated part is kept). Each must be
            assignable (``ctrl.with_setpoint``, Prop. 2).
        z1_0: integrator initial condition (m,); default ``ctrl.initial_integrator(q0)``
            (eq. z10 with cancellation, its Prop. 4 counterpart without). Another value
            regulates to another equilibrium (or none).
        z2_0: filter initial condition (m,) for ``derivative="filtered"``; default
            ``ctrl.initial_filter_state(q0, v0)``.
        form: ``"integrator"`` (z1 integrated, the dynamic PID of eq. pidcon1) or
            ``"static"`` (z1 replaced by eq. z11, ``ctrl.integrator_from_q``).
        control_period: sampling period T [s] of a sampled-data controller, or ``None``
            for the continuous controller.
        t_eval: output times [s] within [0, t_final]; the start, end, stop and set-point
            change instants are added. Default: ``n_out`` equally spaced times.
        n_out: number of equally spaced output times when ``t_eval`` is ``None``.
        method: scipy integrator, one of ``DOP853`` (default; explicit, order 8, best for
            these tolerances), ``RK45``, ``RK23``, ``Radau``, ``BDF``, ``LSODA``.
        rtol, atol: integrator tolerances.
        max_step: largest step [s].
        det_threshold: relative level of :math:`\\det K` that stops the run (see above).
        max_state_norm: bound on :math:`\\max(|q|_\\infty, |\\dot q|_\\infty)` [m], [rad],
            [m/s], [rad/s] that stops the run as diverged. The default 1e4 is beyond the
            motion of a regulated robot (a reaction wheel may legitimately spin at 1e3
            rad/s); a lower bound stops a runaway sooner, before it makes the integrator
            crawl.
        max_steps: budget of integrator steps for the whole run (``None``: unlimited);
            exhausting it stops the run as ``"integration_failed"``.
        record_dissipation: also integrate :math:`\\int_0^t |y_d|^2_{K_P}\\,ds` as an extra
            state (:attr:`Trajectory.dissipation`), for checking eq. dotu in integrated form.
        progress: ``progress(t, t_final)`` called after integrator steps, at most every 1 %
            of ``t_final``.

    Returns:
        The :class:`Trajectory`; check :attr:`Trajectory.status`.

    Raises:
        ConfigurationError: wrong shapes, NaN or inf in q0, v0, z1_0, z2_0, t_eval, bad
            t_final, tolerances, period, method or form, set-point times not increasing
            within (0, t_final).
        SimulationError: a set point that is not assignable, or a control law already
            singular at the initial state.
    """
    robot = ctrl.robot
    n, m, s = robot.n, robot.m, robot.s
    names = tuple(robot.coordinate_names)

    # ------------------------------------------------------------- validation
    q0 = _as_vector(q0, n, "q0", names)
    v0 = np.zeros(n) if v0 is None else _as_vector(v0, n, "v0", names)
    try:
        t_final = float(t_final)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"t_final must be a number [s], got {t_final!r}") from exc
    if not (math.isfinite(t_final) and t_final > 0):
        raise ConfigurationError(f"t_final must be finite and > 0 [s], got {t_final!r}")
    if method not in _METHODS:
        raise ConfigurationError(
            f"unknown method {method!r}; expected one of {', '.join(_METHODS)}"
        )
    for nm, val in (("rtol", rtol), ("atol", atol)):
        if not (math.isfinite(val) and val > 0):
            raise ConfigurationError(f"{nm} must be finite and > 0, got {val!r}")
    if not (max_step > 0):
        raise ConfigurationError(f"max_step must be > 0 [s], got {max_step!r}")
    if form not in ("integrator", "static"):
        raise ConfigurationError(f"form must be 'integrator' or 'static', got {form!r}")
    if form == "static" and z1_0 is not None:
        raise ConfigurationError(
            "z1_0 cannot be given with form='static': the static form sets z1 from q (eq. z11)"
        )
    if not (math.isfinite(det_threshold) and 0 <= det_threshold < 1):
        raise ConfigurationError(f"det_threshold must be in [0, 1), got {det_threshold!r}")
    if not (max_state_norm > 0):
        raise ConfigurationError(f"max_state_norm must be > 0, got {max_state_norm!r}")
    if max_steps is not None and not (int(max_steps) == max_steps and max_steps > 0):
        raise ConfigurationError(f"max_steps must be a positive integer or None, got {max_steps!r}")
    if control_period is not None:
        T = float(control_period)
        if not (math.isfinite(T) and 0 < T <= t_final):
            raise ConfigurationError(
                f"control_period must be in (0, t_final = {t_final:g}] [s], got {control_period!r}"
            )
    else:
        T = 0.0
    filtered = getattr(ctrl, "derivative", "exact") == "filtered"

    schedule: list[tuple[float, np.ndarray]] = []
    for i, item in enumerate(setpoints):
        try:
            ts, qs = item
            ts = float(ts)
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(
                f"setpoints[{i}] must be a pair (time [s], q_star), got {item!r}"
            ) from exc
        if not (math.isfinite(ts) and 0 < ts < t_final):
            raise ConfigurationError(
                f"setpoints[{i}] time {ts!r} s is not inside (0, t_final = {t_final:g}) s"
            )
        if schedule and ts <= schedule[-1][0]:
            raise ConfigurationError(
                f"setpoints[{i}] time {ts:g} s is not after setpoints[{i - 1}] time "
                f"{schedule[-1][0]:g} s: set-point times must increase"
            )
        qs = np.asarray(qs, dtype=float).reshape(-1)
        prev = schedule[-1][1] if schedule else np.asarray(ctrl.q_star, dtype=float)
        if qs.shape == (m,):
            qs = np.concatenate([prev[:s], qs])
        qs = _as_vector(qs, n, f"setpoints[{i}] q_star", names)
        schedule.append((ts, qs))

    controllers = [ctrl]
    for i, (ts, qs) in enumerate(schedule):
        try:
            controllers.append(controllers[-1].with_setpoint(qs))
        except Exception as exc:
            raise SimulationError(
                f"setpoints[{i}] (t = {ts:g} s): q_star = {_fmt(qs)} cannot be assigned: {exc}"
            ) from exc

    if t_eval is None:
        if int(n_out) < 2:
            raise ConfigurationError(f"n_out must be >= 2, got {n_out!r}")
        grid = np.linspace(0.0, t_final, int(n_out))
    else:
        grid = np.asarray(t_eval, dtype=float).reshape(-1)
        if not np.all(np.isfinite(grid)):
            raise ConfigurationError("t_eval has non-finite entries")
        if grid.size and (grid.min() < 0 or grid.max() > t_final):
            raise ConfigurationError(
                f"t_eval must lie in [0, t_final = {t_final:g}] s; got "
                f"[{grid.min():g}, {grid.max():g}]"
            )
        if np.any(np.diff(grid) <= 0):
            raise ConfigurationError("t_eval must be strictly increasing")
    grid_set = set(grid.tolist())

    if form == "integrator":
        if z1_0 is None:
            z1 = np.asarray(ctrl.initial_integrator(q0), dtype=float).reshape(m).copy()
        else:
            z1 = _as_vector(np.atleast_1d(z1_0), m, "z1_0")
    else:
        z1 = np.asarray(ctrl.integrator_from_q(q0), dtype=float).reshape(m).copy()
    z2: np.ndarray | None = None
    if filtered:
        if z2_0 is None:
            z2 = np.asarray(ctrl.initial_filter_state(q0, v0), dtype=float).reshape(m).copy()
        else:
            z2 = _as_vector(np.atleast_1d(z2_0), m, "z2_0")
    elif z2_0 is not None:
        raise ConfigurationError("z2_0 is given but the controller uses derivative='exact'")

    det0 = float(ctrl.det_gain(q0))
    # The filtered derivative (eq. appdif) never inverts K(q_u): no singularity to watch.
    watch_det = det_threshold > 0 and not filtered
    if not filtered:
        try:
            ctrl.torque(q0, v0, z1)
        except GainError as exc:
            raise SimulationError(
                f"det K(q_u) = {det0:.3g} at the initial configuration q0 = {_fmt(q0)}: the "
                f"control law (eq. bark) is singular there (A5 fails); change the gains or q0 "
                f"({exc})"
            ) from exc
    sign0 = math.copysign(1.0, det0)
    scale0 = abs(det0) if (math.isfinite(det0) and det0 != 0.0) else 1.0
    W = _weight(ctrl.gains.KP, m)

    # ------------------------------------------------------------- state layout
    use_z1_state = form == "integrator" and T == 0.0
    use_z2_state = filtered and T == 0.0
    i_z1 = 2 * n
    i_z2 = i_z1 + (m if use_z1_state else 0)
    i_w = i_z2 + (m if use_z2_state else 0)
    dim = i_w + (1 if record_dissipation else 0)

    monitor = _Monitor()
    cur = {"ctrl": ctrl, "tau": np.zeros(m)}
    nan_m = np.full(m, np.nan)
    gen = np.zeros(n)

    def fdyn(q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        gen[s:] = tau
        return robot._forward_dynamics(q, v, gen)

    def control(c: Any, t: float, x: np.ndarray, zz1: np.ndarray, zz2: np.ndarray | None
                ) -> tuple[np.ndarray, np.ndarray | None]:
        """(tau, y_d or None); NaN torque, flagged in the monitor, where it is undefined."""
        q, v = x[:n], x[n:2 * n]
        yd = None
        try:
            evaluate = getattr(c, "evaluate", None)
            if evaluate is not None:  # tau and y_d in one pass over the dynamics
                tau, yd, _ = evaluate(q, v, zz1, zz2)
            else:
                tau = c.torque(q, v, zz1, zz2) if zz2 is not None else c.torque(q, v, zz1)
        except GainError as exc:
            monitor.flag(t, x, f"the control law ({exc})", "singular_gain")
            return nan_m, None
        except np.linalg.LinAlgError as exc:
            monitor.flag(t, x, f"the controller's torque ({exc})")
            return nan_m, None
        tau = np.asarray(tau, dtype=float)
        if not np.all(np.isfinite(tau)):
            monitor.flag(t, x, f"the controller's torque ({_fmt(tau)})")
        return tau, yd

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        monitor.nfev += 1
        q, v = x[:n], x[n:2 * n]
        out = np.empty(dim)
        if not np.all(np.isfinite(x)):
            monitor.flag_trial_state(t, x, dim)
            out.fill(np.nan)
            return out
        c = cur["ctrl"]
        yd = None
        zz1 = zz2 = None
        if T == 0.0:
            zz1 = x[i_z1:i_z1 + m] if use_z1_state else np.asarray(c.integrator_from_q(q))
            zz2 = x[i_z2:i_z2 + m] if use_z2_state else None
            tau, yd = control(c, t, x, zz1, zz2)
            if not np.all(np.isfinite(tau)):
                out.fill(np.nan)
                return out
        else:
            tau = cur["tau"]
        out[:n] = v
        out[n:2 * n] = fdyn(q, v, tau)
        if use_z1_state or use_z2_state:
            if yd is None or (use_z2_state and not hasattr(c, "filter_b")):
                dz1, dz2 = c.controller_rates(q, v, zz1, zz2)
                yd = dz1
            else:
                dz2 = c.filter_b * (yd - zz2) if use_z2_state else None
            if use_z1_state:
                out[i_z1:i_z1 + m] = yd
            if use_z2_state:
                out[i_z2:i_z2 + m] = dz2
        if record_dissipation:
            if yd is None:
                yd = c.y_d(q, v)
            out[i_w] = yd @ W @ yd
        if not np.all(np.isfinite(out)):
            monitor.flag(t, x, "the closed-loop vector field (forward dynamics)")
        return out

    def det_event(t: float, x: np.ndarray) -> float:
        return sign0 * float(cur["ctrl"].det_gain(x[:n])) / scale0 - det_threshold

    def norm_event(t: float, x: np.ndarray) -> float:
        return max_state_norm - float(np.max(np.abs(x[: 2 * n])))

    events = [det_event if watch_det else (lambda t, x: 1.0), norm_event]
    opts = {"cls": _METHODS[method], "rtol": rtol, "atol": atol, "max_step": max_step,
            "max_steps": max_steps, "budget": [math.inf if max_steps is None else max_steps]}

    next_report = [0.0]

    def report(t: float) -> None:
        if progress is not None and t >= next_report[0]:
            progress(t, t_final)
            next_report[0] = t + 0.01 * t_final

    # ------------------------------------------------------------- records
    rec_t: list[float] = []
    rec_x: list[np.ndarray] = []  # (q, v) rows
    rec_z1: list[np.ndarray] = []
    rec_z2: list[np.ndarray] = []
    rec_tau: list[np.ndarray | None] = []  # held torque (sampled) or None (compute)
    rec_seg: list[int] = []
    rec_w: list[float] = []

    def record(t: float, x: np.ndarray, seg: int, zz1: np.ndarray | None,
               zz2: np.ndarray | None, tau: np.ndarray | None) -> None:
        rec_t.append(t)
        rec_x.append(x[: 2 * n].copy())
        if zz1 is None:
            zz1 = x[i_z1:i_z1 + m] if use_z1_state else controllers[seg].integrator_from_q(x[:n])
        rec_z1.append(np.array(zz1, dtype=float))
        if filtered:
            rec_z2.append(np.array(x[i_z2:i_z2 + m] if zz2 is None else zz2, dtype=float))
        rec_tau.append(None if tau is None else np.array(tau, dtype=float))
        rec_seg.append(seg)
        rec_w.append(float(x[i_w]) if record_dissipation else 0.0)

    # initial state
    x = np.zeros(dim)
    x[:n], x[n:2 * n] = q0, v0
    if use_z1_state:
        x[i_z1:i_z1 + m] = z1
    if use_z2_state:
        assert z2 is not None
        x[i_z2:i_z2 + m] = z2

    stop: _Stop | None = None
    bounds = [0.0] + [ts for ts, _ in schedule] + [t_final]
    wall0 = time.perf_counter()
    step: float | None = None
    # sampled-data controller memory
    held: dict[str, Any] = {"z1": z1.copy(), "z2": None if z2 is None else z2.copy()}
    y_prev: np.ndarray | None = None
    b_filter = float(ctrl.filter_b) if filtered else np.nan

    seg = 0
    # Trial points of a rejected step may overflow; that is handled above, not warned about.
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        try:
            for seg in range(len(controllers)):
                ta, tb = bounds[seg], bounds[seg + 1]
                cur["ctrl"] = controllers[seg]
                if seg > 0:
                    # The left limit at ta was recorded as the end of the previous segment.
                    jump = np.asarray(
                        controllers[seg - 1].integrator_jump(controllers[seg].q_star), dtype=float
                    )
                    if use_z1_state:
                        x[i_z1:i_z1 + m] += jump
                    elif T > 0 and form == "integrator":
                        held["z1"] = held["z1"] + jump
                inner = grid[(grid > ta) & (grid < tb)]
                if T == 0.0:
                    record(ta, x, seg, None, None, None)

                    def emit(tt: float, xx: np.ndarray, seg: int = seg) -> None:
                        record(tt, xx, seg, None, None, None)

                    stop, _, x, step = _integrate(
                        rhs, ta, x, tb, inner, events, opts, step, report, emit, monitor
                    )
                    if stop is not None:
                        break
                    record(tb, x, seg, None, None, None)
                    continue
                # sampled data: controller ticks at k T inside [ta, tb)
                tol = 1e-9 * T

                def snap(tk: float, ta: float = ta, tol: float = tol) -> float:
                    # k T in floating point (3 * 0.05 = 0.15000000000000002) is snapped to a
                    # set-point change or output time it is meant to coincide with
                    if abs(tk - ta) <= tol:
                        return ta
                    j = int(np.searchsorted(grid, tk))
                    for cand in grid[max(j - 1, 0):j + 1]:
                        if abs(cand - tk) <= tol:
                            return float(cand)
                    return tk

                ticks = [k * T for k in range(math.ceil((ta - tol) / T), math.floor(tb / T) + 1)]
                ticks = [snap(tk) for tk in ticks if ta - tol <= tk < tb - tol]
                tick_set = set(ticks)
                edges = sorted(set([ta] + ticks))

                def emit_held(tt: float, xx: np.ndarray, seg: int = seg) -> None:
                    record(tt, xx, seg, held["z1"], held["z2"], cur["tau"])

                for j, te in enumerate(edges):
                    tn = edges[j + 1] if j + 1 < len(edges) else tb
                    if te in tick_set:
                        q, v = x[:n], x[n:2 * n]
                        c = controllers[seg]
                        y_k = np.asarray(c.y_d(q, v), dtype=float)
                        if form == "integrator":
                            if y_prev is not None:
                                held["z1"] = held["z1"] + 0.5 * T * (y_prev + y_k)
                        else:
                            held["z1"] = np.asarray(c.integrator_from_q(q), dtype=float)
                        if filtered:
                            assert held["z2"] is not None
                            if y_prev is not None:
                                a = 0.5 * b_filter * T
                                z2_k = (1 - a) * held["z2"] + a * (y_prev + y_k)
                                held["z2"] = z2_k / (1 + a)
                        tau_k, _ = control(c, te, x, held["z1"], held["z2"])
                        if not np.all(np.isfinite(tau_k)):
                            raise _NonFinite(te, x.copy(), monitor.bad_what, monitor.bad_status)
                        cur["tau"] = tau_k
                        y_prev = y_k
                    if j == 0:
                        record(ta, x, seg, held["z1"], held["z2"], cur["tau"])
                    elif te in grid_set:
                        record(te, x, seg, held["z1"], held["z2"], cur["tau"])
                    stop, _, x, step = _integrate(
                        rhs, te, x, tn, inner[(inner > te) & (inner < tn)], events, opts, step,
                        report, emit_held, monitor,
                    )
                    if stop is not None:
                        break
                if stop is not None:
                    break
                record(tb, x, seg, held["z1"], held["z2"], cur["tau"])
        except _NonFinite as exc:
            stop = _Stop(exc.status, exc.t, exc.x, exc.what)
    wall = time.perf_counter() - wall0

    status, message = "success", f"reached t_final = {t_final:g} s"
    if stop is not None:
        status = stop.status
        qs_, vs_ = stop.x[:n], stop.x[n:2 * n]
        where = (f"at t = {stop.t:.6g} s, q = {_fmt(qs_)} {names}, v = {_fmt(vs_)}")
        if status == "singular_gain":
            d = float(cur["ctrl"].det_gain(qs_))
            message = (
                f"det K(q_u) reached {d:.4g}, {abs(d) / scale0:.3g} of its initial value "
                f"{det0:.4g} (threshold {det_threshold:g}), {where}: the control law (eq. bark) "
                "becomes singular (A5 fails along the motion)"
            )
        elif status == "diverged":
            message = (
                f"the state diverged: max(|q|, |v|) reached {max_state_norm:g} {where}"
            )
        elif status == "nan":
            message = f"{stop.detail} became NaN or inf {where}"
        else:
            message = f"the integrator ({method}) failed: {stop.detail} {where}"
        if stop.t_ok is not None:
            message += (
                f" (a trial point of the integrator; the trajectory ends at the last accepted "
                f"step, t = {stop.t_ok:.6g} s)"
            )
        t_last, x_last = (stop.t, stop.x) if stop.t_ok is None else (stop.t_ok, stop.x_ok)
        if x_last is not None and np.all(np.isfinite(x_last[: 2 * n])):
            if not rec_t or t_last > rec_t[-1]:
                if T == 0.0:
                    record(t_last, x_last, seg, None, None, None)
                else:
                    record(t_last, x_last, seg, held["z1"], held["z2"], cur["tau"])

    return _assemble(
        robot, controllers, rec_t, rec_x, rec_z1, rec_z2 if filtered else None, rec_tau,
        rec_seg, rec_w if record_dissipation else None, status, message,
        tuple(ts for ts, _ in schedule), control_period, form, monitor.nfev, wall, names,
    )


def _assemble(
    robot: Any,
    controllers: list[Any],
    rec_t: list[float],
    rec_x: list[np.ndarray],
    rec_z1: list[np.ndarray],
    rec_z2: list[np.ndarray] | None,
    rec_tau: list[np.ndarray | None],
    rec_seg: list[int],
    rec_w: list[float] | None,
    status: str,
    message: str,
    setpoint_times: tuple[float, ...],
    control_period: float | None,
    form: str,
    nfev: int,
    wall: float,
    names: tuple[str, ...],
) -> Trajectory:
    """Evaluate the controller's signals at every recorded sample."""
    N, n, m = len(rec_t), robot.n, robot.m
    X = np.array(rec_x).reshape(N, 2 * n)
    q, v = X[:, :n].copy(), X[:, n:].copy()
    z1 = np.array(rec_z1).reshape(N, m)
    z2 = None if rec_z2 is None else np.array(rec_z2).reshape(N, m)
    tau = np.empty((N, m))
    u = np.empty((N, m))
    yd = np.empty((N, m))
    K = np.empty((N, m, m))
    H_d = np.empty(N)
    U = np.empty(N)
    qdd = np.empty((N, n))
    q_star = np.empty((N, n))
    gen = np.zeros(n)
    for k in range(N):
        c = controllers[rec_seg[k]]
        qk, vk = q[k], v[k]
        if rec_tau[k] is not None:
            tk = rec_tau[k]
        else:
            try:
                tk = c.torque(qk, vk, z1[k], None if z2 is None else z2[k])
            except GainError:  # K(q_u) singular at a stop sample: no torque defined
                tk = np.full(m, np.nan)
        tau[k] = tk
        u[k] = c.input_u(qk, tau[k])
        yd[k] = c.y_d(qk, vk)
        K[k] = np.asarray(c.nonlinear_gain(qk), dtype=float).reshape(m, m)
        H_d[k] = c.lyapunov(qk, vk)
        U[k] = c.storage(qk, vk, z1[k])
        gen[robot.s:] = tau[k]
        qdd[k] = robot._forward_dynamics(qk, vk, gen) if np.all(np.isfinite(tau[k])) else np.nan
        q_star[k] = c.q_star
    det_K = np.linalg.det(K) if N else np.empty(0)
    return Trajectory(
        t=np.array(rec_t, dtype=float),
        q=q, v=v, qdd=qdd, tau=tau, u=u, z1=z1, z2=z2, y_d=yd, K=K, det_K=det_K, H_d=H_d,
        U=U, q_star=q_star,
        dissipation=None if rec_w is None else np.array(rec_w, dtype=float),
        status=status, message=message, coordinate_names=names,
        robot_name=str(getattr(robot, "name", "")), setpoint_times=setpoint_times,
        control_period=control_period, form=form, nfev=nfev, wall_time=wall,
        controller=controllers[0],
    )
