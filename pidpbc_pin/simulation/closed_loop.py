"""The closed loop of a plant and a controller: state layout, vector field, records.

The integrated state is

.. math::

    x = (q, \\dot q, \\xi, \\mathrm{aux}[, w]),

q in the paper's order ``(q_u, q_a)``, :math:`\\xi` the controller state of the protocol
(integrated only for the continuous controller; a sampled-data controller holds it between
ticks), ``aux`` the controller's auxiliary quadratures along the true motion (its optional
``auxiliary_rate``; PID-PBC: :math:`\\dot V_N = m_{aa}^{-1} m_{au} \\dot q_u` on the
static form, so that the recorded H_d needs no quadrature per sample) and
:math:`w = \\int |y_d|^2_{K_P} dt` (or the controller's ``dissipation_rate``) when
``record_dissipation`` is on. The engine reaches the controller only through
:mod:`~pidpbc_pin.simulation.protocol`.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from ..errors import GainError, PidPbcError, SimulationError
from ..protocols import FloatArray
from ..robot import Robot
from .options import Options, fmt
from .plant import Plant
from .protocol import (
    Controller,
    SupportsAuxiliary,
    SupportsDiagnostics,
    SupportsModelField,
    SupportsSetpoints,
    SupportsStop,
)
from .trajectory import STATUSES

#: ``control(q, v, xi) -> (tau, xi_dot)`` (or ``control_unchecked``)
_Law = Callable[[FloatArray, FloatArray, FloatArray], tuple[FloatArray, FloatArray]]
#: ``rhs(t, x) -> dx/dt`` and an event ``g(t, x)``
_Rhs = Callable[[float, FloatArray], FloatArray]
_Event = Callable[[float, FloatArray], float]


__all__ = ["ClosedLoop", "Monitor", "NonFinite", "Stop", "budget_spent", "finite", "law_failure"]


def finite(a: np.ndarray) -> bool:
    """All entries finite; one dot product unless it overflows (|a| > 1e154) or is NaN."""
    return math.isfinite(a.dot(a)) or bool(np.all(np.isfinite(a)))


def _same_model(nominal: Robot, plant: Robot) -> bool:
    """The plant moves as the nominal model: the same Robot, or the same Pinocchio model
    (inertias, joints, gravity, damping: ``pin.Model.__eq__``) in the same coordinate order."""
    if plant is nominal:
        return True
    try:
        return bool(nominal.model == plant.model) and np.array_equal(
            nominal.velocity_index, plant.velocity_index
        )
    except (AttributeError, TypeError):
        return False


class NonFinite(Exception):
    """A non-finite torque at a controller tick (a point of the solution) stops the run."""

    def __init__(self, t: float, x: np.ndarray, what: str, status: str = "nan") -> None:
        super().__init__(what)
        self.t, self.x, self.what, self.status = t, x, what, status


@dataclass
class Monitor:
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
    #: the status of a run stopped by the controller's margin (its ``stop_status``)
    stop_status: str = "singular_gain"
    #: the integration steps the run may still take (its ``max_steps``)
    steps_left: float = math.inf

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
class Stop:
    """Why and where a run stopped; (t_ok, x_ok) is the last point of the solution kept when
    (t, x) is a trial point of the integrator rather than a point of the solution."""

    status: str
    t: float
    x: np.ndarray
    detail: str
    t_ok: float | None = None
    x_ok: np.ndarray | None = None


def law_failure(exc: Exception) -> tuple[str, str]:
    """(what failed, status) of a controller that raised: ``"singular_gain"`` for a
    :class:`~pidpbc_pin.errors.GainError`, the error's own ``run_status`` where it names one
    (an IDA-PBC state outside its solved interval: ``"left_domain"``), else ``"nan"``."""
    status = "singular_gain" if isinstance(exc, GainError) else getattr(exc, "run_status", None)
    if isinstance(status, str) and status in STATUSES:
        return f"the control law ({exc})", status
    return f"the controller's torque ({exc})", "nan"


def budget_spent(max_steps: object, t: float, x: np.ndarray) -> Stop:
    """The stop of a run whose step budget ``max_steps`` is exhausted at (t, x)."""
    detail = (
        f"the step budget max_steps = {max_steps} is exhausted (the closed loop needs ever "
        "smaller steps: very fast or nearly singular motion)"
    )
    return Stop("integration_failed", t, np.array(x, dtype=float), detail)


class Records:
    """Samples kept during the run, in blocks of rows joined when the run ends.

    Row j holds the time ``t[j]`` [s], the state ``x[j]`` in the layout of
    :class:`ClosedLoop` (dim entries: q, v, xi of the continuous loop, aux, w), the segment
    ``seg[j]`` and, with sampled data, the held controller state ``xi[j]`` (k) and torque
    ``tau[j]`` (m). :meth:`reserve` gives the integrator rows to write samples into
    directly, :meth:`commit` keeps those it wrote.
    """

    def __init__(self, dim: int, k: int, m: int, sampled: bool) -> None:
        self.size, self.dim, self.k, self.m, self.sampled = 0, dim, k, m, sampled
        self._blocks: list[tuple[np.ndarray, np.ndarray, int]] = []  # (t, x rows, segment)
        self._held: list[np.ndarray] = []  # (xi, tau) of each row, sampled data
        self._open = np.empty((0, dim))  # the rows reserved last

    def append(self, t: float, x: np.ndarray, seg: int, held: FloatArray | None = None) -> None:
        """One sample: time, state (its first dim entries), segment, held (xi, tau) (k + m)."""
        self._blocks.append((np.array([t]), np.array(x[None, : self.dim], dtype=float), seg))
        if self.sampled:
            self._held.append(cast("FloatArray", held))
        self.size += 1

    def reserve(self, rows: int) -> np.ndarray:
        """The next ``rows`` state rows ((rows, dim)) for the integrator to fill."""
        self._open = np.empty((rows, self.dim))
        return self._open

    def commit(self, ts: np.ndarray, seg: int) -> None:
        """Keep the first ``len(ts)`` rows of :meth:`reserve` (filled), sampled at ``ts``."""
        self._blocks.append((np.array(ts, dtype=float), self._open[: len(ts)], seg))
        self.size += len(ts)

    @property
    def t(self) -> list[float]:
        """The sample times so far [s] (a list, a copy)."""
        return [float(t) for block in self._blocks for t in block[0]]

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t (N,), x (N, dim), seg (N,), held xi (N, k), held tau (N, m)) (xi and tau with 0
        columns for the continuous loop)."""
        blocks = self._blocks
        t = np.concatenate([np.empty(0), *(b[0] for b in blocks)])
        X = np.concatenate([np.empty((0, self.dim)), *(b[1] for b in blocks)])
        seg = np.repeat([b[2] for b in blocks], [b[0].size for b in blocks]).astype(np.intp)
        held = np.array(self._held).reshape(len(t), self.k + self.m if self.sampled else 0)
        return t, X, seg, held[:, : self.k], held[:, self.k :]


