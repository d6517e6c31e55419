"""The sampled-data plant's RK4 arithmetic, compiled (:mod:`pidpbc_pin.simulation.sampled`).

A step of the classical Runge-Kutta method over a held torque, for a state
:math:`x = (q, w)` whose first block moves with the velocity :math:`\\dot q = w_{:n}` and whose
second with the field's :math:`\\dot w = a(t, x)` (w = (v, aux...)):

.. math::

    x_{k+1} = x_k + \\tfrac h6 (k_1 + 2 (k_2 + k_3) + k_4), \\qquad
    k_j = (w^{(j)}_{:n},\\ a^{(j)}),

the stage states :math:`x^{(j)} = x_k + c_j h\\, k_{j-1}` made by :func:`rk4_stage`, the end
by :func:`rk4_finish`. One implementation serves every plant: the field is the caller's
(``pin.aba`` under the held force, or the engine's checked vector field), in Pinocchio's
joint order or the paper's (the gather of :func:`rk4_gather` and the scatter of
:func:`rk4_finish` by one index). One call replaces four to ten small-array NumPy
operations; ``cache=True`` as in :func:`pidpbc_pin.law.compile_function`.
"""

from __future__ import annotations

import numpy as np

from .law import compile_function

__all__ = ["rk4_finish", "rk4_gather", "rk4_stage"]


@compile_function
def rk4_gather(x, perm, out):  # pragma: no cover - compiled
    """out = x[perm] (the state in the field's order)."""
    for i in range(perm.shape[0]):
        out[i] = x[perm[i]]


@compile_function
def rk4_stage(x0, xk, ak, c, n, out):  # pragma: no cover - compiled
    """out = x0 + c k, k = (xk[n:2n], ak): a Runge-Kutta stage's point."""
    for i in range(n):
        out[i] = x0[i] + c * xk[n + i]
    for j in range(ak.shape[0]):
        out[n + j] = x0[n + j] + c * ak[j]


@compile_function
def rk4_finish(x0, x2, x3, x4, a1, a2, a3, a4, h6, n, perm):  # pragma: no cover - compiled
    """(x, max |x[:2n]|): the step's end x0 + h/6 (k1 + 2 (k2 + k3) + k4) scattered back to
    the caller's order (``x[perm[i]]`` = entry i), and the divergence bound's argument (NaN
    where an entry is NaN)."""
    out = np.empty(x0.shape[0])
    for i in range(n):
        out[perm[i]] = x0[i] + h6 * (x0[n + i] + 2.0 * (x2[n + i] + x3[n + i]) + x4[n + i])
    for j in range(a1.shape[0]):
        out[perm[n + j]] = x0[n + j] + h6 * (a1[j] + 2.0 * (a2[j] + a3[j]) + a4[j])
    big = 0.0
    for i in range(2 * n):
        if abs(out[i]) > big or out[i] != out[i]:
            big = abs(out[i])
    return out, big
