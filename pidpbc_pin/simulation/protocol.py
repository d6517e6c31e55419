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
:meth:`control`. Optional members (looked up with ``getattr``): a stop condition
(:class:`SupportsStop`), set-point changes (:class:`SupportsSetpoints`), its own
discretisation for sampled data (:class:`SupportsSampledData`), recorded signals and a
dissipation rate (:class:`SupportsDiagnostics`, :class:`SupportsSignalBatch`, with the
auxiliary quadratures of :class:`SupportsAuxiliary`), alternative forms of the same law
(:class:`SupportsForms`), a control call without argument checks for the hot loop
(:class:`SupportsUncheckedControl`) and the whole closed loop on the controller's own model in
one call (:class:`SupportsModelField`). :func:`check_controller` says which
required member is missing.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, TypeVar, cast, runtime_checkable

import numpy as np

from ..errors import ConfigurationError
from ..protocols import FloatArray
from ..robot import Robot

__all__ = [
    "REQUIRED_MEMBERS",
    "Controller",
    "SupportsAuxiliary",
    "SupportsDiagnostics",
    "SupportsForms",
    "SupportsModelField",
    "SupportsSampledData",
    "SupportsSetpoints",
    "SupportsSignalBatch",
    "SupportsStop",
    "SupportsUncheckedControl",
    "check_controller",
]

#: The members every controller must have, with what each one is.
REQUIRED_MEMBERS = {
    "robot": "the nominal Robot the controller was designed on",
    "q_star": "the set point, (n,)",
    "state_size": "the size of the controller state xi (0 for a static feedback)",
    "initial_state": "initial_state(q0, v0) -> xi(0)",
    "control": "control(q, v, xi) -> (tau, xi_dot)",
}