class ClosedLoop:
    """Plant, controller and the bookkeeping of one run (see the module docstring).

    ``auxiliary=False`` integrates none of the controller's auxiliary quadratures (for an
    engine that cannot, MuJoCo's: the diagnostics then compute them per sample)."""

    def __init__(self, opts: Options, auxiliary: bool = True) -> None:
        self.opts = opts
        ctrl = opts.ctrl
        self.n, self.m = n, m = ctrl.robot.n, ctrl.robot.m
        self.k = int(ctrl.state_size)
        self.sampled = opts.period > 0
        self.i_xi = 2 * n
        self.i_aux = 2 * n + (0 if self.sampled else self.k)
        # auxiliary quadratures the diagnostics need (PID-PBC: V_N(q_u) along the motion)
        states = getattr(ctrl, "auxiliary_states", None)
        self.n_aux = int(states(self.sampled)) if callable(states) and auxiliary else 0
        self.i_w = self.i_aux + self.n_aux
        self.dim = self.i_w + (1 if opts.record_dissipation else 0)
        self.plant = Plant(opts.plant, opts.damping, opts.disturbance, opts.torque_limits)
        self.monitor = Monitor(steps_left=math.inf if opts.max_steps is None else opts.max_steps)
        self.records = Records(self.dim, self.k, m, self.sampled)
        self.ctrl = opts.controllers[0]
        self.seg = 0
        self.held_xi = opts.xi0.copy()
        self.held_tau = np.zeros(m)
        # the sampled-data controller's memory between ticks (its own, opaque to the engine)
        self.memory: Any = None
        self.ticks: list[np.ndarray] = []  # commanded torque at each tick (sampled data)
        self.fused = self._fused_applies()
        # the fused field of the controller in force (its model_field), where fused
        self.field: Any = (
            cast("SupportsModelField", self.ctrl).model_field() if self.fused else None
        )
        # the stop condition: the controller's stop margin, relative to its initial value
        margin = getattr(ctrl, "stop_margin", None)
        self.stop_status = getattr(ctrl, "stop_status", None) if callable(margin) else None
        self.watch = opts.det_threshold > 0 and self.stop_status is not None
        self.monitor.stop_status = self.stop_status or "singular_gain"
        self.margin0, self.sign0, self.scale0 = math.nan, 1.0, 1.0
        if self.stop_status is not None:
            m0 = self.margin0 = float(
                cast("SupportsStop", ctrl).stop_margin(opts.q0, opts.v0, opts.xi0)
            )
            self.sign0 = math.copysign(1.0, m0)
            self.scale0 = abs(m0) if (math.isfinite(m0) and m0 != 0.0) else 1.0

    def _fused_applies(self) -> bool:
        """Whether the vector field comes from the controllers' fused ``model_field``: a
        continuous run without auxiliary states or dissipation record, on a plain plant that
        is the controllers' own model (that object, or one whose Pinocchio model compares
        equal, with the same coordinate order), every controller of the schedule offering
        one."""
        p, opts = self.plant, self.opts
        if self.sampled or self.n_aux or opts.record_dissipation or not p.plain:
            return False
        for c in opts.controllers:
            make = getattr(c, "model_field", None)
            if not _same_model(c.robot, p.robot) or not callable(make) or make() is None:
                return False
        return True

    # ------------------------------------------------------------------ stop condition
    def margin(self, q: np.ndarray, v: np.ndarray, xi: np.ndarray) -> float:
        """The controller's stop margin relative to its initial value, minus
        ``det_threshold``: positive while the law is defined."""
        value = cast("SupportsStop", self.ctrl).stop_margin(q, v, xi)
        return self.sign0 * float(value) / self.scale0 - self.opts.det_threshold

    def stop_event(self, t: float, x: np.ndarray) -> float:
        """:meth:`margin` at the state x."""
        n = self.n
        return self.margin(x[:n], x[n : 2 * n], self.xi_of(x))

    def norm_event(self, t: float, x: np.ndarray) -> float:
        return self.opts.max_state_norm - float(np.abs(x[: 2 * self.n]).max())

    def events(self) -> list[_Event]:
        return [self.stop_event if self.watch else (lambda t, x: 1.0), self.norm_event]

    # ------------------------------------------------------------------ state
    def initial_state(self) -> np.ndarray:
        n, opts = self.n, self.opts
        x = np.zeros(self.dim)
        x[:n], x[n : 2 * n] = opts.q0, opts.v0
        if not self.sampled:
            x[self.i_xi : self.i_aux] = opts.xi0
        if self.n_aux:
            aux0 = cast("SupportsAuxiliary", opts.ctrl).auxiliary_initial(opts.q0, opts.v0)
            x[self.i_aux : self.i_w] = np.asarray(aux0, dtype=float).reshape(self.n_aux)
        return x

    def xi_of(self, x: np.ndarray) -> np.ndarray:
        return self.held_xi if self.sampled else x[self.i_xi : self.i_aux]

    def switch(self, seg: int, x: np.ndarray) -> None:
        """Set-point change to segment ``seg``: the controller state jumps (state_jump)."""
        old, new = self.ctrl, self.opts.controllers[seg]
        jump = cast("SupportsSetpoints", old).state_jump
        xi = np.asarray(jump(cast("SupportsSetpoints", new), self.xi_of(x).copy()), dtype=float)
        if self.sampled:
            self.held_xi = xi.reshape(-1)
        else:
            x[self.i_xi : self.i_aux] = xi.reshape(-1)
        self.ctrl, self.seg = new, seg
        if self.fused:
            self.field = cast("SupportsModelField", new).model_field()

    # ------------------------------------------------------------------ vector field
    def continuous_rhs(self) -> _Rhs:
        """dx/dt of the continuous closed loop as a closure: :meth:`rhs` with the lookups
        done once and no checks on the way (the hot loop of a run).

        Where its result is not finite, or the controller raises, the evaluation is redone
        by :meth:`rhs`, which names the cause in the monitor: the values, the statuses and
        the messages are those of :meth:`rhs`.
        """
        if self.fused:
            return self._fused_rhs()
        if self.n_aux or self.opts.record_dissipation or self.plant.limits is not None:
            return self.rhs
        n, n2, i_aux, has_state = self.n, 2 * self.n, self.i_aux, self.k > 0
        monitor, loop, general, accel = self.monitor, self, self.rhs, self.plant.acceleration

        def rhs(t: float, x: np.ndarray) -> np.ndarray:
            q, v, c = x[:n], x[n:n2], loop.ctrl
            try:
                tau, xidot = _law(c)(q, v, x[n2:i_aux])
            except (PidPbcError, np.linalg.LinAlgError):
                return general(t, x)
            acc = accel(t, q, v, np.asarray(tau, dtype=float))
            out = np.concatenate((v, acc, xidot)) if has_state else np.concatenate((v, acc))
            if not math.isfinite(out.dot(out)):
                return general(t, x)  # counted there
            monitor.nfev += 1
            return out

        return rhs

    def _fused_rhs(self) -> _Rhs:
        """:meth:`continuous_rhs` from the controller's ``model_field``: one call an
        evaluation, its result returned as it comes where it is valid.

        The closure also has ``rhs.many(ts, X)``: the same at the rows of X (B, dim), for
        the times ts (B,), by the field's ``many`` where it has one (its values bit for
        bit), each row where that is not valid redone by ``rhs``, as one call would: the
        solver's dense output evaluates its extra stages of many steps with it.
        """
        monitor, loop, general = self.monitor, self, self.rhs

        def rhs(t: float, x: np.ndarray) -> np.ndarray:
            try:
                out, ok = loop.field(x)
            except (PidPbcError, np.linalg.LinAlgError):
                ok = False
            if ok:
                monitor.nfev += 1
                return cast("np.ndarray", out)
            return general(t, x)  # names the cause, counted there

        def many(ts: np.ndarray, X: np.ndarray) -> np.ndarray:
            batch = getattr(loop.field, "many", None)
            out, ok = np.empty_like(X), np.zeros(len(X), dtype=bool)
            if batch is not None:
                with contextlib.suppress(PidPbcError, np.linalg.LinAlgError):
                    out, ok = batch(X)
            monitor.nfev += int(np.count_nonzero(ok))
            for j in np.flatnonzero(~ok):
                out[j] = rhs(float(ts[j]), X[j])
            return out

        rhs.many = many  # type: ignore[attr-defined]
        return rhs

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        """dx/dt of the closed loop; NaN where it is undefined (see :class:`Monitor`)."""
        self.monitor.nfev += 1
        n, c, mon = self.n, self.ctrl, self.monitor
        q, v = x[:n], x[n : 2 * n]
        out = np.full(self.dim, np.nan)
        if not finite(x):
            mon.flag_trial_state(t, x, self.dim)
            return out
        xidot = None
        if self.sampled:
            tau, xi = self.held_tau, self.held_xi
        else:
            xi = x[self.i_xi : self.i_aux]
            try:
                tau, xidot = _law(c)(q, v, xi)
            except (PidPbcError, np.linalg.LinAlgError) as exc:
                mon.flag(t, x, *law_failure(exc))
                return out
            tau = np.asarray(tau, dtype=float)
            if not finite(tau):
                mon.flag(t, x, f"the controller's torque ({fmt(tau)})")
                return out
            if self.k:
                out[self.i_xi : self.i_aux] = xidot
        out[:n] = v
        out[n : 2 * n] = self.plant.acceleration(t, q, v, self.plant.saturate(tau))
        if self.n_aux:
            out[self.i_aux : self.i_w] = cast("SupportsAuxiliary", c).auxiliary_rate(
                q, v, xi, xidot
            )
        if self.opts.record_dissipation:
            out[self.i_w] = cast("SupportsDiagnostics", c).dissipation_rate(q, v, xi, xidot)
        if not finite(out):
            mon.flag(t, x, "the closed-loop vector field (forward dynamics)")
        return out

    # ------------------------------------------------------------------ records
    def record(self, t: float, x: np.ndarray) -> None:
        """Keep the sample (t, x): the state, the segment and (sampled data) the held xi, tau."""
        held = np.concatenate([self.held_xi, self.held_tau]) if self.sampled else None
        self.records.append(t, x, self.seg, held)


