"""What the simulation engine needs of a controller: the :class:`Controller` protocol.

The engine never imports the controller module: PID-PBC, the LQR baseline and a user's own
class are equal citizens as long as they provide the members below. A controller has a
state :math:`\\xi` of size :attr:`Controller.state_size` (0 for a static state feedback) and
defines the closed loop

.. math::

    M(q)\\ddot q + C(q, \\dot q)\\dot q + \\nabla V(q) = G\\,\\tau(q, \\dot q, \\xi),
    \\qquad \\dot \\xi = f(q, \\dot q, \\xi),

where ``tau, xi_dot = ctrl.control(q, v, xi)`` gives both in one pass. Everything is in the
paper's coordinate order q = (q_u, q_a) of ``ctrl.robot`` (the *nominal* model the controller
was designed on; the engine may move a different plant with the same joints).

Required members: :attr:`robot`, :attr:`q_star`, :attr:`state_size`, :meth:`initial_state`,
:meth:`control`. Optional members (looked up with ``getattr``; see :class:`SupportsStop`,
:class:`SupportsSetpoints`): a stop condition and set-point changes.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Controller", "SupportsSetpoints", "SupportsStop"]


@runtime_checkable
class Controller(Protocol):
    """The members the engine calls on every controller.

    Attributes:
        robot: the nominal model (a :class:`~pidpbc_pin.Robot`): ``n``, ``s``, ``m``,
            ``coordinate_names``, ``name``.
        q_star: the set point in force, (n,) in the order of ``robot.coordinate_names``.
        state_size: size of the controller state xi (0 for a static feedback).
    """

    robot: object
    q_star: np.ndarray

    @property
    def state_size(self) -> int: ...

    def initial_state(self, q0: np.ndarray, v0: np.ndarray) -> np.ndarray:
        """xi(0), (state_size,), for a run starting at (q0, v0)."""
        ...

    def control(
        self, q: np.ndarray, v: np.ndarray, xi: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(tau (m,) [N] or [N m], dxi/dt (state_size,)) at the measured state (q, v) and xi.

        Raise a :class:`~pidpbc_pin.PidPbcError` (e.g. ``GainError``) where the law is not
        defined; the engine turns it into a stop of the run, never a traceback.
        """
        ...


@runtime_checkable
class SupportsStop(Protocol):
    """Optional: a scalar that stays positive while the control law is well defined.

    The engine locates its zero crossing along the motion and stops the run there with
    status :attr:`stop_status` (PID-PBC: ``"singular_gain"``, det K(q_u) -> 0, A5).
    """

    stop_status: str

    def stop_margin(self, q: np.ndarray, v: np.ndarray, xi: np.ndarray) -> float: ...


@runtime_checkable
class SupportsSetpoints(Protocol):
    """Optional: set-point schedules ``simulate(..., setpoints=[(t, q_star), ...])``."""

    def with_setpoint(self, q_star: np.ndarray) -> Controller:
        """The same controller regulating to another equilibrium (validated)."""
        ...

    def state_jump(self, new: Controller, xi: np.ndarray) -> np.ndarray:
        """The controller state right after switching from ``self`` to ``new``."""
        ...
