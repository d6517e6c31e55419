"""Small compiled helpers outside the law: the sampled-data plant's RK4 arithmetic, and the
decorators other compiled modules use (:mod:`pidpbc_pin.simulation.dop853`).

The PID-PBC law itself is :mod:`pidpbc_pin.law`; this module imports Numba at once, so only
modules that run compiled code import it. ``cache=True`` as in
:func:`pidpbc_pin.law.compile_function` (which warns once where Numba cannot cache).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .law import compile_function

__all__ = ["rk4_finish", "rk4_gather", "rk4_stage"]


def _njit(fn: Callable[..., Any]) -> Any:
    """A compiled function (an entry point, or called from other compiled code)."""
    return compile_function(fn)


def _inline(fn: Callable[..., Any]) -> Any:
    """A step of a kernel, compiled into its callers (Numba's IR inlining): no call and no
    hand-over of arrays."""
    return compile_function(fn, inline="always")


# ---------------------------------------------------------------------- RK4 under a held force
# The arithmetic of the sampled-data plant step (pidpbc_pin.simulation.sampled): one call
# replaces four to ten small-array NumPy operations (about 0.4 us against 0.3-0.7 us each),
# element by element in the same order as the NumPy expressions, so the step is the same.


@_njit
def _rk4_gather(x, inv, q, v):
    """q, v = x[:n][inv], x[n:][inv] (Pinocchio's joint order) into the given buffers."""
    n = q.shape[0]
    for i in range(n):
        q[i] = x[inv[i]]
        v[i] = x[n + inv[i]]


@_njit
def _rk4_stage(q, v, vk, ak, c, qs, vs):
    """qs = q + c vk, vs = v + c ak (a Runge-Kutta stage's point)."""
    for i in range(q.shape[0]):
        qs[i] = q[i] + c * vk[i]
        vs[i] = v[i] + c * ak[i]


@_njit
def _rk4_finish(q, v, v2, v3, v4, a1, a2, a3, a4, h6, idx):
    """The RK4 step's end (q, v) + h/6 (k1 + 2 (k2 + k3) + k4), back in the paper's order
    (``idx``), and max |entry| (the divergence bound's argument)."""
    n = q.shape[0]
    out = np.empty(2 * n)
    big = 0.0
    for i in range(n):
        qi = q[i] + h6 * (v[i] + 2.0 * (v2[i] + v3[i]) + v4[i])
        vi = v[i] + h6 * (a1[i] + 2.0 * (a2[i] + a3[i]) + a4[i])
        out[idx[i]] = qi
        out[n + idx[i]] = vi
    for i in range(2 * n):
        if abs(out[i]) > big or out[i] != out[i]:
            big = abs(out[i])
    return out, big


rk4_gather = _rk4_gather
rk4_stage = _rk4_stage
rk4_finish = _rk4_finish
