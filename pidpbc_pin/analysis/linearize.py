"""Tangent linearisation of the plant and of the PID-PBC closed loop at an equilibrium: the
names of :mod:`pidpbc_pin.linearization`, which sits below the controller (so that
:meth:`PIDPBC.linearize <pidpbc_pin.PIDPBC.linearize>` and :meth:`~pidpbc_pin.PIDPBC.poles`
are one-line shortcuts whose import runs one way), under their analysis name."""

from __future__ import annotations

from ..linearization import (
    ControlUnavailable,
    Linearization,
    closed_loop_linearization,
    linearize,
    plant_derivatives,
)

__all__ = [
    "ControlUnavailable",
    "Linearization",
    "closed_loop_linearization",
    "linearize",
    "plant_derivatives",
]