def _law(c: Controller) -> _Law:
    """The controller's ``control_unchecked`` where it has one, else its ``control``."""
    return getattr(c, "control_unchecked", None) or c.control


def check_initial_law(o: Options) -> None:
    """The control law must be defined at the initial state (else nothing can start)."""
    try:
        o.ctrl.control(o.q0, o.v0, o.xi0)
    except PidPbcError as exc:
        raise SimulationError(
            f"the control law is not defined at the initial state q0 = {fmt(o.q0)}, v0 = "
            f"{fmt(o.v0)}: {exc}; change the gains or q0"
        ) from exc


def progress_reporter(o: Options) -> Callable[[float], None] | None:
    if o.progress is None:
        return None
    callback, t_final = o.progress, o.t_final
    next_report = [0.0]

    def report(t: float) -> None:
        if t >= next_report[0]:
            callback(t, t_final)
            next_report[0] = t + 0.01 * t_final

    return report


def run_loop(
    loop: ClosedLoop,
    run: Callable[[], Stop | None],
    record: Callable[[float, np.ndarray], None] | None = None,
) -> tuple[str, str, float]:
    """(status, message, wall time [s]) of ``run()``, an engine's march over the run that
    returns its :class:`Stop` or None (a :class:`NonFinite` it raises is its stop). The
    overflow of an integrator's trial points is handled, not warned about. A stopped run
    ends on its last point of the solution (``Stop.t_ok`` where (t, x) is a trial point),
    kept by ``record`` (default :meth:`ClosedLoop.record`) when it is finite and later than
    the last sample."""
    wall0 = time.perf_counter()
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        try:
            stop = run()
        except NonFinite as exc:
            stop = Stop(exc.status, exc.t, exc.x, exc.what)
    wall = time.perf_counter() - wall0
    if stop is not None:
        t, x = (stop.t, stop.x) if stop.t_ok is None else (stop.t_ok, stop.x_ok)
        times = loop.records.t
        if x is not None and finite(x[: 2 * loop.n]) and (not times or t > times[-1]):
            (record or loop.record)(t, x)
    return (*stop_message(loop, stop), wall)


