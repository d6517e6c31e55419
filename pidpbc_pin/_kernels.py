"""A compiled closed-loop field on Pinocchio's terms: ``field(x)`` and ``field.many(X)``.

:func:`pinocchio_field` wraps a kernel of :mod:`pidpbc_pin.law` (the PID-PBC's
:func:`~pidpbc_pin.law.field`, the LQR's :func:`~pidpbc_pin.law.lqr_field`) with the three
Pinocchio calls it takes: ``pin.crba``, ``pin.computeCoriolisMatrix`` and
``pin.computeGeneralizedGravity`` at (q, qdot) in Pinocchio's order.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pinocchio as pin

from ._mapped import calls, crba_calls, stack

__all__ = ["Field", "FieldMany", "pinocchio_field"]

#: A fused field: x -> (dx/dt, ok).
Field = Callable[[np.ndarray], tuple[np.ndarray, bool]]
#: The same field at the rows of X (B, dim): X -> (dX/dt (B, dim), ok (B,)).
FieldMany = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def pinocchio_field(
    robot: Any,
    kernel: Callable[..., tuple[np.ndarray, bool]],
    pack: np.ndarray,
    note: tuple[dict[str, Any], str, object] | None = None,
    many: Callable[..., None] | None = None,
) -> Field:
    """``field(x) = kernel(M_upper, C, g, x, pack)`` for a fused closed-loop kernel
    (:func:`pidpbc_pin.law.field`, :func:`pidpbc_pin.law.lqr_field`): x = (q, qdot, ...) in the
    paper's order, M_upper, C and g from one call each of ``pin.crba``,
    ``pin.computeCoriolisMatrix`` and ``pin.computeGeneralizedGravity`` on the robot's data,
    at (q, qdot) in Pinocchio's order (one gather where the orders differ). ``note`` =
    (mapping, key, value): ``mapping[key] = value`` at every call (the PID-PBC marks that
    its last det K is the kernel's). The robot needs nq = nv (no continuous joints).

    With ``many`` (the kernel's row loop, :func:`pidpbc_pin.law.field_many`...), the field
    also has ``field.many`` (:data:`FieldMany`): the same values at the rows of a stack of
    states, each Pinocchio function mapped over the rows (:mod:`pidpbc_pin._mapped`) and the
    kernel run over them in one compiled call (the same arithmetic row after row) at about
    three quarters of its cost (the dense output's extra stages take it).
    """
    n, model, data = robot.n, robot.model, robot.data
    crba, coriolis, gravity = pin.crba, pin.computeCoriolisMatrix, pin.computeGeneralizedGravity
    book, key, value = ({}, "", None) if note is None else note
    inv = robot.tangent_index
    perm = None if inv is None else np.concatenate([inv, n + inv])
    n2 = 2 * n

    def field(x: np.ndarray) -> tuple[np.ndarray, bool]:
        xp = x if perm is None else x[perm]  # (q, qdot) in Pinocchio's order
        q = xp[:n]
        Mu = crba(model, data, q)
        C = coriolis(model, data, q, xp[n:n2])
        book[key] = value
        return kernel(Mu, C, gravity(model, data, q), x, pack)

    def field_many(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        assert many is not None
        B = X.shape[0]
        XP = X[:, :n2] if perm is None else X[:, perm]  # (q, qdot), Pinocchio's order
        Q, V = list(XP[:, :n]), list(XP[:, n:])
        MU = stack(crba_calls(model, data, Q), (B, n, n))
        C = stack(calls(coriolis, model, data, Q, V), (B, n, n))
        G = stack(calls(gravity, model, data, Q), (B, n))
        out, ok = np.empty_like(X), np.empty(B, dtype=np.bool_)
        book[key] = value
        many(MU, C, G, X, pack, out, ok)
        return out, ok

    if many is not None:
        field.many = field_many  # type: ignore[attr-defined]
    return field
