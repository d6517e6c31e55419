"""The sampled-data controller: ticks at :math:`t_k = kT`, torque held in between.

At each tick the controller measures :math:`(q, \\dot q)(t_k)` (plus measurement noise, one
seeded Gaussian sample per tick and coordinate, when asked), updates its state by its own
``sampled_update`` (PID-PBC: Tustin's rule) or else by holding the previous rate, and
applies :math:`\\tau_k` until :math:`t_{k+1}` (zero-order hold), as a digital controller on
hardware does. The plant between ticks is integrated from the true state by the classical
fourth-order Runge-Kutta method with a fixed step (:class:`_FixedStep`): one integration per
tick, no solver built per tick.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from .._lazy import LazyModule
from ..errors import PidPbcError
from ..protocols import FloatArray, IntArray
from .closed_loop import ClosedLoop, NonFinite, Stop, budget_spent, finite, law_failure
from .options import MAX_FIXED_STEP, fmt
from .protocol import Controller

#: the RK4 arithmetic, compiled: imports Numba, so it loads with the first fast step
_rk4 = LazyModule("pidpbc_pin._kernels_numba")

__all__ = ["MAX_FIXED_STEP", "run_sampled"]

#: ``rtol`` of Brent's method locating the divergence bound in a step: scipy's smallest,
#: 4 eps (8.9e-16; a smaller one raises ValueError at the moment a run diverges).
_RTOL = 4 * np.finfo(float).eps


def _ticks(ta: float, tb: float, T: float, grid: FloatArray) -> list[float]:
    """Tick instants k T in [ta, tb), snapped to ta or to an output time they are meant to
    coincide with (3 * 0.05 = 0.15000000000000002 in floating point)."""
    tol = 1e-9 * T
    tk = np.arange(math.ceil((ta - tol) / T), math.floor(tb / T) + 1) * T
    tk = tk[(ta - tol <= tk) & (tk < tb - tol)]
    out = tk
    if grid.size and tk.size:
        j = np.searchsorted(grid, tk)
        lo = grid[np.maximum(j - 1, 0)]  # the output times either side, the lower first
        hi = grid[np.minimum(j, grid.size - 1)]
        # (where j = grid.size, hi is lo: the first test decides)
        out = np.where(np.abs(lo - tk) <= tol, lo, np.where(np.abs(hi - tk) <= tol, hi, tk))
    return np.where(np.abs(tk - ta) <= tol, ta, out).tolist()


class _Ticker:
    """The controller side of the sampled loop: measurement, state update, held torque."""

    def __init__(self, loop: ClosedLoop) -> None:
        self.loop, o = loop, loop.opts
        self.T = o.period
        self.noise = np.zeros(2 * loop.n) if o.noise_std is None else o.noise_std
        self.rng = None if o.noise_std is None else np.random.default_rng(o.seed)
        self.stepper: _FixedStep | None = None  # told the held torque at each tick

    def measure(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(q, v) at the tick, fresh arrays: the state plus one Gaussian sample of noise a
        coordinate (std ``noise_std``) when asked."""
        n = self.loop.n
        y = x[: 2 * n]
        if self.rng is not None:
            y = y + self.rng.normal(0.0, 1.0, 2 * n) * self.noise
        return y[:n].copy(), y[n:].copy()

    def update(self, c: Controller, q: FloatArray, v: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(tau_k, xi_k) by the controller's ``sampled_update(q, v, xi, period, memory) ->
        (tau, xi, memory)`` (its unchecked variant where it has one: the measured (q, v) are
        fresh finite float64 copies), memory its own; else by holding the previous rate."""
        loop = self.loop
        update = getattr(c, "sampled_update_unchecked", None) or getattr(c, "sampled_update", None)
        if update is not None:
            tau, xi, loop.memory = update(q, v, loop.held_xi, self.T, loop.memory)
            return np.asarray(tau, dtype=float), np.asarray(xi, dtype=float).reshape(-1)
        xi = loop.held_xi if loop.memory is None else loop.held_xi + self.T * loop.memory
        tau, rate = c.control(q, v, xi)
        loop.memory = np.asarray(rate, dtype=float).reshape(-1)
        return np.asarray(tau, dtype=float), xi

    def tick(self, t: float, x: FloatArray) -> None:
        loop = self.loop
        q, v = self.measure(x)
        try:
            tau, xi = self.update(loop.ctrl, q, v)
        except (PidPbcError, np.linalg.LinAlgError) as exc:
            raise NonFinite(t, x.copy(), *law_failure(exc)) from exc
        if not finite(tau):
            raise NonFinite(t, x.copy(), f"the controller's torque ({fmt(tau)})")
        # the law is evaluated, hence can be singular, at the ticks only
        if loop.watch and loop.margin(q, v, xi) <= 0:
            raise NonFinite(t, x.copy(), "", loop.monitor.stop_status)
        loop.ticks.append(tau)
        loop.held_xi, loop.held_tau = xi, tau
        if self.stepper is not None:
            self.stepper.hold(tau)


#: One RK4 step: (t, x, h) -> (x(t + h), max |x(t + h)[:2n]|).
_Step = Callable[[float, "FloatArray", float], tuple["FloatArray", float]]


def rk4_step(n: int, perm: IntArray, accel: Callable[..., object]) -> _Step:
    """One classical RK4 step of x = (q, w), :math:`\\dot q = w_{:n}` and :math:`\\dot w`
    = ``accel(t, x, q, v, out)`` written into ``out`` (q = x[:n] and v = x[n:2n] are views
    of x, for a field that reads them), by the compiled arithmetic of
    :mod:`pidpbc_pin._kernels_numba` on buffers made once. The field sees the state in its
    own order, ``x[perm]``; the step's end comes back in the caller's."""
    dim = perm.shape[0]
    X0, X2, X3, X4 = (np.empty(dim) for _ in range(4))
    Q0, Q2, Q3, Q4 = (X[:n] for X in (X0, X2, X3, X4))
    V0, V2, V3, V4 = (X[n : 2 * n] for X in (X0, X2, X3, X4))
    A1, A2, A3, A4 = (np.empty(dim - n) for _ in range(4))
    gather, stage, finish = _rk4.rk4_gather, _rk4.rk4_stage, _rk4.rk4_finish

    def step(t: float, x: FloatArray, h: float) -> tuple[FloatArray, float]:
        hh = 0.5 * h
        gather(x, perm, X0)
        accel(t, X0, Q0, V0, A1)
        stage(X0, X0, A1, hh, n, X2)
        accel(t + hh, X2, Q2, V2, A2)
        stage(X0, X2, A2, hh, n, X3)
        accel(t + hh, X3, Q3, V3, A3)
        stage(X0, X3, A3, h, n, X4)
        accel(t + h, X4, Q4, V4, A4)
        return finish(X0, X2, X3, X4, A1, A2, A3, A4, h / 6.0, n, perm)

    return step


class _FixedStep:
    """Classical Runge-Kutta 4 over one tick interval, with output samples and events.

    Within a tick the torque is held, so the vector field is smooth there and every tick
    is a step boundary: RK4 keeps its fourth order. The step is h = min(T, max_step,
    :data:`MAX_FIXED_STEP`), so its global error O(h^4) stays orders of magnitude below the
    O(T) effect of the zero-order hold itself (the tests measure both). A sample or an event
    inside a step is evaluated by one RK4 step of the partial length from the step's start.
    The divergence bound is watched after every step (its crossing located by Brent's
    method on that partial step); the controller's stop margin at every tick, where the
    law is evaluated (the run stops at the first tick where it falls below the threshold).

    Every step is one :func:`rk4_step`: on ``pin.aba`` under the held generalised force in
    Pinocchio's joint order where the plant allows it (no damping, no time-varying
    disturbance, no auxiliary state: the force is constant over the tick), else on the
    engine's checked vector field :meth:`ClosedLoop.rhs`, which also redoes a non-finite
    step of the former to name its cause.
    """

    def __init__(self, loop: ClosedLoop, report: Callable[[float], None] | None) -> None:
        o = loop.opts
        self.loop, self.report = loop, report
        self.h = min(o.period, o.max_step, MAX_FIXED_STEP)
        n, rhs = loop.n, loop.rhs

        def field(t: float, x: FloatArray, q: FloatArray, w: FloatArray, out: FloatArray) -> None:
            out[:] = rhs(t, x)[n:]

        self.general = rk4_step(n, np.arange(loop.dim), field)
        self._force = np.zeros(n)  # the held generalised force, in Pinocchio's joint order
        p = loop.plant  # (its index of each coordinate: the tangent's, the velocity's)
        inv, where = p.permutation or (np.arange(n), np.arange(n))
        self._actuated = where[p.s :]  # where the actuated coordinates sit in the force
        # the fast step: pin.aba under the held force, where the force is constant over a tick
        self.fast: _Step | None = None
        if p.direct_aba and p.D is None and p.disturbance_function is None and loop.dim == 2 * n:
            model, data, aba, force = p.robot.model, p.robot.data, pin.aba, self._force

            def fast(t: float, x: FloatArray, q: FloatArray, v: FloatArray, a: FloatArray) -> None:
                a[:] = aba(model, data, q, v, force)

            self.fast = rk4_step(n, np.concatenate([inv, n + inv]), fast)
        self.hold(loop.held_tau)

    def hold(self, tau: FloatArray) -> None:
        """The torque held over the next tick, as the fast step's generalised force in
        Pinocchio's joint order."""
        if self.fast is None:
            return
        p = self.loop.plant  # its disturbance is constant here, or None
        force, d = p.saturate(tau), p.disturbance(0.0)
        self._force[self._actuated] = force if d is None else force + d

    def step(self, t: float, x: FloatArray, h: float) -> tuple[FloatArray, float]:
        """One RK4 step of length h from (t, x): (the state, max |state[:2n]|)."""
        if self.fast is not None:
            xb, big = self.fast(t, x, h)
            self.loop.monitor.nfev += 4
            if math.isfinite(big):
                return xb, big
            # a non-finite step: redo it on the general vector field, which names the cause
        return self.general(t, x, h)

    def _event(self, ta: float, xa: FloatArray, tb: float, big: float) -> Stop | None:
        """The crossing of the divergence bound max |x[:2n]| = max_state_norm in the step."""
        loop = self.loop
        gb = loop.opts.max_state_norm - big
        if gb > 0 or not loop.norm_event(ta, xa) > 0:
            return None
        from scipy.optimize import brentq

        def g(tt: float) -> float:
            return loop.opts.max_state_norm - self.step(ta, xa, tt - ta)[1]

        root = tb if gb == 0 else float(brentq(g, ta, tb, xtol=1e-14, rtol=_RTOL))
        return Stop("diverged", root, self.step(ta, xa, root - ta)[0], "")

    def integrate(
        self, t0: float, x: FloatArray, t1: float, t_out: FloatArray
    ) -> tuple[Stop | None, FloatArray]:
        """From t0 to t1 (one tick interval), emitting the samples t_out in (t0, t1)."""
        n_steps = max(1, math.ceil((t1 - t0) / self.h - 1e-9))
        h = (t1 - t0) / n_steps
        k_out = 0
        for j in range(n_steps):
            if self.loop.monitor.steps_left <= 0:
                return budget_spent(self.loop.opts.max_steps, t0 + j * h, x), x
            self.loop.monitor.steps_left -= 1
            ta = t0 + j * h
            tb = t1 if j == n_steps - 1 else t0 + (j + 1) * h
            xb, big = self.step(ta, x, tb - ta)
            if not finite(xb):  # the cause named by the general vector field, else the state
                mon = self.loop.monitor
                bad = x if mon.bad_x is None else mon.bad_x
                what = mon.bad_what or "the integrated state"
                return Stop(mon.bad_status, mon.bad_t, bad, what, ta, x.copy()), x
            stop = self._event(ta, x, tb, big)
            t_hi = tb if stop is None else stop.t
            while k_out < t_out.size and t_out[k_out] <= t_hi:
                ts = float(t_out[k_out])
                self.loop.record(ts, xb if ts == tb else self.step(ta, x, ts - ta)[0])
                k_out += 1
            if stop is not None:
                return stop, stop.x
            x = xb
            if self.report is not None:
                self.report(tb)
        return None, x


