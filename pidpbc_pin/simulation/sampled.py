"""The sampled-data controller: ticks at :math:`t_k = kT`, torque held in between.

At each tick the controller measures :math:`(q, \\dot q)(t_k)` (plus measurement noise, one
seeded Gaussian sample per tick and coordinate, when asked), updates its state by its own
``sampled_update`` (PID-PBC: Tustin's rule) or else by holding the previous rate, and
applies :math:`\\tau_k` until :math:`t_{k+1}` (zero-order hold), as a digital controller on
hardware does. The plant between ticks is integrated from the true state.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import GainError, PidPbcError
from .closed_loop import ClosedLoop, NonFinite, Stop
from .continuous import integrate, solver_options
from .options import fmt

__all__ = ["run_sampled"]


def _ticks(ta: float, tb: float, T: float, grid: np.ndarray) -> list[float]:
    """Tick instants k T in [ta, tb), snapped to ta or to an output time they are meant to
    coincide with (3 * 0.05 = 0.15000000000000002 in floating point)."""
    tol = 1e-9 * T

    def snap(tk: float) -> float:
        if abs(tk - ta) <= tol:
            return ta
        j = int(np.searchsorted(grid, tk))
        for cand in grid[max(j - 1, 0):j + 1]:
            if abs(cand - tk) <= tol:
                return float(cand)
        return tk

    ticks = [k * T for k in range(math.ceil((ta - tol) / T), math.floor(tb / T) + 1)]
    return [snap(tk) for tk in ticks if ta - tol <= tk < tb - tol]


class _Ticker:
    """The controller side of the sampled loop: measurement, state update, held torque."""

    def __init__(self, loop: ClosedLoop) -> None:
        self.loop = loop
        o = loop.opts
        self.T = o.period
        self.noise = o.noise_std
        self.rng = None if self.noise is None else np.random.default_rng(o.seed)

    def measure(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = self.loop.n
        q, v = x[:n].copy(), x[n:2 * n].copy()
        if self.rng is not None:
            assert self.noise is not None
            e = self.rng.normal(0.0, 1.0, 2 * n) * self.noise
            q += e[:n]
            v += e[n:]
        return q, v

    def update(self, c: Any, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        loop = self.loop
        update = getattr(c, "sampled_update", None)
        if update is not None:
            tau, xi, loop.memory = update(q, v, loop.held_xi, self.T, loop.memory)
            return np.asarray(tau, dtype=float), np.asarray(xi, dtype=float).reshape(-1)
        xi = loop.held_xi if loop.memory is None else loop.held_xi + self.T * loop.memory
        tau, rate = c.control(q, v, xi)
        loop.memory = np.asarray(rate, dtype=float).reshape(-1)
        return np.asarray(tau, dtype=float), xi

    def tick(self, t: float, x: np.ndarray) -> None:
        loop = self.loop
        q, v = self.measure(x)
        try:
            tau, xi = self.update(loop.ctrl, q, v)
        except GainError as exc:
            raise NonFinite(t, x.copy(), f"the control law ({exc})", "singular_gain") from exc
        except (PidPbcError, np.linalg.LinAlgError) as exc:
            raise NonFinite(t, x.copy(), f"the controller's torque ({exc})") from exc
        if not np.all(np.isfinite(tau)):
            raise NonFinite(t, x.copy(), f"the controller's torque ({fmt(tau)})")
        loop.held_xi = xi
        loop.ticks.append(tau)
        loop.held_tau = tau


def run_sampled(loop: ClosedLoop, report: Callable[[float], None] | None
                ) -> tuple[Stop | None, np.ndarray]:
    """Integrate the sampled-data closed loop; returns (stop or None, final state)."""
    o = loop.opts
    x = loop.initial_state()
    opts = solver_options(loop)
    events = loop.events()
    grid = o.grid
    grid_set = set(grid.tolist())
    ticker = _Ticker(loop)
    step: float | None = None
    for seg in range(len(o.controllers)):
        ta, tb = o.bounds[seg], o.bounds[seg + 1]
        if seg > 0:
            loop.switch(seg, x)
        inner = grid[(grid > ta) & (grid < tb)]
        ticks = _ticks(ta, tb, o.period, grid)
        tick_set = set(ticks)
        edges = sorted(set([ta] + ticks))
        for j, te in enumerate(edges):
            tn = edges[j + 1] if j + 1 < len(edges) else tb
            if te in tick_set:
                ticker.tick(te, x)
            if j == 0 or te in grid_set:
                loop.record(te, x)
            stop, _, x, step = integrate(
                loop.rhs, te, x, tn, inner[(inner > te) & (inner < tn)], events, opts, step,
                report, loop.record, loop.monitor,
            )
            if stop is not None:
                return stop, x
        loop.record(tb, x)
    return None, x
