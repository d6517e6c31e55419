"""The python-control bridge: a robot and a controller as ``control.NonlinearIOSystem``.

:func:`robot_iosystem` is the plant of eq. (1) [lagr] in first-order form, with state
:math:`x = (q, \\dot q)` in the paper's order :math:`q = (q_u, q_a)`,

.. math::

    \\dot q = v, \\qquad \\dot v = M(q)^{-1}\\bigl(G\\tau - D v - C(q, v) v - \\nabla V(q)\\bigr),

evaluated by ``pin.aba`` (:meth:`~pidpbc_pin.Robot.generalized_forward_dynamics`; ``D`` the
URDF's viscous damping, as the simulation engine applies it), input the actuated forces
:math:`\\tau` [N] or [N m] and output :math:`(q, \\dot q)`.

:func:`controller_iosystem` is any controller of the engine's protocol
(:class:`~pidpbc_pin.simulation.Controller`): input :math:`(q, \\dot q)`, state
:math:`\\xi` (for the PID-PBC the integrator :math:`z_1` of eq. (11) [pidcon1], for the LQR
none), output :math:`\\tau`, both from one ``control(q, v, xi) -> (tau, xi_dot)``.

Signals are named by coordinate: ``q_<joint>``, ``v_<joint>`` for every joint of
``robot.coordinate_names``, ``tau_<joint>`` and ``z1_<joint>`` for the actuated ones, so
``control.interconnect([plant, ctrl], inplist=[], outlist=[...])`` connects them by name.
:func:`closed_loop_iosystem` does that and :func:`closed_loop_initial_state` gives the state
from which ``control.input_output_response`` reproduces ``pidpbc_pin.simulate`` (one set
point, continuous control, no torque limits or disturbance).

python-control is an optional dependency (extra ``pidpbc_pin[control]``), imported when a
system is built. This module imports nothing else of the package (the ``to_iosystem``
methods of :class:`~pidpbc_pin.Robot`, :class:`~pidpbc_pin.PIDPBC` and
:class:`~pidpbc_pin.LQR` call it).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from ._lazy import LazyModule, lazy_type
from .errors import ConfigurationError
from .protocols import FloatArray
from .robot import Robot, python_control, robot_iosystem, signal_names

# The engine's protocol is imported for type checkers only (importing pidpbc_pin.simulation
# costs a fifth of a second, and the bridge only reads the controller's members).
if TYPE_CHECKING:
    import control

    from .simulation.protocol import Controller
else:
    control = LazyModule("control", hint="pip install 'pidpbc_pin[control]'")
    Controller = lazy_type("pidpbc_pin.simulation.protocol", "Controller")

__all__ = [
    "closed_loop_initial_state",
    "closed_loop_iosystem",
    "controller_iosystem",
    "robot_iosystem",
]


def controller_iosystem(
    ctrl: Controller, *, states: Sequence[str] | None = None, name: str | None = None
) -> control.NonlinearIOSystem:
    """A controller of the engine's protocol as a ``control.NonlinearIOSystem``.

    Output and state rate come from one call ``tau, xi_dot = ctrl.control(q, v, xi)``.

    Args:
        ctrl: a controller (:class:`~pidpbc_pin.PIDPBC`, :class:`~pidpbc_pin.LQR`, a user's).
        states: prefixes of the groups of the state xi, each of m entries named
            ``<prefix>_<joint>`` over the actuated joints, e.g. ``["z1"]`` for the PID-PBC;
            default ``xi_0, xi_1...``.
        name: the system's name; default ``"<class name>"`` of the controller.

    Returns:
        A system with inputs ``q_<joint>`` then ``v_<joint>`` (2n), states xi
        (``ctrl.state_size``; none for a static feedback such as the LQR) and outputs
        ``tau_<joint>`` (m) [N] or [N m].

    Raises:
        ControlUnavailable: python-control is not installed.
        ConfigurationError: the state groups do not add up to ``ctrl.state_size``.
    """
    ct = python_control(f"{type(ctrl).__name__}.to_iosystem()")
    robot = ctrl.robot
    n, size = robot.n, int(ctrl.state_size)
    q_names, v_names, tau_names = signal_names(robot)
    if states is None:
        xi_names = [f"xi_{k}" for k in range(size)]
    else:
        xi_names = [f"{p}_{c}" for p in states for c in robot.actuated_joints]
        if len(xi_names) != size:
            raise ConfigurationError(
                f"states {list(states)} name {len(xi_names)} entries ({robot.m} each); the "
                f"controller's state has {size}"
            )

    def tau_and_rate(x: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        q = np.ascontiguousarray(u[:n], dtype=float)
        v = np.ascontiguousarray(u[n:], dtype=float)
        tau, rate = ctrl.control(q, v, np.ascontiguousarray(x, dtype=float))
        return np.asarray(tau, dtype=float), np.asarray(rate, dtype=float)

    def updfcn(t: float, x: FloatArray, u: FloatArray, params: object) -> FloatArray:
        return tau_and_rate(x, u)[1]

    def outfcn(t: float, x: FloatArray, u: FloatArray, params: object) -> FloatArray:
        return tau_and_rate(x, u)[0]

    return ct.nlsys(
        updfcn if size else None,
        outfcn,
        inputs=q_names + v_names,
        outputs=tau_names,
        states=xi_names if size else None,
        name=name or type(ctrl).__name__,
    )


def closed_loop_iosystem(
    ctrl: Controller,
    *,
    plant: Robot | None = None,
    damping: bool = True,
    states: Sequence[str] | None = None,
    name: str = "closed_loop",
) -> control.InterconnectedSystem:
    """The plant and the controller connected by signal name, without external input.

    Its state is ``(q, v)`` of the plant, then the controller's xi; its outputs ``q_*``,
    ``v_*`` and ``tau_*``. :func:`closed_loop_initial_state` gives the state to start from.

    Args:
        ctrl: a controller of the engine's protocol.
        plant: the Robot that moves (default ``ctrl.robot``; same joints).
        damping: apply the plant URDF's viscous damping.
        states: as for :func:`controller_iosystem`; ``ctrl.to_iosystem()`` names them
            itself when ``ctrl`` has that method and ``states`` is None.
        name: the interconnection's name.

    Raises:
        ControlUnavailable: python-control is not installed.
        ConfigurationError: the plant's joints differ from the controller's.
    """
    ct = python_control("closed_loop_iosystem()")
    own = ctrl.robot
    robot = own if plant is None else plant
    if (tuple(robot.coordinate_names), robot.m) != (tuple(own.coordinate_names), own.m):
        raise ConfigurationError(
            f"the plant's coordinates {robot.coordinate_names} (m = {robot.m}) differ from the "
            f"controller's {own.coordinate_names} (m = {own.m})"
        )
    plant_sys = robot_iosystem(robot, damping=damping, name="plant")
    to_iosystem = getattr(ctrl, "to_iosystem", None)
    if states is None and callable(to_iosystem):
        ctrl_sys = to_iosystem(name="controller")
    else:
        ctrl_sys = controller_iosystem(ctrl, states=states, name="controller")
    signals = [name for group in signal_names(robot) for name in group]  # q, v, tau
    return ct.interconnect(
        [plant_sys, ctrl_sys], inplist=[], inputs=[], outlist=signals, outputs=signals, name=name
    )


def closed_loop_initial_state(
    ctrl: Controller,
    q0: FloatArray | Sequence[float],
    v0: FloatArray | Sequence[float] | None = None,
) -> FloatArray:
    """The state ``(q0, v0, xi0)`` of :func:`closed_loop_iosystem` for a run from (q0, v0),
    with ``xi0 = ctrl.initial_state(q0, v0)`` (for the PID-PBC z1(0) of eq. (26) [z10]), as
    ``simulate`` starts.

    Args:
        ctrl: a controller of the engine's protocol.
        q0: initial configuration (n,) [rad] or [m].
        v0: initial velocity (n,) [rad/s] or [m/s]; default zero.
    """
    robot = ctrl.robot
    q = robot.check_vector(q0, "q0")
    v = np.zeros(robot.n) if v0 is None else robot.check_vector(v0, "v0")
    return np.concatenate([q, v, np.asarray(ctrl.initial_state(q, v), dtype=float)])