def march(
    loop: ClosedLoop,
    tick: Callable[[float, FloatArray], None],
    record: Callable[[float, FloatArray], None],
    integrate: Callable[[float, FloatArray, float, FloatArray], tuple[Stop | None, FloatArray]],
) -> tuple[Stop | None, FloatArray]:
    """The sampled-data schedule of both engines: every segment's instants (the ticks of
    :func:`_ticks`, its ends), a tick at each tick instant, a sample at the output times
    among them, and ``integrate(te, x, tn, t_out)`` between consecutive instants with the
    output times strictly inside; returns (stop or None, final state)."""
    o, x, grid = loop.opts, loop.initial_state(), loop.opts.grid
    grid_set = set(grid.tolist())
    for seg in range(len(o.controllers)):
        ta, tb = o.bounds[seg], o.bounds[seg + 1]
        if seg > 0:
            loop.switch(seg, x)
        inner = grid[(grid > ta) & (grid < tb)]
        ticks = _ticks(ta, tb, o.period, grid)
        tick_set = set(ticks)
        edges = sorted({ta, *ticks})
        ends = [*edges[1:], tb]
        k_lo = np.searchsorted(inner, edges, side="right").tolist()
        k_hi = np.searchsorted(inner, ends, side="left").tolist()
        for j, te in enumerate(edges):
            if te in tick_set:
                tick(te, x)
            if j == 0 or te in grid_set:
                record(te, x)
            stop, x = integrate(te, x, ends[j], inner[k_lo[j] : k_hi[j]])
            if stop is not None:
                return stop, x
        record(tb, x)
    return None, x


def run_sampled(
    loop: ClosedLoop, report: Callable[[float], None] | None
) -> tuple[Stop | None, FloatArray]:
    """Integrate the sampled-data closed loop; returns (stop or None, final state)."""
    ticker = _Ticker(loop)
    stepper = ticker.stepper = _FixedStep(loop, report)
    return march(loop, ticker.tick, loop.record, stepper.integrate)