@runtime_checkable
class Controller(Protocol):
    """The members the engine calls on every controller.

    Attributes:
        robot: the nominal model (a :class:`~pidpbc_pin.Robot`): ``n``, ``s``, ``m``,
            ``coordinate_names``, ``name``.
        q_star: the set point in force, (n,) in the order of ``robot.coordinate_names``.
        state_size: size of the controller state xi (0 for a static feedback).
    """

    q_star: FloatArray

    @property
    def robot(self) -> Robot: ...

    @property
    def state_size(self) -> int: ...

    def initial_state(self, q0: FloatArray, v0: FloatArray) -> FloatArray:
        """xi(0), (state_size,), for a run starting at (q0, v0)."""

    def control(
        self, q: FloatArray, v: FloatArray, xi: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """(tau (m,) [N] or [N m], dxi/dt (state_size,)) at the measured state (q, v) and xi.

        Raise a :class:`~pidpbc_pin.PidPbcError` (e.g. ``GainError``) where the law is not
        defined; the engine turns it into a stop of the run, never a traceback.
        """


@runtime_checkable
class SupportsStop(Protocol):
    """Optional: a scalar that stays positive while the control law is well defined.

    The engine locates its zero crossing along the motion and stops the run there with
    status :attr:`stop_status` (PID-PBC: ``"singular_gain"``, det K(q_u) -> 0, A5).
    """

    @property
    def stop_status(self) -> str | None:
        """The status of a run stopped by the margin; ``None``: no stop watched (PID-PBC's
        filtered derivative, which inverts no K)."""

    def stop_margin(self, q: FloatArray, v: FloatArray, xi: FloatArray) -> float: ...


#: A controller with set-point changes, and the one ``with_setpoint`` makes (the same kind).
_S = TypeVar("_S", bound="SupportsSetpoints")


@runtime_checkable
class SupportsSetpoints(Protocol):
    """Optional: set-point schedules ``simulate(..., setpoints=[(t, q_star), ...])``."""

    def with_setpoint(self: _S, q_star: FloatArray) -> _S:
        """The same controller regulating to another equilibrium (validated)."""

    def state_jump(self: _S, new: _S, xi: FloatArray) -> FloatArray:
        """The controller state right after switching from ``self`` to ``new`` (made by
        ``self.with_setpoint``)."""


@runtime_checkable
class SupportsUncheckedControl(Protocol):
    """Optional: ``control`` without argument checks, for the engine's hot loop.

    The engine calls ``control_unchecked(q, v, xi)`` instead of ``control`` when it exists,
    with finite, contiguous float64 vectors of sizes (n,), (n,), (state_size,). It must
    return what ``control`` returns.
    """

    def control_unchecked(
        self, q: FloatArray, v: FloatArray, xi: FloatArray
    ) -> tuple[FloatArray, FloatArray]: ...


@runtime_checkable
class SupportsSampledData(Protocol):
    """Optional: the controller's own discretisation for a sampled-data run.

    Without it the engine holds the rate of the previous tick (forward Euler on xi):
    :math:`\\xi_k = \\xi_{k-1} + T f(q_{k-1}, \\dot q_{k-1}, \\xi_{k-1})`, then
    ``tau_k, f_k = control(q_k, v_k, xi_k)``.
    """

    def sampled_update(
        self, q: FloatArray, v: FloatArray, xi: FloatArray, period: float, memory: Any
    ) -> tuple[FloatArray, FloatArray, Any]:
        """(tau_k, xi_k, memory_k) at a tick from the measurement (q, v), the state xi_{k-1}
        held since the previous tick and the previous ``memory`` (``None`` at the first)."""


@runtime_checkable
class SupportsDiagnostics(Protocol):
    """Optional: signals recorded in the :class:`~pidpbc_pin.Trajectory` and a dissipation rate.

    ``diagnostics`` is called once per constant-set-point segment, vectorised over its
    samples (rows), only when a diagnostic field of the trajectory is first read. It returns
    a dict with any of the keys of :data:`~pidpbc_pin.simulation.trajectory.DIAGNOSTICS`.

    A controller may also ask the engine to integrate auxiliary quadratures along the true
    motion (``auxiliary_states(sampled) -> k`` > 0, ``auxiliary_initial(q0, v0)``,
    ``auxiliary_rate(q, v, xi, xi_dot)``; ``xi_dot`` is ``None`` between the ticks of a
    sampled-data run); their values at the samples come as ``aux`` (N, k), else ``None``.
    The PID-PBC integrates V_N(q_u) this way instead of a quadrature per sample.
    """

    def diagnostics(
        self,
        q: FloatArray,
        v: FloatArray,
        xi: FloatArray,
        tau: FloatArray,
        aux: FloatArray | None,
        period: float,
    ) -> Mapping[str, FloatArray | None]:
        """Signals at the samples (rows), None for one the controller does not have;
        ``period`` is the control period (0: continuous)."""

    def dissipation_rate(
        self, q: FloatArray, v: FloatArray, xi: FloatArray, xi_dot: FloatArray | None
    ) -> float:
        """The rate integrated by ``simulate(..., record_dissipation=True)`` (``xi_dot``
        ``None`` between the ticks of a sampled-data run)."""


class SignalBatchLike(Protocol):
    """What :meth:`SupportsSignalBatch.signal_batch` returns (see there for the meanings)."""

    def torque(self) -> FloatArray: ...

    def acceleration(self, force: FloatArray, extra: FloatArray | None) -> FloatArray: ...

    def values(
        self, names: Sequence[str], tau: FloatArray | None
    ) -> Mapping[str, FloatArray | None]: ...


@runtime_checkable
class SupportsSignalBatch(Protocol):
    """Optional: the recorded signals of a segment from one pass over its samples.

    ``signal_batch(q, v, xi, aux, period)`` (arguments as for
    :meth:`SupportsDiagnostics.diagnostics`, one constant-set-point segment) returns an
    object with ``torque()`` (N, m): the law at each sample, NaN where it is undefined;
    ``acceleration(force, extra)`` (N, n): qdd of the controller's own model under the
    actuated force (N, m) and a generalised force (N, n) or ``None``, used when the plant is
    that model; and ``values(names, tau)``: the diagnostics ``names`` as a dict, ``tau`` the
    applied torque (N, m) or ``None`` when ``"u"`` is not among them. Each is called when a
    field of the trajectory is first read, so that what is shared between them (PID-PBC:
    M, C, grad V a sample) is computed once. It takes precedence over ``diagnostics`` and
    over the per-sample ``control`` for the recorded torque.
    """

    def signal_batch(
        self, q: np.ndarray, v: np.ndarray, xi: np.ndarray, aux: np.ndarray | None, period: float
    ) -> SignalBatchLike: ...


@runtime_checkable
class SupportsForms(Protocol):
    """Optional: ``simulate(..., form=...)`` (PID-PBC: ``"integrator"`` or ``"static"``)."""

    form: str

    def with_form(self, form: str) -> Controller: ...


@runtime_checkable
class SupportsModelField(Protocol):
    """Optional: the continuous closed loop on the controller's own model in one call.

    ``model_field()`` returns ``field(x) -> (dx/dt, ok)`` for the state x = (q, qdot, xi)
    (2n + state_size,), or ``None`` where the controller has none. The engine uses it for a
    continuous run whose plant is the controller's model without damping, disturbance or
    torque limits (and no recorded dissipation or auxiliary states). Where ``ok`` is false
    or the field raises a :class:`~pidpbc_pin.PidPbcError`, the engine redoes the evaluation
    with ``control`` and the plant's forward dynamics (``pin.aba``), which name the cause;
    where ``ok`` is true the two must agree to rounding.

    The field may also carry ``field.many(X) -> (dX/dt, ok)``: the same at the rows of X (B, 2n +
    state_size), ``ok`` (B,) booleans, the values of ``field`` row after row. The engine then
    evaluates the dense output's extra stages of many steps in one call of it (the rows it flags
    redone as above); without it, one ``field`` call a stage.
    """

    def model_field(self) -> Callable[[np.ndarray], tuple[np.ndarray, bool]] | None: ...


@runtime_checkable
class SupportsAuxiliary(Protocol):
    """Optional: auxiliary quadratures the engine integrates along the true motion for the
    controller's :meth:`~SupportsDiagnostics.diagnostics` (see there; PID-PBC: V_N(q_u))."""

    def auxiliary_states(self, sampled: bool) -> int:
        """How many (k >= 0) for a continuous (``sampled=False``) or a sampled-data run."""

    def auxiliary_initial(self, q0: FloatArray, v0: FloatArray) -> FloatArray:
        """Their values (k,) at the initial state."""

    def auxiliary_rate(
        self, q: FloatArray, v: FloatArray, xi: FloatArray, xi_dot: FloatArray | None
    ) -> FloatArray:
        """Their rates (k,) at the true state (``xi_dot`` None between sampled ticks)."""


def check_controller(ctrl: object, what: str = "ctrl") -> None:
    """Raise :class:`~pidpbc_pin.ConfigurationError` naming each missing required member.

    Checks presence and that ``initial_state`` and ``control`` are callable, ``state_size``
    a non-negative integer, ``robot`` has ``n``, ``s``, ``m`` and ``q_star`` is n numbers
    (NaN entries allowed: a controller without a set point, whose runs never count as
    converged).
    """
    if ctrl is None:
        raise ConfigurationError(
            f"{what} is None; expected a controller with members " + ", ".join(REQUIRED_MEMBERS)
        )
    missing = [name for name in REQUIRED_MEMBERS if not hasattr(ctrl, name)]
    if missing:
        raise ConfigurationError(
            f"{what} ({type(ctrl).__name__}) is not a controller: it has no "
            + ", ".join(f"{name!r} ({REQUIRED_MEMBERS[name]})" for name in missing)
        )
    for name in ("initial_state", "control"):
        if not callable(getattr(ctrl, name)):
            raise ConfigurationError(
                f"{what}.{name} is not callable; expected {REQUIRED_MEMBERS[name]}"
            )
    size = cast("Controller", ctrl).state_size
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 0:
        raise ConfigurationError(f"{what}.state_size must be an integer >= 0, got {size!r}")
    robot = cast("Controller", ctrl).robot
    for name in ("n", "s", "m", "coordinate_names"):
        if not hasattr(robot, name):
            raise ConfigurationError(
                f"{what}.robot ({type(robot).__name__}) has no {name!r}; expected a "
                "pidpbc_pin.Robot"
            )
    q_star = cast("Controller", ctrl).q_star
    try:
        shape = np.shape(np.asarray(q_star, dtype=float))
    except (TypeError, ValueError):
        shape = None
    if shape != (robot.n,):
        raise ConfigurationError(
            f"{what}.q_star must be the set point, {robot.n} numbers in the order "
            f"{tuple(robot.coordinate_names)}; got {q_star!r:.60} (a controller without a "
            "set point may give NaN entries: Trajectory.converged is then False)"
        )
