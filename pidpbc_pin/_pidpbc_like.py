"""What the modules below the controller read of a PID-PBC: the gain conditions
(:mod:`pidpbc_pin.gains`), the diagnostics (:mod:`pidpbc_pin._diagnostics`), the stepper
(:mod:`pidpbc_pin.discrete`) and the closed-loop linearisation
(:mod:`pidpbc_pin.linearization`) take the controller as a parameter typed by
:class:`PidPbcLike` and never import :mod:`pidpbc_pin.controller`, which imports them (its
:meth:`~pidpbc_pin.PIDPBC.check_gains`, :meth:`~pidpbc_pin.PIDPBC.diagnostics`,
:meth:`~pidpbc_pin.PIDPBC.signal_batch`, :meth:`~pidpbc_pin.PIDPBC.discrete`,
:meth:`~pidpbc_pin.PIDPBC.linearize` and :meth:`~pidpbc_pin.PIDPBC.poles` are one-line
shortcuts). A :class:`~pidpbc_pin.PIDPBC` is one."""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal, Protocol, runtime_checkable

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import ArrayLike

    from .protocols import ComplexArray, FloatArray
    from .robot import Robot

__all__ = ["GainsLike", "PidPbcLike"]


class GainsLike(Protocol):
    """The scalar gains of eq. (11)-(12) [pidcon1, pidcon2] (:class:`~pidpbc_pin.Gains`)."""

    @property
    def ke(self) -> float: ...

    @property
    def ka(self) -> float: ...

    @property
    def ku(self) -> float: ...

    def output_matrix(self, X: FloatArray) -> FloatArray: ...


@runtime_checkable
class PidPbcLike(Protocol):
    """The parameters and the law of a PID-PBC (:class:`~pidpbc_pin.PIDPBC`): gains, set
    point, the law's packed parameters and the protocol's ``control``."""

    robot: Robot
    KP: FloatArray
    KI: FloatArray
    KD: FloatArray
    q_star: FloatArray  # (q_u*, q_a*)
    derivative: str  # "exact" or "filtered"
    form: str  # "integrator" or "static"
    cancel_potential: bool
    filter_a: float  # a, b [1/s] of eq. (17) [appdif]
    filter_b: float
    coupling_potential_star: FloatArray  # V_N(q_u*)
    potential_slope: FloatArray  # s_a = grad V_a(q_a*)
    z1_equilibrium: FloatArray
    law_parameters: FloatArray  # law.pack's array

    @property
    def gains(self) -> GainsLike: ...

    @property
    def plain_evaluate(self) -> bool: ...

    def control(
        self, q: ArrayLike, v: ArrayLike, xi: ArrayLike
    ) -> tuple[FloatArray, FloatArray]: ...

    def nonlinear_gain(self, q: ArrayLike) -> FloatArray: ...

    def det_gain(self, q: ArrayLike) -> float: ...

    def desired_inertia(self, q: ArrayLike) -> FloatArray: ...

    def desired_potential(self, q: ArrayLike) -> float: ...

    def poles(self) -> ComplexArray: ...

    @property
    def plain_sampled_update(self) -> bool: ...

    def check_det(self, q: np.ndarray, detK: float) -> None: ...

    def evaluate(
        self, q: ArrayLike, v: ArrayLike, z1: ArrayLike, z2: ArrayLike | None = None
    ) -> tuple[np.ndarray, np.ndarray, float]: ...

    def initial_integrator(self, q: ArrayLike) -> FloatArray: ...

    def initial_filter_state(self, q0: ArrayLike, v0: ArrayLike) -> FloatArray | None: ...

    def integrator_jump(self, q_star_new: ArrayLike) -> FloatArray: ...

    def with_setpoint(
        self, q_star: ArrayLike | Literal["nearest"], *, q_star_guess: ArrayLike | None = None
    ) -> PidPbcLike: ...

    def with_form(self, form: str) -> PidPbcLike: ...

    @staticmethod
    def tustin(z: np.ndarray, y_prev: np.ndarray, y: np.ndarray, period: float) -> np.ndarray: ...

    def sampled_update_unchecked(
        self, q: np.ndarray, v: np.ndarray, xi: np.ndarray, period: float, memory: FloatArray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...