def stop_message(loop: ClosedLoop, stop: Stop | None) -> tuple[str, str]:
    """(status, message) of a run. A stop of the controller's margin names the margin; a
    ``"nan"`` stop what became NaN; any other status than the engine's own (``"diverged"``,
    ``"integration_failed"``) is the controller's (a controller error's ``run_status``,
    ``"singular_gain"`` of a :class:`~pidpbc_pin.errors.GainError`, its ``stop_status``):
    that error's message as it is. Each is followed by where the run stopped."""
    o = loop.opts
    if stop is None:
        return "success", f"reached t_final = {o.t_final:g} s"
    n, status, detail = loop.n, stop.status, stop.detail
    names = list(o.ctrl.robot.coordinate_names)
    where = f"at t = {stop.t:.6g} s, q = {fmt(stop.x[:n])} {names}, v = {fmt(stop.x[n : 2 * n])}"
    if status == loop.stop_status and not detail:
        c = cast("SupportsStop", loop.ctrl)  # a stop of its margin: the controller has one
        value = float(c.stop_margin(stop.x[:n], stop.x[n : 2 * n], loop.xi_of(stop.x)))
        name = getattr(c, "stop_name", "the stop margin")
        reason = getattr(c, "stop_reason", "the control law becomes undefined")
        message = (
            f"{name} reached {value:.4g}, {abs(value) / loop.scale0:.3g} of its initial value "
            f"{loop.margin0:.4g} (threshold {o.det_threshold:g}), {where}: {reason}"
        )
    else:
        message = {
            "diverged": f"the state diverged: max(|q|, |v|) reached {o.max_state_norm:g} {where}",
            "nan": f"{detail} became NaN or inf {where}",
            "integration_failed": f"the integrator ({o.method}) failed: {detail} {where}",
        }.get(status, f"{detail} {where}")
    if stop.t_ok is not None:
        message += (
            f" (a trial point of the integrator; the trajectory ends at the last accepted "
            f"step, t = {stop.t_ok:.6g} s)"
        )
    return status, message
