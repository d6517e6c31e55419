"""The Pinocchio plant: the robot that moves, which need not be the controller's model.

The controller keeps its nominal :class:`~pidpbc_pin.Robot`; the motion comes from
``plant`` (the same joints, in the same order and of the same kinds; other masses, lengths,
inertias, springs or gravity), with

.. math::

    M_p(q)\\ddot q + C_p(q, \\dot q)\\dot q + \\nabla V_p(q) + D\\dot q
        = G\\,(\\mathrm{sat}(\\tau) + d(t)),

where :math:`D = \\mathrm{diag}` of the plant URDF's ``<dynamics damping>`` [N s/m] or
[N m s/rad] (Pinocchio reads it into ``model.damping`` but ``pin.aba`` ignores it, so it is
applied here explicitly; ``damping=False`` drops it), :math:`\\mathrm{sat}` clips each
actuated force to ``[-limit, limit]`` (``torque_limits``) and :math:`d(t)` is the matched
disturbance [N] or [N m]. Velocity limits of the plant URDF are reported, never enforced.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from ..protocols import FloatArray
from ..robot import Robot

#: A disturbance ``d(t)`` (m,) [N] or [N m]
_DisturbanceFunction = Callable[[float], ArrayLike]

__all__ = ["Plant"]


class Plant:
    """What moves: ``robot``'s Pinocchio dynamics with damping, saturation and disturbance.

    Args:
        robot: the plant :class:`~pidpbc_pin.Robot`.
        damping: apply the URDF's viscous damping :math:`-D\\dot q`.
        disturbance: constant (m,) or callable ``t -> (m,)`` [N] or [N m], or ``None``.
        torque_limits: (m,) limits [N] or [N m] of the actuated forces, or ``None``.
    """

    def __init__(
        self,
        robot: Robot,
        damping: bool,
        disturbance: FloatArray | _DisturbanceFunction | None,
        torque_limits: np.ndarray | None,
    ) -> None:
        self.robot, self.n, self.s, self.m = robot, robot.n, robot.s, robot.m
        D = np.asarray(robot.damping_coefficients, dtype=float) if damping else None
        self.D = D if D is not None and np.any(D != 0.0) else None
        fun = disturbance if callable(disturbance) else None
        self.disturbance_function: _DisturbanceFunction | None = fun
        self.disturbance_constant = None if callable(disturbance) else disturbance
        self.has_disturbance = disturbance is not None
        self.limits = torque_limits
        self._gen = np.zeros(self.n)
        self._fd = robot.generalized_forward_dynamics
        # pin.aba on the permuted vectors is the dynamics when the configuration is the coordinates
        self.direct_aba = not robot.has_continuous_joints and not robot.has_springs
        inv = robot.tangent_index
        self.permutation = None if inv is None else (inv, robot.velocity_index)

    def disturbance(self, t: float) -> np.ndarray | None:
        """d(t) (m,) [N] or [N m], or None."""
        if self.disturbance_function is not None:
            return np.asarray(self.disturbance_function(t), dtype=float).reshape(self.m)
        return self.disturbance_constant

    def saturate(self, tau: np.ndarray) -> np.ndarray:
        """The applied force: tau clipped to [-limit, limit] (tau itself without limits)."""
        return tau if self.limits is None else np.clip(tau, -self.limits, self.limits)

    def acceleration(self, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """qdd (n,) under the applied actuated force ``tau`` (already saturated)."""
        gen = self._gen
        gen[self.s :] = tau
        d = self.disturbance(t)
        if d is not None:
            gen[self.s :] += d
        return self._fd(q, v, gen if self.D is None else gen - self.D * v)

    @property
    def plain(self) -> bool:
        """No damping, disturbance or torque limits, and the configuration is the
        coordinates (no springs, nq = nv): the motion is the robot's bare dynamics."""
        return (
            self.direct_aba and self.D is None and not self.has_disturbance and self.limits is None
        )
